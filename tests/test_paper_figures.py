"""The default vehicle against the published figures of Ochi & Watanabe (2011).

The numbers are copied here from the paper (section 4.1 trim, Table 1,
Appendix 2) so that the test does not depend on the package's own copy of
them (``ppg_sitl/config/reference/ochi_watanabe_2011.yaml``, checked against these
numbers below).

Appendix 2 is checked row by row (:func:`appendix_2_violations`): each row's
difference ||M_i - P_i|| / ||P_i|| against a bound, and every entry larger than
5 % of its row's norm, |M_ij - P_ij| / ||P_i||; the input matrices also column
by column (the inputs' units differ, N and rad: a row of B is dominated by the
brake column and would not see the thrust column).  The rows and entries the
calibrated model does not match today are named in UNMATCHED with their own
bound and the reason; a test perturbs the model's matrices to show that the
check rejects a lost row or column.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppg_sitl.analysis.linear import linearise, modes, split, split_T, state_transform
from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.model.model import Model

# --- section 4.1: steady glide, no thrust, no brake --------------------------------
TRIM = {"airspeed_m_s": 9.54, "alpha_deg": 15.1, "theta_c_deg": 3.45, "theta_pc_deg": -4.83}

# --- Table 1 ------------------------------------------------------------------------
OSCILLATORY = [  # (block, name, eigenvalue, wn, zeta)
    ("longitudinal", "relative pitching", complex(-3.36, 1.97), 3.89, 0.863),
    ("longitudinal", "canopy pitching", complex(-0.285, 0.941), 0.983, 0.290),
    ("lateral", "relative yawing", complex(-0.150, 5.03), 5.03, 0.0297),
    ("lateral", "Dutch roll", complex(-0.224, 0.721), 0.755, 0.297),
]
FIRST_ORDER = {"longitudinal": [-1.96, -0.557], "lateral": [-121.0, -1.35, 0.0]}
WN_RTOL = 0.01  #: natural frequencies, relative
ZETA_RTOL = 0.02  #: damping ratios, relative (zeta = 0.0297 -> 0.0291 .. 0.0303)

# --- Appendix 2 ----------------------------------------------------------------------
# longitudinal states [u_c w_c q_c theta_c q_pc theta_pc], inputs [F_pthX delta_e]
A_LONG = np.array([
    [-0.53697, 0.071012, 2.4840, -2.8799, -0.2382, 0.61035],
    [-0.23140, -1.5516, 1.1585, -0.86154, 0.12228, 0.38697],
    [0.02926, 0.19233, -0.98936, -1.0546, 0.38030, 0.66983],
    [0, 0, 1, 0, 0, 0],
    [0.29554, -1.4250, 2.8436, 1.0502, -6.7271, -15.844],
    [0, 0, 0, 0, 1, 0],
])
B_LONG = np.array([
    [1.2966e-3, -32.647],
    [8.2210e-4, -18.646],
    [1.4230e-3, 5.2030],
    [0, 0],
    [-1.2710e-3, -4.8906],
    [0, 0],
])
T_LONG = np.array([
    [0.99645, 0.084212, 6.8278, 0, 0.33200, -1.6954],
    [-0.084212, 0.99645, -0.54898, 0, 0, 9.3928],
    [0, 0, 1, 0, 1, 0],
    [0, 0, 0, 1, 0, 1],
    [0, 0, 0, 0, 1, 0],
    [0, 0, 0, 0, 0, 1],
])
# lateral states [v_c p_c r_c phi_c r_pc psi_pc psi_c], input [delta_r]
A_LAT = np.array([
    [-0.19269, 2.2418, -3.2798, 1.1958, -5.8945e-4, -0.091265, 0],
    [-0.019645, -0.062424, 0.77299, -1.1901, 9.7908e-4, 0.078414, 0],
    [20.311, -152.59, -122.48, 2.5409e-4, 7.9074e-3, 0.64332, 0],
    [0, 1, 0.060345, 0, 0, 0, 0],
    [-20.339, 152.59, 123.07, -0.48119, -0.31324, -26.106, 0],
    [0, 0, 0, 0, 1, 0, 0],
    [0, 0, 1.0018, 0, 0, 0, 0],
])
B_LAT = np.array([[0.024676], [-0.0059881], [529.09], [0], [-529.04], [0], [0]])
T_LAT = np.array([
    [1, -6.8498, -0.027958, 0, -0.027958, -9.2167, 0],
    [0, 0.99645, 0.084212, 0, 0.084212, 0, 0],
    [0, -0.084212, 0.99645, 0, 0.99645, 0, 0],
    [0, 0, 0, 0.99847, 0, 0.060252, 0],
    [0, 0, 0, 0, 1, 0, 0],
    [0, 0, 0, 0, 0, 1, 0],
    [0, 0, 0, -0.084236, 0, 0.99674, 1],
])
PAPER = {"A_long": A_LONG, "B_long": B_LONG, "T_long": T_LONG,
         "A_lat": A_LAT, "B_lat": B_LAT, "T_lat": T_LAT}
#: default bounds, relative to the row's norm (or the column's, for B), a margin over today's
#: worst matched row and entry (A_long q_c row 1.95 %, entries 1.0 %; A_lat 0.81 %, 0.69 %;
#: B_long 0.27 %, 0.13 %; B_lat 0.10 %; T 1e-4)
ROW_BOUND = {"A_long": 0.03, "B_long": 0.005, "A_lat": 0.015, "B_lat": 0.003, "T_long": 0.001,
             "T_lat": 0.001}
ENTRY_BOUND = {"A_long": 0.015, "B_long": 0.005, "A_lat": 0.01, "B_lat": 0.003, "T_long": 0.001,
               "T_lat": 0.001}
ENTRY_SHARE = 0.05  #: entries above this share of their row's (column's) norm are checked one by one
_A_LONG_WHY = ("not matched by the calibrated parameter set: calibrate fits every dynamic entry of "
               "Appendix 2 and the Table 1 eigenvalues at once with the trim imposed exactly, and "
               "this is where its residual lies (cause in the paper's unpublished parameters not "
               "identified)")
#: (matrix, "row"|"col", index, entry index or None) -> (bound, reason); today's value in the reason
UNMATCHED = {
    ("A_long", "row", 0, None): (0.12, "u_c-dot row 10.5 %; " + _A_LONG_WHY),
    ("A_long", "row", 0, 2): (0.06, "u_c-dot row, q_c column 2.297 vs 2.484 (4.8 %)"),
    ("A_long", "row", 0, 3): (0.11, "u_c-dot row, theta_c column -2.52 vs -2.88 (9.2 %)"),
    ("A_long", "row", 1, None): (0.25, "w_c-dot row 21.8 %; " + _A_LONG_WHY),
    ("A_long", "row", 1, 0): (0.04, "w_c-dot row, u_c column -0.299 vs -0.231 (3.1 %)"),
    ("A_long", "row", 1, 2): (0.055, "w_c-dot row, q_c column 1.064 vs 1.159 (4.3 %)"),
    ("A_long", "row", 1, 3): (0.21, "w_c-dot row, theta_c column -0.46 vs -0.86 (18.5 %)"),
    ("A_long", "row", 1, 4): (0.055, "w_c-dot row, q_pc column 0.031 vs 0.122 (4.2 %)"),
    ("A_long", "row", 1, 5): (0.11, "w_c-dot row, theta_pc column 0.188 vs 0.387 (9.2 %)"),
    ("A_long", "row", 4, None): (0.045, "q_pc-dot row 3.5 %; " + _A_LONG_WHY),
    ("A_long", "row", 4, 3): (0.035, "q_pc-dot row, theta_c column 0.55 vs 1.05 (2.9 %)"),
    ("A_long", "row", 4, 5): (0.02, "q_pc-dot row, theta_pc column -16.12 vs -15.84 (1.6 %)"),
    ("B_long", "col", 0, None): (0.35, "thrust column 30.5 %: the thrust enters each row through "
                                 "E^-1 and the payload's thrust line, which the fit weighs at "
                                 "1e-3 of the brake column; " + _A_LONG_WHY),
    ("B_long", "col", 0, 0): (0.06, "thrust column, u_c-dot 1.19e-3 vs 1.30e-3 (4.3 %)"),
    ("B_long", "col", 0, 1): (0.21, "thrust column, w_c-dot 3.9e-4 vs 8.2e-4 (17.7 %)"),
    ("B_long", "col", 0, 2): (0.035, "thrust column, q_c-dot 1.37e-3 vs 1.42e-3 (2.4 %)"),
    ("B_long", "col", 0, 4): (0.29, "thrust column, q_pc-dot -0.00067 vs -0.00127 (24.4 %)"),
}


@pytest.fixture(scope="module")
def default():
    model = Model.load("default")
    tr = trim_glide(model)
    A, B = linearise(model, tr.X, tr.u)
    lon, lat = split(A, B)
    Tl, Tt = split_T(state_transform(model, tr.X))
    ours = {"A_long": lon.A, "B_long": lon.B, "T_long": Tl, "A_lat": lat.A, "B_lat": lat.B,
            "T_lat": Tt}
    return model, tr, lon, lat, ours


def test_glide_trim_matches_section_4_1(default):
    _, tr, _, _, _ = default
    print(f"glide trim: V {tr.airspeed_m_s:.3f} m/s (paper 9.54), alpha {tr.alpha_deg:.3f} deg "
          f"(15.1), theta_c {tr.theta_c_deg:.3f} deg (3.45), theta_pc {tr.theta_pc_deg:.3f} deg (-4.83)")
    assert abs(tr.airspeed_m_s - TRIM["airspeed_m_s"]) < 0.05
    assert abs(tr.alpha_deg - TRIM["alpha_deg"]) < 0.1
    assert abs(tr.theta_c_deg - TRIM["theta_c_deg"]) < 0.1
    assert abs(tr.theta_pc_deg - TRIM["theta_pc_deg"]) < 0.1


def _eigs(lm):
    return np.linalg.eigvals(lm.A)


def test_oscillatory_modes_table_1(default):
    _, _, lon, lat, _ = default
    named = {(m.block, m.name): m for m in modes(lon, lat)}
    for blk, name, lam, wn, zeta in OSCILLATORY:
        ev = _eigs(lon if blk == "longitudinal" else lat)
        ev = ev[ev.imag > 1e-9]
        mine = ev[np.argmin(np.abs(ev - lam))]
        wn_m = abs(mine)
        z_m = -mine.real / wn_m
        print(f"{blk:12s} {name:18s} {mine.real:+.4f} {mine.imag:+.4f}i  wn {wn_m:.4f} ({wn})  "
              f"zeta {z_m:.4f} ({zeta})")
        # relative bounds: Table 1 prints 3 significant figures (rounding <= 0.17 % of 0.0297);
        # today's worst: wn 0.13 %, zeta 0.4 % (relative yawing 0.0298 vs 0.0297)
        assert abs(wn_m - wn) <= WN_RTOL * wn, name
        assert abs(z_m - zeta) <= ZETA_RTOL * zeta, name
        # and ppg_sitl.analysis.linear.modes gives it the paper's name
        assert (blk, name) in named
        assert abs(named[(blk, name)].eigenvalue - mine) < 1e-9


def test_first_order_modes_table_1(default):
    _, _, lon, lat, _ = default
    for blk, lm in (("longitudinal", lon), ("lateral", lat)):
        ev = _eigs(lm)
        real = np.sort(ev[np.abs(ev.imag) < 1e-9].real)
        ref = np.sort(FIRST_ORDER[blk])
        print(f"{blk} first-order: {np.round(real, 4)} (paper {ref})")
        assert len(real) == len(ref)
        for mine, paper in zip(real, ref, strict=True):
            if paper == 0.0:
                assert abs(mine) < 1e-6      # heading: a pure integrator
            else:
                assert abs(mine - paper) < 0.1 * abs(paper)


def _lines_checked(M, P, name, axis):
    """Violations of the row (axis "row") or column ("col") checks of matrix ``name``."""
    out = []
    if axis == "col":
        M, P = M.T, P.T
    scale = max(float(np.max(np.abs(M))), 1.0)
    for i in range(P.shape[0]):
        n = float(np.linalg.norm(P[i]))
        if n == 0.0:  # a row of zeros (a kinematic row of B): ours is zero too
            if float(np.max(np.abs(M[i]))) > 1e-9 * scale:
                out.append(f"{name} {axis} {i}: paper 0, ours {M[i]}")
            continue
        bound, _ = UNMATCHED.get((name, axis, i, None), (ROW_BOUND[name], ""))
        rel = float(np.linalg.norm(M[i] - P[i])) / n
        if not rel <= bound:
            out.append(f"{name} {axis} {i}: difference {rel:.4f} of its norm > {bound}")
        for j in np.flatnonzero(np.abs(P[i]) > ENTRY_SHARE * n):
            bound, _ = UNMATCHED.get((name, axis, i, int(j)), (ENTRY_BOUND[name], ""))
            rel = abs(float(M[i, j] - P[i, j])) / n
            if not rel <= bound:
                out.append(f"{name} {axis} {i} entry {j}: {M[i, j]:.5g} vs {P[i, j]:.5g}, "
                           f"{rel:.4f} of the norm > {bound}")
    return out


def appendix_2_violations(ours: dict) -> list[str]:
    """Every row (and for B every column) of ours against Appendix 2; [] when all hold."""
    out = []
    for name, P in PAPER.items():
        M = np.asarray(ours[name], float)
        if M.shape != P.shape:
            out.append(f"{name}: shape {M.shape} != {P.shape}")
            continue
        out += _lines_checked(M, P, name, "row")
        if name.startswith("B_"):
            out += _lines_checked(M, P, name, "col")
    return out


def test_appendix_2_row_by_row(default):
    _, _, _, _, ours = default
    for name, P in PAPER.items():
        rows = [float(np.linalg.norm(ours[name][i] - P[i]) / np.linalg.norm(P[i]))
                for i in range(P.shape[0]) if np.linalg.norm(P[i]) > 0]
        print(f"{name}: row differences " + " ".join(f"{r:.4f}" for r in rows))
    bad = appendix_2_violations(ours)
    assert not bad, "\n".join(bad)
    # every named exception is still needed (else its bound hides a regression): today's value
    # is above the default bound
    for (name, axis, i, j), (bound, why) in UNMATCHED.items():
        M, P = (ours[name], PAPER[name]) if axis == "row" else (ours[name].T, PAPER[name].T)
        n = float(np.linalg.norm(P[i]))
        rel = (float(np.linalg.norm(M[i] - P[i])) if j is None else abs(float(M[i, j] - P[i, j]))) / n
        default_bound = (ROW_BOUND if j is None else ENTRY_BOUND)[name]
        assert default_bound < rel <= bound, (name, axis, i, j, rel, why)


@pytest.mark.parametrize("change", ["A_lat roll-moment row zeroed", "B_long thrust column zeroed",
                                    "A_lat yaw-moment row x1.05", "A_long theta_c column of q_c-dot x0.9",
                                    "B_lat sign", "T_long entry"])
def test_appendix_2_check_rejects_a_changed_model(default, change):
    _, _, _, _, ours = default
    bad = {k: np.array(v, float) for k, v in ours.items()}
    if change == "A_lat roll-moment row zeroed":
        bad["A_lat"][1, :] = 0.0
    elif change == "B_long thrust column zeroed":
        bad["B_long"][:, 0] = 0.0
    elif change == "A_lat yaw-moment row x1.05":
        bad["A_lat"][2, :] *= 1.05
    elif change == "A_long theta_c column of q_c-dot x0.9":
        bad["A_long"][2, 3] *= 0.9
    elif change == "B_lat sign":
        bad["B_lat"] *= -1.0
    elif change == "T_long entry":
        bad["T_long"][0, 2] *= 1.01
    assert appendix_2_violations(bad), change


def test_package_reference_copy_matches_paper():
    """The package's transcription of the paper (used by calibrate and `modes`) matches ours."""
    from ppg_sitl.analysis.paper import matrices, table1, trim_published

    m = matrices()
    for k, ref in PAPER.items():
        np.testing.assert_array_equal(m[k], ref, err_msg=k)
    t = trim_published()
    assert (t["airspeed_m_s"], t["angle_of_attack_deg"], t["canopy_pitch_deg"],
            t["relative_pitch_deg"]) == tuple(TRIM.values())
    pub = {(p["block"], p["name"]): p for p in table1()}
    for blk, name, lam, wn, zeta in OSCILLATORY:
        p = pub[(blk, name)]
        assert p["eigenvalue"] == lam and p["wn"] == wn and p["zeta"] == zeta
    for blk, vals in FIRST_ORDER.items():
        got = sorted(p["eigenvalue"].real for p in table1()
                     if p["block"] == blk and p["name"] == "first-order")
        assert got == sorted(vals)


