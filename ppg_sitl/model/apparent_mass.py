"""Apparent (added) mass of the canopy, A_AM of eq. (9).

The paper takes A_AM from Azuma (1996) and Li & Nahon (2007) without printing
it.  We use the closed-form estimates of Lissaman & Brown (1993), "Apparent
mass effects on parafoil dynamics", AIAA-93-1236, for an arched rectangular
canopy of span b, chord c, thickness t = t* c and arc height a (a* = a/b,
AR = b/c):

* translation along X (A), Y (B), Z (C)::

    A = 0.666 rho (1 + 8/3 a*^2) t^2 b
    B = 0.267 rho (t^2 + 2 a^2 (1 - t*^2)) c
    C = 0.785 rho sqrt(1 + 2 a*^2 (1 - t*^2)) AR / (1 + AR) c^2 b

* rotation about X (I_A), Y (I_B), Z (I_C)::

    I_A = 0.055 rho AR / (1 + AR) c^2 b^3
    I_B = 0.0308 rho AR / (1 + AR) (1 + pi/6 (1 + AR) AR a*^2 t*^2) c^4 b
    I_C = 0.0555 rho (1 + 8 a*^2) t^2 b^3

The matrix is taken as diagonal about the canopy CG (A_AM2 = A_AM3 = 0); each
term carries a calibration factor from the vehicle file.  A diagonal A_AM is
symmetric, so the apparent-mass forces of eq. (10) and (23) do no net work on
the vehicle-plus-fluid system (the energy test relies on this).
"""

from __future__ import annotations

import math

import numpy as np


def lissaman_brown(span: float, chord: float, thickness_ratio: float, arc_height: float, rho: float):
    """(A, B, C, I_A, I_B, I_C) in kg and kg m^2 for the given air density."""
    b, c, ts = span, chord, thickness_ratio
    t = ts * c
    a_s = arc_height / b
    AR = b / c
    f = AR / (1.0 + AR)
    A = 0.666 * rho * (1.0 + 8.0 / 3.0 * a_s**2) * t**2 * b
    B = 0.267 * rho * (t**2 + 2.0 * arc_height**2 * (1.0 - ts**2)) * c
    C = 0.785 * rho * math.sqrt(1.0 + 2.0 * a_s**2 * (1.0 - ts**2)) * f * c**2 * b
    IA = 0.055 * rho * f * c**2 * b**3
    IB = 0.0308 * rho * f * (1.0 + math.pi / 6.0 * (1.0 + AR) * AR * a_s**2 * ts**2) * c**4 * b
    IC = 0.0555 * rho * (1.0 + 8.0 * a_s**2) * t**2 * b**3
    return A, B, C, IA, IB, IC


def apparent_mass_matrix(vehicle, rho: float) -> np.ndarray:
    """The 6x6 A_AM of eq. (9) for a vehicle at air density rho."""
    am = vehicle.apparent_mass
    if am.model == "none":
        return np.zeros((6, 6))
    g = vehicle.geometry
    terms = lissaman_brown(g.span_m, g.chord_m, g.thickness_ratio, g.arc_height_m, rho)
    scales = tuple(am.scale_translation) + tuple(am.scale_rotation)
    return np.diag([t * s for t, s in zip(terms, scales)])
