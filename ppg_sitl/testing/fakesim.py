"""A kinematic stand-in for :class:`ppg_sitl.sim.simulation.Simulation` (``--sim fake``).

Same attributes and methods as the real Simulation, no aerodynamics: constant
airspeed, a turn rate from the differential brake, a sink rate that thrust
reduces, touchdown at the home ground level minus ``ground_depth_m``.  Used to
test and benchmark the MAVLink side without the model's cost; never the
default.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ppg_sitl.config.defaults import DEFAULT_HOME
from ppg_sitl.model.isa import G0_M_S2
from ppg_sitl.sim.truth import Truth


class _Servo:
    def __init__(self):
        self.position = 0.0
        self.stuck = False
        self.broken = False


class _Actuators:
    def __init__(self):
        self.left, self.right = _Servo(), _Servo()
        self.motor = SimpleNamespace(failed=False, throttle=0.0, power_W=0.0)
        self.battery = SimpleNamespace(voltage_V=50.0, current_A=0.5, remaining=1.0,
                                       consumed_mAh=0.0, failed=False)

    def command(self, brake_left, brake_right, throttle):
        for v in (brake_left, brake_right, throttle):
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"command {v} outside 0..1")
        if not self.left.stuck:
            self.left.position = 0.0 if self.left.broken else brake_left
        if not self.right.stuck:
            self.right.position = 0.0 if self.right.broken else brake_right
        self.motor.throttle = 0.0 if self.motor.failed or self.battery.failed else throttle


class _Sensors:
    def __init__(self, sensors_cfg, seed, home):
        self.cfg = sensors_cfg
        self.home = home
        self.gps_enabled = True
        self.rng = np.random.default_rng(seed)
        self.accel_noise_m_s2 = sensors_cfg.accel_noise_m_s2
        self.gyro_noise_rad_s = sensors_cfg.gyro_noise_rad_s
        self.gps_fix_type = sensors_cfg.gps_fix_type
        self.gps_rate_hz = sensors_cfg.gps_rate_hz  # (every call gives a fix: the feed sets the rate)

    def draw_imu_noise(self):
        return self.rng.standard_normal(6)

    def imu(self, tr: Truth, noise=None):
        n = self.rng.standard_normal(6) if noise is None else noise
        return SimpleNamespace(
            time_usec=int(tr.t * 1e6), accel=tr.specific_force_p + self.accel_noise_m_s2 * n[:3],
            gyro=tr.omega_p + self.gyro_noise_rad_s * n[3:], mag=np.array([0.2, 0.0, 0.4]),
            abs_pressure_hPa=1013.25 - 0.12 * tr.alt_msl_m, diff_pressure_hPa=0.6,
            pressure_alt_m=tr.alt_msl_m, temperature_C=15.0)

    def gps(self, tr: Truth):
        home = self.home
        if not self.gps_enabled:
            return SimpleNamespace(lat_deg=0.0, lon_deg=0.0, alt_msl_m=0.0, vel_ned=np.zeros(3),
                                   ground_speed_m_s=0.0, course_deg=0.0, fix_type=0, satellites=0,
                                   eph_m=99.99, epv_m=99.99, time_usec=int(tr.t * 1e6))
        from ppg_sitl.sim.geo import ned_to_geodetic
        lat, lon, alt = ned_to_geodetic(home[0], home[1], home[2], tr.pos_ned)
        v = tr.vel_ned
        return SimpleNamespace(lat_deg=lat, lon_deg=lon, alt_msl_m=alt, vel_ned=v,
                               ground_speed_m_s=math.hypot(v[0], v[1]),
                               course_deg=math.degrees(math.atan2(v[1], v[0])) % 360.0,
                               fix_type=self.gps_fix_type, satellites=12, eph_m=1.2, epv_m=2.0,
                               time_usec=int(tr.t * 1e6))


class FakeSimulation:
    def __init__(self, vehicle, home=DEFAULT_HOME, seed=0, wind=None,
                 ground_depth_m: float = 100.0):
        from ppg_sitl.sim.atmosphere import WindField

        self.vehicle = vehicle
        self.home = tuple(home)
        self.dt = 1.0 / vehicle.simulation.physics_rate_hz
        self.t = 0.0
        self.actuators = _Actuators()
        self.sensors = _Sensors(vehicle.sensors, seed, self.home)
        self.wind = wind if wind is not None else WindField(seed=seed)
        self.status = "flying"
        self.status_text = ""
        self.touchdown = None
        self.ground_depth_m = ground_depth_m
        self.pos = np.zeros(3)
        self.psi = math.radians(home[3])
        self.vel = np.zeros(3)
        self.r = 0.0

    def step(self):
        if self.status != "flying":
            self.t += self.dt
            return
        a = self.actuators
        dl, dr = a.left.position, a.right.position
        thr = a.motor.throttle
        self.r = 0.5 * (dr - dl)
        self.psi += self.r * self.dt
        w = self.wind.steady_ned()
        va = 10.0 - 2.0 * (dl + dr) / 2
        sink = 1.2 + 0.5 * (dl + dr) - 2.5 * thr
        self.vel = np.array([va * math.cos(self.psi) + w[0], va * math.sin(self.psi) + w[1], sink])
        self.pos = self.pos + self.vel * self.dt
        self.t += self.dt
        if self.pos[2] >= self.ground_depth_m:
            self.status = "landed"
            self.status_text = "touchdown"
            self.touchdown = {"vertical_m_s": float(self.vel[2]),
                              "horizontal_m_s": float(math.hypot(self.vel[0], self.vel[1]))}
            self.vel = np.zeros(3)
            self.r = 0.0

    def truth(self) -> Truth:
        c, s = math.cos(self.psi / 2), math.sin(self.psi / 2)
        z3 = np.zeros(3)
        return Truth(
            t=self.t, pos_ned=self.pos.copy(), vel_ned=self.vel.copy(), acc_ned=z3,
            q_p=np.array([c, 0.0, 0.0, s]), euler_p=np.array([0.0, 0.0, self.psi]),
            omega_p=np.array([0.0, 0.0, self.r]), specific_force_p=np.array([0.0, 0.0, -G0_M_S2]),
            v_air_p=np.array([10.0, 0.0, 0.0]), wind_ned=self.wind.steady_ned(),
            airspeed_m_s=10.0, alpha_c=0.1, beta_c=0.0, euler_c=np.array([0.0, 0.0, self.psi]),
            omega_c=z3, v_c=np.array([10.0, 0.0, 1.0]), theta_pc=0.0, psi_pc=0.0,
            alt_msl_m=self.home[2] - self.pos[2], rho_kg_m3=1.2,
            delta_left=self.actuators.left.position, delta_right=self.actuators.right.position,
            thrust_N=400.0 * self.actuators.motor.throttle, on_ground=self.status == "landed")


FAKE = "ppg_sitl.testing.fakesim:create_sim"  #: the ``--sim`` spec that selects this stand-in


def create_sim(vehicle, home, seed, start_agl_m):
    """The ``--sim MODULE:FACTORY`` factory: the kinematic stand-in."""
    return FakeSimulation(vehicle, home=home, seed=seed, ground_depth_m=start_agl_m)
