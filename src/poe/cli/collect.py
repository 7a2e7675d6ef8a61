"""``poe-collect``: collect a format-v1 dataset with the real POE (servos, microphones, camera).

Examples
--------
::

    poe-collect --config configs/collect.yaml
    poe-collect --config configs/collect.yaml servo.port=/dev/ttyUSB1 trajectory.samples=2000
    poe-collect --config configs/collect.yaml --dry-run output=data/dry.h5
    poe-collect --config configs/collect.yaml --protocol repeatability --poses 5 --clips 10 output=data/rep.h5

Ctrl-C (or a crash, or an unplugged servo) keeps every completed sample and switches the
servos' torque off (the final message says, servo by servo, whether that was confirmed by reading
it back); rerunning the same command resumes after the last completed sample.  A resume with
settings that change the data (trajectory, servo, audio, camera, point cloud) is refused, naming
the differing fields; ``--force`` continues anyway.
A microphone dead in the start-up background stops the run before the first sample (exit status 2,
one line naming it); ``--allow-bad-mics`` collects anyway.  Every sample's microphone health is
stored in the dataset (``samples/mic_status``) and a warning is logged when a microphone's status
changes to dead, clipped or noisy.
``--dry-run`` replaces the hardware by the servo emulator on a pseudo-terminal, a synthetic
camera and a replayed noise recording (a FAKE audio stream), to check the whole chain.

``--protocol repeatability`` records the noise-model recording instead of the trajectory
(:mod:`poe.hardware.repeatability`): ``--clips`` clips at each of ``--poses`` fixed poses with the
servos holding, the same number with torque off (read back) and of room silence (speaker off),
in the twin's layout (``protocol`` attribute) for ``poe-calibrate --repeatability``.

A config with a top-level ``gripper:`` section (``configs/gripper_collect.yaml``) collects a
gripper dataset instead (:mod:`poe.hardware.gripper_collect`: one bus of 2N servos, N arrays, N
cameras; a directory of per-finger files); ``--dry-run`` then emulates the 2N servos, N synthetic
cameras and the multichannel input.

Exit status: 0 done; 2 a setup problem found before or without writing a sample (a bad config,
a missing calibration file, dynamixel-sdk not installed, a dead microphone, a refused resume: one
line); 1 a failure during the run (the message says how many completed samples the file keeps);
130 interrupted by Ctrl-C (SIGINT) and 143 stopped by SIGTERM (128 + the signal number), both
after switching torque off and keeping every completed sample.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from ._errors import load_cli_config
from ._logging import setup_logging

logger = logging.getLogger("poe.cli.collect")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-collect", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--config", required=True, help="YAML config (configs/collect.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. servo.port=/dev/ttyUSB1")
    p.add_argument("--dry-run", action="store_true",
                   help="emulated servos, synthetic camera and fake audio instead of the hardware")
    p.add_argument("--force", action="store_true",
                   help="resume even if the file was recorded with other settings (same as force_resume=true)")
    p.add_argument("--allow-bad-mics", action="store_true",
                   help="collect although a microphone is dead in the background (same as allow_bad_mics=true)")
    p.add_argument("--protocol", choices=("trajectories", "repeatability"), default="trajectories",
                   help="trajectories (default, as in poe-simulate): the configured random-waypoint collection; "
                        "repeatability: --clips clips at each of --poses fixed poses holding, with torque off and of room silence "
                        "(the noise-model recording of poe-calibrate --repeatability, docs/calibration.md)")
    p.add_argument("--poses", type=int, default=5, help="repeatability: fixed poses (default 5)")
    p.add_argument("--clips", type=int, default=10, help="repeatability: clips per pose and condition (default 10)")
    p.add_argument("--rest-s", type=float, default=2.0,
                   help="repeatability: seconds the finger relaxes after torque off (default 2)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the signal arrives: the collector stops as on Ctrl-C (torque off,
    samples kept), and ``poe-collect`` exits with 143 instead of 130."""


#: Exit status after Ctrl-C (SIGINT) and after SIGTERM: 128 + the signal number.
EXIT_SIGINT, EXIT_SIGTERM = 128 + int(signal.SIGINT), 128 + int(signal.SIGTERM)


