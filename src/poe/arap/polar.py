"""Batched best-fit rotations: ``R = argmax_{R in SO(3)} trace(R.T @ M)`` for many 3x3 matrices.

The maximiser is the rotation polar factor ``U diag(1, 1, det(U V^T)) V^T`` of ``M = U S V^T``
(what Open3D and libigl compute with one SVD per vertex). Here it comes in closed form from a few
invariants of ``M``, for all matrices at once, with no SVD:

* write the singular values with the sign of ``det(M)`` on the smallest, ``a >= b >= |c|``; the
  optimum is ``lam = trace(R.T @ M) = a + b + c``, the largest root of Horn's characteristic quartic
  ``l^4 - 2 |M|_F^2 l^2 - 8 det(M) l + (|M|_F^4 - 4 |cof(M)|_F^2)`` (``cof``: cofactor matrix), found
  by Newton's method from an upper bound (monotone convergence: the quartic is convex there);
* with ``e2 = ab + ac + bc = (lam^2 - |M|_F^2) / 2`` and ``e3 = abc = det(M)``, the polar factor is
  the matrix polynomial ``R = ((e2 - lam^2) M - lam cof(M) + M M^T M) / (e3 - lam e2)``: it maps
  each singular value ``s`` of ``M`` to ``((e2 - lam^2) s - lam e3 / s + s^3) / (e3 - lam e2) = 1``
  because ``a, b, c`` and ``-lam`` are the roots of ``x^4 + (e2 - lam^2) x^2 + (lam e2 - e3) x - lam e3``;
* the denominator is ``-(a + b)(a + c)(b + c)``: it vanishes exactly where the maximiser is not
  unique (``b + c = 0``). Matrices where it is small (relative to ``|M|_F^3``) fall back to
  ``numpy.linalg.svd``, so the result is a proper rotation also when ``det(M) <= 0``.

About 80 whole-array operations for any number of matrices (the quaternion-eigenvector route it
replaced took about 250), which is what makes the ARAP local step cheap in numpy.

Layout: the fast entry point :func:`fit_rotations_soa` takes "structure of arrays" ``(3, 3, n)``
(``M[a, b]`` is the ``(n,)`` array of entries ``(a, b)``); :func:`fit_rotations` takes ``(n, 3, 3)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "fit_rotations",
    "fit_rotations_soa",
    "fit_rotations_svd",
    "RotationFitter",
    "quaternions_to_rotations",
    "rotations_to_quaternions",
]

try:  # numpy's einsum kernel, without the Python wrapper around it (about 2 us per call; the same
    # function np.einsum calls when optimize=False, so the same bits)
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # pragma: no cover - another numpy layout
    _einsum = np.einsum

# ndarray.max() / min() / any() go through numpy's Python wrappers (about 1 us each at this size)
_MAX, _MIN, _ANY = np.maximum.reduce, np.minimum.reduce, np.logical_or.reduce
_SQRT3 = float(np.sqrt(3.0))
_TINY = float(np.finfo(np.float64).tiny)
# below this |(a + b)(a + c)(b + c)| / |M|_F^3 the closed form loses digits: SVD instead
_DENOM_MIN = 1e-2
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


def fit_rotations_soa(M: np.ndarray, *, out: np.ndarray | None = None, newton_tol: float = 1e-10,
                      max_newton: int = 8, return_quaternions: bool = False):
    """Best-fit rotations, structure-of-arrays layout (one-off; see :class:`RotationFitter`).

    Parameters
    ----------
    M : (3, 3, n) float64
        ``M[a, b]`` holds entry ``(a, b)`` of all ``n`` matrices (any strides).
    out : (3, 3, n) float64, optional
        Where to write the rotations (any strides, e.g. a transposed view of a solver buffer).
    newton_tol : float
        Newton step (relative to ``|M|_F``) at which the optimum ``lam`` counts as converged; the
        error left after it is of order ``newton_tol**2`` divided by the eigenvalue gap.
    max_newton : int
        Cap on the Newton iterations; matrices not converged by then go to the SVD fallback.
    return_quaternions : bool
        Also return the unit quaternions ``(4, n)`` (w, x, y, z; sign arbitrary).

    Returns
    -------
    R : (3, 3, n) float64
        ``out`` when given.
    q : (4, n) float64, only with ``return_quaternions``
    """
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 3 or M.shape[:2] != (3, 3):
        raise ValueError(f"M: expected shape (3, 3, n), got {M.shape}")
    fitter = RotationFitter(M.shape[2], newton_tol=newton_tol, max_newton=max_newton)
    R = fitter.fit(M, out=out)
    if return_quaternions:
        return R, rotations_to_quaternions(R)
    return R


class RotationFitter:
    """Repeated best-fit rotations of ``n`` matrices at a time, with reused work arrays (the
    local steps of an ARAP solve: no allocation per call, the same memory every time).

    (Starting Newton's method from the previous call's optimum plus a Weyl bound on its change,
    ``sqrt(3) |m - m_prev|_F``, saved about one Newton step per call but cost more than that step
    in the measurements here, so every call starts from the bound below.)

    Parameters
    ----------
    n : int
        Number of matrices per call.
    newton_tol, max_newton
        See :func:`fit_rotations_soa`.
    """

    def __init__(self, n: int, *, newton_tol: float = 1e-10, max_newton: int = 8):
        self.n = int(n)
        self.newton_tol = float(newton_tol)
        self.max_newton = int(max_newton)
        self._m = np.empty((3, 3, n))  # normalised copy of M
        # the copy with columns 0, 1 repeated after 2: m[i+1, j+1] (indices mod 3) for j = 0, 1, 2
        # is the slice [i+1, 1:4], so a row of cofactors is two products of slices
        self._mx = np.empty((3, 5, n))
        self._w9 = [np.empty((3, 3, n)) for _ in range(4)]  # cof, tmp, mmt, num
        self._mmt_diag = self._w9[2].reshape(9, n)[::4]
        self._w1 = [np.empty(n) for _ in range(9)]
        # Newton's method on stacked rows: z = (c1, lam, 4), y = (c0, c1), s = (p, p')
        self._z = np.empty((3, n))
        self._z[2] = 4.0
        self._y = np.empty((2, n))
        self._s = np.empty((2, n))
        self._lam = self._z[1]

    def fit(self, M: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Rotations ``(3, 3, n)`` maximising ``trace(R.T @ M)`` for ``M (3, 3, n)`` (any strides),
        written into ``out`` (any strides, not overlapping ``M``) when given.

        ``M`` (and ``out``) may also be ``(3, 3, B, n / B)``: the ``B`` frames of a batch, fitted
        in one go (the result then has that shape too).
        """
        n = self.n
        flat = M.ndim == 3
        if M.shape[:2] != (3, 3) or M.ndim < 3 or (M.shape[2] if flat else int(np.prod(M.shape[2:]))) != n:
            raise ValueError(f"M: expected shape (3, 3, {n}), got {M.shape}")
        zero = self._normalise_and_cofactors(M, flat)
        converged = self._largest_root(1 if flat else int(np.prod(M.shape[2:-1])))
        R, bad = self._polar_factor(out if flat else None, converged, zero)
        if bad is not None:
            m = self._m
            svd = bad & ~zero if zero is not None else bad
            if svd.any():  # the normalised copy has the same polar factor
                idx = np.flatnonzero(svd)
                R[:, :, idx] = fit_rotations_svd(m[:, :, idx].transpose(2, 0, 1)).transpose(1, 2, 0)
            if zero is not None:
                R[:, :, zero] = np.eye(3)[:, :, None]
        if flat:
            return R
        if out is None:
            return R.reshape(M.shape)
        out[...] = R.reshape(M.shape)
        return out

    def _normalise_and_cofactors(self, M: np.ndarray, flat: bool) -> np.ndarray | None:
        """Copy ``M`` into the work array scaled to ``|m|_F = 1``; cofactors ``cof``, ``det`` and
        ``cof2 = |cof|_F^2`` of the copy. Returns the mask of zero matrices (None if there is none)."""
        n, m = self.n, self._m
        cof, tmp = self._w9[0], self._w9[1]
        s2, det, cof2, t = self._w1[0], self._w1[1], self._w1[2], self._w1[8]
        if flat:
            m[...] = M  # contiguous copy (M is often a strided view)
        else:
            m.reshape(M.shape)[...] = M
        mf = m.reshape(9, n)
        _einsum("an,an->n", mf, mf, out=s2)
        zero = s2 <= _TINY
        has_zero = bool(_ANY(zero))
        np.sqrt(s2, out=t)
        if has_zero:
            t[zero] = 1.0
        np.divide(1.0, t, out=t)
        m *= t  # |m|_F = 1
        # cofactors cof[i, j] = m[i+1, j+1] m[i+2, j+2] - m[i+1, j+2] m[i+2, j+1] (indices mod 3)
        mx = self._mx
        mx[:, :3] = m
        mx[:, 3:] = m[:, :2]
        for i in range(3):
            a, b = mx[(i + 1) % 3], mx[(i + 2) % 3]
            np.multiply(a[1:4], b[2:5], out=cof[i])
            np.multiply(a[2:5], b[1:4], out=tmp[i])
        cof -= tmp
        _einsum("an,an->n", m[0], cof[0], out=det)
        cf = cof.reshape(9, n)
        _einsum("an,an->n", cf, cf, out=cof2)  # ab^2 + ac^2 + bc^2 (singular values a, b, c)
        return zero if has_zero else None

    def _largest_root(self, frames: int = 1) -> bool:
        """``lam``: the largest root of Horn's quartic ``l^4 - 2 l^2 - 8 det l + (1 - 4 cof2)``
        (``|m|_F = 1``) by Newton's method from an upper bound; True when every matrix converged
        (else the last step ``p`` tells which did not)."""
        lam, tol, z, y, s = self._lam, self.newton_tol, self._z, self._y, self._s
        det, cof2, b, t = self._w1[1], self._w1[2], self._w1[5], self._w1[6]
        p, dp = s  # p: the last step, read by _polar_factor
        c1 = z[0]
        np.multiply(det, -8.0, out=c1)
        y[1] = c1
        np.multiply(cof2, -4.0, out=y[0])
        y[0] += 1.0  # c0
        # start: (ab + ac + bc)^2 = cof2 + 2 det lam with 1/sqrt(3) <= lam <= sqrt(3), and
        # lam^2 = 1 + 2 (ab + ac + bc), give an upper bound; one refinement with it
        w = np.where(det > 0.0, _SQRT3, 1.0 / _SQRT3)
        det2 = 2.0 * det
        np.sqrt(1.0 + 2.0 * np.sqrt(np.maximum(cof2 + det2 * w, 0.0)), out=lam)
        np.minimum(w, lam, out=t)
        t *= det2
        t += cof2
        np.maximum(t, 0.0, out=t)
        np.sqrt(t, out=t)
        np.sqrt(1.0 + 2.0 * t, out=lam)
        # Newton on p(l) = l^4 - 2 l^2 + c1 l + c0 from above: monotone. Every matrix of a frame
        # takes the same steps, until the frame's largest step is <= tol; each frame of a batch
        # stops on its own (its later steps are zeroed), so it gets what it gets alone. p and p'
        # are evaluated on stacked rows: s = ((b + c1) l + c0, (b + l) 4 + c1), b = l^3 - 2 l
        running = np.ones(frames, dtype=bool) if frames > 1 else None
        for it in range(self.max_newton):
            np.multiply(lam, lam, out=b)
            b -= 2.0
            b *= lam
            np.add(b, z[0:2], out=s)
            s *= z[1:3]
            s += y  # p'(l) > 0 right of a simple largest root
            # a (nearly) repeated root makes p' ~ 0: such steps are damped, never overshoot, and
            # the matrices concerned go to the SVD fallback in fit
            np.maximum(dp, 1e-6, out=dp)
            p /= dp
            if running is None:  # one frame
                lam -= p
                if _MAX(p) <= tol:  # p.max() without its Python wrapper
                    return True
                continue
            pf = p.reshape(frames, -1)
            if it:
                pf[~running] = 0.0
            lam -= p
            running &= ~(pf.max(axis=1) <= tol)
            if not running.any():
                return True
        return False

    def _polar_factor(self, out, converged: bool, zero):
        """``R = ((M M^T + (e2 - lam^2) I) M - lam cof) / denom`` with ``e2 = ab + ac + bc`` and
        ``denom = det - lam e2 = -(a + b)(a + c)(b + c)``; returns ``(R (3, 3, n), bad)`` with
        ``bad`` the mask of matrices for the SVD fallback (None if there is none)."""
        m, lam = self._m, self._lam
        cof, _, mmt, num = self._w9
        det, p, l2, e2, inv = self._w1[1], self._s[0], self._w1[5], self._w1[6], self._w1[8]
        np.multiply(lam, lam, out=l2)
        np.subtract(l2, 1.0, out=e2)
        e2 *= 0.5
        np.multiply(lam, e2, out=inv)
        np.subtract(det, inv, out=inv)  # denom
        bad = ~(np.abs(inv) >= _DENOM_MIN)  # also NaN
        if not converged:
            bad |= ~(p <= self.newton_tol)
        if zero is not None:
            bad |= zero
        has_bad = bool(_ANY(bad))
        if has_bad:
            inv[bad] = 1.0
        np.divide(1.0, inv, out=inv)
        _einsum("ian,jan->ijn", m, m, out=mmt)
        e2 -= l2  # alpha = e2 - lam^2
        diag = self._mmt_diag
        diag += e2  # the diagonal of mmt (a view: no copy back)
        mmt *= inv
        _einsum("ijn,jbn->ibn", mmt, m, out=num)
        inv *= lam
        cof *= inv
        return np.subtract(num, cof, out=out), (bad if has_bad else None)


