"""Vehicle YAML validation: every malformed file gives a SchemaError naming the file and the key."""

from __future__ import annotations

import copy
import math

import pytest
import yaml

from ppg_sitl.config.schema import SchemaError, to_mapping
from ppg_sitl.config.vehicle import (
    VEHICLE_DIR,
    list_vehicles,
    load_vehicle,
    resolve_vehicle_path,
    vehicle_from_mapping,
)


@pytest.fixture(scope="module")
def base():
    return to_mapping(load_vehicle("default"))


def _write(tmp_path, data, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _error(path) -> str:
    with pytest.raises(SchemaError) as exc:
        load_vehicle(path)
    msg = str(exc.value)
    assert "\n" not in msg.strip(), msg
    return msg


def test_bundled_vehicles_load_and_roundtrip(tmp_path):
    assert "default" in list_vehicles()
    v = load_vehicle("default")
    assert v.mass.canopy_kg == 6.4 and v.mass.payload_kg == 93.0       # the paper's masses
    assert v.geometry.span_m == 9.95 and v.geometry.chord_m == 3.05
    again = vehicle_from_mapping(to_mapping(v), "roundtrip")
    assert again == v
    p = _write(tmp_path, to_mapping(v), "copy.yaml")
    assert load_vehicle(p) == v
    initial = load_vehicle(VEHICLE_DIR / "calibration" / "default_initial.yaml")
    assert initial.geometry == v.geometry


def test_unknown_key(tmp_path, base):
    d = copy.deepcopy(base)
    d["mass"]["canopy_kgs"] = 6.4
    msg = _error(_write(tmp_path, d))
    assert msg.startswith("bad.yaml: mass.canopy_kgs"), msg
    assert "unknown key" in msg
    d = copy.deepcopy(base)
    d["mass"]["canopy_inertia"]["xy"] = 1.0
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: mass.canopy_inertia.xy")
    d = copy.deepcopy(base)
    d["engine"] = {}
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: engine")


def test_missing_value(tmp_path, base):
    d = copy.deepcopy(base)
    del d["mass"]["canopy_kg"]
    msg = _error(_write(tmp_path, d))
    assert msg.startswith("bad.yaml: mass.canopy_kg"), msg
    assert "missing" in msg
    d = copy.deepcopy(base)
    del d["geometry"]
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: geometry")
    d = copy.deepcopy(base)
    d["aerodynamics"]["C_L0"] = None
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: aerodynamics.C_L0")


def test_negative_mass(tmp_path, base):
    d = copy.deepcopy(base)
    d["mass"]["canopy_kg"] = -6.4
    msg = _error(_write(tmp_path, d))
    assert msg.startswith("bad.yaml: mass.canopy_kg"), msg
    assert "-6.4" in msg
    d = copy.deepcopy(base)
    d["mass"]["payload_inertia"]["yy"] = 0.0
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: mass.payload_inertia.yy")


def test_wrong_type(tmp_path, base):
    d = copy.deepcopy(base)
    d["mass"]["canopy_kg"] = "six"
    msg = _error(_write(tmp_path, d))
    assert msg.startswith("bad.yaml: mass.canopy_kg"), msg
    assert "number" in msg
    d = copy.deepcopy(base)
    d["joints"]["k"] = True          # a bool is not a number
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: joints.k")
    d = copy.deepcopy(base)
    d["mass"] = [1, 2]
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: mass")
    d = copy.deepcopy(base)
    d["apparent_mass"]["scale_rotation"] = [1.0, 1.0]
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: apparent_mass.scale_rotation")
    d = copy.deepcopy(base)
    d["sensors"]["gps_satellites"] = 7.5
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: sensors.gps_satellites")


def test_nan_and_inf(tmp_path, base):
    for bad in (math.nan, math.inf, -math.inf):
        d = copy.deepcopy(base)
        d["geometry"]["l_c_m"] = bad
        msg = _error(_write(tmp_path, d))
        assert msg.startswith("bad.yaml: geometry.l_c_m"), msg
    # written by hand as YAML's .nan
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(base, sort_keys=False).replace("canopy_kg: 6.4", "canopy_kg: .nan"))
    assert _error(p).startswith("bad.yaml: mass.canopy_kg")


def test_out_of_bounds_and_semantic(tmp_path, base):
    d = copy.deepcopy(base)
    d["simulation"]["physics_rate_hz"] = 10.0
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: simulation.physics_rate_hz")
    d = copy.deepcopy(base)
    d["mass"]["canopy_inertia"]["xz"] = 1000.0      # not positive definite
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: mass.canopy_inertia.xz")
    d = copy.deepcopy(base)
    d["apparent_mass"]["model"] = "potential-flow"
    assert _error(_write(tmp_path, d)).startswith("bad.yaml: apparent_mass.model")


def test_bad_yaml_syntax(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nmass: {canopy_kg: 6.4\n  payload_kg: [\n")
    msg = str(pytest.raises(SchemaError, load_vehicle, p).value)
    assert msg.startswith("bad.yaml:"), msg
    assert "YAML" in msg
    p.write_text("- just\n- a list\n")
    assert _error(p).startswith("bad.yaml")


def test_missing_file_and_unknown_name(tmp_path):
    msg = _error(tmp_path / "nope.yaml")
    assert "nope.yaml" in msg and "not found" in msg
    msg = _error("no_such_vehicle")
    assert "no_such_vehicle" in msg and "default" in msg
    with pytest.raises(SchemaError):
        resolve_vehicle_path(tmp_path)       # a directory is not a vehicle file


def test_mapping_source_name(base):
    d = copy.deepcopy(base)
    d["mass"]["canopy_kg"] = -1.0
    with pytest.raises(SchemaError, match=r"^edited: mass\.canopy_kg"):
        vehicle_from_mapping(d, source="edited")
