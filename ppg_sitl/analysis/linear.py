"""Linearisation at trim, longitudinal/lateral blocks, modes and the payload-state model (eqs. 37-54).

* :func:`linearise` gives A_c (13x13) and B_c (13x3) of eq. (38) for the
  canopy states x_c = [u v w p q r q_pc r_pc theta_pc psi_pc phi_c theta_c psi_c]
  and the paper's inputs u = [F_pthX, delta_e, delta_r], by central
  differences of the non-linear model.
* :func:`split` rearranges them into the blocks of eqs. (39)-(40).
* :func:`state_transform` is T of eq. (53): the Jacobian at trim of the exact
  canopy-to-payload map built from eqs. (41)-(47), so that x_p = T x_c
  (to first order) with x_p = [V_p, omega_p, q_pc, r_pc, theta_pc, psi_pc,
  phi_p, theta_p, psi_p].  ``payload_model`` gives A_p = T A_c T^-1,
  B_p = T B_c of eq. (54).
* :func:`modes` names the eigenvalues as in Table 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ppg_sitl.model.frames import C_bn, T_pc, euler_from_C_bn
from ppg_sitl.model.model import Model, paper_to_physical, physical_to_paper
from ppg_sitl.model.packing import L_C, L_P

CANOPY_STATES = ["u_c", "v_c", "w_c", "p_c", "q_c", "r_c", "q_pc", "r_pc", "theta_pc", "psi_pc",
                 "phi_c", "theta_c", "psi_c"]
PAYLOAD_STATES = ["u_p", "v_p", "w_p", "p_p", "q_p", "r_p", "q_pc", "r_pc", "theta_pc", "psi_pc",
                  "phi_p", "theta_p", "psi_p"]
INPUTS = ["F_pthX", "delta_e", "delta_r"]
# eq. (39), (40)
LONG_STATES = ["u_c", "w_c", "q_c", "theta_c", "q_pc", "theta_pc"]
LAT_STATES = ["v_c", "p_c", "r_c", "phi_c", "r_pc", "psi_pc", "psi_c"]
LONG_PAYLOAD = ["u_p", "w_p", "q_p", "theta_p", "q_pc", "theta_pc"]
LAT_PAYLOAD = ["v_p", "p_p", "r_p", "phi_p", "r_pc", "psi_pc", "psi_p"]
LONG_INPUTS = ["F_pthX", "delta_e"]
LAT_INPUTS = ["delta_r"]
LONG_IDX = [CANOPY_STATES.index(s) for s in LONG_STATES]
LAT_IDX = [CANOPY_STATES.index(s) for s in LAT_STATES]


@dataclass(frozen=True)
class LinearModel:
    A: np.ndarray
    B: np.ndarray
    states: list
    inputs: list


def central_jacobian(fun, x0, steps, wrap=()) -> np.ndarray:
    """d fun / d x at x0 by central differences, one step per column.

    ``wrap`` lists output entries that are angles: their differences are
    wrapped to (-pi, pi].
    """
    x0 = np.asarray(x0, float)
    cols = []
    for j, h in enumerate(steps):
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += h
        xm[j] -= h
        d = fun(xp) - fun(xm)
        for i in wrap:
            d[i] = (d[i] + math.pi) % (2 * math.pi) - math.pi
        cols.append(d / (2 * h))
    return np.column_stack(cols)


def jacobians(f, X0, up0, rel_step: float = 1e-6, u_steps=None):
    """(A_c, B_c) of eq. (38) for ``f(X, u_physical) -> X_dot`` at (X0, paper inputs up0).

    State steps are ``rel_step * max(1, |x|)``; input steps the same unless
    ``u_steps`` gives them.
    """
    X0 = np.asarray(X0, float)
    up0 = np.asarray(up0, float)
    u0 = paper_to_physical(up0)

    def f_x(xc):
        X = X0.copy()
        X[0:13] = xc
        return f(X, u0)[0:13]

    def f_u(up):
        return f(X0, paper_to_physical(up))[0:13]

    A = central_jacobian(f_x, X0[0:13], [rel_step * max(1.0, abs(v)) for v in X0[0:13]])
    if u_steps is None:
        u_steps = [rel_step * max(1.0, abs(v)) for v in up0]
    B = central_jacobian(f_u, up0, u_steps)
    return A, B


def linearise(model: Model, X_trim, u_trim, env=None, rel_step: float = 1e-6):
    """(A_c, B_c) of eq. (38) at a trim (u_trim physical [F, delta_L, delta_R])."""
    if env is None:
        env = model.env(0.0)
    return jacobians(lambda X, u: model.xdot(X, u, env), X_trim, physical_to_paper(u_trim), rel_step)


def split(A, B):
    """Longitudinal and lateral-directional blocks, eqs. (39) and (40)."""
    lon = LinearModel(A[np.ix_(LONG_IDX, LONG_IDX)], B[np.ix_(LONG_IDX, [0, 1])], LONG_STATES, LONG_INPUTS)
    lat = LinearModel(A[np.ix_(LAT_IDX, LAT_IDX)], B[np.ix_(LAT_IDX, [2])], LAT_STATES, LAT_INPUTS)
    return lon, lat


def coupling_norm(A, B) -> float:
    """Largest entry coupling the longitudinal and lateral blocks (zero for a symmetric trim)."""
    return float(max(np.max(np.abs(A[np.ix_(LONG_IDX, LAT_IDX)])),
                     np.max(np.abs(A[np.ix_(LAT_IDX, LONG_IDX)])),
                     np.max(np.abs(B[np.ix_(LONG_IDX, [2])])),
                     np.max(np.abs(B[np.ix_(LAT_IDX, [0, 1])]))))


def canopy_to_payload(xc, l_c: float, l_p: float) -> np.ndarray:
    """The exact non-linear map x_c -> x_p of eqs. (41)-(47) (13 states each)."""
    xc = np.asarray(xc, float)
    V_c, w_c = xc[0:3], xc[3:6]
    q_pc, r_pc, th, ps = xc[6], xc[7], xc[8], xc[9]
    phi, the, psi = xc[10], xc[11], xc[12]
    T = T_pc(th, ps)
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    r = np.array([l_p * st * cp, l_p * st * sp, l_p * ct + l_c])
    r_dot = np.array([l_p * ct * cp, l_p * ct * sp, -l_p * st]) * q_pc + \
        np.array([-l_p * st * sp, l_p * st * cp, 0.0]) * r_pc
    V_pc = V_c + np.cross(w_c, r) + r_dot                  # eq. (3), (41)
    V_p = T.T @ V_pc
    w_p = T.T @ (w_c + np.array([0.0, 0.0, r_pc])) + np.array([0.0, q_pc, 0.0])  # eq. (15)
    C_pn = T.T @ C_bn(phi, the, psi)                       # eq. (47): T_Ip = T_pc^T T_Ic
    eul = euler_from_C_bn(C_pn)
    return np.concatenate([V_p, w_p, [q_pc, r_pc, th, ps], eul])


def state_transform(model: Model, X_trim, h: float = 1e-7) -> np.ndarray:
    """T of eq. (53): d x_p / d x_c at the trim."""
    l_c, l_p = model.P[L_C], model.P[L_P]
    x0 = np.asarray(X_trim, float)[0:13]
    return central_jacobian(lambda xc: canopy_to_payload(xc, l_c, l_p), x0, [h] * 13, wrap=(10, 11, 12))


def payload_model(A, B, T):
    """Eq. (54): A_p = T A_c T^-1, B_p = T B_c."""
    Ti = np.linalg.inv(T)
    return T @ A @ Ti, T @ B


def split_T(T):
    """T_long and T_lat as printed in Appendix 2 (rows payload states, columns canopy states)."""
    rl = [PAYLOAD_STATES.index(s) for s in LONG_PAYLOAD]
    rt = [PAYLOAD_STATES.index(s) for s in LAT_PAYLOAD]
    return T[np.ix_(rl, LONG_IDX)], T[np.ix_(rt, LAT_IDX)]


@dataclass(frozen=True)
class Mode:
    name: str
    eigenvalue: complex
    wn: float
    zeta: float
    block: str


def _participation(vec, idx_rel):
    a = np.abs(vec)
    a = a / (np.sum(a) + 1e-300)
    return float(np.sum(a[idx_rel]))


def modes(lon: LinearModel, lat: LinearModel) -> list[Mode]:
    """The modes of Table 1, named by eigenvector participation.

    Longitudinal: two first-order modes, relative pitching (the oscillatory
    pair with the larger share of q_pc, theta_pc) and canopy pitching.
    Lateral-directional: three first-order modes (one at 0, the heading),
    relative yawing (the pair with the larger share of r_pc, psi_pc) and
    Dutch roll.
    """
    out: list[Mode] = []
    for blk, lm, rel_names, names in (
        ("longitudinal", lon, ["q_pc", "theta_pc"], ("relative pitching", "canopy pitching")),
        ("lateral", lat, ["r_pc", "psi_pc"], ("relative yawing", "Dutch roll")),
    ):
        w, V = np.linalg.eig(lm.A)
        # scale states so participation is not dominated by units: use the eigenvector in
        # rates and angles alike (all SI), fine for naming
        rel = [lm.states.index(s) for s in rel_names]
        pairs = [(i, w[i]) for i in range(len(w)) if w[i].imag > 1e-9]
        reals = sorted([w[i].real for i in range(len(w)) if abs(w[i].imag) <= 1e-9], key=lambda x: x)
        scored = sorted(pairs, key=lambda p: -_participation(V[:, p[0]], rel))
        for rank, (_, lam) in enumerate(scored):
            name = names[rank] if rank < 2 else f"oscillatory {rank + 1}"
            wn = abs(lam)
            out.append(Mode(name, complex(lam), float(wn), float(-lam.real / wn), blk))
        for lam in reals:
            out.append(Mode("first-order", complex(lam, 0.0), abs(lam), 1.0, blk))
    return out
