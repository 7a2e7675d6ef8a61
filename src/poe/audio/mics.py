"""Paper names of the microphones: channel 0 is ``mic1``."""

from __future__ import annotations

import numpy as np

__all__ = ["MIC_NAMES", "mic_name", "mic_index"]

#: Names of the six microphones in the paper; ``MIC_NAMES[i]`` is channel ``i``.
MIC_NAMES = ("mic1", "mic2", "mic3", "mic4", "mic5", "mic6")


def mic_name(index: int) -> str:
    """Paper name of the microphone on channel ``index`` (0-based): ``0 -> "mic1"``."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"mic index: expected an int >= 0, got {index!r}")
    return f"mic{int(index) + 1}"


def mic_index(name: str) -> int:
    """0-based channel of a paper microphone name: ``"mic1" -> 0``."""
    if not isinstance(name, str) or not name.startswith("mic") or not name[3:].isdigit() or int(name[3:]) < 1:
        raise ValueError(f"mic name: expected 'mic1', 'mic2', ..., got {name!r}")
    return int(name[3:]) - 1
