"""POE-DeepSoRo: the DeepSoRo encoder-decoder moved from images to audio.

- Encoder: MLP from the standardised feature vector to a 512-d codeword
  (``dim -> 512 -> 512 -> 512``).
- Folding decoder: a fixed prototype cloud (``deepsoro.prototype_points`` points sampled on the
  rest finger's outer surface) goes through a per-point MLP ``3 -> 256 -> 512``, is
  concatenated with the codeword, and a fold MLP ``1024 -> 512 -> 512 -> 3`` outputs the points
  (plus the prototype when ``deepsoro.residual``).
- Loss: squared Chamfer distance in both directions (pytorch3d's default, as the anchors),
  :func:`poe.eval.chamfer_distance`, against ``deepsoro.target_points`` points redrawn from
  each observed cloud at every step; each step folds ``deepsoro.step_points`` prototype points
  (a fresh seeded subset; validation and prediction fold the whole prototype).

The first fold layer is evaluated as ``W_p f(p) + W_c c + b`` (the two halves of the weight
of the concatenated input): identical to the concatenation, but the prototype half is computed
once per batch instead of once per sample.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .base import ShapeModel, read_checkpoint, write_checkpoint
from .inputs import AudioInput, Standardizer, check_indices
from ..nn.mlp import build_mlp
from .surface_samples import SurfaceSamples

logger = logging.getLogger(__name__)

__all__ = ["DeepSoRoNet", "POEDeepSoRo", "prototype_cloud"]


def prototype_cloud(finger, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) float64 seeded area-weighted samples of the rest finger's outer surface (mm)."""
    s = SurfaceSamples(finger.vertices, finger.faces, n, seed=seed, face_mask=finger.outer_face_mask())
    return s.points(finger.vertices)


def _torch_module():
    import torch.nn as nn

    return nn.Module


class DeepSoRoNet(_torch_module()):
    """Encoder + folding decoder (network units: mm / ``scale_mm`` around ``center``).

    Parameters
    ----------
    input_dim : int
    prototype : (P, 3) float
        Prototype cloud in network units.
    config : DeepSoRoConfig
    """

    def __init__(self, input_dim: int, prototype, config):
        import torch

        super().__init__()
        self.input_dim = int(input_dim)
        self.residual = bool(config.residual)
        self.register_buffer("prototype", torch.as_tensor(np.asarray(prototype), dtype=torch.float32))
        self.encoder = build_mlp([self.input_dim, *config.encoder_hidden, config.codeword])
        self.point_mlp = build_mlp([3, *config.point_hidden], final_activation=True)
        self.point_dim = config.point_hidden[-1]
        self.fold = build_mlp([self.point_dim + config.codeword, *config.fold_hidden, 3])

    def decode(self, code, prototype=None):
        """Codewords (B, c) -> clouds (B, P, 3) in network units.

        ``prototype`` (P', 3), network units, folds another prototype (any number of points)
        instead of the training one; the decoder is per point, so it decodes any P'.
        """
        proto = self.prototype if prototype is None else prototype
        first = self.fold[0]
        w_point, w_code = first.weight[:, : self.point_dim], first.weight[:, self.point_dim:]
        pf = self.point_mlp(proto) @ w_point.T  # (P, h)
        cf = code @ w_code.T + first.bias  # (B, h)
        h = pf.unsqueeze(0) + cf.unsqueeze(1)
        out = self.fold[1:](h) if len(self.fold) > 1 else h
        return out + proto if self.residual else out

    def forward(self, z, prototype=None):
        """Standardised features (B, input_dim) -> clouds (B, P, 3) in network units."""
        return self.decode(self.encoder(z), prototype)


