"""The gripper's hardware config: one bus of 2N servos (dry run on the emulator), channel maps, drives."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio.excitation import ExcitationConfig
from poe.finger import GripperConfig
from poe.hardware.gripper import GripperAudioConfig, GripperHardwareConfig


def test_channel_maps_and_split():
    a = GripperAudioConfig()
    block = np.arange(10 * 24).reshape(10, 24)
    rec, ref = a.split_input(block)
    assert rec.shape == (18, 10) and ref.shape == (3, 10)
    np.testing.assert_array_equal(rec[6], block[:, 8])          # finger 1's first mic = input 8
    np.testing.assert_array_equal(ref[2], block[:, 22])
    with pytest.raises(ValueError, match=r"gripper_audio: channels \[6\] are used twice"):
        GripperAudioConfig(channel_maps=((0, 1, 2, 3, 4, 6), (8, 9, 10, 11, 12, 13), (16, 17, 18, 19, 20, 21)))
    with pytest.raises(ValueError, match=r"block: expected shape \(samples, 24\), got \(10, 8\)"):
        a.split_input(block[:, :8])


def test_output_block_follows_the_scheme():
    a = GripperAudioConfig(excitation=ExcitationConfig(scheme="slots"))
    out = a.output_block(4000, np.random.default_rng(0))
    assert out.shape == (4000, 3) and out.dtype == np.float32
    assert np.all((out != 0).sum(axis=1) <= 1) and np.abs(out).max() > 0.1


def test_one_bus_of_2n_servos_on_the_emulator():
    pytest.importorskip("dynamixel_sdk")
    from poe.hardware.emulator import ServoEmulator
    from poe.hardware.servos import ServoBus

    hw = GripperHardwareConfig(gripper=GripperConfig(n_fingers=3, servo_ids=(11, 12, 21, 22, 31, 32)))
    bus_cfg = hw.servo_bus_config()
    assert bus_cfg.ids == (11, 12, 21, 22, 31, 32) and len(bus_cfg.min_positions) == 6
    emu = ServoEmulator(ids=bus_cfg.ids)
    emu.start()
    try:
        from dataclasses import replace

        with ServoBus(replace(bus_cfg, port=emu.port, latency_timer_ms=50.0)) as bus:
            goals = hw.finger_goals(np.array([[2100, 2000], [1900, 2048], [2048, 2200]]))
            bus.move_to(goals)
            assert [emu.register(i, "goal_position") for i in bus_cfg.ids] == goals.tolist()
    finally:
        emu.stop()
    with pytest.raises(ValueError, match=r"audio.channel_maps: expected 2 microphone maps \(one per finger\), got 3"):
        GripperHardwareConfig(gripper=GripperConfig(n_fingers=2))


def test_simulate_gripper_cli_one_line_error(capsys):
    from poe.cli import simulate_gripper

    assert simulate_gripper.main(["--config", "configs/sim/gripper_tiny.yaml", "gripper.n_fingerz=2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("poe-simulate-gripper: error: unknown key 'gripper.n_fingerz'") and err.count("\n") == 1
