"""Stage 1: the mechanical parameters against the recorded markers and clouds (FEM replays).

The residual of a parameter vector, per compared sample: the visible markers' 3-D errors in units
of ``marker_sigma`` (21 values at most) and the trimmed mean distance of the recorded cloud to the
simulated outer surface in units of ``cloud_sigma`` (one value). The optimiser is
``scipy.optimize.least_squares`` (trust-region reflective): the problem is a bounded nonlinear
least-squares problem with few parameters (about 7) and costly residuals (one FEM replay each), so
a Gauss-Newton-type method with finite-difference Jacobians needs far fewer replays than a
population method (CMA-ES, Optuna's samplers: hundreds of replays for 7 parameters); it honours
bounds exactly, takes a robust loss (``soft_l1``) against marker swaps and mis-segmented points,
and its final Jacobian serves the identifiability analysis (:func:`identifiability`). It works
in coordinates scaled to [0, 1] over each parameter's bounds.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from ..sim.config import SimConfig
from .parameters import Parameter, apply_parameters
from .replay import replay, replay_config

logger = logging.getLogger(__name__)

__all__ = ["Observations", "MechanicalFit", "residuals", "per_sample_errors", "fit_mechanics", "identifiability",
           "bootstrap_intervals", "bootstrap_steps", "parameter_intervals", "scaled_intervals", "sandwich_covariance",
           "interval_methods", "robust_residual_scale", "INTERVAL_METHODS"]


@dataclass
class Observations:
    """What the recording says about the shapes (the compared samples ``use`` only).

    readings : (N, 2) servo encoder readings of every sample; runs : sample indices per trajectory;
    use : (N,) bool, the contact-free samples compared; keypoints : (N, 7, 3), NaN where hidden;
    clouds : list of (p_i, 3) for every sample (empty for samples not compared);
    keypoint_ids : (7,) mesh vertices of the markers; outer_ids : outer-surface mesh vertices.
    """

    readings: np.ndarray
    runs: list
    use: np.ndarray
    keypoints: np.ndarray
    clouds: list
    keypoint_ids: np.ndarray
    outer_ids: np.ndarray
    trajectory: np.ndarray


def per_sample_errors(obs: Observations, surface: np.ndarray, trim: float = 0.9) -> dict[str, np.ndarray]:
    """Marker error (N, 7) mm (NaN hidden) and cloud-to-surface trimmed mean distance (N,) mm (NaN unused).

    ``surface`` (N, n, 3): simulated vertices. The cloud distance of a sample is the mean of the
    ``trim`` share of smallest point-to-nearest-outer-vertex distances (drops mis-segmented points).
    """
    kp = surface[:, obs.keypoint_ids].astype(np.float64)
    marker = np.linalg.norm(obs.keypoints - kp, axis=2)
    cloud = np.full(len(surface), np.nan)
    for i in np.flatnonzero(obs.use):
        d, _ = cKDTree(surface[i, obs.outer_ids]).query(obs.clouds[i])
        d = np.sort(d)[: max(1, int(trim * len(d)))]
        cloud[i] = float(d.mean())
    return {"marker": marker, "cloud": cloud}


def residuals(obs: Observations, surface: np.ndarray, marker_sigma: float, cloud_sigma: float) -> np.ndarray:
    """Residual vector: marker xyz errors / marker_sigma and cloud distances / cloud_sigma (compared samples)."""
    kp = surface[:, obs.keypoint_ids].astype(np.float64)
    diff = (obs.keypoints - kp)[obs.use]                      # (n, 7, 3), NaN where hidden
    r_m = np.nan_to_num(diff, nan=0.0).reshape(len(diff), -1) / marker_sigma
    cloud = per_sample_errors(obs, surface)["cloud"][obs.use] / cloud_sigma
    return np.concatenate([r_m, cloud[:, None]], axis=1).ravel()


@dataclass
class MechanicalFit:
    """Result of :func:`fit_mechanics`: ``start`` and ``estimate`` (p,) in units, ``u`` (p,) scaled,
    ``jacobian`` (rows, p) in scaled coordinates at the estimate, ``residual`` (rows,) (both weighted by
    the robust loss at the estimate), ``n_replays``."""

    params: list
    start: np.ndarray
    estimate: np.ndarray
    u: np.ndarray
    jacobian: np.ndarray
    residual: np.ndarray
    cost_start: float
    cost: float
    n_replays: int
    message: str


def _scaled(params: list[Parameter]):
    lo = np.array([p.bounds[0] for p in params])
    hi = np.array([p.bounds[1] for p in params])
    return lo, hi


def robust_residual_scale(f: np.ndarray, loss: str, f_scale: float) -> np.ndarray:
    """Factor (rows,) turning residuals ``f`` into the robust loss's scaled residuals (those of ``res.jac``).

    scipy scales a row's Jacobian by ``sqrt(rho' + 2 rho'' z)`` and its residual by ``rho' / sqrt(rho' + 2 rho'' z)``
    (``z = (f / f_scale)^2``), so that ``J_s^T f_s = J^T rho' f`` is the gradient; for ``soft_l1``,
    ``rho' = (1 + z)^-1/2`` and the residual factor is ``(1 + z)^1/4``. ``linear``: ones.
    """
    f = np.asarray(f, float)
    if loss == "linear":
        return np.ones_like(f)
    if loss != "soft_l1":
        raise ValueError(f"loss: expected 'linear' or 'soft_l1', got {loss!r}")
    return (1.0 + (f / f_scale) ** 2) ** 0.25


def fit_mechanics(base: SimConfig, params: list[Parameter], start: np.ndarray, obs: Observations, *,
                  marker_sigma: float = 0.5, cloud_sigma: float = 0.5, max_nfev: int = 40, diff_step: float = 0.03,
                  loss: str = "soft_l1", f_scale: float = 3.0, xtol: float = 1e-2, ftol: float = 1e-3,
                  workers: int = 1, backend: str = "process", progress=None,
                  replay_tolerance: float = 1.0, droop_iterations: int = 0) -> MechanicalFit:
    """Bounded least squares of :func:`residuals` over the mechanical ``params`` from ``start`` (p,).

    ``replay_tolerance``: factor on the FEM's tolerances in the replays (:func:`~poe.calibrate.replay.replay_config`);
    ``droop_iterations``: the replays' droop compensation (:func:`~poe.calibrate.replay.replay_trajectory`).
    """
    lo, hi = _scaled(params)
    u0 = np.clip((np.asarray(start, float) - lo) / (hi - lo), 0.0, 1.0)
    count = {"n": 0}

    def fun(u):
        cfg = replay_config(apply_parameters(base, params, lo + np.asarray(u) * (hi - lo)), replay_tolerance)
        out = replay(cfg, obs.readings, obs.runs, workers=workers, backend=backend, droop_iterations=droop_iterations)
        count["n"] += 1
        if progress is not None:
            progress.update(1)
        r = residuals(obs, out["surface"], marker_sigma, cloud_sigma)
        logger.debug("replay %d at %s: cost %.5g", count["n"], np.round(np.asarray(u), 4).tolist(), 0.5 * float(r @ r))
        return r

    r0 = fun(u0)
    res = least_squares(fun, u0, bounds=(0.0, 1.0), method="trf", loss=loss, f_scale=f_scale, x_scale=1.0,
                        diff_step=diff_step, max_nfev=max_nfev, xtol=xtol, ftol=ftol)
    est = lo + res.x * (hi - lo)
    # res.jac is the loss-weighted Jacobian (J^T J ~ the cost's Hessian); scale the residual as scipy does, so
    # that J^T r is the robust cost's gradient (scipy.optimize._lsq.common.scale_for_robust_loss_function)
    weight = robust_residual_scale(res.fun, loss, f_scale)
    logger.info("mechanics: %d replays, cost %.4g -> %.4g (%s)", count["n"], 0.5 * float(r0 @ r0),
                0.5 * float(res.fun @ res.fun), res.message)
    return MechanicalFit(params=params, start=lo + u0 * (hi - lo), estimate=est, u=res.x, jacobian=res.jac,
                         residual=res.fun * weight, cost_start=0.5 * float(r0 @ r0), cost=0.5 * float(res.fun @ res.fun),
                         n_replays=count["n"], message=str(res.message))


def identifiability(fit: MechanicalFit, rel_tol: float = 1e-3, share: float = 0.1) -> dict:
    """Local Fisher analysis at the estimate: rank of the Jacobian, per-parameter standard errors.

    ``J`` (rows, p) in [0, 1]-scaled coordinates; the residual variance ``s^2 = RSS / (rows - p)``;
    ``cov = s^2 (J^T J)^+``. Rank: singular values above ``rel_tol`` x the largest. A parameter is
    *identifiable* when the rank is full along it (its row of the null-space projector is small)
    and its 95 % half-width (1.96 sd) is below ``share`` of its bound range.
    """
    J, r = np.asarray(fit.jacobian, float), np.asarray(fit.residual, float)
    n, p = J.shape
    s = np.linalg.svd(J, compute_uv=False)
    _, _, Vt = np.linalg.svd(J, full_matrices=False)
    keep = s > rel_tol * max(s[0], 1e-300)
    null = Vt[~keep]
    in_null = np.sum(null**2, axis=0) if len(null) else np.zeros(p)
    s2 = float(r @ r) / max(n - p, 1)
    cov = s2 * np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    ident = (in_null < 0.5) & (1.96 * sd < share)
    return {"singular_values": s.tolist(), "rank": int(keep.sum()), "n_parameters": p,
            "sd_scaled": sd.tolist(), "null_weight": in_null.tolist(), "identifiable": ident.tolist(),
            "residual_variance": s2}


#: interval methods of :func:`scaled_intervals` (docs/calibration.md, "Identifiability and intervals")
INTERVAL_METHODS = ("cluster", "fisher", "wider", "bootstrap")


def interval_methods() -> tuple[str, ...]:
    """The interval methods :func:`scaled_intervals` knows."""
    return INTERVAL_METHODS


def _check_rows(u, J, r, groups):
    u, J, r = np.asarray(u, float), np.asarray(J, float), np.asarray(r, float)
    if J.ndim != 2 or J.shape != (len(r), len(u)):
        raise ValueError(f"jacobian: expected shape (rows, p) = ({len(r)}, {len(u)}), got {J.shape}")
    groups = np.asarray(groups)
    if groups.shape != r.shape:
        raise ValueError(f"groups: expected shape (rows,) = ({len(r)},), got {groups.shape}")
    return u, J, r, groups


def sandwich_covariance(J: np.ndarray, r: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, int]:
    """Cluster-robust covariance (p, p) of a least-squares estimate, and the number of clusters G.

    ``J`` (rows, p), ``r`` (rows,) at the estimate, ``groups`` (rows,) the cluster of each row.
    ``A (sum_g s_g s_g^T) A`` with the bread ``A = (J^T J)^+`` and each cluster's score
    ``s_g = J_g^T r_g``, times the small-sample factor ``G / (G - 1) * (rows - 1) / (rows - p)`` (CR1):
    valid whatever the correlation of the rows *within* a cluster and whatever their variances, as
    long as the clusters are independent.
    """
    n, p = J.shape
    ids, inv = np.unique(groups, return_inverse=True)
    G = len(ids)
    scores = np.zeros((G, p))
    np.add.at(scores, inv, J * r[:, None])
    A = np.linalg.pinv(J.T @ J)
    c = G / max(G - 1, 1) * (n - 1) / max(n - p, 1)
    return c * A @ (scores.T @ scores) @ A, G


def bootstrap_steps(u, J, r, groups, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, p): the linearised bootstrap's draws: ``groups (rows,)`` resampled with replacement,
    each draw ``u`` moved by one weighted Gauss-Newton step ``-(J^T W J)^+ J^T W r`` (not clipped)."""
    ids, inv = np.unique(groups, return_inverse=True)
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(int(n_boot)):
        w = np.bincount(rng.integers(0, len(ids), len(ids)), minlength=len(ids))[inv].astype(float)
        JW = J * w[:, None]
        draws.append(u - np.linalg.pinv(JW.T @ J) @ (JW.T @ r))
    return np.asarray(draws)


