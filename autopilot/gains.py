"""Gain design for the three I-PD loops from the payload-state linear model (paper eq. 54).

The loops (paper section 4.3; :mod:`autopilot.control`) are

    F      = F*  + Ki_h int(h_r - h) - Kp_h (h - h0) - Kd_h dh/dt        (thrust, N)
    delta_e = de* + Ki_u int(u_r - u_c) - Kp_u (u_c - u0) - Kd_u du_c/dt (brake sum, deflection)
    delta_r =       Ki_p int(psi_r - psi) - Kp_p (psi - psi0) - Kd_p r    (brake difference)

with the paper's inputs [F_pthX, delta_e = dL + dR, delta_r = dR - dL].  ``design_gains``
linearises the model at level-flight trim (``trim_forward_speed``, default u_c = 8 m/s), takes
the payload-state model A_p = T A_c T^-1, B_p = T B_c (eq. 54), adds the altitude (from the
payload's vertical velocity), the motor's spool lag and the integrators, and picks the gains
of each I-PD structure that minimise a quadratic cost of the response to a unit step of the
reference (integral-type optimal servo restricted to I-PD output feedback: J = trace(P X0),
A_cl^T P + P A_cl + Q + K^T R K = 0, minimised with Nelder-Mead; altitude and speed are
designed together, they share the longitudinal dynamics).  The weights are the ``Weights``
below: the inverse squares of the acceptable output error and input excursion (Bryson).  The
speed loop is designed on what it feeds back: the estimator's u_c (``_speed_estimate_row``: the
payload's pitot less q_p EK_ARM, blind to the canopy's pitch relative to the payload, which the
brake sum drives first: at 1.1 Hz it reads 1.8 times the canopy's u_c, ~30 deg ahead), its P part
through the controller's low-pass (``Weights.speed_filter_s`` = control.SPD_U_TAU_S), the brake
sum through the 50 Hz command hold only (``Weights.brake_sum_tau_s``; the winch is slew-limited,
not lagged).  The previous design (the canopy's u_c, a 0.3 s brake lag, no low-pass; Ki -0.30
and the Kp cap -0.22) had, in this model, a speed-loop mode at 6.5 rad/s growing at +0.34 1/s
(it is the speed loop's own: +0.335 with the altitude loop open): the 1.07 Hz brake-sum limit
cycle, bounded by the brake stop 0.013 below the trim.  On this model the LQ servo takes Kp to 0
and Ki to -0.014 (speed loop: phase margin 67 deg at 0.42 rad/s, no phase crossover; altitude
loop 10 deg at 1.5 rad/s, the payload's pitch swing, was 16 deg; ``_longitudinal_margins``).  The
speed loop's Kp is capped at de* / sigma_u (the brake sum's trim margin above its stop over the
noise of the u_c estimate: beyond, noise is clipped at the stop and rectified into brake); the
design no longer reaches the cap.

The heading loop adds roll-rate and roll-angle feedback to the I-PD (delta_r = ... - k_roll p_f -
k_phi phi), and the whole brake-difference command passes a notch N(s) = (s^2 + wn^2) / (s^2 +
2 zeta wn s + wn^2) at the payload's relative-yaw mode (``_relative_yaw_mode``: 5.04 rad/s, zeta
0.03, a 1.25 s period; ``Weights.notch_zeta`` 0.5).  That mode is the payload twisting under the
canopy, which the canopy does not share, and the brake difference drives it hard (B row r_pc:
-408 per unit delta_r); the loop's noise and the guidance's set-point wiggle (the L1 law reads the
payload's velocity, which carries the mode) reached it through every term, ringing it at its
own frequency on straight legs.  The five gains give the closed lateral loop (eq. 54 lateral
payload states, brake lag, the loop's low-passes, the notch) its largest degree of stability
over every mode but the relative-yaw pair, which the notch leaves to the plant (held no less
damped than in open loop), with a penalty ``Weights.gain_penalty`` on the gains' size
(``_lateral_design``); all five come out positive.  The previous design (no notch, the pair
included, penalty 0.01) spent the gains on that pair instead: its real part tied the slowest
modes at -0.178 (-0.163 open loop), which through the double low-pass of the yaw rate (127 deg
of lag at 5 rad/s) took KD -0.12; leaving the pair out, KD comes out +0.015.  KROLL came out
negative (-0.27, and -0.14 in the searches without the pair at that penalty: with KPHI it then
feeds the roll angle back with a lag, a phase choice for the 9 s swing); with the penalty 0.3 both
are small and positive.  That loop had its phase crossover at the mode, 4.8 rad/s (gain margin
13.7 dB; phase margin 24 deg at 0.96 rad/s); now the phase margin is 47 deg at 1.1 rad/s and there
is no phase crossover (``_lateral_margins``, in the design record and `ppg-sitl gains`).

The turn-rate feed-forward is the inverse steady yaw-rate gain of the plant with the roll
feedback closed, from the nonlinear model's steady turns (``_turn_rate_ff``; the linear model's
value is kept in the design record).

Measured, speed loop (calm, seed 0, box.plan straight legs; before -> after its redesign): brake
sum 0.5-2 Hz 0.0080 -> 0.00022 RMS (1-1.2 Hz 0.0070 -> 0.00006), thrust 0.5-2 Hz 3.5 -> 5.2 N
(altitude KD 87 -> 145), thrust std 14.8 -> 14.4 N, cross-track max/RMS 6.55/2.32 -> 4.97/1.44 m.

Measured, calm air, seed 0 unless said (before -> after the notch design): payload yaw rate in
the 0.5-1 Hz band on box.plan's straight legs 0.64 -> 0.16 deg/s RMS, brake difference there
0.0026 -> 0.00034 (deflection); box.plan cross-track max/RMS 5.2/1.5 -> 4.9/1.4 m (seed 1:
30.3/18.6 -> 5.5/1.8 m); the paper's 90 deg step (in process, seed 1) overshoot 7.5 -> 4.9 deg,
within 2 deg after 23.0 -> 22.9 s, heading within 0.97 -> 0.52 deg after 30 s.

``Gains`` also carries what the controller needs to turn thrust and deflections into
commands (motor curve, brake travel) and the feed-forward trim; everything maps to the AP_*
parameters (:mod:`autopilot.params`).  Offline only: imports the model and scipy.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from autopilot.params import control_defaults

_PARAM = {
    "alt_ki": "AP_ALT_KI", "alt_kp": "AP_ALT_KP", "alt_kd": "AP_ALT_KD", "thrust_ff_N": "AP_THR_FF",
    "spd_ki": "AP_SPD_KI", "spd_kp": "AP_SPD_KP", "spd_kd": "AP_SPD_KD", "brake_ff": "AP_BRK_FF",
    "hdg_ki": "AP_HDG_KI", "hdg_kp": "AP_HDG_KP", "hdg_kd": "AP_HDG_KD",
    "hdg_err_max": "AP_HDG_EMAX", "static_thrust_N": "AP_THR_STATIC", "zero_thrust_airspeed_m_s": "AP_THR_V0",
    "max_deflection": "AP_BRK_MAXDEF", "thrust_max_N": "AP_THR_MAX", "hdg_rate_tau_s": "AP_HDG_RTAU",
    "hdg_rate_ff": "AP_HDG_RFF", "ref_tau_s": "AP_REF_TAU", "hdg_rate_max": "AP_HDG_RMAX",
    "hdg_acc_max": "AP_HDG_AMAX", "hdg_roll_damper": "AP_HDG_KROLL", "hdg_roll_gain": "AP_HDG_KPHI",
    "hdg_notch_rad_s": "AP_HDG_NOTCH", "hdg_notch_zeta": "AP_HDG_NZETA",
}


@dataclass
class Gains:
    alt_ki: float  #: N / (m s)
    alt_kp: float  #: N / m
    alt_kd: float  #: N s / m
    thrust_ff_N: float  #: level-flight trim thrust
    spd_ki: float  #: deflection / (m/s s) (negative: more brake slows)
    spd_kp: float  #: deflection / (m/s)
    spd_kd: float  #: deflection s / (m/s)
    brake_ff: float  #: trim delta_e (sum of the two deflections)
    hdg_ki: float  #: deflection / (rad s)
    hdg_kp: float  #: deflection / rad
    hdg_kd: float  #: deflection s / rad
    hdg_err_max: float = 0.3  #: heading error clip at the integrator, rad
    static_thrust_N: float = 400.0
    zero_thrust_airspeed_m_s: float = 25.0
    max_deflection: float = 0.25
    thrust_max_N: float = 400.0
    hdg_rate_tau_s: float = 0.4  #: low-pass of heading and yaw rate in the heading loop
    hdg_rate_ff: float = 0.5  #: delta_r per rad/s of commanded turn rate (steady-turn trims)
    ref_tau_s: float = 10.0  #: lag of the P parts' zeros behind the set points
    #: turn-rate limit of the heading reference, rad/s, and of its change, rad/s^2: the designed loop
    #: follows its reference (degree of stability ~0.18 1/s), so the reference may reverse within ~10 s,
    #: as the L1 path-following outer loop needs (paper_fig9 by `fly`: 0.12 / 0.02 left the track
    #: intercept ringing, 8 deg within 30 s instead of 21 deg)
    hdg_rate_max: float = 0.2
    hdg_acc_max: float = 0.04
    hdg_roll_damper: float = 0.1  #: brake difference per rad/s of low-passed payload roll rate
    hdg_roll_gain: float = 0.0  #: brake difference per rad of payload roll angle
    hdg_notch_rad_s: float = 0.0  #: notch on the brake difference at the relative-yaw mode (0: none)
    hdg_notch_zeta: float = 0.5  #: the notch's damping (its width)
    info: dict = field(default_factory=dict, compare=False)  #: design record (trim, poles, costs)

    def to_params(self) -> dict[str, float]:
        d = asdict(self)
        return {p: float(d[k]) for k, p in _PARAM.items()}

    @classmethod
    def from_params(cls, values: dict[str, float] | None = None) -> Gains:
        base = control_defaults()
        if values:
            base.update({k: float(v) for k, v in values.items() if k in base})
        return cls(**{k: base[p] for k, p in _PARAM.items()})

    @classmethod
    def default(cls) -> Gains:
        return cls.from_params({})


@dataclass
class Weights:
    """Bryson weights: acceptable excursions of outputs and inputs for a unit reference step."""
    alt_m: float = 3.0
    speed_m_s: float = 1.0
    thrust_N: float = 20.0
    delta_e: float = 0.003
    heading_rad: float = 0.1
    delta_r: float = 0.08
    motor_tau_s: float = 0.3
    brake_tau_s: float = 0.3  #: brake servo (slew-rate limited) and sampling as a first-order lag
    swing_rate_rad_s: float = 0.05  #: relative pitch / yaw rate of the payload under the canopy
    swing_rad: float = 0.05  #: relative pitch / yaw angle
    roll_rate_rad_s: float = 0.05  #: payload roll rate (the lateral swing, ~9 s period, lightly damped)
    lateral_margin: float = 0.08  #: prescribed degree of stability of the heading loop, 1/s
    roll_damper: float = 0.3  #: brake difference per rad/s of (low-passed) payload roll rate (AP_HDG_KROLL)
    rate_filter_s: float = 0.4  #: low-pass of the yaw rate in the heading loop's D part (AP_HDG_RTAU)
    speed_noise_m_s: float = 0.06  #: high-frequency noise of the u_c estimate (closed-loop runs: ~0.063)
    #: the low-pass of u_c in the speed loop's P part (autopilot.control.SPD_U_TAU_S), in the design
    speed_filter_s: float = 0.2
    #: the brake sum's small-signal lag in the speed loop's design: the winch is only slew-rate
    #: limited (1 deflection/s, far above the loop's ~0.01 ripple at 1 Hz), so what lags is the
    #: 50 Hz command hold (the heading loop keeps ``brake_tau_s``)
    brake_sum_tau_s: float = 0.03
    #: the speed loop feeds back the estimator's u_c (the payload's pitot less q_p EK_ARM, scaled by
    #: the EK_UC fit), not the canopy's: ``measured_speed=False`` designs on the canopy's u_c
    measured_speed: bool = True
    #: the brake-difference notch at the payload's relative-yaw mode (``_relative_yaw_mode``), and its
    #: damping (width); ``notch=False`` designs without it (AP_HDG_NOTCH 0)
    notch: bool = True
    notch_zeta: float = 0.5
    #: weight of the heading gains' squared size in the lateral design's cost (1/s per gain^2)
    gain_penalty: float = 0.3


MARGIN = 0.08  #: prescribed degree of stability, 1/s (the relative-yaw mode is lightly damped)


def _lq_cost(A_cl, Q, X0, margin: float = MARGIN) -> float:
    """LQ cost of the closed loop with a prescribed degree of stability: the cost of
    A_cl + MARGIN I, finite only when every pole lies left of -MARGIN; beyond, a large value
    growing with the distance (so the search can walk back to the stable region)."""
    from scipy.linalg import solve_continuous_lyapunov

    worst = float(np.max(np.linalg.eigvals(A_cl).real)) + margin
    if worst > -1e-6:
        return 1e9 * (1.0 + 100.0 * worst)
    As = A_cl + margin * np.eye(A_cl.shape[0])
    P = solve_continuous_lyapunov(As.T, -Q)
    return float(np.trace(P @ X0))


def _servo_design(A, B, C, Cd, q_y, R, x0_gains, signs, Qx=None, margin: float = MARGIN, Ci=None):
    """Optimal I-PD gains for plant (A, B), outputs y = C x (one per input), derivatives Cd x
    (``Ci``: the outputs the integrators take, when not C, e.g. C's before a low-pass).

    Gain vector g = per loop (ki, kp, kd) (>= 0, times ``signs``); u_i = ki z_i - kp y_i - kd yd_i,
    z_i' = r_i - y_i.  The cost is that of the deviation from the steady state after unit steps
    of each reference, summed (``Qx``: a state weight added, e.g. on the relative swing rates).
    Returns (gains (m x 3), cost, closed-loop eigenvalues)."""
    from scipy.optimize import minimize

    n, m = B.shape
    Ci = C if Ci is None else Ci
    # steady state for unit reference steps: A x + B u = 0, Ci x = r
    M = np.block([[A, B], [Ci, np.zeros((m, m))]])
    rhs = np.vstack([np.zeros((n, m)), np.eye(m)])
    ss = np.linalg.lstsq(M, rhs, rcond=None)[0]
    x_ss, u_ss = ss[:n], ss[n:]

    def closed(g):
        G = (np.abs(g).reshape(m, 3)) * np.asarray(signs)[:, None]
        Ki, Kp, Kd = np.diag(G[:, 0]), np.diag(G[:, 1]), np.diag(G[:, 2])
        Kx = Kp @ C + Kd @ Cd  # u = Ki z - Kx x
        A_cl = np.block([[A - B @ Kx, B @ Ki], [-Ci, np.zeros((m, m))]])
        Kfull = np.hstack([-Kx, Ki])
        Q = np.zeros((n + m, n + m))
        Q[:n, :n] = C.T @ np.diag(q_y) @ C
        if Qx is not None:
            Q[:n, :n] += Qx
        Q += Kfull.T @ R @ Kfull
        # initial deviation from the steady state for each unit step
        with np.errstate(divide="ignore", invalid="ignore"):
            z_ss = np.linalg.solve(Ki, u_ss + Kx @ x_ss) if np.all(np.diag(Ki) != 0) else None
        if z_ss is None:
            return A_cl, Q, None, G
        E0 = -np.vstack([x_ss, z_ss])
        return A_cl, Q, E0 @ E0.T, G

    def cost(g):
        A_cl, Q, X0, _ = closed(g)
        if X0 is None:
            return 1e12
        c = _lq_cost(A_cl, Q, X0, margin)
        return c if math.isfinite(c) else 1e15

    g0 = np.abs(np.asarray(x0_gains, float).ravel())
    best = None
    for scale in (1.0, 0.3, 3.0):
        r = minimize(lambda lg: cost(np.exp(np.clip(lg, -30.0, 30.0))), np.log(np.maximum(g0 * scale, 1e-9)), method="Nelder-Mead",
                     options={"maxiter": 4000, "maxfev": 8000, "xatol": 1e-4, "fatol": 1e-8})
        if best is None or r.fun < best.fun:
            best = r
    A_cl, _, _, G = closed(np.exp(np.clip(best.x, -30.0, 30.0)))
    return G, float(best.fun), np.linalg.eigvals(A_cl)


def linear_design_model(vehicle=None, forward_speed_m_s: float = 8.0, alt_msl_m: float = 0.0):
    """Level-flight trim and the payload-state linear model (eq. 54) there."""
    from ppg_sitl.analysis.linear import linearise, payload_model, state_transform
    from ppg_sitl.analysis.trim import trim_forward_speed
    from ppg_sitl.model.model import Model

    model = vehicle if isinstance(vehicle, Model) else Model.load(vehicle or "default") \
        if vehicle is None or isinstance(vehicle, str) else Model(vehicle)
    tr = trim_forward_speed(model, forward_speed_m_s, alt_msl_m=alt_msl_m)
    A, B = linearise(model, tr.X, tr.u, env=model.env(alt_msl_m))
    T = state_transform(model, tr.X)
    Ap, Bp = payload_model(A, B, T)
    return model, tr, Ap, Bp, T


def design_gains(vehicle=None, *, forward_speed_m_s: float = 8.0, alt_msl_m: float = 0.0,
                 weights: Weights | None = None) -> Gains:
    """Design the three I-PD loops for ``vehicle`` (a Vehicle, Model, name or None: default)."""
    from ppg_sitl.analysis.linear import LONG_PAYLOAD, PAYLOAD_STATES

    w = weights or Weights()
    model, tr, Ap, Bp, T = linear_design_model(vehicle, forward_speed_m_s, alt_msl_m)
    veh = model.vehicle
    Ti = np.linalg.inv(T)
    li = [PAYLOAD_STATES.index(s) for s in LONG_PAYLOAD]
    # --- longitudinal: x = [u_p w_p q_p theta_p q_pc theta_pc | h | F | delta_e | u_f],
    #     inputs [F_cmd, delta_e_cmd] through the motor and brake lags; u_f: the speed loop's
    #     low-passed u_c estimate (its P part), the integrator takes the estimate itself
    Al, Bl = Ap[np.ix_(li, li)], Bp[np.ix_(li, [0, 1])]
    xp0 = T @ tr.X[0:13]
    u0, w0, th0 = xp0[0], xp0[2], xp0[11]
    c_hd = np.zeros(6)
    c_hd[0], c_hd[1], c_hd[3] = math.sin(th0), -math.cos(th0), u0 * math.cos(th0) + w0 * math.sin(th0)
    c_uc = Ti[0, li]  # the canopy's u_c from the payload states
    c_est = _speed_estimate_row(u0, w0) if w.measured_speed else c_uc
    n = 10
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    A[0:6, 0:6] = Al
    A[0:6, 7] = Bl[:, 0]  # the thrust acts through the motor lag state
    A[0:6, 8] = Bl[:, 1]  # the brakes through the servo lag state
    A[6, 0:6] = c_hd
    A[7, 7] = -1.0 / w.motor_tau_s
    B[7, 0] = 1.0 / w.motor_tau_s
    A[8, 8] = -1.0 / w.brake_sum_tau_s
    B[8, 1] = 1.0 / w.brake_sum_tau_s
    A[9, 0:6] = c_est / w.speed_filter_s
    A[9, 9] = -1.0 / w.speed_filter_s
    C = np.zeros((2, n))
    C[0, 6] = 1.0
    C[1, 9] = 1.0
    Ci = C.copy()
    Ci[1, 9] = 0.0
    Ci[1, 0:6] = c_est
    Cd = np.zeros((2, n))
    Cd[0, 0:6] = c_hd
    Cd[1, :] = 0.0  # no derivative term on speed (its derivative feeds straight through from the brakes)
    q_y = np.array([1.0 / w.alt_m ** 2, 1.0 / w.speed_m_s ** 2])
    R = np.diag([1.0 / w.thrust_N ** 2, 1.0 / w.delta_e ** 2])
    # the payload's swing relative to the canopy (q_pc, theta_pc) must not be excited: weighted
    Qx = np.zeros((n, n))
    Qx[4, 4] = 1.0 / w.swing_rate_rad_s ** 2
    Qx[5, 5] = 1.0 / w.swing_rad ** 2
    # DC gain signs: thrust climbs, brake slows
    G_lon, J_lon, ev_lon = _servo_design(A, B, C, Cd, q_y, R, [[2.0, 20.0, 40.0], [0.02, 0.03, 0.0]],
                                         [1.0, -1.0], Qx, Ci=Ci)
    At, Bt, Ct, Cdt, Qt = lateral_design_model(Ap, Bp, w)
    # the heading loop: I-PD on the (low-passed) heading and yaw rate plus roll-rate and roll-angle
    # feedback, the five gains chosen for the largest degree of stability of the closed loop (the
    # payload's lateral swing, ~9 s, and its relative yaw, ~5 rad/s, are lightly damped: an LQ
    # servo with the heading, yaw-rate and roll-rate loops alone stalls at ~0.08 1/s, which leaves
    # a 90 deg turn ringing for a minute; the payload's roll angle is what damps the swing)
    At0 = lateral_design_model(Ap, Bp, _with(w, roll_damper=0.0))[0]
    yaw_mode = _relative_yaw_mode(Ap)
    notch = abs(yaw_mode) if w.notch else 0.0
    G_hdg, margin_lat, ev_lat = _lateral_design(At0, w, notch, yaw_mode if notch else None)
    ff_lin = _lateral_rate_ff(At0, w, G_hdg)
    ff_lat, ff_points = _turn_rate_ff(model, tr, G_hdg, alt_msl_m)
    # speed: the brake sum flies only ~0.013 above its lower stop at the trim, so the P part's response
    # to the noise of the u_c estimate (~0.06 m/s) is clipped on one side and rectified into extra
    # brake (u_c settles low, the loop limit-cycles on the stop): |Kp_u| is capped at de* / sigma_u
    spd_kp = float(G_lon[1, 1])
    cap = float(tr.brake_left + tr.brake_right) / w.speed_noise_m_s
    if abs(spd_kp) > cap:
        spd_kp = math.copysign(cap, spd_kp)
        ev_lon = _ipd_poles(A, B, C, Cd, np.array([[G_lon[0, 0], G_lon[0, 1], G_lon[0, 2]],
                                                   [G_lon[1, 0], spd_kp, 0.0]]), Ci)
    info = {
        "trim": {k: float(v) for k, v in tr.summary().items()},
        "forward_speed_m_s": float(forward_speed_m_s),
        "poles_longitudinal": [complex(e) for e in ev_lon],
        "poles_lateral": [complex(e) for e in ev_lat],
        "lateral_degree_of_stability": margin_lat,
        "relative_yaw_mode": {"eigenvalue": [yaw_mode.real, yaw_mode.imag], "rad_s": abs(yaw_mode),
                              "zeta": -yaw_mode.real / abs(yaw_mode)},
        "lateral_margins": _lateral_margins(At0, w, G_hdg, notch),
        "longitudinal_margins": _longitudinal_margins(A, B, C, Cd, Ci, np.array(
            [[G_lon[0, 0], G_lon[0, 1], G_lon[0, 2]], [G_lon[1, 0], spd_kp, 0.0]])),
        "speed_kp_lq": float(G_lon[1, 1]),
        "hdg_rate_ff_linear": ff_lin,
        "hdg_rate_ff_turn_trims": ff_points,
        "cost_longitudinal": J_lon,
        "weights": asdict(w),
    }
    mot = veh.motor
    return Gains(
        alt_ki=float(G_lon[0, 0]), alt_kp=float(G_lon[0, 1]), alt_kd=float(G_lon[0, 2]),
        thrust_ff_N=float(tr.thrust_N),
        spd_ki=float(G_lon[1, 0]), spd_kp=float(spd_kp), spd_kd=0.0,
        brake_ff=float(tr.brake_left + tr.brake_right),
        hdg_ki=float(G_hdg[0]), hdg_kp=float(G_hdg[1]), hdg_kd=float(G_hdg[2]),
        hdg_roll_damper=float(G_hdg[3]), hdg_roll_gain=float(G_hdg[4]), hdg_rate_ff=ff_lat,
        static_thrust_N=float(mot.static_thrust_N), zero_thrust_airspeed_m_s=float(mot.zero_thrust_airspeed_m_s),
        max_deflection=float(veh.brakes.max_deflection), thrust_max_N=float(mot.static_thrust_N),
        hdg_rate_tau_s=float(w.rate_filter_s),
        hdg_notch_rad_s=float(notch), hdg_notch_zeta=float(w.notch_zeta),
        info=info,
    )


def _with(w: Weights, **changes) -> Weights:
    d = asdict(w)
    d.update(changes)
    return Weights(**d)


def _speed_estimate_row(u_p: float, w_p: float) -> np.ndarray:
    """The estimator's u_c (autopilot.ekf_kernel.outputs) linearised over the longitudinal payload
    states [u_p w_p q_p theta_p q_pc theta_pc] at the trim's payload air velocity (u_p, w_p): the
    airspeed |(u_p - q_p EK_ARM, w_p)| times the EK_UC fit.  It does not see the canopy's pitch
    relative to the payload (q_pc, theta_pc), which the brake sum drives first: over the brake sum
    at 1.1 Hz it is 1.8 times the canopy's u_c and ~30 deg ahead (closed-loop runs: 5.9 / 3.0 at
    59 / 92 deg; this row with the model: 5.6 / 3.1 at 52 / 84 deg)."""
    from autopilot.params import estimator_defaults

    e = estimator_defaults()
    V = math.hypot(u_p, w_p)
    k0, k1, v0 = e["EK_UC_K0"], e["EK_UC_K1"], e["EK_UC_U0"]
    duc = k0 + k1 * (V - v0) + k1 * V
    row = np.zeros(6)
    row[0], row[1], row[2] = duc * u_p / V, duc * w_p / V, -duc * e["EK_ARM"] * u_p / V
    return row


def _relative_yaw_mode(Ap) -> complex:
    """The eigenvalue (upper half plane) of the lateral payload-state model whose mode is most the
    payload's yaw relative to the canopy (largest share of r_pc in its unit-normalised payload-state
    eigenvector): ~-0.16 + 5.0j at u_c = 8 m/s, zeta 0.03, period 1.25 s."""
    from ppg_sitl.analysis.linear import LAT_PAYLOAD, PAYLOAD_STATES

    ti = [PAYLOAD_STATES.index(s) for s in LAT_PAYLOAD]
    ev, V = np.linalg.eig(Ap[np.ix_(ti, ti)])
    k = LAT_PAYLOAD.index("r_pc")
    share = [abs(V[k, i]) / np.linalg.norm(V[:, i]) if ev[i].imag > 0 else -1.0 for i in range(len(ev))]
    return complex(ev[int(np.argmax(share))])


def _ipd_poles(A, B, C, Cd, G, Ci=None) -> np.ndarray:
    """Closed-loop eigenvalues of the I-PD loops u_i = ki z_i - kp y_i - kd yd_i, z_i' = r_i - y_i
    (G: rows (ki, kp, kd), signed)."""
    m = B.shape[1]
    Kx = np.diag(G[:, 1]) @ C + np.diag(G[:, 2]) @ Cd
    A_cl = np.block([[A - B @ Kx, B @ np.diag(G[:, 0])], [-(C if Ci is None else Ci), np.zeros((m, m))]])
    return np.linalg.eigvals(A_cl)


_LAT_STARTS = ((0.026, 0.023, 0.033, 0.3, 0.0), (0.01, 0.05, 0.05, 0.1, 0.0), (0.003, 0.02, 0.01, 0.0, 0.0),
               (0.026, 0.023, 0.033, 0.3, 0.05), (0.01, 0.05, 0.05, 0.1, 0.05), (0.003, 0.02, 0.01, 0.0, 0.05),
               (0.026, 0.023, 0.033, 0.3, -0.05), (0.01, 0.05, 0.05, 0.1, -0.05), (0.003, 0.02, 0.01, 0.0, -0.05))


def _lateral_closed(At0, w: Weights, gains, notch_rad_s: float = 0.0) -> np.ndarray:
    """The heading loop closed: plant At0 (:func:`lateral_design_model` without the roll damper),
    delta_r = N(s) (ki z - kp psi_f - kd r_f - kroll p_f - kphi phi_p), z' = psi_r - psi_f, with
    N(s) = (s^2 + wn^2) / (s^2 + 2 zeta wn s + wn^2) the notch at ``notch_rad_s`` (0: none; damping
    ``w.notch_zeta``).  States: At0's, then the notch's two (when present), then the integrator z."""
    ki, kp, kd, kroll, kphi = gains
    n0 = At0.shape[0]
    nn = 2 if notch_rad_s > 0.0 else 0
    n = n0 + nn + 1
    A_cl = np.zeros((n, n))
    A_cl[:n0, :n0] = At0
    c = np.zeros(n)  # the raw command, a row over the closed loop's states
    c[9], c[10], c[11], c[3], c[n - 1] = -kp, -kd, -kroll, -kphi, ki
    b = 1.0 / w.brake_tau_s
    if nn:
        z1, z2 = n0, n0 + 1
        wn, k = notch_rad_s, 2.0 * w.notch_zeta
        A_cl[z1, z2] = 1.0
        A_cl[z2, z1] = -wn * wn
        A_cl[z2, z2] = -k * wn
        A_cl[z2, :] += c
        c = c.copy()
        c[z2] -= k * wn
    A_cl[7, :] += b * c
    A_cl[n - 1, 9] = -1.0
    return A_cl


def _lateral_margins(At0, w: Weights, gains, notch_rad_s: float = 0.0) -> dict:
    """Stability margins of the heading loop broken at the brake-difference command (the servo's
    input): L(s) = -c (sI - A_ol)^-1 b over 0.01-100 rad/s.  Returns the phase margin (deg: the
    smallest angle between L and -1 over all gain crossovers |L| = 1) and where, and the gain
    margin (dB: the smallest gain change, up or down, that puts L on -1 at a phase crossover)
    and where."""
    A_cl = _lateral_closed(At0, w, gains, notch_rad_s)
    n = A_cl.shape[0]
    b = 1.0 / w.brake_tau_s
    A_ol = A_cl.copy()
    A_ol[7, :] = 0.0
    A_ol[7, :At0.shape[0]] = At0[7, :]
    c = (A_cl[7, :] - A_ol[7, :]) / b  # the (notched) command
    bv = np.zeros(n)
    bv[7] = b
    return _margins(A_ol, c, bv)


def _margins(A_ol, c, bv) -> dict:
    """Phase and gain margins of the loop L(s) = -c (sI - A_ol)^-1 bv over 0.01-100 rad/s (see
    :func:`_lateral_margins`)."""
    n = A_ol.shape[0]
    wgrid = np.logspace(-2, 2, 4000)
    L = np.array([-c @ np.linalg.solve(1j * om * np.eye(n) - A_ol, bv) for om in wgrid])
    mag, ph = np.abs(L), np.unwrap(np.angle(L))
    out = {"phase_margin_deg": None, "gain_crossover_rad_s": None,
           "gain_margin_db": None, "phase_crossover_rad_s": None}  # None: no crossover
    for k in range(len(wgrid) - 1):
        if (mag[k] - 1.0) * (mag[k + 1] - 1.0) <= 0.0:
            pm = 180.0 - abs((math.degrees(ph[k]) + 180.0) % 360.0 - 180.0)
            if out["phase_margin_deg"] is None or pm < out["phase_margin_deg"]:
                out["phase_margin_deg"], out["gain_crossover_rad_s"] = pm, float(wgrid[k])
        a0 = (math.degrees(ph[k]) + 180.0) % 360.0
        a1 = (math.degrees(ph[k + 1]) + 180.0) % 360.0
        if abs(a1 - a0) < 180.0 and (a0 - 180.0) * (a1 - 180.0) <= 0.0 and mag[k] > 0.0:
            gm = abs(20.0 * math.log10(mag[k]))
            if out["gain_margin_db"] is None or gm < out["gain_margin_db"]:
                out["gain_margin_db"], out["phase_crossover_rad_s"] = gm, float(wgrid[k])
    return out


def _longitudinal_margins(A, B, C, Cd, Ci, G) -> dict:
    """Margins of the altitude loop broken at the thrust command and of the speed loop broken at
    the brake-sum command (the other loop closed): the I-PD loops u_i = ki z_i - kp y_i - kd yd_i
    (G rows (ki, kp, kd), signed) on the design plant, each actuator's lag state fed by B."""
    n, m = B.shape
    Kx = np.diag(G[:, 1]) @ C + np.diag(G[:, 2]) @ Cd
    Ki = np.diag(G[:, 0])
    out = {}
    for j, name in enumerate(("altitude", "speed")):
        keep = np.ones(m)
        keep[j] = 0.0  # loop j open: its command is the loop's output, not fed to the plant
        Bk = B * keep
        A_ol = np.block([[A - Bk @ Kx, Bk @ Ki], [-Ci, np.zeros((m, m))]])
        c = np.hstack([-Kx[j], Ki[j]])
        bv = np.hstack([B[:, j], np.zeros(m)])
        out[name] = _margins(A_ol, c, bv)
    return out


