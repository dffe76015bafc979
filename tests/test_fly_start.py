"""The first seconds of a flight over MAVLink: the vehicle starts armed in the air while its
estimator converges (~10 s) and must not glide down meanwhile (issue 8: a start airborne, armed).

``fly missions/box.plan`` sends AUTO at once, as a ground station user would; the autopilot holds
level at trim (the unconverged estimate's altitude and yaw) and starts the mission when the
estimate converges.  Measured (true altitude from HIL_STATE_QUATERNION, seeds 0-2, at 1ef3177): 2.85-2.87 m lost
in the first 20 s, 0.1-0.3 m below the start at 20 s (was 3.0 m and 0.6-0.8 m); gliding with
motor and brakes off as before, 21.9 m lost.  Bound: ``LOST_MAX_M`` = 8 m, a third of the glide's
loss (the transient of engaging the loops from the glide: the paper step's undershoot is 2.0 m
from a settled glide, this one starts in the first second).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ppg_sitl.fly import fly

pytestmark = pytest.mark.slow

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
LOST_MAX_M = 8.0


def test_armed_start_holds_its_height_while_the_estimate_converges(tmp_path):
    rep = fly(MISSIONS / "box.plan", timeout_s=30.0, seed=1, report_dir=tmp_path, plots=False)
    assert rep.arm_result == "MAV_RESULT_ACCEPTED" and rep.auto_result == "MAV_RESULT_ACCEPTED"
    t = np.asarray(rep.series["t"], float)
    alt = np.asarray(rep.series["alt"], float)
    t = t - t[0]
    first = t <= 20.0
    lost = float(alt[0] - alt[first].min())
    assert lost <= LOST_MAX_M, f"{lost:.1f} m lost in the first 20 s"
    assert abs(float(np.interp(20.0, t, alt)) - alt[0]) <= LOST_MAX_M
    log = (tmp_path / "vehicle.log").read_text(errors="replace")
    tlog = next(tmp_path.glob("*.tlog")).read_bytes()
    assert b"Holding level at trim until the estimate converges" in tlog, log[-2000:]
    assert b"Navigation estimate converged: AUTO" in tlog
    assert rep.waypoints_reached == 0 or rep.reached[0][0] > 10.0  # the mission began at convergence


def test_gps_loss_holds_level_and_says_so():
    """The GPS switched off in flight (SIM_GPS_DISABLE): the estimate's position goes, its attitude
    and the barometric altitude stay; the vehicle says so and holds its height (measured: within
    0.7 m for 60 s; gliding, as before, it sank ~2 m/s)."""
    from ppg_sitl.testing.fixture import sitl_vehicle

    with sitl_vehicle(speedup=20.0) as v:
        texts: list[str] = []

        def until(sim_s: float):
            last = None
            while True:
                m = v.wait(["HIL_STATE_QUATERNION", "STATUSTEXT"], 20.0)
                if m is None:
                    return last
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                else:
                    last = m
                    if m.time_usec * 1e-6 >= sim_s:
                        return m

        h0 = until(30.0)
        assert h0 is not None and any("converged" in t for t in texts), texts
        v.mav.param_set_send(1, 1, b"SIM_GPS_DISABLE", 1.0, 9)
        alts = []
        for t in range(40, 95, 5):
            h = until(float(t))
            assert h is not None
            alts.append(h.alt * 1e-3 - h0.alt * 1e-3)
        joined = "".join(texts)
        assert "Navigation estimate lost: holding level at trim" in joined, texts
        assert max(abs(a) for a in alts) <= LOST_MAX_M, alts
