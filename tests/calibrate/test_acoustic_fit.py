"""poe.calibrate's acoustic stage: closed-form device with speaker gauge, nonlinear acoustic parameters
(mic heights, duct loss) recovered on twin data at the stored shapes, the opt-in speaker response."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from poe.calibrate import CalibrateConfig, resolve_parameters
from poe.calibrate.acoustic_fit import acoustic_values, apply_acoustic, fit_acoustics_at
from poe.calibrate.acoustics import DeviceModel, _db, band_frequencies, device_db
from poe.calibrate.config import AcousticFitConfig
from poe.config import config_hash, config_to_dict
from poe.sim.acoustics import AcousticModel
from poe.sim.config import AcousticsConfig, SimConfig

#: config_hash(SimConfig()) pinned in tests/calibrate/test_opt_in_physics.py: must not move
DEFAULT_HASH = "f946b97e43bc"
FMIN, FMAX = 200.0, 7000.0
# a small twin stand-in: mic 3 4 mm high, default noise; 20 contact-free samples in 2 trajectories
ROBOT = {"name": "tinymic", "seed": 5, "n_samples": 20, "trajectory": {"samples_per_trajectory": 10},
         "contact": {"episode_probability": 0.0}, "camera": {"n_points": 300},
         "servo": {"tendon_offsets": [-0.5, 0.0, -0.3, -0.1]},
         "acoustics": {"mic_height_offset": [0.0, 0.0, 4.0, 0.0, 0.0, 0.0]}}


# -- names, bounds, the opt-in twin field -------------------------------------------------------------
def test_acoustic_names_expand_and_unknown_ones_are_refused():
    names = [p.name for p in resolve_parameters(["acoustics.mic_height_offset", "acoustics.duct_loss"])]
    assert names == [f"acoustics.mic_height_offset[{k}]" for k in range(6)] + ["acoustics.duct_loss"]
    with pytest.raises(ValueError, match=r"unknown calibration parameter\(s\) \['acoustics.mic_height', "
                                         r"'acoustics.wall'\]; known: "):
        CalibrateConfig(parameters=["acoustics.mic_height", "acoustics.wall", "servo.play"])
    with pytest.raises(ValueError, match=r"parameters \['acoustics.wall_loss'\] need the acoustic stage, "
                                         r"but acoustics.enabled is false"):
        CalibrateConfig(parameters=["acoustics.wall_loss"], acoustics=AcousticFitConfig(enabled=False))
    with pytest.raises(ValueError, match=r"bounds of acoustics.duct_loss: \[0.0, 30.0\] leave the physical range"):
        CalibrateConfig(parameters=["acoustics.duct_loss"], bounds={"acoustics.duct_loss": [0.0, 30.0]})


def test_apply_and_read_acoustic_values():
    params = resolve_parameters(["acoustics.mic_height_offset[2]", "acoustics.wall_loss", "acoustics.temperature"])
    assert np.allclose(acoustic_values(SimConfig(), params), [0.0, 0.08, 22.0])
    cfg = apply_acoustic(SimConfig(), params, [4.0, 0.1, 25.0])
    assert cfg.acoustics.mic_height_offset == (0.0, 0.0, 4.0, 0.0, 0.0, 0.0)
    assert (cfg.acoustics.wall_loss, cfg.acoustics.temperature) == (0.1, 25.0)
    with pytest.raises(ValueError, match=r"apply_acoustic: fem.youngs_modulus is not a nonlinear acoustic parameter"):
        apply_acoustic(SimConfig(), resolve_parameters(["fem.youngs_modulus"]), [0.4])


def test_speaker_response_is_opt_in_and_shapes_every_mic():
    assert "speaker_response_db" not in config_to_dict(SimConfig())["acoustics"]
    assert config_hash(SimConfig()) == DEFAULT_HASH
    s = (1.0, -0.5, 0.3, 0.0, -0.2, 0.4)
    assert config_hash(SimConfig(acoustics=AcousticsConfig(speaker_response_db=s))) != DEFAULT_HASH
    with pytest.raises(ValueError, match=r"AcousticsConfig.speaker_response_db: expected 6 values"):
        AcousticsConfig(speaker_response_db=(1.0, 2.0))
    from poe.finger import finger_from_config

    finger = finger_from_config(SimConfig().finger)
    f = np.linspace(100.0, 7000.0, 50)
    plain = AcousticModel(finger, AcousticsConfig(), seed=1)
    shaped = AcousticModel(finger, AcousticsConfig(speaker_response_db=s), seed=1)
    V = np.asarray(finger.vertices)
    ratio_db = 20 * np.log10(np.abs(shaped.transfer(V, f)) / np.abs(plain.transfer(V, f)))
    expected = np.asarray(s) @ AcousticModel.ripple_basis(f)              # independent: the basis itself
    assert np.allclose(ratio_db, expected[None], atol=1e-9)
    assert np.allclose(shaped.transfer(V, f, device=False), plain.transfer(V, f, device=False))


# -- closed form with the speaker gauge ---------------------------------------------------------------
def test_device_model_speaker_gauge_is_exact():
    rng = np.random.default_rng(1)
    freqs = np.linspace(200, 7000, 72)
    gain, rip, spk = rng.normal(0, 2, 6), rng.normal(0, 1, (6, 6)), rng.normal(0, 1.5, 6)
    rip -= rip.mean(axis=0)                                   # in the gauge: the mics' ripples sum to 0
    B = AcousticModel.ripple_basis(freqs)
    d = (device_db(gain, rip, freqs) + (spk @ B)[None])[None] + np.zeros((4, 6, 72))
    bins = np.ones((6, 72), bool)
    bins[2, 40:] = False
    dev = DeviceModel(freqs, bins, ripple=True, speaker=True)
    fit = dev.unpack(dev.coefficients(d))
    assert np.allclose(fit["gain"], gain) and np.allclose(fit["ripple"], rip) and np.allclose(fit["speaker"], spk)
    assert np.abs(dev.residual(d)[:, bins]).max() < 1e-9
    # out of the gauge: the shared part of the ripples moves into the speaker curve, the totals stay
    off = rng.normal(0, 1, 6)
    fit2 = dev.unpack(dev.coefficients(d + (off @ B)[None, None]))
    assert np.allclose(fit2["speaker"], spk + off) and np.allclose(fit2["ripple"], rip)
    # speaker alone (no ripple), every bin: the mics' own ripples sum to 0, so the common curve is the speaker's
    only = DeviceModel(freqs, np.ones((6, 72), bool), ripple=False, speaker=True)
    assert np.allclose(only.unpack(only.coefficients(d))["speaker"], spk)
    with pytest.raises(ValueError, match=r"mic3: 5 usable bins, fewer than the 7 unknowns"):
        bins[2, 5:] = False
        DeviceModel(freqs, bins)


# -- twin data --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    pytest.importorskip("gmsh")
    from poe.config import config_from_dict
    from poe.data import PoeDataset
    from poe.sim import simulate

    root = tmp_path_factory.mktemp("acoustic")
    path = simulate(config_from_dict(SimConfig, ROBOT), root / "robot.h5", workers=1, progress=False)
    with PoeDataset(path) as ds:
        idx = np.flatnonzero(~ds.contact)
        rec = np.stack([_db(ds.audio(int(i)), ds.sr, FMIN, FMAX) for i in idx])
        V = np.stack([ds.mesh_vertices(int(i)) for i in idx]).astype(np.float64)
        args = (ds.finger, V, np.asarray(ds.trajectory)[idx], np.asarray(ds.tendon_tension)[idx], ds.n_clip, FMIN, FMAX)
        base = SimConfig(name="base", seed=0, finger=ds.finger.config)   # not the robot's seed: other noise draws
        yield {"root": root, "path": path, "rec": rec, "args": args, "base": base,
               "freqs": band_frequencies(ds.sr, FMIN, FMAX)}


def test_noise_free_fit_is_exact(robot):
    """No noise, the twin's own drive: mic 3's height, duct and wall loss, a speaker curve, gains come back exactly."""
    from poe.sim.streams import ACOUSTIC_STREAMS, trajectory_streams

    finger, V, traj, ten, n_clip = robot["args"][:5]
    quiet = dataclasses.replace(robot["base"].acoustics, nuisance_scale=0.0, clip_s=0.1, ir_length=2048)
    n_clip, keep = int(quiet.sr * quiet.clip_s), slice(0, 6)
    spk = (1.0, -0.6, 0.4, 0.3, -0.3, 0.2)
    truth = dataclasses.replace(quiet, mic_height_offset=(0.0, 0.0, 3.0, 0.0, 0.0, 0.0), duct_loss=1.8,
                                wall_loss=0.12, speaker_response_db=spk, mic_gain_db=(1.0, -1.0, 0.5, 0.0, 2.0, -0.5))
    am = AcousticModel(finger, truth, seed=5)
    s = trajectory_streams(robot["base"].seed, int(traj[0]))     # the drive twin_spectra draws (white)
    rngs = {k: s[k] for k in ACOUSTIC_STREAMS}
    rec = np.stack([_db(am.to_dtype(am.record(v, n_clip, rngs, temperature=truth.temperature)), quiet.sr, FMIN, FMAX)
                    for v in V[keep]])
    base = dataclasses.replace(robot["base"], acoustics=quiet)
    params = resolve_parameters(["acoustics.mic_height_offset[2]", "acoustics.duct_loss", "acoustics.wall_loss",
                                 "acoustics.speaker_response_db"])
    args = (finger, V[keep], traj[keep], ten[keep], n_clip, FMIN, FMAX)
    out = fit_acoustics_at(AcousticFitConfig(ripple=False, max_nfev=20), base, params, rec, args, robot["freqs"])
    est = out["nonlinear"]["estimate"]
    assert abs(est[0] - 3.0) < 0.01 and abs(est[1] - 1.8) < 0.01 and abs(est[2] - 0.12) < 0.01, est
    # the dB curves multiply the transfer function, but a bin averages power over its 95 Hz, where the
    # q = 3 terms turn by up to 1.7 rad (at 200 Hz): ~0.05 dB of the curves is smoothed away, and the wall
    # loss, nearly confounded with gain + speaker curve, turns that into ~0.005 /mm and ~0.15 dB of the curve
    assert np.allclose(out["speaker"], spk, atol=0.2) and np.allclose(out["gain"], truth.mic_gain_db, atol=0.1)
    assert np.all(out["rms_after"] < 0.1) and out["rms_linear_only"][2] > 0.3
    assert out["config"].acoustics.mic_height_offset[2] == pytest.approx(est[0])
    assert out["config"].acoustics.speaker_response_db == pytest.approx(out["speaker"])
    # marginal over the nonlinear parameters (joint Jacobian) is never tighter than conditional on them
    assert np.all(out["speaker_sd_joint"] >= out["speaker_fisher_sd"] - 1e-12)


def test_noisy_twin_recovers_mic_height_within_interval(robot):
    """Default noise, white drive, 20 samples: mic 3's +4 mm within its 95 % Fisher half-width, residual down."""
    params = resolve_parameters(["acoustics.mic_height_offset[2]"])
    out = fit_acoustics_at(AcousticFitConfig(max_nfev=12, nonlinear_samples=None), robot["base"], params,
                           robot["rec"], robot["args"], robot["freqs"], n_boot=50)
    nl = out["nonlinear"]
    (lo, hi), = nl["interval95"]                      # bootstrap over the 2 trajectories: brackets the estimate
    assert lo <= nl["estimate"][0] + 1e-9 and nl["estimate"][0] <= hi + 1e-9
    ident = nl["identifiability"]
    half = 1.96 * max(ident["sd_scaled"][0], ident["sd_sandwich_scaled"][0]) * params[0].span
    assert abs(nl["estimate"][0] - 4.0) < max(half, 0.15) and half < 0.1 * params[0].span
    assert nl["identifiability"]["identifiable"] == [True]
    assert out["rms_after"][2] < out["rms_linear_only"][2] - 0.3