def _lateral_design(At0, w: Weights, notch_rad_s: float = 0.0, yaw_mode: complex | None = None):
    """(ki, kp, kd, kroll, kphi) giving the closed heading loop its largest degree of stability (the
    slowest pole's decay rate), from fixed starting points (deterministic), with a penalty
    ``w.gain_penalty`` on the gains' size (it picks the gentlest of near-equal designs, and bounds
    how much sensor noise the loop feeds to the brakes).

    With the notch (``yaw_mode``: the open-loop relative-yaw eigenvalue) the pole pair nearest that
    mode is left out of the degree of stability: the notch takes the loop off it, so it keeps about
    the plant's own damping whatever the gains; it is only held no less damped than in open loop.
    Without that exclusion the search spends the gains on moving that pair: its real part ties with
    the slowest modes (-0.178 with the previous design, -0.163 in open loop), and the design that
    does so (KD -0.12, KROLL -0.27 without the notch) injects noise at the mode.
    Returns (gains, degree, eigenvalues)."""
    from scipy.optimize import minimize

    def slowest(g):
        ev = np.linalg.eigvals(_lateral_closed(At0, w, g, notch_rad_s))
        if yaw_mode is None:
            return float(np.max(ev.real))
        i = int(np.argmin(np.abs(ev - yaw_mode)))
        j = int(np.argmin(np.abs(ev - np.conj(yaw_mode))))
        rest = np.delete(ev, [i, j] if i != j else [i])
        return float(np.max(rest.real)) + 10.0 * max(0.0, float(ev[i].real) - yaw_mode.real)

    def cost(g):
        return slowest(g) + w.gain_penalty * float(np.dot(g, g))

    best = None
    for g0 in _LAT_STARTS:
        r = minimize(cost, np.asarray(g0, float), method="Nelder-Mead",
                     options={"maxfev": 3000, "xatol": 1e-6, "fatol": 1e-8})
        if best is None or r.fun < best.fun:
            best = r
    g = best.x
    return g, -slowest(g), np.linalg.eigvals(_lateral_closed(At0, w, g, notch_rad_s))


