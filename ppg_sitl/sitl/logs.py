"""The vehicle's logs: the telemetry log (.tlog) and the truth CSV, and their names.

Both go to ``log_dir`` as ``ppg-sitl-YYYYmmdd-HHMMSS-iN.tlog`` and
``...-truth.csv`` (a -2, -3 ... suffix rather than overwrite).  The .tlog holds
every packet sent and received (MAVProxy's format: a big-endian microsecond
timestamp before each packet); the truth CSV one row per physics step, the IMU's
biases (``IMU_BIAS_COLUMNS``) beside the true state.  A log
that cannot be written (a full disk) is closed and reported once: the vehicle
flies on without it.
"""

from __future__ import annotations

import csv
import logging
import time
from pathlib import Path

from ppg_sitl.sitl.mavlink.endpoint import TlogWriter

log = logging.getLogger("ppg_sitl.sitl.process")

TRUTH_COLUMNS = ["t", "pos_ned_0", "pos_ned_1", "pos_ned_2", "vel_ned_0", "vel_ned_1", "vel_ned_2",
                 "q_p_0", "q_p_1", "q_p_2", "q_p_3", "euler_p_0", "euler_p_1", "euler_p_2",
                 "omega_p_0", "omega_p_1", "omega_p_2", "airspeed_m_s", "alpha_c", "beta_c",
                 "theta_pc", "psi_pc", "alt_msl_m", "delta_left", "delta_right", "thrust_N",
                 "wind_ned_0", "wind_ned_1", "wind_ned_2"]
#: the IMU's biases as the sensors apply them (IMU axes; the seed's turn-on draw, plus an
#: overlay's fixed biases, or what the SIM_GYR_BIAS_* / SIM_ACC_BIAS_* parameters set), named
#: as the diagnosis's imu_bias parameters: the truth a fitted ``imu_bias`` is compared with
IMU_BIAS_COLUMNS = ["gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "acc_bias_x", "acc_bias_y", "acc_bias_z"]
TRUTH_COLUMNS = TRUTH_COLUMNS + IMU_BIAS_COLUMNS

#: (Truth attribute, index or None) of each TRUTH_COLUMNS entry after "t": "q_p_2" is q_p[2]
_TRUTH_FIELDS = [(c[:-2], int(c[-1])) if c[-2:] in ("_0", "_1", "_2", "_3") else (c, None)
                 for c in TRUTH_COLUMNS[1:-len(IMU_BIAS_COLUMNS)]]


def log_base(logdir: Path, instance: int) -> str:
    """``ppg-sitl-YYYYmmdd-HHMMSS-iN``, with a -2, -3... suffix rather than overwrite a log."""
    base = f"ppg-sitl-{time.strftime('%Y%m%d-%H%M%S')}-i{instance}"
    name, n = base, 1
    while (logdir / f"{name}.tlog").exists() or (logdir / f"{name}-truth.csv").exists():
        n += 1
        name = f"{base}-{n}"
    return name


class FlightLogs:
    """The .tlog (``tlog``, None without one) and the truth CSV of one vehicle.

    ``on_failure(text)`` is told once when a log stops (the process sends it as STATUSTEXT)."""

    def __init__(self, log_dir: str, instance: int, tlog: bool, truth_log: bool, on_failure=None):
        logdir = Path(log_dir)
        base = log_base(logdir, instance)
        self.on_failure = on_failure
        self.tlog: TlogWriter | None = TlogWriter(logdir / f"{base}.tlog") if tlog else None
        self.truth_log_path: Path | None = None
        self._truth_file = None
        self._truth_csv = None
        if truth_log:
            self.truth_log_path = logdir / f"{base}-truth.csv"
            self._truth_file = open(self.truth_log_path, "w", newline="")  # noqa: SIM115
            self._truth_csv = csv.writer(self._truth_file)
            self._truth_csv.writerow(TRUTH_COLUMNS)

    @property
    def truth_logging(self) -> bool:
        return self._truth_csv is not None

    def packet(self, timestamp_us: int, buf: bytes) -> None:
        """Log one packet sent or received."""
        try:
            self.tlog.write(timestamp_us, buf)
        except (OSError, ValueError) as exc:  # a full disk, a closed file: the vehicle flies on
            self._tlog_failed(exc)

    def flush(self, now_mono: float) -> None:
        """Flush the .tlog if its interval is up (twice a wall second)."""
        if self.tlog is not None:
            try:
                self.tlog.maybe_flush(now_mono)
            except (OSError, ValueError) as exc:
                self._tlog_failed(exc)

    def _tlog_failed(self, exc: Exception) -> None:
        tlog, self.tlog = self.tlog, None
        log.error("telemetry log %s failed: %s; no more logging", tlog.path, exc)
        try:
            tlog.close()
        except (OSError, ValueError):
            pass
        if self.on_failure is not None:
            self.on_failure(f"Telemetry log stopped: {exc}"[:200])

    def truth(self, tr, sensors=None) -> None:
        """One row of the truth CSV (``sensors``: the sensor suite whose biases are logged; None:
        those columns empty)."""
        row = [f"{tr.t:.4f}"]
        for attr, i in _TRUTH_FIELDS:
            v = getattr(tr, attr)
            row.append(f"{float(v if i is None else v[i]):.6g}")
        gb, ab = getattr(sensors, "gyro_bias", None), getattr(sensors, "accel_bias", None)
        for b in (gb, ab):
            row.extend(["", "", ""] if b is None else [f"{float(x):.6g}" for x in b])
        try:
            self._truth_csv.writerow(row)
        except (OSError, ValueError) as exc:
            log.error("truth log %s failed: %s; no more truth logging", self.truth_log_path, exc)
            self._close_truth()
            if self.on_failure is not None:
                self.on_failure(f"Truth log stopped: {exc}"[:200])

    def _close_truth(self) -> None:
        f, self._truth_file, self._truth_csv = self._truth_file, None, None
        if f is not None:
            try:
                f.close()
            except (OSError, ValueError):
                pass

    def close(self) -> None:
        if self.tlog is not None:
            try:
                self.tlog.close()
            except (OSError, ValueError) as exc:
                log.error("telemetry log %s: %s", self.tlog.path, exc)
        self._close_truth()
