"""A small causal sequence model over feature frames: the last ``K`` short-window feature vectors ->
the key points at the newest sample (issue 27, optional part; docs/moving_twin.md).

::

    frames (K, d), oldest first --depthwise causal conv (kernel K, one FIR per feature)--> (d,)
                               --MLP d -> hidden -> 3 n_kp--> standardised key-point displacements

The temporal filter is a per-feature learned FIR over the window's own hop grid (``K`` frames =
``K x hop`` of history), initialised to pass the newest frame only, so the model starts as a plain
per-window regressor and learns how much of the history to use (and with which sign: it can
extrapolate motion). Causal by construction: an estimate at frame ``j`` sees frames ``j-K+1..j``.
Trained with the masked MSE of POE-M's key-point regressor (hidden markers ignored), Adam, a fixed
number of epochs, seeded.
"""

from __future__ import annotations

import logging

import numpy as np

from .inputs import Standardizer

logger = logging.getLogger(__name__)

__all__ = ["CausalKeypointModel", "frame_sequences"]


def frame_sequences(X: np.ndarray, k: int) -> np.ndarray:
    """(n, k, d) causal sequences of the rows of ``X`` (n, d): row ``j`` -> rows ``j-k+1..j`` (the
    first rows repeat row 0 where there is no history)."""
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"X: expected shape (n, d), got {X.shape}")
    idx = np.maximum(np.arange(len(X))[:, None] + np.arange(-k + 1, 1)[None, :], 0)
    return X[idx]


class CausalKeypointModel:
    """Key points (n_kp, 3) mm from the last ``n_frames`` feature frames (d,) of a stream.

    Parameters
    ----------
    input_dim, n_keypoints, n_frames : int
    hidden : int
    rest : (n_kp, 3) float
        Rest positions of the key points (mm); the model predicts displacements from them.
    """

    def __init__(self, input_dim: int, n_keypoints: int, n_frames: int, rest, hidden: int = 256, seed: int = 0):
        import torch

        if n_frames < 1:
            raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
        torch.manual_seed(seed)
        self.d, self.n_kp, self.k = int(input_dim), int(n_keypoints), int(n_frames)
        self.rest = np.asarray(rest, np.float64).reshape(self.n_kp, 3)
        self.fir = torch.nn.Conv1d(self.d, self.d, self.k, groups=self.d, bias=False)
        with torch.no_grad():
            self.fir.weight.zero_()
            self.fir.weight[:, 0, -1] = 1.0            # start: the newest frame only
        self.mlp = torch.nn.Sequential(torch.nn.Linear(self.d, hidden), torch.nn.ReLU(),
                                       torch.nn.Linear(hidden, 3 * self.n_kp))
        self.x_norm = Standardizer(np.zeros(self.d), np.ones(self.d))
        self.y_norm = Standardizer(np.zeros(3 * self.n_kp), np.ones(3 * self.n_kp))
        self.seed = seed

    def _forward(self, z):
        # z: (B, K, d) -> conv over K: (B, d, K) -> (B, d, 1)
        return self.mlp(self.fir(z.transpose(1, 2))[..., 0])

    def fit(self, seqs: np.ndarray, keypoints: np.ndarray, visible: np.ndarray, *, epochs: int = 150,
            lr: float = 1e-3, batch_size: int = 64, weight_decay: float = 1e-5) -> "CausalKeypointModel":
        """Train on ``seqs`` (N, K, d) with observed key points (N, n_kp, 3) mm and ``visible`` (N, n_kp)."""
        import torch

        seqs = np.asarray(seqs, np.float64)
        if seqs.shape[1:] != (self.k, self.d):
            raise ValueError(f"seqs: expected shape (N, {self.k}, {self.d}), got {seqs.shape}")
        disp = (np.asarray(keypoints, np.float64) - self.rest[None]).reshape(len(seqs), -1)
        mask = np.repeat(np.asarray(visible, bool), 3, axis=1) & np.isfinite(disp)
        flat = seqs.reshape(-1, self.d)
        self.x_norm = Standardizer.fit(flat)
        self.y_norm = Standardizer.fit(np.nan_to_num(disp), mask=mask)
        z = torch.as_tensor(self.x_norm.transform(flat).reshape(seqs.shape), dtype=torch.float32)
        y = torch.as_tensor(np.nan_to_num(self.y_norm.transform(np.nan_to_num(disp))), dtype=torch.float32)
        m = torch.as_tensor(mask, dtype=torch.float32)
        params = list(self.fir.parameters()) + list(self.mlp.parameters())
        opt = torch.optim.Adam(params, lr=lr, weight_decay=weight_decay)
        gen = torch.Generator().manual_seed(self.seed)
        for _ in range(int(epochs)):
            perm = torch.randperm(len(z), generator=gen)
            for s in range(0, len(z), batch_size):
                b = perm[s:s + batch_size]
                loss = (((self._forward(z[b]) - y[b]) ** 2) * m[b]).sum() / m[b].sum().clamp(min=1.0)
                opt.zero_grad()
                loss.backward()
                opt.step()
        return self

    def predict(self, seqs: np.ndarray) -> np.ndarray:
        """Key points (N, n_kp, 3) float64 mm of sequences (N, K, d)."""
        import torch

        seqs = np.asarray(seqs, np.float64)
        z = torch.as_tensor(self.x_norm.transform(seqs.reshape(-1, self.d)).reshape(seqs.shape), dtype=torch.float32)
        with torch.no_grad():
            out = self._forward(z).numpy().astype(np.float64)
        return self.rest[None] + self.y_norm.inverse(out).reshape(len(seqs), self.n_kp, 3)
