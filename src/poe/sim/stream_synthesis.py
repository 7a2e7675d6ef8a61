"""Continuous audio of a moving finger: a time-varying transfer function applied by overlap-add.

The drive (the same white-noise excitation as :meth:`poe.sim.acoustics.AcousticModel.record`,
``ir_length`` samples of warm-up included) is cut into Hann frames of ``2 * hop`` samples at a hop
of ``hop`` samples (the periodic Hann window at 50 % overlap sums to exactly 1). Frame ``k`` is
convolved with the impulse responses of the shape at its centre time and the results are added::

    y = sum_k  h_k * (w_k x)            (input-side overlap-add, Crochiere / Allen-Rabiner)

so the sound emitted during a frame travels through the finger as it is during that frame. With a
constant response every ``h_k = h`` and ``y = h * sum_k w_k x = h * x``: the static synthesis
(tested against :meth:`~poe.sim.acoustics.AcousticModel.render`, to float rounding). The frame
(20 ms by default, ``MotionConfig.audio_hop_s = 10 ms``) is short against the motion (a servo move
takes ~0.5-1.5 s; at the cruise speed the pulley arc moves 0.38 mm and the tip about 1 mm per frame).
The response length stays ``ir_length`` (no truncation), so a constant shape gives the static audio.

The nuisances are the static twin's, drawn in the same order from the same streams, over the
whole stream instead of one clip: mic self-noise, room noise (one pink source, its spectrum shaped
over the stream), servo whine with the *time-varying* total tendon tension (sample by sample,
interpolated between frames). A stream exactly one clip long with a constant shape and temperature
draws the same numbers as ``record`` and gives the same audio (tested). The temperature drifts as a
random walk per synthesis frame, with the static twin's drift per 0.5 s scaled by
``sqrt(hop / 0.5 s)`` (the same diffusion rate).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.signal.windows import hann

from .acoustics import AcousticModel, _acoustic_rngs, adc_response

logger = logging.getLogger(__name__)

__all__ = ["ola_render", "synthesize_stream", "frame_times"]


def frame_times(n_samples: int, ir_length: int, hop: int, sr: float) -> np.ndarray:
    """Centre times (K,) in s (stream time, sample 0 at t = 0) of the overlap-add frames of a stream of
    ``n_samples`` samples with ``ir_length`` samples of warm-up (negative times are the warm-up)."""
    n_drive = n_samples + ir_length
    n_frames = -(-(n_drive + hop) // hop)            # frames at padded positions k * hop, k = 0..K-1
    return (np.arange(n_frames) * hop - ir_length) / float(sr)


def ola_render(drive: np.ndarray, responses, n_samples: int, hop: int, *, chunk: int = 32) -> np.ndarray:
    """Time-varying linear convolution of ``drive`` (n_samples + L,) by input-side overlap-add.

    Parameters
    ----------
    drive : (n_samples + L,) float
        As :meth:`AcousticModel.render` takes it: the first ``L`` samples are warm-up; output sample
        ``i`` is aligned with ``drive[i + L]``.
    responses : callable or (m, L) array
        ``responses(k_indices) -> (len(k), m, L)`` impulse responses of the frames ``k`` (their centre
        times are :func:`frame_times`), or one fixed (m, L) response.
    n_samples : int
    hop : int
        Frame hop (samples); frames are periodic Hann windows of ``2 * hop``.

    Returns
    -------
    (m, n_samples) float64
    """
    drive = np.asarray(drive, dtype=np.float64)
    if isinstance(responses, np.ndarray):
        fixed = responses
        responses = lambda ks: np.broadcast_to(fixed, (len(ks), *fixed.shape))  # noqa: E731
        m, L = fixed.shape
    else:
        first = responses(np.array([0]))
        m, L = first.shape[1:]
    if drive.shape != (n_samples + L,):
        raise ValueError(f"drive: expected shape ({n_samples + L},), got {drive.shape}")
    if hop < 1:
        raise ValueError(f"hop: expected >= 1 sample, got {hop}")
    w = hann(2 * hop, sym=False)
    n_frames = len(frame_times(n_samples, L, hop, 1.0))
    padded = np.zeros(n_frames * hop + 2 * hop)
    padded[hop:hop + len(drive)] = drive                 # frame k covers padded[k hop : k hop + 2 hop]
    nfft = next_fast_len(2 * hop + L - 1, real=True)
    # z = drive * h (full), y[i] = z[i + L]; frame k starts at drive index k hop - hop -> y index k hop - hop - L
    y = np.zeros((m, n_frames * hop + 2 * hop + L + nfft))
    base = hop + L                                       # y buffer index of output sample 0
    for s in range(0, n_frames, chunk):
        ks = np.arange(s, min(s + chunk, n_frames))
        seg = np.stack([padded[k * hop:k * hop + 2 * hop] for k in ks]) * w
        S = rfft(seg, nfft, axis=-1)                     # (c, nfft/2+1)
        Hk = rfft(np.asarray(responses(ks)), nfft, axis=-1)    # (c, m, nfft/2+1)
        out = irfft(Hk * S[:, None, :], nfft, axis=-1)[..., :2 * hop + L - 1]
        for j, k in enumerate(ks):
            start = k * hop - hop - L + base
            y[:, start:start + out.shape[-1]] += out[j]
    return y[:, base:base + n_samples]


def _room_noise(model: AcousticModel, rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    cfg = model.config
    w = np.fft.rfft(rng.standard_normal(n))
    fr = np.fft.rfftfreq(n, 1 / cfg.sr)
    pink = np.fft.irfft(w * adc_response(fr, cfg) / np.sqrt(np.maximum(fr, 20.0) / 20.0), n=n)
    pink *= cfg.nuisance("room_noise") / max(pink.std(), 1e-12)
    return pink[None, :] * (1 + 0.1 * rng.standard_normal((m, 1)))


def synthesize_stream(model: AcousticModel, shape_at, load_at, n_samples: int, rngs, *, hop: int,
                      temperature: float, drift_per_frame: float = 0.0, temperature_rng=None,
                      nuisances: bool = True, contact_at=None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous recording (m, n_samples) and loopback (1, n_samples) float64 of a moving finger.

    Parameters
    ----------
    model : AcousticModel
    shape_at : callable
        ``shape_at(t) -> (k, n, 3)`` deformed vertices at stream times ``t`` (k,) s (t < 0: warm-up).
    load_at : callable
        ``load_at(t) -> (k,)`` total tendon tension (N), for the servo whine.
    n_samples : int
    rngs : numpy Generator or mapping
        The acoustic streams (:data:`poe.sim.streams.ACOUSTIC_STREAMS`), as ``record`` takes them.
    hop : int
        Overlap-add hop (samples).
    temperature : float
        Start temperature (deg C); with ``drift_per_frame > 0`` a random walk per frame drawn from
        ``temperature_rng``.
    contact_at : callable, optional
        ``contact_at(t) -> (points (k, 3), depths (k,))``: the probe's first-touch point (NaN) and
        depth (mm, 0: no contact) at frame times ``t``; each frame's response then has the contact
        damping of :meth:`AcousticModel.transfer`. None: no contact (the stream without an arm).
    """
    cfg = model.config
    rs = _acoustic_rngs(rngs)
    L = int(cfg.ir_length)
    e = model.excitation(n_samples + L, rs["excitation"]) * cfg.level
    times = frame_times(n_samples, L, hop, cfg.sr)
    temps = np.full(len(times), float(temperature))
    if drift_per_frame > 0:
        steps = drift_per_frame * temperature_rng.standard_normal(len(times))
        steps[times <= 0] = 0.0                          # warm-up at the start temperature
        temps = temperature + np.cumsum(steps)
    cache: dict = {}

    def responses(ks):
        tk = np.maximum(times[ks], 0.0)
        V = shape_at(tk)
        touch = None if contact_at is None else contact_at(tk)
        out = []
        for j, (k, v) in enumerate(zip(ks, V)):
            if touch is None or not touch[1][j] > 0:
                key, kw = (v.tobytes(), temps[k]), {}
            else:
                key = (v.tobytes(), temps[k], touch[0][j].tobytes(), float(touch[1][j]))
                kw = {"contact_point": touch[0][j], "contact_depth": float(touch[1][j])}
            if key not in cache:
                cache.clear()                            # consecutive frames only: holds reuse their response
                cache[key] = model.impulse_response(v, temperature=temps[k], device=nuisances, **kw)
            out.append(cache[key])
        return np.stack(out)

    y = ola_render(e, responses, n_samples, hop)
    ref = model.loopback(e, n_samples)
    if not nuisances:
        return y, ref
    m = y.shape[0]
    y = y + cfg.nuisance("self_noise") * rs["self_noise"].standard_normal((m, n_samples))
    y = y + _room_noise(model, rs["room_noise"], m, n_samples)
    wr = rs["servo_whine"]
    jitter, phases, gains = wr.standard_normal(), wr.uniform(0, 2 * np.pi, 4), wr.standard_normal((m, 1))
    if cfg.nuisance("servo_noise") > 0:
        t = np.arange(n_samples) / cfg.sr
        load = np.asarray(load_at(t), dtype=np.float64)
        f0 = cfg.servo_fundamental * (1 + 0.01 * jitter)
        whine = sum(np.sin(2 * np.pi * h * f0 * t + phases[h - 1]) / h for h in range(1, 5))
        y = y + cfg.nuisance("servo_noise") * (load * whine)[None, :] * (1 + 0.2 * gains)
    return y, ref