def _lateral_rate_ff(At0, w: Weights, gains) -> float:
    """delta_r per rad/s of commanded turn rate: the inverse of the steady yaw-rate gain of the plant
    with the roll-rate and roll-angle feedback closed (in a steady turn they hold a share of the
    brake difference that the feed-forward must supply)."""
    A = _lateral_closed(At0, w, (0.0, 0.0, 0.0, gains[3], gains[4]))[:-1, :-1]
    B = np.zeros(A.shape[0])
    B[7] = 1.0 / w.brake_tau_s
    keep = [i for i in range(A.shape[0]) if i not in (6, 9)]  # drop the heading states (integrators)
    xs = -np.linalg.solve(A[np.ix_(keep, keep)], B[keep])
    return float(1.0 / xs[keep.index(2)])


#: brake differences of the steady-turn trims behind the turn-rate feed-forward: turn rates of
#: ~3-10 deg/s at 8 m/s (a 60-80 m circle turns at 6-8 deg/s in calm air, the paper's step at up to
#: 11.5 deg/s).  Fitted over 3-18 deg/s (a 60 m loiter's downwind half in 4 m/s of wind) it is
#: 0.794: that circle is held ~2 m closer, but the short track turns of fly figure-eight.waypoints
#: fall behind (max cross-track 13 -> 12-19 m; 8 with the linear model's 0.98)
FF_TURN_DELTA_R = (0.03, 0.06, 0.09)


