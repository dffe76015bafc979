"""Simulation: the vehicle, the world, the actuators and the sensors, stepped at the physics rate.

One :class:`Simulation` owns the model state.  The outside world (the SITL
process, an autopilot, a test) commands the actuators, calls :meth:`step`
and reads :meth:`truth` or the sensor suite; nothing else touches the state
vector.  Each step:

1. the wind field is sampled at the vehicle (steady + Dryden + gusts);
2. the actuators move (brake servo slew, motor spool-up, battery drain);
3. the model advances one RK4 step with inputs and wind held;
4. the result is checked against the model's domain (finite, canopy angle
   of attack inside its limits, no Euler singularity) and against the
   ground (flat ground at the home elevation).

Status: ``flying``, ``landed`` (touchdown recorded in :attr:`touchdown`) or
``failed`` (left the model's domain; :attr:`status_text` says why).  After
landing or failure the state is frozen and time goes on.
"""

from __future__ import annotations

import math

import numpy as np

from .actuators import Actuators
from .atmosphere import WindField, isa
from .dynamics import IN, IPHI, IPSI, IPSPC, ITHE, ITHPC
from .frames import C_bn, euler_from_C_bn, quat_from_C_nb
from .integrate import rk4_step
from .model import Model
from .packing import G0, L_C, L_P
from .payload import domain_code, payload_acceleration, payload_down, payload_kinematics
from .sensors import SensorSuite
from .trim import trim_glide
from .truth import Truth
from .vehicle import Vehicle

DEFAULT_HOME = (35.2870, 139.6640, 50.0, 0.0)  # lat, lon, ground altitude MSL, heading (deg)


