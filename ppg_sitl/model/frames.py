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

# --- allocation-free forms --------------------------------------------------
# The hot path (dynamics.derivatives) keeps 3-vectors as 3-tuples and 3x3
# matrices as row-major 9-tuples, M = (M00, M01, M02, M10, ..., M22).  numba
# holds tuples in registers, so these cost no heap allocation; the array
# functions further down are thin wrappers around them.


@njit(cache=True)
def T_pc_t(theta_pc: float, psi_pc: float):
    """Eq. (2) as a row-major 9-tuple: T_pc = Rz(psi_pc) Ry(theta_pc)."""
    ct, st = math.cos(theta_pc), math.sin(theta_pc)
    cp, sp = math.cos(psi_pc), math.sin(psi_pc)
    return (ct * cp, -sp, st * cp,
            ct * sp, cp, st * sp,
            -st, 0.0, ct)


@njit(cache=True)
def dT_pc_t(theta_pc: float, psi_pc: float):
    """(dT_pc/dtheta_pc, dT_pc/dpsi_pc) as row-major 9-tuples."""
    ct, st = math.cos(theta_pc), math.sin(theta_pc)
    cp, sp = math.cos(psi_pc), math.sin(psi_pc)
    Tt = (-st * cp, 0.0, ct * cp,
          -st * sp, 0.0, ct * sp,
          -ct, 0.0, -st)
    Tp = (-ct * sp, -cp, -st * sp,
          ct * cp, -sp, st * cp,
          0.0, 0.0, 0.0)
    return Tt, Tp


@njit(cache=True)
def C_bn_t(phi: float, theta: float, psi: float):
    """NED -> body direction cosines (3-2-1 Euler angles) as a row-major 9-tuple."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (ct * cp, ct * sp, -st,
            sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct,
            cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct)


@njit(cache=True)
def euler_rates_t(phi: float, theta: float, p: float, q: float, r: float):
    """(phi_dot, theta_dot, psi_dot) from body rates, 3-2-1 Euler angles."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    return (p + (q * sf + r * cf) * tt, q * cf - r * sf, (q * sf + r * cf) / ct)


@njit(cache=True)
def v3(a, i=0):
    """The 3-tuple a[i:i+3]."""
    return (a[i], a[i + 1], a[i + 2])


@njit(cache=True)
def m3(a, i=0):
    """The row-major 3x3 stored at a[i:i+9], as a 9-tuple."""
    return (a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6], a[i + 7], a[i + 8])


@njit(cache=True)
def v_add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True)
def v_sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def v_scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True)
def v_cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def m_v(M, v):
    """M v."""
    return (M[0] * v[0] + M[1] * v[1] + M[2] * v[2],
            M[3] * v[0] + M[4] * v[1] + M[5] * v[2],
            M[6] * v[0] + M[7] * v[1] + M[8] * v[2])


@njit(cache=True)
def mt_v(M, v):
    """M^T v."""
    return (M[0] * v[0] + M[3] * v[1] + M[6] * v[2],
            M[1] * v[0] + M[4] * v[1] + M[7] * v[2],
            M[2] * v[0] + M[5] * v[1] + M[8] * v[2])


@njit(cache=True)
def m_add(A, B):
    return (A[0] + B[0], A[1] + B[1], A[2] + B[2], A[3] + B[3], A[4] + B[4], A[5] + B[5],
            A[6] + B[6], A[7] + B[7], A[8] + B[8])


@njit(cache=True)
def m_scale(s, A):
    return (s * A[0], s * A[1], s * A[2], s * A[3], s * A[4], s * A[5], s * A[6], s * A[7],
            s * A[8])


@njit(cache=True)
def m_col(M, j):
    """Column j of M as a 3-tuple."""
    return (M[j], M[3 + j], M[6 + j])


@njit(cache=True)
def m_mt(A, B):
    """A B^T."""
    return (A[0] * B[0] + A[1] * B[1] + A[2] * B[2],
            A[0] * B[3] + A[1] * B[4] + A[2] * B[5],
            A[0] * B[6] + A[1] * B[7] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[1] + A[5] * B[2],
            A[3] * B[3] + A[4] * B[4] + A[5] * B[5],
            A[3] * B[6] + A[4] * B[7] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[1] + A[8] * B[2],
            A[6] * B[3] + A[7] * B[4] + A[8] * B[5],
            A[6] * B[6] + A[7] * B[7] + A[8] * B[8])


@njit(cache=True)
def mt_m(A, B):
    """A^T B for row-major 9-tuples."""
    return (A[0] * B[0] + A[3] * B[3] + A[6] * B[6],
            A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
            A[0] * B[2] + A[3] * B[5] + A[6] * B[8],
            A[1] * B[0] + A[4] * B[3] + A[7] * B[6],
            A[1] * B[1] + A[4] * B[4] + A[7] * B[7],
            A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
            A[2] * B[0] + A[5] * B[3] + A[8] * B[6],
            A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
            A[2] * B[2] + A[5] * B[5] + A[8] * B[8])


@njit(cache=True)
def quat_from_C_bn_t(C):
    """Unit quaternion [w, x, y, z] (w >= 0) of body -> NED for C = C_bn (NED -> body), a 9-tuple.

    m[i, j] below is C_nb = C^T: m[i, j] = C[3 j + i]."""
    m00, m01, m02 = C[0], C[3], C[6]
    m10, m11, m12 = C[1], C[4], C[7]
    m20, m21, m22 = C[2], C[5], C[8]
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return w / n, x / n, y / n, z / n


@njit(cache=True)
def euler_from_C_bn_t(C):
    """3-2-1 Euler angles (phi, theta, psi) of a NED -> body row-major 9-tuple."""
    s = -C[2]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return math.atan2(C[5], C[8]), math.asin(s), math.atan2(C[1], C[0])


@njit(cache=True)
def skew_t(v):
    """The cross-product matrix v^x as a 9-tuple."""
    return (0.0, -v[2], v[1],
            v[2], 0.0, -v[0],
            -v[1], v[0], 0.0)


@njit(cache=True)
def _to_array3x3(M) -> np.ndarray:
    A = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            A[i, j] = M[3 * i + j]
    return A


# --- array forms ---------------------------------------------------------------


@njit(cache=True)
def T_pc(theta_pc: float, psi_pc: float) -> np.ndarray:
    """Eq. (2): rotation from the payload frame to the canopy frame, Rz(psi_pc) Ry(theta_pc)."""
    return _to_array3x3(T_pc_t(theta_pc, psi_pc))


@njit(cache=True)
def C_bn(phi: float, theta: float, psi: float) -> np.ndarray:
    """Direction cosine matrix NED -> body for 3-2-1 Euler angles (the paper's T_Ic, T_Ip)."""
    return _to_array3x3(C_bn_t(phi, theta, psi))


@njit(cache=True)
def euler_from_C_bn(C: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles [phi, theta, psi] of a NED -> body matrix."""
    e = euler_from_C_bn_t((C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2], C[2, 0], C[2, 1], C[2, 2]))
    out = np.empty(3)
    out[0] = e[0]
    out[1] = e[1]
    out[2] = e[2]
    return out


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = v_cross(a, b)
    out = np.empty(3)
    out[0] = c[0]
    out[1] = c[1]
    out[2] = c[2]
    return out
