"""Stage 3: the acoustic noise model from a repeatability recording (:mod:`poe.sim.repeatability`).

- **Feature signal-to-noise**: the power features (:class:`poe.audio.FeatureExtractor`, the paper's
  504) of the ``holding`` clips; mean distance between clips of different poses over the mean
  distance between clips of one pose.
- **Self and room noise** from the ``silence`` clips: their mean power (m, f) is linear in the two
  variances, ``P = s_self^2 S_self + s_room^2 S_room``, with the basis spectra ``S`` rendered by the
  twin's own noise generators at unit level; non-negative least squares over mics and bins.
- **Servo whine** from the ``holding`` clips at the calibrated twin's shapes of each pose: the
  recorded power minus the twin's without whine, against the twin's whine power per unit level,
  least squares over the whine's harmonic bins (``servo_fundamental`` x 1..4); the level is per N
  of the twin's replayed tendon load, as ``acoustics.servo_noise`` is.
"""

from __future__ import annotations

import dataclasses
import json
import logging

import numpy as np
from scipy.optimize import nnls

from ..audio import FeatureConfig, FeatureExtractor
from ..audio.spectrogram import average_spectrogram
from ..config import config_to_dict
from ..data.layout import REPEATABILITY_CONDITIONS
from ..sim.acoustics import AcousticModel
from ..sim.config import SimConfig
from ..sim.streams import ACOUSTIC_STREAMS
from .acoustics import _FRONT
from .replay import replay_trajectory

logger = logging.getLogger(__name__)

__all__ = ["protocol_groups", "feature_snr", "fit_noise"]


def protocol_groups(ds) -> dict[str, np.ndarray]:
    """Sample indices of each condition of a repeatability recording; ValueError if it is not one."""
    proto = ds.attrs.get("protocol")
    if not isinstance(proto, dict) or proto.get("kind") != "repeatability":
        raise ValueError(f"{ds.path}: not a repeatability recording (no attribute protocol.kind = 'repeatability')")
    cond = np.asarray(proto["condition"])
    if len(cond) != len(ds):
        raise ValueError(f"{ds.path}: protocol.condition has {len(cond)} entries for {len(ds)} samples")
    return {c: np.flatnonzero(cond == c) for c in REPEATABILITY_CONDITIONS}


def feature_snr(ds, holding: np.ndarray) -> dict:
    """Between-pose over within-pose mean feature distance of the ``holding`` clips."""
    fx = FeatureExtractor(FeatureConfig(), ds.background, sr=ds.sr)
    X = fx.transform_batch(ds.audio_batch(holding))
    pose = np.asarray(ds.trajectory)[holding]
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    same = pose[:, None] == pose[None]
    off = ~np.eye(len(X), dtype=bool)
    within, between = float(D[same & off].mean()), float(D[~same].mean())
    snr = between / within if within > 0 else float("inf")
    return {"within_pose": within, "between_pose": between, "snr": snr, "n_poses": int(len(set(pose)))}


def _power(audio, sr: int) -> np.ndarray:
    return average_spectrogram(audio, sr, fmin=50.0, **_FRONT)


def _rendered(cfg: SimConfig, finger, surface, load: float, n: int, speaker: bool, seed: int) -> np.ndarray:
    """Mean power (m, f) over ``n`` clips the twin renders at ``surface`` under ``cfg`` (no temperature drift)."""
    model = AcousticModel(finger, cfg.acoustics, seed=cfg.seed)
    out = []
    for k in range(n):
        rngs = {s: np.random.default_rng(np.random.SeedSequence([seed, k, j])) for j, s in enumerate(ACOUSTIC_STREAMS)}
        y = model.record(np.asarray(surface, float), cfg.acoustics.n_clip, rngs, servo_load=load, speaker=speaker,
                         temperature=cfg.acoustics.temperature)
        out.append(_power(model.to_dtype(y), cfg.acoustics.sr))
    return np.mean(out, axis=0)


def _levels(cfg: SimConfig, **levels) -> SimConfig:
    base = {"self_noise": 0.0, "room_noise": 0.0, "servo_noise": 0.0, "nuisance_scale": 1.0}
    return dataclasses.replace(cfg, acoustics=dataclasses.replace(cfg.acoustics, **{**base, **levels}))


def fit_noise(ds, groups: dict, calibrated: SimConfig, n_render: int = 8) -> dict:
    """Self, room and whine levels (full scale; whine per N) from a repeatability recording ``ds``."""
    finger, sr = ds.finger, ds.sr
    rest = np.asarray(finger.vertices, float)
    silence = np.mean([_power(ds.audio(int(i)), sr) for i in groups["silence"]], axis=0)
    ref = 1e-3   # rendering level of the basis spectra (a level near 1 would clip in int16)
    basis = [_rendered(_levels(calibrated, **{k: ref}), finger, rest, 0.0, n_render, False, 11 + j).ravel() / ref**2
             for j, k in enumerate(("self_noise", "room_noise"))]
    var, _ = nnls(np.stack(basis, axis=1), silence.ravel())
    s_self, s_room = np.sqrt(var)
    noisy = _levels(calibrated, self_noise=float(s_self), room_noise=float(s_room))
    cfg_json = json.dumps(config_to_dict(noisy), sort_keys=True)
    freqs = np.fft.rfftfreq(_FRONT["n_fft"], 1 / sr)[1:]
    f0 = calibrated.acoustics.servo_fundamental
    harmonic = np.any(np.abs(freqs[:, None] - f0 * np.arange(1, 5)[None]) < 0.5 * sr / _FRONT["n_fft"], axis=1)
    num = den = 0.0
    pose = np.asarray(ds.trajectory)
    for p in np.unique(pose[groups["holding"]]):
        idx = groups["holding"][pose[groups["holding"]] == p]
        state = replay_trajectory(cfg_json, np.asarray(ds.servo_positions, float)[idx[:1]])
        surface, load = state["surface"][0], float(state["tensions"][0].sum())
        rec = np.mean([_power(ds.audio(int(i)), sr) for i in idx], axis=0)
        p0 = _rendered(noisy, finger, surface, load, n_render, True, 21)
        w = (_rendered(_levels(calibrated, servo_noise=ref), finger, surface, load, n_render, True, 21)
             - _rendered(_levels(calibrated), finger, surface, load, n_render, True, 21)) / ref**2
        num += float(np.sum(((rec - p0) * w)[:, harmonic]))
        den += float(np.sum((w * w)[:, harmonic]))
    whine = float(np.sqrt(max(num / den, 0.0))) if den > 0 else 0.0
    return {"self_noise": float(s_self), "room_noise": float(s_room), "servo_noise": whine}
