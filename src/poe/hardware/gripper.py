"""The real gripper's configuration: one Dynamixel bus with 2N servos, one multichannel interface.

The typed config, the servo bus of all fingers, the N speaker drives of the excitation scheme (one
output block, or the looped excitation of :class:`poe.hardware.gripper_audio.GripperAudio`), the
:class:`~poe.hardware.config.AudioConfig` of the one duplex stream, and the split of one input block
into the :class:`poe.models.gripper.GripperProprioceptor` layout. ``poe-collect`` and ``poe-live``
for a gripper: :mod:`poe.hardware.gripper_collect`, :mod:`poe.hardware.gripper_live`.

>>> cfg = GripperHardwareConfig()
>>> cfg.servo_bus_config().ids
(1, 2, 3, 4, 5, 6)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Union

import numpy as np

from ..audio.excitation import ExcitationConfig, drives
from ..finger.gripper import GripperConfig
from ..validation import check_choice, check_float, check_int
from .config import AudioConfig, ServoBusConfig

__all__ = ["GripperAudioConfig", "GripperHardwareConfig"]


def _default_maps() -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(range(8 * i, 8 * i + 6)) for i in range(3))


@dataclass
class GripperAudioConfig:
    """N arrays (or one interface) as one input stream: finger i's microphones ``channel_maps[i]`` and
    its speaker loopback ``reference_channels[i]`` (0-based inputs); finger i's speaker on output i.

    Default: three ReSpeaker-style 8-channel blocks aggregated into 24 inputs (mics 0-5, loopback 6
    of each block).

    ``output_devices`` empty: the N drives go out on outputs 0..N-1 of the input device (one duplex
    stream); otherwise finger i's drive is played by its own output stream on ``output_devices[i]``
    (a PortAudio index or name substring), the input device recording only. ``settle_s``,
    ``background_s``, ``blocksize``, ``latency``, ``dtype``: as :class:`~poe.hardware.config.AudioConfig`.
    """

    device: int | str | None = None
    sr: int = 16000
    input_channels: int = 24
    channel_maps: tuple[tuple[int, ...], ...] = field(default_factory=_default_maps)
    reference_channels: tuple[int, ...] = (6, 14, 22)
    amplitude: float = 0.3
    seed: int = 0
    clip_s: float = 0.25
    excitation: ExcitationConfig = field(default_factory=ExcitationConfig)
    output_devices: tuple[Union[int, str], ...] = ()
    background_s: float = 1.0
    settle_s: float = 0.05
    blocksize: int = 0
    latency: Union[float, str] = "high"
    dtype: str = "int16"

    def __post_init__(self) -> None:
        check_choice("gripper_audio.dtype", self.dtype, ("int16", "float32"))
        self.output_devices = tuple(self.output_devices)
        if self.output_devices and len(self.output_devices) != len(self.channel_maps):
            raise ValueError(f"gripper_audio.output_devices: expected {len(self.channel_maps)} devices (one per "
                             f"finger) or none, got {list(self.output_devices)}")
        check_int("gripper_audio.sr", self.sr)
        check_int("gripper_audio.input_channels", self.input_channels)
        check_float("gripper_audio.amplitude", self.amplitude, strict=False, maximum=1.0)
        self.channel_maps = tuple(tuple(int(c) for c in m) for m in self.channel_maps)
        self.reference_channels = tuple(int(c) for c in self.reference_channels)
        if len(self.reference_channels) != len(self.channel_maps):
            raise ValueError(f"gripper_audio.reference_channels: expected {len(self.channel_maps)} channels "
                             f"(one per finger), got {list(self.reference_channels)}")
        used = [c for m in self.channel_maps for c in m] + list(self.reference_channels)
        bad = sorted({c for c in used if not 0 <= c < self.input_channels})
        if bad:
            raise ValueError(f"gripper_audio: channels {bad} outside 0..{self.input_channels - 1}")
        dup = sorted({c for c in used if used.count(c) > 1})
        if dup:
            raise ValueError(f"gripper_audio: channels {dup} are used twice (each input is one finger's "
                             "microphone or one loopback)")

    @property
    def n_fingers(self) -> int:
        return len(self.channel_maps)

    def output_block(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, N) float32: every speaker's drive of one block (finger i on output i), ``amplitude`` x the scheme."""
        n_clip = int(round(self.sr * self.clip_s))
        rngs = [np.random.default_rng([self.seed, i, int(rng.integers(2**31))]) for i in range(self.n_fingers)]
        return (self.amplitude * drives(self.excitation, self.n_fingers, n, self.sr, rngs, period=n_clip)).T.astype(
            np.float32)

    @property
    def clip_samples(self) -> int:
        return int(round(self.sr * self.clip_s))

    def duplex_config(self) -> AudioConfig:
        """The :class:`AudioConfig` of the one input (duplex) stream: every finger's microphones in finger
        order (``channel_map``, 6 per finger), the N loopbacks (``reference_channels``), N outputs (1 with
        ``output_devices``: the input device then plays nothing)."""
        return AudioConfig(device=self.device, sr=self.sr, input_channels=self.input_channels,
                           channel_map=tuple(c for m in self.channel_maps for c in m),
                           reference_channels=tuple(self.reference_channels),
                           output_channels=1 if self.output_devices else self.n_fingers, excitation="none",
                           amplitude=self.amplitude, seed=self.seed, clip_s=self.clip_s, background_s=self.background_s,
                           settle_s=self.settle_s, blocksize=self.blocksize, latency=self.latency, dtype=self.dtype)

    def loop_samples(self) -> int:
        """Length of the looped excitation: one MLS period (``mls``), else the whole clips nearest 1 s
        (``slots``: a multiple of the clip, so every clip starts at slot phase 0), else 1 s."""
        if self.excitation.scheme == "mls":
            return 2 ** self.excitation.mls_bits - 1
        n = self.clip_samples
        return n * max(1, round(self.sr / n)) if self.excitation.scheme == "slots" else self.sr

    def excitation_loop(self) -> np.ndarray:
        """(L, N) float32 in [-1, 1]: the N drives of one loop (:meth:`loop_samples`), finger i in column i:
        ``amplitude`` x the scheme's unit-rms drive / 3, clipped at +-1 (the single finger's white-noise
        scaling, :func:`poe.hardware.microphones.make_excitation`); seeds ``[seed, i]``."""
        L = self.loop_samples()
        rngs = [np.random.default_rng([self.seed, i]) for i in range(self.n_fingers)]
        d = drives(self.excitation, self.n_fingers, L, self.sr, rngs, period=self.clip_samples)
        return (self.amplitude * np.clip(d / 3.0, -1.0, 1.0)).T.astype(np.float32)

    def split_input(self, block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One input block (n, input_channels) -> recording (N * 6, n) and references (N, n)."""
        b = np.asarray(block)
        if b.ndim != 2 or b.shape[1] != self.input_channels:
            raise ValueError(f"block: expected shape (samples, {self.input_channels}), got {b.shape}")
        mics = np.concatenate([np.asarray(m) for m in self.channel_maps])
        return b[:, mics].T.copy(), b[:, list(self.reference_channels)].T.copy()


@dataclass
class GripperHardwareConfig:
    """The gripper (palm, servo ids), its one Dynamixel bus and its audio interface."""

    gripper: GripperConfig = field(default_factory=GripperConfig)
    servo: ServoBusConfig = field(default_factory=ServoBusConfig)
    audio: GripperAudioConfig = field(default_factory=GripperAudioConfig)

    def __post_init__(self) -> None:
        if self.audio.n_fingers != self.gripper.n_fingers:
            raise ValueError(f"audio.channel_maps: expected {self.gripper.n_fingers} microphone maps (one per "
                             f"finger), got {self.audio.n_fingers}")

    def servo_bus_config(self) -> ServoBusConfig:
        """The bus of all 2N servos: ids from ``gripper.servo_ids``, each finger's two limits / home
        positions as ``servo``'s (its first two entries)."""
        ids = tuple(i for pair in self.gripper.finger_servo_ids for i in pair)
        s, n = self.servo, self.gripper.n_fingers
        return replace(s, ids=ids, min_positions=tuple(s.min_positions[:2]) * n,
                       max_positions=tuple(s.max_positions[:2]) * n, home_positions=tuple(s.home_positions[:2]) * n)

    def finger_goals(self, goals: np.ndarray) -> np.ndarray:
        """Per-finger goals (N, 2) ticks -> the bus order (2N,)."""
        g = np.asarray(goals)
        if g.shape != (self.gripper.n_fingers, 2):
            raise ValueError(f"goals: expected shape ({self.gripper.n_fingers}, 2), got {g.shape}")
        return g.reshape(-1)
