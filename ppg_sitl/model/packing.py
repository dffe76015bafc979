"""Flat float64 parameter vector for the compiled model functions.

The model functions in :mod:`ppg_sitl.model.aero` and :mod:`ppg_sitl.model.dynamics` are
numba-compiled and take the vehicle as one flat array ``P`` built here by
:func:`pack`.  The index constants below name every slot; densities and
apparent-mass values are stored at sea-level density ``RHO0`` and scaled with
the local density inside the model.
"""

from __future__ import annotations

import numpy as np

from ppg_sitl.config.vehicle import Vehicle
from ppg_sitl.model.apparent_mass import apparent_mass_matrix
from ppg_sitl.model.isa import G0_M_S2 as G0  # noqa: E402  (re-exported: the packed gravity)
from ppg_sitl.model.isa import RHO0_KG_M3 as RHO0  # noqa: E402

# --- index constants -----------------------------------------------------
M_C = 0
M_P = 1
V_AIR = 2          # enclosed air volume, m^3 (A00 = rho * V_AIR)
J_C = 3            # 9 entries, row-major
J_P = 12           # 9 entries, row-major
A_AM = 21          # 36 entries, row-major, at RHO0
L_C = 57
L_P = 58
B_P = 59
S_REF = 60
SPAN = 61
CHORD = 62
K_YAW = 63
C_YAW = 64
K_M = 65
C_M = 66
GRAV = 67
# aerodynamic coefficients
CL0 = 68
CLA = 69
CLAD = 70
CLQ = 71
CLDE = 72
CD0 = 73
CDA2 = 74
CDDE = 75
CYB = 76
CYP = 77
CYR = 78
CYDR = 79
ClB = 80
ClP = 81
ClR = 82
ClDR = 83
CM0 = 84
CMA = 85
CMQ = 86
CMDE = 87
CNB = 88
CNP = 89
CNR = 90
CNDR = 91
CDS_P = 92         # payload drag area, m^2
N_PARAMS = 93

AERO_FIELDS = {
    "C_L0": CL0, "C_L_alpha": CLA, "C_L_alphadot": CLAD, "C_L_q": CLQ, "C_L_de": CLDE,
    "C_D0": CD0, "C_D_alpha2": CDA2, "C_D_de": CDDE,
    "C_Y_beta": CYB, "C_Y_p": CYP, "C_Y_r": CYR, "C_Y_dr": CYDR,
    "C_l_beta": ClB, "C_l_p": ClP, "C_l_r": ClR, "C_l_dr": ClDR,
    "C_m0": CM0, "C_m_alpha": CMA, "C_m_q": CMQ, "C_m_de": CMDE,
    "C_n_beta": CNB, "C_n_p": CNP, "C_n_r": CNR, "C_n_dr": CNDR,
    "payload_drag_area_m2": CDS_P,
}


def pack(vehicle: Vehicle) -> np.ndarray:
    """The flat parameter vector ``P`` of a validated vehicle."""
    g, m, a, j = vehicle.geometry, vehicle.mass, vehicle.aerodynamics, vehicle.joints
    P = np.zeros(N_PARAMS)
    P[M_C] = m.canopy_kg
    P[M_P] = m.payload_kg
    P[V_AIR] = m.enclosed_air_volume_m3
    P[J_C:J_C + 9] = m.canopy_inertia.matrix().ravel()
    P[J_P:J_P + 9] = m.payload_inertia.matrix().ravel()
    P[A_AM:A_AM + 36] = apparent_mass_matrix(vehicle, RHO0).ravel()
    P[L_C] = g.l_c_m
    P[L_P] = g.l_p_m
    P[B_P] = g.b_p_m
    P[S_REF] = g.area_m2
    P[SPAN] = g.span_m
    P[CHORD] = g.chord_m
    P[K_YAW] = j.k
    P[C_YAW] = j.c
    P[K_M] = j.k_m
    P[C_M] = j.c_m
    P[GRAV] = G0
    for name, idx in AERO_FIELDS.items():
        P[idx] = getattr(a, name)
    return P
