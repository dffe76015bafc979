"""Closed-loop runs of the bundled autopilot's estimator and controller on the Simulation directly
(no process, no MAVLink): the sensors are sampled as the SITL process samples them (the IMU at the
autopilot's control rate, the GPS on the physics grid, the last fix handed on until a new one),
and the truth is read only to score.  Shared by tests/test_autopilot_estimator.py and
tests/test_autopilot_control.py."""

from __future__ import annotations

import math

import numpy as np

from autopilot.control import Controller, Setpoint, wrap_pi
from autopilot.estimator import Estimator
from autopilot.gains import Gains
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.sim.atmosphere import WindField
from ppg_sitl.sim.simulation import Simulation

CONTROL_RATE_HZ = 50.0
#: moderate turbulence: sigma_w = 0.1 W_20 with W_20 = 30 kt (MIL-F-8785C), see WindField
MODERATE_SIGMA_W = 0.1 * 30.0 * 0.514444

#: open-loop manoeuvres for the estimator runs: (start s, left brake, right brake, throttle)
TURNS = [(0.0, 0.0, 0.0, 0.0), (10.0, 0.0, 0.2, 0.5), (35.0, 0.0, 0.0, 0.5), (50.0, 0.2, 0.0, 0.5),
         (75.0, 0.0, 0.0, 0.6), (90.0, 0.0, 0.2, 0.6)]


def make_sim(wind_m_s=0.0, turbulence=0.0, seed=1, start_agl_m=300.0, wind_from_deg=60.0):
    veh = load_vehicle("default")
    wf = WindField(speed_m_s=wind_m_s, from_deg=wind_from_deg, turbulence_sigma_m_s=turbulence, seed=seed,
                   smoothing_length_m=veh.geometry.chord_m)
    return Simulation(veh, start_agl_m=start_agl_m, seed=seed, wind=wf)


def canopy_air_forward_speed(tr) -> float:
    """u_c through the air (= the paper's canopy u_c in calm air)."""
    return tr.airspeed_m_s * math.cos(tr.alpha_c) * math.cos(tr.beta_c)


def fly_estimator(wind_m_s=0.0, turbulence=0.0, seed=1, duration_s=100.0, schedule=TURNS):
    """The estimator on an open-loop flight with turns; rows of (t, attitude error deg, horizontal
    position error m, horizontal wind error m/s, forward-speed error m/s, eph m)."""
    sim = make_sim(wind_m_s, turbulence, seed)
    est = Estimator(None, origin=sim.home[:3])
    every = int(round(1.0 / (CONTROL_RATE_HZ * sim.dt)))
    gps = None
    rows = []
    ev = 0
    k = 0
    while sim.t < duration_s:
        if ev < len(schedule) and sim.t >= schedule[ev][0]:
            sim.actuators.command(*schedule[ev][1:])
            ev += 1
        tr = sim.truth()
        g = sim.sensors.gps(tr)
        if g is not None:
            gps = g
        if k % every == 0:
            nav = est.update(sim.t, sim.sensors.imu(tr), gps)
            if est.initialised:
                dot = min(1.0, abs(float(np.dot(nav.quat, tr.q_p))))
                rows.append((sim.t, math.degrees(2.0 * math.acos(dot)),
                             math.hypot(*(nav.pos_ned_m[:2] - tr.pos_ned[:2])),
                             math.hypot(*(nav.wind_ned_m_s[:2] - tr.wind_ned[:2])),
                             nav.forward_speed_m_s - canopy_air_forward_speed(tr), gps.eph_m))
        sim.step()
        k += 1
    return np.array(rows), est


def fly_paper_scenario(gain_params=None, wind_m_s=0.0, turbulence=0.0, seed=1, engage_s=15.0, after_s=45.0,
                       speed_m_s=8.0, heading_change_rad=math.pi / 2):
    """Paper Fig. 9 on the Simulation: steady glide, then at ``engage_s`` hold the altitude, u_c =
    ``speed_m_s`` and turn by ``heading_change_rad``; the controller sees only the estimate.
    Returns (metrics dict from the truth, rows of (t since engage, altitude change m, heading error
    deg, canopy u_c m/s, thrust N, vertical wind m/s up, estimated u_c m/s, left and right brake
    commands, the brake sum delta_e flown))."""
    sim = make_sim(wind_m_s, turbulence, seed, start_agl_m=200.0, wind_from_deg=30.0)
    est = Estimator(None, origin=sim.home[:3])
    ctl = Controller(Gains.from_params(gain_params or {}))
    every = int(round(1.0 / (CONTROL_RATE_HZ * sim.dt)))
    gps = None
    sp = None
    rows = []
    k = 0
    h0 = psi0 = 0.0
    while sim.t < engage_s + after_s and sim.status == "flying":
        tr = sim.truth()
        g = sim.sensors.gps(tr)
        if g is not None:
            gps = g
        if k % every == 0:
            nav = est.update(sim.t, sim.sensors.imu(tr), gps)
            if sim.t >= engage_s:
                if sp is None:
                    sp = Setpoint(nav.alt_msl_m, speed_m_s, wrap_pi(nav.yaw + heading_change_rad))
                    h0, psi0, t_e = tr.alt_msl_m, tr.euler_p[2], sim.t
                cmd = ctl.update(1.0 / CONTROL_RATE_HZ, nav, sp)
                sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
                rows.append((sim.t - t_e, tr.alt_msl_m - h0,
                             math.degrees(wrap_pi(tr.euler_p[2] - psi0 - heading_change_rad)),
                             canopy_air_forward_speed(tr), tr.thrust_N, -float(tr.wind_ned[2]),
                             nav.forward_speed_m_s, cmd.brake_left, cmd.brake_right, ctl.delta_e))
        sim.step()
        k += 1
    a = np.array(rows)
    late = a[:, 0] >= 30.0
    last = a[:, 0] >= a[-1, 0] - 5.0
    metrics = {
        "status": sim.status,
        "alt_msl_m": h0,
        "altitude_undershoot_m": float(-min(0.0, a[:, 1].min())),
        "max_altitude_error_after_30s_m": float(np.abs(a[late, 1]).max()),
        "final_thrust_N": float(a[last, 4].mean()),
        "max_heading_error_after_30s_deg": float(np.abs(a[late, 2]).max()),
        "max_speed_error_after_30s_m_s": float(np.abs(a[late, 3] - speed_m_s).max()),
        "rms_speed_error_after_30s_m_s": float(np.sqrt(np.mean((a[late, 3] - speed_m_s) ** 2))),
        "rms_heading_error_after_30s_deg": float(np.sqrt(np.mean(a[late, 2] ** 2))),
        "mean_vertical_wind_m_s": float(np.mean(a[:, 5])),
        "min_vertical_wind_20s_mean_m_s": float(np.min(np.convolve(a[:, 5], np.ones(1000) / 1000, "valid")))
        if len(a) > 1000 else float("nan"),
    }
    return metrics, a