def _sigterm_to_interrupt(signum, frame):  # pragma: no cover - signal path
    raise Terminated


def is_gripper_config(path) -> bool:
    """Whether YAML ``path`` is a gripper config (a top-level ``gripper:`` section); False if unreadable."""
    import yaml

    try:
        data = yaml.safe_load(open(path).read())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(data, dict) and "gripper" in data


def kept_samples(path) -> str:
    """What the output file (or gripper directory) holds after a stopped run, for the final message."""
    from pathlib import Path

    path = Path(path)
    if path.is_dir():
        from ..data.gripper import GripperDataset

        try:
            with GripperDataset(path) as g:
                n = len(g)
        except (OSError, ValueError):
            return f"{path} holds no completed sample"
        return f"the {n} completed sample(s) of every finger are kept in {path}" if n else \
            f"{path} holds no completed sample"
    if not path.exists():
        return f"nothing was written ({path} was not created)"
    try:
        from ..data import PoeDataset

        with PoeDataset(path) as ds:
            n = len(ds)
    except (OSError, ValueError):
        return f"{path} holds no completed sample"
    return f"the {n} completed sample(s) are kept in {path}" if n else f"{path} holds no completed sample"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    from ..config import save_config
    from ..hardware.config import CollectConfig

    gripper = is_gripper_config(args.config)
    if gripper:
        from ..hardware.gripper_collect import GripperCollectConfig as config_cls
    else:
        config_cls = CollectConfig
    cfg = load_cli_config("poe-collect", config_cls, args.config, args.overrides)
    if cfg is None:
        return 2
    if args.force:
        cfg.force_resume = True
    if args.allow_bad_mics:
        cfg.allow_bad_mics = True
    signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
    from ..hardware.collect import BadMicrophoneError, ResumeMismatchError, collect

    emulator = None
    kwargs = {}
    total = cfg.trajectory.samples
    if gripper:
        from ..hardware.gripper_collect import collect_gripper as collect
    if args.protocol == "repeatability":
        collect, total = _repeatability(args, gripper, cfg.trajectory.seed)
        if collect is None:
            return 2
    try:
        if args.dry_run:
            kwargs, emulator = (_dry_run_gripper if gripper else _dry_run)(cfg)
        bar = None
        if cfg.progress and not args.no_progress:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="sample", desc="poe-collect", dynamic_ncols=True)

            def progress(done, total, info):
                bar.n = done
                bar.set_postfix(info, refresh=False)
                bar.update(0)

            kwargs["progress"] = progress
        try:
            result = collect(cfg, **kwargs)
        finally:
            if bar is not None:
                bar.close()
        save_config(cfg, cfg.output / "collect.yaml" if gripper else cfg.output.with_suffix(".collect.yaml"))
        logger.info("%s: %d samples (%d new) at %.2f samples/s; %d clips re-recorded after overflows, "
                    "%d clouds re-captured", result.path, result.n_total, result.n_written, result.rate_hz,
                    result.audio_retries, result.cloud_retries)
        if result.mic_problem_samples:
            logger.warning("%d of the %d new samples have a microphone that is not ok (samples/mic_status)",
                           result.mic_problem_samples, result.n_written)
        return 0
    except BadMicrophoneError as exc:
        print(f"poe-collect: {exc}; servos: {_torque_summary(exc)}", file=sys.stderr)
        return 2
    except ResumeMismatchError as exc:
        print(f"poe-collect: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        what = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        logger.warning("%s: %s; %s; rerun the same command to resume", what, kept_samples(cfg.output),
                       _torque_summary(exc))
        return EXIT_SIGTERM if isinstance(exc, Terminated) else EXIT_SIGINT
    except Exception as exc:
        kept = kept_samples(cfg.output)
        if args.verbose:
            logger.error("poe-collect failed: %s; %s; %s", exc, kept, _torque_summary(exc))
            raise
        if isinstance(exc, (ImportError, OSError, ValueError)) and kept.startswith("nothing was written"):
            print(f"poe-collect: error: {exc}; {kept}", file=sys.stderr)  # a setup problem: one line
            return 2
        logger.error("poe-collect failed: %s; %s; %s; fix the cause and rerun to resume", exc, kept,
                     _torque_summary(exc))
        return 1
    finally:
        if emulator is not None:
            _report_emulator(emulator, emulator.ids)
            emulator.stop()


