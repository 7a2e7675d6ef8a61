"""The one description of a recording's format, shared by the twin, the robot and the features.

:class:`AudioFormat` says how many microphones were recorded at which sample rate, and how long a
clip and the start-up background are. The twin's acoustics (``poe.sim``), the robot's duplex
stream (``poe.hardware``) and the feature extractor all use it, with one spelling per field:
``sr`` (Hz), ``n_channels``, ``clip_s`` and ``background_s`` (seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["AudioFormat"]


@dataclass(frozen=True)
class AudioFormat:
    """Sample rate, microphone count and clip lengths of a recording.

    Attributes
    ----------
    sr : int
        Sample rate in Hz (16000).
    n_channels : int
        Number of microphones (6).
    clip_s : float
        Length of one clip in seconds (0.25).
    background_s : float
        Length of the start-up background recording in seconds (1.0).
    """

    sr: int = 16000
    n_channels: int = 6
    clip_s: float = 0.25
    background_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("sr", "n_channels"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"AudioFormat.{name}: expected an int, got {type(value).__name__}")
            if value <= 0:
                raise ValueError(f"AudioFormat.{name}: expected > 0, got {value}")
        for name in ("clip_s", "background_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"AudioFormat.{name}: expected a number of seconds, got {type(value).__name__}")
            if not value > 0:
                raise ValueError(f"AudioFormat.{name}: expected > 0 s, got {value}")

    @property
    def clip_samples(self) -> int:
        """Samples per clip, ``round(sr * clip_s)``."""
        return int(round(self.sr * self.clip_s))

    @property
    def background_samples(self) -> int:
        """Samples of the background recording, ``round(sr * background_s)``."""
        return int(round(self.sr * self.background_s))
