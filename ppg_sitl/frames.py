"""Frames and kinematics: T_pc (eq. 2), Euler angles, quaternions, NED.

Conventions (Ochi & Watanabe 2011, section 2.1):

* Sigma_I: local NED, Z_I down.
* Sigma_c: canopy frame, origin at the canopy CG, Z_c from the CG towards the
  joint midpoint O_m, X_c forward in the symmetry plane.
* Sigma_p: payload frame, origin at the payload CG, X_p along the thrust.
* ``T_pc = Rz(psi_pc) Ry(theta_pc)`` maps payload-frame vectors into Sigma_c.
* ``C_cn(phi, theta, psi)`` (the paper's T_Ic) maps NED vectors into a body
  frame with 3-2-1 Euler angles; its transpose maps body vectors into NED.

All functions are numba-compiled and also run as plain Python under
``NUMBA_DISABLE_JIT=1``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def T_pc(theta_pc: float, psi_pc: float) -> np.ndarray:
    """Eq. (2): rotation from the payload frame to the canopy frame, Rz(psi_pc) Ry(theta_pc)."""
    ct, st = math.cos(theta_pc), math.sin(theta_pc)
    cp, sp = math.cos(psi_pc), math.sin(psi_pc)
    T = np.empty((3, 3))
    T[0, 0] = ct * cp
    T[0, 1] = -sp
    T[0, 2] = st * cp
    T[1, 0] = ct * sp
    T[1, 1] = cp
    T[1, 2] = st * sp
    T[2, 0] = -st
    T[2, 1] = 0.0
    T[2, 2] = ct
    return T


@njit(cache=True)
def dT_pc(theta_pc: float, psi_pc: float) -> tuple[np.ndarray, np.ndarray]:
    """Partial derivatives of T_pc with respect to theta_pc and psi_pc."""
    ct, st = math.cos(theta_pc), math.sin(theta_pc)
    cp, sp = math.cos(psi_pc), math.sin(psi_pc)
    Tt = np.zeros((3, 3))
    Tt[0, 0] = -st * cp
    Tt[0, 2] = ct * cp
    Tt[1, 0] = -st * sp
    Tt[1, 2] = ct * sp
    Tt[2, 0] = -ct
    Tt[2, 2] = -st
    Tp = np.zeros((3, 3))
    Tp[0, 0] = -ct * sp
    Tp[0, 1] = -cp
    Tp[0, 2] = -st * sp
    Tp[1, 0] = ct * cp
    Tp[1, 1] = -sp
    Tp[1, 2] = st * cp
    return Tt, Tp


@njit(cache=True)
def C_bn(phi: float, theta: float, psi: float) -> np.ndarray:
    """Direction cosine matrix NED -> body for 3-2-1 Euler angles (the paper's T_Ic, T_Ip)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    C = np.empty((3, 3))
    C[0, 0] = ct * cp
    C[0, 1] = ct * sp
    C[0, 2] = -st
    C[1, 0] = sf * st * cp - cf * sp
    C[1, 1] = sf * st * sp + cf * cp
    C[1, 2] = sf * ct
    C[2, 0] = cf * st * cp + sf * sp
    C[2, 1] = cf * st * sp - sf * cp
    C[2, 2] = cf * ct
    return C


@njit(cache=True)
def euler_from_C_bn(C: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles [phi, theta, psi] of a NED -> body matrix."""
    s = -C[0, 2]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    out = np.empty(3)
    out[0] = math.atan2(C[1, 2], C[2, 2])
    out[1] = math.asin(s)
    out[2] = math.atan2(C[0, 1], C[0, 0])
    return out


@njit(cache=True)
def euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> np.ndarray:
    """Euler-angle rates [phi_dot, theta_dot, psi_dot] from body rates (the kinematics rows of eq. 35)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    out = np.empty(3)
    out[0] = p + (q * sf + r * cf) * tt
    out[1] = q * cf - r * sf
    out[2] = (q * sf + r * cf) / ct
    return out


@njit(cache=True)
def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix v^x, so that skew(v) @ w == cross(v, w)."""
    S = np.zeros((3, 3))
    S[0, 1] = -v[2]
    S[0, 2] = v[1]
    S[1, 0] = v[2]
    S[1, 2] = -v[0]
    S[2, 0] = -v[1]
    S[2, 1] = v[0]
    return S


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def quat_from_C_nb(C_nb: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of the rotation body -> NED (C_nb = C_bn^T), w >= 0."""
    m = np.asarray(C_nb, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def C_nb_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrap_pi(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))
