"""Vehicle overlays written by diagnose: ``base:`` merging, the extensions section, simulate flies them."""

from __future__ import annotations

import numpy as np
import pytest

from ppg_sitl.analysis.openloop import simulate
from ppg_sitl.config.schema import SchemaError
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.ident.overlay import write_overlay
from ppg_sitl.model.model import Model


def test_overlay_merges_onto_its_base(tmp_path):
    base = load_vehicle("default")
    p = write_overlay(tmp_path / "o.yaml", "default", base, "mass_error",
                      {"payload_mass_kg": 101.0, "payload_inertia_scale": 2.0}, {"payload_mass_kg": 0.3})
    text = p.read_text()
    assert text.startswith("# written by ppg-sitl diagnose") and "base: default" in text
    v = load_vehicle(p)
    assert v.mass.payload_kg == 101.0
    assert v.mass.payload_inertia.zz == pytest.approx(2.0 * base.mass.payload_inertia.zz)
    assert v.mass.canopy_kg == base.mass.canopy_kg and v.aerodynamics == base.aerodynamics
    assert not v.extensions.active()


def test_overlay_of_an_overlay_and_a_loop(tmp_path):
    base = load_vehicle("default")
    a = write_overlay(tmp_path / "a.yaml", "default", base, "line_twist", {"k": 0.2, "c": 2.0})
    b = tmp_path / "b.yaml"
    b.write_text(f"base: {a}\nextensions:\n  brake_tau_s: 0.3\n")
    v = load_vehicle(b)
    assert v.joints.k == 0.2 and v.extensions.brake_tau_s == 0.3
    c = tmp_path / "c.yaml"
    c.write_text(f"base: {c}\n")
    with pytest.raises(SchemaError, match="includes itself"):
        load_vehicle(c)
    d = tmp_path / "d.yaml"
    d.write_text("base: default\nextensions:\n  brake_tau_s: -1\n")
    with pytest.raises(SchemaError, match="extensions.brake_tau_s"):
        load_vehicle(d)


def test_simulate_flies_the_extensions(tmp_path):
    base = load_vehicle("default")
    p = write_overlay(tmp_path / "imu.yaml", "default", base, "imu_bias",
                      {"gyro_bias_x": 0.01, "gyro_bias_y": 0.0, "gyro_bias_z": -0.02,
                       "acc_bias_x": 0.3, "acc_bias_y": 0.0, "acc_bias_z": 0.0})
    names, nominal = simulate(Model.load("default"), 3.0, "none", output_rate_hz=10)
    _, biased = simulate(Model.load(p), 3.0, "none", output_rate_hz=10)
    col = {n: i for i, n in enumerate(names)}
    d = biased - nominal
    np.testing.assert_allclose(d[:, col["gyro_x_p"]], 0.01, atol=1e-9)
    np.testing.assert_allclose(d[:, col["gyro_z_p"]], -0.02, atol=1e-9)
    np.testing.assert_allclose(d[:, col["acc_x_p"]], 0.3, atol=1e-9)
    w = write_overlay(tmp_path / "w.yaml", "default", base, "wind",
                      {"wind_n_m_s": 0.0, "wind_e_m_s": 3.0, "wind_d_m_s": 0.0})
    _, windy = simulate(Model.load(w), 3.0, "none", output_rate_hz=10)
    drift = windy[-1, col["y_e"]] - nominal[-1, col["y_e"]]
    assert drift == pytest.approx(3.0 * 3.0, rel=1e-3)  # the air mass carries it east


def test_extensions_read_back_as_the_effects_that_wrote_them(tmp_path):
    """overlay_mapping and extension_values are inverses for every effect the extensions hold, and
    apply_extensions puts them into a replay variant as the effect's own apply does."""
    from ppg_sitl.ident import effects as fx
    from ppg_sitl.ident.overlay import EXTENSION_EFFECTS, apply_extensions, extension_values

    model = Model.load("default")
    rng = np.random.default_rng(5)
    for name in EXTENSION_EFFECTS:
        e = fx.get(name)
        values = e.random(model, rng)
        p = write_overlay(tmp_path / f"{name}.yaml", "default", model.vehicle, name, values)
        m = Model.load(p)
        back = extension_values(m.vehicle.extensions)
        assert list(back) == [name]
        assert back[name] == pytest.approx(values, rel=1e-12, abs=1e-15)
        if name == "turbulence":
            continue
        want = fx.nominal_variant(model)
        e.apply(want, fx.values_of(e, model, values))
        got = apply_extensions(m, fx.nominal_variant(model))
        for f in ("P", "xp", "wind", "gyro_bias", "acc_bias", "imu_rot"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f"{name}.{f}")
        assert (got.roll is None) == (want.roll is None)
        if want.roll is not None:
            np.testing.assert_array_equal(got.roll, want.roll)


def test_the_nominal_replay_of_an_overlay_holds_its_extensions_and_fits_add_to_them(tmp_path):
    """effects.nominal_variant replays a vehicle's extensions (extensions=False: the bare packed
    vehicle); an extension effect fitted against an overlay is a change on top of it, so the
    overlay written from it holds the sum."""
    from ppg_sitl.ident import effects as fx
    from ppg_sitl.ident.overlay import overlay_mapping

    base = Model.load("default")
    p = write_overlay(tmp_path / "lag.yaml", "default", base.vehicle, "actuator_lag",
                      {"brake_tau_s": 0.2, "motor_tau_s": 0.5})
    m = Model.load(p)
    v = fx.nominal_variant(m)
    assert v.xp[fx.XP_BRAKE_TAU] == pytest.approx(0.2) and v.xp[fx.XP_MOTOR_TAU] == pytest.approx(0.5)
    bare = fx.nominal_variant(m, extensions=False)
    np.testing.assert_array_equal(bare.xp, fx.nominal_variant(base).xp)
    keys = overlay_mapping(m.vehicle, "actuator_lag", {"brake_tau_s": 0.1, "motor_tau_s": 0.0})
    assert keys["extensions"] == pytest.approx({"brake_tau_s": 0.3, "motor_tau_s": 0.5})