def _turn_rate_ff(model, level, gains, alt_msl_m: float) -> tuple[float, list]:
    """delta_r per rad/s of commanded turn rate from the model's steady turns (``trim_turn`` at the
    level-flight thrust, one line pulled): in each, the brake difference the loop must command is
    the trim's delta_r plus what the roll-rate and roll-angle feedback take away (k_roll p_p +
    k_phi phi_p, payload axes); the feed-forward is the least-squares slope of that against the
    payload yaw rate r_p, through the origin.  The linearisation at straight flight
    (:func:`_lateral_rate_ff`, ~0.98) over-predicts it by ~15 %: a 90 deg heading step ran ~20 deg
    past its reference, and a loiter turned 15-20 deg ahead of its set point."""
    from ppg_sitl.analysis.trim import TrimError, trim_turn
    from ppg_sitl.model.dynamics import IP, IPHI, IPSPC, ITHE, ITHPC
    from ppg_sitl.model.frames import C_bn, T_pc, euler_from_C_bn

    kroll, kphi = float(gains[3]), float(gains[4])
    pts = []
    for dr in FF_TURN_DELTA_R:
        try:
            t = trim_turn(model, dr, thrust_N=float(level.thrust_N), alt_msl_m=alt_msl_m)
        except TrimError:
            continue
        X = t.X
        Tt = T_pc(X[ITHPC], X[IPSPC]).T  # canopy -> payload axes
        phi_p = float(euler_from_C_bn(Tt @ C_bn(X[IPHI], X[ITHE], 0.0))[0])
        w_p = Tt @ X[IP:IP + 3]
        need = dr + kroll * float(w_p[0]) + kphi * phi_p
        pts.append((float(w_p[2]), need))
    if not pts:
        raise TrimError("no steady turn for the turn-rate feed-forward")
    r = np.array([p[0] for p in pts])
    need = np.array([p[1] for p in pts])
    return float(np.dot(r, need) / np.dot(r, r)), [list(p) for p in pts]


