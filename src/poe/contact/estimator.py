"""Contact estimation from the acoustic features: whether, where and how hard the finger is touched.

:class:`ContactEstimator` maps POE-M's acoustic feature vector (:class:`~poe.models.inputs.AudioInput`)
to

- a contact **probability** (and a yes/no at a threshold chosen on validation data for the best F1);
- a **location** on the rest outer surface (mm, base frame; also as height and azimuth, see
  :mod:`poe.contact.surface`): a regressed point projected onto the rest surface;
- an indentation **depth** (mm) and, when the training data has ``contact_force``, a **force** (N).

Two learners (``ContactConfig.method``): ``"svm"``, the established baseline (RBF support vector
classifier and regressors, Zöller et al., IJRR 2023; fitting needs scikit-learn), and ``"mlp"``,
poe's multi-task MLP. Both see standardised features; regression targets are standardised on the
training contacts and fitted on contact samples only. Two options shape what they see:
``servo`` (servo conditioning: the positions appended, or the audio minus the mean audio of the
nearest contact-free training samples in servo space, :class:`~poe.contact.backends.ServoReference`)
and ``pool_bins`` (means of adjacent frequency bins per microphone).

The configs are in :mod:`poe.contact.config`, the feature pooling in :mod:`poe.contact.features`.

A saved estimator is a directory with ``config.yaml`` (the :class:`ContactConfig`), ``model.json``
and ``checkpoint.pt`` (a flat tensor dict read with ``torch.load(weights_only=True)``) for the MLP
or ``svm.npz`` (read with ``np.load(allow_pickle=False)``) for the SVM; no pickles.

>>> est = ContactEstimator(load_config(ContactConfig, "configs/contact.yaml"), ds.finger)  # doctest: +SKIP
>>> est.fit(ds, fit_idx, val_idx); pred = est.predict(est.features(ds, test_idx))      # doctest: +SKIP
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..audio import FeatureConfig
from ..config import config_from_dict, config_to_dict, save_config
from ..finger import Finger
from ..models.base import CHECKPOINT_FORMAT, read_checkpoint, read_model_json, write_checkpoint
from ..models.inputs import AudioInput, Standardizer, check_indices, servo_inputs
from .backends import REGRESSION_OUTPUTS, MLPBackend, ServoReference, SVMBackend
from .config import KIND, ContactConfig, ContactMLPConfig, ContactSVMConfig
from .features import pool_bins
from .surface import contact_targets, height_azimuth, rest_projector

logger = logging.getLogger(__name__)

__all__ = ["ContactMLPConfig", "ContactSVMConfig", "ContactConfig", "ContactPrediction", "ContactEstimator",
           "best_f1_threshold", "pool_bins"]

N_SERVO = 2  # servo encoder positions per sample (poe.models.inputs.servo_inputs)


@dataclass
class ContactPrediction:
    """Contact estimates of k frames.

    Attributes
    ----------
    probability : (k,) float64
    contact : (k,) bool
        ``probability >= threshold``.
    location : (k, 3) float64
        mm, on the rest outer surface (meaningful where there is contact).
    height, azimuth : (k,) float64
        mm above the base plane; degrees, ``atan2(y, x)``.
    depth : (k,) float64
        Indentation, mm (>= 0).
    force : (k,) float64 or None
        Newtons (>= 0); None when the training data had no ``contact_force``.
    """

    probability: np.ndarray
    contact: np.ndarray
    location: np.ndarray
    height: np.ndarray
    azimuth: np.ndarray
    depth: np.ndarray
    force: np.ndarray | None

    @property
    def has_force(self) -> bool:
        return self.force is not None

    def __len__(self) -> int:
        return len(self.probability)


def best_f1_threshold(probability, contact) -> float:
    """The probability threshold with the highest F1 on (probability (n,), contact (n,) bool).

    Candidates are midpoints between consecutive distinct probabilities; 0.5 without positives.
    """
    p = np.asarray(probability, np.float64)
    y = np.asarray(contact, bool)
    if p.shape != y.shape or p.ndim != 1:
        raise ValueError(f"contact: expected shape {p.shape} like probability, got {y.shape}")
    if not y.any():
        return 0.5
    u = np.unique(p)
    cands = np.concatenate([(u[:-1] + u[1:]) / 2, [u[0] - 1e-12]]) if len(u) > 1 else u
    pred = p[None] >= cands[:, None]
    tp = (pred & y).sum(1)
    f1 = 2 * tp / np.maximum(pred.sum(1) + y.sum(), 1)
    return float(cands[int(np.argmax(f1))])


class ContactEstimator:
    """Contact probability, rest-surface location, depth and force from acoustic features.

    Parameters
    ----------
    config : ContactConfig
    finger : Finger
    """

    kind = KIND

    def __init__(self, config: ContactConfig, finger: Finger):
        if not isinstance(config, ContactConfig):
            raise TypeError(f"config: expected a ContactConfig, got {type(config).__name__}")
        self.config = config
        self.finger = finger
        self.input = AudioInput(config.features)
        self.backend = None
        self.x_norm: Standardizer | None = None
        self.y_norm: Standardizer | None = None
        self.has_force = False
        self.threshold = 0.5
        self.fitted = False
        self.servo_ref: ServoReference | None = None

    @property
    def input_dim(self) -> int:
        key = (id(self.input.config), self.config.servo_inputs)
        if getattr(self, "_dim_key", None) != key:  # FeatureConfig.dim costs ~0.1 ms; cached per config
            self._dim_key, self._dim = key, self.input.dim + (N_SERVO if self.config.servo_inputs else 0)
        return self._dim

    def _model_input(self, x, exclude=None) -> np.ndarray:
        """What the learner sees of features ``x`` (k, input_dim): the audio part (with ``servo:
        residual`` minus its servo reference, ``exclude``: see :meth:`ServoReference.reference`),
        averaged over ``pool_bins`` adjacent bins per microphone, then the positions if any."""
        cfg = self.config
        if cfg.servo == "residual" or cfg.pool_bins > 1:
            n_s = N_SERVO if cfg.servo_inputs else 0
            audio, servo = x[:, :x.shape[1] - n_s], x[:, x.shape[1] - n_s:]
            if cfg.servo == "residual":
                audio = self.servo_ref.residual(audio, servo, exclude)
            if cfg.pool_bins > 1:
                audio = pool_bins(audio, len(cfg.features.mics or range(cfg.features.n_channels)), cfg.pool_bins)
            x = np.concatenate([audio, servo], axis=1)
        return x

    def _make_backend(self):
        cls = MLPBackend if self.config.method == "mlp" else SVMBackend
        n_s = N_SERVO if self.config.servo_inputs else 0
        model_dim = (self.input_dim - n_s) // self.config.pool_bins + n_s  # what _model_input gives
        return cls(model_dim, self.config.mlp if self.config.method == "mlp" else self.config.svm)

    # -- data ------------------------------------------------------------------------------
    def features(self, ds, indices=None) -> np.ndarray:
        """(k, input_dim) float32 acoustic features (then servo positions) of samples ``indices`` of ``ds``."""
        if ds.finger.to_metadata() != self.finger.to_metadata():
            raise ValueError(f"{getattr(ds, 'path', 'dataset')}: finger geometry differs from the estimator's")
        idx = check_indices(ds, indices)
        x = self.input(ds, idx)
        return np.concatenate([x, servo_inputs(ds, idx)], axis=1) if self.config.servo != "none" else x

    def _targets(self, ds, idx):
        t = contact_targets(ds, idx, location=self.config.location_target, finger=self.finger)
        force = t.force if self.has_force else np.zeros(len(idx))
        y = np.concatenate([np.nan_to_num(t.location), t.depth[:, None], force[:, None]], axis=1)
        mask = np.repeat(t.contact[:, None], len(REGRESSION_OUTPUTS), axis=1).astype(np.float32)
        if not self.has_force:
            mask[:, 4] = 0.0
        return t, y, mask

    # -- training --------------------------------------------------------------------------
    def fit(self, ds, fit_indices, val_indices, *, features=None, metrics=None) -> dict:
        """Train on samples ``fit_indices`` of ``ds``; early stopping and the threshold on ``val_indices``.

        ``features``: optional (len(ds), input_dim) features of every sample, as :meth:`features`
        returns them, to skip computing them again (experiments that train several estimators).
        Returns a dict of summary numbers (samples, contacts, epochs, threshold, ...).
        """
        import torch

        fit_idx, val_idx = check_indices(ds, fit_indices), check_indices(ds, val_indices)
        self.input.fit(ds)
        self.has_force = getattr(ds, "contact_force", None) is not None
        t, y, mask = self._targets(ds, fit_idx)
        tv, yv, mv = self._targets(ds, val_idx)
        if t.contact.sum() < 2:
            raise ValueError(f"{getattr(ds, 'path', 'dataset')}: {int(t.contact.sum())} contact samples among the "
                             f"{len(fit_idx)} training samples; the contact estimator needs at least 2")
        if features is None:
            x, xv = self.features(ds, fit_idx), self.features(ds, val_idx)
        else:
            features = np.asarray(features, np.float32)
            if features.shape != (len(ds), self.input_dim):
                raise ValueError(f"features: expected shape ({len(ds)}, {self.input_dim}), got {features.shape}")
            x, xv = features[fit_idx], features[val_idx]
        xm, xvm = self._fit_reference(x, t.contact), self._model_input(xv)
        self.x_norm = Standardizer.fit(xm)
        self.y_norm = Standardizer.fit(y, mask=mask > 0)
        z, zv = self.x_norm.transform(xm), self.x_norm.transform(xvm)
        yz = self.y_norm.transform(y.astype(np.float32)) * (mask > 0)
        yvz = self.y_norm.transform(yv.astype(np.float32)) * (mv > 0)
        torch.manual_seed(self.config.train.seed)  # the MLP's initial weights
        self.backend = self._make_backend()
        threads = torch.get_num_threads()
        if self.config.train.threads:
            torch.set_num_threads(self.config.train.threads)
        try:
            info = self.backend.fit(z, t.contact.astype(np.float32), yz, mask, zv, tv.contact.astype(np.float32),
                                    yvz, mv, self.config.train, metrics=metrics)
        finally:
            torch.set_num_threads(threads)
        self.fitted = True
        pv = self.predict(xv).probability if len(val_idx) else np.zeros(0)
        self.threshold = best_f1_threshold(pv, tv.contact) if len(val_idx) else 0.5
        info.update({"method": self.config.method, "fit_samples": int(len(fit_idx)),
                     "fit_contacts": int(t.contact.sum()), "val_samples": int(len(val_idx)),
                     "threshold": self.threshold, "has_force": self.has_force, "location_target": t.method})
        logger.info("contact %s: fitted on %d samples (%d contacts), threshold %.3f", self.config.method,
                    len(fit_idx), t.contact.sum(), self.threshold)
        return info

    def _fit_reference(self, x, contact) -> np.ndarray:
        """With ``servo: residual``: the reference bank from the contact-free rows of the training
        features ``x`` (n, input_dim), and their model inputs (each bank row leaves itself out)."""
        if self.config.servo != "residual":
            return self._model_input(x)
        bank = np.flatnonzero(~np.asarray(contact, bool))
        self.servo_ref = ServoReference(self.config.servo_k).fit(x[bank, :-N_SERVO], x[bank, -N_SERVO:])
        exclude = np.full(len(x), -1, np.int64)
        exclude[bank] = np.arange(len(bank))
        return self._model_input(x, exclude)

    # -- inference -------------------------------------------------------------------------
    def predict(self, features) -> ContactPrediction:
        """Estimates for feature vectors ``features`` (k, input_dim) (or one (input_dim,))."""
        if not self.fitted:
            raise ValueError("ContactEstimator: not fitted; call fit() or load() first")
        x = np.asarray(features, np.float32)
        if x.ndim == 1:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"features: expected shape (k, {self.input_dim}), got {np.shape(features)}")
        p, out = self.backend.predict(self.x_norm.transform(self._model_input(x)))
        y = out * self.y_norm.std + self.y_norm.mean
        if getattr(self, "_projector", None) is None:
            self._projector = rest_projector(self.finger)
        loc, _, _ = self._projector.project(np.nan_to_num(y[:, :3]))
        h, az = height_azimuth(loc)
        force = np.maximum(y[:, 4], 0.0) if self.has_force else None
        return ContactPrediction(probability=p, contact=p >= self.threshold, location=loc, height=h, azimuth=az,
                                 depth=np.maximum(y[:, 3], 0.0), force=force)

    def predict_dataset(self, ds, indices=None) -> ContactPrediction:
        """:meth:`predict` on the features of samples ``indices`` of ``ds``."""
        return self.predict(self.features(ds, indices))

    # -- checkpoints -----------------------------------------------------------------------
    def save(self, directory) -> Path:
        """Write ``config.yaml``, ``model.json`` and the weights into ``directory``."""
        import torch

        if not self.fitted:
            raise ValueError("ContactEstimator: not fitted; nothing to save")
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_config(self.config, directory / "config.yaml")
        common = {"input.mean": self.x_norm.mean, "input.std": self.x_norm.std, "target.mean": self.y_norm.mean,
                  "target.std": self.y_norm.std, **{f"audio.{k}": v for k, v in self.input.state().items()},
                  **(self.servo_ref.state() if self.servo_ref is not None else {})}
        if self.config.method == "mlp":
            write_checkpoint(directory, {**self.backend.state(),
                                         **{k: torch.as_tensor(np.asarray(v)) for k, v in common.items()}})
        else:
            np.savez(directory / "svm.npz", **common, **self.backend.state())
        meta = {"format": CHECKPOINT_FORMAT, "kind": KIND, "method": self.config.method,
                "finger": self.finger.to_metadata(), "input_dim": self.input_dim, "has_force": self.has_force,
                "threshold": self.threshold, "audio_config": config_to_dict(self.input.config)}
        (directory / "model.json").write_text(json.dumps(meta, indent=1))
        return directory

    @classmethod
    def load(cls, directory) -> "ContactEstimator":
        """Rebuild a fitted estimator from a directory written by :meth:`save`."""
        import yaml

        directory = Path(directory)
        meta = read_model_json(directory)
        if meta["kind"] != KIND:
            raise ValueError(f"{directory}: holds a {meta['kind']!r} model, not a contact estimator")
        config = config_from_dict(ContactConfig, yaml.safe_load((directory / "config.yaml").read_text()) or {})
        est = cls(config, Finger.from_metadata(meta["finger"]))
        if config.method == "mlp":
            sd, _ = read_checkpoint(directory)
            arrays = {k: v.numpy() for k, v in sd.items() if not k.startswith("net.")}
        else:
            with np.load(directory / "svm.npz", allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        est.input.config = config_from_dict(FeatureConfig, meta["audio_config"])
        # every array the feature kind's input stored (background power; and |H1|^2 for the drive kinds)
        est.input.load_state({k[len("audio."):]: v for k, v in arrays.items() if k.startswith("audio.")})
        if est.input_dim != meta["input_dim"]:  # noqa: SIM102
            raise ValueError(f"{directory}: features have {est.input_dim} values, model.json says {meta['input_dim']}")
        est.x_norm = Standardizer(arrays["input.mean"], arrays["input.std"])
        if config.servo == "residual":
            est.servo_ref = ServoReference(config.servo_k).load_state(arrays)
        est.y_norm = Standardizer(arrays["target.mean"], arrays["target.std"])
        est.backend = est._make_backend()
        est.backend.load_state(sd if config.method == "mlp" else
                               {k: v for k, v in arrays.items()
                                if not k.split(".")[0] in ("input", "target", "audio", "servo_ref")})
        est.has_force, est.threshold, est.fitted = bool(meta["has_force"]), float(meta["threshold"]), True
        return est

    def __repr__(self) -> str:
        state = f"input_dim={self.input_dim}, threshold={self.threshold:.3f}" if self.fitted else "not fitted"
        return f"ContactEstimator({self.config.method}, {state})"
