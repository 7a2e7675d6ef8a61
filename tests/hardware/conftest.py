"""Fixtures of the hardware tests: an emulated servo bus on a pty."""

from __future__ import annotations

import pytest

from poe.hardware.emulator import ServoEmulator


def train_tiny_poem(directory, finger, *, clip_s: float | None = None):
    """A POE-M trained for two epochs on a 16-sample synthetic dataset in ``directory`` (the live
    loop only needs a real model); ``clip_s``: clips and feature windows of that length (default:
    the synthetic dataset's and the features' own)."""
    from poe.data import PoeDataset
    from poe.models import POEM, RunConfig, TrainConfig

    from ..conftest import make_synthetic_dataset

    path = directory / "synthetic.h5"
    clip = {} if clip_s is None else {"n_clip": int(round(clip_s * 16000))}
    make_synthetic_dataset(path, finger, n=16, **clip)
    cfg = RunConfig(model="poem", train=TrainConfig(epochs=2, progress=False, device="cpu", val_chamfer=False))
    cfg.poem.eval_anchors = 2
    cfg.poem.anchor_iters = 10
    if clip_s is not None:
        cfg.features.clip_s = clip_s
    with PoeDataset(path) as ds:
        model = POEM(cfg, ds.finger)
        model.fit(ds, ds.split["train"][:8], ds.split["train"][8:])
    return model


@pytest.fixture
def emulator():
    """Two XC330 servos (ids 1, 2) at 2048 on a pty, served by a child process."""
    pytest.importorskip("dynamixel_sdk")
    emu = ServoEmulator(ids=(1, 2))
    emu.start()
    try:
        yield emu
    finally:
        emu.stop()


# --------------------------------------------------------------------------------------------
# A virtual 8-channel microphone array on real PortAudio/ALSA.
#
# ALSA's `file` PCM plugin on the `null` PCM, configured by a test-local config through
# ALSA_CONFIG_PATH: capture reads its samples from a FIFO that a thread here feeds (the
# "microphones", paced by the writer), playback is written to a file (the "speaker").

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

N_DEVICE_CHANNELS = 8


def device_signal(start: int, n: int, channels: int = N_DEVICE_CHANNELS) -> np.ndarray:
    """What the virtual array delivers from frame ``start``: channel c is (c + 1) * 1000 + (frame % 500)."""
    frames = (start + np.arange(n)) % 500
    return ((np.arange(channels)[None, :] + 1) * 1000 + frames[:, None]).astype(np.int16)


@dataclass
class VirtualArray:
    """The test's 8-channel array: a real ALSA device for PortAudio, or (only where PortAudio cannot
    open any device) a clearly marked FAKE stream with the same signal (``stream_factory`` set)."""

    name: str | None
    samplerate: int
    speaker_file: Path | None
    speed: float
    stream_factory: object = None

    @property
    def fake(self) -> bool:
        return self.stream_factory is not None


def _fake_array(reason: str) -> VirtualArray:
    import warnings

    from poe.hardware.microphones import ReplayStream

    warnings.warn(f"FAKE audio stream in the hardware tests: {reason}", stacklevel=2)
    recording = device_signal(0, 16000 * 4)

    def factory(**kw):
        return ReplayStream(recording, kw["samplerate"], 256, kw["callback"], output_channels=kw["channels"][1],
                            realtime=True, dtype=kw["dtype"], speed=4.0)

    return VirtualArray(None, 16000, None, 4.0, factory)


class _FifoWriter(threading.Thread):
    def __init__(self, path: Path, samplerate: int, speed: float) -> None:
        super().__init__(daemon=True, name="virtual-mic-array")
        self.path, self.samplerate, self.speed = path, samplerate, speed
        self.stop = threading.Event()
        self.block = 256

    def run(self) -> None:
        block = self.block
        while not self.stop.is_set():
            fd = os.open(self.path, os.O_WRONLY)  # blocks until ALSA opens the capture side
            frame, t0 = 0, time.monotonic()
            try:
                while not self.stop.is_set():
                    os.write(fd, device_signal(frame, block).tobytes())
                    frame += block
                    delay = t0 + frame / (self.samplerate * self.speed) - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
            except (BrokenPipeError, OSError):
                pass
            finally:
                os.close(fd)


def _stop_writer(writer: _FifoWriter, fifo: Path) -> None:
    writer.stop.set()
    try:  # unblock a writer waiting in open()
        fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
        os.close(fd)
    except OSError:
        pass
    writer.join(2)


@pytest.fixture(scope="session")
def virtual_array(tmp_path_factory):
    """A PortAudio device "poe_virtual_array" (8 in, 8 out) backed by ALSA plugins; skips without PortAudio."""
    if os.environ.get("POE_TEST_FAKE_AUDIO"):
        yield _fake_array("POE_TEST_FAKE_AUDIO is set")
        return
    folder = tmp_path_factory.mktemp("alsa")
    fifo = folder / "mics.fifo"
    os.mkfifo(fifo)
    speaker = folder / "speaker.raw"
    conf = folder / "asound.conf"
    conf.write_text(
        "pcm.poe_virtual_array {\n"
        "    type asym\n"
        '    playback.pcm "poe_speaker"\n'
        '    capture.pcm "poe_mics"\n'
        "}\n"
        "pcm.poe_mics {\n"
        "    type plug\n"
        '    slave { pcm "poe_mics_raw"; format S16_LE; channels 8; rate 16000 }\n'
        "}\n"
        "pcm.poe_mics_raw {\n"
        "    type file\n"
        '    slave.pcm "null"\n'
        '    file "/dev/null"\n'
        f'    infile "{fifo}"\n'
        '    format "raw"\n'
        "}\n"
        "pcm.poe_speaker {\n"
        "    type plug\n"
        '    slave { pcm "poe_speaker_raw"; format S16_LE; channels 1; rate 16000 }\n'
        "}\n"
        "pcm.poe_speaker_raw {\n"
        "    type file\n"
        '    slave.pcm "null"\n'
        f'    file "{speaker}"\n'
        '    format "raw"\n'
        "}\n"
    )
    system_conf = "/usr/share/alsa/alsa.conf"
    old = os.environ.get("ALSA_CONFIG_PATH")
    os.environ["ALSA_CONFIG_PATH"] = f"{system_conf}:{conf}" if os.path.exists(system_conf) else str(conf)
    # the writer must run before PortAudio initialises: listing devices opens the FIFO
    writer = _FifoWriter(fifo, 16000, speed=4.0)
    writer.start()
    try:
        sd = __import__("sounddevice")
    except (OSError, ImportError) as exc:  # libportaudio2 missing
        _stop_writer(writer, fifo)
        yield _fake_array(f"PortAudio is not available ({exc}); install the Debian package libportaudio2")
        return
    sd._terminate()
    sd._initialize()
    try:
        names = [d["name"] for d in sd.query_devices()]
        if "poe_virtual_array" in names:
            yield VirtualArray("poe_virtual_array", 16000, speaker, writer.speed)
        else:
            yield _fake_array(f"PortAudio did not list the ALSA test device (devices: {names})")
    finally:
        _stop_writer(writer, fifo)
        if old is None:
            os.environ.pop("ALSA_CONFIG_PATH", None)
        else:
            os.environ["ALSA_CONFIG_PATH"] = old
        sd._terminate()
        sd._initialize()
