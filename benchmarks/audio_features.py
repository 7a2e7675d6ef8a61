"""Speed of the acoustic features (poe.audio) against a direct scipy computation.

Measures, at 16 kHz with the default FeatureConfig (504 values):

- one frame: features of six 0.25 s clips (one (6, 4000) recording) with
  ``FeatureExtractor.transform``, and the same features computed with
  ``scipy.signal.spectrogram`` (the reference) in the same run;
- a batch: ``transform_batch`` on many clips, per clip;
- streaming: ``StreamingFeatureExtractor.push`` with 1/30 s blocks, per output vector,
  with and without reuse of the per-frame FFTs;
- microphone health: ``MicHealthMonitor.check`` of one clip;
- every feature kind (``FeatureConfig.kind``: power, transfer, transfer+coherence, relative,
  power_relative) on one (6, 4000) clip with its (2, 4000) reference, per clip and per streamed
  vector, against a reference implementation of the same kind measured in the same run: the same
  values per clip from ``scipy.signal.spectrogram`` (power kinds) or ``scipy.signal.csd`` /
  ``coherence`` (drive-referenced kinds), checked equal first; min and median over rounds, the
  load average before and after (on a shared machine the times are wall-clock and load-dependent).

With ``--dataset PATH`` (a format-v1 dataset, e.g. the twin's ``data/sim/default-*.h5``) it also
prints the health levels of every clip relative to the dataset's background (the margins behind
``MicHealthConfig``'s defaults) and how often each microphone, zeroed or scaled by 0.01, is
reported ``dead``.

Run: ``python benchmarks/audio_features.py [--repeat 2000] [--batch 1024] [--dataset PATH] [--kinds-only]``
(one core: the script sets ``OMP_NUM_THREADS`` etc. to 1 unless given, and runs under
``threadpoolctl.threadpool_limits(1)``; scipy.fft is single-threaded by default).
Target (issue 4, issue 22 for every kind): under 1 ms per 0.25 s clip.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, before numpy loads its pools

import numpy as np
import scipy.signal

from poe.audio import FEATURE_KINDS, FeatureConfig, FeatureExtractor, MicHealthMonitor, StreamingFeatureExtractor


def _best_per_call(fn, repeat: int, rounds: int = 5) -> float:
    """Best-of-``rounds`` mean seconds per call over ``repeat`` calls."""
    fn()
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1000, help="calls per timing round")
    ap.add_argument("--batch", type=int, default=1024, help="clips for transform_batch")
    ap.add_argument("--stream-seconds", type=float, default=10.0)
    ap.add_argument("--dataset", default=None, help="format-v1 dataset for the health-level statistics")
    ap.add_argument("--kinds-only", action="store_true", help="only the feature-kinds table")
    ap.add_argument("--rounds", type=int, default=7, help="timing rounds of the kinds table (min / median)")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        _main(args)


def _main(args) -> None:
    if args.kinds_only:
        rng = np.random.default_rng(0)
        kinds_table(rng, (0.05 * rng.standard_normal((6, 16000))).clip(-1, 1), args.repeat, args.stream_seconds,
                    args.rounds)
        return

    cfg = FeatureConfig()
    rng = np.random.default_rng(0)
    background = (0.05 * rng.standard_normal((6, cfg.sr))).clip(-1, 1)
    clip = (0.1 * rng.standard_normal((6, cfg.clip_samples))).clip(-1, 1)
    fx = FeatureExtractor(cfg, background, sr=cfg.sr)

    kw = dict(fs=cfg.sr, window=cfg.window_spec, nperseg=cfg.n_fft, noverlap=cfg.n_fft - cfg.hop_length)
    _, _, s_bg = scipy.signal.spectrogram(background, **kw)
    bg_db = 10 * np.log10(s_bg.mean(-1))[:, cfg.band]

    def scipy_features():
        _, _, s = scipy.signal.spectrogram(clip, **kw)
        return (10 * np.log10(s.mean(-1))[:, cfg.band] - bg_db).ravel()

    np.testing.assert_allclose(fx.transform(clip), scipy_features(), rtol=1e-9, atol=1e-9)

    t_ours = _best_per_call(lambda: fx.transform(clip), args.repeat)
    t_scipy = _best_per_call(scipy_features, args.repeat)
    t_construct = _best_per_call(lambda: FeatureExtractor(cfg, background), max(1, args.repeat // 10))
    clips = (0.1 * rng.standard_normal((args.batch, 6, cfg.clip_samples))).clip(-1, 1)
    t_batch = _best_per_call(lambda: fx.transform_batch(clips), 1, rounds=3) / args.batch

    monitor = MicHealthMonitor(background, cfg.sr, front_end=fx.front_end)
    t_health = _best_per_call(lambda: monitor.check(clip), args.repeat)

    n_stream = int(args.stream_seconds * cfg.sr)
    stream = (0.1 * rng.standard_normal((6, n_stream))).clip(-1, 1)
    block = int(round(cfg.sr / 30))
    stream_rows = []
    for reuse in (True, False):
        def run(reuse=reuse):
            sx = StreamingFeatureExtractor(fx, hop_seconds=1 / 30, reuse_frames=reuse)
            n_out = 0
            for start in range(0, n_stream, block):
                n_out += len(sx.push(stream[:, start : start + block]))
            return sx, n_out

        sx, n_out = run()
        t_total = _best_per_call(run, 1, rounds=3)
        stream_rows.append((reuse, sx.hop_samples, n_out, t_total / n_out, t_total / (n_stream / block)))

    print(f"poe.audio features, default config: sr={cfg.sr} Hz, n_fft={cfg.n_fft}, hop={cfg.hop_length}, "
          f"dim={fx.dim}, {fx.n_frames(cfg.clip_samples)} frames per 0.25 s clip")
    print(f"{'case':44s} {'time':>12s}")
    print(f"{'transform, six 0.25 s clips (one frame)':44s} {t_ours * 1e3:9.3f} ms")
    print(f"{'scipy.signal.spectrogram reference, same':44s} {t_scipy * 1e3:9.3f} ms")
    print(f"{'  ratio poe / scipy':44s} {t_ours / t_scipy:9.2f} x")
    print(f"{f'transform_batch, per frame (batch {args.batch})':44s} {t_batch * 1e3:9.3f} ms")
    print(f"{'FeatureExtractor(config, 1 s background)':44s} {t_construct * 1e3:9.3f} ms")
    for reuse, hop, n_out, per_out, per_push in stream_rows:
        name = f"stream, reuse_frames={reuse}, hop {hop} samples"
        print(f"{name:44s} {per_out * 1e3:9.3f} ms per vector ({n_out} vectors, {per_push * 1e3:.3f} ms per 1/30 s push)")
    print(f"{'MicHealthMonitor.check, one (6, 4000) clip':44s} {t_health * 1e3:9.3f} ms")
    print(f"{'  ratio health / transform':44s} {t_health / t_ours:9.2f} x")
    kinds_table(rng, background, args.repeat, args.stream_seconds, args.rounds)
    if args.dataset:
        health_levels(args.dataset)


def _timings(fn, repeat: int, rounds: int) -> tuple[float, float, float]:
    """(wall min, wall median, CPU min) over ``rounds`` of the mean seconds per call of ``repeat``
    calls; CPU is this process's (``time.process_time``): on a loaded machine it leaves out the
    time spent waiting for a core, which the wall clock counts."""
    fn()
    wall, cpu = [], []
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(repeat):
            fn()
        wall.append((time.perf_counter() - t0) / repeat)
        cpu.append((time.process_time() - c0) / repeat)
    return float(np.min(wall)), float(np.median(wall)), float(np.min(cpu))


def _scipy_reference(kind: str, cfg: FeatureConfig, background, bg_ref):
    """A per-clip implementation of ``kind`` straight from scipy.signal (spectrogram for the power kinds;
    csd / coherence for the drive-referenced ones), with the background level precomputed as ours is.
    Returns ``fn(clip, ref) -> (dim,)`` in our microphone-major layout."""
    welch = dict(fs=cfg.sr, window=cfg.window_spec, nperseg=cfg.n_fft, noverlap=cfg.n_fft - cfg.hop_length)
    keep = cfg.band
    if kind in ("power", "power_relative"):
        _, _, s_bg = scipy.signal.spectrogram(background, **welch)
        bg_db = 10 * np.log10(s_bg.mean(-1))[:, keep]

        def power(clip, ref):
            _, _, s = scipy.signal.spectrogram(clip, **welch)
            out = 10 * np.log10(s.mean(-1))[:, keep] - bg_db
            return (out - out.mean(0) if kind == "power_relative" else out).ravel()
        return power

    def h1_db(y, x):
        _, sxx = scipy.signal.csd(x, x, **welch)
        _, sxy = scipy.signal.csd(x, y, **welch)
        return (20 * np.log10(np.abs(sxy / sxx.real)))[:, keep]

    bg_db = h1_db(background, bg_ref.mean(0))

    def transfer(clip, ref):
        x = ref.mean(0)
        out = h1_db(clip, x) - bg_db
        if kind == "transfer":
            return out.ravel()
        if kind == "transfer+coherence":
            _, coh = scipy.signal.coherence(x, clip, **{k: v for k, v in welch.items()})
            return np.stack([out, coh[:, keep]], 1).ravel()
        _, s = scipy.signal.csd(clip, clip[0], **welch)
        phase = np.angle(s[:, keep])
        phase[0] = 0.0
        return np.stack([out - out.mean(0), np.cos(phase), np.sin(phase)], 1).ravel()
    return transfer


def kinds_table(rng, background, repeat: int, stream_seconds: float, rounds: int = 7) -> None:
    """Per-clip and per-streamed-vector time of every feature kind against its scipy.signal reference
    (the same values from ``scipy.signal.spectrogram`` / ``csd`` / ``coherence`` per clip, checked
    equal first), measured in the same run; min and median over ``rounds`` rounds of ``repeat`` calls."""
    cfg = FeatureConfig()
    n = cfg.clip_samples
    drive = 0.1 * rng.standard_normal(n + cfg.sr + 2)
    bg_ref = np.repeat(drive[None, :cfg.sr], 2, axis=0)
    ref = np.repeat(drive[None, cfg.sr: cfg.sr + n], 2, axis=0)
    clip = (np.stack([np.convolve(ref[0], [1.0, 0.1 * m, -0.2])[:n] for m in range(6)])
            + 0.01 * rng.standard_normal((6, n))).clip(-1, 1)
    bg_clip = (np.stack([np.convolve(bg_ref[0], [1.0, 0.1 * m, -0.2])[:cfg.sr] for m in range(6)])
               + 0.01 * rng.standard_normal((6, cfg.sr))).clip(-1, 1)
    n_stream = int(stream_seconds * cfg.sr)
    stream = (0.1 * rng.standard_normal((8, n_stream))).clip(-1, 1)
    block = int(round(cfg.sr / 30))
    load0 = os.getloadavg()[0]
    rows = []
    for kind in FEATURE_KINDS:
        c = FeatureConfig(kind=kind)
        needs = c.needs_reference
        bg = bg_clip if needs else background
        fx = FeatureExtractor(c, bg, background_reference=bg_ref if needs else None)
        r = ref if needs else None
        oracle = _scipy_reference(kind, c, bg, bg_ref)
        np.testing.assert_allclose(fx.transform(clip, reference=r), oracle(clip, ref), rtol=1e-7, atol=1e-7)
        t_min, t_med, t_cpu = _timings(lambda: fx.transform(clip, reference=r), repeat, rounds)
        s_min, s_med, s_cpu = _timings(lambda: oracle(clip, ref), max(1, repeat // 4), rounds)

        def run(fx=fx, needs=needs):
            sx = StreamingFeatureExtractor(fx, hop_seconds=1 / 30)
            n_out = 0
            for start in range(0, n_stream, block):
                part = stream[:, start: start + block]
                n_out += len(sx.push(part[:6], reference=part[6:] if needs else None))
            return n_out

        n_out = run()
        _, _, st_cpu = _timings(run, 1, 3)
        rows.append((kind, fx.dim, t_min, t_med, t_cpu, s_min, s_cpu, st_cpu / n_out))
    load1 = os.getloadavg()[0]
    n_frames = FeatureExtractor(cfg, background).n_frames(n)
    print(f"\nfeature kinds, one (6, {n}) clip + (2, {n}) reference ({cfg.clip_s} s), {n_frames} frames of "
          f"{cfg.n_fft} samples; one thread (threadpoolctl: {_blas_threads()}); load average {load0:.2f} -> "
          f"{load1:.2f} (the machine is shared: these are wall-clock times); min / median over {rounds} rounds")
    print(f"{'kind':20s} {'dim':>5s} {'wall min':>10s} {'wall med':>10s} {'CPU min':>10s} {'scipy wall':>11s} "
          f"{'scipy CPU':>10s} {'ratio CPU':>10s} {'stream CPU':>11s} {'< 1 ms':>7s}")
    t_power = rows[0][4]
    for kind, dim, t_min, t_med, t_cpu, s_min, s_cpu, t_stream in rows:
        print(f"{kind:20s} {dim:5d} {t_min * 1e3:7.3f} ms {t_med * 1e3:7.3f} ms {t_cpu * 1e3:7.3f} ms "
              f"{s_min * 1e3:8.3f} ms {s_cpu * 1e3:7.3f} ms {t_cpu / s_cpu:8.3f} x {t_stream * 1e3:8.3f} ms "
              f"{'yes' if min(t_cpu, t_min) < 1e-3 else 'NO':>7s}   ({t_cpu / t_power:.2f} x power)")
    print("times per clip (stream: per streamed vector, CPU); min / median: over the rounds; ratio: ours / scipy, "
          "CPU; < 1 ms: the smaller of wall and CPU min")
    print("scipy reference: spectrogram per clip (power kinds), csd for S_xx and S_xy (+ coherence; + csd "
          "against mic1 for the phase of 'relative'); the same values, checked to 1e-7 first")


def _blas_threads() -> str:
    from threadpoolctl import threadpool_info

    info = threadpool_info()
    return ", ".join(f"{i['internal_api']} {i['num_threads']}" for i in info) or "no BLAS / OpenMP pools"


def health_levels(path: str) -> None:
    """Health levels of every clip of a dataset re its background; dead-mic detection when zeroed."""
    from poe.data import PoeDataset

    ds = PoeDataset(path)
    monitor = MicHealthMonitor(ds.background, ds.sr)
    bh = monitor.background_health
    print(f"\n{path}: {len(ds)} clips, background {bh.summary()}; background levels re median of mics (dB): "
          + " ".join(f"{v:+.1f}" for v in bh.level_db))
    levels, statuses, detected = [], [], np.zeros((2, ds.finger.n_mics), int)
    for start in range(0, len(ds), 256):
        for clip in ds.audio_batch(np.arange(start, min(start + 256, len(ds)))):
            h = monitor.check(clip)
            levels.append(h.level_db)
            statuses += h.status
            for m in range(clip.shape[0]):
                for row, factor in enumerate((0, 0.01)):
                    broken = clip.copy()
                    broken[m] = (broken[m] * factor).astype(clip.dtype)
                    detected[row, m] += monitor.check(broken).status[m] == "dead"
    levels = np.array(levels)
    print(f"clip level re background (dB), per mic: min {np.round(levels.min(0), 1)}, max {np.round(levels.max(0), 1)}")
    print("statuses of the clips as recorded: " + ", ".join(f"{s} {statuses.count(s)}" for s in sorted(set(statuses))))
    print(f"mic zeroed -> 'dead' in {detected[0].tolist()} of {len(ds)} clips per mic; "
          f"scaled by 0.01 -> 'dead' in {detected[1].tolist()}")


if __name__ == "__main__":
    main()
