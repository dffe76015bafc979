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

Steps 2-4 (and the air density) run in one compiled call,
:func:`~ppg_sitl.sim.kernel.physics_step`; a steady wind field is sampled
once and then only checked for changes, a non-steady one (turbulence, gusts)
is sampled in Python every step.  :meth:`Simulation.truth` is one compiled
call, :func:`~ppg_sitl.sim.kernel.truth_vector`, sliced into the record.

A vehicle overlay's ``extensions`` (``ppg-sitl diagnose`` writes them) are flown here as in
``ppg-sitl simulate``: the brake lag after the servo slew and the thrust line in the compiled
step (:mod:`ppg_sitl.sim.kernel`), the motor lag added to the spool time constant, a
relative-roll joint (``k_roll`` > 0) as the 18-entry 9-DOF state of
:mod:`ppg_sitl.model.dynamics9`, the IMU biases and misalignment in the sensor model
(:func:`mount_imu`), the steady wind and the turbulence as the default wind field
(:func:`apply_overlay_wind`).

Status: ``flying``, ``landed`` (touchdown recorded in :attr:`touchdown`) or
``failed`` (left the model's domain; :attr:`status_text` says why).  After
landing or failure the state is frozen and time goes on.
"""

from __future__ import annotations

import math
from operator import itemgetter

import numpy as np

from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.config.defaults import DEFAULT_HOME
from ppg_sitl.config.vehicle import Vehicle
from ppg_sitl.model.dynamics import IN, IPHI, IPSI, ITHE
from ppg_sitl.model.dynamics9 import pack9, state9
from ppg_sitl.model.frames import C_bn
from ppg_sitl.model.model import Model
from ppg_sitl.model.packing import L_C, L_P
from ppg_sitl.model.payload import payload_kinematics
from ppg_sitl.sim.actuators import P_MOTOR, PM_TAU, Actuators, actuators_step
from ppg_sitl.sim.atmosphere import WindField
from ppg_sitl.sim.kernel import (
    K_AIRSPEED,
    K_AMAX,
    K_AMIN,
    K_APPLIED,
    K_DT,
    K_HOME_ALT,
    K_LAG,
    K_LC,
    K_LP,
    K_TAU,
    K_THR_ANG,
    K_THR_OFF,
    K_VALUE,
    K_VP,
    N_K,
    STEP_BAD_POWER,
    STEP_LANDED,
    T_ACC,
    T_EULER_C,
    T_EULER_P,
    T_OMEGA_C,
    T_OMEGA_P,
    T_POS,
    T_Q,
    T_SCALARS,
    T_SF,
    T_V_C,
    T_VAIR_P,
    T_VEL,
    T_WIND,
    physics_step,
    truth_vector,
)
from ppg_sitl.sim.sensors import SensorSuite
from ppg_sitl.sim.truth import Truth


class UnsupportedVehicle(ValueError):
    """A valid vehicle the simulation cannot fly (none at present: kept for callers that catch it)."""


def apply_overlay_wind(wf: WindField, ext) -> None:
    """A vehicle's ``extensions`` steady wind (NED air velocity) and turbulence onto a wind field."""
    if ext.wind_n_m_s or ext.wind_e_m_s or ext.wind_d_m_s:
        wf.speed_m_s = math.hypot(ext.wind_n_m_s, ext.wind_e_m_s)
        wf.from_deg = math.degrees(math.atan2(-ext.wind_e_m_s, -ext.wind_n_m_s)) % 360.0
        wf.vertical_m_s = -ext.wind_d_m_s
    if ext.turbulence_sigma_m_s > 0.0:
        wf.turbulence_sigma_m_s = ext.turbulence_sigma_m_s
        wf.turbulence_length_m = ext.turbulence_length_m


def mount_imu(sensors: SensorSuite, ext) -> None:
    """A vehicle's ``extensions`` IMU errors onto its sensor suite: the fixed biases add to the
    turn-on draw, the misalignment rotates the payload-axis specific force and rate into the
    IMU's axes (before the biases: the error model of ``ppg-sitl simulate`` and the diagnosis)."""
    if any(ext.acc_bias_m_s2):
        sensors.accel_bias = sensors.accel_bias + np.asarray(ext.acc_bias_m_s2, float)
    if any(ext.gyro_bias_rad_s):
        sensors.gyro_bias = sensors.gyro_bias + np.asarray(ext.gyro_bias_rad_s, float)
    if any(ext.imu_misalignment_deg):
        sensors.imu_rotation = C_bn(*np.radians(ext.imu_misalignment_deg))


class Simulation:
    """The simulated vehicle in its world.

    Parameters
    ----------
    vehicle : a validated :class:`~ppg_sitl.config.vehicle.Vehicle`
    home : (lat_deg, lon_deg, ground_alt_msl_m, heading_deg); the ground is
        flat at the home elevation and the vehicle starts above home.
    start_agl_m : initial height of the payload above the ground, m.
    seed : seeds the sensor noise and the turbulence.
    wind : a :class:`~ppg_sitl.sim.atmosphere.WindField` (default: calm).

    The vehicle starts trimmed relative to the air: its canopy velocity is the
    still-air glide trim plus the wind at the vehicle (steady, turbulence and
    gusts as the field stands at t = 0), so its ground velocity is trim +
    wind.  A wind set after construction but before the first :meth:`step`
    (e.g. a ``--param SIM_WIND_SPD=...`` at start) is taken into account the
    same way at that first step.
    """

    def __init__(self, vehicle: Vehicle, home=DEFAULT_HOME, start_agl_m: float = 150.0, seed: int = 0,
                 wind: WindField | None = None):
        self.vehicle = vehicle
        self.model = Model(vehicle)
        self.dt = 1.0 / vehicle.simulation.physics_rate_hz
        self.home = tuple(float(v) for v in home)
        self.seed = int(seed)
        ext = vehicle.extensions
        self.nine = ext.k_roll > 0.0  #: the 9-DOF relative-roll model (extensions.k_roll > 0)
        #: the packed parameters the step uses (the 9-DOF ones with the roll joint appended)
        self.P = pack9(self.model.P, ext.k_roll, ext.c_roll) if self.nine else self.model.P
        self.wind = wind if wind is not None else WindField(seed=self.seed, smoothing_length_m=vehicle.geometry.chord_m)
        if wind is None:  # a fitted overlay's steady wind and turbulence (ppg-sitl diagnose) are the default
            apply_overlay_wind(self.wind, ext)
        self.actuators = Actuators(vehicle)
        if ext.motor_tau_s > 0.0:  # the thrust lag as the identification replay has it for a throttle
            self.actuators.pvec[P_MOTOR + PM_TAU] += ext.motor_tau_s
        self.sensors = SensorSuite(vehicle.sensors, self.home[0], self.home[1], self.home[2], seed=self.seed)
        mount_imu(self.sensors, ext)
        self._l_c = self.model.P[L_C]
        self._l_p = self.model.P[L_P]
        self._a_lim = (math.radians(vehicle.aerodynamics.alpha_min_deg),
                       math.radians(vehicle.aerodynamics.alpha_max_deg))
        k = np.zeros(N_K)  # constants and outputs of the compiled step (stepper_kernel.K_*)
        k[K_DT] = self.dt
        k[K_HOME_ALT] = self.home[2]
        k[K_LC] = self._l_c
        k[K_LP] = self._l_p
        k[K_AMIN], k[K_AMAX] = self._a_lim
        k[K_LAG:K_LAG + 3] = 1.0
        if ext.brake_tau_s > 0.0:  # (the motor's lag is its spool time constant's, below)
            k[K_TAU + 1:K_TAU + 3] = ext.brake_tau_s
            k[K_LAG + 1:K_LAG + 3] = 1.0 - math.exp(-self.dt / ext.brake_tau_s)
        k[K_THR_OFF] = ext.thrust_offset_m
        k[K_THR_ANG] = math.radians(ext.thrust_angle_deg)
        self._k = k
        self._u_ground = np.zeros(3)
        self.t = 0.0
        self.steps = 0
        self.reset(start_agl_m)
        self._load_kernels()

    def _load_kernels(self) -> None:
        """Call the compiled kernels once on scratch copies: loading them from numba's cache (or
        compiling them) then happens here, not in the first step of a real-time loop."""
        act = self.actuators
        P, extra = self.P, self.model.extra
        env = self.env.copy()
        physics_step(self.X.copy(), self.u.copy(), env, P, extra, act.state.copy(), act.pvec, self._k.copy())
        actuators_step(act.state.copy(), act.pvec, self.dt, 0.0, env.item(0), self._u_ground.copy())
        truth_vector(self.X, self.u, self.env, P, extra, self._k, True)

    # --- set-up ------------------------------------------------------------
    def reset(self, start_agl_m: float = 150.0) -> None:
        """Trimmed steady glide at the home heading, payload start_agl_m above the ground."""
        trim = trim_glide(self.model, alt_msl_m=self.home[2] + start_agl_m, cache=True)
        X = trim.X.copy()
        X[IPSI] = math.radians(self.home[3])
        dpos, _, _, _, _, _ = payload_kinematics(X, self._l_c, self._l_p)
        X[IN:IN + 3] = -dpos
        X[IN + 2] -= start_agl_m
        self.X = state9(X) if self.nine else X
        self.trim = trim
        self.u = trim.u.copy()
        self._k[K_APPLIED:K_APPLIED + 3] = self.u  # the lags start settled at the trim inputs
        self.env = self.model.env(self.home[2] + start_agl_m)
        self._airspeed = trim.airspeed_m_s
        self._wind_key = None
        self.status = "flying"
        self.status_text = "flying"
        self.touchdown: dict | None = None
        self._place_in_air_mass()

    def _place_in_air_mass(self) -> None:
        """Canopy velocity = trim (air-relative) + the wind at the vehicle now, in Sigma_c."""
        X = self.X
        w = self.wind.value_at(self.t, max(0.0, -X.item(IN + 2)))
        X[0:3] = self.trim.X[0:3] + C_bn(X.item(IPHI), X.item(ITHE), X.item(IPSI)) @ w
        self.env[1:4] = w

    @property
    def _airspeed(self) -> float:
        """Canopy airspeed after the last step: the airspeed the actuators see in the next."""
        return self._k.item(K_AIRSPEED)

    @_airspeed.setter
    def _airspeed(self, value: float) -> None:
        self._k[K_AIRSPEED] = value

    # --- stepping ------------------------------------------------------------
    def step(self) -> None:
        """Advance one physics step with the present actuator commands."""
        if self.status != "flying":
            act = self.actuators
            if not actuators_step(act.state, act.pvec, self.dt, 0.0, self.env.item(0), self._u_ground):
                act.raise_bad_demand()
            self.t += self.dt
            self.steps += 1
            return
        if self.steps == 0:
            self._place_in_air_mass()  # a wind set since construction: start in that air mass
        wf = self.wind
        if not (wf.is_steady and (wf.speed_m_s, wf.from_deg, wf.vertical_m_s) == self._wind_key):
            self._sample_wind()
        act = self.actuators
        code = physics_step(self.X, self.u, self.env, self.P, self.model.extra, act.state, act.pvec, self._k)
        if code == STEP_BAD_POWER:
            act.raise_bad_demand()
        self.t += self.dt
        self.steps += 1
        if code:
            if code == STEP_LANDED:
                self._touch_down(self._k[K_VP:K_VP + 3])
            else:
                self.status = "failed"
                self.status_text = _DOMAIN_TEXT[code](self._k.item(K_VALUE))

    def _sample_wind(self) -> None:
        """Sample the wind field into env; a steady field without turbulence or gusts is sampled once
        (until its steady attributes change)."""
        wf = self.wind
        w, w_rate = wf.sample(self.t, self.dt, max(0.0, -self.X.item(IN + 2)), self._airspeed)
        self._wind_key = (wf.speed_m_s, wf.from_deg, wf.vertical_m_s) if wf.is_steady else None
        env = self.env
        env[1:4] = w
        env[4:7] = w_rate

    def _touch_down(self, v_p: np.ndarray) -> None:
        self.touchdown = {"t": self.t, "vertical_m_s": float(v_p[2]),
                          "horizontal_m_s": float(math.hypot(v_p[0], v_p[1]))}
        self.status = "landed"
        self.status_text = (f"touchdown: vertical {v_p[2]:.2f} m/s, horizontal "
                            f"{math.hypot(v_p[0], v_p[1]):.2f} m/s")

    # --- outputs -------------------------------------------------------------
    def truth(self) -> Truth:
        """The true state at the present time (payload-centred, see :class:`~ppg_sitl.sim.truth.Truth`).

        After touchdown or a failure: resting on the ground, upright at the last heading."""
        status = self.status
        b = truth_vector(self.X, self.u, self.env, self.P, self.model.extra, self._k, status == "flying")
        pos, vel, acc, q, eul_p, w_p, sf, v_air_p, wind, eul_c, w_c, v_c, sc = _TRUTH_SLICES(b)
        V, alpha, beta, th_pc, ps_pc, alt, rho, dl, dr, thrust = sc.tolist()
        return Truth.from_fields({
            "t": self.t, "pos_ned": pos, "vel_ned": vel, "acc_ned": acc, "q_p": q, "euler_p": eul_p,
            "omega_p": w_p, "specific_force_p": sf, "v_air_p": v_air_p, "wind_ned": wind, "airspeed_m_s": V,
            "alpha_c": alpha, "beta_c": beta, "euler_c": eul_c, "omega_c": w_c, "v_c": v_c, "theta_pc": th_pc,
            "psi_pc": ps_pc, "alt_msl_m": alt, "rho_kg_m3": rho, "delta_left": dl, "delta_right": dr,
            "thrust_N": thrust, "on_ground": status == "landed"})

    @property
    def state(self) -> np.ndarray:
        """A copy of the model state (16 entries; 18 with the relative-roll joint) for logs and tests."""
        return self.X.copy()


_TRUTH_SLICES = itemgetter(*(slice(i, i + 3) for i in (T_POS, T_VEL, T_ACC)), slice(T_Q, T_Q + 4),
                           *(slice(i, i + 3) for i in (T_EULER_P, T_OMEGA_P, T_SF, T_VAIR_P, T_WIND, T_EULER_C,
                                                       T_OMEGA_C, T_V_C)),
                           slice(T_SCALARS, T_SCALARS + 10))

_DOMAIN_TEXT = {
    1: lambda v: "simulation left the model's domain: non-finite state",
    2: lambda v: f"simulation left the model's domain: canopy airspeed {v:.2f} m/s (collapse)",
    3: lambda v: (f"simulation left the model's domain: canopy angle of attack {math.degrees(v):.1f} deg "
                  "(front collapse)"),
    4: lambda v: f"simulation left the model's domain: canopy angle of attack {math.degrees(v):.1f} deg (stall)",
    5: lambda v: "simulation left the model's domain: canopy attitude beyond +-85 deg",
    6: lambda v: f"simulation left the model's domain: relative pitch {math.degrees(v):.1f} deg beyond +-80 deg",
}
