"""A vehicle bound to its packed parameters: the one object the solvers and the stepper share.

:class:`Model` holds the validated :class:`~ppg_sitl.config.vehicle.Vehicle`, its flat
parameter vector and convenience wrappers around the compiled model
functions, with the paper's input convention ``[F_pthX, delta_e, delta_r]``
converted to the physical ``[F_pthX, delta_L, delta_R]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ppg_sitl.config.vehicle import Vehicle, load_vehicle
from ppg_sitl.model.dynamics import N_EXTRA, N_STATE, derivatives, tensions
from ppg_sitl.model.isa import isa
from ppg_sitl.model.packing import pack


def paper_to_physical(u_paper) -> np.ndarray:
    """[F_pthX, delta_e, delta_r] -> [F_pthX, delta_L, delta_R]."""
    F, de, dr = u_paper
    return np.array([F, 0.5 * (de - dr), 0.5 * (de + dr)], dtype=float)


def physical_to_paper(u) -> np.ndarray:
    """[F_pthX, delta_L, delta_R] -> [F_pthX, delta_e, delta_r]."""
    F, dl, dr = u
    return np.array([F, dl + dr, dr - dl], dtype=float)


@dataclass
class Model:
    vehicle: Vehicle
    P: np.ndarray = field(init=False)
    extra: np.ndarray = field(init=False)

    def __post_init__(self):
        self.P = pack(self.vehicle)
        self.extra = np.zeros(N_EXTRA)

    @classmethod
    def load(cls, name_or_file="default") -> Model:
        return cls(load_vehicle(name_or_file))

    @property
    def dt(self) -> float:
        return 1.0 / self.vehicle.simulation.physics_rate_hz

    def env(self, alt_msl_m: float = 0.0, wind_ned=(0.0, 0.0, 0.0), wind_rate_ned=(0.0, 0.0, 0.0)):
        env = np.zeros(7)
        env[0] = isa(float(alt_msl_m))[2]
        env[1:4] = wind_ned
        env[4:7] = wind_rate_ned
        return env

    def xdot(self, X, u, env) -> np.ndarray:
        """Time derivative of the 16-entry state, u = [F_pthX, delta_L, delta_R]."""
        X = np.ascontiguousarray(X, dtype=float)
        assert X.shape == (N_STATE,)
        return derivatives(X, np.asarray(u, float), np.asarray(env, float), self.P, self.extra)

    def tensions(self, X, u, env):
        """(F_R, F_L, residuals) at state X, see :func:`ppg_sitl.model.dynamics.tensions`."""
        Xd = self.xdot(X, u, env)
        return tensions(np.asarray(X, float), Xd, np.asarray(u, float), np.asarray(env, float), self.P,
                        self.extra)