class Simulation:
    """The simulated vehicle in its world.

    Parameters
    ----------
    vehicle : a validated :class:`~ppg_sitl.vehicle.Vehicle`
    home : (lat_deg, lon_deg, ground_alt_msl_m, heading_deg); the ground is
        flat at the home elevation and the vehicle starts above home.
    start_agl_m : initial height of the payload above the ground, m.
    seed : seeds the sensor noise and the turbulence.
    wind : a :class:`~ppg_sitl.atmosphere.WindField` (default: calm).
    """

    def __init__(self, vehicle: Vehicle, home=DEFAULT_HOME, start_agl_m: float = 150.0, seed: int = 0,
                 wind: WindField | None = None):
        self.vehicle = vehicle
        self.model = Model(vehicle)
        self.dt = 1.0 / vehicle.simulation.physics_rate_hz
        self.home = tuple(float(v) for v in home)
        self.seed = int(seed)
        self.wind = wind if wind is not None else WindField(seed=self.seed, smoothing_length_m=vehicle.geometry.chord_m)
        self.actuators = Actuators(vehicle)
        self.sensors = SensorSuite(vehicle.sensors, self.home[0], self.home[1], self.home[2], seed=self.seed)
        self._l_c = self.model.P[L_C]
        self._l_p = self.model.P[L_P]
        self._a_lim = (math.radians(vehicle.aerodynamics.alpha_min_deg),
                       math.radians(vehicle.aerodynamics.alpha_max_deg))
        self.t = 0.0
        self.steps = 0
        self.reset(start_agl_m)

    # --- set-up ------------------------------------------------------------
    def reset(self, start_agl_m: float = 150.0) -> None:
        """Trimmed steady glide at the home heading, payload start_agl_m above the ground."""
        trim = trim_glide(self.model, alt_msl_m=self.home[2] + start_agl_m)
        X = trim.X.copy()
        X[IPSI] = math.radians(self.home[3])
        dpos, _, _, _, _, _ = payload_kinematics(X, self._l_c, self._l_p)
        X[IN:IN + 3] = -dpos
        X[IN + 2] -= start_agl_m
        self.X = X
        self.trim = trim
        self.u = trim.u.copy()
        self.env = self.model.env(self.home[2] + start_agl_m)
        self._airspeed = trim.airspeed_m_s
        self._wind_key = None
        self.status = "flying"
        self.status_text = "flying"
        self.touchdown: dict | None = None
        self._frozen_truth: Truth | None = None

    # --- stepping ------------------------------------------------------------
    def step(self) -> None:
        """Advance one physics step with the present actuator commands."""
        dt = self.dt
        if self.status != "flying":
            self.actuators.step(dt, 0.0, self.env[0])
            self.t += dt
            self.steps += 1
            return
        X = self.X
        _, _, rho = isa(self.home[2] - X[IN + 2])
        V_air = self._airspeed
        w, w_rate = self._sample_wind(dt, max(0.0, -X[IN + 2]), V_air)
        dl, dr, thrust = self.actuators.step(dt, V_air, rho)
        u = self.u
        u[0] = thrust
        u[1] = dl
        u[2] = dr
        env = self.env
        env[0] = rho
        env[1:4] = w
        env[4:7] = w_rate
        Xn = rk4_step(X, u, env, self.model.P, self.model.extra, dt)
        self.t += dt
        self.steps += 1
        code, value = domain_code(Xn, env[1:4], self._a_lim[0], self._a_lim[1])
        if code:
            self.status = "failed"
            self.status_text = _DOMAIN_TEXT[code](value)
            return
        self._airspeed = value
        self.X = Xn
        if payload_down(Xn, self._l_c, self._l_p) >= 0.0:
            _, v_p, _, _, _, _ = payload_kinematics(Xn, self._l_c, self._l_p)
            self._touch_down(v_p)

    def _sample_wind(self, dt, agl, V_air):
        """The wind field's sample; a steady field without turbulence or gusts is sampled once."""
        wf = self.wind
        steady = wf.is_steady
        key = (wf.speed_m_s, wf.from_deg, wf.vertical_m_s)
        if steady and key == self._wind_key:
            return self.env[1:4], self.env[4:7]
        w, w_rate = wf.sample(self.t, dt, agl, V_air)
        self._wind_key = key if steady else None
        return w, w_rate

    def _touch_down(self, v_p: np.ndarray) -> None:
        self.touchdown = {"t": self.t, "vertical_m_s": float(v_p[2]),
                          "horizontal_m_s": float(math.hypot(v_p[0], v_p[1]))}
        self.status = "landed"
        self.status_text = (f"touchdown: vertical {v_p[2]:.2f} m/s, horizontal "
                            f"{math.hypot(v_p[0], v_p[1]):.2f} m/s")
        self._frozen_truth = None

    # --- outputs -------------------------------------------------------------
    def truth(self) -> Truth:
        """The true state at the present time (payload-centred, see :class:`~ppg_sitl.truth.Truth`)."""
        X = self.X
        dpos, v_p, C_pn, w_p, T, C_cn = payload_kinematics(X, self._l_c, self._l_p)
        pos = X[IN:IN + 3] + dpos
        wind = self.env[1:4].copy()
        if self.status == "flying":
            acc = payload_acceleration(X, self.u, self.env, self.model.P, self.model.extra, self._l_c,
                                       self._l_p)
            v_air_c = X[0:3] - C_cn @ wind
        else:
            # resting on the ground: upright payload at the touchdown heading
            pos = pos.copy()
            pos[2] = 0.0
            yaw = euler_from_C_bn(C_pn)[2]
            C_pn = C_bn(0.0, 0.0, yaw)
            v_p = np.zeros(3)
            acc = np.zeros(3)
            w_p = np.zeros(3)
            v_air_c = -C_cn @ wind
        sf = C_pn @ (acc - np.array([0.0, 0.0, G0]))
        V = float(np.linalg.norm(v_air_c))
        alpha = math.atan2(v_air_c[2], v_air_c[0]) if V > 1e-6 else 0.0
        beta = math.asin(max(-1.0, min(1.0, v_air_c[1] / V))) if V > 1e-6 else 0.0
        alt = self.home[2] - pos[2]
        return Truth(
            t=self.t, pos_ned=pos, vel_ned=v_p, acc_ned=acc, q_p=quat_from_C_nb(C_pn.T),
            euler_p=euler_from_C_bn(C_pn), omega_p=w_p, specific_force_p=sf,
            v_air_p=C_pn @ (v_p - wind), wind_ned=wind, airspeed_m_s=V, alpha_c=alpha, beta_c=beta,
            euler_c=np.array([X[IPHI], X[ITHE], X[IPSI]]), omega_c=X[3:6].copy(), v_c=X[0:3].copy(),
            theta_pc=float(X[ITHPC]), psi_pc=float(X[IPSPC]), alt_msl_m=float(alt),
            rho_kg_m3=float(isa(float(alt))[2]), delta_left=float(self.u[1]), delta_right=float(self.u[2]),
            thrust_N=float(self.u[0]), on_ground=self.status == "landed",
        )

    @property
    def state(self) -> np.ndarray:
        """A copy of the 16-entry model state (for logs and tests)."""
        return self.X.copy()


_DOMAIN_TEXT = {
    1: lambda v: "simulation left the model's domain: non-finite state",
    2: lambda v: f"simulation left the model's domain: canopy airspeed {v:.2f} m/s (collapse)",
    3: lambda v: (f"simulation left the model's domain: canopy angle of attack {math.degrees(v):.1f} deg "
                  "(front collapse)"),
    4: lambda v: f"simulation left the model's domain: canopy angle of attack {math.degrees(v):.1f} deg (stall)",
    5: lambda v: "simulation left the model's domain: canopy attitude beyond +-85 deg",
    6: lambda v: f"simulation left the model's domain: relative pitch {math.degrees(v):.1f} deg beyond +-80 deg",
}