def scaled_intervals(u, J, r, groups, *, method: str = "cluster", level: float = 0.95, n_boot: int = 200,
                     seed: int = 0) -> np.ndarray:
    """Intervals (p, 2) in the coordinates of ``u`` (p,), clipped to [0, 1] (the scaled bounds).

    ``J`` (rows, p) and ``r`` (rows,): Jacobian and residual at the estimate ``u``; ``groups``
    (rows,): the cluster (trajectory or sample) of each row. Methods:

    - ``fisher``: ``u +- t_{rows-p} sd``, ``cov = s^2 (J^T J)^+``, ``s^2 = RSS / (rows - p)``: the
      textbook interval of linear least squares with independent, equal-variance rows;
    - ``cluster``: ``u +- t_{G-1} sd`` with the cluster-robust :func:`sandwich_covariance` (G clusters);
    - ``wider``: per parameter the wider of the ``cluster`` and ``fisher`` half-widths (with few
      clusters the sandwich itself is noisy and can come out far below the textbook interval);
    - ``bootstrap``: the linearised bootstrap over clusters: each resample moves ``u`` by one
      weighted Gauss-Newton step ``-(J^T W J)^+ J^T W r``; the percentile interval of the steps.
    """
    from scipy.stats import t as student_t

    u, J, r, groups = _check_rows(u, J, r, groups)
    if method not in INTERVAL_METHODS:
        raise ValueError(f"method: expected one of {list(INTERVAL_METHODS)}, got {method!r}")
    if not 0 < level < 1:
        raise ValueError(f"level: expected in (0, 1), got {level}")
    n, p = J.shape
    if method == "bootstrap":
        draws = bootstrap_steps(u, J, r, groups, n_boot, seed)
        q = np.quantile(draws, [(1 - level) / 2, (1 + level) / 2], axis=0).T
        return np.clip(q, 0.0, 1.0)
    half = np.zeros(p)
    if method in ("fisher", "wider"):
        cov = float(r @ r) / max(n - p, 1) * np.linalg.pinv(J.T @ J)
        half = student_t.ppf((1 + level) / 2, max(n - p, 1)) * np.sqrt(np.maximum(np.diag(cov), 0.0))
    if method in ("cluster", "wider"):
        cov, G = sandwich_covariance(J, r, groups)
        half = np.maximum(half, student_t.ppf((1 + level) / 2, max(G - 1, 1)) * np.sqrt(np.maximum(np.diag(cov), 0.0)))
    return np.clip(np.stack([u - half, u + half], axis=1), 0.0, 1.0)


def parameter_intervals(fit: MechanicalFit, groups: np.ndarray, *, method: str = "cluster", n_boot: int = 200,
                        seed: int = 0, level: float = 0.95) -> np.ndarray:
    """95 % intervals (p, 2) in units of ``fit.params`` (:func:`scaled_intervals` of the fit, clipped to the bounds).

    ``groups`` (rows,): the cluster of each residual row (the calibration passes each row's trajectory).
    """
    lo, hi = _scaled(fit.params)
    q = scaled_intervals(fit.u, fit.jacobian, fit.residual, groups, method=method, level=level, n_boot=n_boot,
                         seed=seed)
    return lo[:, None] + q * (hi - lo)[:, None]


def bootstrap_intervals(fit: MechanicalFit, groups: np.ndarray, n_boot: int = 200, seed: int = 0,
                        level: float = 0.95) -> np.ndarray:
    """The linearised bootstrap's intervals (p, 2) in units (``parameter_intervals(method="bootstrap")``)."""
    return parameter_intervals(fit, groups, method="bootstrap", n_boot=n_boot, seed=seed, level=level)
