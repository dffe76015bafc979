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

import numpy as np

from autopilot import control_kernel as _k
from autopilot.gains import Gains
from autopilot.nav import NavState
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand

#: rad: following a set point that itself turns (a loiter's feed-forward turn rate) the heading
#: integrator works while the reference is within this of the set point: it trims the steady turn
#: (held all round the circle, the turn ran 15-20 deg ahead).  Otherwise it holds whenever the
#: reference moves (heading steps, track turns: integrating their lag winds it up; integrating
#: whenever within this of the set point made fly figure-eight 53-68 m off its legs, was 6)
HDG_SLEW_RAD = _k.HDG_SLEW_RAD  # 0.1 (the compiled update's constant)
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
SPD_U_TAU_S = _k.SPD_U_TAU_S  # 0.2
#: a set point that does not itself turn: the heading integrator holds while the reference turns
#: faster than this fraction of AP_HDG_RMAX (a heading step, a track's turn).  A set point moved
#: slowly (a track in wind: the crab and the L1 point move it by a few tenths of a degree a second)
#: is followed with the integrator working: held whenever the reference moved at all (> 1e-3
#: rad/s), it stayed frozen at a value left by an earlier turn, and with the P, D and roll terms
#: that held the vehicle 30-60 deg off its set heading for tens of seconds (wind test, seed 1: the
#: leg out of a loiter 230-255 m off its line)
HDG_SLEW_RATE_FRAC = _k.HDG_SLEW_RATE_FRAC  # 0.25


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


def _state(i: int, doc: str = "") -> property:
    """A float attribute kept in the controller's state array (the compiled update's state)."""

    def get(self) -> float:
        return float(self._st[i])

    def put(self, value: float) -> None:
        self._st[i] = value

    return property(get, put, doc=doc)


class Controller:
    """``update(dt_s, nav, sp) -> ActuatorCommand`` (source "autopilot"); ``reset()``.

    The update's arithmetic is one compiled call (:func:`autopilot.control_kernel.update`) on the
    state array ``_st``; the attributes below read (and write) it."""

    i_alt = _state(_k.S_I_ALT)
    i_spd = _state(_k.S_I_SPD)
    i_hdg = _state(_k.S_I_HDG)
    p_alt = _state(_k.S_P_ALT)
    p_spd = _state(_k.S_P_SPD)
    p_hdg = _state(_k.S_P_HDG)
    u_f = _state(_k.S_U_F)
    psi_f = _state(_k.S_PSI_F)
    r_f1 = _state(_k.S_R_F1)
    r_f = _state(_k.S_R_F)
    p_f = _state(_k.S_P_F)
    rr_f1 = _state(_k.S_RR_F1)
    rr_f = _state(_k.S_RR_F)
    n_ic1 = _state(_k.S_N_IC1, "the brake-difference notch's two integrator states")
    n_ic2 = _state(_k.S_N_IC2)
    psi_ref = _state(_k.S_PSI_REF, "the heading reference after the turn-rate limit")
    psi_ref_rate = _state(_k.S_PSI_REF_RATE)
    thrust_N = _state(_k.S_THRUST)
    delta_e = _state(_k.S_DELTA_E)
    delta_r = _state(_k.S_DELTA_R)
    alt_error_m = _state(_k.S_E_ALT)
    speed_error_m_s = _state(_k.S_E_SPD)
    heading_error_rad = _state(_k.S_E_HDG)

    def __init__(self, gains: Gains | None = None, *, ref_tau_s: float | None = None,
                 heading_rate_ff: float | None = None):
        #: overrides of AP_REF_TAU and AP_HDG_RFF (None: the gains' values)
        self._ref_tau_s = None if ref_tau_s is None else float(ref_tau_s)
        self._heading_rate_ff = None if heading_rate_ff is None else float(heading_rate_ff)
        #: the gains (may be replaced at any time, e.g. after a parameter change: packed then)
        self.gains = gains if gains is not None else Gains.default()
        #: the heading integrator holds while the reference slews (the turn-rate feed-forward flies
        #: the turn; the swing makes the turn run ahead of the reference and then stall, which an
        #: integrating loop would carry on as an overshoot)
        self.freeze_hdg_integrator_in_turns = True
        _k.warm()
        self._st = np.zeros(_k.N_STATE)
        self._out = np.zeros(3)
        self.reset()

    @property
    def gains(self) -> Gains:
        return self._gains

    @gains.setter
    def gains(self, gains: Gains) -> None:
        self._gains = gains
        self._g = _k.pack_gains(gains, self.ref_tau_s, self.heading_rate_ff)

    @property
    def ref_tau_s(self) -> float:
        return self.gains.ref_tau_s if self._ref_tau_s is None else self._ref_tau_s

    @property
    def heading_rate_ff(self) -> float:
        return self.gains.hdg_rate_ff if self._heading_rate_ff is None else self._heading_rate_ff

    @property
    def _engaged(self) -> bool:
        return bool(self._st[_k.S_ENGAGED])

    @property
    def _u_prev(self) -> float | None:
        return float(self._st[_k.S_U_PREV]) if self._engaged else None

    @property
    def _n_key(self) -> tuple[float, float, float] | None:
        st = self._st
        if not st[_k.S_N_KEYED]:
            return None
        return float(st[_k.S_N_DT]), float(st[_k.S_N_W]), float(st[_k.S_N_ZETA])

    def reset(self) -> None:
        """Forget the integrators; the next update engages the loops at the present outputs."""
        self._st[:] = 0.0
        self.last = ActuatorCommand(source="autopilot")

    def update(self, dt_s: float, nav: NavState, sp: Setpoint) -> ActuatorCommand:
        # the measured heading (or the course over ground, flying a track) and its rate omega_p[2]
        psi = nav.course_rad if sp.course_mode and nav.ground_speed_m_s > 1.0 else nav.yaw
        w = nav.omega_p
        out = self._out
        _k.update(self._st, self._g, out, float(dt_s), nav.alt_msl_m, nav.forward_speed_m_s, psi,
                  w[2], w[0], nav.airspeed_m_s, nav.alt_rate_m_s, nav.roll, float(sp.alt_msl_m),
                  float(sp.forward_speed_m_s), float(sp.heading_rad), bool(sp.throttle_enabled),
                  float(sp.heading_rate_rad_s), bool(self.freeze_hdg_integrator_in_turns))
        bl, br, thr = out.tolist()
        cmd = ActuatorCommand(bl, br, thr, "autopilot")
        self.last = cmd
        return cmd

    def _notch(self, x: float, dt: float) -> float:
        """The brake-difference command through the notch at AP_HDG_NOTCH (rad/s), damping
        AP_HDG_NZETA: (s^2 + w^2) / (s^2 + 2 zeta w s + w^2), discretised by the trapezoidal rule
        with the frequency pre-warped (a state-variable filter: exact zero at w for any dt)."""
        return float(_k.notch(self._st, self._g, float(x), float(dt)))

    # ---------------------------------------------------------------- motor map
    def _thrust(self, s: float, V: float, rho: float) -> float:
        return float(_k.thrust(self._g, float(s), float(V), float(rho)))

    def _throttle(self, F: float, V: float, rho: float) -> float:
        """Throttle (rotor speed fraction) giving thrust F at airspeed V: the root of
        Ts rho/rho0 (s^2 - s V/V0) = F."""
        return float(_k.throttle_for(self._g, float(F), float(V), float(rho)))
