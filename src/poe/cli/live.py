"""``poe-live``: estimate the finger's shape from its microphones, continuously.

Examples
--------
::

    poe-live --run runs/poem
    poe-live --run runs/poem --config configs/live.yaml display=headless output=live_frames duration_s=30
    poe-live --run runs/poem --replay data/hardware.h5      # recorded clips instead of the microphones
    poe-live --run runs/hr/models/power_w050ms --replay data/sim/streams/default-<hash>-s004.h5 \
        hop_s=0.01 audio.blocksize=80 display=headless temporal=kalman   # a moving-twin stream at 100 Hz
    poe-live --run runs/poem --contact-run runs/contact     # with contact probability, location, force

    poe-live --run runs/gripper_table/independent_transfer --config configs/gripper_live.yaml \
        --replay runs/gripper_table/data/crosstalk_independent max_frames=50 output=/tmp/frames   # a gripper

A config with a top-level ``gripper:`` section (``configs/gripper_live.yaml``) runs a gripper
(:mod:`poe.hardware.gripper_live`): ``--run`` is then a folder of per-finger models
(``finger_<i>/models/poe_m``) and ``--replay`` a gripper dataset directory.

After a 1.0 s background recording, overlapping 0.25 s windows (every ``hop_s``, 1/30 s)
go through the features and the model; the mesh is shown in an open3d window, or written
as frames when headless. Latency per stage is reported every ``report_every_s``.
"""

from __future__ import annotations

import argparse
import logging
import sys

from ._logging import setup_logging

logger = logging.getLogger("poe.cli.live")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="poe-live", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--run", required=True, help="run directory of a trained acoustic model (runs/<poem-run>)")
    p.add_argument("--contact-run", default=None,
                   help="run directory of a contact estimator (poe-train --config configs/contact.yaml): "
                        "contact probability, location and force with every shape; drawn as a red sphere")
    p.add_argument("--config", default=None, help="YAML config (configs/live.yaml)")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. audio.device=ReSpeaker display=headless")
    p.add_argument("--replay", default=None,
                   help="format-v1 file whose background and clips (or, for a stream file of the moving twin, "
                        "its continuous recording) are replayed (a FAKE stream) instead of the mics")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def replay_factory(path, input_channels: int, channel_map, reference_channels=(), *, require_reference: str = ""):
    """A ReplayStream factory playing a dataset's background and clips back as device channels; its
    speaker drive (``samples/reference``, when the file has one) on ``reference_channels``.
    ``require_reference``: the feature kind that needs it (a file without one is then an error)."""
    import numpy as np

    from ..data import open_dataset
    from ..data.stream import StreamFile, is_stream_file

    if is_stream_file(path):   # a continuous recording (the moving twin): background, then the stream
        st = StreamFile(path)
        if require_reference and not st.has_reference:
            raise ValueError(f"{path}: the stream has no reference (loopback) channel, which "
                             f"features.kind={require_reference!r} needs")
        mics = np.concatenate([np.asarray(st.background), st.data.audio], axis=1)
        refs = None
        if reference_channels and st.has_reference:
            refs = np.concatenate([np.asarray(st.background_reference), st.data.reference], axis=1)
        return _factory(mics, refs, input_channels, channel_map, reference_channels)
    with open_dataset(path) as ds:
        if require_reference:
            from ..models.inputs import require_reference as check

            check(ds, require_reference)
        parts = [np.asarray(ds.background)] + [ds.audio(i) for i in range(len(ds))]
        refs = None
        if reference_channels and getattr(ds, "has_reference", False):
            refs = np.concatenate([np.asarray(ds.background_reference)] + [ds.reference(i) for i in range(len(ds))],
                                  axis=1)  # (r, n)
    mics = np.concatenate(parts, axis=1)  # (6, n)
    return _factory(mics, refs, input_channels, channel_map, reference_channels)


