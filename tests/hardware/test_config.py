"""Hardware configs: YAML files load, bad values are ValueErrors naming the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from poe.config import load_config
from poe.hardware.config import AudioConfig, CollectConfig, LiveConfig, PointCloudConfig, ServoConfig

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_shipped_configs_load_with_their_defaults():
    collect = load_config(CollectConfig, CONFIGS / "collect.yaml")
    assert collect.servo.baudrate == 57600 and collect.servo.ids == (1, 2)
    assert collect.audio.channel_map == (0, 1, 2, 3, 4, 5) and collect.audio.clip_samples == 4000
    live = load_config(LiveConfig, CONFIGS / "live.yaml", ["display=headless"])
    assert live.display == "headless" and live.max_backlog == 2


def test_invalid_values_name_the_field():
    with pytest.raises(ValueError, match=r"servo.min_positions: expected 2 values \(one per servo id\), got 1"):
        ServoConfig(min_positions=(1500,))
    with pytest.raises(ValueError, match=r"servo 2: home position 3000 outside \[1548, 2548\]"):
        ServoConfig(home_positions=(2048, 3000))
    with pytest.raises(ValueError, match=r"audio.channel_map: expected channels in 0..7, got \[0, 8\]"):
        AudioConfig(channel_map=(0, 8))
    with pytest.raises(ValueError, match="channels must be distinct"):
        AudioConfig(channel_map=(0, 0, 1, 2, 3, 4))
    with pytest.raises(ValueError, match="crop_min/crop_max: expected min < max"):
        PointCloudConfig(crop_min=(0, 0, 0), crop_max=(1, 1, -1))
    with pytest.raises(ValueError, match="unknown key 'audio.chanel_map'"):
        load_config(CollectConfig, CONFIGS / "collect.yaml", ["audio.chanel_map=[0]"])


def test_importing_poe_hardware_loads_no_optional_package():
    code = ("import sys, poe.hardware, poe.hardware.servos, poe.hardware.microphones, poe.hardware.pointclouds, "
            "poe.hardware.collect, poe.hardware.live, poe.hardware.emulator; "
            "print(sorted(m for m in ('dynamixel_sdk', 'sounddevice', 'open3d') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
