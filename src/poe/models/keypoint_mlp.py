"""POE-M's key-point predictor: acoustic features -> displacements of the seven markers.

A two-layer MLP (``dim -> 256 -> 21`` by default) on standardised features, predicting
standardised marker displacements (observed minus rest position, mm), trained with an MSE
masked where a marker was hidden.
"""

from __future__ import annotations

import logging

import numpy as np

from .config import KeypointMLPConfig, TrainConfig
from .inputs import Standardizer

logger = logging.getLogger(__name__)

__all__ = ["build_mlp", "KeypointRegressor"]


def build_mlp(widths, dropout: float = 0.0, *, final_activation: bool = False):
    """``torch.nn.Sequential`` of Linear layers ``widths[0] -> ... -> widths[-1]`` with ReLU between."""
    import torch.nn as nn

    layers = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(widths) - 2 or final_activation:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class KeypointRegressor:
    """Feature vector (d,) -> key-point displacements (n_keypoints, 3) in mm.

    Parameters
    ----------
    input_dim : int
    n_keypoints : int
    config : KeypointMLPConfig
    """

    def __init__(self, input_dim: int, n_keypoints: int, config: KeypointMLPConfig):
        self.input_dim = int(input_dim)
        self.n_keypoints = int(n_keypoints)
        self.config = config
        out = 3 * self.n_keypoints
        self.net = build_mlp([self.input_dim, *config.hidden, out], config.dropout)
        self.net.eval()
        self.x_norm = Standardizer(np.zeros(self.input_dim), np.ones(self.input_dim))
        self.y_norm = Standardizer(np.zeros(out), np.ones(out))
        self._device = None

    # -- shapes ----------------------------------------------------------------------------
    def _check_x(self, x) -> np.ndarray:
        x = np.asarray(x, np.float32)
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"features: expected shape (k, {self.input_dim}), got {x.shape}")
        return x

    def _check_targets(self, disp, vis, n: int, *, require_visible: bool = True):
        disp = np.asarray(disp, np.float32)
        vis = np.asarray(vis, bool)
        if disp.shape != (n, self.n_keypoints, 3):
            raise ValueError(f"displacements: expected shape ({n}, {self.n_keypoints}, 3), got {disp.shape}")
        if vis.shape != (n, self.n_keypoints):
            raise ValueError(f"visible: expected shape ({n}, {self.n_keypoints}), got {vis.shape}")
        if require_visible and not vis.any():
            raise ValueError("visible: no key point is visible; cannot train the key-point model")
        mask = np.repeat(vis, 3, axis=1)
        return np.where(mask, disp.reshape(n, -1), 0.0).astype(np.float32), mask

    # -- training --------------------------------------------------------------------------
    def fit(self, x, disp, vis, x_val, disp_val, vis_val, train: TrainConfig, *, device=None,
            metrics=None) -> dict:
        """Fit on (x (n, d), disp (n, 7, 3) mm, vis (n, 7) bool); early-stop on the validation set.

        Returns the :func:`~poe.models.train.train_loop` summary, plus ``val_rmse_mm`` (the
        root-mean-square error of visible validation markers, per coordinate).
        """
        import torch

        from .train import resolve_device, train_loop

        x = self._check_x(x)
        xv = self._check_x(x_val)
        y, m = self._check_targets(disp, vis, len(x))
        yv, mv = self._check_targets(disp_val, vis_val, len(xv), require_visible=False)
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

        def batch_loss(idx):
            idx = idx.to(dev)
            err = (self.net(X[idx]) - Y[idx]) ** 2 * M[idx]
            return err.sum() / M[idx].sum().clamp_min(1.0)

        def val_loss():
            if float(MV.sum()) == 0:
                return float("nan")
            with torch.no_grad():
                pred = self.net(XV) * std + mean
                return float((((pred - YV) ** 2) * MV).sum() / MV.sum().clamp_min(1.0))

        info = train_loop(self.net, len(X), batch_loss, val_loss, train, metrics=metrics, desc="poem keypoints")
        info["val_rmse_mm"] = float(np.sqrt(info["best_val_loss"])) if np.isfinite(info["best_val_loss"]) else None
        self.net.to("cpu")
        self._device = None
        return info

    # -- inference -------------------------------------------------------------------------
    def predict(self, x) -> np.ndarray:
        """Displacements (k, n_keypoints, 3) float64 mm for features ``x`` (k, d)."""
        import torch

        z = self.x_norm.transform(self._check_x(x))
        with torch.no_grad():
            out = self.net(torch.as_tensor(z)).numpy()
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