def fly_loiter_scenario(gain_params=None, wind_m_s=0.0, turbulence=0.0, seed=1, wind_from_deg=270.0,
                        radius_m=60.0, after_s=100.0, legs=((300.0, 0.0), (300.0, 300.0)),
                        centre=(0.0, 300.0)):
    """The interop tests' mission on the Simulation: waypoints (tracks from the previous one, the
    turn begun 60 m before each), then a clockwise loiter; guidance at GUIDANCE_RATE_HZ on the
    estimate with the wind low-passed as the autopilot does (GUIDANCE_WIND_TAU_S), the loops at
    the control rate.  Returns (t_reached: when the circle was reached (within 25 % of the radius,
    as the mission runner says), rows of (t, truth north, east, distance from the centre m, yaw
    deg, yaw-rate deg/s, roll deg, leg index))."""
    from autopilot.core import GUIDANCE_RATE_HZ, GUIDANCE_WIND_TAU_S
    from autopilot.guidance import Guidance
    from autopilot.mission import Target

    sim = make_sim(wind_m_s, turbulence, seed, start_agl_m=150.0, wind_from_deg=wind_from_deg)
    est = Estimator(None, origin=sim.home[:3])
    ctl = Controller(Gains.from_params(gain_params or {}))
    gd = Guidance()
    every = int(round(1.0 / (CONTROL_RATE_HZ * sim.dt)))
    alt = sim.home[2] + 150.0
    gps = sp = wind_f = t_wind = prev = t_reached = None
    k, t_next, leg = 0, 0.0, 0
    rows = []
    while sim.status == "flying" and (t_reached is None or sim.t <= t_reached + after_s):
        tr = sim.truth()
        g = sim.sensors.gps(tr)
        if g is not None:
            gps = g
        if k % every == 0:
            nav = est.update(sim.t, sim.sensors.imu(tr), gps)
            if nav.converged and sim.t >= t_next:
                t_next = sim.t + 1.0 / GUIDANCE_RATE_HZ - 1e-6
                w = nav.wind_ned_m_s
                if wind_f is None:
                    wind_f = w.copy()
                else:
                    wind_f = wind_f + (sim.t - t_wind) / (GUIDANCE_WIND_TAU_S + sim.t - t_wind) * (w - wind_f)
                t_wind = sim.t
                pos = (float(nav.pos_ned_m[0]), float(nav.pos_ned_m[1]))
                prev = pos if prev is None else prev
                if leg < len(legs) and math.hypot(pos[0] - legs[leg][0], pos[1] - legs[leg][1]) < 60.0:
                    prev, leg = legs[leg], leg + 1
                if leg < len(legs):
                    tg = Target("waypoint", legs[leg][0], legs[leg][1], alt, prev, 0.0, 1, 30.0)
                else:
                    tg = Target("loiter", centre[0], centre[1], alt, None, radius_m, 1, 30.0)
                    d = math.hypot(pos[0] - centre[0], pos[1] - centre[1])
                    if t_reached is None and abs(d - radius_m) <= 0.25 * radius_m:
                        t_reached = sim.t
                raw, nav.wind_ned_m_s = nav.wind_ned_m_s, wind_f
                sp = gd.update(nav, tg, pos)
                nav.wind_ned_m_s = raw
            if sp is not None:
                cmd = ctl.update(1.0 / CONTROL_RATE_HZ, nav, sp)
                sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
                n, e = float(tr.pos_ned[0]), float(tr.pos_ned[1])
                rows.append((sim.t, n, e, math.hypot(n - centre[0], e - centre[1]),
                             math.degrees(tr.euler_p[2]), math.degrees(float(tr.omega_p[2])),
                             math.degrees(tr.euler_p[0]), leg))
        sim.step()
        k += 1
    return t_reached, np.array(rows)


def circle_figures(t_reached, rows, radius_m=60.0, settle_s=25.0, turns=1.0, speed_m_s=8.0):
    """(mean, min, max) distance from the centre over ``turns`` circles at ~speed_m_s from
    ``settle_s`` after the circle was reached (as tests/interop_helpers.check_loiter_end)."""
    span = turns * 2.0 * math.pi * radius_m / speed_m_s
    m = (rows[:, 0] >= t_reached + settle_s) & (rows[:, 0] <= t_reached + settle_s + span)
    d = rows[m, 3]
    return float(d.mean()), float(d.min()), float(d.max())
