"""Batched best-fit rotations: ``R = argmax_{R in SO(3)} trace(R.T @ M)`` for many 3x3 matrices.

The maximiser is the rotation polar factor ``U diag(1, 1, det(U V^T)) V^T`` of ``M = U S V^T``
(what Open3D and libigl compute with one SVD per vertex). Here it is computed for all matrices at
once with Horn's quaternion method: ``trace(R(q).T @ M) = q^T N(M) q`` for a unit quaternion ``q``
and a symmetric traceless 4x4 matrix ``N``, so the optimal ``q`` is the eigenvector of the largest
eigenvalue of ``N``. That eigenvalue is the largest root of the characteristic quartic
``l^4 - 2 |M|_F^2 l^2 - 8 det(M) l + det(N)``, found by Newton's method from an upper bound
(monotone convergence, the quartic is convex there), and the eigenvector is a column of the
adjugate of ``N - l I``. Every operation works on ``(n,)`` arrays, and the result is a proper
rotation also when ``det(M) <= 0``. Matrices whose largest eigenvalue is (nearly) repeated, where
the adjugate vanishes, fall back to ``numpy.linalg.svd``.

Layout: the fast entry point :func:`fit_rotations_soa` takes "structure of arrays" ``(3, 3, n)``
(``M[a, b]`` is the ``(n,)`` array of entries ``(a, b)``); :func:`fit_rotations` takes ``(n, 3, 3)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_rotations", "fit_rotations_soa", "fit_rotations_svd", "quaternions_to_rotations"]

_SQRT3 = float(np.sqrt(3.0))
_TINY = float(np.finfo(np.float64).tiny)


def fit_rotations_svd(M: np.ndarray) -> np.ndarray:
    """Reference implementation with one SVD per matrix.

    Parameters
    ----------
    M : (n, 3, 3) float

    Returns
    -------
    R : (n, 3, 3) float64
        Rotations (det +1) maximising ``trace(R.T @ M)``.
    """
    M = np.asarray(M, dtype=np.float64)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    U = U.copy()
    U[:, :, 2] *= d[:, None]
    return U @ Vt


def fit_rotations(M: np.ndarray) -> np.ndarray:
    """Best-fit rotations for a batch of matrices.

    Parameters
    ----------
    M : (n, 3, 3) float
        Matrices (for ARAP: the transposed local covariance ``S_k^T`` plus smoothing terms).

    Returns
    -------
    R : (n, 3, 3) float64
        ``argmax_{R in SO(3)} trace(R.T @ M)`` for each matrix (the identity for a zero matrix).
    """
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 3 or M.shape[1:] != (3, 3):
        raise ValueError(f"M: expected shape (n, 3, 3), got {M.shape}")
    soa = np.ascontiguousarray(M.transpose(1, 2, 0))
    return np.ascontiguousarray(fit_rotations_soa(soa).transpose(2, 0, 1))


def fit_rotations_soa(M: np.ndarray, *, newton_tol: float = 1e-15, max_newton: int = 60,
                      return_quaternions: bool = False):
    """Best-fit rotations, structure-of-arrays layout.

    Parameters
    ----------
    M : (3, 3, n) float64
        ``M[a, b]`` holds entry ``(a, b)`` of all ``n`` matrices.
    newton_tol : float
        Relative step below which the eigenvalue iteration stops.
    max_newton : int
        Cap on the Newton iterations.
    return_quaternions : bool
        Also return the unit quaternions ``(4, n)`` (w, x, y, z; sign arbitrary).

    Returns
    -------
    R : (3, 3, n) float64
    q : (4, n) float64, only with ``return_quaternions``
    """
    n = M.shape[2]
    scale = np.sqrt(np.einsum("abn,abn->n", M, M))
    zero = scale <= _TINY
    inv = 1.0 / np.where(zero, 1.0, scale)
    m00, m01, m02 = M[0, 0] * inv, M[0, 1] * inv, M[0, 2] * inv
    m10, m11, m12 = M[1, 0] * inv, M[1, 1] * inv, M[1, 2] * inv
    m20, m21, m22 = M[2, 0] * inv, M[2, 1] * inv, M[2, 2] * inv
    # Horn's symmetric 4x4 matrix N, quaternion order (w, x, y, z)
    n00 = m00 + m11 + m22
    n11 = m00 - m11 - m22
    n22 = m11 - m00 - m22
    n33 = m22 - m00 - m11
    n01 = m21 - m12
    n02 = m02 - m20
    n03 = m10 - m01
    n12 = m01 + m10
    n13 = m02 + m20
    n23 = m12 + m21
    # characteristic quartic l^4 + c2 l^2 + c1 l + c0 (|M|_F = 1 after scaling)
    detm = m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20) + m02 * (m10 * m21 - m11 * m20)
    c2 = -2.0
    c1 = -8.0 * detm
    s0, s1, s2, s3, s4, s5, k0, k1, k2, k3, k4, k5 = _minors(n00, n01, n02, n03, n11, n12, n13, n22, n23, n33)
    c0 = s0 * k5 - s1 * k4 + s2 * k3 + s3 * k2 - s4 * k1 + s5 * k0
    lam = np.full(n, _SQRT3)
    for _ in range(max_newton):
        l2 = lam * lam
        p = (l2 + c2) * l2 + c1 * lam + c0
        dp = (4.0 * l2 + 2.0 * c2) * lam + c1
        # p' > 0 right of a simple largest root; stop where it is not (repeated root)
        p /= np.where(dp > 0, dp, np.inf)
        lam -= p
        if np.max(np.abs(p)) <= newton_tol:
            break
    # adjugate of A = N - lam I (symmetric, rank one): its columns are multiples of the
    # eigenvector q. Column 0 is q_w * q (up to a factor); it is used where |q_w| is not small.
    a00, a11, a22, a33 = n00 - lam, n11 - lam, n22 - lam, n33 - lam
    k5 = a22 * a33 - n23 * n23
    k4 = n12 * a33 - n13 * n23
    k3 = n12 * n23 - n13 * a22
    s3 = n01 * n12 - a11 * n02
    s4 = n01 * n13 - a11 * n03
    s5 = n02 * n13 - n12 * n03
    q = np.empty((4, n))
    q[0] = a11 * k5 - n12 * k4 + n13 * k3
    q[1] = n02 * k4 - n01 * k5 - n03 * k3
    q[2] = n13 * s5 - n23 * s4 + a33 * s3
    q[3] = a22 * s4 - n12 * s5 - n23 * s3
    qn = np.sqrt(np.einsum("an,an->n", q, q))
    # |q_w| = |adj00| / |column 0|; ||adj|| >= (product of eigenvalue gaps) / 4
    slow = ~(np.abs(q[0]) > 0.3 * qn) | ~(qn > 1e-9)
    if slow.any():
        idx = np.flatnonzero(slow)
        q[:, idx] = _eigvec_full(a00[idx], n01[idx], n02[idx], n03[idx], a11[idx], n12[idx], n13[idx],
                                 a22[idx], n23[idx], a33[idx])
        qn[idx] = np.sqrt(np.einsum("an,an->n", q[:, idx], q[:, idx]))
    bad = ~(qn > 1e-9)
    q /= np.where(bad, 1.0, qn)
    R = quaternions_to_rotations(q)
    bad &= ~zero
    if bad.any():
        idx = np.flatnonzero(bad)
        R[:, :, idx] = fit_rotations_svd(M[:, :, idx].transpose(2, 0, 1)).transpose(1, 2, 0)
        q[:, idx] = _rotations_to_quaternions(R[:, :, idx])
    if zero.any():
        R[:, :, zero] = np.eye(3)[:, :, None]
        q[:, zero] = np.array([1.0, 0.0, 0.0, 0.0])[:, None]
    if return_quaternions:
        return R, q
    return R


def quaternions_to_rotations(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(3, 3, n)`` of unit quaternions ``q (4, n)`` (order w, x, y, z)."""
    w, x, y, z = q
    R = np.empty((3, 3, q.shape[1]))
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R[0, 0] = ww + xx - yy - zz
    R[0, 1] = 2.0 * (xy - wz)
    R[0, 2] = 2.0 * (xz + wy)
    R[1, 0] = 2.0 * (xy + wz)
    R[1, 1] = ww - xx + yy - zz
    R[1, 2] = 2.0 * (yz - wx)
    R[2, 0] = 2.0 * (xz - wy)
    R[2, 1] = 2.0 * (yz + wx)
    R[2, 2] = ww - xx - yy + zz
    return R


