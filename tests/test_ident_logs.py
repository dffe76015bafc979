"""Flight-log input of the diagnosis: the CSV format, and bad logs refused with one clear message."""

from __future__ import annotations

import numpy as np
import pytest

from ppg_sitl.ident.logs import LogError, read_csv, write_csv

N = 400  # 4 s at 100 Hz


def _log(n=N, dt=0.01):
    t = np.arange(n) * dt
    inputs = np.zeros((n, 3))
    inputs[:, 2] = 0.05
    ch = {"gyro_x": np.full(n, 0.01), "gyro_y": np.zeros(n), "gyro_z": np.zeros(n),
          "acc_x": np.full(n, -0.3), "acc_y": np.zeros(n), "acc_z": np.full(n, -9.7),
          "roll": np.full(n, 0.02), "vn": np.full(n, np.nan)}
    ch["vn"][::20] = 9.0
    return t, inputs, ch


def _write(tmp_path, t, inputs, ch, name="log.csv"):
    p = tmp_path / name
    write_csv(p, t, inputs, ch)
    return p


def test_roundtrip_with_sparse_columns(tmp_path):
    t, u, ch = _log()
    log = read_csv(_write(tmp_path, t, u, ch))
    assert log.segments == [(0, N)]
    assert not log.throttle
    assert np.isnan(log.channels["vn"][1]) and log.channels["vn"][0] == 9.0
    assert set(log.present()) == {"gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "roll", "vn"}
    np.testing.assert_allclose(log.inputs, u)


def _csv_text(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def test_missing_columns(tmp_path):
    p = _csv_text(tmp_path, "time_s,brake_left,gyro_x\n0,0,0\n")
    with pytest.raises(LogError, match=r"missing column\(s\) brake_right.*thrust_N or throttle"):
        read_csv(p)


def test_non_monotonic_time(tmp_path):
    t, u, ch = _log()
    t[100] = t[98]
    with pytest.raises(LogError, match=r"time_s is not increasing at line 102"):
        read_csv(_write(tmp_path, t, u, ch))


def test_nan_text_named(tmp_path):
    t, u, ch = _log()
    p = _write(tmp_path, t, u, ch)
    lines = p.read_text().splitlines()
    cells = lines[5].split(",")
    cells[5] = "nan"
    lines[5] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"line 6, column gyro_y: NaN"):
        read_csv(p)


def test_empty_imu_cell_refused(tmp_path):
    t, u, ch = _log()
    ch["acc_z"][50] = np.nan
    with pytest.raises(LogError, match=r"acc_z is empty or NaN at line 52"):
        read_csv(_write(tmp_path, t, u, ch))


def test_degrees_for_radians(tmp_path):
    t, u, ch = _log()
    ch["gyro_x"][200] = 45.0
    with pytest.raises(LogError, match=r"gyro_x reaches 45 at line 202: that is degrees/s"):
        read_csv(_write(tmp_path, t, u, ch))
    t, u, ch = _log()
    ch["roll"][:] = 30.0
    with pytest.raises(LogError, match=r"roll reaches 30 .*that is degrees"):
        read_csv(_write(tmp_path, t, u, ch))


def test_g_for_m_s2(tmp_path):
    t, u, ch = _log()
    for c in ("acc_x", "acc_y", "acc_z"):
        ch[c] = ch[c] / 9.80665
    with pytest.raises(LogError, match=r"that is g, the log needs m/s\^2"):
        read_csv(_write(tmp_path, t, u, ch))


def test_gap_splits_into_segments(tmp_path):
    t, u, ch = _log(n=800)
    t[500:] += 3.0
    log = read_csv(_write(tmp_path, t, u, ch))
    assert log.segments == [(0, 500), (500, 800)]
    assert any("gap of 3.01 s after line 501" in n and "not interpolated" in n for n in log.notes)


def test_negative_brake_and_not_a_number(tmp_path):
    t, u, ch = _log()
    u[10, 1] = -0.1
    with pytest.raises(LogError, match=r"brake deflection is negative at line 12"):
        read_csv(_write(tmp_path, t, u, ch))
    p = _csv_text(tmp_path, "time_s,brake_left,brake_right,thrust_N,gyro_x,gyro_y,gyro_z,acc_x,acc_y,acc_z\n"
                            "0,0,0,0,0,0,0,0,0,abc\n")
    with pytest.raises(LogError, match=r"line 2, column acc_z: not a number: 'abc'"):
        read_csv(p)
