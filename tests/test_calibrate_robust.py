"""The shared fitting core (analysis.fitcore) and calibrate's robustness to its start."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from ppg_sitl.analysis.fitcore import fit_robust, identifiability

OPTS = dict(method="trf", xtol=1e-12, ftol=1e-12)


def _data(x):
    # two minima: x = 1 (cost 0) and near x = -1 (cost ~0.18)
    return np.array([x[0] ** 2 - 1.0, 0.3 * (x[0] - 1.0)])


def _with_prior(w, prior=0.8):
    return lambda x: np.concatenate([_data(x), [w * (x[0] - prior)]])


def test_a_single_fit_from_a_bad_start_ends_in_the_worse_minimum():
    sol = least_squares(_with_prior(0.0), [-1.5], **OPTS)
    assert sol.x[0] < 0 and sol.cost > 0.1


def test_continuation_from_the_priors_reaches_the_better_minimum_from_any_start():
    stages = [_with_prior(10.0), _with_prior(1.0), _with_prior(0.0)]
    for start in (-1.5, -0.9, 3.0):
        fit = fit_robust(stages, [np.array([start])], keep=1, **OPTS)
        assert abs(fit.x[0] - 1.0) < 1e-6 and fit.cost < 1e-12
        assert len(fit.stages) == 3


def test_several_starts_keep_the_lowest_final_cost():
    fit = fit_robust([_with_prior(0.0)], [np.array([-1.5]), np.array([2.0])], keep=2, **OPTS)
    assert fit.start == 1 and abs(fit.x[0] - 1.0) < 1e-6
    assert fit.screened[0] > 0.1 and fit.screened[1] < 1e-12


def test_identifiability_finds_flat_directions_and_correlations():
    rng = np.random.default_rng(0)
    a = rng.normal(size=50)
    b = rng.normal(size=50)
    J = np.column_stack([a, b, b])            # the last two parameters enter only as their sum
    r = 0.01 * rng.normal(size=50)
    idf = identifiability(J, r, ["p", "q", "s"], prior_weight=np.array([1e-3, 1e-3, 1e-3]))
    assert len(idf.flat) == 1
    d = idf.flat[0][1]
    assert set(d) == {"q", "s"} and abs(abs(d["q"]) - np.sqrt(0.5)) < 1e-6
    assert d["q"] * d["s"] < 0                # q - s is unseen
    assert idf.strong_correlations[0][:2] == ("q", "s")
    assert set(idf.weak) == set()             # each alone is seen; only the difference is flat
    # a well-posed part: sigma of p is the least-squares one
    s2 = float(r @ r) / (50 - 3)
    idf2 = identifiability(J[:, :2], r, ["p", "q"])
    cov = s2 * np.linalg.inv(J[:, :2].T @ J[:, :2])
    np.testing.assert_allclose(idf2.sigma, np.sqrt(np.diag(cov)) * np.sqrt((50 - 3) / (50 - 2)),
                               rtol=1e-12)
    assert idf2.flat == []


@pytest.mark.slow
def test_calibrate_from_the_geometry_based_first_guesses_reaches_the_bundled_quality():
    """The single fit from default_initial.yaml ended at cost 3.6 with A_lat 17 % off; the
    bundled default has cost 0.42 and A_lat 0.13 %.  The robust core must reach the latter."""
    from ppg_sitl.analysis.calibrate import Calibration, calibrate, fit_quality
    from ppg_sitl.config.vehicle import VEHICLE_DIR, load_vehicle

    initial = load_vehicle(VEHICLE_DIR / "calibration" / "default_initial.yaml")
    veh, report = calibrate(initial)
    q = report["fit"]
    bundled = load_vehicle("default")
    cb = Calibration(bundled)
    ref = fit_quality(cb, cb.theta0())
    print(report["stages"], q, ref)
    assert report["stages"][-1]["cost"] < 1.05 * ref["cost"] + 0.01
    assert q["A_lat"] < 3.0 * ref["A_lat"] + 0.002
    assert q["A_long"] < 1.2 * ref["A_long"] + 0.005
    # both starts land in the same place after the strong-prior stage
    s = report["screened"]
    assert abs(s["vehicle file"] - s["priors"]) <= 1e-3 * s["priors"]
    rep = report["identifiability"]
    assert set(rep["parameters"]) == {f.name for f in Calibration(initial).free}
    assert all(d["sigma"] >= 0 for d in rep["parameters"].values())
    # the canopy pitch inertia is one of the directions the published figures cannot fix
    flat_names = {n for fd in rep["flat_directions"] for n in fd["direction"]}
    weak = {n for n, d in rep["parameters"].items() if d["held_by_prior"]}
    assert "mass.canopy_inertia.yy" in flat_names | weak
