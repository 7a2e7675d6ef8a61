"""poe-collect --protocol repeatability: emulated servos (real dynamixel-sdk), virtual ALSA array, synthetic camera."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import default_finger
from poe.hardware.camera import SyntheticCamera
from poe.hardware.collect import ResumeMismatchError
from poe.hardware.config import AudioConfig, CollectConfig, CollectTrajectoryConfig, RGBDCameraConfig, ServoBusConfig
from poe.hardware.repeatability import RepeatabilityProtocol, collect_repeatability, plan_conditions, plan_poses

pytestmark = pytest.mark.timeout(120)


def _config(emulator, virtual_array, tmp_path) -> CollectConfig:
    return CollectConfig(
        output=tmp_path / "rep.h5", progress=False,
        servo=ServoBusConfig(port=emulator.port, profile_velocity=0, min_positions=(1748, 1748),
                             max_positions=(2348, 2348), position_tolerance=3, latency_timer_ms=50.0),
        audio=AudioConfig(device=virtual_array.name, sr=virtual_array.samplerate, channel_map=(2, 3, 4, 5, 6, 7),
                          reference_channels=(0, 1), settle_s=0.02, latency="low"),
        camera=RGBDCameraConfig(directory=tmp_path / "captures"),
        trajectory=CollectTrajectoryConfig(dwell_s=0.0))


def test_plan_is_the_twins_layout():
    proto = RepeatabilityProtocol(n_poses=3, n_clips=2)
    cond, group = plan_conditions(proto)
    assert cond == ["holding"] * 6 + ["torque_off"] * 2 + ["silence"] * 2
    assert group.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    servo = ServoBusConfig(min_positions=(1600, 1700), max_positions=(2400, 2300))
    poses = plan_poses(servo, proto)
    np.testing.assert_array_equal(poses, plan_poses(servo, proto))
    assert poses.shape == (3, 2) and np.all(poses >= [1600, 1700]) and np.all(poses <= [2400, 2300])
    with pytest.raises(ValueError, match=r"protocol: expected n_poses >= 2 and n_clips >= 2, got 1, 3"):
        RepeatabilityProtocol(n_poses=1, n_clips=3)


def test_repeatability_on_the_emulator(emulator, virtual_array, tmp_path, monkeypatch):
    from poe.calibrate.noise import feature_snr, protocol_groups
    from poe.data import PoeDataset

    finger = default_finger()
    cfg = _config(emulator, virtual_array, tmp_path)
    proto = RepeatabilityProtocol(n_poses=2, n_clips=2, rest_s=0.0)
    seen = []   # (condition, torque_enable registers of the emulated servos, speaker on) after every clip

    def progress(done, total, info, *, stop_at=None):
        seen.append((info["condition"], [emulator.register(i, "torque_enable") for i in (1, 2)], audio_state()))
        if stop_at is not None and done == stop_at:
            raise KeyboardInterrupt

    import poe.hardware.repeatability as rep

    made = []

    class Audio(rep.DuplexAudio):     # the collector's own DuplexAudio, remembered to read its speaker state
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(rep, "DuplexAudio", Audio)
    stream = virtual_array.stream_factory

    def audio_state():
        return made[-1].speaker_on

    def camera(bus):
        return SyntheticCamera(finger, bus.read_positions)

    # Ctrl-C after the first torque-off clip: 5 finished clips kept, torque off
    with pytest.raises(KeyboardInterrupt):
        collect_repeatability(cfg, proto, finger=finger, camera=camera, audio_stream_factory=stream,
                              progress=lambda d, t, i: progress(d, t, i, stop_at=5))
    assert [emulator.register(i, "torque_enable") for i in (1, 2)] == [0, 0]
    with PoeDataset(cfg.output) as ds:
        assert len(ds) == 5
    # another protocol cannot resume it
    cfg.resume = True
    with pytest.raises(ResumeMismatchError, match=r"cannot resume: recorded with another protocol \(n_clips: file 2, "
                                                  r"protocol 3\)$"):
        collect_repeatability(cfg, RepeatabilityProtocol(n_poses=2, n_clips=3), finger=finger, camera=camera,
                              audio_stream_factory=stream)
    result = collect_repeatability(cfg, proto, finger=finger, camera=camera, audio_stream_factory=stream,
                                   progress=progress)
    assert (result.n_before, result.n_written) == (5, 3)

    # the servos really held during the holding clips and were off during the others (registers read)
    assert [c for c, _, _ in seen] == ["holding"] * 4 + ["torque_off"] + ["torque_off"] + ["silence"] * 2
    for condition, torque, speaker in seen:
        assert torque == ([1, 1] if condition == "holding" else [0, 0]), (condition, torque)
        assert speaker == (condition != "silence")
    poses = plan_poses(cfg.servo, proto)
    with PoeDataset(cfg.output) as ds:
        groups = protocol_groups(ds)            # the calibrate noise-model reader accepts the file
        assert {k: v.tolist() for k, v in groups.items()} == {"holding": [0, 1, 2, 3], "torque_off": [4, 5],
                                                              "silence": [6, 7]}
        assert ds.attrs["protocol"]["n_poses"] == 2 and ds.attrs["protocol"]["n_clips"] == 2
        assert np.asarray(ds.trajectory).tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
        assert not np.asarray(ds.contact).any()
        held = np.asarray(ds.servo_positions)[:4]
        assert np.all(np.abs(held - np.repeat(poses, 2, axis=0)) <= cfg.servo.position_tolerance)
        snr = feature_snr(ds, groups["holding"])
        assert snr["n_poses"] == 2 and np.isfinite(snr["snr"])


def test_speaker_off_plays_zeros():
    from poe.hardware.microphones import DuplexAudio

    audio = DuplexAudio(AudioConfig(sr=16000, channel_map=(0, 1, 2, 3, 4, 5)))
    out = np.ones((256, audio.config.output_channels), np.float32)
    indata = np.zeros((256, audio.config.input_channels), np.int16)
    audio._callback(indata, out, 256, None, 0)
    assert np.abs(out).max() > 0
    audio.speaker_on = False
    audio._callback(indata, out, 256, None, 0)
    assert np.all(out == 0)


def test_cli_dry_run_writes_what_poe_calibrate_reads(tmp_path, capsys):
    from pathlib import Path

    from poe.calibrate.noise import protocol_groups
    from poe.cli import collect as collect_cli
    from poe.data import PoeDataset

    config = str(Path(__file__).resolve().parents[2] / "configs" / "collect.yaml")
    out = tmp_path / "rep.h5"
    args = ["--config", config, "--dry-run", "--no-progress", "--protocol", "repeatability", "--poses", "2",
            "--clips", "2", "--rest-s", "0", f"output={out}", "trajectory.dwell_s=0", "servo.profile_velocity=0",
            "audio.background_s=0.3"]
    assert collect_cli.main(args) == 0
    with PoeDataset(out) as ds:
        assert {k: len(v) for k, v in protocol_groups(ds).items()} == {"holding": 4, "torque_off": 2, "silence": 2}
    bad = [a if a != "2" else "1" for a in args]
    bad[bad.index("--poses") + 1] = "1"
    assert collect_cli.main(bad) == 2
    assert capsys.readouterr().err.strip().endswith("protocol: expected n_poses >= 2 and n_clips >= 2, got 1, 1")
