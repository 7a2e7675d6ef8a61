"""One multi-array recording of a gripper -> one mesh per finger (:class:`GripperProprioceptor`).

::

    recording (N * 6, samples) --channel map--> finger i's clip (6, samples) --[slot gate]--> Proprioceptor i --> mesh i
    references (N * r, samples) --channel map--> finger i's drive (r, samples) --^

Every finger has its own fitted acoustic model (trained on that finger's separated features:
transfer features against its own loopback, its band for ``bands``, its slot for ``slots``) and its
own background. With mounting poses the meshes come back in the palm frame too (:meth:`meshes_palm`).

By default (``batch=True``) the N fingers' stateless ARAP problems are one solve of N frames through
one shared solver (:mod:`poe.models.gripper_batch`); every finger's mesh equals its own predictor's
(:meth:`Proprioceptor.mesh`, bit for bit). ``stream=True`` warm-starts each finger through its own
:class:`ShapeStream` (the single finger's rotation warm start; with ``batch=True`` the N streams' frames
are solved in lockstep, :mod:`poe.models.stream_group`, the same bits), or, with
``warm_start="mesh"``, as one batch from each finger's previous mesh. A continuous recording goes in block by block through
:meth:`GripperProprioceptor.push` (streaming features: every FFT frame computed once, a window every
``hop_s``), the live loop's path; :meth:`~GripperProprioceptor.meshes` takes one whole window.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..audio.excitation import ExcitationConfig, gate_slot
from .gripper_batch import BatchedMeshes, FastKeypoints, shared_solver
from .proprioceptor import Proprioceptor, ShapeStream
from .stream_group import shapes_from_keypoints

__all__ = ["GripperProprioceptor", "STREAM_ITERS", "default_reference_rows"]

STREAM_ITERS = 2
"""ARAP iterations of a gripper stream's warm-started frame (``GripperProprioceptor(stream_iters=None)``)."""


def default_reference_rows(finger: int, n_fingers: int, other_drives: int = 0) -> list[int]:
    """Reference rows finger ``finger`` takes from one loopback row per finger: its own, then (with
    ``other_drives = n_fingers - 1``) every other finger's in order."""
    if other_drives == 0:
        return [finger]
    if other_drives != n_fingers - 1:
        raise ValueError(f"other_drives: expected 0 or n_fingers - 1 = {n_fingers - 1} (every other finger's "
                         f"speaker) for the default reference rows, got {other_drives}; pass reference_channels")
    return [finger] + [j for j in range(n_fingers) if j != finger]


