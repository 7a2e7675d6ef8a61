"""``poe-live --replay`` of a moving-twin stream at a 10 ms hop: rate, newest sample -> mesh latency,
dropped windows and CPU per frame (issue 27's live target: >= 100 Hz on one core, p95 <= 25 ms,
0 dropped windows over 60 s).

Prepares (once, cached under ``--cache``) what the replay needs: one moving-twin stream of the
default twin (``--stream-s`` long, markers only: no camera rendering), the 50 ms camera-frame windows
of it (:func:`poe.data.stream_windows.window_dataset`) and a small POE-M trained on them
(``configs/poem.yaml``, ``features.kind=power_relative``, ``features.clip_s=0.05``, ``--epochs``).
Then replays the stream (background, then the recording, looped) in real time through
:func:`poe.hardware.live.run_live` exactly as ``poe-live --run <run> --config configs/live_100hz.yaml
--replay <stream> duration_s=60`` does (hop 10 ms exact, 5 ms audio blocks, primed, headless), for ``--duration`` s, and prints

- frames, rate, dropped windows, input overflows;
- newest sample -> mesh ready, p50 / p95 (from the replay clock's due time of the window's newest sample);
- per stage wall mean / p95 and CPU per frame (``time.thread_time`` of the loop's thread, so the
  replay thread is not counted): features, key points (MLP), ARAP, output;
- the load average before and after and the process CPU time (``resource.getrusage``).

::

    nice -n 10 python benchmarks/live_replay.py --quick      # 6 s stream, 15 epochs, 60 s replay (~3 min cold)
    python benchmarks/live_replay.py                         # 12 s stream, 60 epochs, 60 s replay

The model's accuracy is not the point here (a few epochs on one stream); its cost per frame is
that of any POE-M of this feature size and mesh.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def prepare(cache: Path, stream_s: float, epochs: int, window_s: float = 0.05, kind: str = "power_relative"):
    """The stream file and the trained run directory (reused when already in ``cache``)."""
    from poe.config import load_config
    from poe.data import open_dataset
    from poe.data.stream_windows import window_dataset
    from poe.models.config import RunConfig
    from poe.models.run import train_run
    from poe.sim.config import SimConfig
    from poe.sim.motion import MotionConfig
    from poe.sim.moving import StreamSimConfig, simulate_streams

    sim = load_config(SimConfig, "configs/sim/default.yaml", [])
    scfg = StreamSimConfig(sim=sim, motion=MotionConfig(duration_s=stream_s, camera=False))
    tic = time.perf_counter()
    (stream,) = simulate_streams(scfg, [0], cache / "streams")
    t_stream = time.perf_counter() - tic
    wpath = cache / f"windows_{stream.stem}_w{int(round(window_s * 1000)):03d}ms.h5"
    if not wpath.exists():
        window_dataset([stream], window_s, wpath)
    run = cache / "runs" / f"{kind}_w{int(round(window_s * 1000)):03d}ms_e{epochs}_{stream.stem}"
    tic = time.perf_counter()
    if not (run / "summary.json").exists():
        cfg = load_config(RunConfig, "configs/poem.yaml",
                          [f"features.kind={kind}", f"features.clip_s={window_s}", f"train.epochs={epochs}",
                           "train.val_chamfer=false", "train.progress=false", "name=live_replay"])
        with open_dataset(wpath) as ds:
            train_run(cfg, ds, run, progress=False)
    return stream, run, {"stream_s": t_stream, "train_s": time.perf_counter() - tic}


def replay(stream: Path, run: Path, duration_s: float, hop_s: float, exact_hop: bool, temporal: str,
           blocksize: int, overrides=()):
    """One ``run_live`` over the replayed stream; returns the LiveStats."""
    from poe.cli.live import replay_factory
    from poe.config import load_config
    from poe.hardware.config import LiveConfig
    from poe.hardware.live import run_live
    from poe.hardware.microphones import DuplexAudio
    from poe.models import load

    model = load(run)
    cfg = load_config(LiveConfig, "configs/live_100hz.yaml",
                      [f"hop_s={hop_s}", f"exact_hop={str(exact_hop).lower()}", f"audio.blocksize={blocksize}",
                       f"duration_s={duration_s}", f"temporal={temporal}", *overrides])
    cfg.audio.sr = model.input.config.sr
    factory = replay_factory(stream, cfg.audio.input_channels, cfg.audio.channel_map, cfg.audio.reference_channels)
    return run_live(cfg, model, audio=DuplexAudio(cfg.audio, stream_factory=factory))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="6 s stream, 15 epochs (replay stays --duration)")
    ap.add_argument("--cache", default="runs/bench_live_replay", help="where the stream and model are kept")
    ap.add_argument("--stream-s", type=float, default=12.0)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--duration", type=float, default=60.0, help="replay seconds")
    ap.add_argument("--hop", type=float, default=0.01)
    ap.add_argument("--rounded-hop", action="store_true", help="hop rounded to whole FFT hops (10.5 ms) instead of exact")
    ap.add_argument("--temporal", default="none", choices=["none", "kalman"])
    ap.add_argument("--blocksize", type=int, default=80, help="replayed audio block (samples; 80 = 5 ms)")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    ap.add_argument("overrides", nargs="*", help="extra LiveConfig overrides (key=value)")
    args = ap.parse_args(argv)
    if args.quick:
        args.stream_s, args.epochs = 6.0, 15
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    cache = Path(args.cache)
    stream, run, prep = prepare(cache, args.stream_s, args.epochs)
    print(f"stream {stream} (simulated or reused in {prep['stream_s']:.0f} s), model {run} ({prep['train_s']:.0f} s)")
    print(f"the same replay from the CLI: python -m poe.cli.live --run {run} --config configs/live_100hz.yaml "
          f"--replay {stream} duration_s={args.duration:g}")
    load0, ru0 = os.getloadavg(), resource.getrusage(resource.RUSAGE_SELF)
    tic = time.perf_counter()
    stats = replay(stream, run, args.duration, args.hop, not args.rounded_hop, args.temporal, args.blocksize,
                   args.overrides)
    wall = time.perf_counter() - tic
    ru1, load1 = resource.getrusage(resource.RUSAGE_SELF), os.getloadavg()
    cpu = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} "
          f"{load1[2]:.2f}; {os.cpu_count()} CPUs")
    print(f"replay: {wall:.1f} s wall (background + {args.duration:.0f} s), process CPU {cpu:.1f} s")
    print(stats.summary())
    p50, p95 = stats.newest_to_mesh_ms or (float("nan"),) * 2
    # the window rate is sr / hop exactly (100 Hz at hop 160 samples); the measured shape rate is that
    # within the timer's jitter when no window is dropped
    window_hz = 1.0 / (round(args.hop * 16000) / 16000) if not args.rounded_hop else 16000 / (84 * round(args.hop * 16000 / 84))
    target = window_hz >= 100 and stats.rate_hz >= 0.999 * window_hz and p95 <= 25 and stats.dropped == 0
    print(f"window rate {window_hz:.2f} Hz (sr / hop), shape rate {stats.rate_hz:.3f} Hz")
    print(f"RESULT rate {stats.rate_hz:.1f} Hz, newest sample -> mesh p50 {p50:.1f} / p95 {p95:.1f} ms, "
          f"{stats.dropped} dropped, CPU per frame {stats.cpu_per_frame_ms:.2f} ms "
          f"({', '.join(f'{k} {v:.2f}' for k, v in stats.cpu_ms.items())}); target (>= 100 Hz, p95 <= 25 ms, "
          f"0 dropped) {'MET' if target else 'MISSED'}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rate_hz": stats.rate_hz, "p50_ms": p50, "p95_ms": p95,
                                               "dropped": stats.dropped, "frames": stats.frames,
                                               "cpu_ms": stats.cpu_ms, "latency_ms": stats.latency_ms,
                                               "load_before": load0, "load_after": load1, "wall_s": wall,
                                               "process_cpu_s": cpu}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
