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
from .dynamics import IE, IN, IPHI, IPSI, IPSPC, IQPC, IRPC, ITHE, ITHPC, N_STATE, derivatives
from .frames import C_bn, T_pc, euler_from_C_bn, quat_from_C_nb
from .integrate import rk4_step
from .model import Model
from .packing import G0, L_C, L_P
from .sensors import SensorSuite
from .trim import trim_glide
from .truth import Truth
from .vehicle import Vehicle

DEFAULT_HOME = (35.2870, 139.6640, 50.0, 0.0)  # lat, lon, ground altitude MSL, heading (deg)


def payload_kinematics(X: np.ndarray, l_c: float, l_p: float):
    """Payload CG position offset (NED, from the canopy CG), velocity (NED), C_pn and omega_p (eqs. 1, 3, 15, 47)."""
    th, ps = X[ITHPC], X[IPSPC]
    q_pc, r_pc = X[IQPC], X[IRPC]
    T = T_pc(th, ps)
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    r = np.array([l_p * st * cp, l_p * st * sp, l_p * ct + l_c])
    r_dot = (np.array([l_p * ct * cp, l_p * ct * sp, -l_p * st]) * q_pc
             + np.array([-l_p * st * sp, l_p * st * cp, 0.0]) * r_pc)
    w_c = X[3:6]
    V_pc = X[0:3] + np.cross(w_c, r) + r_dot
    C_cn = C_bn(X[IPHI], X[ITHE], X[IPSI])
    C_nc = C_cn.T
    C_pn = T.T @ C_cn
    w_p = T.T @ (w_c + np.array([0.0, 0.0, r_pc])) + np.array([0.0, q_pc, 0.0])
    return C_nc @ r, C_nc @ V_pc, C_pn, w_p, T, C_cn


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
        V_air = float(np.linalg.norm(X[0:3] - C_bn(X[IPHI], X[ITHE], X[IPSI]) @ self.env[1:4]))
        w, w_rate = self.wind.sample(self.t, dt, max(0.0, -X[IN + 2]), V_air)
        dl, dr, thrust = self.actuators.step(dt, V_air, rho)
        self.u = np.array([thrust, dl, dr])
        env = self.env
        env[0] = rho
        env[1:4] = w
        env[4:7] = w_rate
        Xn = rk4_step(X, self.u, env, self.model.P, self.model.extra, dt)
        self.t += dt
        self.steps += 1
        why = self._domain_error(Xn)
        if why:
            self.status = "failed"
            self.status_text = why
            return
        self.X = Xn
        dpos, v_p, _, _, _, _ = payload_kinematics(Xn, self._l_c, self._l_p)
        if Xn[IN + 2] + dpos[2] >= 0.0:
            self._touch_down(v_p)

    def _domain_error(self, X) -> str:
        if not np.all(np.isfinite(X)):
            return "simulation left the model's domain: non-finite state"
        V_r = X[0:3] - C_bn(X[IPHI], X[ITHE], X[IPSI]) @ self.env[1:4]
        V = float(np.linalg.norm(V_r))
        if V < 1.0:
            return f"simulation left the model's domain: canopy airspeed {V:.2f} m/s (collapse)"
        alpha = math.atan2(V_r[2], V_r[0])
        if not (self._a_lim[0] <= alpha <= self._a_lim[1]):
            kind = "front collapse" if alpha < self._a_lim[0] else "stall"
            return (f"simulation left the model's domain: canopy angle of attack "
                    f"{math.degrees(alpha):.1f} deg ({kind})")
        if abs(X[ITHE]) > math.radians(85) or abs(X[IPHI]) > math.radians(85):
            return "simulation left the model's domain: canopy attitude beyond +-85 deg"
        if abs(X[ITHPC]) > math.radians(80):
            return "simulation left the model's domain: relative pitch beyond +-80 deg"
        return ""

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
            Xd = derivatives(X, self.u, self.env, self.model.P, self.model.extra)
            h = 1e-4
            _, vp_plus, _, _, _, _ = payload_kinematics(X + h * Xd, self._l_c, self._l_p)
            _, vp_minus, _, _, _, _ = payload_kinematics(X - h * Xd, self._l_c, self._l_p)
            acc = (vp_plus - vp_minus) / (2 * h)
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


assert N_STATE == 16 and IE == IN + 1
