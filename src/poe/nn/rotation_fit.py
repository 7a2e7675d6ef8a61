"""Differentiable rotation fit ``R = argmax_{R in SO(3)} trace(R^T M)`` (the polar factor) in torch,
used by :class:`poe.nn.arap_layer.ARAPLayer`'s local step.

The forward fit is computed on CPU by :class:`poe.arap.polar.RotationFitter` (the solver's own closed
form; ``torch.linalg.svd`` of 62k 3x3 matrices took ~140 ms here against its ~13 ms) and on other
devices by a batched SVD. The backward pass differentiates ``M = R H`` (``H = R^T M`` symmetric)
implicitly: ``R^T dR = [w]_x`` with ``(tr(H) I - H) w = vex(R^T dM)``, whose matrix has the
eigenvalues ``s_i + s_j`` of pairs of (signed) singular values. It stays finite at repeated singular
values (where the SVD's own gradient divides by ``s_i - s_j``) and is singular only where the
rotation fit is not unique (``s_i + s_j = 0``); there its determinant is clamped.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.autograd.function import once_differentiable

from ..arap.polar import RotationFitter

__all__ = ["polar_rotation", "RotationFit", "ClosedFormFit", "fit_svd", "ROTATION_FITS"]

ROTATION_FITS = ("auto", "closed_form", "svd")
# relative clamp of det(tr(H) I - H) = (a + b)(a + c)(b + c) in the rotation-fit gradient
_DET_MIN = 1e-15


def _soa(X: torch.Tensor) -> torch.Tensor:
    """``(3, 3, N)`` contiguous copy of ``(..., 3, 3)`` (whole-array products of many 3x3 matrices
    are much faster elementwise in this layout than as a batched matmul)."""
    return X.reshape(-1, 9).t().contiguous().view(3, 3, -1)


def _polar_backward(M: torch.Tensor, R: torch.Tensor, gR: torch.Tensor) -> torch.Tensor:
    """Gradient w.r.t. ``M (..., 3, 3)`` of the rotation fit ``R`` given ``dL/dR``.

    ``R^T dR = [w]_x`` with ``T w = vex(R^T dM)``, ``T = tr(H) I - H``, ``H = R^T M``, so
    ``dL/dM = R [T^{-1} vex(R^T dL/dR)]_x`` (``vex(X) = (X32 - X23, X13 - X31, X21 - X12)``;
    ``T`` is symmetric, its inverse taken by cofactors).
    """
    Ms, Rs, Gs = _soa(M), _soa(R), _soa(gR)

    def dot(A, i, j):  # (R^T A)[i, j] = sum_k R[k, i] A[k, j], an (N,) row
        return Rs[0, i] * A[0, j] + Rs[1, i] * A[1, j] + Rs[2, i] * A[2, j]

    h00, h11, h22 = dot(Ms, 0, 0), dot(Ms, 1, 1), dot(Ms, 2, 2)
    tr = h00 + h11 + h22
    t00, t11, t22 = tr - h00, tr - h11, tr - h22
    t01 = -0.5 * (dot(Ms, 0, 1) + dot(Ms, 1, 0))
    t02 = -0.5 * (dot(Ms, 0, 2) + dot(Ms, 2, 0))
    t12 = -0.5 * (dot(Ms, 1, 2) + dot(Ms, 2, 1))
    a00, a11, a22 = t11 * t22 - t12 * t12, t00 * t22 - t02 * t02, t00 * t11 - t01 * t01
    a01, a02, a12 = t02 * t12 - t01 * t22, t01 * t12 - t02 * t11, t01 * t02 - t00 * t12
    det = t00 * a00 + t01 * a01 + t02 * a02  # (a + b)(a + c)(b + c) >= 0 for signed singular values
    scale = 0.5 * tr  # a + b + c
    det = torch.maximum(det, _DET_MIN * scale ** 3 + torch.finfo(M.dtype).tiny)
    v0, v1, v2 = dot(Gs, 2, 1) - dot(Gs, 1, 2), dot(Gs, 0, 2) - dot(Gs, 2, 0), dot(Gs, 1, 0) - dot(Gs, 0, 1)
    inv = 1.0 / det
    g0 = (a00 * v0 + a01 * v1 + a02 * v2) * inv
    g1 = (a01 * v0 + a11 * v1 + a12 * v2) * inv
    g2 = (a02 * v0 + a12 * v1 + a22 * v2) * inv
    c0, c1, c2 = Rs[:, 0], Rs[:, 1], Rs[:, 2]  # columns of R, (3, N) each
    out = torch.stack([g2 * c1 - g1 * c2, g0 * c2 - g2 * c0, g1 * c0 - g0 * c1], 1)  # R [g]_x, (3, 3, N)
    return out.permute(2, 0, 1).reshape(M.shape)


def fit_svd(M: torch.Tensor) -> torch.Tensor:
    """The rotation fit of ``M (..., 3, 3)`` by ``torch.linalg.svd`` (any device; no gradient of its own)."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.sign(torch.linalg.det(U @ Vh))
    d = torch.where(d == 0, torch.ones_like(d), d)
    U = torch.cat([U[..., :2], U[..., 2:] * d[..., None, None]], -1)
    return U @ Vh


