"""MAVLink telemetry logs (.tlog, as ``ppg-sitl run`` or MAVProxy writes them) as a :class:`Log`.

The IMU messages set the time base: HIGHRES_IMU, else SCALED_IMU (mg, mrad/s), else
RAW_IMU (read as SCALED_IMU: ArduPilot's SITL scales it so).  The other messages are
placed on the IMU row at or just after their own time and left empty elsewhere:

* ATTITUDE: roll, pitch, yaw (rad)
* GLOBAL_POSITION_INT: vn, ve, vd (cm/s), and north_m, east_m, down_m from lat/lon/alt
  about the first fix (flat earth)
* GPS_RAW_INT: position, when no GLOBAL_POSITION_INT came
* VFR_HUD: airspeed (its time: the latest timestamped message before it, plus the tlog
  stamps' step since that message)
* SERVO_OUTPUT_RAW: the inputs (channel functions 1 left brake, 2 right brake, 3 throttle as
  ``ppg-sitl run`` sets them, ``(pwm - trim) / (max - trim)`` with trim 1000, max 2000),
  interpolated linearly between messages (each report is the command output at its ``time_usec``),
  each row taking the brake commands at the midpoint to the next row (the replay holds a row's
  inputs until the next) and the throttle at the row's own time (the replay applies the motor's
  spool lag at the end of the row's interval, half a row ahead of the mid-interval value: taking
  the throttle at the midpoint made a nominal 10 Hz tlog fit a motor lag of 0.042 +- 0.004 s);
  brake commands are scaled by the vehicle's ``brakes.max_deflection`` and replayed through its
  servo slew rate.  The reports' median interval is :attr:`Log.input_interval_s` (0.25 s, 4 Hz,
  by default in ``ppg-sitl run``): the commands between two
  reports are not in the log, so the diagnosis resolves no input lag shorter than that
  (SET_MESSAGE_INTERVAL for SERVO_OUTPUT_RAW at the control rate, 50 Hz, is what resolves one).

Stated noise (:attr:`Log.noise`, a floor under the replay's white-noise estimate):
ATTITUDE and GLOBAL_POSITION_INT are the autopilot's filter outputs, whose errors are slow
(a nominal ``ppg-sitl run``: position 0.23 m RMS off the truth, autocorrelation 0.6 at 2.5 s;
roll/pitch 1.5-2.9 mrad), so their second differences understate them ~10-40 times.  Each is
given what the log says of its accuracy: ESTIMATOR_STATUS pos_horiz_accuracy / pos_vert_accuracy
when present, else GPS_RAW_INT h_acc (eph) per horizontal axis / sqrt 2 and vel_acc (the
bundled EKF weights a fix so), each at least the bundled EKF's own figure (EK_GPS_P_NSE 0.3 m,
EK_BARO_NSE 0.5 m for down, EK_GPS_V_NSE 0.15 m/s); the attitude, which no message of a tlog
states, gets a documented conservative floor (ATTITUDE_FLOOR_RAD).

Times come from the messages' own ``time_usec`` / ``time_boot_ms`` (simulated time), not
from the tlog's wall-clock stamps.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ppg_sitl.ident.logs import Log, LogError, validate

SERVO_TRIM, SERVO_MAX = 1000.0, 2000.0
SERVO_LEFT, SERVO_RIGHT, SERVO_THROTTLE = 1, 2, 3  # servoN_raw
EARTH_R_M = 6378137.0

#: stated noise floors of the filter outputs (the bundled EKF's defaults: EK_GPS_P_NSE, EK_BARO_NSE,
#: EK_GPS_V_NSE), m and m/s
POS_H_FLOOR_M, POS_V_FLOOR_M, VEL_FLOOR_M_S = 0.3, 0.5, 0.15
#: attitude estimate error floor when the tlog states none (roll/pitch estimate 1.5-2.9 mrad RMS
#: off the truth on a nominal `ppg-sitl run`, slow; yaw, from the magnetometer, looser), rad
ATTITUDE_FLOOR_RAD = {"roll": 3e-3, "pitch": 3e-3, "yaw": 1e-2}


def _acc(values, scale, unknown) -> float | None:
    """Median of the reported accuracies (0 and the unknown marker left out), scaled; None."""
    v = [x * scale for x in values if 0 < x < unknown]
    return float(np.median(v)) if v else None


def stated_noise(gps_acc, est_acc, have_att: bool) -> dict[str, float]:
    """Per-channel stated noise of the filter outputs (see the module doc).  gps_acc: rows of
    (h_acc mm, v_acc mm, vel_acc mm/s, eph cm, epv cm); est_acc: rows of ESTIMATOR_STATUS
    (pos_horiz_accuracy m, pos_vert_accuracy m)."""
    h = _acc([r[0] for r in gps_acc], 1e-3, 2**32 - 1) or _acc([r[3] for r in gps_acc], 1e-2, 65535)
    vel = _acc([r[2] for r in gps_acc], 1e-3, 2**32 - 1)
    eh = _acc([r[0] for r in est_acc], 1.0, math.inf)
    ev = _acc([r[1] for r in est_acc], 1.0, math.inf)
    sh = eh / math.sqrt(2.0) if eh else (h / math.sqrt(2.0) if h else 0.0)
    out = {"north_m": max(sh, POS_H_FLOOR_M), "east_m": max(sh, POS_H_FLOOR_M),
           "down_m": max(ev or 0.0, POS_V_FLOOR_M)}
    for c in ("vn", "ve", "vd"):
        out[c] = max(vel or 0.0, VEL_FLOOR_M_S)
    if have_att:
        out.update(ATTITUDE_FLOOR_RAD)
    return out


def _servo(pwm: float) -> float:
    if pwm <= 0:
        return 0.0
    return min(max((pwm - SERVO_TRIM) / (SERVO_MAX - SERVO_TRIM), 0.0), 1.0)


#: the first IMU row carries no other message (see read_tlog)
FIRST_ROW_IMU_ONLY = True
#: the longest tlog-stamp step an untimed message is placed by after the last timed one, s
UNTIMED_MAX_S = 1.0
#: SERVO_OUTPUT_RAW between its messages: interpolated linearly (the autopilot's commands change
#: between the reports; holding each report until the next delays the inputs by half a period)
SERVO_INTERPOLATE = True
#: the throttle of a row is the command at the row's time (the brakes: at the midpoint to the next)
THROTTLE_AT_ROW_TIME = True
#: servo reports denser than the IMU rows give the replay several inputs a row (Log.inputs_fine):
#: one input held over a 10 Hz row passed the 2.84 Hz roll mode of a relative-roll overlay at 0.87
#: of its amplitude (SERVO_OUTPUT_RAW at 50 Hz beside HIGHRES_IMU at 10 Hz: k_roll 1409 +- 32
#: against 1500; with 5 inputs a row 1490 +- 27)
SERVO_SUBSAMPLE = True
SUBSAMPLE_MAX = 20


def _untimed(last_t: float, last_stamp, m) -> float:
    """Time of a message without its own (VFR_HUD): the last timed message's time plus the tlog
    stamps' step since it, when that is short and forward (a report made a little after the last
    timed one, as ``ppg-sitl run`` writes VFR_HUD beside SERVO_OUTPUT_RAW), else that time."""
    stamp = getattr(m, "_timestamp", None)
    if last_stamp is None or stamp is None:
        return last_t
    d = float(stamp) - float(last_stamp)
    return last_t + d if 0.0 <= d <= UNTIMED_MAX_S else last_t


def read_tlog(path: str | Path, vehicle=None) -> Log:
    from pymavlink import mavutil

    path = Path(path)
    src = path.name
    if not path.is_file():
        raise LogError(f"{path}: file not found")
    try:
        mav = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    except Exception as exc:  # pragma: no cover - pymavlink's own errors
        raise LogError(f"{src}: not readable as a tlog: {exc}") from None
    imu = {"HIGHRES_IMU": [], "SCALED_IMU": [], "RAW_IMU": []}
    att, gpi, gps, hud, servo = [], [], [], [], []
    gps_acc, est_acc = [], []
    last_t = last_stamp = None
    count = 0
    while True:
        try:
            m = mav.recv_match(blocking=False)
        except Exception as exc:
            raise LogError(f"{src}: unreadable MAVLink data after message {count}: {exc}") from None
        if m is None:
            break
        count += 1
        typ = m.get_type()
        if typ == "BAD_DATA":
            continue
        t = None
        if hasattr(m, "time_usec"):
            t = m.time_usec * 1e-6
        elif hasattr(m, "time_boot_ms"):
            # through microseconds, as time_usec: ms * 1e-3 is up to an ulp above the same instant
            # in us * 1e-6 (on 411 of 901 rows of a 90 s run), which placed the ATTITUDE and
            # GLOBAL_POSITION_INT of an IMU row's instant one row late (overwriting the next)
            t = (m.time_boot_ms * 1000) * 1e-6
        if typ == "HIGHRES_IMU":
            imu[typ].append((t, m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc, count))
        elif typ in ("SCALED_IMU", "RAW_IMU"):
            imu[typ].append((t, m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3, m.xacc * 9.80665e-3,
                             m.yacc * 9.80665e-3, m.zacc * 9.80665e-3, count))
        elif typ == "ATTITUDE":
            att.append((t, m.roll, m.pitch, m.yaw))
        elif typ == "GLOBAL_POSITION_INT":
            gpi.append((t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2))
        elif typ == "GPS_RAW_INT":
            if m.fix_type >= 3:
                gps.append((t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3))
                gps_acc.append((getattr(m, "h_acc", 0), getattr(m, "v_acc", 0),
                                getattr(m, "vel_acc", 0), m.eph, m.epv))
        elif typ == "ESTIMATOR_STATUS":
            est_acc.append((m.pos_horiz_accuracy, m.pos_vert_accuracy))
        elif typ == "VFR_HUD":
            if last_t is not None:
                hud.append((_untimed(last_t, last_stamp, m), m.airspeed))
        elif typ == "SERVO_OUTPUT_RAW":
            servo.append((t, _servo(m.servo1_raw), _servo(m.servo2_raw), _servo(m.servo3_raw), count))
        if t is not None:
            last_t, last_stamp = t, getattr(m, "_timestamp", None)
    kind = next((k for k in ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU") if imu[k]), None)
    if kind is None:
        raise LogError(f"{src}: no HIGHRES_IMU, SCALED_IMU or RAW_IMU message: the IMU is required")
    if not servo:
        raise LogError(f"{src}: no SERVO_OUTPUT_RAW message: the inputs are required")
    I = np.array(imu[kind], float)
    # time bases restart (a reboot): keep the messages in log order, require increasing time
    d = np.diff(I[:, 0])
    bad = np.nonzero(d <= 0)[0]
    if len(bad):
        # duplicates of one sample (two links) are dropped; a step back is an error
        keep = np.concatenate([[True], d > 0])
        back = np.nonzero(d < 0)[0]
        if len(back):
            k = int(back[0]) + 1
            raise LogError(f"{src}: {kind} time goes back at message {int(I[k, 7])}: "
                           f"{I[k, 0]:.6f} s after {I[k - 1, 0]:.6f} s")
        I = I[keep]
    t = I[:, 0]
    n = len(t)

    def place(rows, cols):
        out = [np.full(n, np.nan) for _ in cols]
        if not rows:
            return out
        R = np.array(rows, float)
        idx = np.searchsorted(t, R[:, 0], side="left")
        ok = idx < n
        for j, c in enumerate(cols):
            out[j][idx[ok]] = R[ok, c]
        return out

    if FIRST_ROW_IMU_ONLY and n > 1:
        # nothing but the IMU on the first row: a simulator's first reports precede its first
        # step (`ppg-sitl run`: GLOBAL_POSITION_INT still shows the still-air trim velocity when
        # a wind is set by a parameter at start; that one sample pulled the fitted wind ~0.1 m/s
        # towards zero)
        for rows in (att, gpi, gps, hud):
            rows[:] = [r for r in rows if r[0] > t[0]]
    ch = {}
    ch["gyro_x"], ch["gyro_y"], ch["gyro_z"] = I[:, 1], I[:, 2], I[:, 3]
    ch["acc_x"], ch["acc_y"], ch["acc_z"] = I[:, 4], I[:, 5], I[:, 6]
    if att:
        ch["roll"], ch["pitch"], ch["yaw"] = place(att, (1, 2, 3))
    alt0 = 1000.0
    pos_src = gpi if gpi else gps
    if pos_src:
        P = np.array(pos_src, float)
        lat0, lon0, alt0 = P[0, 1], P[0, 2], P[0, 3]
        rows = [(r[0], math.radians(r[1] - lat0) * EARTH_R_M,
                 math.radians(r[2] - lon0) * EARTH_R_M * math.cos(math.radians(lat0)), -(r[3] - alt0))
                for r in P]
        ch["north_m"], ch["east_m"], ch["down_m"] = place(rows, (1, 2, 3))
    if gpi:
        ch["vn"], ch["ve"], ch["vd"] = place(gpi, (4, 5, 6))
    if hud:
        (ch["airspeed"],) = place(hud, (1,))
    S = np.array(servo, float)
    j = np.searchsorted(S[:, 0], t, side="right") - 1
    if np.any(j < 0):
        first = int(np.nonzero(j >= 0)[0][0]) if np.any(j >= 0) else n
        if first >= n:
            raise LogError(f"{src}: SERVO_OUTPUT_RAW starts after the last IMU sample")
        t, I = t[first:], I[first:]
        ch = {k: v[first:] for k, v in ch.items()}
        j = j[first:]
        n = len(t)
    max_defl = vehicle.brakes.max_deflection if vehicle is not None else 0.25
    if SERVO_INTERPOLATE and len(S) > 1:
        St = S[:, 0]
        keep = np.concatenate([np.diff(St) > 0, [True]])  # (a repeated time: the later report)
        # the replay holds row i's inputs until row i+1 (ppg_sitl.ident.kernel): the commands at
        # the interval's midpoint, not at its start (half a row behind: 0.05 s at 10 Hz doubled the
        # yaw-rate misfit of a nominal `ppg-sitl run` tlog, 0.0073 -> 0.015 rad/s RMS vs truth)
        mid = np.append(0.5 * (t[1:] + t[:-1]), t[-1] + 0.5 * (t[-1] - t[-2]) if n > 1 else t[-1])
        # the throttle at the row's own time: the replay's spool lag state is the one at the end of
        # the row's interval (ppg_sitl.model.loop), so a throttle at the midpoint ran the modelled
        # thrust half a row ahead (a nominal run tlog: motor_tau_s 0.042 +- 0.004 s fitted)
        when = (mid, mid, t) if THROTTLE_AT_ROW_TIME else (mid, mid, mid)
        u = [np.interp(w, St[keep], S[keep, c]) for w, c in zip(when, (1, 2, 3))]
        # the nearest report at the same times: a second reconstruction, as plausible, whose
        # difference from the linear one is about the linear one's own error (see Log.inputs_alt)
        Sk, Tk = S[keep], St[keep]
        alt = []
        for w, c in zip(when, (1, 2, 3)):
            i = np.clip(np.searchsorted(Tk, w), 1, len(Tk) - 1)
            near = np.where(np.abs(Tk[i] - w) < np.abs(Tk[i - 1] - w), i, i - 1)
            alt.append(Sk[near, c])
    else:
        u = [S[j, c] for c in (1, 2, 3)]
        alt = None
    ds = np.diff(np.unique(S[:, 0]))
    input_dt = float(np.median(ds)) if len(ds) else 0.0
    inputs = np.column_stack([u[2], u[0] * max_defl, u[1] * max_defl])
    log = validate(t - t[0], inputs, True, ch, src, lambda i: f"{kind} message {int(I[i, 7])}")
    if alt is not None and input_dt > 1.01 * log.dt:  # (reports sparser than the rows)
        log.inputs_alt = np.column_stack([alt[2], alt[0] * max_defl, alt[1] * max_defl])
    log.alt0_m = float(alt0)
    log.brake_rate = float(vehicle.brakes.rate_per_s) if vehicle is not None else 1.0
    log.source = src
    log.input_interval_s = input_dt
    log.input_source = "SERVO_OUTPUT_RAW"
    log.noise = {c: v for c, v in stated_noise(gps_acc, est_acc, bool(att)).items() if c in ch}
    log.imu_source = kind  # (the IMU message the rows are: named by the diagnosis's notes)
    if SERVO_SUBSAMPLE and SERVO_INTERPOLATE and input_dt > 0 and log.dt >= 1.5 * input_dt:
        # servo reports denser than the IMU rows: the replay takes k inputs a row (Log.inputs_fine),
        # the brakes at each part's midpoint, the throttle at its start (as the rows' own, above)
        k = min(int(round(log.dt / input_dt)), SUBSAMPLE_MAX)
        span = np.minimum(np.append(np.diff(t), log.dt), 1.5 * log.dt)
        start = (t[:, None] + span[:, None] * (np.arange(k)[None, :] / k)).ravel()
        part_mid = start + np.repeat(span, k) * (0.5 / k)
        when = (part_mid, part_mid, start if THROTTLE_AT_ROW_TIME else part_mid)
        uf = [np.interp(w, St[keep], S[keep, c]) for w, c in zip(when, (1, 2, 3))]
        log.inputs_fine = np.column_stack([uf[2], uf[0] * max_defl, uf[1] * max_defl])
        log.input_sub = k
    return log
