"""Independent random streams of the twin, one per subsystem, keyed by name (not by draw order).

Each trajectory of a dataset gets one generator per subsystem from
``numpy.random.SeedSequence([seed, 1, trajectory, key])``, with a fixed integer ``key`` per
stream name (:data:`STREAM_KEYS`). A subsystem draws only from its own stream, so changing the
settings of one (an acoustic level, the camera's noise, whether a servo whine is drawn at all)
leaves every other subsystem's draws -- and so the servo readings, shapes and clouds --
bit-identical. New streams get new keys; existing keys never change.
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAM_KEYS", "ACOUSTIC_STREAMS", "trajectory_streams", "background_streams", "motion_streams"]

#: stream name -> key of its SeedSequence (stable: files made with a seed depend on these numbers)
STREAM_KEYS = {
    "trajectory": 11,    # waypoints, moves, which holds become contact episodes
    "arm": 12,           # the arm's episodes: direction, height, travel, sweep
    "encoder": 13,       # servo encoder noise
    "excitation": 21,    # the speaker's white-noise drive
    "self_noise": 22,    # microphone self-noise
    "room_noise": 23,    # the room's pink noise and its per-mic gains
    "servo_whine": 24,   # servo whine: fundamental jitter, phases, per-mic gains
    "temperature": 25,   # start temperature of the trajectory and its random walk
    "camera": 31,        # depth noise, dropout, down-sampling, segmentation and marker errors
}
#: the streams :meth:`poe.sim.acoustics.AcousticModel.record` draws from
ACOUSTIC_STREAMS = ("excitation", "self_noise", "room_noise", "servo_whine")


def _streams(entropy: list[int]) -> dict[str, np.random.Generator]:
    return {name: np.random.default_rng(np.random.SeedSequence([*entropy, key])) for name, key in STREAM_KEYS.items()}


def trajectory_streams(seed: int, trajectory: int) -> dict[str, np.random.Generator]:
    """One generator per subsystem (:data:`STREAM_KEYS`) for trajectory ``trajectory`` of dataset ``seed``."""
    return _streams([int(seed), 1, int(trajectory)])


def background_streams(seed: int) -> dict[str, np.random.Generator]:
    """The generators of the start-up background recording of dataset ``seed``."""
    return _streams([int(seed), 2])


def motion_streams(seed: int, stream: int) -> dict[str, np.random.Generator]:
    """The generators of moving-twin stream ``stream`` of dataset ``seed`` (:mod:`poe.sim.moving`):
    entropy ``[seed, 3, stream]``, disjoint from every static trajectory's."""
    return _streams([int(seed), 3, int(stream)])