def _repeatability(args, gripper: bool, seed: int):
    """``(collect(cfg, **kwargs), samples)`` of the repeatability protocol; ``(None, 0)`` after a one-line error."""
    import functools

    from ..hardware.repeatability import RepeatabilityProtocol, collect_repeatability

    if gripper:
        print("poe-collect: error: --protocol repeatability: a finger config (configs/collect.yaml), not a gripper "
              "config", file=sys.stderr)
        return None, 0
    try:
        proto = RepeatabilityProtocol(n_poses=args.poses, n_clips=args.clips, seed=int(seed), rest_s=args.rest_s)
    except (TypeError, ValueError) as exc:
        print(f"poe-collect: error: {exc}", file=sys.stderr)
        return None, 0
    return functools.partial(collect_repeatability, protocol=proto), proto.n_samples


def _torque_summary(exc: BaseException) -> str:
    """What switching torque off really did, servo by servo (read back from the servos)."""
    report = getattr(exc, "torque_report", None)
    if report is None:
        return "the servos were not connected"
    if not report:
        return "torque off was not attempted (the servo bus was not connected)"
    return "; ".join(str(r) for r in report)


def _report_emulator(emulator, ids) -> None:
    """Dry run: the emulated servos' own Torque Enable registers, read through the emulator's control pipe."""
    try:
        values = {i: emulator.register(i, "torque_enable") for i in ids}
    except RuntimeError as exc:
        logger.warning("dry run: could not read the emulator's registers: %s", exc)
        return
    logger.info("dry run: emulator registers after the run: %s",
                ", ".join(f"servo {i} torque_enable={v}" for i, v in values.items()))


def _dry_run(cfg):
    """Swap in the emulator, a synthetic camera and a replayed noise recording."""
    import numpy as np

    from ..hardware.camera import SyntheticCamera
    from ..hardware.emulator import ServoEmulator
    from ..hardware.microphones import ReplayStream

    emulator = ServoEmulator(ids=cfg.servo.ids)
    cfg.servo.port = emulator.start()
    cfg.servo.latency_timer_ms = max(cfg.servo.latency_timer_ms, 50.0)  # the emulator is another process
    cfg.pointcloud.calibration = None
    logger.warning("DRY RUN: emulated servos on %s, synthetic camera, FAKE audio (replayed noise)", cfg.servo.port)
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 1500, (cfg.audio.sr * 2, cfg.audio.input_channels)).astype(np.int16)

    def stream(**kw):
        return ReplayStream(noise, kw["samplerate"], 256, kw["callback"], output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"])

    def camera(bus):
        from ..finger import default_finger

        return SyntheticCamera(default_finger(), bus.read_positions)

    return {"camera": camera, "audio_stream_factory": stream}, emulator


def _dry_run_gripper(cfg):
    """The gripper's dry run: 2N emulated servos, one synthetic camera per finger, replayed noise."""
    import numpy as np

    from ..hardware.camera import SyntheticCamera
    from ..hardware.emulator import ServoEmulator
    from ..hardware.microphones import ReplayStream

    ids = tuple(i for pair in cfg.gripper.finger_servo_ids for i in pair)
    emulator = ServoEmulator(ids=ids)
    cfg.servo.port = emulator.start()
    cfg.servo.latency_timer_ms = max(cfg.servo.latency_timer_ms, 50.0)
    cfg.pointcloud.calibration = None
    cfg.calibrations = ()
    cfg.audio.output_devices = ()
    logger.warning("DRY RUN: %d emulated servos on %s, %d synthetic cameras, FAKE audio (replayed noise)", len(ids),
                   cfg.servo.port, cfg.gripper.n_fingers)
    noise = np.random.default_rng(0).normal(0, 1500, (cfg.audio.sr * 2, cfg.audio.input_channels)).astype(np.int16)

    def stream(**kw):
        return ReplayStream(noise, kw["samplerate"], 256, kw["callback"], output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"])

    def camera(bus, i):
        from ..finger import default_finger

        return SyntheticCamera(default_finger(), lambda: bus.read_positions()[2 * i:2 * i + 2])

    return {"camera": camera, "audio_stream_factory": stream}, emulator


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