def quaternions_to_rotations(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rotation matrices ``(3, 3, n)`` of unit quaternions ``q (4, n)`` (order w, x, y, z), written
    into ``out`` (any strides) when given. (``q`` may also be ``(4, B, n)``, ``out (3, 3, B, n)``.)

    ``R[0, 0] = ((ww + xx) - yy) - zz``, ``R[0, 1] = 2 (xy - wz)``, ...: the ten products come from
    one outer product and every entry is written in place (22 whole-array operations instead of
    40; the same floating-point operations, so the same bits).
    """
    R = np.empty((3, 3) + q.shape[1:]) if out is None else out
    qq = q[:, None] * q[None, :]  # qq[i, j] = q_i q_j
    ww, xx, yy, zz = qq[0, 0], qq[1, 1], qq[2, 2], qq[3, 3]
    xy, xz, yz, wx, wy, wz = qq[1, 2], qq[1, 3], qq[2, 3], qq[0, 1], qq[0, 2], qq[0, 3]
    add, sub = np.add, np.subtract
    r = R[0, 0]
    add(ww, xx, out=r), sub(r, yy, out=r), sub(r, zz, out=r)
    r = R[1, 1]
    sub(ww, xx, out=r), add(r, yy, out=r), sub(r, zz, out=r)
    r = R[2, 2]
    sub(ww, xx, out=r), sub(r, yy, out=r), add(r, zz, out=r)
    for r, op, a, b in ((R[0, 1], sub, xy, wz), (R[1, 0], add, xy, wz), (R[0, 2], add, xz, wy),
                        (R[2, 0], sub, xz, wy), (R[1, 2], sub, yz, wx), (R[2, 1], add, yz, wx)):
        op(a, b, out=r)
        r *= 2.0
    return R


def rotations_to_quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(4, n)`` (w, x, y, z; ``w >= 0`` where it is not small) of rotations
    ``R (3, 3, n)``.

    Uses ``q ~ (1 + trace, R21 - R12, R02 - R20, R10 - R01)`` where ``1 + trace >= 0.5`` (angles below
    about 138 degrees) and the largest-component formula elsewhere.
    """
    n = R.shape[2]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    q = np.empty((4, n))
    np.add(tr, 1.0, out=q[0])
    np.subtract(R[2, 1], R[1, 2], out=q[1])
    np.subtract(R[0, 2], R[2, 0], out=q[2])
    np.subtract(R[1, 0], R[0, 1], out=q[3])
    if n and not _MIN(q[0]) >= 0.5:  # one reduction (NaN included) instead of a mask and any()
        large = ~(q[0] >= 0.5)
        q[:, large] = _quaternions_largest_component(R[:, :, large])
    q /= np.sqrt(_einsum("an,an->n", q, q))
    return q


def _quaternions_largest_component(R: np.ndarray) -> np.ndarray:
    """Unnormalised quaternions ``(4, k)`` of rotations ``(3, 3, k)``, built on their largest
    component (stable for any angle)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    diag4 = np.stack([1 + tr, 1 + R[0, 0] - R[1, 1] - R[2, 2], 1 - R[0, 0] + R[1, 1] - R[2, 2],
                      1 - R[0, 0] - R[1, 1] + R[2, 2]])
    # each row: a multiple of q by q_j (column j of 4 q q^T)
    cols = np.stack([
        np.stack([diag4[0], R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]),
        np.stack([R[2, 1] - R[1, 2], diag4[1], R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]]),
        np.stack([R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], diag4[2], R[1, 2] + R[2, 1]]),
        np.stack([R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], diag4[3]]),
    ])  # (4 candidates, 4 components, k)
    j = np.argmax(diag4, axis=0)
    return cols[j, :, np.arange(R.shape[2])].T
