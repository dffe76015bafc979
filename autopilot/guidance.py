"""Lateral and vertical guidance: tracks, loiter circles, the glide landing.

Path following is an L1 law (after Park, Deyst & How 2004): the vehicle aims
at the point of the track L1 ahead of it, L1 = period * damping * V_g / pi;
the course wanted is the bearing of that point, and the heading loop turns the
vehicle at a rate proportional to the bearing error eta (to first order the
L1 lateral acceleration 2 V_g^2 sin(eta) / L1).  Far off the track (more than
L1 / sqrt 2) it intercepts the track at 45 degrees (XT_INTERCEPT_RAD).
The controller holds a heading, so the course wanted is turned into a heading by the wind triangle (crab): with
airspeed V_a and the wind W, heading = course - asin(W_cross / V_a), W_cross
the wind component to the right of the course.  Loiter circles: captured from
outside along a capture line, fixed when the capture begins: from where the
vehicle is to its tangent point, flown as an L1 track (a cross gust is flown
back onto the line, not carried to a new tangent line), the turn begun
LOITER_CAPTURE_S before the tangent point; on the circle a vector field, the tangent plus
atan(radial error / L1) inwards, a slow integral of the radial error, and a
course-rate feed-forward V_g / R with V_g the wind triangle's ground speed
along the tangent from a low-passed airspeed (as a heading rate: times
d(heading)/d(course) of the wind triangle), the course led by LOITER_LAG_S of it.

Wind near or above the airspeed: when the air cannot carry the vehicle along
the course (|W_cross| >= V_a, or the ground speed along the course would be
<= WIND_MIN_GS), guidance holds the nose into the wind (the least drift),
and :attr:`Guidance.wind_warning` says so (the autopilot sends it as a
STATUSTEXT).

Landing (NAV_LAND, LAND mode): a powered-off glide into the wind.  Phases:
``descend`` (to the loiter over the landing point at the height the landing
began at, then circling down to LAND_APP_ALT above the ground; the motor works
only to hold that height), ``downwind`` (out to a
point LAND_FINAL_M beyond the glide distance downwind of the target, at
that height), ``final`` (the track from there through the target, into the
wind; the motor is cut when the distance left equals the glide distance,
height * ground speed / LAND_SINK), ``flare``/``landed``.  The touchdown
point against the target is reported by the autopilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control import Setpoint, wrap_pi
from autopilot.mission import Target

TWO_PI = 2.0 * math.pi
MIN_FLYING_AIRSPEED = 3.0  #: below this (on the ground, a bad estimate) use CRUISE_SPD, no wind warning
XT_INTERCEPT_RAD = math.radians(45.0)  #: steepest approach to a track from far off it
LOITER_LAG_S = 0.5  #: s: the heading loop's lag behind a steadily turning reference (in-process
#: 60 m loiters, worst point calm / 4 m/s wind: 1.1 s 3.5 / 14 %, 0.7 s 3.9 / 10 %, 0.5 s 4.1 / 7.6 %)
LOITER_KI = 0.05  #: 1/s: the radial-error integral builds up in ~20 s
AIRSPEED_TAU_S = 5.0  #: s: low-pass of the airspeed in the loiter's feed-forward
LOITER_CAPTURE_S = 2.5  #: s: the turn onto a circle begins this long before the tangent point
CAPTURE_ALIGN_RAD = math.radians(20.0)  #: the capture line is fixed once the heading is this near it


@dataclass
class GuidanceParams:
    cruise_speed_m_s: float = 8.0  #: forward speed held in the automatic modes
    l1_period_s: float = 30.0
    l1_damping: float = 0.75
    wind_min_gs_m_s: float = 1.0  #: below this ground speed along the course: hold into the wind
    wind_warn_ratio: float = 0.8  #: warn when wind / airspeed exceeds this
    land_app_alt_m: float = 30.0  #: height of the final approach above the ground
    land_sink_m_s: float = 1.9  #: motor-off sink rate for the glide computation
    land_final_m: float = 150.0  #: straight final before the motor cut
    land_speed_m_s: float = 0.0  #: forward speed on the glide (0 = cruise speed)


@dataclass
class GuidanceStatus:
    """What NAV_CONTROLLER_OUTPUT and the reports show."""

    course_sp_rad: float = 0.0
    heading_sp_rad: float = 0.0
    target_bearing_rad: float = 0.0
    wp_dist_m: float = 0.0
    xtrack_m: float = 0.0
    alt_error_m: float = 0.0
    crab_rad: float = 0.0


def ground_speed_along(course: float, airspeed: float, wind_n: float, wind_e: float) -> float:
    """Ground speed along ``course`` from the wind triangle (0 when the course cannot be made good)."""
    c, s = math.cos(course), math.sin(course)
    w_cross = -wind_n * s + wind_e * c
    w_along = wind_n * c + wind_e * s
    va = max(airspeed, 0.1)
    if abs(w_cross) >= va:
        return 0.0
    return max(0.0, math.sqrt(va * va - w_cross * w_cross) + w_along)


def course_to_heading(course: float, airspeed: float, wind_n: float, wind_e: float,
                      min_gs: float) -> tuple[float, bool]:
    """Heading that makes good ``course`` in the wind; (heading, feasible).

    Not feasible (wind too strong across or against the course): the heading
    into the wind (nose to where the wind comes from)."""
    va = max(airspeed, 0.1)
    c, s = math.cos(course), math.sin(course)
    w_cross = -wind_n * s + wind_e * c  # to the right of the course
    w_along = wind_n * c + wind_e * s
    r = w_cross / va
    if abs(r) < 1.0:
        crab = -math.asin(r)
        gs = va * math.cos(crab) + w_along
        if gs >= min_gs:
            return wrap_pi(course + crab), True
    return math.atan2(-wind_e, -wind_n), False


class Guidance:
    def __init__(self, params: GuidanceParams | None = None):
        self.p = params if params is not None else GuidanceParams()
        self.status = GuidanceStatus()
        self.dt_s = 0.02  #: update interval (the autopilot sets it)
        self.wind_warning = ""  #: non-empty while the wind is near/above the airspeed
        self.speed_m_s: float | None = None  #: DO_CHANGE_SPEED override (None: cruise speed)
        self.land_phase = ""
        self.land_target: Target | None = None
        self._land_key = None
        self._land_on_circle = False
        self._land_hold_alt = 0.0
        self._final_start = (0.0, 0.0)
        self._final_dir = (1.0, 0.0)
        self._motor_cut = False
        self._loiter_i = 0.0  #: integral of the loiter radial error (removes a steady offset)
        self._loiter_key = None
        self._loiter_on = False  #: on the circle (else flying the tangent line onto it)
        self._capture_line = None  #: (start, tangent point) of the line flown onto the circle
        self._capture_fixed = True  #: capture along a fixed line (False after being blown off)

    _t_prev = None
    _yaw = 0.0  #: the heading at this update (the loiter's capture line is fixed once along it)

    def reset_land(self) -> None:
        self.land_phase = ""
        self._land_key = None
        self._motor_cut = False

    # ------------------------------------------------------------------ helpers
    def _l1(self, vg: float) -> float:
        return max(15.0, self.p.l1_period_s * self.p.l1_damping * max(vg, 3.0) / math.pi)

    def _smooth_airspeed(self, va: float) -> float:
        """The airspeed low-passed over AIRSPEED_TAU_S (the payload's swing moves the pitot's)."""
        if self._va_f is None:
            self._va_f = va
        else:
            k = self.dt_s / (AIRSPEED_TAU_S + self.dt_s)
            self._va_f += k * (va - self._va_f)
        return self._va_f

    _va_f = None

    def speed_sp(self) -> float:
        return self.speed_m_s if self.speed_m_s is not None else self.p.cruise_speed_m_s

    def _ground_vel(self, nav, va: float) -> tuple[float, float, float]:
        vn, ve = float(nav.vel_ned_m_s[0]), float(nav.vel_ned_m_s[1])
        vg = math.hypot(vn, ve)
        if vg < 1.0:  # too slow for a course: use the heading
            vn, ve = va * math.cos(nav.yaw), va * math.sin(nav.yaw)
            vg = max(vg, 1.0)
        return vn, ve, vg

    # ------------------------------------------------------------------ laws
    def track(self, pos, vel, vg, a, b) -> tuple[float, float, float]:
        """L1 on the line a->b: (course wanted, cross-track error m (right +), distance to b)."""
        tn, te = b[0] - a[0], b[1] - a[1]
        L = math.hypot(tn, te)
        dn, de = b[0] - pos[0], b[1] - pos[1]
        dist_b = math.hypot(dn, de)
        if L < 1.0:
            return math.atan2(de, dn), 0.0, dist_b
        un, ue = tn / L, te / L
        rn, re = pos[0] - a[0], pos[1] - a[1]
        xt = -rn * ue + re * un  # right of the track positive
        along = rn * un + re * ue
        l1 = self._l1(vg)
        # the L1 point on the track, but at least |xt| / tan(XT_INTERCEPT) ahead: far off the track
        # (more than L1 / sqrt 2 at 45 degrees) it is intercepted at that angle, not square on
        # (square on, a turn onto a new leg that starts far off it bulges outwards first)
        ahead = math.sqrt(max(l1 * l1 - xt * xt, 0.0))
        aim_along = along + max(ahead, abs(xt) / math.tan(XT_INTERCEPT_RAD))
        if along + 0.0 > L:  # past b: aim at b itself
            aim_n, aim_e = b
        else:
            aim_n, aim_e = a[0] + un * aim_along, a[1] + ue * aim_along
        return self._l1_course(pos, vel, vg, (aim_n, aim_e), l1), xt, dist_b

    @staticmethod
    def _l1_course(pos, vel, vg, aim, l1) -> float:
        """Course wanted: the bearing of the L1 point.  The heading loop turns the vehicle at a
        rate proportional to the bearing error eta, which is the L1 law's lateral acceleration
        2 V_g^2 sin(eta) / L1 to first order, with the loop gain in place of the factor 2."""
        return math.atan2(aim[1] - pos[1], aim[0] - pos[0])

    def loiter(self, pos, vel, vg, c, r, direction, va=None, wind=(0.0, 0.0)) -> tuple[float, float, float]:
        """A circle: (course wanted, radial error m (outside +), course-rate feed-forward).

        Capture from outside: the tangent line to the circle (a straight leg that meets the circle
        in the loiter's direction) from where the vehicle is when the capture begins, held as an L1
        track (fixed: a gust across it is flown back, not followed by a new tangent line from
        wherever it left the vehicle), the turn begun LOITER_CAPTURE_S of flight before the tangent
        point (along the line, or straight on from where the vehicle is).  On the circle: a vector field, the tangent plus atan((e + i) / L1) inwards (e the
        radial error, i its slow integral), and the turn rate V_g / R fed forward, the course led
        by that rate times LOITER_LAG_S (the heading loop's lag behind a turning reference).

        ``va`` (a smoothed airspeed) and ``wind``: the feed-forward's ground speed is that of the
        wind triangle along the circle's tangent here, not the measured one (the payload's swing
        under the canopy moves its velocity by ~1 m/s at ~4 s: fed forward as a turn rate, it
        drove the swing); without ``va``: ``vg``."""
        dn, de = pos[0] - c[0], pos[1] - c[1]
        d = math.hypot(dn, de)
        l1 = self._l1(vg)
        err = d - r
        ff = direction * vg / max(r, 1.0)
        if d < 1e-3:
            return math.atan2(vel[1], vel[0]), err, ff
        g = math.atan2(de, dn)  # bearing centre -> vehicle
        tangent = g + direction * math.pi / 2
        if va is not None:
            gs = ground_speed_along(tangent, va, wind[0], wind[1])
            vg = gs if gs > 1.0 else vg
            ff = direction * vg / max(r, 1.0)
        key = (c[0], c[1], r, direction)
        if key != self._loiter_key:
            self._loiter_key, self._loiter_i, self._loiter_on = key, 0.0, False
            self._capture_line, self._capture_fixed = None, True
        # on the circle once the tangent point is LOITER_CAPTURE_S ahead (or inside the circle);
        # off it again only when blown or steered well away (more than L1 outside)
        lead = math.sqrt(max(d * d - r * r, 0.0))  # distance to the own tangent point, straight on
        reach = max(vg, 1.0) * LOITER_CAPTURE_S
        if not self._loiter_on:
            line = self._capture_line
            if line is None and self._capture_fixed and d > r:
                # the line is fixed once the vehicle heads along it (its heading within
                # CAPTURE_ALIGN_RAD of the one that makes good the tangent line from here, in the
                # wind it knows): fixed at once, a capture begun across it (a 90 deg heading step
                # into GUIDED) turned onto it with an L1 overshoot and swung about it for 30 s
                # (paper_fig9: heading 6 deg off after 30 s, was 0.4)
                want = tangent + direction * math.acos(min(1.0, r / d))
                if va is not None:
                    want, _ = course_to_heading(want, va, wind[0], wind[1], self.p.wind_min_gs_m_s)
                    now = self._yaw
                else:
                    now = math.atan2(vel[1], vel[0])
                if abs(wrap_pi(now - want)) < CAPTURE_ALIGN_RAD:
                    line = self._capture_line = self._tangent_line(pos, c, r, direction)
            if lead <= reach or (line is not None and self._line_left(pos, line) <= reach):
                self._loiter_on, self._capture_line = True, None
        elif err > l1:
            # blown off: back along the tangent from wherever it is (a line fixed where it left the
            # circle runs on downwind while the vehicle turns round onto it)
            self._loiter_on, self._loiter_i = False, 0.0
            line = self._capture_line = None
            self._capture_fixed = False
        if not self._loiter_on:
            if line is not None:
                # the capture line, fixed when the capture began: from there to its tangent point,
                # flown as a track (a gust across it is flown back onto it, not carried along)
                course, _, _ = self.track(pos, vel, vg, line[0], line[1])
                return course, err, 0.0
            # the tangent line: acos(r / d) inwards of the circle's tangent direction at the
            # vehicle's bearing (90 degrees far off, 0 on the circle); no turn to feed forward
            beta = math.acos(min(1.0, r / d))
            return wrap_pi(tangent + direction * beta), err, 0.0
        # vector field on the circle: atan(e / L1) rather than a steeper field (the heading loop
        # turns its reference at a limited rate and acceleration: a steeper field makes the circle
        # a limit cycle)
        if abs(err) < 0.5 * l1:
            self._loiter_i = max(-0.3 * r, min(0.3 * r, self._loiter_i + err * LOITER_KI * self.dt_s))
        corr = math.atan2(err + self._loiter_i, l1)
        # the set point turns at V_g / R only while the vehicle flies along the circle: its bearing
        # from the centre moves at the ground speed along the tangent.  Flying across or away from
        # the tangent (a gust, a heading that fell behind) the set point stops: so does the
        # feed-forward (cos of the measured course against the tangent: near the tangent the
        # payload's swing in the measured course changes it to second order only)
        align = math.cos(math.atan2(vel[1], vel[0]) - tangent)
        ff *= align if align > 0.0 else 0.0
        course = wrap_pi(tangent + direction * corr + ff * LOITER_LAG_S)
        return course, err, ff

    @staticmethod
    def _tangent_line(pos, c, r, direction):
        """The capture line from ``pos`` to its tangent point on the circle (the one met in the
        loiter's direction), or None from inside or on the circle."""
        dn, de = pos[0] - c[0], pos[1] - c[1]
        d = math.hypot(dn, de)
        if d <= r * 1.02:
            return None
        gt = math.atan2(de, dn) + direction * math.acos(r / d)  # bearing centre -> tangent point
        return (pos[0], pos[1]), (c[0] + r * math.cos(gt), c[1] + r * math.sin(gt))

    @staticmethod
    def _line_left(pos, line) -> float:
        """Distance left along the capture line to its tangent point."""
        (an, ae), (tn, te) = line
        L = math.hypot(tn - an, te - ae)
        if L < 1e-6:
            return 0.0
        return ((tn - pos[0]) * (tn - an) + (te - pos[1]) * (te - ae)) / L

    # ------------------------------------------------------------------ update
    def update(self, nav, target: Target, pos_ne: tuple[float, float]) -> Setpoint:
        """The setpoint for ``target``; ``pos_ne`` is the vehicle in the target's frame."""
        t = float(nav.t_s)
        if self._t_prev is not None and 0.0 < t - self._t_prev < 1.0:
            self.dt_s = t - self._t_prev  # the interval between updates, from the estimate's clock
        self._t_prev = t
        flying = nav.airspeed_m_s > MIN_FLYING_AIRSPEED
        self._yaw = float(nav.yaw)
        va = nav.airspeed_m_s if flying else self.p.cruise_speed_m_s
        wn, we = float(nav.wind_ned_m_s[0]), float(nav.wind_ned_m_s[1])
        vn, ve, vg = self._ground_vel(nav, va)
        vel = (vn, ve)
        st = self.status
        ff = 0.0
        alt_sp = target.alt_msl_m
        throttle = True
        speed = self.speed_sp()
        if target.kind == "land":
            return self._land(nav, target, pos_ne, vel, vg, va, wn, we)
        if target.kind == "loiter":
            course, err, ff = self.loiter(pos_ne, vel, vg, (target.n, target.e), target.radius_m,
                                          target.direction, self._smooth_airspeed(va), (wn, we))
            st.xtrack_m = err
            st.wp_dist_m = math.hypot(pos_ne[0] - target.n, pos_ne[1] - target.e)
        else:
            a = target.prev if target.prev is not None else pos_ne
            if target.prev is None:
                course = math.atan2(target.e - pos_ne[1], target.n - pos_ne[0])
                xt, dist = 0.0, math.hypot(target.e - pos_ne[1], target.n - pos_ne[0])
            else:
                course, xt, dist = self.track(pos_ne, vel, vg, a, (target.n, target.e))
            st.xtrack_m = xt
            st.wp_dist_m = dist
        st.target_bearing_rad = math.atan2(target.e - pos_ne[1], target.n - pos_ne[0])
        st.alt_error_m = alt_sp - nav.alt_msl_m
        return self._finish(course, ff, alt_sp, speed, throttle, va, wn, we)

    def _finish(self, course, ff, alt_sp, speed, throttle, va, wn, we) -> Setpoint:
        st = self.status
        heading, ok = course_to_heading(course, va, wn, we, self.p.wind_min_gs_m_s)
        if ff and ok:
            # a course rate is a different heading rate in wind (the crab changes round a circle):
            # scale the feed-forward by d(heading)/d(course)
            h2, ok2 = course_to_heading(course + 0.01, va, wn, we, self.p.wind_min_gs_m_s)
            if ok2:
                ff *= max(0.2, min(3.0, wrap_pi(h2 - heading) / 0.01))
        w = math.hypot(wn, we)
        if not ok:
            self.wind_warning = (f"Wind {w:.1f} m/s at airspeed {va:.1f} m/s: cannot make good the "
                                 f"course, holding into the wind")
            ff = 0.0
        elif w > self.p.wind_warn_ratio * va:
            self.wind_warning = f"Wind {w:.1f} m/s near the airspeed {va:.1f} m/s"
        else:
            self.wind_warning = ""
        st.course_sp_rad = course
        st.heading_sp_rad = heading
        st.crab_rad = wrap_pi(heading - course)
        return Setpoint(alt_sp, speed, heading, throttle, ff)

    # ------------------------------------------------------------------ landing
    def _land(self, nav, tg: Target, pos, vel, vg, va, wn, we) -> Setpoint:
        p = self.p
        st = self.status
        key = (tg.n, tg.e, tg.alt_msl_m)
        if key != self._land_key:
            self._land_key = key
            self.land_target = tg
            self.land_phase = "descend"
            self._motor_cut = False
            self._land_on_circle = False
            self._land_hold_alt = nav.alt_msl_m
        ground = tg.alt_msl_m
        h = nav.alt_msl_m - ground
        app_alt = ground + p.land_app_alt_m
        speed = p.land_speed_m_s if p.land_speed_m_s > 0 else self.speed_sp()
        w = math.hypot(wn, we)
        # into the wind: the final course points to where the wind comes from
        if w > 0.5:
            fdir = (-wn / w, -we / w)
        else:
            fdir = self._final_dir
        gs_final = max(0.5, va - w)
        glide = max(h, 0.0) * gs_final / p.land_sink_m_s
        st.wp_dist_m = math.hypot(tg.n - pos[0], tg.e - pos[1])
        st.target_bearing_rad = math.atan2(tg.e - pos[1], tg.n - pos[0])
        st.alt_error_m = app_alt - nav.alt_msl_m
        phase = self.land_phase
        if phase == "descend":
            self._final_dir = fdir
            course, err, ff = self.loiter(pos, vel, vg, (tg.n, tg.e), tg.radius_m, tg.direction,
                                          self._smooth_airspeed(va), (wn, we))
            st.xtrack_m = err
            # the descent is flown on the circle: on the way to it the height the landing began at
            # is held (descending on the way, a landing begun 300 m off at 100 m reached the
            # approach height before the circle and flew its pattern from there, 250 m off the line)
            self._land_on_circle = self._land_on_circle or self._loiter_on
            if not self._land_on_circle:
                return self._finish(course, ff, max(self._land_hold_alt, app_alt), speed, True,
                                    va, wn, we)
            if h < p.land_app_alt_m + 5.0:
                self.land_phase = "downwind"
                dist = p.land_app_alt_m * gs_final / p.land_sink_m_s + p.land_final_m
                self._final_start = (tg.n - fdir[0] * dist, tg.e - fdir[1] * dist)
            return self._finish(course, ff, app_alt, speed, True, va, wn, we)
        if phase == "downwind":
            s = self._final_start
            course = math.atan2(s[1] - pos[1], s[0] - pos[0])
            st.xtrack_m = 0.0
            if math.hypot(s[0] - pos[0], s[1] - pos[1]) < 30.0:
                self.land_phase = "final"
            return self._finish(course, 0.0, app_alt, speed, True, va, wn, we)
        # final: the track from the final start through the target, into the (initial) wind
        s = self._final_start
        fd = self._final_dir
        far = (tg.n + fd[0] * 500.0, tg.e + fd[1] * 500.0)  # keep tracking beyond the target
        course, xt, _ = self.track(pos, vel, vg, s, far)
        st.xtrack_m = xt
        along_left = (tg.n - pos[0]) * fd[0] + (tg.e - pos[1]) * fd[1]
        if not self._motor_cut and along_left <= glide:
            self._motor_cut = True
        if self._motor_cut:
            self.land_phase = "glide"
        return self._finish(course, 0.0, app_alt, speed, not self._motor_cut, va, wn, we)
