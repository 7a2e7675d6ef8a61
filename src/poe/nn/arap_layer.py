"""Differentiable smoothed-rotation ARAP in torch: :class:`ARAPLayer`.

The layer runs exactly the local/global iterations of :class:`poe.arap.SmoothedARAP` without
Anderson acceleration (``solve(..., anderson=0, tol=0, warm_start=False)``): the same clamped
cotangent weights, rotation-coupling weights, operators and factorisation (the public
``operators``, ``local_operator``, ``L_fh`` and ``solve_free`` of a :class:`~poe.arap.SmoothedARAP`
made at construction; parts of the mesh without a handle stay at rest, as there), the
same start (rest pose with the handles placed, a plain rotation fit, then one smoothing step when
``lam > 0``) and the same majorised smoothed rotation fit. Every step is a torch operation, so
the deformed vertices are differentiable with respect to the handle positions.

Two custom autograd functions carry the work:

* the global step solves ``L_ff P_f = B_f R - L_fh P_h`` with one factorisation of the
  symmetric positive definite free-vertex Laplacian made at construction; the backward pass is the
  same solve (``L_ff`` is symmetric). On CPU it is LAPACK's banded Cholesky in the solver's
  bandwidth order where that is small (the finger envelope; the layer solves for 3B columns at
  once, where SuperLU is several times slower), else the solver's own ``solve_free``; on CUDA a
  dense torch Cholesky factor on the device (``solver=`` chooses);
* the rotation fit ``R = argmax_{R in SO(3)} trace(R^T M)`` (the polar factor), with its implicit
  gradient: :mod:`poe.nn.rotation_fit` (:func:`polar_rotation`, exported here too).
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import scipy.sparse as sp
import torch
from torch.autograd.function import once_differentiable

from ..arap import SmoothedARAP
from ..arap.linalg import factorize
from .rotation_fit import ROTATION_FITS, ClosedFormFit, RotationFit, fit_svd, polar_rotation

logger = logging.getLogger(__name__)

__all__ = ["ARAPLayer", "polar_rotation"]

_SOLVERS = ("auto", "scipy", "banded", "dense")
# "auto" on CPU: LAPACK's banded Cholesky when its factorisation (about nf * bandwidth^2 flops) is
# small. Its solve is linear in the number of right-hand sides, SuperLU's much slower per column:
# on the finger envelope with 96 columns (B = 32) banded took 9-13 ms, SuperLU 12-30 ms here (best
# of 10, four runs on the shared 2-core machine).
_BANDED_MAX_FLOPS = 3e7


# ---------------------------------------------------------------------- autograd functions
class _SparseMatmul(torch.autograd.Function):
    """``A @ x`` for a constant sparse ``A``; backward ``A^T @ g`` with a precomputed ``A^T``."""

    @staticmethod
    def forward(ctx, x, A, At):
        ctx.At = At
        return A @ x

    @staticmethod
    @once_differentiable
    def backward(ctx, g):
        return ctx.At @ g, None, None


class _SymmetricSolve(torch.autograd.Function):
    """``L^{-1} b`` for the constant SPD ``L`` behind ``solve``; backward: the same solve."""

    @staticmethod
    def forward(ctx, b, solve):
        ctx.solve = solve
        return solve(b)

    @staticmethod
    @once_differentiable
    def backward(ctx, g):
        return ctx.solve(g.contiguous()), None


# ---------------------------------------------------------------------- helpers
def _torch_csr(A: sp.spmatrix, dtype, device) -> torch.Tensor:
    A = sp.csr_matrix(A)
    A.sort_indices()
    with warnings.catch_warnings():  # "sparse CSR support is in beta"
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(torch.from_numpy(A.indptr.astype(np.int64)),
                                       torch.from_numpy(A.indices.astype(np.int64)),
                                       torch.from_numpy(A.data.astype(np.float64)), size=A.shape).to(device, dtype)


def _resolve_device(device) -> torch.device:
    if device is None:
        return torch.device("cpu")
    if not isinstance(device, (str, torch.device)):
        raise TypeError(f"device: expected None, a str or a torch.device, got {type(device).__name__}")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {str(device)!r} requested but CUDA is not available "
                         "(torch.cuda.is_available() is False: a CPU-only torch build or no GPU); use device='cpu'")
    return dev


class ARAPLayer(torch.nn.Module):
    """Smoothed-rotation ARAP as a differentiable torch layer (no learnable parameters).

    Built once for a mesh and a handle set; :meth:`forward` maps handle positions ``(B, h, 3)`` to
    deformed vertices ``(B, n, 3)`` after ``iters`` local/global iterations from the rest pose, the
    same numbers as ``poe.arap.SmoothedARAP(vertices, faces, handle_ids, lam=lam).solve(targets,
    max_iters=iters, tol=0, anderson=0, warm_start=False)`` for every frame.

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions.
    faces : (m, 3) int
    handle_ids : (h,) int
        Distinct prescribed vertices (validated by :class:`poe.arap.SmoothedARAP`).
    lam : float
        Smoothing weight (``0``: plain ARAP).
    iters : int
        Local/global iterations (global solves) per forward, ``>= 1``. Default 5, meant for a
        start at a converged solution (``initial``, ``initial_rotations``): the forward is then
        exact and the gradient's cosine with the converged one about 0.92 (0.94 at 10 iterations,
        for twice the cost). From the rest pose plain iterations converge slowly: 5 leave bent
        finger meshes about 0.9 mm (mean) from converged; see docs/arap_layer.md.
    device : None, str or torch.device
        Where the layer computes (None: CPU). ``"cuda"`` without CUDA raises ``ValueError``.
    dtype : torch.float64 or torch.float32
        Dtype of the computation and of the output.
    rotation_weights : {"valence", "cotangent", "uniform"}
        As in :class:`poe.arap.SmoothedARAP`.
    solver : {"auto", "scipy", "banded", "dense"}
        Factorisation of the free-vertex system: the solver's (``"scipy"``:
        ``SmoothedARAP.solve_free``), LAPACK's banded Cholesky in the solver's bandwidth order
        (``"banded"``, :func:`poe.arap.linalg.factorize`), both on the CPU (right-hand sides copied
        there and back), or a dense torch Cholesky factor on ``device``; ``"auto"``: banded on
        CPU where its factorisation is small (the finger envelope), else scipy; dense elsewhere.
    rotation_fit : {"auto", "closed_form", "svd"}
        Forward rotation fit (see :func:`polar_rotation`).

    Attributes
    ----------
    reference : poe.arap.SmoothedARAP
        The numpy solver the weights come from (its ``solve`` with the arguments above is the
        oracle of the tests).
    n, n_handles, iters, lam, device, dtype
    """

    def __init__(self, vertices, faces, handle_ids, *, lam: float = 5e-4, iters: int = 5, device=None,
                 dtype: torch.dtype = torch.float64, rotation_weights: str = "valence", solver: str = "auto",
                 rotation_fit: str = "auto"):
        super().__init__()
        if isinstance(iters, bool) or not isinstance(iters, (int, np.integer)):
            raise TypeError(f"iters: expected an int >= 1, got {type(iters).__name__}")
        if iters < 1:
            raise ValueError(f"iters: expected an int >= 1, got {iters}")
        if not isinstance(dtype, torch.dtype):
            raise TypeError(f"dtype: expected torch.float64 or torch.float32, got {type(dtype).__name__}")
        if dtype not in (torch.float64, torch.float32):
            raise ValueError(f"dtype: expected torch.float64 or torch.float32, got {dtype}")
        if solver not in _SOLVERS:
            raise ValueError(f"solver: expected one of {_SOLVERS}, got {solver!r}")
        if rotation_fit not in ROTATION_FITS:
            raise ValueError(f"rotation_fit: expected one of {ROTATION_FITS}, got {rotation_fit!r}")
        dev = _resolve_device(device)
        ref = SmoothedARAP(vertices, faces, handle_ids, lam=lam, rotation_weights=rotation_weights)
        self.reference = ref
        self.n, self.n_handles, self.iters, self.lam = ref.n, len(ref.handle_ids), int(iters), ref.lam
        self.device, self.dtype = dev, dtype
        # the solver's own operators, vertex order [free (bandwidth order), handles, unconstrained]
        ops, n = ref.operators, ref.n
        nf = self.nf = ops.nf
        Q = ref.local_operator[:, n:].tocsc()[:n, :n]  # G = [K | I_3 (x) Q]
        self._mats = {name: (_torch_csr(A, dtype, dev), _torch_csr(A.T, dtype, dev))
                      for name, A in (("K", ops.K), ("Q", Q), ("B_f", ops.B[:nf]), ("L_fh", ref.L_fh))}
        self._rest_free = torch.as_tensor(ops.rest[:nf], dtype=dtype, device=dev)
        # parts without a handle stay at rest (after the handles in the fixed rows)
        self._pinned = torch.as_tensor(ops.rest[nf + self.n_handles:], dtype=dtype, device=dev)
        self._iperm = torch.as_tensor(ops.iperm, device=dev)
        self._perm_all = torch.as_tensor(ops.perm, device=dev)
        self._perm_free = self._perm_all[:nf]
        self._solve, self.solver = self._make_solve(ref, solver, dev, dtype)
        fit = rotation_fit if rotation_fit != "auto" else ("closed_form" if dev.type == "cpu" else "svd")
        self.rotation_fit = fit
        self._fit = ClosedFormFit() if fit == "closed_form" else fit_svd
        logger.debug("ARAPLayer: n=%d, free=%d, handles=%d, lam=%g, iters=%d, solver=%s, fit=%s, device=%s",
                     n, nf, self.n_handles, self.lam, self.iters, self.solver, fit, dev)

    @staticmethod
    def _make_solve(ref: SmoothedARAP, kind: str, dev, dtype):
        nf = ref.operators.nf
        perm = ref.operators.perm[:nf]  # free vertices in the solver's bandwidth order
        L_ff = ref.L[perm][:, perm].tocoo()
        if kind == "auto":
            bandwidth = int(np.abs(L_ff.row - L_ff.col).max()) if L_ff.nnz else 0
            kind = "dense" if dev.type != "cpu" else ("banded" if nf * bandwidth ** 2 <= _BANDED_MAX_FLOPS else "scipy")
        if nf == 0:
            return (lambda b: b.new_zeros(b.shape)), kind
        if kind == "dense":
            C = torch.linalg.cholesky(torch.as_tensor(L_ff.toarray(), dtype=torch.float64, device=dev)).to(dtype)
            return (lambda b: torch.cholesky_solve(b, C)), "dense"
        if kind == "banded":
            np_solve, name = factorize(L_ff.tocsc(), "banded")
        else:
            np_solve, name = ref.solve_free, ref.factorization  # the solver's own factorisation

        def solve(b: torch.Tensor) -> torch.Tensor:
            x = np_solve(b.detach().to("cpu", torch.float64).numpy())
            return torch.from_numpy(np.ascontiguousarray(x).reshape(b.shape)).to(b.device, b.dtype)

        return solve, f"scipy-{name}"

    # ------------------------------------------------------------------ pieces (batch-first tensors)
    def _mm(self, name: str, x: torch.Tensor) -> torch.Tensor:
        A, At = self._mats[name]
        return _SparseMatmul.apply(x, A, At)

    def _covariances(self, P: torch.Tensor) -> torch.Tensor:
        """``S_k^T (B, n, 3, 3)`` of positions ``P (B, n, 3)`` (solver order)."""
        Bt, n = P.shape[0], self.n
        KP = self._mm("K", P.transpose(0, 1).reshape(n, Bt * 3))  # [b * n + k, (beta, a)]
        return KP.view(3, n, Bt, 3).permute(2, 1, 3, 0)

    def _coupled(self, R: torch.Tensor) -> torch.Tensor:
        """``sum_l Q_kl R_l (B, n, 3, 3)``."""
        Bt, n = R.shape[0], self.n
        return self._mm("Q", R.transpose(0, 1).reshape(n, Bt * 9)).view(n, Bt, 3, 3).transpose(0, 1)

    def _fit_rotations(self, M: torch.Tensor) -> torch.Tensor:
        return RotationFit.apply(M, self._fit)

    def _check(self, handle_positions) -> torch.Tensor:
        h = self.n_handles
        if not isinstance(handle_positions, torch.Tensor):
            raise TypeError(f"handle_positions: expected a torch.Tensor of shape (B, {h}, 3), "
                            f"got {type(handle_positions).__name__}")
        x = handle_positions
        if x.ndim != 3 or x.shape[1] != h or x.shape[2] != 3 or x.shape[0] < 1:
            raise ValueError(f"handle_positions: expected shape (B, {h}, 3) with B >= 1 (one row per handle id), "
                             f"got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise TypeError(f"handle_positions: expected a floating point tensor of shape (B, {h}, 3), got {x.dtype}")
        if x.device != self.device:
            raise ValueError(f"handle_positions: on {x.device}, but the layer computes on {self.device} "
                             f"(build it with device={str(x.device)!r} or move the input)")
        if not bool(torch.isfinite(x).all()):
            bad = torch.nonzero(~torch.isfinite(x).all(dim=2))[:5].tolist()
            raise ValueError(f"handle_positions: expected finite values (B, {h}, 3), got NaN or inf at "
                             f"(frame, handle) {bad}")
        return x.to(self.dtype)

    def _check_initial(self, initial, Bt: int) -> torch.Tensor:
        n = self.n
        if not isinstance(initial, torch.Tensor):
            raise TypeError(f"initial: expected None or a torch.Tensor of shape ({Bt}, {n}, 3), "
                            f"got {type(initial).__name__}")
        x = initial.unsqueeze(0).expand(Bt, n, 3) if initial.ndim == 2 and initial.shape == (n, 3) else initial
        if x.shape != (Bt, n, 3):
            raise ValueError(f"initial: expected shape ({Bt}, {n}, 3) or ({n}, 3), got {tuple(initial.shape)}")
        if not x.is_floating_point():
            raise TypeError(f"initial: expected a floating point tensor, got {x.dtype}")
        if x.device != self.device:
            raise ValueError(f"initial: on {x.device}, but the layer computes on {self.device}")
        if not bool(torch.isfinite(x).all()):
            raise ValueError(f"initial: expected finite values ({Bt}, {n}, 3), got NaN or inf")
        return x.to(self.dtype)[:, self._perm_free]

    def _check_rotations(self, rotations, Bt: int) -> torch.Tensor:
        n = self.n
        if not isinstance(rotations, torch.Tensor):
            raise TypeError(f"initial_rotations: expected None or a torch.Tensor of shape ({Bt}, {n}, 3, 3), "
                            f"got {type(rotations).__name__}")
        x = rotations.unsqueeze(0).expand(Bt, n, 3, 3) if rotations.shape == (n, 3, 3) else rotations
        if x.shape != (Bt, n, 3, 3):
            raise ValueError(f"initial_rotations: expected shape ({Bt}, {n}, 3, 3) or ({n}, 3, 3), "
                             f"got {tuple(rotations.shape)}")
        if not x.is_floating_point() or x.device != self.device or not bool(torch.isfinite(x).all()):
            raise ValueError(f"initial_rotations: expected finite floating point values on {self.device}")
        return x.to(self.dtype)[:, self._perm_all]

    # ------------------------------------------------------------------ public
    def forward(self, handle_positions: torch.Tensor, initial: torch.Tensor | None = None,
                initial_rotations: torch.Tensor | None = None, return_rotations: bool = False):
        """Deformed vertices.

        Parameters
        ----------
        handle_positions : (B, h, 3) float tensor on the layer's device
            Targets in the order of ``handle_ids``; cast to the layer's dtype (differentiably).
        initial : (B, n, 3) or (n, 3) float tensor, optional
            Start positions instead of the rest pose (as ``SmoothedARAP.solve(initial=...)``; the
            handles are replaced by their targets), e.g. the detached converged numpy solution,
            so that a few differentiable iterations start near the fixed point. Gradients flow
            into it only if it requires them.
        initial_rotations : (B, n, 3, 3) or (n, 3, 3) float tensor, optional
            Cell rotations to start from (e.g. ``ARAPResult.rotations``, original vertex order):
            the first local steps are skipped and the first iteration is a global solve with
            them (the start of ``SmoothedARAP.solve`` warm-started from a previous solution).
            With ``initial`` and these from a converged solve the layer returns that solution
            (a fixed point), and its gradient is that of ``iters`` iterations from it.
        return_rotations : bool
            Also return the rotations used in the last global solve (``ARAPResult.rotations``):
            calling the layer again with them and the vertices continues the iteration, like the
            solver's warm start (``iters = k2`` from the output of ``k1`` iterations gives the
            output of ``k1 + k2 - 1`` iterations), e.g. a per-sample cache across epochs.

        Returns
        -------
        vertices : (B, n, 3) tensor of the layer's dtype, original vertex order, handles exactly
            at their targets.
        rotations : (B, n, 3, 3) tensor, only with ``return_rotations`` (differentiable as well).
        """
        Ph = self._check(handle_positions)
        Bt, nf, n = Ph.shape[0], self.nf, self.n
        start = self._rest_free.expand(Bt, nf, 3) if initial is None else self._check_initial(initial, Bt)
        fixed = Ph if len(self._pinned) == 0 else torch.cat([Ph, self._pinned.expand(Bt, -1, 3)], dim=1)
        P = torch.cat([start, fixed], dim=1)
        if initial_rotations is not None:
            R = self._check_rotations(initial_rotations, Bt)
        else:
            S = self._covariances(P)
            R = self._fit_rotations(S)
            if self.lam > 0:
                R = self._fit_rotations(S + self._coupled(R))
        LPh = self._mm("L_fh", fixed.transpose(0, 1).reshape(n - nf, Bt * 3))  # (nf, B * 3)
        for it in range(self.iters):
            Rmat = R.permute(3, 1, 0, 2).reshape(3 * n, Bt * 3)  # [c * n + l, (beta, a)] = R_l[a, c]
            Pf = _SymmetricSolve.apply(self._mm("B_f", Rmat) - LPh, self._solve)
            P = torch.cat([Pf.view(nf, Bt, 3).transpose(0, 1), fixed], dim=1)
            if it == self.iters - 1:
                break
            R = self._fit_rotations(self._covariances(P) + self._coupled(R))
        V = P[:, self._iperm]
        return (V, R[:, self._iperm]) if return_rotations else V

    def extra_repr(self) -> str:
        return (f"n={self.n}, handles={self.n_handles}, lam={self.lam:g}, iters={self.iters}, "
                f"solver={self.solver}, rotation_fit={self.rotation_fit}, device={self.device}, dtype={self.dtype}")
