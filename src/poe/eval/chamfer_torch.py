"""Differentiable, memory-chunked Chamfer distance in torch (no pytorch3d needed).

Nearest neighbours are found without gradients, ``chunk_size`` points of ``x`` at a
time against all of ``y`` (one ``(batch, chunk, m)`` distance block in memory; the same
block also updates the running nearest ``x`` of every ``y`` point).  The distances of
the chosen pairs are then recomputed with autograd, so the graph holds only
``(batch, n, 3)`` and ``(batch, m, 3)`` tensors: the gradient of ``min_j d(x_i, y_j)`` is
the gradient of ``d(x_i, y_j*)`` at its minimiser, which is exact away from ties.

Batch 32 x 3000 x 3000 float32 with the default budget (2**23 distances per block, 32 MB)
uses blocks of 87 points; forward + backward raised the peak RSS by about 75 MB on CPU
(a dense distance tensor alone would be 1.15 GB) and ran ~4x faster than ``torch.cdist``.
"""

from __future__ import annotations

import torch

__all__ = ["chamfer_distance", "nearest_neighbor_distances", "nearest_neighbor_indices", "CHUNK_ELEMENTS"]

#: Default number of pairwise distances per block (32 MB in float32).
CHUNK_ELEMENTS = 1 << 23


def _as_batch(t, name: str) -> tuple[torch.Tensor, bool]:
    if not isinstance(t, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape (batch, n, 3), got {type(t).__name__}")
    squeeze = t.ndim == 2
    if squeeze:
        t = t.unsqueeze(0)
    if t.ndim != 3 or t.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (batch, n, 3) or (n, 3), got {tuple(t.shape)}")
    if t.shape[1] == 0 or t.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (batch, n, 3) with batch, n >= 1, got {tuple(t.shape)}")
    if not t.is_floating_point():
        raise ValueError(f"{name}: expected a floating point tensor, got {t.dtype}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"{name}: expected finite coordinates (batch, n, 3), got NaN or inf")
    return t, squeeze


def _valid_mask(t: torch.Tensor, lengths, mask, name: str) -> torch.Tensor | None:
    """(batch, n) bool of valid points, or None when all are valid."""
    b, n = t.shape[:2]
    if lengths is not None and mask is not None:
        raise ValueError(f"{name}: give lengths or mask, not both")
    if lengths is not None:
        lengths = torch.as_tensor(lengths, device=t.device)
        if lengths.shape != (b,) or lengths.is_floating_point():
            raise ValueError(f"{name}_lengths: expected an integer tensor of shape ({b},), got {tuple(lengths.shape)} {lengths.dtype}")
        if bool((lengths < 1).any()) or bool((lengths > n).any()):
            raise ValueError(f"{name}_lengths: expected values in [1, {n}] (empty clouds are not allowed), got {lengths.tolist()}")
        return torch.arange(n, device=t.device).unsqueeze(0) < lengths.unsqueeze(1)
    if mask is not None:
        mask = torch.as_tensor(mask, device=t.device)
        if mask.shape != (b, n) or mask.dtype != torch.bool:
            raise ValueError(f"{name}_mask: expected a bool tensor of shape ({b}, {n}), got {tuple(mask.shape)} {mask.dtype}")
        if not bool(mask.any(dim=1).all()):
            raise ValueError(f"{name}_mask: every cloud needs at least one valid point (shape ({b}, {n}))")
        return mask
    return None


def _chunk_points(batch: int, m: int, chunk_size: int | None) -> int:
    if chunk_size is None:
        return max(1, CHUNK_ELEMENTS // max(1, batch * m))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size: expected None or an int >= 1, got {chunk_size!r}")
    return chunk_size


def _sqdist_block(xc: torch.Tensor, y: torch.Tensor, yy: torch.Tensor) -> torch.Tensor:
    """Squared distances (batch, c, m) = |x|^2 + |y|^2 - 2 x.y (no autograd)."""
    d = torch.baddbmm(yy.unsqueeze(1), xc, y.transpose(1, 2), alpha=-2.0)
    d += (xc * xc).sum(-1, keepdim=True)
    return d


def nearest_neighbor_indices(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    x_mask: torch.Tensor | None = None,
    y_mask: torch.Tensor | None = None,
    both: bool = True,
    chunk_size: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Index of the nearest valid ``y`` for every ``x`` point (and vice versa).

    Parameters
    ----------
    x : (batch, n, 3) float tensor
    y : (batch, m, 3) float tensor
    x_mask, y_mask : (batch, n) / (batch, m) bool tensor, optional
        Valid points (None: all).
    both : bool
        Also return the nearest valid ``x`` of every ``y`` point.
    chunk_size : int, optional
        ``x`` points per distance block (default: ``CHUNK_ELEMENTS // (batch * m)``).

    Returns
    -------
    idx_xy : (batch, n) int64
        Invalid ``x`` points get an arbitrary valid index.
    idx_yx : (batch, m) int64 or None
    """
    b, n, _ = x.shape
    m = y.shape[1]
    c = _chunk_points(b, m, chunk_size)
    with torch.no_grad():
        # centre both clouds on y's centre: smaller |x|^2 + |y|^2 - 2 x.y cancellation
        centre = y.detach().mean(dim=1, keepdim=True)
        xs, ys = x.detach() - centre, y.detach() - centre
        yy = (ys * ys).sum(-1)
        if y_mask is not None:
            yy = yy.masked_fill(~y_mask, float("inf"))
        idx_xy = torch.empty((b, n), dtype=torch.long, device=x.device)
        if both:
            best = torch.full((b, m), float("inf"), dtype=x.dtype, device=x.device)
            idx_yx = torch.zeros((b, m), dtype=torch.long, device=x.device)
        for start in range(0, n, c):
            stop = min(n, start + c)
            d = _sqdist_block(xs[:, start:stop], ys, yy)
            idx_xy[:, start:stop] = d.argmin(dim=2)
            if both:
                if x_mask is not None:
                    d.masked_fill_(~x_mask[:, start:stop].unsqueeze(2), float("inf"))
                val, arg = d.min(dim=1)
                better = val < best
                best = torch.where(better, val, best)
                idx_yx = torch.where(better, arg + start, idx_yx)
    return idx_xy, (idx_yx if both else None)


def _pair_distances(a: torch.Tensor, b: torch.Tensor, idx: torch.Tensor, squared: bool) -> torch.Tensor:
    near = torch.gather(b, 1, idx.unsqueeze(-1).expand(-1, -1, 3))
    d2 = ((a - near) ** 2).sum(-1)
    if squared:
        return d2
    # sqrt with a zero (not NaN) gradient at coincident points
    positive = d2 > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, d2, torch.ones_like(d2))), torch.zeros_like(d2))


def nearest_neighbor_distances(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    squared: bool = False,
    y_lengths=None,
    y_mask=None,
    chunk_size: int | None = None,
) -> torch.Tensor:
    """Differentiable distance from every ``x`` point to its nearest valid ``y`` point.

    Parameters
    ----------
    x : (batch, n, 3) float tensor
    y : (batch, m, 3) float tensor
    squared : bool
        Return squared distances (default False).
    y_lengths : (batch,) int tensor, optional
        Only the first ``y_lengths[b]`` points of ``y[b]`` are valid.
    y_mask : (batch, m) bool tensor, optional
        Valid points of ``y`` (instead of ``y_lengths``).

    Returns
    -------
    distances : (batch, n) tensor (``(n,)`` for unbatched ``(n, 3)`` input)
    """
    x, squeeze = _as_batch(x, "x")
    y, _ = _as_batch(y, "y")
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"y: expected shape ({x.shape[0]}, m, 3) to match x's batch, got {tuple(y.shape)}")
    ym = _valid_mask(y, y_lengths, y_mask, "y")
    idx, _ = nearest_neighbor_indices(x, y, y_mask=ym, both=False, chunk_size=chunk_size)
    d = _pair_distances(x, y, idx, squared)
    return d[0] if squeeze else d


def chamfer_distance(
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    x_lengths=None,
    y_lengths=None,
    x_mask=None,
    y_mask=None,
    squared: bool = True,
    bidirectional: bool = True,
    point_reduction: str = "mean",
    reduction: str = "mean",
    chunk_size: int | None = None,
) -> torch.Tensor:
    """Chamfer distance between batched point clouds, differentiable in ``x`` and ``y``.

    Per cloud: ``cham_x = mean_i min_j d(x_i, y_j)`` over valid points, ``d`` squared
    (``squared=True``, the default, as pytorch3d) or Euclidean; ``bidirectional`` adds
    ``cham_y``; ``x -> y`` alone is the paper's UCD with ``x`` the observed cloud and
    ``squared=False``.

    Parameters
    ----------
    x : (batch, n, 3) or (n, 3) float tensor
    y : (batch, m, 3) or (m, 3) float tensor
    x_lengths, y_lengths : (batch,) int tensor, optional
        Ragged clouds: only the first ``lengths[b]`` points of cloud ``b`` count.
    x_mask, y_mask : (batch, n) / (batch, m) bool tensor, optional
        Ragged clouds as masks of valid points (instead of lengths).
    squared : bool
        Squared distances (default True) or Euclidean.
    bidirectional : bool
        ``cham_x + cham_y`` (default) or ``cham_x`` only.
    point_reduction : {"mean", "sum"}
        How each cloud's point distances are reduced.
    reduction : {"mean", "sum", "none"}
        How the batch is reduced; ``"none"`` gives shape ``(batch,)``.
    chunk_size : int, optional
        Points of ``x`` per distance block (default: ``CHUNK_ELEMENTS // (batch * m)``).

    Returns
    -------
    distance : scalar tensor, or (batch,) for ``reduction="none"``
    """
    if point_reduction not in ("mean", "sum"):
        raise ValueError(f"point_reduction: expected 'mean' or 'sum', got {point_reduction!r}")
    if reduction not in ("mean", "sum", "none"):
        raise ValueError(f"reduction: expected 'mean', 'sum' or 'none', got {reduction!r}")
    x, _ = _as_batch(x, "x")
    y, _ = _as_batch(y, "y")
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"y: expected shape ({x.shape[0]}, m, 3) to match x's batch, got {tuple(y.shape)}")
    xm = _valid_mask(x, x_lengths, x_mask, "x")
    ym = _valid_mask(y, y_lengths, y_mask, "y")
    idx_xy, idx_yx = nearest_neighbor_indices(
        x, y, x_mask=xm, y_mask=ym, both=bidirectional, chunk_size=chunk_size
    )
    total = _reduce_points(_pair_distances(x, y, idx_xy, squared), xm, point_reduction)
    if bidirectional:
        total = total + _reduce_points(_pair_distances(y, x, idx_yx, squared), ym, point_reduction)
    if reduction == "mean":
        return total.mean()
    if reduction == "sum":
        return total.sum()
    return total


def _reduce_points(d: torch.Tensor, mask: torch.Tensor | None, how: str) -> torch.Tensor:
    if mask is None:
        return d.mean(dim=1) if how == "mean" else d.sum(dim=1)
    w = mask.to(d.dtype)
    s = (d * w).sum(dim=1)
    return s / w.sum(dim=1) if how == "mean" else s
