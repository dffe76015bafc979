"""NED <-> geodetic against known WGS-84 distances."""

import math

import numpy as np
import pytest

from ppg_sitl.sim.geo import (
    bearing_distance,
    geodetic_to_ned,
    ned_to_geodetic,
    offset,
    radii_of_curvature,
)


def test_one_km_north_is_about_0_00899_deg():
    lat, lon, alt = ned_to_geodetic(45.0, 7.0, 300.0, [1000.0, 0.0, 0.0])
    assert lat - 45.0 == pytest.approx(0.00899, abs=1e-5)
    assert lon == 7.0 and alt == 300.0


def test_degree_lengths_at_45_deg_match_wgs84_tables():
    # length of a degree (WGS-84 series, e.g. NGA): latitude
    # 111132.954 - 559.822 cos 2phi + 1.175 cos 4phi = 111131.78 m at 45 deg;
    # longitude 111412.84 cos phi - 93.5 cos 3phi + 0.118 cos 5phi = 78846.8 m
    rn, re = radii_of_curvature(45.0)
    assert math.radians(1.0) * rn == pytest.approx(111131.78, abs=0.05)
    assert math.radians(1.0) * re * math.cos(math.radians(45.0)) == pytest.approx(78846.8, abs=0.3)
    # at the equator: a and a (1 - e^2)
    rn0, re0 = radii_of_curvature(0.0)
    assert re0 == pytest.approx(6378137.0)
    assert rn0 == pytest.approx(6335439.327, abs=1e-2)


def test_round_trip_and_down_is_minus_altitude():
    rng = np.random.default_rng(1)
    for _ in range(50):
        lat0, lon0, alt0 = rng.uniform(-70, 70), rng.uniform(-180, 180), rng.uniform(-100, 3000)
        ned = rng.uniform(-30000, 30000, 3)
        lat, lon, alt = ned_to_geodetic(lat0, lon0, alt0, ned)
        np.testing.assert_allclose(geodetic_to_ned(lat0, lon0, alt0, lat, lon, alt), ned, atol=1e-6)
    assert ned_to_geodetic(10, 20, 100.0, [0, 0, -50.0])[2] == 150.0


def test_dateline_wrap():
    lat, lon, _ = ned_to_geodetic(0.0, 179.999, 0.0, [0.0, 1000.0, 0.0])
    assert -180.0 <= lon < -179.99
    np.testing.assert_allclose(geodetic_to_ned(0.0, 179.999, 0.0, lat, lon, 0.0), [0, 1000, 0], atol=1e-6)


def test_bearing_distance_and_offset():
    lat, lon = offset(47.0, 8.0, 135.0, 2000.0)
    b, d = bearing_distance(47.0, 8.0, lat, lon)
    assert b == pytest.approx(135.0, abs=1e-9)
    assert d == pytest.approx(2000.0, abs=1e-6)
    b, d = bearing_distance(47.0, 8.0, 47.0, 7.99)
    assert b == pytest.approx(270.0)
    # against the haversine on a sphere of the local mean radius (agree to < 0.1 % at 5 km)
    lat2, lon2 = offset(47.0, 8.0, 30.0, 5000.0)
    rn, re = radii_of_curvature(47.0)
    r = math.sqrt(rn * re)
    p1, p2 = math.radians(47.0), math.radians(lat2)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(math.radians(lon2 - 8.0) / 2) ** 2
    assert 2 * r * math.asin(math.sqrt(h)) == pytest.approx(5000.0, rel=1e-3)