def test_paper_internal_consistency():
    """The printed T and A_lat are consistent with the printed trim (kinematics of eq. 48-52)."""
    th_pc = np.radians(TRIM["theta_pc_deg"])
    th_c = np.radians(TRIM["theta_c_deg"])
    assert T_LONG[0, 0] == pytest.approx(np.cos(th_pc), abs=2e-5)
    assert A_LAT[3, 2] == pytest.approx(np.tan(th_c), abs=1e-4)
    assert A_LAT[6, 2] == pytest.approx(1 / np.cos(th_c), abs=1e-4)
    V = np.hypot(T_LONG[0, 5], T_LONG[1, 5])
    assert V == pytest.approx(TRIM["airspeed_m_s"], abs=0.01)


# --- calibration --------------------------------------------------------------------
def _mode_eigs(vehicle):
    model = Model(vehicle)
    tr = trim_glide(model)
    A, B = linearise(model, tr.X, tr.u)
    lon, lat = split(A, B)
    return np.concatenate([np.sort_complex(np.linalg.eigvals(lon.A)),
                           np.sort_complex(np.linalg.eigvals(lat.A))])


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        elif isinstance(v, float):
            out[key] = v
    return out


@pytest.mark.slow
def test_calibration_refit_reproduces_default():
    """`ppg-sitl calibrate` refines the bundled default; the re-fit must come back to it.

    (The fit from the geometry-based first guesses in default_initial.yaml is path-dependent:
    with the present Jacobian settings it ends in a worse local minimum, cost ~3.6 instead of
    ~0.42, with A_lat 17 % off; the bundled default is the better minimum, refined.)"""
    from ppg_sitl.analysis.calibrate import calibrate
    from ppg_sitl.config.schema import to_mapping
    from ppg_sitl.config.vehicle import load_vehicle

    bundled = load_vehicle("default")
    veh, report = calibrate(bundled, max_nfev=150)
    for st in report["stages"]:
        print(f"calibration stage eigen_tol={st['eigen_tol']}: cost {st['cost']:.4f}, "
              f"{st['nfev']} evaluations, {st['message']}")
    ours = _mode_eigs(veh)
    ref = _mode_eigs(bundled)
    rel = float(np.max(np.abs(ours - ref) / np.maximum(np.abs(ref), 1e-3)))
    a, b = _flat(to_mapping(veh)), _flat(to_mapping(bundled))
    worst = max(((abs(a[k] - b[k]) / max(abs(b[k]), 1e-3), k) for k in b), default=(0.0, ""))
    print(f"re-fit vs bundled default: max relative eigenvalue difference {rel:.1e}, "
          f"worst parameter {worst[1]} ({worst[0]:.1e})")
    assert all(st["nfev"] < 150 for st in report["stages"]), "calibration did not converge"
    assert report["stages"][-1]["cost"] < 0.5
    assert rel < 1e-3
    # weakly identified directions (canopy J_yy) may drift a few per cent with no effect on A, B
    assert worst[0] < 0.1, f"{worst[1]}: {a[worst[1]]} vs bundled {b[worst[1]]}"
