"""The model verbs of the command line, run as a user would (subprocess)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "ppg_sitl.cli"]
TRIM_KEYS = {"airspeed_m_s", "alpha_deg", "theta_c_deg", "theta_pc_deg", "gamma_deg", "sink_m_s",
             "thrust_N", "brake_left", "brake_right"}


def run(*args, timeout=120):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_trim_json():
    p = run("trim", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert TRIM_KEYS <= set(d)
    assert all(isinstance(d[k], float) for k in TRIM_KEYS)
    assert d["airspeed_m_s"] == pytest.approx(9.54, abs=0.05)
    assert d["alpha_deg"] == pytest.approx(15.1, abs=0.1)
    assert d["thrust_N"] == 0.0 and d["brake_left"] == 0.0 and d["brake_right"] == 0.0
    assert d["gamma_deg"] < 0 and d["sink_m_s"] > 0


def test_trim_level_json():
    p = run("trim", "--airspeed", "8", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["airspeed_m_s"] == pytest.approx(8.0)
    assert d["thrust_N"] > 0
    assert abs(d["gamma_deg"]) < 1e-6


def test_trim_too_fast_is_a_user_error():
    p = run("trim", "--airspeed", "14")
    assert p.returncode == 2
    _one_line_error(p)


def test_modes_json():
    p = run("modes", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert isinstance(d["modes"], list) and len(d["modes"]) == 9   # pairs once: 2 + 2 longitudinal, 2 + 3 lateral
    for m in d["modes"]:
        assert {"name", "real", "imag", "wn", "zeta"} <= set(m)
        assert m["wn"] == pytest.approx(abs(complex(m["real"], m["imag"])), rel=1e-9)
    names = {m["name"] for m in d["modes"]}
    assert {"relative pitching", "canopy pitching", "relative yawing", "Dutch roll"} <= names
    err = d["matrix_error"]
    assert set(err) == {"A_long", "B_long", "T_long", "A_lat", "B_lat", "T_lat"}
    assert all(0 <= v < 0.1 for v in err.values())


def test_simulate_writes_csv_and_plot(tmp_path):
    out, png = tmp_path / "X.csv", tmp_path / "X.png"
    p = run("simulate", "--maneuver", "differential-impulse", "--duration", "5", "--out", str(out),
            "--plot", str(png))
    assert p.returncode == 0, p.stderr
    assert out.is_file() and png.is_file()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    cols = set(rows[0])
    assert {"t", "acc_x_p", "acc_y_p", "acc_z_p", "gyro_x_p", "gyro_y_p", "gyro_z_p"} <= cols
    assert float(rows[-1]["t"]) == pytest.approx(5.0)
    assert len(rows) == 251                           # 50 Hz default output rate
    # steady glide before the impulse: the IMU reads ~1 g up, no rotation
    r0 = rows[0]
    sf = [float(r0[f"acc_{a}_p"]) for a in "xyz"]
    assert sum(v * v for v in sf) ** 0.5 == pytest.approx(9.80665, rel=0.01)
    assert abs(float(r0["gyro_z_p"])) < 1e-9
    # the right brake at t = 2 s yaws the payload to the right
    r3 = next(r for r in rows if float(r["t"]) >= 3.0)
    assert float(r3["delta_right"]) == 0.0
    assert max(float(r["gyro_z_p"]) for r in rows) > 0.05


def _one_line_error(p):
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    # argparse prints its usage block (first line "usage:", continuations indented) first
    rest = [ln for i, ln in enumerate(lines)
            if not (ln.startswith("usage:") or (i and ln.startswith(" ")))]
    assert len(rest) == 1, p.stderr
    assert "error" in rest[0].lower()
    return rest[0]


@pytest.mark.parametrize("args, word", [
    (("simulate", "--duration", "nan"), "nan"),
    (("simulate", "--duration", "-5"), "-5"),
    (("simulate", "--vehicle", "no_such_vehicle", "--duration", "1"), "no_such_vehicle"),
    (("simulate", "--maneuver", "loop-the-loop", "--duration", "1"), "loop-the-loop"),
    (("trim", "--airspeed", "inf"), "inf"),
    (("modes", "--vehicle", "missing.yaml"), "missing.yaml"),
])
def test_user_errors_exit_2(args, word, tmp_path):
    p = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr)
    line = _one_line_error(p)
    assert word in line, line
    assert not list(tmp_path.iterdir()), "a failed run must not write output"
