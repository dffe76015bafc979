"""How ``dynamics_reference.npz`` was made.

It was run once against the original array-based dynamics (commit 357582b),
before the fast path; re-running it now would regenerate the reference from
the current code, which defeats its purpose.  Run from the repository root.
"""

import numpy as np

from ppg_sitl.model.dynamics import derivatives, eom, tensions
from ppg_sitl.model.integrate import rk4_advance, rk4_batch, rk4_run, rk4_step
from ppg_sitl.model.model import Model
from tests.reference_dynamics import body_terms  # was ppg_sitl.model.dynamics.body_terms

P = Model.load().P
rng = np.random.default_rng(20240611)
X0 = np.array([9.21, 0, 2.49, 0, 0, 0, 0, 0, -0.0843, 0, 0, 0.0602, 0, 0, 0, 0])
n = 16
Xs = np.empty((n, 16))
Us = np.empty((n, 3))
Es = np.empty((n, 7))
EXs = np.empty((n, 12))
for i in range(n):
    X = X0.copy()
    X[0:3] += rng.normal(0, [2.0, 1.5, 1.5])
    X[3:6] = rng.normal(0, 0.4, 3)
    X[6:8] = rng.normal(0, 0.5, 2)
    X[8] = rng.normal(0, 0.3)
    X[9] = rng.normal(0, 0.3)
    X[10] = rng.normal(0, 0.4)
    X[11] = rng.normal(0.05, 0.3)
    X[12] = rng.uniform(-np.pi, np.pi)
    X[13:16] = rng.normal(0, 100, 3)
    u = np.array([rng.uniform(0, 150), rng.uniform(0, 0.5), rng.uniform(0, 0.5)])
    env = np.array([rng.uniform(0.9, 1.3), *rng.normal(0, 4, 3), *rng.normal(0, 1, 3)])
    ex = rng.normal(0, 5, 12) if i % 2 else np.zeros(12)
    if i == 0:  # the trim-ish state of the benchmark, still air, no inputs
        X = X0.copy()
        u = np.zeros(3)
        env = np.array([1.225, 0, 0, 0, 0, 0, 0])
        ex = np.zeros(12)
    if i == 1:  # below V_MIN: canopy aerodynamics off
        env[1:7] = 0.0
        X[0:3] = [0.2, 0.1, 0.1]
    Xs[i], Us[i], Es[i], EXs[i] = X, u, env, ex

XD = np.array([derivatives(Xs[i], Us[i], Es[i], P, EXs[i]) for i in range(n)])
EE = np.empty((n, 12, 12))
FF = np.empty((n, 12))
BT = []
TR = np.empty((n, 3))
TL = np.empty((n, 3))
RES = np.empty((n, 13))
for i in range(n):
    EE[i], FF[i] = eom(Xs[i], Us[i], Es[i], P, EXs[i])
    bt = body_terms(Xs[i], Us[i], Es[i], P, EXs[i])
    BT.append(np.concatenate([np.ravel(a) for a in bt]))
    TR[i], TL[i], RES[i] = tensions(Xs[i], XD[i], Us[i], Es[i], P, EXs[i])
BT = np.array(BT)
h = 1 / 400
STEP = np.array([rk4_step(Xs[i], Us[i], Es[i], P, EXs[i], h) for i in range(n)])
RUN = rk4_run(Xs[0], Us[0:1], Es[0], P, EXs[0], h, 400)
ADV = np.array([rk4_advance(Xs[i], Us[i], Es[i], P, EXs[i], h, 100) for i in range(2, n)])
BATCH = rk4_batch(Xs[2:].copy(), Us[2:].copy(), Es[2:].copy(), np.tile(P, (n - 2, 1)), h, 100)
np.savez("tests/data/dynamics_reference.npz", P=P, X=Xs, u=Us, env=Es, extra=EXs, xdot=XD,
         E=EE, F=FF, body_terms=BT, F_R=TR, F_L=TL, res=RES, step=STEP, run=RUN, advance=ADV,
         batch=BATCH, h=h)
