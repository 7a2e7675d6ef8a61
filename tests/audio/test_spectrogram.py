"""average_spectrogram / power_spectrogram against scipy.signal.spectrogram and analytic spectra."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from poe.audio import average_spectrogram, band_bins, fft_frequencies, frame_count, power_spectrogram

SR = 16000


def _scipy_psd(x, sr, n_fft, hop, window, detrend=True, scaling="density"):
    f, _, s = scipy.signal.spectrogram(
        x, fs=sr, window=window, nperseg=n_fft, noverlap=n_fft - hop,
        detrend="constant" if detrend else False, scaling=scaling, mode="psd",
    )
    return f, s


@pytest.fixture(scope="module")
def noise():
    return np.random.default_rng(1).uniform(-0.5, 0.5, size=(6, 4000))


@pytest.mark.parametrize(
    "n_fft, hop, window, detrend, scaling",
    [
        (168, 84, ("tukey", 0.25), True, "density"),
        (256, 224, ("tukey", 0.25), True, "density"),  # scipy's own defaults
        (171, 50, "hann", False, "spectrum"),  # odd n_fft: no Nyquist bin
        (128, 128, "boxcar", True, "spectrum"),
    ],
)
def test_average_spectrogram_matches_scipy(noise, n_fft, hop, window, detrend, scaling):
    f, s = _scipy_psd(noise, SR, n_fft, hop, window, detrend, scaling)
    ours = average_spectrogram(noise, SR, n_fft=n_fft, hop_length=hop, window=window,
                               detrend=detrend, scaling=scaling)
    assert ours.shape == (6, len(f))
    np.testing.assert_allclose(ours, s.mean(axis=-1), rtol=1e-10, atol=0)
    np.testing.assert_allclose(fft_frequencies(SR, n_fft), f)


def test_power_spectrogram_matches_scipy_frames(noise):
    f, s = _scipy_psd(noise, SR, 168, 84, ("tukey", 0.25))
    ours = power_spectrogram(noise, SR, n_fft=168, hop_length=84)
    assert ours.shape == s.shape == (6, 85, frame_count(4000, 168, 84))
    np.testing.assert_allclose(ours, s, rtol=1e-10)


def test_band_and_db(noise):
    full = average_spectrogram(noise, SR)
    freqs = fft_frequencies(SR, 168)
    keep = (freqs >= 1000.0) & (freqs <= 4000.0)
    band = average_spectrogram(noise, SR, fmin=1000.0, fmax=4000.0)
    np.testing.assert_allclose(band, full[:, keep])
    db = average_spectrogram(noise, SR, fmin=1000.0, fmax=4000.0, db=True)
    np.testing.assert_allclose(db, 10 * np.log10(full[:, keep]))
    # fmax exactly at Nyquist keeps the Nyquist bin despite rounding of the bin frequency
    assert band_bins(SR, 168, 50.0, 8000.0) == slice(1, 85)


@pytest.mark.parametrize("window", ["hann", "boxcar"])
def test_sine_at_bin_centre_has_power_a2_over_2(window):
    # one-sided power spectrum of A sin(2 pi f t) at a bin centre is A^2 / 2 in that bin
    n_fft, k, amp = 160, 12, 0.6
    t = np.arange(4000) / SR
    x = amp * np.sin(2 * np.pi * (k * SR / n_fft) * t)[None]
    spec = average_spectrogram(x, SR, n_fft=n_fft, hop_length=40, window=window, scaling="spectrum")
    assert spec[0, k] == pytest.approx(amp**2 / 2, rel=1e-9)
    assert spec[0].argmax() == k
    # density scaling: the same power spread over the window's noise bandwidth
    dens = average_spectrogram(x, SR, n_fft=n_fft, hop_length=40, window=window, scaling="density")
    w = scipy.signal.get_window(window, n_fft)
    enbw = SR * np.sum(w**2) / np.sum(w) ** 2
    assert dens[0, k] == pytest.approx(amp**2 / 2 / enbw, rel=1e-9)


def test_int16_is_scaled(noise):
    ints = np.round(noise * 32767).astype(np.int16)
    np.testing.assert_allclose(
        average_spectrogram(ints, SR), average_spectrogram(ints.astype(np.float64) / 32768.0, SR), rtol=1e-12
    )


def test_leading_dimensions(noise):
    batch = np.stack([noise, noise[::-1]])
    out = average_spectrogram(batch, SR)
    assert out.shape == (2, 6, 85)
    np.testing.assert_allclose(out[1], average_spectrogram(noise[::-1], SR))


def test_bad_input():
    with pytest.raises(ValueError, match=r"audio: expected at least 168 samples \(shape \(\.\.\., samples\)\), got \(6, 100\)"):
        average_spectrogram(np.zeros((6, 100)), SR)
    with pytest.raises(ValueError, match=r"audio: contains NaN or inf in channels \[0, 1, 2, 3, 4, 5\]"):
        average_spectrogram(np.full((6, 400), np.nan), SR)
    with pytest.raises(ValueError, match=r"audio: float audio must lie in \[-1, 1\], got max \|x\| = 2"):
        average_spectrogram(np.full((6, 400), 2.0), SR)
    with pytest.raises(ValueError, match=r"audio: expected shape \(\.\.\., samples\), got \(\)"):
        average_spectrogram(np.float64(0.5), SR)
    with pytest.raises(ValueError, match="keeps no FFT bin"):
        average_spectrogram(np.zeros((6, 400)), SR, fmin=10.0, fmax=20.0)
    with pytest.raises(ValueError, match="n_fft: expected an int >= 2"):
        average_spectrogram(np.zeros((6, 400)), SR, n_fft=1)
    with pytest.raises(ValueError, match="expected int16 or float32/float64"):
        average_spectrogram(np.zeros((6, 400), dtype=np.int32), SR)
    with pytest.raises(ValueError, match="window: expected shape"):
        average_spectrogram(np.zeros((6, 400)), SR, window=np.ones(5))
