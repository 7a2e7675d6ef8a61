"""Format-v1 stream files: one continuous recording plus time-stamped shapes and camera frames.

The stream extension of format v1 (data/README.md, "Stream files"): the root attributes,
``finger/`` and ``audio/`` groups of a v1 dataset, and a ``stream/`` group instead of ``samples/``.
Audio sample ``i`` is at time ``i / sr`` s; shapes and camera frames carry their own times on the
same clock. :func:`write_stream` writes one (atomically: a temporary file renamed at the end),
:class:`StreamFile` reads and validates it.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..finger import Finger
from . import layout as L
from .hdf5_files import LIBVER
from .sample import check_array, check_reference

__all__ = ["STREAM_GROUP", "StreamContact", "StreamData", "StreamFile", "write_stream", "is_stream_file"]

STREAM_GROUP = "stream"
STREAM_VERSION = 1


@dataclass
class StreamContact:
    """Time-stamped contact labels of a stream, one per shape frame (``F``), and its episodes (``E``).

    Attributes
    ----------
    contact : (F,) bool
        The probe touches the finger (force > 0).
    contact_point : (F, 3) float32, mm
        The episode's first-touch point on the surface; NaN without contact.
    contact_depth : (F,) float32, mm
        Travel of the probe past the first touch (0 without contact).
    contact_force : (F,) float32, N
    penetration : (F,) float32, mm
        Deepest surface point inside the probe.
    episode_start, episode_end : (E,) float64, s
        The arm's episodes (the holds they occupy), on the stream clock.
    """

    contact: np.ndarray
    contact_point: np.ndarray
    contact_depth: np.ndarray
    contact_force: np.ndarray
    penetration: np.ndarray
    episode_start: np.ndarray
    episode_end: np.ndarray

    FIELDS = ("contact", "contact_point", "contact_depth", "contact_force", "penetration", "episode_start",
              "episode_end")

    def validate(self, n_frames: int) -> None:
        f = n_frames
        check_array("contact.contact", self.contact, (f,), dtype_kind="b")
        check_array("contact.contact_point", self.contact_point, (f, 3), allow_nan=True)
        for name in ("contact_depth", "contact_force", "penetration"):
            check_array(f"contact.{name}", getattr(self, name), (f,))
        e = len(check_array("contact.episode_start", self.episode_start, (None,)))
        check_array("contact.episode_end", self.episode_end, (e,))


@dataclass
class StreamData:
    """The content of one stream (``M`` mics, ``S`` audio samples, ``F`` shapes, ``C`` camera frames).

    Attributes
    ----------
    audio : (M, S) int16 or float32
    reference : (r, S), dtype of ``audio``, or None
    shape_time : (F,) float64, s, strictly increasing
    mesh_vertices : (F, n, 3) float32, mm (linear in time between frames)
    tendon_tension : (F, t) float32, N
    servo_positions : (F, 2) int32, ticks
    camera_time : (C,) float64, s, strictly increasing
    keypoints : (C, K, 3) float32, mm, NaN where hidden
    keypoint_visible : (C, K) bool
    clouds : list of C (p_c, 3) float32 arrays
    servo_time : (G,) float64 and goal_ticks : (G, 2) float64, optional: the commanded profile
    contact : StreamContact, optional
        Contact labels at the shape frames (streams with the arm's contact episodes).
    """

    audio: np.ndarray
    reference: np.ndarray | None
    shape_time: np.ndarray
    mesh_vertices: np.ndarray
    tendon_tension: np.ndarray
    servo_positions: np.ndarray
    camera_time: np.ndarray
    keypoints: np.ndarray
    keypoint_visible: np.ndarray
    clouds: list
    servo_time: np.ndarray | None = None
    goal_ticks: np.ndarray | None = None
    contact: StreamContact | None = None

    def validate(self, finger: Finger) -> None:
        """ValueError naming the field (expected shape quoted) for anything inconsistent."""
        m, n, k = finger.n_mics, finger.n_vertices, finger.n_keypoints
        audio = check_array("audio", self.audio, (m, None), dtype_kind="a")
        if audio.dtype not in (np.int16, np.float32):
            raise ValueError(f"audio: expected int16 or float32 samples, got dtype {audio.dtype}")
        if self.reference is not None:
            check_reference(self.reference, audio)
        t = check_array("shape_time", self.shape_time, (None,))
        _increasing("shape_time", t)
        f = len(t)
        check_array("mesh_vertices", self.mesh_vertices, (f, n, 3))
        check_array("tendon_tension", self.tendon_tension, (f, None))
        check_array("servo_positions", self.servo_positions, (f, 2), dtype_kind="i")
        ct = check_array("camera_time", self.camera_time, (None,))
        _increasing("camera_time", ct)
        c = len(ct)
        check_array("keypoints", self.keypoints, (c, k, 3), allow_nan=True)
        check_array("keypoint_visible", self.keypoint_visible, (c, k), dtype_kind="b")
        if len(self.clouds) != c:
            raise ValueError(f"clouds: expected {c} clouds (one per camera frame), got {len(self.clouds)}")
        for i, cloud in enumerate(self.clouds):
            check_array(f"clouds[{i}]", cloud, (None, 3))
        if (self.servo_time is None) != (self.goal_ticks is None):
            raise ValueError("servo_time, goal_ticks: give both or neither")
        if self.servo_time is not None:
            st = check_array("servo_time", self.servo_time, (None,))
            _increasing("servo_time", st)
            check_array("goal_ticks", self.goal_ticks, (len(st), 2))
        if self.contact is not None:
            if not isinstance(self.contact, StreamContact):
                raise TypeError(f"contact: expected a StreamContact, got {type(self.contact).__name__}")
            self.contact.validate(f)


def _increasing(name: str, t: np.ndarray) -> None:
    if len(t) == 0:
        raise ValueError(f"{name}: expected at least one time, got shape (0,)")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name}: expected strictly increasing times (s)")


def write_stream(path, data: StreamData, *, finger: Finger, sr: int, background, background_reference=None,
                 source: str = "sim", attrs: dict | None = None, overwrite: bool = False) -> Path:
    """Write ``data`` as a format-v1 stream file at ``path`` (validated first; atomic rename)."""
    from .. import __version__

    if not isinstance(data, StreamData):
        raise TypeError(f"data: expected a StreamData, got {type(data).__name__}")
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    data.validate(finger)
    bg = check_array("background", background, (finger.n_mics, None), dtype_kind="a")
    if bg.dtype != np.asarray(data.audio).dtype:
        raise ValueError(f"background: expected dtype {np.asarray(data.audio).dtype} like the audio, got {bg.dtype}")
    if (background_reference is None) != (data.reference is None):
        raise ValueError("background_reference: give it exactly when the stream has a reference")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    with h5py.File(tmp, "w", libver=LIBVER) as f:
        f.attrs.update({"format_version": L.FORMAT_VERSION, "source": source, "poe_version": __version__,
                        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(), "split_seed": 0,
                        "user_attrs": json.dumps(attrs or {}, default=str), "stream_version": STREAM_VERSION})
        g = f.create_group(L.FINGER_GROUP)
        g.attrs["config"] = finger.to_metadata()
        for name in L.FINGER_DATASETS:
            g.create_dataset(name, data=np.asarray(getattr(finger, name)))
        a = f.create_group(L.AUDIO_GROUP)
        a.attrs["sr"] = int(sr)
        a.attrs["channel_map"] = np.arange(finger.n_mics, dtype=np.int32)
        a.attrs["mic_names"] = json.dumps([f"mic{i + 1}" for i in range(finger.n_mics)])
        a.create_dataset("background", data=bg)
        if background_reference is not None:
            a.create_dataset(L.BACKGROUND_REFERENCE, data=check_reference(background_reference, bg))
        s = f.create_group(STREAM_GROUP)
        s.attrs["n_audio"] = int(np.asarray(data.audio).shape[1])
        s.create_dataset("audio", data=data.audio)
        if data.reference is not None:
            s.create_dataset(L.REFERENCE, data=data.reference)
        sh = s.create_group("shapes")
        sh.attrs["interpolation"] = "linear"
        sh.create_dataset("time", data=np.asarray(data.shape_time, np.float64))
        sh.create_dataset(L.MESH_VERTICES, data=np.asarray(data.mesh_vertices, np.float32))
        sh.create_dataset(L.TENDON_TENSION, data=np.asarray(data.tendon_tension, np.float32))
        sh.create_dataset("servo_positions", data=np.asarray(data.servo_positions, np.int32))
        cam = s.create_group("camera")
        cam.create_dataset("time", data=np.asarray(data.camera_time, np.float64))
        cam.create_dataset("keypoints", data=np.asarray(data.keypoints, np.float32))
        cam.create_dataset("keypoint_visible", data=np.asarray(data.keypoint_visible, bool))
        clouds = [np.asarray(c, np.float32).reshape(-1, 3) for c in data.clouds]
        cam.create_dataset(L.CLOUD_POINTS, data=np.concatenate(clouds) if clouds else np.zeros((0, 3), np.float32))
        cam.create_dataset(L.CLOUD_OFFSETS, data=np.concatenate([[0], np.cumsum([len(c) for c in clouds])]).astype(np.int64))
        if data.servo_time is not None:
            sv = s.create_group("servo")
            sv.create_dataset("time", data=np.asarray(data.servo_time, np.float64))
            sv.create_dataset("goal_ticks", data=np.asarray(data.goal_ticks, np.float64))
        if data.contact is not None:   # labels at the shape frames: stream/contact/<field>
            ct = s.create_group("contact")
            for name in StreamContact.FIELDS:
                v = np.asarray(getattr(data.contact, name))
                dtype = bool if name == "contact" else (np.float64 if name.startswith("episode") else np.float32)
                ct.create_dataset(name, data=v.astype(dtype))
    os.replace(tmp, path)
    return path


def is_stream_file(path) -> bool:
    """Whether ``path`` is an HDF5 file with a ``stream/`` group (a stream, not a sample dataset)."""
    try:
        with h5py.File(path, "r") as f:
            return STREAM_GROUP in f
    except OSError:
        return False


class StreamFile:
    """A format-v1 stream file, read into memory and validated (ValueError naming the field).

    Attributes
    ----------
    path : Path
    finger : Finger
    sr : int
    background : (M, n_bg), background_reference : (r, n_bg) or None
    data : StreamData
    attrs : dict
        The root ``user_attrs`` (JSON decoded).
    """

    def __init__(self, path):
        self.path = Path(path)
        with h5py.File(self.path, "r") as f:
            if f.attrs.get("format_version") != L.FORMAT_VERSION:
                raise ValueError(f"{self.path}: format_version is {f.attrs.get('format_version')}, "
                                 f"expected {L.FORMAT_VERSION}")
            if STREAM_GROUP not in f:
                raise ValueError(f"{self.path}: has no 'stream' group (a sample dataset? use poe.data.open_dataset)")
            self.finger = Finger.from_metadata(f[L.FINGER_GROUP].attrs["config"])
            for name in L.FINGER_DATASETS:
                if not np.array_equal(f[L.FINGER_GROUP][name][()], np.asarray(getattr(self.finger, name))):
                    raise ValueError(f"{self.path}: 'finger/{name}' does not match the mesh generated from "
                                     "'finger/config'")
            a = f[L.AUDIO_GROUP]
            self.sr = int(a.attrs["sr"])
            self.background = a["background"][()]
            self.background_reference = a[L.BACKGROUND_REFERENCE][()] if L.BACKGROUND_REFERENCE in a else None
            self.attrs = json.loads(f.attrs.get("user_attrs", "{}"))
            s = f[STREAM_GROUP]
            sh, cam = s["shapes"], s["camera"]
            pts, off = cam[L.CLOUD_POINTS][()], cam[L.CLOUD_OFFSETS][()]
            if off.ndim != 1 or off[0] != 0 or np.any(np.diff(off) < 0) or off[-1] != len(pts):
                raise ValueError(f"{self.path}: 'stream/camera/cloud_offsets': expected non-decreasing offsets "
                                 f"from 0 to {len(pts)}")
            sv = s["servo"] if "servo" in s else None
            self.data = StreamData(
                audio=s["audio"][()], reference=s[L.REFERENCE][()] if L.REFERENCE in s else None,
                shape_time=sh["time"][()], mesh_vertices=sh[L.MESH_VERTICES][()],
                tendon_tension=sh[L.TENDON_TENSION][()], servo_positions=sh["servo_positions"][()],
                camera_time=cam["time"][()], keypoints=cam["keypoints"][()],
                keypoint_visible=cam["keypoint_visible"][()],
                clouds=[pts[off[i]:off[i + 1]] for i in range(len(off) - 1)],
                servo_time=None if sv is None else sv["time"][()], goal_ticks=None if sv is None else sv["goal_ticks"][()],
                contact=StreamContact(**{k: s["contact"][k][()] for k in StreamContact.FIELDS}) if "contact" in s else None)
        try:
            self.data.validate(self.finger)
        except ValueError as exc:
            raise ValueError(f"{self.path}: 'stream/' {exc}") from None

    @property
    def n_audio(self) -> int:
        return int(self.data.audio.shape[1])

    @property
    def duration_s(self) -> float:
        return self.n_audio / self.sr

    @property
    def has_reference(self) -> bool:
        return self.data.reference is not None

    def mesh_at(self, t) -> np.ndarray:
        """Ground-truth vertices (k, n, 3) float64 at times ``t`` (k,) s: linear between shape frames."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        st = self.data.shape_time
        x = np.interp(t, st, np.arange(len(st), dtype=np.float64))
        i0 = np.minimum(np.floor(x).astype(int), len(st) - 1)
        i1 = np.minimum(i0 + 1, len(st) - 1)
        a = (x - i0)[:, None, None]
        V = self.data.mesh_vertices
        return (1 - a) * V[i0].astype(np.float64) + a * V[i1].astype(np.float64)

    def contact_at(self, t) -> dict | None:
        """Contact labels at times ``t`` (k,) s, or None for a stream without them: ``contact_depth``
        and ``contact_force`` (k,) linear between shape frames, ``contact`` (k,) bool (depth or force
        > 0), ``contact_point`` (k, 3) (the first-touch point of a neighbouring frame in contact; NaN
        without contact)."""
        c = self.data.contact
        if c is None:
            return None
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        st = self.data.shape_time
        x = np.interp(t, st, np.arange(len(st), dtype=np.float64))
        i0 = np.minimum(np.floor(x).astype(int), len(st) - 1)
        i1 = np.minimum(i0 + 1, len(st) - 1)
        a = x - i0
        lin = {k: (1 - a) * np.asarray(getattr(c, k), np.float64)[i0] + a * np.asarray(getattr(c, k), np.float64)[i1]
               for k in ("contact_depth", "contact_force")}
        on = (lin["contact_depth"] > 0) | (lin["contact_force"] > 0)
        pts = np.asarray(c.contact_point, np.float64)
        point = np.where(np.asarray(c.contact)[i0][:, None], pts[i0], pts[i1])
        return {"contact": on, "contact_point": np.where(on[:, None], point, np.nan), **lin}

    def window(self, end: int, n: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Audio (M, n) and reference (r, n) or None of the ``n`` samples before sample ``end`` (exclusive)."""
        if not (0 <= end - n and end <= self.n_audio):
            raise ValueError(f"window: samples [{end - n}, {end}) are outside the stream's [0, {self.n_audio})")
        ref = None if self.data.reference is None else self.data.reference[:, end - n:end]
        return self.data.audio[:, end - n:end], ref
