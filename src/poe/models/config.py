"""Typed configs of the four model families and of training, composed into one :class:`RunConfig`.

A YAML file in ``configs/`` fills a :class:`RunConfig`; only the section of the chosen
``model`` is used (the others keep their defaults and are saved for the record).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..audio import FeatureConfig
from ..config import OMIT_IF_DEFAULT
from ..validation import check_fields, check_float, check_int, check_widths, choice, integer, number

__all__ = ["KNNConfig", "DeepSoRoConfig", "KeypointMLPConfig", "POEMConfig", "TrainConfig", "InitConfig", "RunConfig",
           "MODEL_KINDS"]

#: Model families, in the order of the paper's table.
MODEL_KINDS = ("position_knn", "poe_knn", "deepsoro", "poem")


def _positive_int(name: str, value) -> None:
    check_int(name, value, minimum=1)


def _positive_float(name: str, value, *, allow_zero: bool = False) -> None:
    check_float(name, value, minimum=0.0, strict=not allow_zero)


def _widths(name: str, value) -> None:
    check_widths(name, value)


@dataclass
class KNNConfig:
    """Nearest-neighbour retrieval (Position-KNN and POE-KNN).

    Attributes
    ----------
    k : int
        Neighbours looked up. ``k = 1`` predicts the cloud of the nearest training sample;
        ``k > 1`` predicts the cloud of the *medoid* of the k neighbours (the neighbour with the
        smallest summed input distance to the other k - 1), which rejects isolated outliers.
    metric : {"euclidean", "manhattan", "cosine"}
    standardize : bool
        Scale every input dimension to zero mean and unit variance on the training split.
    """

    k: int = 1
    metric: Literal["euclidean", "manhattan", "cosine"] = "euclidean"
    standardize: bool = True

    def __post_init__(self) -> None:
        _positive_int("knn.k", self.k)
        if self.metric not in ("euclidean", "manhattan", "cosine"):
            raise ValueError(f"knn.metric: expected 'euclidean', 'manhattan' or 'cosine', got {self.metric!r}")


@dataclass
class DeepSoRoConfig:
    """POE-DeepSoRo: MLP encoder -> codeword; folding decoder of a fixed prototype cloud.

    Attributes
    ----------
    encoder_hidden : tuple of int
        Hidden widths of the encoder MLP (feature vector -> ... -> codeword).
    codeword : int
        Codeword size (512, as DeepSoRo).
    point_hidden : tuple of int
        Widths of the per-point prototype MLP ``3 -> 256 -> 512``.
    fold_hidden : tuple of int
        Hidden widths of the fold MLP ``(point + codeword) -> 512 -> 512 -> 3``.
    prototype_points : int
        Prototype points sampled on the rest finger's outer surface (1,000 by default to fit the
        reproduction budget; 3,000 is the paper-like setting).
    residual : bool
        Output ``prototype + fold(...)`` instead of ``fold(...)`` (the original predicts the points
        directly; the residual form converges in far fewer steps).
    target_points : int
        Observed-cloud points drawn per sample and epoch for the training Chamfer loss.
    step_points : int
        Prototype points folded per training step: a fresh seeded random subset of the prototype
        every step (the decoder is per point, so every prototype point is trained over the steps
        and evaluation folds all ``prototype_points``). 0: the whole prototype every step. Most of a
        step's time is the fold MLP per point (docs/models.md), so 250 of 1,000 points make an
        epoch about 2.5-3x faster.
    scale_mm : float
        Coordinates are divided by this inside the network (mm -> network units).
    """

    encoder_hidden: tuple[int, ...] = (512, 512)
    codeword: int = 512
    point_hidden: tuple[int, ...] = (256, 512)
    fold_hidden: tuple[int, ...] = (512, 512)
    prototype_points: int = 1000
    residual: bool = True
    target_points: int = 512
    step_points: int = 0
    scale_mm: float = 50.0

    def __post_init__(self) -> None:
        for name in ("encoder_hidden", "point_hidden", "fold_hidden"):
            _widths(f"deepsoro.{name}", getattr(self, name))
        if not self.point_hidden:
            raise ValueError("deepsoro.point_hidden: expected at least one width, got ()")
        for name in ("codeword", "prototype_points", "target_points"):
            _positive_int(f"deepsoro.{name}", getattr(self, name))
        check_int("deepsoro.step_points", self.step_points, minimum=0)
        _positive_float("deepsoro.scale_mm", self.scale_mm)


@dataclass
class KeypointMLPConfig:
    """The key-point regressor of POE-M: feature vector -> hidden -> 21 displacements.

    Attributes
    ----------
    hidden : tuple of int
        Hidden widths; ``(256,)`` is the paper's two-layer MLP (two weight layers).
    dropout : float
        Dropout after every hidden layer (0 disables).
    """

    hidden: tuple[int, ...] = (256,)
    dropout: float = 0.0

    def __post_init__(self) -> None:
        _widths("poem.mlp.hidden", self.hidden)
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"poem.mlp.dropout: expected a float in [0, 1), got {self.dropout!r}")


@dataclass
class POEMConfig:
    """POE-M: key-point MLP + smoothed ARAP of the rest mesh.

    Attributes
    ----------
    mlp : KeypointMLPConfig
    lam : float
        Smoothed-ARAP rotation smoothing weight (5e-4, the paper's value).
    max_iters : int
        Local-global iterations per sample (dataset predictions start near the answer, see
        ``eval_start``).
    tol : float
        Relative energy change that stops the solver.
    stream_max_iters : int
        Iterations per frame in streaming use (:class:`~poe.models.proprioceptor.Proprioceptor`),
        warm-started from the previous frame: a few iterations per frame keep up with a moving
        finger (see ``benchmarks/poem_inference.py``).
    warm_start : bool
        Streaming use (:class:`~poe.models.proprioceptor.Proprioceptor`, ``predict_meshes``): start
        each frame from the previous frame's solution.
    eval_start : {"anchor", "rest", "previous"}
        Where dataset predictions (``predict_clouds``) start the solver. ``"anchor"`` (default):
        from the converged mesh of the nearest of ``eval_anchors`` anchor poses (chosen by
        farthest-point sampling of the training predictions, solved once with ``anchor_iters``);
        ``"rest"``: from the rest mesh. Both make a sample's prediction independent of the other
        samples requested. ``"previous"``: in (trajectory, timestamp) order, from the previous
        sample of the same trajectory (order-dependent).
    eval_anchors : int
        Number of anchor poses for ``eval_start="anchor"``.
    anchor_iters : int
        Iterations (from the rest mesh, tol 1e-9) of each anchor solve.
    surface_points : int
        Fixed surface samples of the deformed mesh compared with observed clouds.
    surface : {"outer", "all"}
        Sample only the outer wall and tip (what a camera sees) or every face.
    min_visible_fraction : float
        A key point is an ARAP handle only if it was visible in at least this share of the
        training samples (markers the camera never saw have no supervision; they are left free).
    mic_dropout : float
        Probability that a training sample loses one random microphone (its features zeroed, a
        mask input set; see :mod:`poe.models.keypoint_mlp`), so that the model still estimates the
        shape when a microphone dies. 0 (the paper's POE-M) trains without the mask input.
    dead_mic_db : float
        With ``mic_dropout > 0``, a microphone whose features average below this (dB relative to
        the background) is treated as dead and left out at inference (-20 dB, as
        ``poe.audio.MicHealthConfig.dead_db``).
    supervision : {"markers", "e2e", "markerless"}
        What trains the key-point MLP: the markers (the paper), markers plus the observed clouds
        through the differentiable ARAP layer (``"e2e"``), or the clouds alone (``"markerless"``).
    cloud_weight : float
        Weight of the cloud loss (mm) against the marker loss (standardised MSE) for ``"e2e"``.
    layer_iters : int
        Local-global iterations of the ARAP layer during cloud-supervised training.
    cloud_points : int
        Surface samples of the deformed mesh in the cloud loss.
    cloud_epochs : int
        Epoch budget of the cloud phase of ``"e2e"`` (the marker phase before it has
        ``train.epochs``); 0: ``train.epochs``. ``"markerless"`` has one phase: ``train.epochs``.
    """

    mlp: KeypointMLPConfig = field(default_factory=KeypointMLPConfig)
    lam: float = number(5e-4, strict=False)
    max_iters: int = integer(25)
    tol: float = number(1e-6, strict=False)
    stream_max_iters: int = integer(3)
    warm_start: bool = True
    eval_start: Literal["anchor", "rest", "previous"] = "anchor"
    eval_anchors: int = integer(16)
    anchor_iters: int = integer(100)
    surface_points: int = integer(8000)
    surface: Literal["outer", "all"] = "outer"
    min_visible_fraction: float = 0.02
    mic_dropout: float = number(0.0, strict=False, maximum=1.0, maximum_strict=True)
    dead_mic_db: float = number(-20.0, minimum=None, maximum=0.0, maximum_strict=True)
    supervision: Literal["markers", "e2e", "markerless"] = choice("markers", ("markers", "e2e", "markerless"))
    cloud_weight: float = number(1.0, strict=False)
    layer_iters: int = integer(5)
    cloud_points: int = integer(1000)
    cloud_epochs: int = integer(0, minimum=0)

    def __post_init__(self) -> None:
        check_fields(self, "poem")
        if not 0.0 <= float(self.min_visible_fraction) <= 1.0:
            raise ValueError(f"poem.min_visible_fraction: expected a float in [0, 1], got {self.min_visible_fraction!r}")
        if self.eval_start not in ("anchor", "rest", "previous"):
            raise ValueError(f"poem.eval_start: expected 'anchor', 'rest' or 'previous', got {self.eval_start!r}")
        if self.surface not in ("outer", "all"):
            raise ValueError(f"poem.surface: expected 'outer' or 'all', got {self.surface!r}")


@dataclass
class TrainConfig:
    """Optimisation and bookkeeping (ignored by the KNNs except ``seed`` and ``val_fraction``).

    Attributes
    ----------
    epochs : int
        Maximum epochs.
    batch_size : int
    lr, weight_decay : float
        Adam parameters.
    patience : int
        Stop after this many epochs without a better validation loss (the best state is kept).
    val_fraction : float
        Share of the training split held out for validation (the test split is never used).
    seed : int
    device : {"auto", "cpu", "cuda"}
        ``auto``: CUDA when available, else CPU.
    threads : int
        torch CPU threads (0: torch's default).
    max_minutes : float
        Wall-clock budget of the epoch loop: training stops before an epoch that would end past it
        (judged by the mean epoch time so far; 0: no limit).
    progress : bool
        Show a tqdm progress bar.
    val_chamfer : bool
        After training, report the mean unidirectional Chamfer distance on the validation split.
    """

    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    patience: int = 20
    val_fraction: float = 0.1
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    threads: int = 0
    max_minutes: float = 0.0
    progress: bool = True
    val_chamfer: bool = True

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "patience"):
            _positive_int(f"train.{name}", getattr(self, name))
        _positive_float("train.lr", self.lr)
        _positive_float("train.weight_decay", self.weight_decay, allow_zero=True)
        _positive_float("train.max_minutes", self.max_minutes, allow_zero=True)
        if not 0.0 < float(self.val_fraction) < 1.0:
            raise ValueError(f"train.val_fraction: expected a float in (0, 1), got {self.val_fraction!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"train.device: expected 'auto', 'cpu' or 'cuda', got {self.device!r}")
        check_int("train.threads", self.threads, minimum=0)


#: model kind -> the ``init.freeze`` values its fine-tuning supports (:mod:`poe.models.transfer`)
FREEZE_OPTIONS = {"poem": ("none", "hidden"), "deepsoro": ("none", "hidden", "encoder", "decoder")}


@dataclass
class InitConfig:
    """Start a run from another run's trained model (transfer, docs/calibration.md): POE-M and POE-DeepSoRo.

    Attributes
    ----------
    from_run : str or None
        A run directory (``runs/<twin run>``) of the same model kind and feature settings; its
        network (POE-M: the key-point MLP; DeepSoRo: encoder and decoder) and normalisation start
        the training. None (default): a fresh network.
    freeze : {"none", "hidden", "encoder", "decoder"}
        ``"hidden"``: only the output layer trains (the hidden layers keep the source's weights);
        DeepSoRo also ``"encoder"`` (the audio encoder frozen, the decoder trains) and
        ``"decoder"`` (the decoder frozen). :data:`FREEZE_OPTIONS`.
    keep_normalization : bool
        Keep the source's input / target standardisation (True) instead of refitting it on the
        new (robot) samples, which would change what the source's weights mean.
    keep_start : bool
        Early stopping counts the loaded weights as epoch 0 (True, default): their validation loss
        on the new samples is the one to beat, and if no epoch beats it the loaded weights are kept
        bit-identically, so fine-tuning is never worse than its start on the validation split.
    select : {"cv", "split"}
        How fine-tuning chooses its learning rate and number of epochs (:mod:`poe.models.finetune_select`).
        ``"cv"`` (default): cross-validation over whole trajectories of the training samples
        (``cv_folds`` folds; every candidate ``train.lr * s``, s in ``lr_scales``, and every epoch,
        epoch 0 = the loaded weights with ``keep_start``), then one training on all of them for the
        chosen learning rate and epochs. ``"split"``: early stopping on the ``train.val_fraction``
        random split, as a fresh run (a few samples, neighbours in time of the fitted ones: see
        docs/calibration.md, "Transfer").
    cv_folds : int
        Folds of ``select: cv`` (>= 2; fewer when the samples hold fewer trajectories).
    lr_scales : list of float
        Learning-rate candidates of ``select: cv``, as multiples of ``train.lr`` (each > 0).
    cv_rule : {"one_se", "min"}
        ``select: cv``'s choice: the one-standard-error rule towards the loaded weights (default)
        or the smallest mean held-out loss.
    """

    from_run: str | None = None
    freeze: Literal["none", "hidden", "encoder", "decoder"] = "none"
    keep_normalization: bool = True
    keep_start: bool = True
    select: Literal["cv", "split"] = "cv"
    cv_folds: int = 5
    lr_scales: list[float] = field(default_factory=lambda: [1.0, 0.3, 0.1])
    cv_rule: Literal["one_se", "min"] = "one_se"

    def __post_init__(self) -> None:
        if self.freeze not in ("none", "hidden", "encoder", "decoder"):
            raise ValueError(f"init.freeze: expected 'none', 'hidden', 'encoder' or 'decoder', got {self.freeze!r}")
        if self.select not in ("cv", "split"):
            raise ValueError(f"init.select: expected 'cv' or 'split', got {self.select!r}")
        if self.cv_rule not in ("one_se", "min"):
            raise ValueError(f"init.cv_rule: expected 'one_se' or 'min', got {self.cv_rule!r}")
        check_int("init.cv_folds", self.cv_folds, minimum=2)
        if (not isinstance(self.lr_scales, (list, tuple)) or not self.lr_scales
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in self.lr_scales)):
            raise TypeError(f"init.lr_scales: expected a non-empty list of numbers, got {self.lr_scales!r}")
        if any(not (float(v) > 0.0 and float(v) < float("inf")) for v in self.lr_scales):
            raise ValueError(f"init.lr_scales: expected positive finite multiples of train.lr, got {self.lr_scales!r}")
        self.lr_scales = [float(v) for v in self.lr_scales]
        if self.from_run is not None and (not isinstance(self.from_run, str) or not self.from_run.strip()):
            raise ValueError(f"init.from_run: expected a run directory or null, got {self.from_run!r}")


@dataclass
class RunConfig:
    """One training run: which model, its section, the audio features and training.

    Attributes
    ----------
    name : str
        Run name: the folder ``runs/<name>/`` (empty: the config file's stem).
    model : {"position_knn", "poe_knn", "deepsoro", "poem"}
    features : FeatureConfig
        Audio features (``features.mics`` selects microphones for the ablations); ``sr`` and
        ``n_channels`` are taken from the dataset.
    knn, deepsoro, poem : the model sections
    train : TrainConfig
    """

    name: str = ""
    model: Literal["position_knn", "poe_knn", "deepsoro", "poem"] = "poem"
    features: FeatureConfig = field(default_factory=FeatureConfig)
    knn: KNNConfig = field(default_factory=KNNConfig)
    deepsoro: DeepSoRoConfig = field(default_factory=DeepSoRoConfig)
    poem: POEMConfig = field(default_factory=POEMConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    # opt-in: left out of the config's dict and hash at its default (existing run hashes unchanged)
    init: InitConfig = field(default_factory=InitConfig, metadata={OMIT_IF_DEFAULT: True})

    def __post_init__(self) -> None:
        if self.init.from_run is not None:
            allowed = FREEZE_OPTIONS
            if self.model not in allowed:
                raise ValueError(f"init.from_run: fine-tuning is implemented for models 'poem' and 'deepsoro', "
                                 f"got {self.model!r}")
            if self.init.freeze not in allowed[self.model]:
                raise ValueError(f"init.freeze: {self.init.freeze!r} is not an option of model {self.model!r} "
                                 f"(expected one of {list(allowed[self.model])})")
        if self.model not in MODEL_KINDS:
            raise ValueError(f"model: expected one of {list(MODEL_KINDS)}, got {self.model!r}")
        if any(c in self.name for c in "/\\") or self.name in (".", ".."):
            raise ValueError(f"name: expected a plain folder name, got {self.name!r}")