class POEDeepSoRo(ShapeModel):
    """POE-DeepSoRo: acoustic features -> point cloud (no mesh, no physics)."""

    kind = "deepsoro"

    def __init__(self, config, finger):
        super().__init__(config, finger)
        self.input = AudioInput(config.features)
        self.x_norm = Standardizer(np.zeros(self.input.dim), np.ones(self.input.dim))
        self._build()

    def _build(self) -> None:
        c = self.config.deepsoro
        proto = prototype_cloud(self.finger, c.prototype_points)
        self.center = np.array([0.0, 0.0, float(proto[:, 2].mean())])
        self.scale = float(c.scale_mm)
        self.net = DeepSoRoNet(self.input.dim, (proto - self.center) / self.scale, c)
        self.net.eval()
        self._prototypes = {}

    def _padded_clouds(self, ds, idx, device):
        import torch

        clouds = ds.clouds(idx)
        lengths = np.array([len(c) for c in clouds])
        pad = np.zeros((len(clouds), int(lengths.max(initial=1)), 3), np.float32)
        for k, c in enumerate(clouds):
            pad[k, : len(c)] = (c - self.center) / self.scale
        return torch.as_tensor(pad, device=device), torch.as_tensor(lengths, device=device)

    def fit(self, ds, fit_indices, val_indices, *, metrics=None) -> dict:
        """Train encoder and decoder with the squared bidirectional Chamfer loss (from
        ``init.from_run``'s weights when set, :mod:`poe.models.transfer`)."""
        import torch

        from ..eval import chamfer_distance
        from .loop import resolve_device, train_loop

        fit_idx, val_idx = check_indices(ds, fit_indices), check_indices(ds, val_indices)
        if len(fit_idx) == 0:
            raise ValueError("fit_indices: expected at least one training sample, got 0")
        self.finger = ds.finger
        self.input.fit(ds)
        self.config.features = self.input.config  # the model's own copy of the config
        torch.manual_seed(self.config.train.seed)  # the initial network depends on train.seed alone
        self._build()
        x, xv = self.input(ds, fit_idx), self.input(ds, val_idx)
        self.x_norm = Standardizer.fit(x)
        init = self.config.init
        if init.from_run is not None:  # fine-tuning: the source's weights (and normalisation), init.freeze
            from .transfer import start_from_run

            start_from_run(self, init)
        dev = resolve_device(self.config.train.device)
        self.net.to(dev)
        X = torch.as_tensor(self.x_norm.transform(x), device=dev)
        XV = torch.as_tensor(self.x_norm.transform(xv), device=dev)
        Y, YL = self._padded_clouds(ds, fit_idx, dev)
        YV, YVL = self._padded_clouds(ds, val_idx, dev) if len(val_idx) else (None, None)
        m = self.config.deepsoro.target_points
        gen = torch.Generator(device=dev).manual_seed(self.config.train.seed)
        proto_gen = torch.Generator().manual_seed(self.config.train.seed + 1)
        n_proto = len(self.net.prototype)
        step = self.config.deepsoro.step_points
        step = n_proto if step == 0 else min(step, n_proto)
        bs = self.config.train.batch_size

        def batch_loss(idx):
            idx = idx.to(dev)
            pick = (torch.rand(len(idx), m, generator=gen, device=dev) * YL[idx, None]).long()
            target = torch.gather(Y[idx], 1, pick[..., None].expand(-1, -1, 3))
            proto = None
            if step < n_proto:  # a fresh subset of the prototype, folded for the whole batch
                proto = self.net.prototype[torch.randperm(n_proto, generator=proto_gen)[:step].to(dev)]
            return chamfer_distance(self.net(X[idx], proto), target, squared=True, bidirectional=True)

        def val_loss():
            if YV is None:
                return float("nan")
            total = 0.0
            with torch.no_grad():
                for s in range(0, len(XV), bs):
                    pred = self.net(XV[s: s + bs])
                    total += float(chamfer_distance(pred, YV[s: s + bs], y_lengths=YVL[s: s + bs], squared=True,
                                                    bidirectional=True, reduction="sum"))
            return total / len(XV) * self.scale**2  # mm^2

        info = train_loop(self.net, len(X), batch_loss, val_loss, self.config.train, metrics=metrics,
                          desc="deepsoro", keep_start=init.from_run is not None and init.keep_start)
        info["loss"] = "squared bidirectional chamfer (train: network units; val: mm^2)"
        if init.from_run is not None:
            info["init_from_run"], info["init_freeze"] = str(init.from_run), init.freeze
        self.net.to("cpu")
        self.fitted = True
        return info

    def prototype_of(self, n_points: int | None):
        """The prototype (P, 3) in network units: the training one, or ``n_points`` seeded samples of
        the rest outer surface drawn the same way (seed 0)."""
        import torch

        if n_points is None or n_points == self.config.deepsoro.prototype_points:
            return self.net.prototype
        if n_points not in self._prototypes:
            proto = (prototype_cloud(self.finger, n_points) - self.center) / self.scale
            self._prototypes[n_points] = torch.as_tensor(proto, dtype=torch.float32)
        return self._prototypes[n_points]

    def _predict(self, x, n_points, batch_size: int = 64):
        import torch

        z = self.x_norm.transform(x)
        proto = self.prototype_of(n_points)
        out = []
        with torch.no_grad():
            for s in range(0, len(z), batch_size):
                pred = self.net(torch.as_tensor(z[s: s + batch_size]), proto).numpy().astype(np.float64)
                out.extend(p * self.scale + self.center for p in pred)
        return out

    # -- checkpoint --------------------------------------------------------------------------
    def _save_weights(self, directory: Path) -> None:
        import torch

        sd = {f"net.{k}": v.detach().cpu().clone() for k, v in self.net.state_dict().items()}
        sd["input_mean"] = torch.as_tensor(self.x_norm.mean)
        sd["input_std"] = torch.as_tensor(self.x_norm.std)
        sd.update({k: torch.as_tensor(v) for k, v in self.input.state().items()})
        write_checkpoint(directory, sd)

    def _load_weights(self, directory: Path) -> None:
        sd, path = read_checkpoint(directory)
        self.input = AudioInput(self.config.features)
        self.input.load_state(sd)
        self._build()
        try:
            self.net.load_state_dict({k[4:]: v for k, v in sd.items() if k.startswith("net.")})
        except RuntimeError as exc:
            raise ValueError(f"{path}: does not match the configured POE-DeepSoRo network: {exc}") from exc
        self.x_norm = Standardizer(sd["input_mean"].numpy(), sd["input_std"].numpy())
        self.net.eval()
