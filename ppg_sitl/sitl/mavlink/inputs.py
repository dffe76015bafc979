"""Actuator inputs from outside the vehicle: RC, joystick, external autopilot.

Channel map (RC_CHANNELS_OVERRIDE, PWM µs; channels chosen by RC_MAP_*):

========  =========================  ===========================================
channel   stick                      effect
========  =========================  ===========================================
RC1       roll  (RC_MAP_ROLL)        differential brake: right of trim pulls the
                                     right brake, left of trim the left brake
RC2       pitch (RC_MAP_PITCH)       symmetric brake: stick back (above trim)
                                     pulls both brakes; forward of trim = none
RC3       throttle (RC_MAP_THR)      thrust, RC3_MIN → 0 .. RC3_MAX → 1
========  =========================  ===========================================

MANUAL_CONTROL (QGC joystick, -1000..1000): y (roll, right +) is the
differential brake, x (pitch, forward +) negative is the symmetric brake,
z (0..1000) is throttle.  brake_left = sym + max(0, -diff), brake_right =
sym + max(0, diff), each clipped to 0..1.

External autopilot outputs: SERVO_OUTPUT_RAW (PWM, channel n has the function
SERVOn_FUNCTION: 0 none, 1 left brake, 2 right brake, 3 throttle; command =
(pwm - SERVOn_TRIM) / (SERVOn_MAX - SERVOn_TRIM), clipped to 0..1, reversed
by SERVOn_REVERSED) and HIL_ACTUATOR_CONTROLS (controls[n-1] for the same
functions, normalised 0..1; -1..0 reads as 0).  A PWM of 0 or 65535 means
"channel unused"; a PWM outside 500..2500, a NaN or a normalised value outside
-1..1 rejects the whole message (counted in ``rejected``).

Priority: external autopilot outputs (while fresher than SERVO_TIMEOUT), then
RC/joystick (while fresher than RC_FS_TIMEOUT), then the default trim (brakes
0, throttle 0).  When a source that was active goes silent, the failsafe
(trim) takes over and an event is reported.  Given a wall clock, a source is
silent only when the timeout has passed both in simulated and in wall-clock
time (as the GCS link, see gcs_link.py): at ``--speedup 20`` a GCS resending
RC overrides once a (wall) second keeps control.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

FUNC_NONE, FUNC_BRAKE_LEFT, FUNC_BRAKE_RIGHT, FUNC_THROTTLE = 0, 1, 2, 3
N_SERVO = 8
N_RC = 8


@dataclass
class ActuatorCommand:
    brake_left: float = 0.0
    brake_right: float = 0.0
    throttle: float = 0.0
    source: str = "trim"


TRIM = ActuatorCommand()


def _clip01(x: float) -> float:
    return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


@dataclass
class RcChannelCfg:
    min: float = 1000.0
    max: float = 2000.0
    trim: float = 1500.0
    reversed: bool = False

    def centred(self, pwm: float) -> float:
        """-1..1 about trim."""
        if pwm >= self.trim:
            span = self.max - self.trim
            v = (pwm - self.trim) / span if span > 0 else 0.0
        else:
            span = self.trim - self.min
            v = (pwm - self.trim) / span if span > 0 else 0.0
        v = max(-1.0, min(1.0, v))
        return -v if self.reversed else v

    def unit(self, pwm: float) -> float:
        """0..1 from min to max."""
        span = self.max - self.min
        v = _clip01((pwm - self.min) / span) if span > 0 else 0.0
        return 1.0 - v if self.reversed else v


@dataclass
class ServoCfg:
    function: int = FUNC_NONE
    min: float = 1000.0
    max: float = 2000.0
    trim: float = 1000.0
    reversed: bool = False

    def command(self, pwm: float) -> float:
        span = self.max - self.trim
        v = _clip01((pwm - self.trim) / span) if span > 0 else 0.0
        return 1.0 - v if self.reversed else v

    def pwm(self, cmd: float) -> int:
        c = 1.0 - cmd if self.reversed else cmd
        return int(round(self.trim + c * (self.max - self.trim)))


def _default_servos() -> list[ServoCfg]:
    s = [ServoCfg() for _ in range(N_SERVO)]
    s[0].function, s[1].function, s[2].function = FUNC_BRAKE_LEFT, FUNC_BRAKE_RIGHT, FUNC_THROTTLE
    return s


def _default_rc() -> list[RcChannelCfg]:
    rc = [RcChannelCfg() for _ in range(N_RC)]
    rc[2].trim = 1000.0  # throttle
    return rc


@dataclass
class InputConfig:
    rc: list[RcChannelCfg] = field(default_factory=_default_rc)
    servo: list[ServoCfg] = field(default_factory=_default_servos)
    map_roll: int = 1
    map_pitch: int = 2
    map_throttle: int = 3
    rc_timeout_s: float = 1.0
    servo_timeout_s: float = 0.5
    rc_fail: bool = False  #: SIM_RC_FAIL: every RC input is lost


class InputMixer:
    """Collects RC/joystick/servo inputs and returns the actuator command to apply."""

    def __init__(self, cfg: InputConfig | None = None, event: Callable[[str, int], None] | None = None):
        self.cfg = cfg or InputConfig()
        self.event = event or (lambda text, severity: None)
        self.rc_pwm = [0] * 18  #: last RC_CHANNELS_OVERRIDE values (0 = none)
        self.rc_cmd: ActuatorCommand | None = None
        self.rc_time = -math.inf
        self.rc_wall = -math.inf
        self.wall: float | None = None  #: the wall clock at the present input/step (None: sim time only)
        self.ext_cmd: ActuatorCommand | None = None
        self.ext_time = -math.inf
        self.ext_wall = -math.inf
        self.rejected = 0
        self.accepted = 0
        self._active = "trim"

    # -- RC ---------------------------------------------------------------
    def rc_override(self, t: float, msg) -> bool:
        vals = []
        for i in range(18):
            v = getattr(msg, f"chan{i + 1}_raw", 0)
            vals.append(v)
        for i, v in enumerate(vals):
            if v in (0, 65535) or (i >= 8 and v == 65534):
                continue  # released / ignored
            if not 500 <= v <= 2500:
                self.rejected += 1
                return False
        for i, v in enumerate(vals):
            if v == 0 or (i >= 8 and v == 65534):
                self.rc_pwm[i] = 0
            elif v != 65535:
                self.rc_pwm[i] = v
        return self._rc_from_pwm(t)

    def _rc_from_pwm(self, t: float) -> bool:
        if self.cfg.rc_fail:
            return False
        c = self.cfg

        def chan(n):
            if 1 <= n <= len(self.rc_pwm) and self.rc_pwm[n - 1]:
                return self.rc_pwm[n - 1], c.rc[n - 1] if n <= len(c.rc) else RcChannelCfg()
            return None, None

        pr, cr = chan(c.map_roll)
        pp, cp = chan(c.map_pitch)
        pt, ct = chan(c.map_throttle)
        if pr is None and pp is None and pt is None:
            return False
        diff = cr.centred(pr) if pr is not None else 0.0
        sym = max(0.0, cp.centred(pp)) if pp is not None else 0.0
        thr = ct.unit(pt) if pt is not None else 0.0
        self._set_rc(t, sym, diff, thr, "rc")
        return True

    def manual_control(self, t: float, msg) -> bool:
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        if not (-1000 <= x <= 1000 and -1000 <= y <= 1000 and -1000 <= z <= 1000):
            self.rejected += 1
            return False
        if self.cfg.rc_fail:
            return False
        self._set_rc(t, max(0.0, -x / 1000.0), y / 1000.0, max(0.0, z / 1000.0), "joystick")
        return True

    def _set_rc(self, t, sym, diff, thr, source):
        self.rc_cmd = ActuatorCommand(_clip01(sym + max(0.0, -diff)), _clip01(sym + max(0.0, diff)),
                                      _clip01(thr), source)
        self.rc_time = t
        self.rc_wall = self.wall if self.wall is not None else -math.inf
        self.accepted += 1

    # -- external autopilot ------------------------------------------------
    def servo_output_raw(self, t: float, msg) -> bool:
        vals = [getattr(msg, f"servo{i + 1}_raw", 0) for i in range(16)]
        out = {}
        for i, pwm in enumerate(vals[:N_SERVO]):
            if pwm in (0, 65535):
                continue
            if not 500 <= pwm <= 2500:
                self.rejected += 1
                return False
            s = self.cfg.servo[i]
            if s.function != FUNC_NONE:
                out[s.function] = s.command(pwm)
        return self._set_ext(t, out, "servo")

    def hil_actuator_controls(self, t: float, msg) -> bool:
        controls = list(msg.controls)
        for v in controls:
            if not (isinstance(v, float | int) and math.isfinite(v) and -1.0 <= v <= 1.0):
                self.rejected += 1
                return False
        out = {}
        for i in range(min(N_SERVO, len(controls))):
            f = self.cfg.servo[i].function
            if f != FUNC_NONE:
                out[f] = _clip01(float(controls[i]))
        return self._set_ext(t, out, "hil")

    def _set_ext(self, t, out: dict, source: str) -> bool:
        if not out:
            self.rejected += 1
            return False
        prev = self.ext_cmd or TRIM
        self.ext_cmd = ActuatorCommand(out.get(FUNC_BRAKE_LEFT, prev.brake_left),
                                       out.get(FUNC_BRAKE_RIGHT, prev.brake_right),
                                       out.get(FUNC_THROTTLE, prev.throttle), source)
        self.ext_time = t
        self.ext_wall = self.wall if self.wall is not None else -math.inf
        self.accepted += 1
        return True

    # -- selection ---------------------------------------------------------
    def _fresh(self, t: float, t_in: float, wall_in: float, timeout: float) -> bool:
        if t - t_in <= timeout:
            return True
        return self.wall is not None and self.wall - wall_in <= timeout

    def command(self, t: float) -> ActuatorCommand:
        c = self.cfg
        if self.ext_cmd is not None and self._fresh(t, self.ext_time, self.ext_wall, c.servo_timeout_s):
            cmd = self.ext_cmd
        elif (self.rc_cmd is not None and not c.rc_fail
              and self._fresh(t, self.rc_time, self.rc_wall, c.rc_timeout_s)):
            cmd = self.rc_cmd
        else:
            cmd = TRIM
        if cmd.source != self._active:
            self._transition(self._active, cmd.source)
            self._active = cmd.source
        return cmd

    @property
    def active_source(self) -> str:
        """Who commands the actuators: "servo", "hil", "rc", "joystick" or "trim"."""
        return self._active

    @property
    def rc_active(self) -> bool:
        return self._active in ("rc", "joystick")

    def _transition(self, old: str, new: str) -> None:
        if new == "trim" and old in ("rc", "joystick"):
            why = "SIM_RC_FAIL" if self.cfg.rc_fail else f"no input for {self.cfg.rc_timeout_s:g} s"
            self.event(f"RC lost ({why}): failsafe brakes neutral, throttle 0", 2)
        elif new == "trim" and old in ("servo", "hil"):
            self.event(f"Autopilot outputs lost ({old}): failsafe brakes neutral, throttle 0", 2)
        elif new in ("rc", "joystick"):
            self.event(f"Manual control via {new}", 6)
        elif new in ("servo", "hil"):
            self.event(f"External autopilot outputs ({new}) in control", 6)
        elif new == "trim" and old != "trim":
            self.event("Actuators at trim", 6)
