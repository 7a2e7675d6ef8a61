"""Validating reader of format-v1 datasets."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..audio.audio_format import AudioFormat
from ..finger import Finger
from . import layout as L
from .hdf5_files import open_for_reading
from .audio_fields import AudioFieldsMixin, format_ids as _ids
from .sample import Sample
from .split import split_indices

logger = logging.getLogger(__name__)

__all__ = ["PoeDataset", "open_dataset"]


class PoeDataset(AudioFieldsMixin):
    """A format-v1 dataset opened for reading.

    Small per-sample fields (servo positions, key points, contact, timestamps) are loaded on
    open; audio clips, clouds and meshes are read on access. The file is validated on open:
    a missing file is an ``OSError``; a wrong ``format_version``, a missing field, a shape
    mismatch or NaN where values are required is a ``ValueError`` naming the field.

    Parameters
    ----------
    path : str or Path

    Attributes
    ----------
    finger : Finger
    sr : int
    channel_map : (n_mics,) int
    background : (n_mics, n_bg) int16 or float32
    servo_positions : (N, 2) int32
    keypoints : (N, 7, 3) float32 (NaN where hidden)
    keypoint_visible : (N, 7) bool
    contact : (N,) bool
    contact_point : (N, 3) float32
    contact_depth : (N,) float32
    contact_force : (N,) float32 or None
        Normal contact force in newtons; ``None`` when the file has none (hardware without a
        force sensor, files written before the field existed); see ``has_contact_force``.
    has_contact_force : bool
    tendon_tension : (N, t) float32 or None
        Each tendon's tension in newtons (twin files; ``None`` otherwise).
    mic_status : (N, n_mics) uint8 or None
        Health of each microphone in each sample's clip as checked by the collector, codes of
        :data:`poe.data.MIC_STATUS_CODES` (0 ok, 1 dead, 2 clipped, 3 noisy); ``None`` when the
        file has none (the twin, files written before the field existed); see :meth:`mic_statuses`.
    has_mic_status : bool
    has_reference : bool
        Whether the file stores the speaker drive recorded by the loopback channel(s)
        (``samples/reference``, :meth:`reference`, :meth:`reference_batch`, :attr:`background_reference`).
    has_audio_finite : bool
        Whether the file stores the per-sample, per-microphone finite flag ``samples/audio_finite``
        (written since the field exists); without it :meth:`audio_finite` checks the audio itself.
    audio_format : poe.audio.AudioFormat
        sr, microphone count, clip and background lengths of the recordings.
    timestamp : (N,) float64
    trajectory : (N,) int32
    source : str
    created : str
        When the file was created (ISO 8601, UTC; ``""`` when absent): a file written again at the
        same path has another one.
    attrs : dict
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"dataset not found: {self.path}")
        self._file = open_for_reading(self.path)
        try:
            self._load()
        except Exception:
            self._file.close()
            raise

    # -- validation ----------------------------------------------------------------------
    def _require(self, name: str):
        if name not in self._file:
            raise ValueError(f"{self.path}: missing field {name!r} (format v{L.FORMAT_VERSION})")
        return self._file[name]

    def _load(self) -> None:
        f = self._file
        version = f.attrs.get("format_version")
        if version is None:
            raise ValueError(f"{self.path}: missing attribute 'format_version'; not a poe dataset")
        if int(version) != L.FORMAT_VERSION:
            raise ValueError(f"{self.path}: format_version is {int(version)}, expected {L.FORMAT_VERSION}")
        self.source = str(f.attrs.get("source", "unknown"))
        self.created = str(f.attrs.get("created", ""))
        self.attrs = json.loads(f.attrs.get("user_attrs", "{}"))
        fg = self._require(L.FINGER_GROUP)
        if "config" not in fg.attrs:
            raise ValueError(f"{self.path}: missing attribute 'finger/config'")
        self.finger = Finger.from_metadata(fg.attrs["config"])
        for name in L.FINGER_DATASETS:
            stored = np.asarray(self._require(f"{L.FINGER_GROUP}/{name}"))
            ours = np.asarray(getattr(self.finger, name))
            if stored.shape != ours.shape or not np.allclose(stored, ours, atol=1e-6):
                raise ValueError(
                    f"{self.path}: 'finger/{name}' does not match the mesh generated from 'finger/config' "
                    f"(stored shape {stored.shape}, generated {ours.shape}); the file was written by an "
                    "incompatible poe version")
        ag = self._require(L.AUDIO_GROUP)
        for name in L.AUDIO_ATTRS:
            if name not in ag.attrs:
                raise ValueError(f"{self.path}: missing attribute 'audio/{name}'")
        self.sr = int(ag.attrs["sr"])
        self.channel_map = np.asarray(ag.attrs["channel_map"])
        n_mics = self.finger.n_mics
        self.background = np.asarray(self._require(f"{L.AUDIO_GROUP}/background"))
        if self.background.ndim != 2 or self.background.shape[0] != n_mics:
            raise ValueError(f"{self.path}: 'audio/background': expected shape ({n_mics}, n), got {self.background.shape}")
        self._load_samples()
        self.split = self._load_split()

    def _load_samples(self) -> None:
        """Check the ``samples/`` group and load its small per-sample fields."""
        n_mics = self.finger.n_mics
        sg = self._require(L.SAMPLES_GROUP)
        if L.N_SAMPLES_ATTR not in sg.attrs:
            raise ValueError(f"{self.path}: missing attribute 'samples/n_samples'")
        n = self._n = int(sg.attrs[L.N_SAMPLES_ATTR])
        self._samples = sg
        off = np.asarray(self._require(f"{L.SAMPLES_GROUP}/{L.CLOUD_OFFSETS}"))
        if off.shape[0] < n + 1:
            raise ValueError(f"{self.path}: 'samples/cloud_offsets': expected at least {n + 1} entries, got {off.shape[0]}")
        self._offsets = off[: n + 1]
        if np.any(np.diff(self._offsets) <= 0) or self._offsets[0] != 0:
            raise ValueError(f"{self.path}: 'samples/cloud_offsets' must start at 0 and increase strictly")
        if self._require(f"{L.SAMPLES_GROUP}/{L.CLOUD_POINTS}").shape[0] < self._offsets[-1]:
            raise ValueError(f"{self.path}: 'samples/cloud_points' is shorter than cloud_offsets says")
        if n == 0:
            raise ValueError(f"{self.path}: the dataset has no completed samples")
        dims = {"n_mics": n_mics, "n_keypoints": self.finger.n_keypoints}
        for name, (shape, _) in L.SAMPLE_FIELDS.items():
            ds = self._require(f"{L.SAMPLES_GROUP}/{name}")
            if ds.shape[0] < n:
                raise ValueError(f"{self.path}: 'samples/{name}': expected {n} rows, got {ds.shape[0]}")
            tail = tuple(dims.get(d, ds.shape[1 + k] if d == "n_clip" else d) for k, d in enumerate(shape))
            if tuple(ds.shape[1:]) != tail:
                raise ValueError(f"{self.path}: 'samples/{name}': expected shape (N, {', '.join(map(str, tail))}), got {ds.shape}")
        audio = sg["audio"]
        if audio.dtype not in (np.int16, np.float32):
            raise ValueError(f"{self.path}: 'samples/audio': expected int16 or float32, got {audio.dtype}")
        self.n_clip = int(audio.shape[2])
        self.servo_positions = np.asarray(sg["servo_positions"][:n])
        self.keypoints = np.asarray(sg["keypoints"][:n])
        self.keypoint_visible = np.asarray(sg["keypoint_visible"][:n]).astype(bool)
        if not np.all(np.isfinite(self.keypoints[self.keypoint_visible])):
            raise ValueError(f"{self.path}: 'samples/keypoints' has NaN for a visible key point")
        self.contact = np.asarray(sg["contact"][:n]).astype(bool)
        self.contact_point = np.asarray(sg["contact_point"][:n])
        self.contact_depth = np.asarray(sg["contact_depth"][:n])
        self.timestamp = np.asarray(sg["timestamp"][:n])
        self.trajectory = np.asarray(sg["trajectory"][:n])
        self._load_optional(sg, n)

    def _load_optional(self, sg, n: int) -> None:
        """The optional per-sample fields (contact force, meshes) and the finiteness checks."""
        self.has_contact_force = L.CONTACT_FORCE in sg
        self.contact_force = None
        if self.has_contact_force:
            force = sg[L.CONTACT_FORCE]
            if force.ndim != 1 or force.shape[0] < n:
                raise ValueError(f"{self.path}: 'samples/{L.CONTACT_FORCE}': expected shape (N,) with N = {n}, "
                                 f"got {force.shape}")
            self.contact_force = np.asarray(force[:n], dtype=np.float32)
        ten = sg.get(L.TENDON_TENSION)
        self.tendon_tension = None if ten is None else np.asarray(ten[:n], dtype=np.float32)
        if ten is not None and (ten.ndim != 2 or ten.shape[0] < n):
            raise ValueError(f"{self.path}: 'samples/{L.TENDON_TENSION}': expected shape (N, t) with N = {n}, got {ten.shape}")
        for name in ("servo_positions", "contact_depth", "timestamp", "contact_force", "tendon_tension"):
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(value)):
                bad = np.flatnonzero(~np.all(np.isfinite(value.reshape(n, -1)), axis=1))
                raise ValueError(f"{self.path}: 'samples/{name}' contains NaN or inf in samples {_ids(bad)}")
        self._load_mic_status(sg, n)
        self._load_reference(sg, n)
        self._load_audio_finite(sg, n)
        self.has_mesh = L.MESH_VERTICES in sg
        if self.has_mesh and sg[L.MESH_VERTICES].shape[1:] != (self.finger.n_vertices, 3):
            raise ValueError(f"{self.path}: 'samples/mesh_vertices': expected shape (N, {self.finger.n_vertices}, 3), "
                             f"got {sg[L.MESH_VERTICES].shape}")

    def _load_mic_status(self, sg, n: int) -> None:
        """``samples/mic_status`` (optional): shape, stored code names and code range checked."""
        self.has_mic_status = L.MIC_STATUS in sg
        self.mic_status = None
        if not self.has_mic_status:
            return
        ds = sg[L.MIC_STATUS]
        m = self.finger.n_mics
        if ds.ndim != 2 or ds.shape[0] < n or ds.shape[1] != m:
            raise ValueError(f"{self.path}: 'samples/{L.MIC_STATUS}': expected shape (N, {m}) with N = {n}, got {ds.shape}")
        codes = ds.attrs.get("codes")
        if codes is not None and json.loads(codes) != list(L.MIC_STATUS_CODES):
            raise ValueError(f"{self.path}: 'samples/{L.MIC_STATUS}': expected codes {list(L.MIC_STATUS_CODES)}, "
                             f"got {json.loads(codes)}")
        status = np.asarray(ds[:n])
        if status.dtype.kind not in "iu":
            raise ValueError(f"{self.path}: 'samples/{L.MIC_STATUS}': expected uint8 codes, got {status.dtype}")
        bad = np.flatnonzero(np.any((status < 0) | (status >= len(L.MIC_STATUS_CODES)), axis=1))
        if bad.size:
            raise ValueError(f"{self.path}: 'samples/{L.MIC_STATUS}' has codes outside 0..{len(L.MIC_STATUS_CODES) - 1} "
                             f"in samples {_ids(bad)}")
        self.mic_status = status.astype(np.uint8)

    def mic_statuses(self, i: int) -> tuple[str, ...] | None:
        """Status names of the microphones in sample ``i`` (``("ok", "dead", ...)``), None without ``mic_status``."""
        i = self._index(i)
        return None if self.mic_status is None else tuple(L.MIC_STATUS_CODES[c] for c in self.mic_status[i])

    @property
    def audio_format(self) -> AudioFormat:
        """The recording format: ``sr``, ``n_channels`` (microphones), ``clip_s``, ``background_s``."""
        return AudioFormat(sr=self.sr, n_channels=int(self.finger.n_mics), clip_s=self.n_clip / self.sr,
                           background_s=self.background.shape[1] / self.sr)

    def _load_split(self) -> dict[str, np.ndarray]:
        f = self._file
        if L.SPLIT_GROUP in f and int(f[L.SPLIT_GROUP].attrs.get("n_samples", -1)) == self._n:
            return {k: np.asarray(f[L.SPLIT_GROUP][k]) for k in ("train", "test")}
        if L.SPLIT_GROUP in f and int(f[L.SPLIT_GROUP].attrs.get("n_samples", -1)) >= 0:
            logger.warning("%s: stored split is stale; deriving it from the seed", self.path)
        return split_indices(self._n, 0.2, int(f.attrs.get("split_seed", 0)))

    @property
    def swmr(self) -> bool:
        """Whether the file was opened while a writer had it open (SWMR read): :meth:`refresh` follows it."""
        return bool(self._file.swmr_mode)

    def refresh(self) -> int:
        """Re-read the sample count and the per-sample fields; returns the number of completed samples.

        For a file that a writer is still appending to (opened in SWMR mode), this picks up the
        samples completed since the file was opened or last refreshed. A file that nobody writes
        is unchanged.
        """
        # HDF5 caches group attributes (the committed count) per open file: reopen to see new ones
        self._file.close()
        self._file = open_for_reading(self.path)
        self._load()
        return self._n

    # -- access --------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._n

    def _index(self, i: int) -> int:
        i = int(i)
        if not -self._n <= i < self._n:
            raise IndexError(f"sample index {i} out of range for {self._n} samples")
        return i % self._n

    def audio(self, i: int) -> np.ndarray:
        """(n_mics, n_clip) raw audio clip of sample ``i``."""
        return np.asarray(self._samples["audio"][self._index(i)])

    def audio_batch(self, indices) -> np.ndarray:
        """(k, n_mics, n_clip) raw audio of the given samples (in the given order)."""
        return self._batch("audio", indices)

    def cloud(self, i: int) -> np.ndarray:
        """(p_i, 3) float32 observed point cloud of sample ``i`` (mm)."""
        i = self._index(i)
        pts = np.asarray(self._samples[L.CLOUD_POINTS][self._offsets[i]: self._offsets[i + 1]])
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"{self.path}: 'samples/cloud_points' of sample {i} contains NaN or inf")
        return pts

    def clouds(self, indices=None) -> list[np.ndarray]:
        """Observed clouds of ``indices`` (all by default), read in one pass."""
        idx = np.arange(self._n) if indices is None else np.asarray(indices, dtype=np.int64)
        allpts = np.asarray(self._samples[L.CLOUD_POINTS][: self._offsets[-1]])
        return [allpts[self._offsets[i]: self._offsets[i + 1]] for i in idx]

    def mesh_vertices(self, i: int) -> np.ndarray:
        """(n, 3) float32 ground-truth deformed mesh of sample ``i`` (simulated datasets only)."""
        if not self.has_mesh:
            raise ValueError(f"{self.path}: has no 'samples/mesh_vertices' (only simulated datasets do)")
        return np.asarray(self._samples[L.MESH_VERTICES][self._index(i)])

    def sample(self, i: int) -> Sample:
        """Sample ``i`` as a :class:`Sample`."""
        i = self._index(i)
        return Sample(audio=self.audio(i), servo_positions=self.servo_positions[i], keypoints=self.keypoints[i],
                      keypoint_visible=self.keypoint_visible[i], cloud=self.cloud(i), timestamp=float(self.timestamp[i]),
                      trajectory=int(self.trajectory[i]), contact=bool(self.contact[i]),
                      contact_point=self.contact_point[i], contact_depth=float(self.contact_depth[i]),
                      mesh_vertices=self.mesh_vertices(i) if self.has_mesh else None,
                      contact_force=None if self.contact_force is None else float(self.contact_force[i]),
                      mic_status=None if self.mic_status is None else self.mic_status[i].copy(),
                      reference=self.reference(i) if self.has_reference else None,
                      tendon_tension=None if self.tendon_tension is None else self.tendon_tension[i].copy())

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "PoeDataset":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"PoeDataset({str(self.path)!r}, n={self._n}, source={self.source!r}, sr={self.sr}, "
                f"mics={self.finger.n_mics}, mesh={self.has_mesh}, contact_force={self.has_contact_force}, "
                f"mic_status={self.has_mic_status}, reference={self.has_reference})")


def open_dataset(path, *, check_audio: bool = False) -> PoeDataset:
    """Open and validate a format-v1 dataset (:class:`PoeDataset`).

    A file with ``samples/audio_finite`` that flags NaN/inf audio is reported in one logged line
    naming the file and the sample; ``check_audio=True`` makes it (and, for float files without
    the flag, a check of the audio) a ``ValueError`` with that line.
    """
    ds = PoeDataset(path)
    if check_audio:
        try:
            ds.check_audio()
        except ValueError:
            ds.close()
            raise
    return ds
