"""Config of the contact table (the ``contact_table:`` section of ``configs/contact_table.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

__all__ = ["ContactRow", "ContactTableSection", "default_contact_rows"]


@dataclass
class ContactRow:
    """One estimator of the table: a :class:`~poe.contact.ContactConfig` file plus overrides."""

    label: str
    config: str = "configs/contact.yaml"
    overrides: list[str] = field(default_factory=list)


def default_contact_rows() -> list[ContactRow]:
    return [ContactRow("SVM (baseline)", "configs/contact.yaml", ["method=svm"]),
            ContactRow("MLP (poe)", "configs/contact.yaml", ["method=mlp"])]


@dataclass
class ContactTableSection:
    """What the contact table computes.

    Attributes
    ----------
    rows : list of ContactRow
    train_overrides : list of str
        Applied to every row's config (e.g. ``["train.epochs=2"]`` in tests).
    ablation : list of str
        Labels of the rows retrained once per dropped microphone (empty: no ablation).
    n_bootstrap : int
        Bootstrap resamples (0: no intervals).
    bootstrap_unit : {"trajectory", "sample"}
        Resample whole test trajectories (samples of one contact episode are not independent) or
        single samples.
    confidence : float
    figure : bool
    contrast : bool
        Also describe what the audio carries about contact (:func:`acoustic_contrast`, all samples).
    paired_pairs : list of [str, str]
        Extra paired differences ``[row, reference row]`` (AUROC and localisation median of ``row``
        minus ``reference``'s on the same bootstrap resamples), e.g. a row with a new feature kind
        against the same row with the paper's power (``results["paired_pairs"]``).
    contrast_kinds : list of str
        With ``contrast``: the same description once more per feature kind listed (``features.kind``
        of the first row's config replaced; the level block of each microphone: dB power, ``|H1|`` or
        relative level), side by side with the first row's (``results["contrast_kinds"]``).
    """

    rows: list[ContactRow] = field(default_factory=default_contact_rows)
    train_overrides: list[str] = field(default_factory=list)
    ablation: list[str] = field(default_factory=lambda: ["SVM (baseline)", "MLP (poe)"])
    n_bootstrap: int = 10000
    bootstrap_unit: Literal["trajectory", "sample"] = "trajectory"
    confidence: float = 0.95
    figure: bool = True
    contrast: bool = True
    paired_pairs: list[list[str]] = field(default_factory=list)
    contrast_kinds: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        from ..audio.transfer import KINDS

        bad = [k for k in self.contrast_kinds if k not in KINDS]
        if bad:
            raise ValueError(f"contact_table.contrast_kinds: expected feature kinds from {list(KINDS)}, got {bad}")
        labels = [r.label for r in self.rows]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError(f"contact_table.rows: expected at least one row with unique labels, got {labels}")
        unknown = [a for a in self.ablation if a not in labels]
        if unknown:
            raise ValueError(f"contact_table.ablation: {unknown} are not row labels ({labels})")
        bad_pairs = [p for p in self.paired_pairs if len(p) != 2 or p[0] == p[1] or not set(p) <= set(labels)]
        if bad_pairs:
            raise ValueError(f"contact_table.paired_pairs: expected [row, reference row] pairs of two different "
                             f"row labels, got {bad_pairs}")
        if self.n_bootstrap < 0 or not 0 < self.confidence < 1:
            raise ValueError(f"contact_table: expected n_bootstrap >= 0 and confidence in (0, 1), got "
                             f"{self.n_bootstrap}, {self.confidence}")
