"""The International Standard Atmosphere: the air's state at an altitude.

:func:`isa`
    ISA (ISO 2533:1975 / ICAO Doc 7488, identical to the U.S. Standard
    Atmosphere 1976 below 32 km): the troposphere (0-11 km geopotential, lapse
    rate -6.5 K/km) and the isothermal lower stratosphere (11-20 km,
    216.65 K).  The input is the *geometric* altitude above mean sea level; it
    is converted to geopotential altitude with the Earth radius r0 = 6 356 766 m
    of the 1976 standard (the difference is 0.16 m per km at 1 km and 31 m at
    11 km).  Altitudes below -500 m are clamped to -500 m and above 20 km to
    20 km.

:func:`pressure_altitude`
    The inverse: the geometric altitude at which the ISA pressure equals the
    given pressure, so ``pressure_altitude(isa(h)[1]) == h``.

The sea-level constants (``RHO0_KG_M3``, ``G0_M_S2``) are defined here once;
every other module imports them.
"""

from __future__ import annotations

import math

import numba

# ISA constants (ISO 2533 / US Standard Atmosphere 1976)
T0_K = 288.15  #: sea-level temperature, K
P0_PA = 101325.0  #: sea-level pressure, Pa
RHO0_KG_M3 = 1.225  #: sea-level density, kg/m^3
LAPSE_K_M = 0.0065  #: tropospheric lapse rate, K/m (temperature falls with height)
G0_M_S2 = 9.80665  #: standard gravity, m/s^2
R_AIR = 287.05287  #: specific gas constant of dry air, J/(kg K)
R_EARTH_GEOPOT_M = 6356766.0  #: Earth radius used for geopotential altitude, m
H_TROPOPAUSE_M = 11000.0  #: geopotential altitude of the tropopause, m
H_TOP_M = 20000.0  #: top of the modelled isothermal layer (geometric), m
H_BOTTOM_M = -500.0  #: lowest modelled altitude (geometric), m
T11_K = T0_K - LAPSE_K_M * H_TROPOPAUSE_M  #: 216.65 K
_EXP_TROP = G0_M_S2 / (R_AIR * LAPSE_K_M)  #: 5.25588 (barometric exponent)
P11_PA = P0_PA * (T11_K / T0_K) ** _EXP_TROP  #: 22632.04 Pa at the tropopause
_HG_TOP = R_EARTH_GEOPOT_M * H_TOP_M / (R_EARTH_GEOPOT_M + H_TOP_M)
_HG_BOTTOM = R_EARTH_GEOPOT_M * H_BOTTOM_M / (R_EARTH_GEOPOT_M + H_BOTTOM_M)
P_TOP_PA = P11_PA * math.exp(-G0_M_S2 * (_HG_TOP - H_TROPOPAUSE_M) / (R_AIR * T11_K))
P_BOTTOM_PA = P0_PA * ((T0_K - LAPSE_K_M * _HG_BOTTOM) / T0_K) ** _EXP_TROP


@numba.njit(cache=True)
def isa(alt_m: float) -> tuple[float, float, float]:
    """ISA state at a geometric altitude.

    :param alt_m: geometric altitude above mean sea level, m (clamped to
        -500 m .. 20 km)
    :returns: (temperature K, pressure Pa, density kg/m^3)
    """
    h = alt_m
    if h < H_BOTTOM_M:
        h = H_BOTTOM_M
    elif h > H_TOP_M:
        h = H_TOP_M
    hg = R_EARTH_GEOPOT_M * h / (R_EARTH_GEOPOT_M + h)  # geopotential altitude
    if hg <= H_TROPOPAUSE_M:
        t = T0_K - LAPSE_K_M * hg
        p = P0_PA * (t / T0_K) ** _EXP_TROP
    else:
        t = T11_K
        p = P11_PA * math.exp(-G0_M_S2 * (hg - H_TROPOPAUSE_M) / (R_AIR * T11_K))
    rho = p / (R_AIR * t)
    return t, p, rho


@numba.njit(cache=True)
def pressure_altitude(p_Pa: float) -> float:
    """Geometric altitude (m) at which the ISA static pressure is ``p_Pa``.

    The inverse of :func:`isa`; pressures outside the modelled range
    (altitude -500 m .. 20 km) are clamped to it.
    """
    p = p_Pa
    if p > P_BOTTOM_PA:
        p = P_BOTTOM_PA
    elif p < P_TOP_PA:
        p = P_TOP_PA
    if p >= P11_PA:
        hg = (T0_K / LAPSE_K_M) * (1.0 - (p / P0_PA) ** (1.0 / _EXP_TROP))
    else:
        hg = H_TROPOPAUSE_M - R_AIR * T11_K / G0_M_S2 * math.log(p / P11_PA)
    return R_EARTH_GEOPOT_M * hg / (R_EARTH_GEOPOT_M - hg)
