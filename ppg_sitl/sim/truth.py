"""The true state of the simulated vehicle as the outside world sees it.

:class:`Truth` is what sensors, telemetry and tests read from a
:class:`~ppg_sitl.sim.simulation.Simulation`; nothing outside the simulator reads the
model's state vector directly.  Positions are of the payload CG (where the
flight controller sits), relative to home, in the local NED frame; attitudes
are of the payload unless the name says canopy (``_c``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Truth:
    t: float                    #: simulated time, s
    pos_ned: np.ndarray         #: payload CG position relative to home, NED, m
    vel_ned: np.ndarray         #: payload CG inertial velocity, NED, m/s
    acc_ned: np.ndarray         #: payload CG inertial acceleration, NED, m/s^2
    q_p: np.ndarray             #: payload attitude quaternion [w, x, y, z], payload frame -> NED
    euler_p: np.ndarray         #: payload roll, pitch, yaw (ZYX), rad
    omega_p: np.ndarray         #: payload angular rate in the payload frame [p, q, r], rad/s
    specific_force_p: np.ndarray  #: (acceleration - gravity) in the payload frame, m/s^2 (level, at rest: [0, 0, -g])
    v_air_p: np.ndarray         #: air-relative velocity of the payload in the payload frame, m/s
    wind_ned: np.ndarray        #: wind velocity at the vehicle, NED, m/s
    airspeed_m_s: float         #: canopy true airspeed |V_c - W_c|, m/s
    alpha_c: float              #: canopy angle of attack, rad
    beta_c: float               #: canopy sideslip, rad
    euler_c: np.ndarray         #: canopy roll, pitch, yaw, rad
    omega_c: np.ndarray         #: canopy angular rate in the canopy frame, rad/s
    v_c: np.ndarray             #: canopy CG velocity in the canopy frame, m/s
    theta_pc: float             #: relative pitch, rad
    psi_pc: float               #: relative yaw, rad
    alt_msl_m: float            #: payload altitude above mean sea level, m
    rho_kg_m3: float            #: air density at the vehicle, kg/m^3
    delta_left: float           #: left brake deflection (pull / chord)
    delta_right: float          #: right brake deflection (pull / chord)
    thrust_N: float             #: thrust along X_p, N
    on_ground: bool             #: the payload is resting on the ground

    @classmethod
    def from_fields(cls, fields: dict) -> Truth:
        """The record holding ``fields``, a dict with exactly the dataclass fields (taken over, not copied).

        The same object ``Truth(**fields)`` gives, without the frozen
        dataclass ``__init__``'s per-field ``object.__setattr__`` (the
        simulator builds one of these per physics step or more).
        """
        obj = object.__new__(cls)
        object.__setattr__(obj, "__dict__", fields)
        return obj
