"""poe-collect for a gripper against the Protocol 2.0 emulator on a pty (2N servos) and a replayed
multichannel input whose channels say which input and frame they are: the channel maps, the per-finger
references, Ctrl-C losing nothing, the resume, the slot alignment, several output devices."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from poe.audio.excitation import ExcitationConfig
from poe.finger import GripperConfig, default_finger
from poe.hardware.config import CollectTrajectoryConfig, RGBDCameraConfig, ServoBusConfig
from poe.hardware.gripper import GripperAudioConfig
from poe.hardware.microphones import ReplayStream

pytestmark = pytest.mark.timeout(120)

MAPS = ((1, 2, 3, 4, 5, 6), (8, 9, 10, 11, 12, 13))
REFS = (7, 14)


def coded(n: int = 32000, channels: int = 16) -> np.ndarray:
    """Input channel c at frame f: c * 1000 + f % 500 (channel 0: f itself)."""
    f = np.arange(n)
    out = (np.arange(channels)[None, :] * 1000 + (f % 500)[:, None]).astype(np.int16)
    out[:, 0] = f
    return out


def factory(recording):
    def make(**kw):
        return ReplayStream(recording, kw["samplerate"], 256, kw["callback"], output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"], speed=4.0)
    return make


@pytest.fixture
def emulator4():
    pytest.importorskip("dynamixel_sdk")
    from poe.hardware.emulator import ServoEmulator

    emu = ServoEmulator(ids=(1, 2, 3, 4))
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()


def make_config(emu, tmp_path, samples=4):
    from poe.hardware.gripper_collect import GripperCollectConfig

    return GripperCollectConfig(
        output=tmp_path / "grip", gripper=GripperConfig(n_fingers=2, servo_ids=(1, 2, 3, 4)),
        servo=ServoBusConfig(port=emu.port, profile_velocity=0, min_positions=(1748, 1748), max_positions=(2348, 2348),
                             position_tolerance=3, latency_timer_ms=50.0),
        audio=GripperAudioConfig(sr=16000, input_channels=16, channel_maps=MAPS, reference_channels=REFS,
                                 settle_s=0.0, latency="low"),
        camera=RGBDCameraConfig(directory=tmp_path / "captures"),
        trajectory=CollectTrajectoryConfig(samples=samples, steps_per_waypoint=2, dwell_s=0.0, seed=1))


def cameras(fail_at=None):
    from poe.hardware.camera import SyntheticCamera

    count = [0]

    def camera(bus, i):
        cam = SyntheticCamera(default_finger(), lambda: bus.read_positions()[2 * i:2 * i + 2], density=1.0)
        grab = cam.capture

        def capture():
            count[0] += 1
            if fail_at is not None and count[0] == fail_at:
                raise KeyboardInterrupt
            return grab()
        cam.capture = capture
        return cam
    return camera


def test_collect_interrupt_and_resume_on_the_emulator(emulator4, tmp_path):
    from poe.data.gripper import GripperDataset
    from poe.hardware.collect import plan_trajectory
    from poe.hardware.gripper_collect import collect_gripper

    cfg = make_config(emulator4, tmp_path)
    # Ctrl-C at finger 1's cloud of the 3rd sample (capture 6): 2 whole samples, torque off
    with pytest.raises(KeyboardInterrupt) as info:
        collect_gripper(cfg, camera=cameras(fail_at=6), audio_stream_factory=factory(coded()))
    assert len(info.value.torque_report) == 4
    assert [emulator4.register(i, "torque_enable") for i in (1, 2, 3, 4)] == [0, 0, 0, 0]
    with GripperDataset(cfg.output) as g:
        assert len(g) == 2 and g.n_fingers == 2 and g.objects.shape == (2, 16) and np.isnan(g.objects).all()
    res = collect_gripper(cfg, camera=cameras(), audio_stream_factory=factory(coded()))
    assert (res.n_before, res.n_written) == (2, 2)
    targets, _ = plan_trajectory(cfg.hardware().servo_bus_config(), cfg.trajectory)
    with GripperDataset(cfg.output) as g:
        assert len(g) == 4 and g.audio(3).shape == (12, 4000) and g.reference(3).shape == (2, 4000)
        for i in range(2):
            d = g.finger(i)
            np.testing.assert_allclose(d.servo_positions[:], targets[:, 2 * i:2 * i + 2], atol=3)
            for k in range(4):
                a, r = d.audio(k), d.reference(k)
                np.testing.assert_array_equal(a // 1000, np.repeat(np.array(MAPS[i])[:, None], 4000, axis=1))
                np.testing.assert_array_equal(r // 1000, np.full((1, 4000), REFS[i]))
                np.testing.assert_array_equal(np.diff(a[0] % 500) % 500, np.ones(3999))   # consecutive frames
            assert list(map(int, d.channel_map)) == list(MAPS[i]) and d.background_reference.shape == (1, 16000)
            assert np.all(np.diff(d.timestamp[:]) > 0)
        # the same instant in every file: finger 0's and finger 1's clip k are the same frames
        np.testing.assert_array_equal(g.finger(0).audio(2) % 500, g.finger(1).audio(2) % 500)
    from dataclasses import replace

    from poe.hardware.collect import ResumeMismatchError

    with pytest.raises(ResumeMismatchError, match=r"cannot resume: recorded with other settings \(trajectory.seed: "
                                                  r"file 1, config 2\)"):
        collect_gripper(replace(cfg, trajectory=replace(cfg.trajectory, seed=2, samples=6)),
                        camera=cameras(), audio_stream_factory=factory(coded()))


def test_sigint_is_held_back_until_the_sample_is_written():
    from poe.hardware.gripper_collect import _sigint_held

    done = []
    with pytest.raises(KeyboardInterrupt):
        with _sigint_held():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("written")
    assert done == ["written"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_slots_start_on_the_loop_and_outputs_carry_each_drive():
    from poe.hardware.gripper_audio import GripperAudio

    cfg = GripperAudioConfig(sr=16000, input_channels=14, channel_maps=((0, 1, 2, 3, 4, 5), (6, 7, 8, 9, 10, 11)),
                             reference_channels=(12, 13), settle_s=0.01, excitation=ExcitationConfig(scheme="slots"))
    assert cfg.loop_samples() == 16000
    with GripperAudio(cfg, stream_factory=factory(coded(32000, 14))) as audio:
        for _ in range(2):
            rec, ref = audio.clip()
            assert rec.shape == (12, 4000) and ref.shape == (2, 4000)
            assert int(rec[0, 0]) % 16000 == 0 and np.all(np.diff(rec[0].astype(int)) == 1)
        rec, ref, end = audio.latest_window(4000)
        assert end % 16000 == 0 and (int(rec[0, -1]) + 1) % 16000 == 0
        played = np.concatenate(audio._stream.played)[:16000]
    np.testing.assert_array_equal(played[:len(played)], audio.drives[:len(played)])   # output i = finger i's drive
    d = audio.drives
    assert np.all((d != 0).sum(axis=1) <= 1) and np.all(d[:2000, 1] == 0) and np.any(d[:2000, 0] != 0)

    class Out:
        def __init__(self, device, callback, **kw):
            self.device, self.callback, self.blocks = device, callback, []

        def start(self):
            for _ in range(3):
                buf = np.zeros((100, 1), np.float32)
                self.callback(buf, 100, None, 0)
                self.blocks.append(buf[:, 0].copy())

        def stop(self):
            pass

        def close(self):
            pass

    outs = []
    two = GripperAudioConfig(sr=16000, input_channels=14, channel_maps=cfg.channel_maps, reference_channels=(12, 13),
                             output_devices=("a", "b"), dtype="float32")
    audio = GripperAudio(two, stream_factory=factory(coded(32000, 14)),
                         output_factory=lambda **kw: outs.append(Out(**kw)) or outs[-1])
    with audio:
        assert audio.config.output_channels == 1 and not np.any(audio._excitation)
    for i, o in enumerate(outs):
        assert o.device == "ab"[i]
        np.testing.assert_array_equal(np.concatenate(o.blocks), audio.drives[:300, i])
    with pytest.raises(ValueError, match=r"gripper_audio.output_devices: expected 2 devices \(one per finger\) or "
                                         r"none, got \['a'\]"):
        GripperAudioConfig(input_channels=14, channel_maps=cfg.channel_maps, reference_channels=(12, 13),
                           output_devices=("a",))


def test_collect_cli_dry_run_for_a_gripper(tmp_path):
    pytest.importorskip("dynamixel_sdk")
    from poe.cli import collect
    from poe.data.gripper import GripperDataset

    out = tmp_path / "dry"
    assert collect.main(["--config", "configs/gripper_collect.yaml", "--dry-run", "--no-progress", f"output={out}",
                         "trajectory.samples=2", "trajectory.dwell_s=0", "gripper.n_fingers=2",
                         "gripper.servo_ids=[1, 2, 3, 4]", "audio.input_channels=16",
                         "audio.channel_maps=[[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13]]",
                         "audio.reference_channels=[6, 14]"]) == 0
    with GripperDataset(out) as g:
        assert len(g) == 2 and g.n_fingers == 2
    assert (out / "collect.yaml").is_file()