def _factory(mics, refs, input_channels: int, channel_map, reference_channels):
    """The ReplayStream factory of mics (m, n) and refs (r, n) or None on the device's channels."""
    import numpy as np

    from ..hardware.microphones import ReplayStream

    device = np.zeros((mics.shape[1], input_channels), dtype=mics.dtype)
    device[:, list(channel_map)] = mics.T
    if refs is not None:  # the file's r channels onto the configured loopback channels (the mean if they differ)
        r = refs if len(refs) == len(reference_channels) else np.repeat(
            np.round(refs.astype(np.float64).mean(0, keepdims=True)).astype(refs.dtype), len(reference_channels), 0)
        device[:, list(reference_channels)] = r.T

    def factory(**kw):
        return ReplayStream(device, kw["samplerate"], kw.get("blocksize") or 256, kw["callback"],
                            output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"])

    return factory


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    from ..config import load_config
    from ..hardware.config import LiveConfig
    from .collect import is_gripper_config

    if args.config and is_gripper_config(args.config):
        return _gripper_main(args)
    try:
        extra = [f"run={args.run}"] + ([f"contact_run={args.contact_run}"] if args.contact_run else [])
        cfg = load_config(LiveConfig, args.config, [*args.overrides, *extra])
    except (OSError, ValueError) as exc:
        print(f"poe-live: {exc}", file=sys.stderr)
        return 2
    from ..hardware.live import run_live
    from ..hardware.microphones import DuplexAudio
    from ..models import load

    def run():
        model = load(cfg.run)
        if getattr(model.input, "kind", "") != "audio":
            raise ValueError(f"{cfg.run}: {type(model).__name__} does not take audio input; poe-live needs an "
                             "acoustic model (POE-KNN, POE-DeepSoRo or POE-M)")
        sr = model.input.config.sr
        if sr != cfg.audio.sr:
            logger.info("using the model's sample rate %d Hz (audio.sr was %d)", sr, cfg.audio.sr)
            cfg.audio.sr = sr
        factory = None
        if args.replay:
            logger.warning("REPLAY: audio comes from %s (a FAKE stream), not from the microphones", args.replay)
            needs = model.input.config.kind if model.input.needs_reference else ""
            factory = replay_factory(args.replay, cfg.audio.input_channels, cfg.audio.channel_map,
                                     cfg.audio.reference_channels, require_reference=needs)
        return run_live(cfg, model, audio=DuplexAudio(cfg.audio, stream_factory=factory))

    return _run_reported(run, args.verbose)


def _run_reported(run, verbose: bool) -> int:
    """Exit status of ``run()`` (returns live stats): 0 with its summary logged, 130 on Ctrl-C, 1 on
    an error (one line; the traceback with ``-v``)."""
    try:
        stats = run()
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        logger.error("poe-live failed: %s", exc)
        if verbose:
            raise
        return 1
    logger.info("poe-live: %s", stats.summary())
    return 0


def gripper_replay_recording(path, audio_cfg):
    """(n, input_channels): a gripper dataset's background (twice: :class:`GripperAudio` records its
    background from the first loop boundary on, for ``slots``) and clips as device channels, finger i's
    microphones on ``audio_cfg.channel_maps[i]``, its reference on ``reference_channels[i]``."""
    import numpy as np

    from ..data.gripper import GripperDataset

    with GripperDataset(path) as g:
        parts = []
        for i in range(g.n_fingers):
            d = g.finger(i)
            mics = np.concatenate([np.asarray(d.background)] * 2 + [d.audio(k) for k in range(len(d))], axis=1)
            ref = np.concatenate([np.asarray(d.background_reference)] * 2 + [d.reference(k) for k in range(len(d))],
                                 axis=1)
            parts.append((mics, ref))
        if g.n_fingers != audio_cfg.n_fingers:
            raise ValueError(f"{path}: {g.n_fingers} fingers, the config has {audio_cfg.n_fingers}")
    rec = np.zeros((parts[0][0].shape[1], audio_cfg.input_channels), parts[0][0].dtype)
    for (mics, ref), cmap, rch in zip(parts, audio_cfg.channel_maps, audio_cfg.reference_channels):
        rec[:, list(cmap)] = mics.T
        rec[:, rch] = ref[0]
    return rec


def gripper_replay_factory(path, audio_cfg):
    """A ReplayStream factory playing :func:`gripper_replay_recording` (a FAKE stream)."""
    from ..hardware.microphones import ReplayStream

    rec = gripper_replay_recording(path, audio_cfg)

    def factory(**kw):
        return ReplayStream(rec, kw["samplerate"], 256, kw["callback"], output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"])

    return factory


def _gripper_main(args) -> int:
    from ..config import load_config
    from ..hardware.gripper_audio import GripperAudio
    from ..hardware.gripper_live import GripperLiveConfig, run_gripper_live

    try:
        cfg = load_config(GripperLiveConfig, args.config, [*args.overrides, f"run={args.run}"])
    except (OSError, ValueError) as exc:
        print(f"poe-live: {exc}", file=sys.stderr)
        return 2

    def run():
        factory = None
        if args.replay:
            logger.warning("REPLAY: audio comes from gripper dataset %s (a FAKE stream), not from the arrays",
                           args.replay)
            factory = gripper_replay_factory(args.replay, cfg.audio)
            cfg.audio.output_devices = ()
        return run_gripper_live(cfg, audio=GripperAudio(cfg.audio, stream_factory=factory))

    return _run_reported(run, args.verbose)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
