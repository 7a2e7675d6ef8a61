"""Raw audio (plus the start-up background) -> the finger's shape: the live predictor of poe.

::

    clip (6, 4000) --FeatureExtractor--> features (d,) --model--> cloud (P, 3)
      background --^                                   `--POE-M: key points (7, 3) --KeypointMesher--> mesh (n, 3)
      reference (r, 4000) --^  (the speaker drive, for the feature kinds that need it)

Models whose feature kind needs the speaker drive (``features.kind`` transfer, transfer+coherence,
relative: :attr:`Proprioceptor.needs_reference`) take the loopback channels next to every clip
(``p.mesh(clip, reference=ref)``); the others refuse a reference with a one-line error.

:class:`Proprioceptor` owns the feature extractor (this session's background) and a fitted acoustic
model. Its calls are pure functions of the clip: the same clip gives the same answer whatever was
asked before, with the settings evaluation uses (``poem.eval_start``, ``poem.max_iters``).
Streaming is opt-in: :meth:`Proprioceptor.stream` returns a :class:`ShapeStream`, the one object
that holds state (its own copy of the solver with the previous frame's solution, to warm-start the
next with ``poem.stream_max_iters`` iterations), with :meth:`ShapeStream.reset`. ``poe-live`` runs a :class:`ShapeStream`.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..arap.warm_start import check_extrapolation
from .base import MeshModel, ShapeModel

logger = logging.getLogger(__name__)

__all__ = ["Proprioceptor", "ShapeStream"]


class Proprioceptor:
    """An acoustic shape estimator ready for live use.

    Parameters
    ----------
    model : ShapeModel
        A fitted acoustic model (POE-KNN, POE-DeepSoRo or POE-M).
    background : (n_mics, n_bg) int16 or float, optional
        The background recording of this session (1.0 s at start-up); ``None`` uses the
        background spectrum of the training dataset stored in the checkpoint.
    sr : int, optional
        Sample rate in Hz of ``background`` and the clips (must match the model's features);
        required with ``background``.
    contact : ContactEstimator or path, optional
        A fitted acoustic contact estimator (or its run directory): :meth:`contact` then says
        whether, where and how hard the finger is touched, from the same clip.
    background_reference : (r, n_bg) int16 or float, optional
        The speaker drive recorded with ``background`` (the loopback channels); required with
        ``background`` when the model's feature kind needs the reference, refused otherwise.

    Examples
    --------
    >>> from poe.data import PoeDataset
    >>> ds = PoeDataset("data/sim/default-<hash>.h5")
    >>> p = Proprioceptor.from_run("runs/table1/models/poe_m", background=ds.background, sr=ds.sr)
    >>> clip = ds.audio(0)         # (6, 4000) int16, one 0.25 s clip
    >>> cloud = p(clip)            # (P, 3) mm
    >>> mesh = p.mesh(clip)        # (n, 3) mm, POE-M only; faces: p.faces
    >>> stream = p.stream()        # warm-started frames for live use; stream.reset() forgets them
    >>> # a model with features.kind=transfer: the loopback channels next to every clip
    >>> p = Proprioceptor.from_run(run, background=ds.background, sr=ds.sr,
    ...                            background_reference=ds.background_reference)
    >>> mesh = p.mesh(ds.audio(0), reference=ds.reference(0))
    """

    def __init__(self, model: ShapeModel, background=None, sr: int | None = None, *, contact=None,
                 background_reference=None):
        if not isinstance(model, ShapeModel):
            raise TypeError(f"model: expected a fitted poe ShapeModel, got {type(model).__name__}")
        if not model.fitted:
            raise ValueError(f"model: {type(model).__name__} is not fitted")
        if getattr(model.input, "kind", "") != "audio":
            raise ValueError(f"model: {type(model).__name__} does not take audio input (it uses "
                             f"{getattr(model.input, 'kind', '?')}); use an acoustic model")
        if background is not None and sr is None:
            raise ValueError("sr: the sample rate of the background and clips is required with background")
        self.model = model
        self.extractor = model.input.extractor(background, sr, background_reference)
        self._background = background
        self._health = None
        self.contact_estimator, self._contact_extractor = self._setup_contact(contact, background, sr)

    @classmethod
    def from_run(cls, run_dir, background=None, sr: int | None = None, *, contact_run=None,
                 background_reference=None) -> "Proprioceptor":
        """Load the model of ``run_dir`` (and the contact estimator of ``contact_run``), see :func:`poe.models.load`."""
        from .registry import load

        return cls(load(run_dir), background, sr, contact=contact_run, background_reference=background_reference)

    @property
    def needs_reference(self) -> bool:
        """Whether every clip needs ``reference=`` (the speaker drive, (r, samples)): the model's feature kind."""
        return self.extractor.needs_reference

    def _setup_contact(self, contact, background, sr):
        if contact is None:
            return None, None
        from ..contact import ContactEstimator

        est = contact if isinstance(contact, ContactEstimator) else ContactEstimator.load(contact)
        if not est.fitted:
            raise ValueError("contact: the contact estimator is not fitted")
        same = est.input.config == self.model.input.config
        if not same and est.input.config.needs_reference:
            raise ValueError(f"contact: the contact estimator's features (kind={est.input.config.kind!r}) differ "
                             "from the shape model's; only the shape model's features may use the reference")
        return est, (self.extractor if same else est.input.extractor(background, sr))

    @property
    def contact_needs_servo(self) -> bool:
        """Whether the contact estimator also takes the servo encoder positions (``servo`` option)."""
        return self.contact_estimator is not None and bool(self.contact_estimator.config.servo_inputs)

    def contact(self, clip, servo_positions=None, *, reference=None):
        """Contact estimate of one raw clip: a :class:`~poe.contact.ContactPrediction` of one
        frame (probability, contact, location (1, 3) mm on the rest surface, height, azimuth, depth,
        force or None). Needs ``contact=`` at construction.

        ``servo_positions`` (2,) float, XC330 ticks: the two servos' encoder positions at the clip,
        required when the estimator takes them (:attr:`contact_needs_servo`), else not allowed.
        ``reference`` (r, samples): the speaker drive, when the features need it."""
        if self.contact_estimator is None:
            raise ValueError("contact: no contact estimator; pass contact=<ContactEstimator or run dir>")
        return self._predict_contact(self._contact_extractor.transform(clip, reference=reference), servo_positions)

    def _predict_contact(self, features, servo_positions):
        x = np.asarray(features).reshape(1, -1)
        if self.contact_needs_servo:
            if servo_positions is None:
                raise ValueError("servo_positions: this contact estimator also takes the servo encoder positions, "
                                 "expected shape (2,)")
            sp = np.asarray(servo_positions, dtype=np.float64)
            if sp.shape != (2,) or not np.all(np.isfinite(sp)):
                raise ValueError(f"servo_positions: expected 2 finite encoder positions (ticks), shape (2,), got "
                                 f"{sp.tolist() if sp.size <= 4 else sp.shape}")
            x = np.concatenate([x, sp.astype(x.dtype)[None]], axis=1)
        elif servo_positions is not None:
            raise ValueError("servo_positions: this contact estimator takes audio features only")
        return self.contact_estimator.predict(x)

    @property
    def contact_shares_features(self) -> bool:
        """True when the contact estimator reads the shape model's own feature vector (or there is none)."""
        return self._contact_extractor is None or self._contact_extractor is self.extractor

    def contact_from_features(self, features, servo_positions=None):
        """:meth:`contact` from this predictor's feature vector (dim,) (the live loop's path)."""
        if self.contact_estimator is None:
            return None
        if self.contact_shares_features:
            return self._predict_contact(features, servo_positions)
        raise ValueError("contact: the contact estimator uses other features than the shape model; call contact(clip)")

    @property
    def predicts_meshes(self) -> bool:
        """True for a :class:`MeshModel` (POE-M): :meth:`mesh` and :attr:`faces` are available."""
        return isinstance(self.model, MeshModel)

    @property
    def faces(self) -> np.ndarray | None:
        """(m, 3) int64 triangles of :meth:`mesh` (POE-M), None for point-cloud models."""
        return np.asarray(self.model.faces) if self.predicts_meshes else None

    def features(self, clip, reference=None) -> np.ndarray:
        """(dim,) float64 feature vector of a raw clip (n_mics, samples), with its speaker drive
        ``reference`` (r, samples) exactly when :attr:`needs_reference`."""
        return self.extractor.transform(clip, reference=reference)

    def usable_features(self, clip, reference=None) -> np.ndarray:
        """:meth:`features`, refusing a clip with no usable microphone (every channel silent or NaN):
        :class:`poe.audio.NoUsableMicrophonesError` (a ValueError), one line."""
        from ..audio.health import require_usable

        require_usable(clip)
        return self.features(clip, reference)

    def shape(self, features) -> np.ndarray:
        """The shape for one feature vector (dim,): mesh vertices (n, 3) for POE-M, else a cloud (P, 3)."""
        x = np.asarray(features)[None]
        if self.predicts_meshes:
            return self.model.predict_meshes(x)[0]
        return self.model.predict(x)[0]

    def __call__(self, clip, reference=None) -> np.ndarray:
        """Predicted point cloud (P, 3) float mm of one raw clip (n_mics, samples) (and its speaker
        drive ``reference`` (r, samples) when :attr:`needs_reference`).

        POE-M: the fixed surface samples of :meth:`mesh`.
        """
        return self.model.predict(self.usable_features(clip, reference)[None])[0]

    def keypoints(self, clip, reference=None) -> np.ndarray:
        """Predicted key points (7, 3) mm (POE-M only)."""
        self._require_mesh()
        return self.model.predict_keypoints(self.usable_features(clip, reference)[None])[0]

    def mesh(self, clip, reference=None) -> np.ndarray:
        """Deformed mesh vertices (n, 3) float64 mm of one raw clip (POE-M only); stateless."""
        self._require_mesh()
        return self.model.predict_meshes(self.usable_features(clip, reference)[None])[0]

    @property
    def health_monitor(self):
        """The :class:`poe.audio.MicHealthMonitor` of this session's background (built on first use)."""
        if self._health is None:
            from ..audio import MicHealthMonitor

            fx = self.extractor
            if self._background is not None:
                self._health = MicHealthMonitor(self._background, fx.config.sr, front_end=fx.front_end)
            elif len(fx.config.mic_indices) == fx.config.n_channels:
                self._health = MicHealthMonitor.from_background_power(fx.background_power, fx.config.sr,
                                                                      front_end=fx.front_end)
            else:
                raise ValueError("mic_health: this model uses a subset of the microphones and stores only their "
                                 "background; pass this session's background recording to Proprioceptor")
        return self._health

    def mic_health(self, clip):
        """Per-microphone status of a raw clip (n_mics, samples): a :class:`poe.audio.MicHealth`
        (``ok``, ``dead``, ``clipped`` or ``noisy`` for each microphone, against the background).

        A POE-M trained with microphone dropout (``poem.mic_dropout > 0``) leaves dead microphones
        out by itself (:meth:`POEM.dead_mics`); other models use every microphone as it is.
        """
        return self.health_monitor.check(clip)

    def stream(self, stream_max_iters: int | None = None, extrapolation: str = "linear") -> "ShapeStream":
        """A new :class:`ShapeStream` (warm-started frames) on this predictor; ``stream_max_iters``
        replaces the model's ``poem.stream_max_iters`` for its warm-started frames (None: keep it);
        ``extrapolation``: of the rotations in time (:mod:`poe.arap.warm_start`)."""
        return ShapeStream(self, stream_max_iters=stream_max_iters, extrapolation=extrapolation)

    def _require_mesh(self) -> None:
        if not self.predicts_meshes:
            raise ValueError(f"{type(self.model).__name__} predicts point clouds only; meshes need POE-M")

    def __repr__(self) -> str:
        return f"Proprioceptor({type(self.model).__name__}, {self.extractor.dim} features)"


class ShapeStream:
    """Consecutive frames of one stream: each POE-M frame is warm-started from the previous one.

    Frames of point-cloud models are independent (nothing is kept). For POE-M the first frame (and
    the first after :meth:`reset`) is solved like a single :meth:`Proprioceptor.mesh` call; later
    frames continue from the previous frame's solution (its vertices and rotations, the rotations
    extrapolated in time: :meth:`poe.arap.SmoothedARAP.solve` with ``warm_start=True``) for
    ``poem.stream_max_iters`` iterations (``poem.warm_start=False``: every frame like the first). The
    stream has its own copy of the model's factorised solver, so its state never leaks into single
    calls or other streams. On a still finger the frames converge to the stateless answer.

    Attributes
    ----------
    previous : (n, 3) float64 or None
        The last mesh (None after :meth:`reset`).
    frames : int
        Frames since the start or the last :meth:`reset`.
    solver : poe.arap.SmoothedARAP or None
        The stream's solver (POE-M), holding the previous solution: a fork of the model's, or of the
        ``solver`` given (one on the same mesh; streams forked from one solver can be solved in
        lockstep, :func:`poe.models.stream_group.shapes_from_keypoints`).
    stream_max_iters : int or None
        ARAP iterations of a warm-started frame; None: the model's ``poem.stream_max_iters``.
    extrapolation : {"linear", "damped", "none"}
        How a warm-started frame extrapolates the rotations in time (:mod:`poe.arap.warm_start`;
        ``"damped"`` measured closer to the converged mesh on a gripper's key points, docs/gripper.md).
    cpu_s : dict
        CPU time (``time.thread_time``, s) spent since the start in ``"keypoints"`` (features -> key
        points, POE-M; the whole model otherwise) and ``"arap"`` (key points -> mesh).
    """

    def __init__(self, proprioceptor: Proprioceptor, *, stream_max_iters: int | None = None,
                 extrapolation: str = "linear", solver=None):
        self.extrapolation = check_extrapolation(extrapolation)
        if stream_max_iters is not None and (isinstance(stream_max_iters, bool) or not isinstance(stream_max_iters, int)):
            raise TypeError(f"stream_max_iters: expected an int or None, got {type(stream_max_iters).__name__}")
        if stream_max_iters is not None and stream_max_iters < 1:
            raise ValueError(f"stream_max_iters: expected >= 1, got {stream_max_iters}")
        self.stream_max_iters = stream_max_iters
        self.cpu_s = {"keypoints": 0.0, "arap": 0.0}
        self.proprioceptor = proprioceptor
        self.previous: np.ndarray | None = None
        self.frames = 0
        self.solver = None
        if proprioceptor.predicts_meshes:
            own = proprioceptor.model.mesher.solver
            if solver is not None and not (isinstance(solver, type(own)) and solver.lam == own.lam
                                           and np.array_equal(solver.rest, own.rest)
                                           and np.array_equal(solver.handle_ids, own.handle_ids)):
                raise ValueError("solver: expected a SmoothedARAP on this model's mesh (its rest vertices, handle ids "
                                 f"and lam), got {solver!r}")
            self.solver = (solver if solver is not None else own).fork()  # shares the factorisation
            self.solver.reset()

    @property
    def faces(self) -> np.ndarray | None:
        return self.proprioceptor.faces

    def reset(self) -> None:
        """Forget the previous frame: the next frame is solved cold, as a single call would be."""
        self.previous = None
        self.frames = 0
        if self.solver is not None:
            self.solver.reset()

    def warm_up(self) -> None:
        """Do the one-off work of the first frame now (POE-M: solve the anchor meshes), so that a live
        loop does not fall behind on its first window. Changes no result."""
        mesher = getattr(self.proprioceptor.model, "mesher", None) if self.proprioceptor.predicts_meshes else None
        if mesher is not None and mesher.anchors is not None:
            mesher.anchor_meshes()

    def prime(self, features) -> None:
        """Solve one frame of ``features`` (dim,) without counting it (``frames`` and ``cpu_s`` stay):
        the next frame is warm-started from it instead of solved cold (POE-M; a cloud model keeps no
        state). A live loop primes on the newest audio so that its first window does not cost a
        cold solve while the next windows pile up."""
        if not self.proprioceptor.predicts_meshes:
            return
        frames, cpu = self.frames, dict(self.cpu_s)
        self.shape(features)
        self.frames, self.cpu_s = frames, cpu

    def shape(self, features) -> np.ndarray:
        """The shape of the next frame from its feature vector (dim,): mesh (POE-M) or cloud."""
        p = self.proprioceptor
        self.frames += 1
        c0 = time.thread_time()
        if not p.predicts_meshes:
            shape = p.shape(features)
            self.cpu_s["keypoints"] += time.thread_time() - c0
            return shape
        kp = p.model.predict_keypoints(np.asarray(features)[None])[0]
        self.cpu_s["keypoints"] += time.thread_time() - c0
        return self.shape_from_keypoints(kp, counted=True)

    def shape_from_keypoints(self, keypoints, *, counted: bool = False) -> np.ndarray:
        """POE-M: the next frame's mesh (n, 3) from key points (7, 3) mm (e.g. filtered over time by
        :mod:`poe.models.temporal`), warm-started as :meth:`shape`."""
        p = self.proprioceptor
        p._require_mesh()
        if not counted:
            self.frames += 1
        c0 = time.thread_time()
        model = p.model
        mesher = model.mesher
        kp = np.asarray(keypoints, dtype=np.float64)
        handles = mesher.handle_positions(kp)
        if not self.warm:
            start = model.start_mode()
            initial = None
            if start == "anchor" and mesher.anchors is not None:
                initial = mesher.anchor_meshes()[mesher.nearest_anchor(kp)]
            self.solver.reset()
            res = self.solver.solve(handles, max_iters=mesher.max_iters, tol=mesher.tol, initial=initial,
                                    warm_start=False)
        else:
            res = self.solver.solve(handles, max_iters=self.warm_iters, tol=mesher.tol, warm_start=True,
                                    extrapolation=self.extrapolation)
        return self.accept(res.vertices, time.thread_time() - c0)

    @property
    def warm(self) -> bool:
        """Whether the next frame is warm-started (POE-M with a previous frame and ``poem.warm_start``)."""
        return (self.solver is not None and self.previous is not None
                and self.proprioceptor.model.config.poem.warm_start)

    @property
    def warm_iters(self) -> int:
        """ARAP iterations of a warm-started frame."""
        return self.proprioceptor.model.config.poem.stream_max_iters if self.stream_max_iters is None \
            else self.stream_max_iters

    def accept(self, vertices: np.ndarray, arap_cpu_s: float) -> np.ndarray:
        """Record a solved frame (its mesh (n, 3) and the CPU seconds its ARAP took); returns the mesh
        (:func:`poe.models.stream_group.shapes_from_keypoints` solves several streams' frames together)."""
        self.previous = vertices
        self.cpu_s["arap"] += arap_cpu_s
        return vertices

    def mesh(self, clip, reference=None) -> np.ndarray:
        """Mesh (n, 3) of the next frame from a raw clip (POE-M only) and its speaker drive when needed."""
        self.proprioceptor._require_mesh()
        return self.shape(self.proprioceptor.usable_features(clip, reference))

    def __call__(self, clip, reference=None) -> np.ndarray:
        """Point cloud of the next frame from a raw clip (POE-M: the surface samples of its mesh)."""
        shape = self.shape(self.proprioceptor.usable_features(clip, reference))
        if self.proprioceptor.predicts_meshes:
            return self.proprioceptor.model.surface_samples.points(shape)
        return shape
