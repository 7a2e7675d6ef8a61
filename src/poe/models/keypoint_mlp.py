"""POE-M's key-point predictor: acoustic features -> displacements of the seven markers.

A two-layer MLP (``dim -> 256 -> 21`` by default) on standardised features, predicting
standardised marker displacements (observed minus rest position, mm), trained with an MSE
masked where a marker was hidden.

Microphone dropout (``mic_dropout > 0``): the features are ``n_groups`` equal blocks, one per
microphone. The network then also takes a mask (one input per microphone, 1 = missing); during
training each sample, with probability ``mic_dropout``, loses one microphone chosen at random (its
standardised block set to 0, its mask bit to 1), so the network learns to estimate the shape from
the other five. At inference :meth:`KeypointRegressor.predict` takes the missing microphones
(``dead``); validation (early stopping) always uses all microphones.
"""

from __future__ import annotations

import logging

import numpy as np

from .config import KeypointMLPConfig, TrainConfig
from ..nn.mlp import build_mlp  # re-exported: contact estimation imported it from here
from .inputs import Standardizer

logger = logging.getLogger(__name__)

__all__ = ["build_mlp", "KeypointRegressor"]


class KeypointRegressor:
    """Feature vector (d,) -> key-point displacements (n_keypoints, 3) in mm.

    Parameters
    ----------
    input_dim : int
    n_keypoints : int
    config : KeypointMLPConfig
    """

    def __init__(self, input_dim: int, n_keypoints: int, config: KeypointMLPConfig, *, n_groups: int = 1,
                 mic_dropout: float = 0.0):
        self.input_dim = int(input_dim)
        self.n_keypoints = int(n_keypoints)
        self.config = config
        self.n_groups = int(n_groups)
        self.mic_dropout = float(mic_dropout)
        if self.n_groups < 1 or self.input_dim % self.n_groups:
            raise ValueError(f"n_groups: expected a divisor of input_dim {self.input_dim}, got {n_groups}")
        self.masked = self.mic_dropout > 0
        out = 3 * self.n_keypoints
        net_in = self.input_dim + (self.n_groups if self.masked else 0)
        self.net = build_mlp([net_in, *config.hidden, out], config.dropout)
        self.net.eval()
        self.x_norm = Standardizer(np.zeros(self.input_dim), np.ones(self.input_dim))
        self.y_norm = Standardizer(np.zeros(out), np.ones(out))
        self._device = None

    # -- microphone masks ------------------------------------------------------------------
    def draw_dead(self, n: int, gen):
        """Training microphone dropout: (n, n_groups) float32 CPU tensor, 1 where a sample loses a mic.

        With probability ``mic_dropout`` a sample loses one microphone drawn uniformly (``gen``: a
        seeded CPU ``torch.Generator``); all zeros for a model without dropout (nothing is drawn)."""
        import torch

        dead = torch.zeros((n, self.n_groups))
        if self.masked:
            drop = torch.rand(n, generator=gen) < self.mic_dropout
            mic = torch.randint(0, self.n_groups, (n,), generator=gen)
            dead[drop, mic[drop]] = 1.0
        return dead

    def net_input(self, z, dead):
        """Standardised features (k, d) tensor and missing mics (k, n_groups) float tensor -> net input."""
        import torch

        if not self.masked:
            return z
        keep = 1.0 - dead.repeat_interleave(self.input_dim // self.n_groups, dim=1)
        return torch.cat([z * keep, dead], dim=1)

    def _check_dead(self, dead, k: int) -> np.ndarray:
        if dead is None:
            return np.zeros((k, self.n_groups), np.float32)
        d = np.asarray(dead, bool)
        if d.ndim == 1:
            d = np.broadcast_to(d, (k, d.shape[0]))
        if d.shape != (k, self.n_groups):
            raise ValueError(f"dead: expected shape ({k}, {self.n_groups}) or ({self.n_groups},), got {np.shape(dead)}")
        if d.any() and not self.masked:
            raise ValueError("dead: this key-point model was trained without microphone dropout (poem.mic_dropout=0); "
                             "it cannot leave out microphones")
        return d.astype(np.float32)

    # -- shapes ----------------------------------------------------------------------------
    def _check_x(self, x) -> np.ndarray:
        x = np.asarray(x, np.float32)
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"features: expected shape (k, {self.input_dim}), got {x.shape}")
        return x

    def check_targets(self, disp, vis, n: int, *, require_visible: bool = True):
        """Marker targets as a masked (n, 3 K) float32 array and its (n, 3 K) bool mask.

        ``disp`` (n, K, 3) mm, ``vis`` (n, K) bool; hidden markers' targets are 0 and masked out."""
        disp = np.asarray(disp, np.float32)
        vis = np.asarray(vis, bool)
        if disp.shape != (n, self.n_keypoints, 3):
            raise ValueError(f"displacements: expected shape ({n}, {self.n_keypoints}, 3), got {disp.shape}")
        if vis.shape != (n, self.n_keypoints):
            raise ValueError(f"visible: expected shape ({n}, {self.n_keypoints}), got {vis.shape}")
        if require_visible and not vis.any():
            raise ValueError("visible: no key point is visible; cannot train the key-point model")
        mask = np.repeat(vis, 3, axis=1)
        return np.where(mask, disp.reshape(n, 3 * self.n_keypoints), 0.0).astype(np.float32), mask

    # -- training --------------------------------------------------------------------------
    def fit(self, x, disp, vis, x_val, disp_val, vis_val, train: TrainConfig, *, device=None,
            metrics=None, refit_normalization: bool = True, keep_start: bool = False) -> dict:
        """Fit on (x (n, d), disp (n, 7, 3) mm, vis (n, 7) bool); early-stop on the validation set.

        ``refit_normalization=False`` keeps the current input / target standardisation (fine-tuning
        a network loaded from another run); ``keep_start`` counts the current weights as epoch 0 of
        the early stopping (:func:`~poe.models.loop.train_loop`).

        Returns the :func:`~poe.models.loop.train_loop` summary, plus ``val_rmse_mm`` (the
        root-mean-square error of visible validation markers, per coordinate).
        """
        import torch

        from .loop import resolve_device, train_loop

        x = self._check_x(x)
        xv = self._check_x(x_val)
        y, m = self.check_targets(disp, vis, len(x))
        yv, mv = self.check_targets(disp_val, vis_val, len(xv), require_visible=False)
        if refit_normalization:
            self.x_norm = Standardizer.fit(x)
            self.y_norm = Standardizer.fit(y, mask=m)
        dev = resolve_device(train.device) if device is None else device
        self._device = dev
        self.net.to(dev)
        X = torch.as_tensor(self.x_norm.transform(x), device=dev)
        Y = torch.as_tensor(self.y_norm.transform(y), device=dev)
        M = torch.as_tensor(m, device=dev, dtype=torch.float32)
        XV = torch.as_tensor(self.x_norm.transform(xv), device=dev)
        YV = torch.as_tensor(yv, device=dev)
        MV = torch.as_tensor(mv if mv is not None else np.zeros_like(yv, bool), device=dev, dtype=torch.float32)
        std = torch.as_tensor(self.y_norm.std, device=dev)
        mean = torch.as_tensor(self.y_norm.mean, device=dev)
        gen = torch.Generator().manual_seed(train.seed + 1)  # the dropped microphones (CPU, seeded)
        clean_val = torch.zeros((len(XV), self.n_groups), device=dev)

        def batch_loss(idx):
            idx = idx.to(dev)
            dead = self.draw_dead(len(idx), gen)
            err = (self.net(self.net_input(X[idx], dead.to(dev))) - Y[idx]) ** 2 * M[idx]
            return err.sum() / M[idx].sum().clamp_min(1.0)

        def val_loss():
            if float(MV.sum()) == 0:
                return float("nan")
            with torch.no_grad():
                pred = self.net(self.net_input(XV, clean_val)) * std + mean
                return float((((pred - YV) ** 2) * MV).sum() / MV.sum().clamp_min(1.0))

        info = train_loop(self.net, len(X), batch_loss, val_loss, train, metrics=metrics, desc="poem keypoints",
                          keep_start=keep_start)
        info["val_rmse_mm"] = float(np.sqrt(info["best_val_loss"])) if np.isfinite(info["best_val_loss"]) else None
        self.net.to("cpu")
        self._device = None
        return info

    # -- inference -------------------------------------------------------------------------
    def predict(self, x, dead=None) -> np.ndarray:
        """Displacements (k, n_keypoints, 3) float64 mm for features ``x`` (k, d).

        ``dead`` (k, n_groups) or (n_groups,) bool: microphones to leave out (mic-dropout models only).
        """
        import torch

        z = self.x_norm.transform(self._check_x(x))
        d = self._check_dead(dead, len(z))
        with torch.no_grad():
            out = self.net(self.net_input(torch.as_tensor(z), torch.as_tensor(d))).numpy()
        return self.y_norm.inverse(out).astype(np.float64).reshape(len(z), self.n_keypoints, 3)

    def predict_one(self, x) -> np.ndarray:
        """Fast path for one frame: (d,) features -> (n_keypoints, 3) float64 displacements."""
        return self.predict(np.asarray(x, np.float32).reshape(1, -1))[0]

    # -- checkpoint --------------------------------------------------------------------------
    def state_dict(self, prefix: str = "") -> dict:
        import torch

        sd = {f"{prefix}net.{k}": v.detach().cpu().clone() for k, v in self.net.state_dict().items()}
        for name, norm in (("input", self.x_norm), ("target", self.y_norm)):
            sd[f"{prefix}{name}_mean"] = torch.as_tensor(norm.mean)
            sd[f"{prefix}{name}_std"] = torch.as_tensor(norm.std)
        return sd

    def load_state_dict(self, sd: dict, prefix: str = "") -> None:
        net = {k[len(prefix) + 4:]: v for k, v in sd.items() if k.startswith(f"{prefix}net.")}
        try:
            self.net.load_state_dict(net)
        except RuntimeError as exc:
            raise ValueError(f"checkpoint does not match the key-point MLP (input {self.input_dim}, hidden "
                             f"{self.config.hidden}): {exc}") from exc
        self.x_norm = Standardizer(sd[f"{prefix}input_mean"].numpy(), sd[f"{prefix}input_std"].numpy())
        self.y_norm = Standardizer(sd[f"{prefix}target_mean"].numpy(), sd[f"{prefix}target_std"].numpy())
        self.net.eval()
