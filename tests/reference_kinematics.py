"""The tests' own rotation matrices, written independently of ppg_sitl.model.frames.

Used to check the model's kinematics (eqs. 1, 2, 3, 15) from outside.
"""

from __future__ import annotations

import math

import numpy as np


def dcm_nc(phi, theta, psi):
    """Sigma_c -> NED for 3-2-1 Euler angles (yaw psi, pitch theta, roll phi)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cs, ss = math.cos(psi), math.sin(psi)
    Rz = np.array([[cs, -ss, 0], [ss, cs, 0], [0, 0, 1.0]])
    Ry = np.array([[ct, 0, st], [0, 1.0, 0], [-st, 0, ct]])
    Rx = np.array([[1.0, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return Rz @ Ry @ Rx


def t_pc(theta_pc, psi_pc):
    """Sigma_p -> Sigma_c: relative yaw about Z_c after relative pitch about Y_p."""
    c, s = math.cos(theta_pc), math.sin(theta_pc)
    cz, sz = math.cos(psi_pc), math.sin(psi_pc)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    return Rz @ Ry
