"""Configs of the paper-reproduction experiments run by ``poe-eval``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

__all__ = ["ARAPStudyConfig", "ClaimSpec", "CLAIM_KINDS", "DataSource", "SeedsConfig", "Table1Config", "TableRow",
           "default_rows"]

#: Kinds of :class:`ClaimSpec`: the paper's claims, or one comparison of per-sample errors.
CLAIM_KINDS = ("paper", "lower_mean", "lower_worst5", "higher_mean_with_contact")


@dataclass
class DataSource:
    """Where the dataset comes from.

    Attributes
    ----------
    path : str or None
        An existing format-v1 file (a collected dataset, say). Takes precedence.
    sim_config : str
        Otherwise, the twin config to simulate (cached by config hash; reused when present).
    sim_overrides : list of str
        Dotted overrides for the twin config, e.g. ``["n_samples=200"]``.
    workers : int or None
        Simulation worker processes (None: all cores).
    expected_content_hash : str or None
        The sha256 of the dataset file a published table was made from (README); when set and the
        resolved dataset differs, ``poe-eval`` warns that its table will not match.
    """

    path: str | None = None
    sim_config: str = "configs/sim/default.yaml"
    sim_overrides: list[str] = field(default_factory=list)
    workers: int | None = None
    expected_content_hash: str | None = None


@dataclass
class TableRow:
    """One row of Table I: a model config to train (or reuse) and the paper's numbers."""

    label: str
    config: str
    input: str = "audio"
    overrides: list[str] = field(default_factory=list)
    paper_mean: float | None = None
    paper_max: float | None = None


def default_rows() -> list[TableRow]:
    return [
        TableRow("Position-KNN", "configs/position_knn.yaml", "servo positions", [], 5.67, 20.21),
        TableRow("POE-KNN", "configs/poe_knn.yaml", "audio (all mics)", [], 5.93, 17.02),
        TableRow("POE-DeepSoRo", "configs/deepsoro.yaml", "audio (all mics)", [], 4.89, 15.33),
        TableRow("POE-M -mic1", "configs/poem_no_mic1.yaml", "audio (without mic1)", [], 5.46, 13.11),
        TableRow("POE-M -mic6", "configs/poem_no_mic6.yaml", "audio (without mic6)", [], 5.05, 11.79),
        TableRow("POE-M", "configs/poem.yaml", "audio (all mics)", [], 4.91, 11.98),
    ]


@dataclass
class ClaimSpec:
    """One claim of a table, judged by a bootstrap interval (:mod:`poe.experiments.claims`).

    Attributes
    ----------
    kind : {"paper", "lower_mean", "lower_worst5", "higher_mean_with_contact"}
        ``paper``: the paper's claims on Table I's rows (those whose rows are present);
        ``lower_mean`` / ``lower_worst5``: row ``a`` has a lower mean / mean of the worst 5 % than
        row ``b`` (paired bootstrap over test samples); ``higher_mean_with_contact``: row ``a``'s
        mean error is higher on samples with contact than without (resampled within each group).
    a, b : str
        Row labels (``b`` unused for ``paper`` and the contact kind).
    text : str
        The claim as printed (default: made from the kind and the labels).
    """

    kind: str = "paper"
    a: str = ""
    b: str = ""
    text: str = ""

    def __post_init__(self) -> None:
        if self.kind not in CLAIM_KINDS:
            raise ValueError(f"table1.claims[].kind: expected one of {CLAIM_KINDS}, got {self.kind!r}")
        if self.kind != "paper" and not self.a:
            raise ValueError(f"table1.claims[] of kind {self.kind}: expected a row label 'a'")
        if self.kind in ("lower_mean", "lower_worst5") and not self.b:
            raise ValueError(f"table1.claims[] of kind {self.kind}: expected row labels 'a' and 'b'")


