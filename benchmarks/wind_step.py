"""The model's response to a sharp-edged 6 m/s side wind step, and to the same wind ramped in.

Flies :class:`ppg_sitl.sim.simulation.Simulation` (default vehicle, brakes free, motor
off, 2000 m above the ground, heading north) in calm air for 2 s, then changes
the steady wind to 6 m/s from 90 deg (across the flight path, from the right)
or from 45 deg, either at once (a sharp-edged step, what a bare attribute
change or SIM_WIND_RAMP = 0 gives) or blended in over SIM_WIND_RAMP's default.
Prints the outcome and a sensitivity table (which model terms the departure
depends on), and plots the responses to docs/wind-step.png.  See
docs/wind-step.md.

    python benchmarks/wind_step.py [--no-plot]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.model import packing as pk
from ppg_sitl.sim.atmosphere import WIND_RAMP_S
from ppg_sitl.sim.simulation import Simulation

T_CHANGE_S = 2.0
SPEED_M_S = 6.0
OUT = Path(__file__).resolve().parent.parent / "docs" / "wind-step.png"


def fly(from_deg=90.0, ramp_s=0.0, duration_s=30.0, mod=None):
    """Time histories (rows: t - T_CHANGE_S, airspeed, alpha, beta, roll, pitch, yaw rate,
    theta_pc, psi_pc; angles in degrees) and the final status text."""
    sim = Simulation(load_vehicle("default"), start_agl_m=2000.0)
    if mod is not None:
        mod(sim.model.P)
        sim.reset(2000.0)
    n_change = int(round(T_CHANGE_S / sim.dt))
    rows = []
    while sim.t < duration_s and sim.status == "flying":
        if sim.steps == n_change:
            sim.wind.change_steady(sim.t, ramp_s, speed_m_s=SPEED_M_S, from_deg=from_deg)
        sim.step()
        if sim.steps % 10 == 0:
            tr = sim.truth()
            rows.append((sim.t - T_CHANGE_S, tr.airspeed_m_s, math.degrees(tr.alpha_c),
                         math.degrees(tr.beta_c), math.degrees(tr.euler_c[0]),
                         math.degrees(tr.euler_c[1]), math.degrees(tr.omega_c[2]),
                         math.degrees(tr.theta_pc), math.degrees(tr.psi_pc)))
    return np.array(rows), sim.status, sim.t - T_CHANGE_S, sim.status_text


def _scale(index, factor):
    def mod(P):
        P[index] *= factor
    return mod


SENSITIVITY = [
    ("as calibrated", None),
    ("side apparent mass A_AM[1,1] = 0", _scale(pk.A_AM + 7, 0.0)),
    ("roll apparent inertia A_AM[3,3] = 0", _scale(pk.A_AM + 21, 0.0)),
    ("yaw apparent inertia A_AM[5,5] = 0", _scale(pk.A_AM + 35, 0.0)),
    ("C_l_beta = 0", _scale(pk.ClB, 0.0)),
    ("C_l_beta sign reversed", _scale(pk.ClB, -1.0)),
    ("C_n_beta x 0.5", _scale(pk.CNB, 0.5)),
    ("C_n_r x 2", _scale(pk.CNR, 2.0)),
    ("C_Y_beta = 0", _scale(pk.CYB, 0.0)),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-plot", action="store_true")
    args = ap.parse_args(argv)
    runs = {
        "step from 90 deg": fly(90.0, 0.0),
        "step from 45 deg": fly(45.0, 0.0),
        f"from 90 deg over {WIND_RAMP_S:g} s": fly(90.0, WIND_RAMP_S),
    }
    print(f"{SPEED_M_S:g} m/s wind change at t = {T_CHANGE_S:g} s (times below: since the change)")
    for name, (r, status, t_end, text) in runs.items():
        i_max = int(np.argmax(r[:, 1]))
        print(f"  {name:22s} {status:7s} at {t_end:5.2f} s; peak airspeed {r[i_max, 1]:5.1f} m/s at "
              f"{r[i_max, 0]:4.1f} s, peak |beta| {np.abs(r[:, 3]).max():4.1f} deg, peak yaw rate "
              f"{np.abs(r[:, 6]).max():4.1f} deg/s, lowest canopy pitch {r[:, 5].min():6.1f} deg  {text}")
    print("\nsensitivity of the sharp-edged step from 90 deg (one change at a time, re-trimmed):")
    for name, mod in SENSITIVITY:
        r, status, t_end, _ = fly(90.0, 0.0, mod=mod)
        print(f"  {name:38s} {status:7s} {t_end:6.2f} s  peak airspeed {r[:, 1].max():5.1f} m/s, "
              f"lowest canopy pitch {r[:, 5].min():6.1f} deg, peak roll {np.abs(r[:, 4]).max():5.1f} deg")
    if args.no_plot:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    panels = [(1, "canopy airspeed, m/s"), (3, "sideslip beta, deg"), (4, "canopy roll, deg"),
              (5, "canopy pitch, deg"), (6, "canopy yaw rate r_c, deg/s"), (7, "relative pitch theta_pc, deg")]
    for ax, (col, label) in zip(axes.ravel(), panels):
        for name, (r, status, _t_end, _) in runs.items():
            ax.plot(r[:, 0], r[:, col], label=name + ("" if status == "flying" else f" ({status})"))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.axvline(0.0, color="k", lw=0.5)
    for ax in axes[-1]:
        ax.set_xlabel("time since the wind change, s")
    axes[0, 0].legend(fontsize=8)
    axes[2, 1].axhline(80.0, color="r", lw=0.5, ls="--")
    for ax in axes.ravel():
        ax.set_xlim(-1.0, 20.0)
    fig.suptitle(f"{SPEED_M_S:g} m/s steady wind set at once (sharp-edged) or ramped in, default vehicle, "
                 "brakes free, motor off")
    fig.tight_layout()
    fig.savefig(OUT, dpi=90)
    print(f"\nplot: {OUT}")


if __name__ == "__main__":
    main()
