"""Compiled update of the I-PD loops (see :mod:`autopilot.control` for the design).

:func:`update` is :meth:`autopilot.control.Controller.update`'s arithmetic in one numba call: the
same floating-point operations in the same order (no fastmath), on a float64 state array
(integrators, filters, references, the notch's states and key: the S_* indices), a float64 gains
array packed when the gains change (:func:`pack_gains`, the G_* indices) and the navigation and
set-point scalars; it writes the command (brake left, brake right, throttle) into ``out``.
Interpreted (``NUMBA_DISABLE_JIT=1``) it is plain Python float code with the same results.
"""

from __future__ import annotations

import math

import numba
import numpy as np

import ppg_sitl  # noqa: F401  (points numba's cache at the project's directory first)

_RHO0 = 1.225
#: see autopilot.control (the same values)
HDG_SLEW_RAD = 0.1
SPD_U_TAU_S = 0.2
HDG_SLEW_RATE_FRAC = 0.25

# state array
(S_I_ALT, S_I_SPD, S_I_HDG, S_ENGAGED, S_P_ALT, S_P_SPD, S_P_HDG, S_U_PREV, S_U_F, S_PSI_F,
 S_R_F1, S_R_F, S_P_F, S_RR_F1, S_RR_F, S_N_IC1, S_N_IC2, S_N_KEYED, S_N_DT, S_N_W, S_N_ZETA,
 S_N_A1, S_N_A2, S_N_A3, S_N_K, S_PSI_REF, S_PSI_REF_RATE, S_THRUST, S_DELTA_E, S_DELTA_R,
 S_E_ALT, S_E_SPD, S_E_HDG) = range(33)
N_STATE = 33

# gains array
(G_THRUST_MAX, G_THRUST_FF, G_ALT_KP, G_ALT_KD, G_ALT_KI, G_BRAKE_FF, G_SPD_KP, G_SPD_KD,
 G_SPD_KI, G_HDG_RATE_TAU, G_HDG_RATE_MAX, G_HDG_ACC_MAX, G_HDG_ERR_MAX, G_HDG_KP, G_HDG_KD,
 G_HDG_KI, G_HDG_ROLL_DAMPER, G_HDG_ROLL_GAIN, G_NOTCH_W, G_NOTCH_ZETA, G_MAX_DEFLECTION,
 G_STATIC_THRUST, G_ZERO_THRUST_V, G_REF_TAU, G_RATE_FF) = range(25)
N_GAINS = 25

_jit = numba.njit(cache=True, fastmath=False)


def pack_gains(g, ref_tau_s: float, heading_rate_ff: float) -> np.ndarray:
    """The gains (autopilot.gains.Gains) and the effective AP_REF_TAU / AP_HDG_RFF as an array."""
    a = np.empty(N_GAINS)
    a[G_THRUST_MAX] = g.thrust_max_N
    a[G_THRUST_FF] = g.thrust_ff_N
    a[G_ALT_KP] = g.alt_kp
    a[G_ALT_KD] = g.alt_kd
    a[G_ALT_KI] = g.alt_ki
    a[G_BRAKE_FF] = g.brake_ff
    a[G_SPD_KP] = g.spd_kp
    a[G_SPD_KD] = g.spd_kd
    a[G_SPD_KI] = g.spd_ki
    a[G_HDG_RATE_TAU] = g.hdg_rate_tau_s
    a[G_HDG_RATE_MAX] = g.hdg_rate_max
    a[G_HDG_ACC_MAX] = g.hdg_acc_max
    a[G_HDG_ERR_MAX] = g.hdg_err_max
    a[G_HDG_KP] = g.hdg_kp
    a[G_HDG_KD] = g.hdg_kd
    a[G_HDG_KI] = g.hdg_ki
    a[G_HDG_ROLL_DAMPER] = g.hdg_roll_damper
    a[G_HDG_ROLL_GAIN] = g.hdg_roll_gain
    a[G_NOTCH_W] = g.hdg_notch_rad_s
    a[G_NOTCH_ZETA] = g.hdg_notch_zeta
    a[G_MAX_DEFLECTION] = g.max_deflection
    a[G_STATIC_THRUST] = g.static_thrust_N
    a[G_ZERO_THRUST_V] = g.zero_thrust_airspeed_m_s
    a[G_REF_TAU] = ref_tau_s
    a[G_RATE_FF] = heading_rate_ff
    return a


_warm = False