class GripperProprioceptor:
    """N :class:`Proprioceptor` sharing one recording.

    Parameters
    ----------
    fingers : sequence of Proprioceptor
        Finger i's estimator (its own background; for ``slots`` a background gated to its slot).
    channels : sequence of sequence of int, optional
        Rows of the recording that are finger i's microphones (default: 6 consecutive rows per finger).
    reference_channels : sequence of sequence of int, optional
        Rows of the reference array that finger i's features take (default: one loopback row per
        finger, row i; for a finger whose features have ``other_drives = N - 1`` (the multiple-input
        transfer) its own row first, then every other finger's in order).
    excitation : ExcitationConfig, optional
        The scheme the speakers play; ``slots`` gates each finger's clip to its slot.
    poses : sequence of MountingPose, optional
        Finger frame -> palm frame, for :meth:`meshes_palm`.
    stream : bool
        Warm-start every finger's frames from its previous one (live use), as ``warm_start`` says.
    batch : bool
        Solve the N fingers' stateless ARAP problems as one batch and, streaming, their
        warm-started frames in lockstep (:func:`poe.arap.solve_streams`) (default; needs POE-M
        fingers on one rest envelope, else finger by finger). ``False``: finger by finger. The same
        meshes either way.
    warm_start : {"rotations", "mesh"}
        Streaming: ``"rotations"`` (default) one :class:`ShapeStream` per finger, the single finger's
        warm start (previous vertices and extrapolated rotations); ``"mesh"`` one ARAP batch of the
        N fingers, each started from its previous mesh (``initial=previous``; :mod:`poe.arap`
        carries rotations for single frames only). Measured in docs/gripper.md ("Timings").
    stream_iters : int, optional
        Streaming: ARAP iterations of every frame after the first; default (None)
        :data:`STREAM_ITERS` = 2; ``0``: each finger's ``poem.stream_max_iters`` (the single
        finger's 3).
    extrapolation : {"damped", "linear", "none"}
        Streaming with ``warm_start="rotations"``: each ShapeStream's extrapolation of the rotations
        in time (:mod:`poe.arap.warm_start`). The defaults, 2 iterations ``"damped"``, cost two
        thirds of the single finger's 3 ``"linear"`` ones; against the ground truth they were
        measured better on jumping key points and within 0.03 mm on smooth motion (docs/gripper.md,
        "Timings"; ``benchmarks/gripper_stream_accuracy.py``).
    hop_s : float
        :meth:`push`: time between windows (default 1/30 s; rounded to whole FFT hops, as
        :class:`~poe.audio.StreamingFeatureExtractor` does).
    """

    def __init__(self, fingers: Sequence[Proprioceptor], channels=None, reference_channels=None, *,
                 excitation: ExcitationConfig | None = None, poses=None, stream: bool = False,
                 batch: bool = True, warm_start: str = "rotations", stream_iters: int | None = None,
                 extrapolation: str = "damped", hop_s: float = 1.0 / 30.0):
        fingers = list(fingers)
        if not fingers or not all(isinstance(p, Proprioceptor) for p in fingers):
            raise TypeError("fingers: expected a non-empty sequence of poe.models.Proprioceptor")
        n = len(fingers)
        m = [p.extractor.config.n_channels for p in fingers]
        if channels is None:
            starts = np.concatenate([[0], np.cumsum(m)])
            channels = [list(range(starts[i], starts[i + 1])) for i in range(n)]
        if reference_channels is None:
            reference_channels = [default_reference_rows(i, n, p.extractor.config.other_drives)
                                  for i, p in enumerate(fingers)]
        self.channels = [np.asarray(c, dtype=np.int64) for c in channels]
        self.reference_channels = [np.asarray(c, dtype=np.int64) for c in reference_channels]
        if len(self.channels) != n or len(self.reference_channels) != n:
            raise ValueError(f"channels, reference_channels: expected {n} channel lists (one per finger), got "
                             f"{len(self.channels)} and {len(self.reference_channels)}")
        for i, c in enumerate(self.channels):
            if len(c) != m[i]:
                raise ValueError(f"channels[{i}]: expected {m[i]} channels (finger {i}'s microphones), got {len(c)}")
        self.fingers = fingers
        self.excitation = excitation or ExcitationConfig()
        self.poses = None if poses is None else list(poses)
        if warm_start not in ("rotations", "mesh"):
            raise ValueError(f"warm_start: expected 'rotations' or 'mesh', got {warm_start!r}")
        if stream_iters is not None and not stream:
            raise ValueError("stream_iters: only with stream=True")
        if stream_iters is not None and (isinstance(stream_iters, bool) or not isinstance(stream_iters, int)
                                         or stream_iters < 0):
            raise ValueError(f"stream_iters: expected an integer >= 0 (0: each model's poem.stream_max_iters) or "
                             f"None, got {stream_iters!r}")
        stream_iters = STREAM_ITERS if stream_iters is None else (stream_iters or None)
        self.batch, self.warm_start = bool(batch), warm_start
        solver = shared_solver(fingers) if self.batch or (stream and warm_start == "mesh") else None
        mesh_stream = stream and warm_start == "mesh"
        if mesh_stream and solver is None:
            raise ValueError("warm_start: 'mesh' needs POE-M fingers on one rest envelope (one shared ARAP solver)")
        self.batched = None if solver is None else BatchedMeshes(fingers, solver, stream=mesh_stream,
                                                                 stream_iters=stream_iters)
        self.streams = ([ShapeStream(p, stream_max_iters=stream_iters, extrapolation=extrapolation, solver=solver)
                         for p in fingers] if stream and not mesh_stream else None)
        self._keypoints: FastKeypoints | None = None
        if not float(hop_s) > 0:
            raise ValueError(f"hop_s: expected a positive float (seconds between windows), got {hop_s!r}")
        self.hop_s = float(hop_s)
        self._feature_streams: list | None = None   # push(): one StreamingFeatureExtractor per finger

    @property
    def n_fingers(self) -> int:
        return len(self.fingers)

    def split(self, recording: np.ndarray, references: np.ndarray | None = None, *, period: int | None = None):
        """Finger i's ``(clip (m_i, samples), reference (r_i, samples) or None)`` for every finger."""
        y = np.asarray(recording)
        if y.ndim != 2:
            raise ValueError(f"recording: expected shape (channels, samples), got {y.shape}")
        out = []
        for i in range(self.n_fingers):
            clip = y[self.channels[i]]
            ref = None if references is None else np.asarray(references)[self.reference_channels[i]]
            if self.excitation.scheme == "slots":
                per = y.shape[1] if period is None else int(period)
                clip = gate_slot(clip, per, i, self.n_fingers, self.excitation.slot_guard)
                ref = None if ref is None else gate_slot(ref, per, i, self.n_fingers, self.excitation.slot_guard)
            out.append((clip, ref))
        return out

    def meshes(self, recording: np.ndarray, references: np.ndarray | None = None) -> list[np.ndarray]:
        """One mesh (n, 3) mm per finger (its own frame) from one recording (channels, samples)."""
        return self.meshes_from_features(self.features(recording, references))

    def features(self, recording: np.ndarray, references: np.ndarray | None = None) -> list[np.ndarray]:
        """Finger i's feature vector (dim_i,) from one recording (its separated part), for every finger."""
        parts = self.split(recording, references)
        return [p.usable_features(c, r if p.needs_reference else None) for p, (c, r) in zip(self.fingers, parts)]

    def keypoints(self, features: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Finger i's key points (7, 3) mm from its features (POE-M; :class:`FastKeypoints`: the
        bits of each finger's ``model.predict_keypoints``, its checks done once)."""
        if self._keypoints is None:
            self._keypoints = FastKeypoints(self.fingers)
        return self._keypoints(features)

    def meshes_from_features(self, features: Sequence[np.ndarray]) -> list[np.ndarray]:
        """One mesh (n, 3) mm per finger from its feature vector (the live loop's path)."""
        if len(features) != self.n_fingers:
            raise ValueError(f"features: expected {self.n_fingers} feature vectors (one per finger), got {len(features)}")
        kps = self.keypoints(features)
        if self.streams is not None:
            return shapes_from_keypoints(self.streams, kps)
        if self.batched is not None:
            return self.batched.meshes(kps)
        return [p.model.mesher.mesh(k, start=p.model.start_mode()) for p, k in zip(self.fingers, kps)]

    def meshes_palm(self, recording: np.ndarray, references: np.ndarray | None = None) -> list[np.ndarray]:
        """:meth:`meshes` in the palm frame (needs ``poses``)."""
        if self.poses is None:
            raise ValueError("poses: the mounting poses are needed for palm-frame meshes")
        return [pose.to_palm(V) for pose, V in zip(self.poses, self.meshes(recording, references))]

    def push(self, block: np.ndarray, references: np.ndarray | None = None, *,
             newest: int | None = None) -> list[list[np.ndarray]]:
        """Add the next samples of a continuous recording; one mesh (n, 3) mm per finger for every
        window it completes (oldest first; empty between hops).

        Each finger's features come from its own :class:`~poe.audio.StreamingFeatureExtractor` (every
        FFT frame computed once, windows every :attr:`hop_s`), the vector :meth:`features` gives for
        the same window (without the per-window check for a clip with no usable microphone); the
        meshes as :meth:`meshes_from_features`. Not for ``slots`` (each window must end on a loop
        boundary: :meth:`meshes` on such windows). :attr:`latest_end` is where the last window ends.

        Parameters
        ----------
        block : (channels, n) int16 or float
            The next ``n >= 0`` samples of every microphone row of the recording.
        references : (r, n) int16 or float, optional
            The loopback rows of the same samples (required for the reference kinds).
        newest : int, optional
            Meshes for the newest ``newest`` windows only (a live loop that fell behind); the older
            windows' features still enter the streams. Default: every window.
        """
        if self.excitation.scheme == "slots":
            raise ValueError("push: the slots scheme gates each window to its loop; call meshes() on windows that "
                             "end on a loop boundary")
        if newest is not None and (isinstance(newest, bool) or not isinstance(newest, int) or newest < 1):
            raise ValueError(f"newest: expected an integer >= 1 or None, got {newest!r}")
        y = np.asarray(block)
        if y.ndim != 2:
            raise ValueError(f"block: expected shape (channels, samples), got {y.shape}")
        feats = []
        for i, (p, fs, (clip, ref)) in enumerate(zip(self.fingers, self.feature_streams, self.split(y, references))):
            if p.needs_reference and ref is None:
                raise ValueError(f"references: finger {i}'s features (kind={p.extractor.config.kind!r}) need the "
                                 "loopback rows of every block")
            feats.append(fs.push(clip, reference=ref if p.needs_reference else None))
        counts = [len(f) for f in feats]
        if len(set(counts)) != 1:
            raise ValueError(f"push: the fingers' feature streams emitted {counts} windows; expected the same count "
                             "(one sample rate, FFT hop and clip length for every finger's features)")
        first = 0 if newest is None else max(0, counts[0] - newest)
        return [self.meshes_from_features([f[k] for f in feats]) for k in range(first, counts[0])]

    @property
    def feature_streams(self) -> list:
        """:meth:`push`'s :class:`~poe.audio.StreamingFeatureExtractor` of every finger (made on first use)."""
        if self._feature_streams is None:
            from ..audio.stream import StreamingFeatureExtractor

            self._feature_streams = [StreamingFeatureExtractor(p.extractor, self.hop_s) for p in self.fingers]
        return self._feature_streams

    @property
    def latest_end(self) -> int | None:
        """:meth:`push`: stream position (samples since the start or :meth:`reset`, exclusive) where
        the latest window ends (None before the first)."""
        return None if self._feature_streams is None else self._feature_streams[0].latest_end

    def reset(self) -> None:
        """Forget every finger's previous frame and, for :meth:`push`, its audio (streaming)."""
        self._feature_streams = None
        for s in self.streams or []:
            s.reset()
        if self.batched is not None:
            self.batched.reset()

    def warm_up(self) -> None:
        """Do the one-off work of the first frame now (every finger's anchor meshes). Changes no result."""
        if self.batched is not None:
            self.batched.warm_up()
        for s in self.streams or []:
            s.warm_up()
