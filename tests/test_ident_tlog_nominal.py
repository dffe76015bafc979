"""A tlog of a nominal ``ppg-sitl run`` (the bundled autopilot flying, default telemetry) with the
IMU turn-on biases set to zero by parameter is diagnosed as ``none``: nothing of the library is
in it, and the 4 Hz servo reports leave no input lag to name."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ppg_sitl.ident.diagnose import diagnose
from ppg_sitl.ident.tlog import read_tlog
from ppg_sitl.model.model import Model

#: the six bias parameters (default: the seed's turn-on draw) at zero
NO_BIAS = [f"SIM_{s}_BIAS_{a}=0" for s in ("ACC", "GYR") for a in "XYZ"]


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    d = tmp_path_factory.mktemp("nominal")
    cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--speedup", "max", "--duration", "90", "--seed", "0",
           "--gcs-port", "0", "--api-port", "0", "--log-dir", str(d)]
    for p in NO_BIAS:
        cmd += ["--param", p]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return next(d.glob("*.tlog"))


def test_nominal_run_without_imu_biases_is_none(tlog):
    model = Model.load()
    log = read_tlog(tlog, model.vehicle)
    # the inputs come from SERVO_OUTPUT_RAW at its default 4 Hz: the diagnosis's floor for a lag
    assert log.input_source == "SERVO_OUTPUT_RAW"
    assert log.input_interval_s == pytest.approx(0.25, rel=1e-6)
    assert log.input_floor_s() == pytest.approx(0.25, rel=1e-6)
    d = diagnose(model, log)
    assert d.cause == "none" and d.causes == [], ([(c.name, c.score, c.significance) for c in d.candidates],
                                                  d.notes)
    assert not any(c.strong for c in d.candidates)
