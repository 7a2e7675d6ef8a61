"""poe.calibrate: bounds, the closed-form device fit, recovery on a tiny twin recording, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from poe.calibrate import AcousticFitConfig, CalibrateConfig, OptimiserConfig, apply_parameters, parameter_values, resolve_parameters
from poe.calibrate.acoustics import device_db, fit_device
from poe.sim.config import SimConfig

pytest.importorskip("gmsh")

TRUE_E = 0.40
TRUE_GAIN = (1.5, -2.0, 0.5, 3.0, -1.0, 0.0)
# a small, noise-free twin (chirp drive, nuisances off, camera errors off): 10 samples, 1 trajectory
BASE = {"name": "tinybase", "seed": 3, "n_samples": 6, "trajectory": {"samples_per_trajectory": 6},
        "contact": {"episode_probability": 0.0}, "camera": {"n_points": 300, "nuisances": False},
        "acoustics": {"excitation": "chirp", "nuisance_scale": 0.0},
        "servo": {"tendon_offsets": [-0.5, 0.0, -0.3, -0.1]}}


# -- parameters and bounds ---------------------------------------------------------------------
def test_tendon_offsets_expand_and_apply_round_trip():
    params = resolve_parameters(["fem.youngs_modulus", "servo.tendon_offsets", "servo.play"])
    assert [p.name for p in params][1:5] == [f"servo.tendon_offsets[{k}]" for k in range(4)]
    values = np.array([0.45, -0.2, 0.1, -1.0, 0.3, 1.2])
    cfg = apply_parameters(SimConfig(), params, values)
    assert np.allclose(parameter_values(cfg, params), values)
    assert cfg.servo.tendon_offsets == (-0.2, 0.1, -1.0, 0.3) and cfg.fem.youngs_modulus == 0.45


@pytest.mark.parametrize("names, bounds, message", [
    (["fem.poisson"], {}, r"unknown calibration parameter\(s\) \['fem.poisson'\]; known: fem.youngs_modulus"),
    (["servo.play"], {"servo.play": [1.0, 0.5]}, r"bounds of servo.play: expected finite lo < hi, got \[1.0, 0.5\]"),
    (["fem.youngs_modulus"], {"fem.youngs_modulus": [0.0, 1.0]},
     r"bounds of fem.youngs_modulus: \[0.0, 1.0\] leave the physical range \[0.001, 50.0\]"),
    (["servo.play"], {"servo.channel_friction": [0.1, 0.2]},
     r"bounds given for parameter\(s\) not calibrated: \['servo.channel_friction'\]"),
    (["servo.play", "servo.play"], {}, r"parameters: duplicate names"),
])
def test_bounds_validation(names, bounds, message):
    with pytest.raises(ValueError, match=message):
        CalibrateConfig(parameters=names, bounds=bounds)


def test_bounds_override_applies():
    (p,) = resolve_parameters(["servo.tendon_offsets"], {"servo.tendon_offsets": [-1.0, 1.0]})[:1]
    assert p.bounds == (-1.0, 1.0)


# -- closed-form device fit ----------------------------------------------------------------------
def test_device_fit_is_exact_on_a_noise_free_model():
    rng = np.random.default_rng(0)
    freqs = np.linspace(200, 7000, 72)
    gain, ripple = rng.normal(0, 2, 6), rng.normal(0, 1, (6, 6))
    d = device_db(gain, ripple, freqs)[None] + np.zeros((5, 6, 72))
    fit = fit_device(d, freqs)
    assert np.allclose(fit["gain"], gain, atol=1e-9) and np.allclose(fit["ripple"], ripple, atol=1e-9)
    assert np.all(fit["rms_after"] < 1e-9)
    bins = np.ones((6, 72), bool)
    bins[:, 30:40] = False
    d[:, :, 30:40] += 20.0            # noise-filled bins, masked out: the fit stays exact
    assert np.allclose(fit_device(d, freqs, bins=bins)["gain"], gain, atol=1e-9)
    with pytest.raises(ValueError, match=r"d: expected shape \(n, m, 72\), got \(5, 6, 3\)"):
        fit_device(d[:, :, :3], freqs)


# -- recovery on a tiny twin recording -------------------------------------------------------------
@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from poe.config import config_from_dict
    from poe.sim import simulate

    root = tmp_path_factory.mktemp("calib")
    truth = dict(BASE, name="tinyrobot", fem={"youngs_modulus": TRUE_E},
                 acoustics=dict(BASE["acoustics"], mic_gain_db=list(TRUE_GAIN)))
    path = simulate(config_from_dict(SimConfig, truth), root / "robot.h5", workers=1, progress=False)
    (root / "base.yaml").write_text(yaml.safe_dump(BASE))
    return root, path


def test_recovers_modulus_and_gains(recording, tmp_path):
    from poe.calibrate import calibrate

    root, path = recording
    cfg = CalibrateConfig(base=str(root / "base.yaml"), parameters=["fem.youngs_modulus"], bootstrap=20,
                          acoustics=AcousticFitConfig(ripple=False, fmin=300.0, fmax=6000.0),
                          optimiser=OptimiserConfig(max_nfev=3, loss="linear"))
    res = calibrate(cfg, path, tmp_path / "out", progress=False)
    (p,) = res["parameters"]
    assert abs(p["estimate"] - TRUE_E) < 0.02            # start 0.5, truth 0.40
    assert res["mechanics"]["interval_method"] == "wider"
    assert set(p["interval95_by_method"]) == {"cluster", "fisher", "wider", "bootstrap"}
    assert p["interval95"] == p["interval95_by_method"]["wider"] and p["interval95"][0] <= p["estimate"] <= p["interval95"][1]
    r = res["residuals"]
    assert r["after"]["marker_rms_mm"] < r["before"]["marker_rms_mm"] - 0.05   # floor: 0.3 mm marker noise per axis
    assert np.allclose(res["acoustics"]["gain"], TRUE_GAIN, atol=0.1)
    saved = yaml.safe_load((tmp_path / "out" / "calibrated.yaml").read_text())
    assert saved["fem"]["youngs_modulus"] == pytest.approx(p["estimate"])
    assert json.loads((tmp_path / "out" / "results.json").read_text())["samples"]["n_compared"] == 6
    assert (tmp_path / "out" / "report.md").is_file() and (tmp_path / "out" / "parameters.png").is_file()


# -- the command line ------------------------------------------------------------------------------
def test_cli_errors(tmp_path, capsys):
    from poe.cli.calibrate import main

    cfg = tmp_path / "c.yaml"
    cfg.write_text("parameters: [servo.play]\n")
    assert main(["--config", str(cfg), "--data", str(tmp_path / "missing.h5")]) == 2
    assert capsys.readouterr().err.strip() == f"poe-calibrate: error: recording not found: {tmp_path / 'missing.h5'}"
    cfg.write_text("parameters: [servo.plya]\n")
    assert main(["--config", str(cfg), "--data", str(cfg)]) == 2
    assert "poe-calibrate: error: unknown calibration parameter(s) ['servo.plya']" in capsys.readouterr().err
    cfg.write_text("base: nowhere.yaml\n")
    assert main(["--config", str(cfg), "--data", str(cfg)]) == 2
    assert capsys.readouterr().err.strip() == "poe-calibrate: error: base twin config not found: nowhere.yaml"


def test_observations_leave_out_contact_and_limit_whole_trajectories():
    from poe.calibrate.run import observations

    class Fake:
        path = "fake.h5"
        contact = np.array([0, 1, 0, 0, 0, 1, 0, 0], bool)
        trajectory = np.array([0, 0, 0, 1, 1, 1, 2, 2])
        servo_positions = np.zeros((8, 2))
        keypoints = np.zeros((8, 7, 3), np.float32)
        keypoint_visible = np.ones((8, 7), bool)
        finger = type("F", (), {"keypoint_ids": np.arange(7), "outer_ids": np.arange(10)})()

        def __len__(self):
            return 8

        def cloud(self, i):
            return np.zeros((5, 3))

    obs, left = observations(Fake(), max_samples=3)
    assert obs.use.tolist() == [True, False, True, True, True, False, False, False]
    assert left["contact_left_out"] == [1, 5] and left["n_trajectories"] == 2 and left["not_replayed"] == 3
    # the trailing contact sample 5 is not replayed (nothing compared follows it); the inner one 1 is
    assert [r.tolist() for r in obs.runs] == [[0, 1, 2], [3, 4]] and left["n_replayed"] == 5
