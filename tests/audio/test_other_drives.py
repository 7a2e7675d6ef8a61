"""The multiple-input transfer (``FeatureConfig.other_drives``) against an analytic case and a naive
per-bin least squares over the frames."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from poe.audio import FeatureConfig, FeatureExtractor, StreamingFeatureExtractor
from poe.audio.transfer import frame_moments, level_from_moments

SR = 16000


def _mix(rng, n, firs, noise=0.0):
    """G independent drives x (G, n) and six mics y = sum_a firs[a, m] * x_a + noise."""
    g, _, taps = firs.shape
    x = 0.1 * rng.standard_normal((g, n + taps))
    y = np.zeros((6, n))
    for a in range(g):
        for m in range(6):
            y[m] += np.convolve(x[a], firs[a, m])[taps: taps + n]
    return y + noise * rng.standard_normal(y.shape), x[:, taps:]


def _naive_own_h2(y, x, n_fft=168, hop=84):
    """|H_own|^2 (6, 84): per bin, least squares of the mic's frame spectra on the drives' (own first)."""
    win = scipy.signal.get_window(("tukey", 0.25), n_fft)
    n_frames = 1 + (y.shape[1] - n_fft) // hop

    def frames(s):
        out = []
        for t in range(n_frames):
            seg = s[t * hop: t * hop + n_fft]
            out.append(np.fft.rfft((seg - seg.mean()) * win))
        return np.array(out)  # (T, 85)

    X = np.stack([frames(s) for s in x], axis=-1)  # (T, 85, G)
    h2 = np.zeros((6, 84))
    for m in range(6):
        Y = frames(y[m])
        for f in range(1, 85):
            coef = np.linalg.lstsq(X[:, f, :], Y[:, f], rcond=None)[0]
            h2[m, f - 1] = abs(coef[0]) ** 2
    return h2


def test_instantaneous_mix_gives_the_own_gain_exactly():
    """y_m = a_m x_0 + b_m x_1 + c_m x_2: the own |H|^2 is a_m^2 in every bin; the single-drive H1 is not."""
    rng = np.random.default_rng(11)
    gains = rng.uniform(0.3, 1.5, (3, 6, 1))
    bg_gains = rng.uniform(0.3, 1.5, (3, 6, 1))
    bg, bg_x = _mix(rng, SR, bg_gains)
    y, x = _mix(rng, 4000, gains)
    fx = FeatureExtractor(FeatureConfig(kind="transfer", other_drives=2), bg, background_reference=bg_x)
    feats = fx.transform(y, reference=x).reshape(6, 84)
    truth = 20 * np.log10(gains[0, :, 0] / bg_gains[0, :, 0])
    np.testing.assert_allclose(feats, np.repeat(truth[:, None], 84, axis=1), atol=1e-7)
    single = FeatureExtractor(FeatureConfig(kind="transfer"), bg, background_reference=bg_x[:1])
    off = single.transform(y, reference=x[:1]).reshape(6, 84) - truth[:, None]
    assert np.abs(off).max() > 0.5  # the others' sound leaks into the single-drive estimate


def test_own_transfer_equals_naive_least_squares_per_bin():
    rng = np.random.default_rng(12)
    firs = rng.normal(0.0, 0.5, (3, 6, 6))
    y, x = _mix(rng, 4000, firs, noise=0.02)
    fx = FeatureExtractor(FeatureConfig(kind="transfer", other_drives=2), *_mix(rng, SR, firs)[0:1],
                          background_reference=_mix(rng, SR, firs)[1])
    avg = fx.moments(fx.prepare(y), fx.prepare_reference(x, 4000))
    got = level_from_moments("transfer", avg, 6, drives=3)
    np.testing.assert_allclose(got, _naive_own_h2(y, x), rtol=1e-8, atol=1e-14)


def test_one_drive_is_the_single_drive_path_and_silent_others_drop_out():
    rng = np.random.default_rng(13)
    firs = rng.normal(0.0, 0.5, (1, 6, 5))
    bg, bg_x = _mix(rng, SR, firs)
    y, x = _mix(rng, 4000, firs, noise=0.05)
    single = FeatureExtractor(FeatureConfig(kind="transfer"), bg, background_reference=bg_x)
    want = single.transform(y, reference=x)
    # rows of one drive: the layout of the single-drive kinds (1 + 2 M rows)
    fe = single.front_end
    assert frame_moments(fe, y, x[0], "transfer").shape[0] == 13
    np.testing.assert_array_equal(frame_moments(fe, y, x[0], "transfer"), frame_moments(fe, y, x, "transfer"))
    # another drive that is silent throughout: the pseudo-inverse drops it, H is the single H1
    zero = np.zeros_like(x)
    multi = FeatureExtractor(FeatureConfig(kind="transfer", other_drives=1), bg,
                             background_reference=np.concatenate([bg_x, np.zeros_like(bg_x)]))
    np.testing.assert_allclose(multi.transform(y, reference=np.concatenate([x, zero])), want, rtol=1e-9, atol=1e-9)


def test_reference_groups_are_averaged_per_drive():
    """Two loopback channels per speaker (r = 4 for 2 drives): each group's mean is its drive."""
    rng = np.random.default_rng(14)
    firs = rng.normal(0.0, 0.5, (2, 6, 4))
    bg, bg_x = _mix(rng, SR, firs)
    y, x = _mix(rng, 4000, firs, noise=0.01)
    fx = FeatureExtractor(FeatureConfig(kind="transfer", other_drives=1), bg, background_reference=bg_x)
    want = fx.transform(y, reference=x)
    d = 0.001 * rng.standard_normal(x.shape)
    ref4 = np.stack([x[0] + d[0], x[0] - d[0], x[1] + d[1], x[1] - d[1]])
    np.testing.assert_allclose(fx.transform(y, reference=ref4), want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("reuse", [True, False])
def test_stream_equals_batch_with_other_drives(reuse):
    rng = np.random.default_rng(15)
    firs = rng.normal(0.0, 0.5, (3, 6, 4))
    bg, bg_x = _mix(rng, SR, firs)
    fx = FeatureExtractor(FeatureConfig(kind="transfer", other_drives=2), bg, background_reference=bg_x)
    y, x = _mix(rng, 9000, firs, noise=0.01)
    sx = StreamingFeatureExtractor(fx, 1 / 30, reuse_frames=reuse)
    out, pos = [], 0
    for n in (1000, 37, 2500, 3, 5460):
        out += sx.push(y[:, pos: pos + n], reference=x[:, pos: pos + n])
        pos += n
    end = sx.latest_end
    start = end - sx.window_samples
    np.testing.assert_allclose(out[-1], fx.transform(y[:, start:end], reference=x[:, start:end]),
                               rtol=1e-9, atol=1e-9)


def test_other_drives_errors_quote_what_is_expected():
    with pytest.raises(ValueError, match=r"other_drives: the multiple-input transfer is defined for "
                                         r"kind='transfer'; got other_drives=1 with kind='power'"):
        FeatureConfig(other_drives=1)
    with pytest.raises(ValueError, match="other_drives"):
        FeatureConfig(kind="transfer", other_drives=-1)
    rng = np.random.default_rng(16)
    bg, bg_x = _mix(rng, SR, np.ones((3, 6, 1)))
    with pytest.raises(ValueError, match=r"background_reference: expected r a multiple of 1 \+ other_drives = 3 "
                                         r"\(the own speaker's channels, then each other speaker's\), got shape "
                                         r"\(2, 16000\)"):
        FeatureExtractor(FeatureConfig(kind="transfer", other_drives=2), bg, background_reference=bg_x[:2])


def test_averaged_moments_equal_the_average_of_frame_moments():
    """The batch path's per-bin matrix products against the streaming path's per-frame rows, averaged."""
    from poe.audio.transfer import averaged_moments

    rng = np.random.default_rng(17)
    fe = FeatureConfig(kind="transfer", other_drives=2).front_end()
    y, x = rng.standard_normal((2, 6, 4000)), rng.standard_normal((2, 3, 4000))
    want = fe.average(frame_moments(fe, y, x, "transfer"))
    got = averaged_moments(fe, y, x)
    assert got.shape == want.shape == (2, 9 + 6 + 18, 84)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