class ClosedFormFit:
    """poe.arap's closed-form rotation fit on CPU tensors ``(..., 3, 3)`` (one fitter per size)."""

    def __init__(self):
        self._fitters: dict[int, RotationFitter] = {}

    def __call__(self, M: torch.Tensor) -> torch.Tensor:
        shape = M.shape
        Mn = M.detach().reshape(-1, 3, 3).to("cpu", torch.float64).numpy()
        N = Mn.shape[0]
        fitter = self._fitters.get(N)
        if fitter is None:
            fitter = self._fitters[N] = RotationFitter(N)
        R = fitter.fit(Mn.transpose(1, 2, 0), out=np.empty((3, 3, N)))
        return torch.from_numpy(np.ascontiguousarray(R.transpose(2, 0, 1))).to(M.device, M.dtype).reshape(shape)


class RotationFit(torch.autograd.Function):
    """``RotationFit.apply(M, fit)``: ``fit(M)`` (:class:`ClosedFormFit` or :func:`fit_svd`) forward, the
    implicit polar gradient backward."""

    @staticmethod
    def forward(ctx, M, fit):
        R = fit(M)
        ctx.save_for_backward(M, R)
        return R

    @staticmethod
    @once_differentiable
    def backward(ctx, gR):
        M, R = ctx.saved_tensors
        return _polar_backward(M, R, gR), None


def polar_rotation(M: torch.Tensor, *, method: str = "auto") -> torch.Tensor:
    """Differentiable best-fit rotations ``argmax_{R in SO(3)} trace(R^T M)``.

    Parameters
    ----------
    M : (..., 3, 3) float tensor
    method : {"auto", "closed_form", "svd"}
        Forward computation: ``"closed_form"`` (:class:`poe.arap.polar.RotationFitter`, CPU),
        ``"svd"`` (``torch.linalg.svd``, any device); ``"auto"``: closed form on CPU, else SVD.
        The gradient is the same implicit formula for both (finite at repeated singular values).

    Returns
    -------
    R : (..., 3, 3) tensor, rotations (det +1), the identity for a zero matrix.
    """
    if not isinstance(M, torch.Tensor):
        raise TypeError(f"M: expected a torch.Tensor of shape (..., 3, 3), got {type(M).__name__}")
    if M.ndim < 2 or tuple(M.shape[-2:]) != (3, 3):
        raise ValueError(f"M: expected shape (..., 3, 3), got {tuple(M.shape)}")
    if method not in ROTATION_FITS:
        raise ValueError(f"method: expected one of {ROTATION_FITS}, got {method!r}")
    if method == "auto":
        method = "closed_form" if M.device.type == "cpu" else "svd"
    return RotationFit.apply(M, ClosedFormFit() if method == "closed_form" else fit_svd)
