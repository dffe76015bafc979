"""The published figures of Ochi & Watanabe (2011) that the default vehicle is calibrated to.

Loaded from ``ppg_sitl/config/reference/ochi_watanabe_2011.yaml`` (section 4.1 trim,
Appendix 2 matrices, Table 1 eigenvalues).  :data:`TRIM_STATE` is the trim
the printed matrices were computed at, recovered from them to more digits
than section 4.1 prints:

* ``T_long[u_p, theta_pc] = -V sin(alpha + theta_pc)`` and
  ``T_long[w_p, theta_pc] = V cos(alpha + theta_pc)`` give V = 9.5446 m/s and
  alpha + theta_pc = 10.232 deg;
* ``T_long[u_p, u_c] = cos theta_pc`` gives theta_pc = -4.830 deg, so
  alpha = 15.062 deg (printed: 15.1);
* ``A_lat[phi_c, r_c] = tan theta_c`` gives theta_c = 3.4539 deg (printed 3.45).
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

REFERENCE = Path(__file__).parents[1] / "config" / "reference" / "ochi_watanabe_2011.yaml"


@lru_cache(maxsize=1)
def published() -> dict:
    return yaml.safe_load(REFERENCE.read_text())


def matrices() -> dict:
    """A_long, B_long, T_long, A_lat, B_lat, T_lat as numpy arrays."""
    d = published()
    lon, lat = d["longitudinal"], d["lateral_directional"]
    return {
        "A_long": np.array(lon["A"], float), "B_long": np.array(lon["B"], float),
        "T_long": np.array(lon["T"], float),
        "A_lat": np.array(lat["A"], float), "B_lat": np.array(lat["B"], float),
        "T_lat": np.array(lat["T"], float),
    }


def _trim_from_matrices():
    m = matrices()
    T = m["T_long"]
    V = math.hypot(T[0, 5], T[1, 5])
    alpha_p = math.atan2(-T[0, 5], T[1, 5])
    theta_pc = -math.acos(T[0, 0])
    theta_c = math.atan(m["A_lat"][3, 2])
    return {"airspeed_m_s": V, "alpha_rad": alpha_p - theta_pc, "theta_c_rad": theta_c,
            "theta_pc_rad": theta_pc}


TRIM_STATE = _trim_from_matrices()


def table1() -> list[dict]:
    """Table 1 as a list of {name, block, eigenvalue (complex), wn, zeta} (oscillatory pairs once)."""
    d = published()["modes"]
    out = []
    for blk, key in (("longitudinal", "longitudinal"), ("lateral", "lateral_directional")):
        for name, val in d[key].items():
            if name == "first_order":
                for lam in val:
                    out.append({"name": "first-order", "block": blk, "eigenvalue": complex(lam, 0.0),
                                "wn": abs(lam), "zeta": 1.0})
            else:
                re, im = val["eigenvalue"]
                out.append({"name": name.replace("_", " ").replace("dutch", "Dutch"), "block": blk,
                            "eigenvalue": complex(re, im), "wn": val["wn"], "zeta": val["zeta"]})
    return out


def trim_published() -> dict:
    return published()["trim_glide"]
