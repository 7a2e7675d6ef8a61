"""The per-window rewrite of the streaming features (issue 26) keeps every bit: the streaming and
the batch features against the frozen implementation in benchmarks/stream_features.py, and the new
helpers (:func:`feature_rows`, :func:`moments_from_spectrum`) against naive oracles."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from poe.audio import FeatureConfig, FeatureExtractor, StreamingFeatureExtractor
from poe.audio import transfer as kinds

_BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "stream_features.py"


@pytest.fixture(scope="module")
def frozen():
    spec = importlib.util.spec_from_file_location("_stream_features_bench", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _setup(kind, drives=1, channels_per_drive=1, seed=0, n=24000, **cfg):
    """An extractor, mics (6, n) and loopback (r, n) of drives heard with crosstalk and noise."""
    rng = np.random.default_rng(seed)
    x = 0.3 * rng.uniform(-1, 1, (drives, n + 16000))
    y = np.clip(rng.standard_normal((6, drives)) @ x * 0.2 + 0.01 * rng.standard_normal((6, n + 16000)), -1, 1)
    r = drives * channels_per_drive
    ref = np.repeat(x, channels_per_drive, axis=0) + 1e-3 * rng.standard_normal((r, n + 16000))
    ref = np.clip(ref, -1, 1)
    c = FeatureConfig(kind=kind, other_drives=drives - 1, **cfg)
    fx = FeatureExtractor(c, y[:, :16000], background_reference=ref[:, :16000])
    return fx, y[:, 16000:], ref[:, 16000:]


def _feed(stream, y, ref, sizes):
    out, pos = [], 0
    for size in sizes:
        out += stream.push(y[:, pos : pos + size], ref[:, pos : pos + size])
        pos += size
    return out


CASES = [("transfer", 3, 1), ("transfer", 3, 2), ("transfer", 1, 1), ("transfer", 1, 2),
         ("transfer+coherence", 1, 1), ("relative", 1, 2)]


@pytest.mark.parametrize("kind,drives,per", CASES)
def test_stream_equals_frozen(frozen, kind, drives, per):
    fx, y, ref = _setup(kind, drives, per)
    rng = np.random.default_rng(1)
    hop_blocks = [3948] + [504] * 30
    odd_blocks = [0, 1, 83, 5000, 7, 504, 0, 1300, 2600, 911, 4100, 30] * 2   # wraps, several windows per block
    for sizes in (hop_blocks, odd_blocks, list(rng.integers(0, 900, 40))):
        new = StreamingFeatureExtractor(fx)
        old = frozen.OldStream(new)
        got = _feed(new, y, ref, sizes)
        want = []
        pos = 0
        for size in sizes:
            want += old.push(y[:, pos : pos + size], ref[:, pos : pos + size])
            pos += size
        assert len(got) == len(want) > 0
        assert all(np.array_equal(a, b) for a, b in zip(got, want))


def test_stream_one_bin_equals_frozen(frozen):
    """One kept bin (numpy may then reduce along the frames, pairwise): the same bits."""
    fx, y, ref = _setup("transfer", 3, fmin=7950.0)
    assert fx.config.n_freqs == 1
    new = StreamingFeatureExtractor(fx)
    old = frozen.OldStream(new)
    sizes = [3948] + [504] * 12
    got = _feed(new, y, ref, sizes)
    want, pos = [], 0
    for size in sizes:
        want += old.push(y[:, pos : pos + size], ref[:, pos : pos + size])
        pos += size
    assert all(np.array_equal(a, b) for a, b in zip(got, want))


@pytest.mark.parametrize("kind,drives,per", CASES)
def test_batch_equals_frozen(frozen, kind, drives, per):
    fx, y, ref = _setup(kind, drives, per, n=12000)
    starts = range(0, 8000, 700)
    clips = np.stack([y[:, s : s + 4000] for s in starts])
    refs = np.stack([ref[:, s : s + 4000] for s in starts])
    assert np.array_equal(fx.transform_batch(clips, reference=refs), frozen.old_transform_batch(fx, clips, refs))
    one = frozen.old_transform_batch(fx, clips[3:4], refs[3:4])[0]
    assert np.array_equal(fx.transform(clips[3], reference=refs[3]), one)


def test_frame_power_equals_frozen(frozen):
    """The power kinds' frames (as_strided / ndarray view, the mean as reduce + divide): the same bits,
    contiguous, strided and batched."""
    fe = FeatureConfig().front_end()
    x = np.random.default_rng(2).uniform(-1, 1, (3, 8, 4000))
    for arr in (x, x[:, ::2], x[..., 1:], x[0]):
        old = frozen.old_frame_spectrum(fe, arr)
        assert np.array_equal(fe.frame_spectrum(arr), old)
        assert np.array_equal(fe.frame_power(arr), old.real**2 + old.imag**2)


def test_moments_from_spectrum_out_and_power(frozen):
    fx, y, ref = _setup("transfer", 3, n=4000)
    fe = fx.front_end
    spec = fe.frame_spectrum(np.concatenate([y, ref], axis=0))
    want = frozen.old_frame_moments(fe, y, ref, "transfer")
    assert np.array_equal(kinds.moments_from_spectrum(spec, 6, "transfer"), want)
    out = np.full(want.shape, 7.0 + 0j)
    kinds.moments_from_spectrum(spec, 6, "transfer", out=out, power=False)
    assert np.all(out[9:15] == 7.0)                       # the |Y|^2 rows left as they were
    assert np.array_equal(out[:9], want[:9]) and np.array_equal(out[15:], want[15:])
    with pytest.raises(ValueError, match=r"out: expected a complex128 array of shape \(33, 46, 84\)"):
        kinds.moments_from_spectrum(spec, 6, "transfer", out=np.zeros((32, 46, 84), complex))
    with pytest.raises(ValueError, match="power=False: needs out="):
        kinds.moments_from_spectrum(spec, 6, "transfer", power=False)
    with pytest.raises(ValueError, match="kind: expected one of"):
        kinds.moments_from_spectrum(spec, 6, "power")


@pytest.mark.parametrize("kind,drives", [("transfer", 3), ("transfer", 1), ("transfer+coherence", 1),
                                         ("relative", 1)])
def test_feature_rows_are_the_rows_read(kind, drives):
    """NaN in every row outside feature_rows leaves the features alone; NaN in any row inside reaches them."""
    fx, y, ref = _setup(kind, drives, n=4000)
    avg = fx.moments(fx.prepare(y), fx.prepare_reference(ref, y.shape[1]))
    want = fx.features_from_moments(avg)
    used = np.zeros(avg.shape[0], bool)
    for b in kinds.feature_rows(kind, 6, drives):
        used[b] = True
    poisoned = avg.copy()
    poisoned[~used] = np.nan
    assert np.array_equal(fx.features_from_moments(poisoned), want)
    unread = {"transfer": set(range(drives**2, drives**2 + 6)), "relative": {1, 2, 3, 4, 5, 6, 13}}.get(kind, set())
    for r in range(avg.shape[0]):   # every row but S_yy (and relative's reference row: constants) is read
        bad = avg.copy()
        bad[r] *= 3 + 1j
        assert np.array_equal(fx.features_from_moments(bad), want) == (r in unread), f"row {r}"
        assert used[r] or r in unread
    assert kinds.feature_rows("power", 6) == (slice(0, 6),)


def _coherence_matrices(rng, f, g, silent=()):
    """Unit-diagonal Hermitian (f, g, g) matrices (a drive in ``silent`` as own_transfer leaves it: identity)."""
    z = rng.standard_normal((f, g, 3 * g)) + 1j * rng.standard_normal((f, g, 3 * g))
    s = z @ np.conj(np.swapaxes(z, -1, -2))
    d = 1 / np.sqrt(np.diagonal(s, axis1=-2, axis2=-1).real)
    s = d[..., :, None] * s * d[..., None, :]
    for k in silent:
        s[:, k, :] = s[:, :, k] = 0
        s[:, k, k] = 1
    return s


@pytest.mark.parametrize("g,silent", [(1, ()), (2, ()), (3, ()), (3, (1,))])
def test_first_row_of_inverse_against_inv(g, silent):
    s = _coherence_matrices(np.random.default_rng(4), 84, g, silent)
    want = np.linalg.inv(s)[:, 0, :]
    np.testing.assert_allclose(kinds.first_row_of_inverse(s), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kinds.first_row_of_inverse(s.real), np.linalg.inv(s.real)[:, 0, :], rtol=1e-12)


def test_first_row_of_inverse_errors():
    with pytest.raises(np.linalg.LinAlgError, match="Singular matrix"):
        kinds.first_row_of_inverse(np.ones((2, 3, 3), complex))
    with pytest.raises(ValueError, match=r"a: expected shape \(\.\.\., G, G\) with G in 1..3, got \(4, 4\)"):
        kinds.first_row_of_inverse(np.eye(4))
    with pytest.raises(ValueError, match=r"got \(3,\)"):
        kinds.first_row_of_inverse(np.ones(3))
    with pytest.raises(ValueError, match=r"inverse: expected one of \('lapack', 'adjugate'\), got 'qr'"):
        kinds.own_transfer(np.zeros((33, 84), complex), 6, 3, inverse="qr")


def test_stream_adjugate_is_opt_in_and_close(frozen):
    fx, y, ref = _setup("transfer", 3)
    with pytest.raises(ValueError, match=r"inverse: expected one of \('lapack', 'adjugate'\), got 'LU'"):
        StreamingFeatureExtractor(fx, inverse="LU")
    sizes = [3948] + [504] * 20
    default = _feed(StreamingFeatureExtractor(fx), y, ref, sizes)
    adj = _feed(StreamingFeatureExtractor(fx, inverse="adjugate"), y, ref, sizes)
    np.testing.assert_allclose(np.array(adj), np.array(default), rtol=0, atol=1e-9)
    assert not np.array_equal(np.array(adj), np.array(default))   # a different rounding (so: opt-in)
    # four drives: the adjugate is not used (LAPACK, the same bits)
    fx4, y4, ref4 = _setup("transfer", 4)
    sizes = [3948] + [504] * 4
    assert np.array_equal(np.array(_feed(StreamingFeatureExtractor(fx4, inverse="adjugate"), y4, ref4, sizes)),
                          np.array(_feed(StreamingFeatureExtractor(fx4), y4, ref4, sizes)))
