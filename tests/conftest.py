"""Fixtures shared by the model tests: the default vehicle and its glide trim."""

from __future__ import annotations

import pytest

from ppg_sitl.model import Model
from ppg_sitl.trim import trim_glide


@pytest.fixture(scope="session")
def model():
    return Model.load("default")


@pytest.fixture(scope="session")
def glide(model):
    return trim_glide(model)