@dataclass
class Table1Config:
    """Table I: unidirectional Chamfer distance of every method on the test split.

    Attributes
    ----------
    rows : list of TableRow
    train_overrides : list of str
        Dotted overrides applied to every row's training config (e.g. ``["train.epochs=2"]`` in CI).
    figure_samples : int
        Test samples shown in the predicted-vs-observed figure (contact cases included).
    n_points : int or None
        Every method's output is rendered as exactly this many points before scoring (6,000:
        the count at which the floors of all rows agree on the twin, docs/evaluation.md); ``None``:
        each method's native output (POE-M 8,000 surface samples, DeepSoRo its prototype's
        1,000 points, the KNNs the stored cloud).
    floors : bool
        Score a perfect prediction in each row's representation (needs ground-truth meshes).
    bootstrap_resamples : int
        Resamples of the claims' paired bootstrap intervals (seeded by the experiment's ``seed``).
    claims : list of ClaimSpec
        The claims judged on the rows (default: the paper's, ``[{kind: paper}]``).
    min_samples : int
        A claim is ``not enough data`` when a compared group has fewer samples (or, for a tail
        statistic, fewer in its worst 5 %).
    workers : int
        Processes that train and score, beside this one, the rows whose training config pins
        ``train.threads: 1`` (POE-M's: their scoring, ARAP on every test sample, is most of their
        time), while this process does the others (1: every row here, in order). Every number is
        the same either way (each row seeds itself; tested on the tiny twin).
    """

    rows: list[TableRow] = field(default_factory=default_rows)
    train_overrides: list[str] = field(default_factory=list)
    figure_samples: int = 4
    n_points: int | None = 6000
    floors: bool = True
    bootstrap_resamples: int = 10_000
    claims: list[ClaimSpec] = field(default_factory=lambda: [ClaimSpec()])
    min_samples: int = 20
    workers: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"table1.workers must be an int >= 1, got {self.workers!r}")
        labels = {r.label for r in self.rows}
        for c in self.claims:
            unknown = [x for x in (c.a, c.b) if x and x not in labels]
            if unknown:
                raise ValueError(f"table1.claims: {unknown} are not row labels ({sorted(labels)})")
        if self.min_samples < 1:
            raise ValueError(f"table1.min_samples must be >= 1, got {self.min_samples}")
        if not self.rows:
            raise ValueError("table1.rows: expected at least one row")
        labels = [r.label for r in self.rows]
        if len(set(labels)) != len(labels):
            raise ValueError(f"table1.rows: labels must be unique, got {labels}")
        if self.figure_samples < 0:
            raise ValueError(f"table1.figure_samples must be >= 0, got {self.figure_samples}")
        if self.n_points is not None and self.n_points < 1:
            raise ValueError(f"table1.n_points must be >= 1 or null, got {self.n_points}")
        if self.bootstrap_resamples < 1:
            raise ValueError(f"table1.bootstrap_resamples must be >= 1, got {self.bootstrap_resamples}")


@dataclass
class SeedsConfig:
    """Table I repeated over split seeds x training seeds on the same dataset (``task: table1_seeds``).

    Attributes
    ----------
    split_seeds : list of int
        Seeds of the random 80:20 split over samples (``poe.data.split_indices``).
    train_seeds : list of int
        ``train.seed`` of every row's model.
    backend : {"process", "ray"}
        How the independent runs are executed in parallel (as ``poe-simulate --backend``).
    workers : int or None
        Parallel runs (None: all cores, at most the number of runs).
    """

    split_seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    train_seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    backend: Literal["process", "ray"] = "process"
    workers: int | None = None

    def __post_init__(self) -> None:
        if not self.split_seeds or not self.train_seeds:
            raise ValueError("seeds: expected at least one split seed and one training seed")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"seeds.workers must be >= 1 or null, got {self.workers}")


@dataclass
class ARAPStudyConfig:
    """The paper's simulation study: smoothed ARAP fitted to FEM meshes from their key points.

    Attributes
    ----------
    lams : list of float
        Smoothing weights to compare (paper: 0 and 5e-4, and more).
    n_samples : int
        Twin samples used (the most deformed of a seeded random pick from the test split).
    max_iters : int
        Iterations per fit (the error-per-iteration curve runs this many).
    tol : float
        Stopping tolerance of the fits in the table (0: always ``max_iters``).
    curve_samples : int
        Samples in the error-versus-iteration curve.
    surface_points : int
        Dense samples on each surface for the Chamfer distances.
    seed : int
    """

    n_samples: int = 60
    max_iters: int = 100
    tol: float = 0.0
    lams: list[float] = field(default_factory=lambda: [0.0, 1e-5, 1e-4, 5e-4, 1e-3, 1e-2])
    curve_samples: int = 12
    surface_points: int = 6000
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.lams or any(l < 0 for l in self.lams):
            raise ValueError(f"arap_study.lams: expected non-negative values, got {self.lams}")
        for name in ("n_samples", "max_iters", "curve_samples", "surface_points"):
            if getattr(self, name) < 1:
                raise ValueError(f"arap_study.{name} must be >= 1, got {getattr(self, name)}")
        if self.tol < 0:
            raise ValueError(f"arap_study.tol must be >= 0, got {self.tol}")