def test_calibrate_writes_acoustic_fields(robot, tmp_path):
    """End to end, acoustic parameters only (no FEM fit): the calibrated YAML states the fitted height."""
    from poe.calibrate import calibrate

    base = dict(ROBOT, name="base")
    base["acoustics"] = {}
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(base))
    cfg = CalibrateConfig(base=str(tmp_path / "base.yaml"), parameters=["acoustics.mic_height_offset[2]"],
                          max_samples=10,
                          bootstrap=0, acoustics=AcousticFitConfig(max_nfev=6, nonlinear_samples=6))
    res = calibrate(cfg, robot["path"], tmp_path / "out", progress=False)
    (row,) = res["acoustics"]["parameters"]
    assert row["name"] == "acoustics.mic_height_offset[2]" and abs(row["estimate"] - 4.0) < 0.5
    saved = yaml.safe_load((tmp_path / "out" / "calibrated.yaml").read_text())
    assert saved["acoustics"]["mic_height_offset"][2] == pytest.approx(row["estimate"])
    assert "acoustics.mic_height_offset[2]" in (tmp_path / "out" / "report.md").read_text()


def test_an_unidentified_height_stays_at_the_base_value(robot):
    """The calibrated config states an estimate only where the data pins it down (``unidentified: base``,
    the default); ``unidentified: estimate`` writes every estimate."""
    params = resolve_parameters(["acoustics.mic_height_offset[2]", "acoustics.mic_height_offset[5]",
                                 "acoustics.temperature"])
    kw = dict(max_nfev=6, nonlinear_samples=2)
    out = fit_acoustics_at(AcousticFitConfig(**kw), robot["base"], params, robot["rec"], robot["args"], robot["freqs"])
    nl = out["nonlinear"]
    ident = nl["identifiability"]["identifiable"]
    written = acoustic_values(out["config"], params)
    for k, p in enumerate(params):
        want = nl["estimate"][k] if ident[k] else nl["start"][k]
        assert written[k] == pytest.approx(want), p.name
    assert nl["kept_at_base"] == [p.name for p, i in zip(params, ident) if not i]
    every = fit_acoustics_at(AcousticFitConfig(unidentified="estimate", **kw), robot["base"], params, robot["rec"],
                             robot["args"], robot["freqs"])
    np.testing.assert_allclose(acoustic_values(every["config"], params), every["nonlinear"]["estimate"])
    assert not all(ident)          # the case this test is about: at least one not pinned down by 2 samples
