"""Hardware configs: YAML files load, bad values are ValueErrors naming the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from poe.config import load_config
from poe.hardware.config import AudioConfig, CollectConfig, LiveConfig, PointCloudConfig, ServoBusConfig

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_shipped_configs_load_with_their_defaults():
    collect = load_config(CollectConfig, CONFIGS / "collect.yaml")
    assert collect.servo.baudrate == 57600 and collect.servo.ids == (1, 2)
    assert collect.audio.channel_map == (0, 1, 2, 3, 4, 5) and collect.audio.clip_samples == 4000
    live = load_config(LiveConfig, CONFIGS / "live.yaml", ["display=headless"])
    assert live.display == "headless" and live.max_backlog == 2


def test_invalid_values_name_the_field():
    with pytest.raises(ValueError, match=r"servo.min_positions: expected 2 values \(one per servo id\), got 1"):
        ServoBusConfig(min_positions=(1500,))
    with pytest.raises(ValueError, match=r"servo 2: home position 3000 outside \[1548, 2548\]"):
        ServoBusConfig(home_positions=(2048, 3000))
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


def test_old_spellings_still_load_with_a_deprecation_warning(tmp_path):
    old = tmp_path / "old.yaml"
    old.write_text("audio:\n  samplerate: 8000\n  excitation: white_noise\n  chirp_f1: 4000.0\n")
    with pytest.warns(DeprecationWarning) as record:
        cfg = load_config(CollectConfig, old)
    assert {str(w.message) for w in record} >= {"config key 'audio.samplerate' is deprecated; use 'audio.sr'",
                                                "audio.excitation 'white_noise' is deprecated; use 'white'"}
    assert cfg.audio.sr == 8000 and cfg.audio.excitation == "white" and not hasattr(cfg.audio, "samplerate")
    # saved configs hold only the new names
    from poe.config import config_to_dict

    assert "samplerate" not in config_to_dict(cfg.audio) and config_to_dict(cfg.audio)["sr"] == 8000
    with pytest.raises(ValueError, match="'audio.samplerate' is the deprecated name of 'audio.sr'; give only"):
        load_config(CollectConfig, None, ["audio.samplerate=8000", "audio.sr=8000"])
    assert cfg.audio.clip_samples == 2000


def test_audio_config_exposes_its_audio_format():
    from poe.audio import AudioFormat

    fmt = AudioConfig(sr=8000, chirp_f1=4000.0, channel_map=(0, 1, 2), clip_s=0.5, background_s=2.0).audio_format
    assert fmt == AudioFormat(sr=8000, n_channels=3, clip_s=0.5, background_s=2.0)
    assert (fmt.clip_samples, fmt.background_samples) == (4000, 16000)


def test_hardware_config_names_differ_from_the_twin_and_old_names_warn():
    import poe.hardware
    import poe.hardware.config as hc
    import poe.sim

    new = {"ServoConfig": hc.ServoBusConfig, "TrajectoryConfig": hc.CollectTrajectoryConfig,
           "CameraConfig": hc.RGBDCameraConfig}
    import warnings

    for old, cls in new.items():
        with warnings.catch_warnings():  # poe.sim may have renamed (and deprecated) its own class too
            warnings.simplefilter("ignore", DeprecationWarning)
            assert getattr(poe.sim, old) is not cls
        with pytest.warns(DeprecationWarning, match=f"poe.hardware.{old} is deprecated"):
            assert getattr(poe.hardware, old) is cls
        with pytest.warns(DeprecationWarning, match=f"poe.hardware.config.{old} is deprecated"):
            assert getattr(hc, old) is cls


@pytest.mark.parametrize("build, exc, match", [
    (lambda: ServoBusConfig(retries="2"), TypeError, "servo.retries: expected an int, got str"),
    (lambda: ServoBusConfig(min_positions=(1500.0, 1500)), TypeError, r"servo.min_positions\[0\]: expected an int"),
    (lambda: ServoBusConfig(move_timeout_s=0), ValueError, "servo.move_timeout_s: expected a number > 0"),
    (lambda: AudioConfig(sr=16000.0), TypeError, "audio.sr: expected an int, got float"),
    (lambda: AudioConfig(excitation="pink"), ValueError, "audio.excitation: expected one of 'white', 'chirp', 'none'"),
    (lambda: AudioConfig(amplitude=1.5), ValueError, "audio.amplitude: expected a number >= 0 and <= 1"),
    (lambda: LiveConfig(max_backlog=0), ValueError, r"live.max_backlog: expected an int >= 1, got 0"),
    (lambda: PointCloudConfig(marker_min_points=2.5), TypeError, "pointcloud.marker_min_points: expected an int"),
])
def test_wrong_types_are_type_errors_and_wrong_values_value_errors(build, exc, match):
    with pytest.raises(exc, match=match):
        build()


def test_every_name_poe_hardware_exports_resolves():
    import poe.hardware

    missing = [name for name in poe.hardware.__all__ if not hasattr(poe.hardware, name)]
    assert missing == []
