"""The three I-PD loops of paper section 4.3, with anti-reset windup.

- altitude by thrust: F = F* + Ki_h int(h_r - h) - Kp_h (h - h_p) - Kd_h dh/dt
- forward speed u_c (the canopy's body-axis velocity, air-relative) by the brake sum:
  delta_e = de* + Ki_u int(u_r - u_c) - Kp_u (u_c - u_p) - Kd_u du_c/dt
- heading (payload yaw) by the brake difference delta_r = dR - dL (> 0 turns right):
  delta_r = rff * r_r + Ki_p int(psi_r - psi) - Kp_p (psi - psi_p) - Kd_p (r - r_r)
  where r_r is the rate of the heading reference psi_r, which turns toward the set point at
  most at AP_HDG_RMAX, its rate changing at most at AP_HDG_AMAX (plus the set point's own
  heading_rate_rad_s; a smooth entry does not excite the lightly damped lateral swing), and
  psi and r are low-passed (AP_HDG_RTAU; the rate twice) so that the payload's relative
  yaw oscillation under the canopy (~5 rad/s, lightly damped) is not fed back; a roll damper
  - AP_HDG_KROLL p (payload roll rate, low-passed) adds damping to the lateral swing (~9 s period)
  that heading and yaw-rate feedback take away, and a roll-angle term - AP_HDG_KPHI phi (payload
  roll) damps it further (the five heading gains are designed together, autopilot/gains.py).
  The brake difference (feed-forward and feedback) then passes a notch at the relative-yaw mode
  (AP_HDG_NOTCH rad/s, damping AP_HDG_NZETA; 0 turns it off): that mode is driven hard by the
  brake difference, and whatever of the loop's noise and set-point wiggle lay at its frequency
  rang it on straight legs (a 1.25 s yaw-rate ripple).

I-PD: the set point enters through the integrator; the proportional and derivative parts act
on the measured output, so a set-point step does not kick the actuators.  The proportional
part's zero h_p (u_p, psi_p) starts at the output's value when the loop engages and then
follows the set point through a first-order lag of AP_REF_TAU seconds, so in a long flight
(many set points, headings that wrap) it does not pile up offsets for the integrator to carry;
with AP_REF_TAU = 0 the zero is the set point itself (a PI-D), with a very large AP_REF_TAU
it stays where the loop engaged (the textbook I-PD the gains were designed for).  The heading
loop's zero is its shaped reference psi_r (below), which moves smoothly already.

Anti-windup: conditional integration, i.e. the integrator stops whenever its actuator is
saturated in the direction the error would push it further (thrust 0..AP_THR_MAX and the
throttle 0..1, each brake 0..full travel); the heading error reaching the integrator is
clipped to +-AP_HDG_EMAX, and the heading integrator holds while the heading reference slews.

The speed loop's P and D parts see u_c through a first-order low-pass (SPD_U_TAU_S): the
estimate is a raw pitot reading less a gyro-based swing term, noisy at the control rate.

Outputs: thrust demand (N) -> throttle by inverting the motor's thrust curve at the estimated
airspeed and the ISA density of the estimated altitude; deflections -> commands by the full
travel AP_BRK_MAXDEF (dL = (de - dr)/2, dR = (de + dr)/2; the difference has priority: when a
brake would leave its travel both move together, giving up some of the sum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.gains import Gains
from autopilot.nav import NavState
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand

_RHO0 = 1.225


#: rad: following a set point that itself turns (a loiter's feed-forward turn rate) the heading
#: integrator works while the reference is within this of the set point: it trims the steady turn
#: (held all round the circle, the turn ran 15-20 deg ahead).  Otherwise it holds whenever the
#: reference moves (heading steps, track turns: integrating their lag winds it up; integrating
#: whenever within this of the set point made fly figure-eight 53-68 m off its legs, was 6)
HDG_SLEW_RAD = 0.1
#: s: first-order low-pass of the forward speed u_c fed to the speed loop's P and D parts.  The
#: estimate is the pitot reading less the swing term q L (gyro noise times the 6.85 m arm), both
#: unfiltered: fed straight through AP_SPD_KP they rippled both brakes (calm, seed 1: 0.024 rms
#: above 2 Hz, peak ~3 Hz, on a 0.05 command; the ripple clipping at zero brake leaked into the
#: difference: box.plan cross-track 17.5 m max / 5.7 m rms, 5.2 / 1.5 m filtered).  0.2 s is a
#: 0.8 Hz cut-off, well above the speed loop's closed-loop response (seconds); the integrator
#: takes the unfiltered error (it averages anyway).  The gain design models it
#: (autopilot.gains.Weights.speed_filter_s, the same value): with the canopy's u_c, a 0.3 s brake
#: lag and no low-pass in the design, the speed loop's Ki -0.30 / Kp -0.22 rang the brake sum at
#: 1.07 Hz (0.007 deflection RMS there, calm); changing this time constant alone moved the ring
SPD_U_TAU_S = 0.2
#: a set point that does not itself turn: the heading integrator holds while the reference turns
#: faster than this fraction of AP_HDG_RMAX (a heading step, a track's turn).  A set point moved
#: slowly (a track in wind: the crab and the L1 point move it by a few tenths of a degree a second)
#: is followed with the integrator working: held whenever the reference moved at all (> 1e-3
#: rad/s), it stayed frozen at a value left by an earlier turn, and with the P, D and roll terms
#: that held the vehicle 30-60 deg off its set heading for tens of seconds (wind test, seed 1: the
#: leg out of a loiter 230-255 m off its line)
HDG_SLEW_RATE_FRAC = 0.25


def _isa_density(alt_m: float) -> float:
    """ISA troposphere density, kg/m^3 (the controller's own copy: no model import at run time)."""
    h = min(max(alt_m, -1000.0), 11000.0)
    t = 288.15 - 0.0065 * h
    return _RHO0 * (t / 288.15) ** 4.2558797


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Setpoint:
    alt_msl_m: float
    forward_speed_m_s: float
    heading_rad: float
    throttle_enabled: bool = True
    heading_rate_rad_s: float = 0.0  #: feed-forward yaw rate (loiter turns), rad/s, > 0 right
    course_mode: bool = False  #: heading_rad is a course over ground (track) rather than a heading


class Controller:
    """``update(dt_s, nav, sp) -> ActuatorCommand`` (source "autopilot"); ``reset()``."""

    def __init__(self, gains: Gains | None = None, *, ref_tau_s: float | None = None,
                 heading_rate_ff: float | None = None):
        #: the gains (may be replaced at any time, e.g. after a parameter change)
        self.gains = gains if gains is not None else Gains.default()
        #: overrides of AP_REF_TAU and AP_HDG_RFF (None: the gains' values)
        self._ref_tau_s = None if ref_tau_s is None else float(ref_tau_s)
        self._heading_rate_ff = None if heading_rate_ff is None else float(heading_rate_ff)
        #: the heading integrator holds while the reference slews (the turn-rate feed-forward flies
        #: the turn; the swing makes the turn run ahead of the reference and then stall, which an
        #: integrating loop would carry on as an overshoot)
        self.freeze_hdg_integrator_in_turns = True
        self.reset()

    @property
    def ref_tau_s(self) -> float:
        return self.gains.ref_tau_s if self._ref_tau_s is None else self._ref_tau_s

    @property
    def heading_rate_ff(self) -> float:
        return self.gains.hdg_rate_ff if self._heading_rate_ff is None else self._heading_rate_ff

    def reset(self) -> None:
        """Forget the integrators; the next update engages the loops at the present outputs."""
        self.i_alt = 0.0
        self.i_spd = 0.0
        self.i_hdg = 0.0
        self._engaged = False
        self.p_alt = self.p_spd = self.p_hdg = 0.0
        self._u_prev = None
        self.u_f = 0.0
        self.psi_f = 0.0
        self.r_f1 = self.r_f = 0.0
        self.p_f = 0.0
        self.rr_f1 = self.rr_f = 0.0
        self.n_ic1 = self.n_ic2 = 0.0  #: the brake-difference notch's two integrator states
        self._n_key = None
        self.psi_ref = 0.0  #: the heading reference after the turn-rate limit
        self.psi_ref_rate = 0.0
        self.thrust_N = 0.0
        self.delta_e = 0.0
        self.delta_r = 0.0
        self.alt_error_m = 0.0
        self.speed_error_m_s = 0.0
        self.heading_error_rad = 0.0
        self.last = ActuatorCommand(source="autopilot")

    def _heading(self, nav: NavState, sp: Setpoint) -> tuple[float, float]:
        """(measured heading or course, its rate)."""
        if sp.course_mode and nav.ground_speed_m_s > 1.0:
            return nav.course_rad, float(nav.omega_p[2])
        return nav.yaw, float(nav.omega_p[2])

    def update(self, dt_s: float, nav: NavState, sp: Setpoint) -> ActuatorCommand:
        g = self.gains
        dt = float(dt_s)
        if dt < 0.0:
            dt = 0.0
        h = nav.alt_msl_m
        u = nav.forward_speed_m_s
        psi, r = self._heading(nav, sp)
        if not self._engaged:
            self.p_alt, self.p_spd, self.p_hdg = h, u, psi
            self._u_prev = u
            self.u_f = u
            self.psi_f, self.r_f1, self.r_f = psi, r, r
            self.psi_ref = psi
            self._engaged = True
        # heading and yaw rate low-passed (the yaw rate twice): the payload's relative yaw under the
        # canopy (~5 rad/s, lightly damped) is not fed back
        tf = g.hdg_rate_tau_s
        c = 1.0 if tf <= dt else dt / tf
        self.r_f1 += c * (r - self.r_f1)
        self.r_f += c * (self.r_f1 - self.r_f)
        self.p_f += c * (float(nav.omega_p[0]) - self.p_f)
        self.psi_f = wrap_pi(self.psi_f + c * wrap_pi(psi - self.psi_f))
        # the P parts' zeros follow the set points (see the module docstring)
        tau = self.ref_tau_s
        f = 1.0 if tau <= dt else dt / tau
        self.p_alt += f * (sp.alt_msl_m - self.p_alt)
        self.p_spd += f * (sp.forward_speed_m_s - self.p_spd)
        self.p_hdg = self.psi_ref  # the heading reference is already shaped (rate and acceleration limits)
        cu = 1.0 if SPD_U_TAU_S <= dt else dt / SPD_U_TAU_S
        self.u_f += cu * (u - self.u_f)
        du = (self.u_f - self._u_prev) / dt if dt > 0.0 else 0.0
        self._u_prev = self.u_f

        # --- altitude by thrust
        e_h = sp.alt_msl_m - h
        self.alt_error_m = e_h
        rho = _isa_density(h)
        V = nav.airspeed_m_s
        if V < 0.0:
            V = 0.0
        t_max = self._thrust(1.0, V, rho)
        if g.thrust_max_N < t_max:
            t_max = g.thrust_max_N
        F = g.thrust_ff_N + self.i_alt - g.alt_kp * (h - self.p_alt) - g.alt_kd * nav.alt_rate_m_s
        if sp.throttle_enabled:
            push = g.alt_ki * e_h
            if not ((F >= t_max and push > 0.0) or (F <= 0.0 and push < 0.0)):
                self.i_alt += push * dt
        F = 0.0 if F < 0.0 else t_max if F > t_max else F
        self.thrust_N = F if sp.throttle_enabled else 0.0
        throttle = self._throttle(F, V, rho) if sp.throttle_enabled else 0.0

        # --- speed by the brake sum, heading by the brake difference
        e_u = sp.forward_speed_m_s - u
        self.speed_error_m_s = e_u
        de = g.brake_ff + self.i_spd - g.spd_kp * (self.u_f - self.p_spd) - g.spd_kd * du
        # the heading reference turns toward the set point at most at AP_HDG_RMAX (plus the set
        # point's own rate); that rate is fed forward
        self.heading_error_rad = wrap_pi(sp.heading_rad - psi)
        r_sp = sp.heading_rate_rad_s
        rmax = g.hdg_rate_max
        # rate that would reach the set point with the acceleration limit (a bang-bang profile)
        err = wrap_pi(sp.heading_rad - self.psi_ref)
        amax = g.hdg_acc_max
        stop = math.sqrt(2.0 * amax * abs(err))
        want = math.copysign(rmax if rmax < stop else stop, err) + r_sp
        prev = self.psi_ref_rate
        dmax = amax * dt
        r_ff = prev - dmax if want < prev - dmax else prev + dmax if want > prev + dmax else want
        if dt > 0.0 and abs(err) < abs(r_ff - r_sp) * dt:  # arrive exactly
            r_ff = r_sp + err / dt
        self.psi_ref = wrap_pi(self.psi_ref + r_ff * dt)
        self.psi_ref_rate = r_ff
        e_p = wrap_pi(self.psi_ref - self.psi_f)
        emax = g.hdg_err_max
        e_pc = -emax if e_p < -emax else emax if e_p > emax else e_p
        # the rate reference through the same two low-passes as the measured rate
        self.rr_f1 += c * (r_ff - self.rr_f1)
        self.rr_f += c * (self.rr_f1 - self.rr_f)
        dr = (self.heading_rate_ff * r_ff + self.i_hdg - g.hdg_kp * wrap_pi(self.psi_f - self.p_hdg)
              - g.hdg_kd * (self.r_f - self.rr_f) - g.hdg_roll_damper * self.p_f - g.hdg_roll_gain * nav.roll)
        if g.hdg_notch_rad_s > 0.0:
            dr = self._notch(dr, dt)
        full = g.max_deflection
        # mixing: the difference (heading) has priority over the sum (speed): a brake that would
        # go below zero or beyond full travel shifts both, so delta_r survives as long as it fits
        dl_c, dr_c = 0.5 * (de - dr), 0.5 * (de + dr)
        lo = dl_c if dl_c < dr_c else dr_c
        if lo < 0.0:
            dl_c -= lo
            dr_c -= lo
        hi = dl_c if dl_c > dr_c else dr_c
        if hi > full:
            dl_c -= hi - full
            dr_c -= hi - full
        dl_c = 0.0 if dl_c < 0.0 else full if dl_c > full else dl_c
        dr_c = 0.0 if dr_c < 0.0 else full if dr_c > full else dr_c
        de_eff, dr_eff = dl_c + dr_c, dr_c - dl_c
        push_u = g.spd_ki * e_u
        if not ((de_eff < de - 1e-9 and push_u > 0.0) or (de_eff > de + 1e-9 and push_u < 0.0)):
            self.i_spd += push_u * dt
        push_p = g.hdg_ki * e_pc
        if r_sp != 0.0:
            slewing = abs(err) > HDG_SLEW_RAD  # a turning set point (loiter): far from it only
        else:
            # a fixed set point or one moved slowly: while the reference turns at a fair part of its
            # rate limit (a heading step, a track turn)
            slewing = abs(r_ff) > HDG_SLEW_RATE_FRAC * rmax
        if self.freeze_hdg_integrator_in_turns and slewing:
            # the reference is slewing to a set point far from it (a heading step), or the vehicle
            # lags it far: the feed-forward flies the turn.  Following a set point that itself turns
            # (a loiter: all within a few degrees) the integrator trims what the feed-forward misses
            push_p = 0.0
        if not ((dr_eff < dr - 1e-9 and push_p > 0.0) or (dr_eff > dr + 1e-9 and push_p < 0.0)):
            self.i_hdg += push_p * dt
        self.delta_e, self.delta_r = de_eff, dr_eff
        cmd = ActuatorCommand(dl_c / full, dr_c / full, throttle, "autopilot")
        self.last = cmd
        return cmd

    def _notch(self, x: float, dt: float) -> float:
        """The brake-difference command through the notch at AP_HDG_NOTCH (rad/s), damping
        AP_HDG_NZETA: (s^2 + w^2) / (s^2 + 2 zeta w s + w^2), discretised by the trapezoidal rule
        with the frequency pre-warped (a state-variable filter: exact zero at w for any dt)."""
        g = self.gains
        if dt <= 0.0:
            return x - 2.0 * g.hdg_notch_zeta * self.n_ic1 if self._n_key is not None else x
        key = (dt, g.hdg_notch_rad_s, g.hdg_notch_zeta)
        if key != self._n_key:
            gg = math.tan(0.5 * g.hdg_notch_rad_s * dt)
            k = 2.0 * g.hdg_notch_zeta
            a1 = 1.0 / (1.0 + gg * (gg + k))
            if self._n_key is None:  # engage at rest on the present command (no step through the notch)
                self.n_ic1, self.n_ic2 = 0.0, x
            self._n_key = key
            self._n_a = (a1, gg * a1, gg * gg * a1, k)
        a1, a2, a3, k = self._n_a
        v3 = x - self.n_ic2
        v1 = a1 * self.n_ic1 + a2 * v3
        v2 = self.n_ic2 + a2 * self.n_ic1 + a3 * v3
        self.n_ic1 = 2.0 * v1 - self.n_ic1
        self.n_ic2 = 2.0 * v2 - self.n_ic2
        return x - k * v1

    # ---------------------------------------------------------------- motor map
    def _thrust(self, s: float, V: float, rho: float) -> float:
        g = self.gains
        if s <= 0.0:
            return 0.0
        return g.static_thrust_N * s * s * max(0.0, 1.0 - V / (s * g.zero_thrust_airspeed_m_s)) * rho / _RHO0

    def _throttle(self, F: float, V: float, rho: float) -> float:
        """Throttle (rotor speed fraction) giving thrust F at airspeed V: the root of
        Ts rho/rho0 (s^2 - s V/V0) = F."""
        g = self.gains
        if F <= 0.0:
            return 0.0
        a = V / g.zero_thrust_airspeed_m_s
        c = F / (g.static_thrust_N * rho / _RHO0)
        s = 0.5 * (a + math.sqrt(a * a + 4.0 * c))
        return min(max(s, 0.0), 1.0)