def warm() -> None:
    """Load (or compile) :func:`update` once per process with the argument types the controller
    passes (C-contiguous float64 arrays, floats, bools), so that its first call in a flight does
    not load it inside the control loop."""
    global _warm
    if _warm:
        return
    _warm = True
    st, out = np.zeros(N_STATE), np.zeros(3)
    g = np.ones(N_GAINS)
    update(st, g, out, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, 0.0, True)


@_jit
def isa_density(alt_m):
    """ISA troposphere density, kg/m^3 (the controller's own copy: no model import at run time)."""
    h = min(max(alt_m, -1000.0), 11000.0)
    t = 288.15 - 0.0065 * h
    return _RHO0 * (t / 288.15) ** 4.2558797


@_jit
def wrap_pi(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def thrust(g, s, V, rho):
    if s <= 0.0:
        return 0.0
    return (g[G_STATIC_THRUST] * s * s * max(0.0, 1.0 - V / (s * g[G_ZERO_THRUST_V])) * rho
            / _RHO0)


@_jit
def throttle_for(g, F, V, rho):
    """Throttle (rotor speed fraction) giving thrust F at airspeed V: the root of
    Ts rho/rho0 (s^2 - s V/V0) = F."""
    if F <= 0.0:
        return 0.0
    a = V / g[G_ZERO_THRUST_V]
    c = F / (g[G_STATIC_THRUST] * rho / _RHO0)
    s = 0.5 * (a + math.sqrt(a * a + 4.0 * c))
    return min(max(s, 0.0), 1.0)


@_jit
def notch(st, g, x, dt):
    """The brake-difference notch (see autopilot.control.Controller._notch)."""
    if dt <= 0.0:
        return x - 2.0 * g[G_NOTCH_ZETA] * st[S_N_IC1] if st[S_N_KEYED] != 0.0 else x
    w = g[G_NOTCH_W]
    zeta = g[G_NOTCH_ZETA]
    if not (st[S_N_KEYED] != 0.0 and dt == st[S_N_DT] and w == st[S_N_W]
            and zeta == st[S_N_ZETA]):
        gg = math.tan(0.5 * w * dt)
        k = 2.0 * zeta
        a1 = 1.0 / (1.0 + gg * (gg + k))
        if st[S_N_KEYED] == 0.0:  # engage at rest on the present command
            st[S_N_IC1] = 0.0
            st[S_N_IC2] = x
        st[S_N_KEYED] = 1.0
        st[S_N_DT] = dt
        st[S_N_W] = w
        st[S_N_ZETA] = zeta
        st[S_N_A1] = a1
        st[S_N_A2] = gg * a1
        st[S_N_A3] = gg * gg * a1
        st[S_N_K] = k
    a1 = st[S_N_A1]
    a2 = st[S_N_A2]
    a3 = st[S_N_A3]
    k = st[S_N_K]
    n1 = st[S_N_IC1]
    n2 = st[S_N_IC2]
    v3 = x - n2
    v1 = a1 * n1 + a2 * v3
    v2 = n2 + a2 * n1 + a3 * v3
    st[S_N_IC1] = 2.0 * v1 - n1
    st[S_N_IC2] = 2.0 * v2 - n2
    return x - k * v1


@_jit
def update(st, g, out, dt, h, u, psi, r, p, V, alt_rate, roll, sp_alt, sp_u, sp_hdg,
           throttle_enabled, sp_rate, freeze):
    """One control step; ``out`` <- (brake left, brake right, throttle) as command fractions."""
    if dt < 0.0:
        dt = 0.0
    if st[S_ENGAGED] == 0.0:
        st[S_P_ALT] = h
        st[S_P_SPD] = u
        st[S_P_HDG] = psi
        st[S_U_PREV] = u
        st[S_U_F] = u
        st[S_PSI_F] = psi
        st[S_R_F1] = r
        st[S_R_F] = r
        st[S_PSI_REF] = psi
        st[S_ENGAGED] = 1.0
    tf = g[G_HDG_RATE_TAU]
    c = 1.0 if tf <= dt else dt / tf
    st[S_R_F1] += c * (r - st[S_R_F1])
    st[S_R_F] += c * (st[S_R_F1] - st[S_R_F])
    st[S_P_F] += c * (p - st[S_P_F])
    psi_f = wrap_pi(st[S_PSI_F] + c * wrap_pi(psi - st[S_PSI_F]))
    st[S_PSI_F] = psi_f
    tau = g[G_REF_TAU]
    f = 1.0 if tau <= dt else dt / tau
    st[S_P_ALT] += f * (sp_alt - st[S_P_ALT])
    st[S_P_SPD] += f * (sp_u - st[S_P_SPD])
    st[S_P_HDG] = st[S_PSI_REF]
    cu = 1.0 if SPD_U_TAU_S <= dt else dt / SPD_U_TAU_S
    st[S_U_F] += cu * (u - st[S_U_F])
    u_f = st[S_U_F]
    du = (u_f - st[S_U_PREV]) / dt if dt > 0.0 else 0.0
    st[S_U_PREV] = u_f

    # --- altitude by thrust
    e_h = sp_alt - h
    st[S_E_ALT] = e_h
    rho = isa_density(h)
    if V < 0.0:
        V = 0.0
    t_max = thrust(g, 1.0, V, rho)
    if g[G_THRUST_MAX] < t_max:
        t_max = g[G_THRUST_MAX]
    F = g[G_THRUST_FF] + st[S_I_ALT] - g[G_ALT_KP] * (h - st[S_P_ALT]) - g[G_ALT_KD] * alt_rate
    if throttle_enabled:
        push = g[G_ALT_KI] * e_h
        if not ((F >= t_max and push > 0.0) or (F <= 0.0 and push < 0.0)):
            st[S_I_ALT] += push * dt
    F = 0.0 if F < 0.0 else t_max if F > t_max else F
    st[S_THRUST] = F if throttle_enabled else 0.0
    throttle = throttle_for(g, F, V, rho) if throttle_enabled else 0.0

    # --- speed by the brake sum, heading by the brake difference
    e_u = sp_u - u
    st[S_E_SPD] = e_u
    de = g[G_BRAKE_FF] + st[S_I_SPD] - g[G_SPD_KP] * (u_f - st[S_P_SPD]) - g[G_SPD_KD] * du
    st[S_E_HDG] = wrap_pi(sp_hdg - psi)
    rmax = g[G_HDG_RATE_MAX]
    psi_ref = st[S_PSI_REF]
    err = wrap_pi(sp_hdg - psi_ref)
    amax = g[G_HDG_ACC_MAX]
    stop = math.sqrt(2.0 * amax * abs(err))
    want = math.copysign(rmax if rmax < stop else stop, err) + sp_rate
    prev = st[S_PSI_REF_RATE]
    dmax = amax * dt
    r_ff = prev - dmax if want < prev - dmax else prev + dmax if want > prev + dmax else want
    if dt > 0.0 and abs(err) < abs(r_ff - sp_rate) * dt:  # arrive exactly
        r_ff = sp_rate + err / dt
    psi_ref = wrap_pi(psi_ref + r_ff * dt)
    st[S_PSI_REF] = psi_ref
    st[S_PSI_REF_RATE] = r_ff
    e_p = wrap_pi(psi_ref - psi_f)
    emax = g[G_HDG_ERR_MAX]
    e_pc = -emax if e_p < -emax else emax if e_p > emax else e_p
    st[S_RR_F1] += c * (r_ff - st[S_RR_F1])
    st[S_RR_F] += c * (st[S_RR_F1] - st[S_RR_F])
    dr = (g[G_RATE_FF] * r_ff + st[S_I_HDG] - g[G_HDG_KP] * wrap_pi(psi_f - st[S_P_HDG])
          - g[G_HDG_KD] * (st[S_R_F] - st[S_RR_F]) - g[G_HDG_ROLL_DAMPER] * st[S_P_F]
          - g[G_HDG_ROLL_GAIN] * roll)
    if g[G_NOTCH_W] > 0.0:
        dr = notch(st, g, dr, dt)
    full = g[G_MAX_DEFLECTION]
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
    push_u = g[G_SPD_KI] * e_u
    if not ((de_eff < de - 1e-9 and push_u > 0.0) or (de_eff > de + 1e-9 and push_u < 0.0)):
        st[S_I_SPD] += push_u * dt
    push_p = g[G_HDG_KI] * e_pc
    if sp_rate != 0.0:
        slewing = abs(err) > HDG_SLEW_RAD
    else:
        slewing = abs(r_ff) > HDG_SLEW_RATE_FRAC * rmax
    if freeze and slewing:
        push_p = 0.0
    if not ((dr_eff < dr - 1e-9 and push_p > 0.0) or (dr_eff > dr + 1e-9 and push_p < 0.0)):
        st[S_I_HDG] += push_p * dt
    st[S_DELTA_E] = de_eff
    st[S_DELTA_R] = dr_eff
    out[0] = dl_c / full
    out[1] = dr_c / full
    out[2] = throttle
