"""Fixtures shared by the model tests: the default vehicle and its glide trim."""

from __future__ import annotations

import pytest

from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.model.model import Model


@pytest.fixture(scope="session")
def model():
    return Model.load("default")


@pytest.fixture(scope="session")
def glide(model):
    return trim_glide(model)
