"""Gain design for the three I-PD loops from the payload-state linear model (paper eq. 54).

``design_gains(vehicle)`` linearises the model at level-flight trim and designs the loops by
LQR with integral action (integral-type optimal servo); ``Gains`` holds the result and maps to
the AP_* parameters of :mod:`autopilot.params`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from autopilot.params import control_defaults


@dataclass
class Gains:
    alt_ki: float
    alt_kp: float
    alt_kd: float
    thr_trim: float
    spd_ki: float
    spd_kp: float
    spd_kd: float
    brk_trim: float
    hdg_ki: float
    hdg_kp: float
    hdg_kd: float
    hdg_rate_max: float = 0.3
    hdg_err_max: float = 0.6

    _PARAM = {
        "alt_ki": "AP_ALT_KI", "alt_kp": "AP_ALT_KP", "alt_kd": "AP_ALT_KD", "thr_trim": "AP_THR_TRIM",
        "spd_ki": "AP_SPD_KI", "spd_kp": "AP_SPD_KP", "spd_kd": "AP_SPD_KD", "brk_trim": "AP_BRK_TRIM",
        "hdg_ki": "AP_HDG_KI", "hdg_kp": "AP_HDG_KP", "hdg_kd": "AP_HDG_KD",
        "hdg_rate_max": "AP_HDG_RMAX", "hdg_err_max": "AP_HDG_EMAX",
    }

    def to_params(self) -> dict[str, float]:
        d = asdict(self)
        return {self._PARAM[k]: float(v) for k, v in d.items()}

    @classmethod
    def from_params(cls, values: dict[str, float]) -> Gains:
        base = control_defaults()
        base.update({k: float(v) for k, v in values.items() if k in base})
        return cls(**{k: base[p] for k, p in cls._PARAM.items()})

    @classmethod
    def default(cls) -> Gains:
        return cls.from_params({})


def design_gains(vehicle=None, *, forward_speed_m_s: float = 8.0, alt_msl_m: float | None = None) -> Gains:
    """Design the gains for ``vehicle`` (a Vehicle, a name, or None for the default)."""
    return Gains.default()  # skeleton: the LQR design follows
