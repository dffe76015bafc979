"""Deferred physics steps (Simulation.defer_step / advance, the vehicle loop in lock-step) do what
the same number of single steps does, bit for bit."""

import dataclasses
import math

import numpy as np

from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.sim.simulation import Simulation
from ppg_sitl.sitl.process import SitlConfig, VehicleProcess


def _snapshot(sim):
    return (sim.X.tobytes(), sim.u.tobytes(), sim.env.tobytes(), sim.actuators.state.tobytes(),
            sim._k.tobytes(), sim.t, sim.steps, sim.status, sim.touchdown)


def test_advance_is_single_steps_through_the_touchdown():
    v = load_vehicle("default")
    a, b = Simulation(v, start_agl_m=3.0), Simulation(v, start_agl_m=3.0)
    for s in (a, b):
        s.actuators.command(0.2, 0.3, 0.0)
    a.step()
    b.step()  # (the first step places the vehicle in the air mass: a single step either way)
    for n in (1, 3, 4, 37, 400, 1200):
        for _ in range(n):
            a.step()
        b.defer_step()
        for _ in range(n - 1):
            b.pending += 1
        b.sync()
        assert _snapshot(a) == _snapshot(b)
    assert a.status == "landed" and a.touchdown is not None


def _bits(sample):
    """A sensor sample's fields, the arrays as their bytes."""
    return [np.asarray(getattr(sample, f.name)).tobytes() for f in dataclasses.fields(sample)]


def _fly(defer: bool, steps: int = 800):
    p = VehicleProcess(SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, speedup=math.inf, seed=2))
    try:
        assert p.stepper.defer
        p.stepper.defer = defer
        p.start()
        states, deferred = [], 0
        for _ in range(steps):
            if p.k % 4 == 0:
                p.poll_inputs()
            p.step()
            deferred += p.sim.pending > 0
            if p.k % 4 == 0:
                states.append(p.sim.X.copy())  # (every 4th step the deferred steps are done)
        return np.array(states), _bits(p.sensing.imu), _bits(p.sensing.gps), p.truth().pos_ned, deferred
    finally:
        p.close()


def test_the_vehicle_loop_flies_the_same_with_deferred_steps():
    xa, imu_a, gps_a, pos_a, n_a = _fly(False)
    xb, imu_b, gps_b, pos_b, n_b = _fly(True)
    assert n_a == 0 and n_b > 300  # the steps were deferred
    assert xa.tobytes() == xb.tobytes()
    assert imu_a == imu_b and gps_a == gps_b
    assert pos_a.tobytes() == pos_b.tobytes()