def lateral_design_model(Ap, Bp, w: Weights):
    """The heading loop's design plant from the payload-state model: x = [v_p p_p r_p phi_p r_pc psi_pc
    psi_p | delta_r | r_f1 | psi_f | r_f | p_f], input delta_r_cmd; returns (At, Bt, Ct, Cdt, Qt)."""
    from ppg_sitl.analysis.linear import LAT_PAYLOAD, PAYLOAD_STATES

    ti = [PAYLOAD_STATES.index(s) for s in LAT_PAYLOAD]
    # lateral: x = [v_p p_p r_p phi_p r_pc psi_pc psi_p | delta_r | r_f1 | psi_f | r_f | p_f], input delta_r_cmd,
    #     output psi_p and its rate, both low-passed (psi_f, r_f)
    At0, Bt0 = Ap[np.ix_(ti, ti)], Bp[np.ix_(ti, [2])]
    nt = 12
    At = np.zeros((nt, nt))
    At[0:7, 0:7] = At0
    At[0:7, 7] = Bt0[:, 0]
    At[7, 7] = -1.0 / w.brake_tau_s
    # heading and yaw rate reach the loop low-passed (the yaw rate twice, tau rate_filter_s
    # each): the payload's relative yaw (~5 rad/s, lightly damped) must not be fed back
    tf = w.rate_filter_s
    At[8, 0:7] = At0[6, :] / tf  # r_f1
    At[8, 8] = -1.0 / tf
    At[10, 8] = 1.0 / tf  # r_f (second stage)
    At[10, 10] = -1.0 / tf
    At[9, 6] = 1.0 / tf  # psi_f
    At[9, 9] = -1.0 / tf
    # roll damper: delta_r -= k_roll p_f (payload roll rate, low-passed once): heading and yaw-rate
    # feedback both take damping from the lightly damped lateral swing (~9 s), roll rate adds it
    At[11, 1] = 1.0 / tf
    At[11, 11] = -1.0 / tf
    At[7, 11] = -w.roll_damper / w.brake_tau_s
    Bt = np.zeros((nt, 1))
    Bt[7, 0] = 1.0 / w.brake_tau_s
    Ct = np.zeros((1, nt))
    Ct[0, 9] = 1.0
    Cdt = np.zeros((1, nt))
    Cdt[0, 10] = 1.0
    Qt = np.zeros((nt, nt))
    Qt[4, 4] = 1.0 / w.swing_rate_rad_s ** 2  # r_pc
    Qt[5, 5] = 1.0 / w.swing_rad ** 2  # psi_pc
    Qt[1, 1] = 1.0 / w.roll_rate_rad_s ** 2  # p_p: damps the lateral (Dutch-roll-like) swing
    return At, Bt, Ct, Cdt, Qt


