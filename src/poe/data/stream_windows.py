"""Short windows cut from stream files, as a format-v1 sample dataset (for training on moving data).

Each camera frame at time ``t`` of a stream gives one sample: the ``window_s`` of audio (and
reference) *ending* at ``t`` (the newest audio sample is the camera frame's), the camera's key points
and cloud of that frame, and the ground-truth mesh at ``t`` (and, for a stream with contact episodes, the contact labels at
``t``: :meth:`StreamFile.contact_at`). A model trained on these learns the
shape at the newest sample of its window. The streams must share the finger, sample rate and
background (streams of one moving-twin config do).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .sample import Sample
from .stream import StreamFile
from .writer import DatasetWriter

logger = logging.getLogger(__name__)

__all__ = ["window_ends", "window_dataset"]

_STREAM_GAP = 5.0   # s between streams in the timestamps


def window_ends(times, sr: int, n_window: int, n_audio: int) -> np.ndarray:
    """Audio end samples (k,) (exclusive) of the windows whose newest sample is at ``times`` (k,) s;
    -1 where the window would start before the stream or end after it."""
    ends = np.round(np.asarray(times, dtype=np.float64) * sr).astype(np.int64)
    return np.where((ends - n_window >= 0) & (ends <= n_audio), ends, -1)


def window_dataset(streams, window_s: float, out_path, *, split_seed: int = 0, overwrite: bool = True) -> Path:
    """Write the camera-frame windows of ``streams`` (paths or :class:`StreamFile`) to ``out_path``.

    Sample ``trajectory`` is the stream's position in ``streams``; ``timestamp`` is ``t`` plus
    ``(stream position) x (duration + 5 s)``. Returns the path.
    """
    files = [s if isinstance(s, StreamFile) else StreamFile(s) for s in streams]
    if not files:
        raise ValueError("streams: expected at least one stream file")
    first = files[0]
    for f in files[1:]:
        if f.sr != first.sr or not np.array_equal(f.background, first.background):
            raise ValueError(f"{f.path}: sample rate or background differs from {first.path}; "
                             "windows of one dataset need one session")
    n_win = int(round(float(window_s) * first.sr))
    if n_win < 1:
        raise ValueError(f"window_s: expected at least one sample, got {window_s!r}")
    writer = DatasetWriter(out_path, finger=first.finger, sr=first.sr, background=first.background,
                           background_reference=first.background_reference, overwrite=overwrite,
                           split_seed=split_seed, attrs={"windows_of": [str(f.path) for f in files],
                                                         "window_s": float(window_s)})
    offset = 0.0
    with writer:
        for k, f in enumerate(files):
            d = f.data
            ends = window_ends(d.camera_time, f.sr, n_win, f.n_audio)
            keep = np.flatnonzero(ends > 0)
            meshes = f.mesh_at(d.camera_time[keep])
            touch = f.contact_at(d.camera_time[keep])       # None: a stream without contact labels
            st = d.shape_time
            for j, c in enumerate(keep):
                audio, ref = f.window(int(ends[c]), n_win)
                i = int(np.clip(np.searchsorted(st, d.camera_time[c], side="right") - 1, 0, len(st) - 1))
                labels = {"contact_force": 0.0} if touch is None else {
                    "contact": bool(touch["contact"][j]), "contact_depth": float(touch["contact_depth"][j]),
                    "contact_force": float(touch["contact_force"][j]),
                    "contact_point": touch["contact_point"][j] if touch["contact"][j] else None}
                writer.append(Sample(audio=audio, reference=ref, servo_positions=d.servo_positions[i],
                                     keypoints=d.keypoints[c], keypoint_visible=d.keypoint_visible[c],
                                     cloud=d.clouds[c] if len(d.clouds[c]) else np.zeros((1, 3), np.float32),
                                     timestamp=offset + float(d.camera_time[c]), trajectory=k,
                                     mesh_vertices=meshes[j].astype(np.float32), **labels))
            offset += f.duration_s + _STREAM_GAP
    logger.info("windows of %.3f s: %d samples from %d streams -> %s", window_s, len(writer), len(files), out_path)
    return Path(out_path)