def _rotations_to_quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(4, k)`` of rotations ``(3, 3, k)`` (largest-component formula)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cand = np.stack([1 + tr, 1 + R[0, 0] - R[1, 1] - R[2, 2], 1 - R[0, 0] + R[1, 1] - R[2, 2],
                     1 - R[0, 0] - R[1, 1] + R[2, 2]])
    j = np.argmax(cand, axis=0)
    q = np.empty((4, R.shape[2]))
    for c in range(R.shape[2]):
        r = R[:, :, c]
        if j[c] == 0:
            v = [1 + tr[c], r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]
        elif j[c] == 1:
            v = [r[2, 1] - r[1, 2], 1 + r[0, 0] - r[1, 1] - r[2, 2], r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]
        elif j[c] == 2:
            v = [r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 - r[0, 0] + r[1, 1] - r[2, 2], r[1, 2] + r[2, 1]]
        else:
            v = [r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 - r[0, 0] - r[1, 1] + r[2, 2]]
        v = np.asarray(v)
        q[:, c] = v / np.linalg.norm(v)
    return q


def _eigvec_full(a00, a01, a02, a03, a11, a12, a13, a22, a23, a33):
    """Largest column of the adjugate of a symmetric rank-one-adjugate 4x4 matrix, (4, k)."""
    s0, s1, s2, s3, s4, s5, k0, k1, k2, k3, k4, k5 = _minors(a00, a01, a02, a03, a11, a12, a13, a22, a23, a33)
    adj = np.empty((4, 4, a00.shape[0]))
    adj[0, 0] = a11 * k5 - a12 * k4 + a13 * k3
    adj[0, 1] = -a01 * k5 + a02 * k4 - a03 * k3
    adj[0, 2] = a13 * s5 - a23 * s4 + a33 * s3
    adj[0, 3] = -a12 * s5 + a22 * s4 - a23 * s3
    adj[1, 1] = a00 * k5 - a02 * k2 + a03 * k1
    adj[1, 2] = -a03 * s5 + a23 * s2 - a33 * s1
    adj[1, 3] = a02 * s5 - a22 * s2 + a23 * s1
    adj[2, 2] = a03 * s4 - a13 * s2 + a33 * s0
    adj[2, 3] = -a02 * s4 + a12 * s2 - a23 * s0
    adj[3, 3] = a02 * s3 - a12 * s1 + a22 * s0
    adj[1, 0], adj[2, 0], adj[3, 0] = adj[0, 1], adj[0, 2], adj[0, 3]
    adj[2, 1], adj[3, 1], adj[3, 2] = adj[1, 2], adj[1, 3], adj[2, 3]
    diag = np.abs(np.stack([adj[0, 0], adj[1, 1], adj[2, 2], adj[3, 3]]))
    j = np.argmax(diag, axis=0)
    return adj[:, j, np.arange(a00.shape[0])]


def _minors(a00, a01, a02, a03, a11, a12, a13, a22, a23, a33):
    """2x2 minors of rows (0, 1) and rows (2, 3) of a symmetric 4x4 matrix."""
    s0 = a00 * a11 - a01 * a01
    s1 = a00 * a12 - a01 * a02
    s2 = a00 * a13 - a01 * a03
    s3 = a01 * a12 - a11 * a02
    s4 = a01 * a13 - a11 * a03
    s5 = a02 * a13 - a12 * a03
    k5 = a22 * a33 - a23 * a23
    k4 = a12 * a33 - a13 * a23
    k3 = a12 * a23 - a13 * a22
    k2 = a02 * a33 - a03 * a23
    k1 = a02 * a23 - a03 * a22
    k0 = a02 * a13 - a03 * a12
    return s0, s1, s2, s3, s4, s5, k0, k1, k2, k3, k4, k5