def fit_forward_speed(vehicle=None, alt_msl_m: float = 0.0) -> dict[str, float]:
    """Fit u_c / V = cos(alpha_c) = K0 + K1 (V - U0) over the model's straight trims (level
    flight at u_c 7..9 m/s and the braked glides); returns the EK_UC_* parameters."""
    from ppg_sitl.analysis.trim import TrimError, trim_forward_speed, trim_glide
    from ppg_sitl.model.model import Model

    model = Model.load(vehicle or "default") if vehicle is None or isinstance(vehicle, str) else (
        vehicle if isinstance(vehicle, Model) else Model(vehicle))
    trims = []
    for U in np.arange(7.0, 9.3, 0.25):
        try:
            trims.append(trim_forward_speed(model, float(U), alt_msl_m=alt_msl_m))
        except TrimError:
            pass
    for b in (0.0, 0.05, 0.1, 0.15, 0.2):
        try:
            trims.append(trim_glide(model, brake=b, alt_msl_m=alt_msl_m))
        except TrimError:
            pass
    V = np.array([t.airspeed_m_s for t in trims])
    uc = np.array([t.X[0] for t in trims])
    U0 = 8.4
    k1, k0 = np.polyfit(V - U0, uc / V, 1)
    return {"EK_UC_K0": float(k0), "EK_UC_K1": float(k1), "EK_UC_U0": U0,
            "max_error_m_s": float(np.max(np.abs(V * (k0 + k1 * (V - U0)) - uc)))}
