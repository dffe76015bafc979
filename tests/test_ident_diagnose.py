"""diagnose on synthetic logs: every effect hidden and found, null -> none, look-alikes -> ambiguous,
channels that cannot see an effect, and the fitted overlay flown in ``ppg-sitl simulate``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ppg_sitl.cli import main
from ppg_sitl.ident import effects as fx
from ppg_sitl.ident.diagnose import diagnose
from ppg_sitl.ident.logs import IMU, read_csv, write_csv
from ppg_sitl.ident.synth import synthesize
from ppg_sitl.model.model import Model

DURATION = 40.0  # one cycle of the rich excitation
Z_MAX = 3.5      # recovered parameters within this many stated sigma of the truth


def synth_log(capsys, log, hide: str, seed: int) -> str:
    """``ppg-sitl synth --hide HIDE`` of DURATION s into ``log``; its standard output."""
    assert main(["synth", "--hide", hide, "--duration", str(DURATION), "--seed", str(seed),
                 "--out", str(log)]) == 0
    return capsys.readouterr().out


def diagnose_json(capsys, log, *args: str) -> dict:
    """``ppg-sitl diagnose LOG --json --no-progress ARGS``: its JSON."""
    assert main(["diagnose", str(log), "--json", "--no-progress", *args]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def model():
    return Model.load()


def test_null_data_gives_none(model):
    s = synthesize(model, "none", duration_s=DURATION, seed=3)
    d = diagnose(model, s.log)
    assert d.cause == "none" and d.causes == []
    assert d.parameters == {} and d.gain == {}
    assert not any(c.strong for c in d.candidates)


HIDDEN = [n for n in fx.LIBRARY if n != "turbulence"]


@pytest.mark.parametrize("name", HIDDEN)
def test_hidden_effect_is_found_with_its_parameters(model, name):
    seed = 20 + HIDDEN.index(name)
    truth = fx.get(name).random(model, np.random.default_rng(seed))
    s = synthesize(model, name, truth, duration_s=DURATION, seed=seed)
    d = diagnose(model, s.log)
    assert d.cause == name, [(c.name, c.score, c.strong) for c in d.candidates]
    assert d.causes == [name], d.stage2  # no spurious second cause on top of it
    for p, v in s.truth.items():
        est = d.parameters[p]
        assert est["sigma"] > 0
        assert abs(est["value"] - v) <= Z_MAX * est["sigma"] + 1e-9 * max(abs(v), 1.0), (p, est, v)
    # the gain is real: the held-out residual shrinks in the effect's signature channels (those the
    # effect does not move stay at their noise level, within its sampling scatter)
    g = [d.gain[c] for c in fx.get(name).signature if c in d.gain]
    assert g and all(x["rms_after"] <= 1.02 * x["rms_before"] for x in g)
    assert any(x["rms_after"] < 0.7 * x["rms_before"] for x in g)


def test_turbulence_is_found_statistically(model):
    s = synthesize(model, "turbulence", {"sigma_m_s": 1.0, "length_m": 40.0}, duration_s=DURATION, seed=1)
    d = diagnose(model, s.log)
    assert d.cause == "turbulence"
    est = d.parameters["sigma_m_s"]
    assert abs(est["value"] - 1.0) <= Z_MAX * est["sigma"]
    assert abs(d.parameters["length_m"]["value"] - 40.0) <= Z_MAX * d.parameters["length_m"]["sigma"]


def test_indistinguishable_effects_are_ambiguous(model):
    # steady glide: a tilted IMU reads gravity like a constant accelerometer bias
    s = synthesize(model, "imu_misalignment", {"pitch_deg": 3.0}, manoeuvre="none", duration_s=20.0, seed=5)
    d = diagnose(model, s.log)
    assert d.cause == "ambiguous"
    assert "imu_bias" in d.separating and "imu_misalignment" in d.separating


def test_wind_is_invisible_to_the_imu_alone(model, tmp_path):
    s = synthesize(model, "wind", {"wind_n_m_s": -4.0}, duration_s=DURATION, seed=6)
    p = tmp_path / "imu_only.csv"
    write_csv(p, s.log.t, s.log.inputs, {c: s.log.channels[c] for c in IMU})
    d = diagnose(model, read_csv(p))
    assert d.cause != "wind"
    assert any("wind: not identifiable from the channels present" in n and "airspeed" in n for n in d.notes)


def test_cli_synth_diagnose_json_and_overlay_flies(tmp_path, capsys):
    log = tmp_path / "m.csv"
    synth_log(capsys, log, "mass_error:payload_mass_kg=104,payload_inertia_scale=1.4", 9)
    rep = tmp_path / "rep"
    out = diagnose_json(capsys, log, "--report", str(rep))
    assert out["cause"] == "mass_error"
    assert {"name", "score"} <= set(out["candidates"][0])
    assert abs(out["parameters"]["payload_mass_kg"]["value"] - 104.0) < 0.5
    assert out["gain"]["gyro_z"]["rms_after"] < out["gain"]["gyro_z"]["rms_before"]
    assert (rep / "report.md").is_file() and (rep / "responses.png").is_file() and (rep / "spectra.png").is_file()
    overlay = out["overlay"]
    # the overlay flies in simulate and reduces the residual it claims to (held-out part)
    m = read_csv(log)
    inp = tmp_path / "inputs.csv"
    np.savetxt(inp, np.column_stack([m.t, m.inputs]), delimiter=",", header="t,thrust_N,delta_left,delta_right",
               comments="")
    rms = {}
    for tag, veh in (("nominal", "default"), ("overlay", overlay)):
        o = tmp_path / f"{tag}.csv"
        assert main(["simulate", "--vehicle", veh, "--input", str(inp), "--duration", str(DURATION),
                     "--rate", "100", "--out", str(o)]) == 0
        sim = np.genfromtxt(o, delimiter=",", names=True)
        held = sim["t"] >= 0.6 * DURATION
        meas = np.interp(sim["t"][held], m.t, m.channels["gyro_z"])
        rms[tag] = float(np.sqrt(np.mean((meas - sim["gyro_z_p"][held]) ** 2)))
    assert rms["overlay"] < 0.5 * rms["nominal"], rms
    claimed = out["gain"]["gyro_z"]
    assert rms["nominal"] == pytest.approx(claimed["rms_before"], rel=0.2)


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["synth", "--hide", "nosuch", "--out", str(tmp_path / "x.csv")]) == 2
    assert "unknown effect 'nosuch'" in capsys.readouterr().err
    assert main(["synth", "--hide", "wind:speed=3", "--out", str(tmp_path / "x.csv")]) == 2
    assert "wind has no parameter 'speed'" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,gyro_x\n0,0\n")
    assert main(["diagnose", str(bad)]) == 2
    assert "missing column(s)" in capsys.readouterr().err


def test_log_from_simulate_with_a_changed_vehicle_and_added_noise(model, tmp_path, capsys):
    veh = tmp_path / "twisted.yaml"
    veh.write_text("base: default\njoints:\n  k: 0.07\n  c: 3.0\n")
    sim = tmp_path / "sim.csv"
    assert main(["simulate", "--vehicle", str(veh), "--maneuver", "differential-wave", "--duration", "40",
                 "--rate", "100", "--out", str(sim)]) == 0
    capsys.readouterr()
    # post-processed sensor errors: white noise on the IMU columns
    lines = sim.read_text().splitlines()
    names = lines[0].split(",")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    rng = np.random.default_rng(4)
    for c, s in (("gyro_x_p", 0.002), ("gyro_y_p", 0.002), ("gyro_z_p", 0.002), ("acc_x_p", 0.05),
                 ("acc_y_p", 0.05), ("acc_z_p", 0.05)):
        data[:, names.index(c)] += s * rng.standard_normal(len(data))
    noisy = tmp_path / "noisy.csv"
    noisy.write_text(lines[0] + "\n" + "\n".join(",".join(f"{v:.9g}" for v in row) for row in data) + "\n")
    log = read_csv(noisy)
    assert any("simulate CSV" in n for n in log.notes)
    d = diagnose(model, log)
    assert d.cause == "line_twist", [(c.name, c.score) for c in d.candidates]
    for p, v in (("k", 0.07), ("c", 3.0)):
        assert abs(d.parameters[p]["value"] - v) <= Z_MAX * d.parameters[p]["sigma"], (p, d.parameters[p])


def test_a_gap_splits_the_log_and_both_segments_are_used(model, tmp_path):
    s = synthesize(model, "wind", {"wind_n_m_s": -2.0, "wind_e_m_s": 3.0}, duration_s=60.0, seed=4)
    L = s.log
    keep = (L.t < 29.0) | (L.t > 31.0)
    p = tmp_path / "gap.csv"
    write_csv(p, L.t[keep], L.inputs[keep], {c: v[keep] for c, v in L.channels.items()})
    log = read_csv(p)
    assert len(log.segments) == 2
    d = diagnose(model, log)
    assert d.cause == "wind"
    # the second segment starts mid-flight: its initial state is fitted (nominal model, IMU and
    # attitude), which leaves a bias of a few sigma; 10 % here
    assert d.parameters["wind_n_m_s"]["value"] == pytest.approx(-2.0, abs=0.2)
    assert d.parameters["wind_e_m_s"]["value"] == pytest.approx(3.0, abs=0.3)


def test_hide_parses_several_effects():
    assert fx.parse_hides("wind:wind_n_m_s=-3,wind_e_m_s=2,relative_roll:k_roll=1500,c_roll=20") == [
        ("wind", {"wind_n_m_s": -3.0, "wind_e_m_s": 2.0}), ("relative_roll", {"k_roll": 1500.0, "c_roll": 20.0})]
    assert fx.parse_hides("wind,imu_bias") == [("wind", {}), ("imu_bias", {})]
    assert fx.parse_hides("none") == [("none", {})]
    with pytest.raises(ValueError, match="more than once"):
        fx.parse_hides("wind,wind")
    with pytest.raises(ValueError, match="combines with no effect"):
        fx.parse_hides("none,wind")


def test_two_hidden_effects_are_both_found_and_flown(tmp_path, capsys):
    # the paper's case in small: a wind and a canopy-payload relative roll at once
    truth = {"wind_n_m_s": -3.0, "wind_e_m_s": 2.0, "k_roll": 1500.0, "c_roll": 20.0}
    log = tmp_path / "two.csv"
    assert "hidden: wind+relative_roll" in synth_log(
        capsys, log, "wind:wind_n_m_s=-3,wind_e_m_s=2,relative_roll:k_roll=1500,c_roll=20", 5)
    ov = tmp_path / "ov.yaml"
    out = diagnose_json(capsys, log, "--overlay", str(ov))
    assert out["cause"] == "wind" and out["causes"] == ["wind", "relative_roll"], out["causes"]
    for p, v in truth.items():
        est = out["parameters"][p]
        assert abs(est["value"] - v) <= Z_MAX * est["sigma"] + 1e-9 * abs(v), (p, est, v)
    # the stage that found nothing more is reported, and the overlay carries both effects
    assert out["combined_candidates"] and not any(c["strong"] for c in out["combined_candidates"][-1])
    import yaml

    ext = yaml.safe_load(ov.read_text())["extensions"]
    assert ext["wind_n_m_s"] == pytest.approx(-3.0, abs=0.1) and ext["k_roll"] == pytest.approx(1500.0, rel=0.05)


def test_diagnosis_against_the_fitted_overlay_finds_nothing_more(tmp_path, capsys):
    """diagnose --vehicle OVERLAY replays the overlay's extensions: the log its fitted effect
    came from is ``none`` against it (and the effect against the base it was fitted on)."""
    log, ov = tmp_path / "lag.csv", tmp_path / "lag.yaml"
    synth_log(capsys, log, "actuator_lag:brake_tau_s=0.3,motor_tau_s=0.6", 2)
    out = diagnose_json(capsys, log, "--overlay", str(ov))
    assert out["cause"] == "actuator_lag" and out["overlay"] == str(ov)
    again = tmp_path / "again.yaml"
    out = diagnose_json(capsys, log, "--vehicle", str(ov), "--overlay", str(again))
    assert out["cause"] == "none" and out["causes"] == [] and not again.exists(), out["candidates"][:2]
    # against an overlay whose lags are longer than the log's, the fit shortens them (a change
    # below zero), and the overlay it writes holds the log's own lags
    import yaml

    data = yaml.safe_load(ov.read_text())
    data["extensions"].update(brake_tau_s=0.5, motor_tau_s=1.0)
    longer, short = tmp_path / "longer.yaml", tmp_path / "short.yaml"
    longer.write_text(yaml.safe_dump(data))
    out = diagnose_json(capsys, log, "--vehicle", str(longer), "--effects", "actuator_lag",
                        "--overlay", str(short))
    assert out["cause"] == "actuator_lag", out["candidates"]
    ext = yaml.safe_load(short.read_text())["extensions"]
    for p, own, truth in (("brake_tau_s", 0.5, 0.3), ("motor_tau_s", 1.0, 0.6)):
        est = out["parameters"][p]
        assert est["value"] < 0.0 and abs(own + est["value"] - truth) <= Z_MAX * est["sigma"], (p, est)
        assert ext[p] == pytest.approx(own + est["value"], rel=1e-9)


def test_turbulence_writes_an_overlay_that_then_explains_it(tmp_path, capsys):
    """A turbulence diagnosis writes its overlay (the gust statistics); against that overlay the
    same log's gusts are the vehicle's own: ``none``."""
    log, ov = tmp_path / "turb.csv", tmp_path / "turb.yaml"
    synth_log(capsys, log, "turbulence:sigma_m_s=1,length_m=40", 1)
    out = diagnose_json(capsys, log, "--overlay", str(ov))
    assert out["cause"] == "turbulence" and out["overlay"] == str(ov)
    import yaml

    ext = yaml.safe_load(ov.read_text())["extensions"]
    est = out["parameters"]["sigma_m_s"]
    assert ext["turbulence_sigma_m_s"] == pytest.approx(est["value"], rel=1e-9)
    assert abs(ext["turbulence_sigma_m_s"] - 1.0) <= Z_MAX * est["sigma"]
    assert ext["turbulence_length_m"] == pytest.approx(out["parameters"]["length_m"]["value"], rel=1e-9)
    again = tmp_path / "again.yaml"
    out = diagnose_json(capsys, log, "--vehicle", str(ov), "--overlay", str(again))
    assert out["cause"] == "none" and not again.exists()
    assert any("the vehicle's own turbulence" in n for n in out["notes"])
