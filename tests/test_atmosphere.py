"""ISA against the U.S. Standard Atmosphere 1976 tables; wind field statistics."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from ppg_sitl.model.isa import isa, pressure_altitude
from ppg_sitl.sim.atmosphere import WindField, dryden_intensities, dryden_scale_lengths

# U.S. Standard Atmosphere 1976, geometric altitude: (h m, T K, p Pa, rho kg/m^3)
US1976 = [
    (0.0, 288.150, 101325.0, 1.2250),
    (1000.0, 281.651, 89876.0, 1.1117),
    (5000.0, 255.676, 54048.0, 0.73643),
    (11000.0, 216.774, 22700.0, 0.36480),
    (15000.0, 216.650, 12111.0, 0.19476),
    (20000.0, 216.650, 5529.3, 0.088910),
]


@pytest.mark.parametrize("h,t,p,rho", US1976)
def test_isa_matches_standard_table(h, t, p, rho):
    tt, pp, rr = isa(h)
    assert tt == pytest.approx(t, abs=0.002)
    assert pp == pytest.approx(p, rel=2e-4)
    assert rr == pytest.approx(rho, rel=2e-4)


def test_isa_gas_law_and_clamps():
    for h in np.linspace(-500, 20000, 57):
        t, p, rho = isa(float(h))
        assert p == pytest.approx(rho * 287.05287 * t, rel=1e-12)
    assert isa(-3000.0) == isa(-500.0)
    assert isa(35000.0) == isa(20000.0)
    # density falls monotonically with height
    rhos = [isa(float(h))[2] for h in np.linspace(-500, 20000, 200)]
    assert np.all(np.diff(rhos) < 0)


def test_hydrostatic_balance():
    # dp/dh = -rho g(h), g falling with the inverse square of the radius
    for h in (100.0, 3000.0, 10900.0, 11100.0, 18000.0):
        dh = 0.5
        dpdh = (isa(h + dh)[1] - isa(h - dh)[1]) / (2 * dh)
        g = 9.80665 * (6356766.0 / (6356766.0 + h)) ** 2
        assert dpdh == pytest.approx(-isa(h)[2] * g, rel=1e-5)


def test_pressure_altitude_inverts_isa():
    for h in np.linspace(-500, 20000, 83):
        assert pressure_altitude(isa(float(h))[1]) == pytest.approx(h, abs=1e-6)
    assert pressure_altitude(101325.0) == pytest.approx(0.0, abs=1e-9)


def test_isa_runs_without_jit():
    code = "from ppg_sitl.model.isa import isa, pressure_altitude; t,p,r = isa(1000.0); print(p, pressure_altitude(p))"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    p, h = map(float, out.stdout.split())
    assert p == pytest.approx(89876.0, rel=2e-4)
    assert h == pytest.approx(1000.0, abs=1e-6)


# ---------------------------------------------------------------- wind


@pytest.mark.parametrize(
    "from_deg,expected",
    [(0.0, [-5, 0, 0]), (90.0, [0, -5, 0]), (180.0, [5, 0, 0]), (270.0, [0, 5, 0])],
)
def test_steady_direction_convention(from_deg, expected):
    w = WindField(speed_m_s=5.0, from_deg=from_deg)
    v, r = w.sample(0.0, 0.01, 100.0, 10.0)
    np.testing.assert_allclose(v, expected, atol=1e-12)
    np.testing.assert_array_equal(r, np.zeros(3))


def test_zero_sigma_gives_exactly_steady_wind_and_attributes_apply_at_once():
    w = WindField(speed_m_s=7.0, from_deg=45.0, turbulence_sigma_m_s=0.0, seed=3)
    steady = np.array([-7 * math.cos(math.pi / 4), -7 * math.sin(math.pi / 4), 0.0])
    for k in range(500):
        v, r = w.sample(k * 0.01, 0.01, 50.0, 12.0)
        assert np.array_equal(v, steady)
        assert np.array_equal(r, np.zeros(3))
    w.speed_m_s = 3.0
    w.from_deg = 180.0
    w.vertical_m_s = 2.0  # updraft
    v, _ = w.sample(5.0, 0.01, 50.0, 12.0)
    np.testing.assert_allclose(v, [3.0, 0.0, -2.0], atol=1e-12)


def test_scale_lengths_and_intensities_follow_mil_f_8785c():
    h_ft = 500.0
    lu, lv, lw = dryden_scale_lengths(h_ft * 0.3048)
    assert lw == pytest.approx(500 * 0.3048)
    assert lu == pytest.approx(lv)
    assert lu / 0.3048 == pytest.approx(500.0 / (0.177 + 0.000823 * 500.0) ** 1.2, rel=1e-12)
    su, sv, sw = dryden_intensities(h_ft * 0.3048, 1.0)
    assert sw == 1.0 and su == sv
    assert su == pytest.approx(1.0 / (0.588500) ** 0.4, rel=1e-6)
    # continuous at 1000 ft and constant at 1750 ft above 2000 ft
    assert dryden_scale_lengths(999.9 * 0.3048)[0] == pytest.approx(1000 * 0.3048, rel=1e-3)
    assert dryden_scale_lengths(1000.1 * 0.3048)[0] == pytest.approx(1000 * 0.3048, rel=1e-3)
    assert dryden_scale_lengths(3000.0) == pytest.approx((1750 * 0.3048,) * 3)


def _acf(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_dryden_variance_and_correlation_match_theory():
    alt, V, dt, n = 10.0, 20.0, 0.05, 120_000
    w = WindField(speed_m_s=0.0, from_deg=0.0, turbulence_sigma_m_s=1.5, seed=11)
    out = np.empty((n, 3))
    for k in range(n):
        out[k] = w.sample(k * dt, dt, alt, V)[0]
    su, sv, sw = dryden_intensities(alt, 1.5)
    lu, lv, lw = dryden_scale_lengths(alt)
    # wind from the north: u is along -N (toward the south), v is -E, w is down
    u, v, wd = -out[:, 0], -out[:, 1], out[:, 2]
    assert np.std(u) == pytest.approx(su, rel=0.15)
    assert np.std(v) == pytest.approx(sv, rel=0.10)
    assert np.std(wd) == pytest.approx(sw, rel=0.05)
    # u: R(xi)/sigma^2 = exp(-xi) at xi = V tau / L
    lag_u = round(lu / V / dt)
    assert _acf(u, lag_u) == pytest.approx(math.exp(-V * lag_u * dt / lu), abs=0.08)
    # v, w: (1 - xi/2) exp(-xi)
    for x, L in ((v, lv), (wd, lw)):
        for xi in (0.5, 1.0, 2.0):
            lag = max(1, round(xi * L / V / dt))
            xr = V * lag * dt / L
            assert _acf(x, lag) == pytest.approx((1 - xr / 2) * math.exp(-xr), abs=0.06)
    # components are uncorrelated
    assert abs(np.corrcoef(u, wd)[0, 1]) < 0.05


def test_turbulence_deterministic_for_seed():
    a = WindField(turbulence_sigma_m_s=1.0, seed=5)
    b = WindField(turbulence_sigma_m_s=1.0, seed=5)
    c = WindField(turbulence_sigma_m_s=1.0, seed=6)
    ra = [a.sample(k * 0.01, 0.01, 30.0, 10.0)[0] for k in range(200)]
    rb = [b.sample(k * 0.01, 0.01, 30.0, 10.0)[0] for k in range(200)]
    rc = [c.sample(k * 0.01, 0.01, 30.0, 10.0)[0] for k in range(200)]
    np.testing.assert_array_equal(ra, rb)
    assert not np.allclose(ra, rc)


def test_turbulence_rate_integrates_to_wind_change():
    w = WindField(speed_m_s=3.0, turbulence_sigma_m_s=1.0, seed=2)
    dt = 0.0025
    v0, _ = w.sample(0.0, dt, 50.0, 10.0)
    acc = v0.copy()
    for k in range(1, 400):
        v, r = w.sample(k * dt, dt, 50.0, 10.0)
        acc += r * dt
    np.testing.assert_allclose(acc, v, atol=1e-9)
    # a change of sigma is a step, not a rate spike: the rate scales with the new sigma
    twin = WindField(speed_m_s=3.0, turbulence_sigma_m_s=1.0, seed=2)
    for k in range(400):
        twin.sample(k * dt, dt, 50.0, 10.0)
    w.turbulence_sigma_m_s = 3.0
    _, r = w.sample(400 * dt, dt, 50.0, 10.0)
    _, r1 = twin.sample(400 * dt, dt, 50.0, 10.0)
    np.testing.assert_allclose(r, 3.0 * r1, rtol=1e-9)


def test_smoothed_turbulence_rate_is_bounded_and_consistent():
    dt = 0.0025
    w = WindField(turbulence_sigma_m_s=1.0, seed=4, smoothing_length_m=2.0)
    vs, rs = [], []
    for k in range(4000):
        v, r = w.sample(k * dt, dt, 50.0, 10.0)
        vs.append(v)
        rs.append(r)
    vs, rs = np.array(vs), np.array(rs)
    # rate is the derivative of the wind: trapezoid integral matches the change
    np.testing.assert_allclose(vs[-1] - vs[0], np.trapezoid(rs, dx=dt, axis=0), atol=0.05)
    # and far smaller than the raw step-average (sigma sqrt(6 V / (L dt)) ~ 22 m/s^2)
    assert np.std(rs[:, 2]) < 6.0


def test_gust_shape_and_peak():
    w = WindField(speed_m_s=0.0)
    amp = np.array([0.0, 4.0, -2.0])
    w.add_gust(2.0, 1.0, amp)
    ts = np.arange(0.0, 4.0, 0.001)
    vs = np.array([w.sample(t, 0.001, 100.0, 10.0)[0] for t in ts])
    rs = None
    i_peak = int(np.argmax(vs[:, 1]))
    assert ts[i_peak] == pytest.approx(2.5, abs=1e-3)
    np.testing.assert_allclose(vs[i_peak], amp, atol=1e-5)
    assert np.all(vs[ts <= 2.0] == 0.0) and np.all(vs[ts >= 3.0] == 0.0)
    # quarter way up: (1 - cos(pi/2)) / 2 = 0.5
    np.testing.assert_allclose(vs[np.searchsorted(ts, 2.25)], 0.5 * amp, atol=1e-4)
    # analytic rate vs numerical derivative
    w2 = WindField()
    w2.add_gust(0.0, 2.0, [3.0, 0, 0])
    _, rs = w2.sample(0.5, 0.0, 100.0, 10.0)
    assert rs[0] == pytest.approx(3.0 * 0.5 * math.pi * math.sin(math.pi * 0.5), rel=1e-12)


def test_ramp_gust_holds():
    w = WindField()
    w.add_gust(1.0, 2.0, [0, 0, -3.0], ramp=True)
    assert w.sample(2.0, 0.0, 10, 10)[0][2] == pytest.approx(-1.5)
    assert w.sample(10.0, 0.0, 10, 10)[0][2] == pytest.approx(-3.0)
    with pytest.raises(ValueError):
        w.add_gust(0.0, 0.0, [1, 0, 0])
