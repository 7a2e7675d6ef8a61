"""``task: gripper_table``: per-finger Table I rows of a gripper under cross-talk and excitation schemes.

One gripper dataset is simulated (mechanics once, :func:`poe.sim.gripper_generate.simulate_gripper`);
every condition re-synthesises its audio (cross-talk on / off, the excitation scheme) and applies
the scheme's separation (transfer features against the finger's own loopback, or against every
speaker's with ``references: all``; its band; its slot).
Each finger of each condition is a Table I on that finger's file (:func:`poe.experiments.table1.run_table1`)
with POE-M (and Position-KNN, which ignores the audio, once); the same test samples throughout, so
every condition is compared with the single-finger baseline of the same feature kind (and scheme,
when the table has one: :func:`baseline_condition`) by a paired bootstrap of the mean. docs/gripper.md.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..audio.excitation import SCHEMES, separation_overrides
from ..config import config_hash, load_config
from ..data import PoeDataset
from ..data.gripper import finger_file, separate_slots, stack_references
from ..eval.bootstrap import paired_bootstrap
from ..naming import slug
from .config import Table1Config, TableRow
from .registry import InputError, Task, register

logger = logging.getLogger(__name__)

__all__ = ["GripperCondition", "GripperTableConfig", "run_gripper_table", "condition_data_dir"]


@dataclass
class GripperCondition:
    """One column of the gripper table: cross-talk on or off, the speakers' scheme, the feature kind.

    ``references``: ``"own"`` (the finger's loopback only) or ``"all"`` (every finger's, own first:
    the multiple-input transfer, ``features.other_drives = N - 1``; ``kind="transfer"`` only).
    """

    label: str
    crosstalk: bool = True
    scheme: str = "independent"
    kind: str = "transfer"
    references: str = "own"

    def __post_init__(self) -> None:
        if self.references not in ("own", "all"):
            raise ValueError(f"gripper_table.conditions[{self.label!r}].references: expected 'own' or 'all', "
                             f"got {self.references!r}")
        if self.references == "all" and self.kind != "transfer":
            raise ValueError(f"gripper_table.conditions[{self.label!r}].references: 'all' (the multiple-input "
                             f"transfer) needs kind 'transfer', got {self.kind!r}")
        if self.references == "all" and self.scheme == "slots":
            raise ValueError(f"gripper_table.conditions[{self.label!r}].references: 'all' with scheme 'slots' "
                             "(slots separate by time; the other slots' drives are silent in the finger's own)")


def default_conditions() -> list[GripperCondition]:
    return [GripperCondition("alone power", False, "independent", "power"),
            GripperCondition("alone transfer", False, "independent", "transfer"),
            GripperCondition("naive power", True, "same", "power"),
            GripperCondition("naive transfer", True, "same", "transfer"),
            GripperCondition("independent transfer", True, "independent", "transfer"),
            GripperCondition("independent all-drives transfer", True, "independent", "transfer", "all"),
            GripperCondition("bands transfer", True, "bands", "transfer"),
            GripperCondition("slots transfer", True, "slots", "transfer"),
            GripperCondition("alone mls transfer", False, "mls", "transfer"),
            GripperCondition("mls transfer", True, "mls", "transfer"),
            GripperCondition("mls all-drives transfer", True, "mls", "transfer", "all")]


@dataclass
class GripperTableConfig:
    """The ``gripper_table:`` section.

    Attributes
    ----------
    sim_config, sim_overrides : the gripper twin (:class:`poe.sim.gripper.GripperSimConfig` YAML + overrides)
    data_dir : where the simulated gripper dataset is cached (by config hash)
    poem_config, knn_config : the row configs (features.kind and the separation are overridden per condition)
    conditions : the columns; the baseline of a condition is the first cross-talk-free one of its kind
        and scheme, else of its kind (:func:`baseline_condition`)
    train_overrides, n_points, bootstrap_resamples : as in ``table1``
    figure : draw the finger meshes on a grasped object next to the ground truth
    """

    sim_config: str = "configs/sim/gripper.yaml"
    sim_overrides: list[str] = field(default_factory=list)
    data_dir: str = "data/sim"
    poem_config: str = "configs/poem.yaml"
    knn_config: str = "configs/position_knn.yaml"
    conditions: list[GripperCondition] = field(default_factory=default_conditions)
    train_overrides: list[str] = field(default_factory=list)
    n_points: int | None = 6000
    bootstrap_resamples: int = 10_000
    figure: bool = True

    def __post_init__(self) -> None:
        labels = [c.label for c in self.conditions]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError(f"gripper_table.conditions: expected unique labels, got {labels}")
        for c in self.conditions:
            if c.scheme not in SCHEMES:
                raise ValueError(f"gripper_table.conditions[{c.label!r}].scheme: expected one of {list(SCHEMES)}, "
                                 f"got {c.scheme!r}")


def condition_data_dir(out: Path, cond: GripperCondition) -> Path:
    """Where the recordings of ``cond`` go: one folder per (cross-talk, scheme), shared by feature kinds."""
    return out / "data" / f"{'crosstalk' if cond.crosstalk else 'alone'}_{cond.scheme}"


def _condition_data(base: Path, cond: GripperCondition, sim_cfg, out: Path) -> list[Path]:
    """Finger files of ``cond``: re-synthesised audio, gated to the slot for ``slots``, with every
    finger's loopback for ``references: all``."""
    from ..sim.crosstalk import CrossTalkConfig
    from ..sim.gripper_generate import resynthesize_gripper

    d = condition_data_dir(out, cond)
    ct = dataclasses.replace(sim_cfg.crosstalk, enabled=cond.crosstalk)
    ex = dataclasses.replace(sim_cfg.excitation, scheme=cond.scheme)
    marker = d / "done.json"
    key = config_hash({"base": str(base), "crosstalk": dataclasses.asdict(ct), "excitation": dataclasses.asdict(ex)})
    N = sim_cfg.gripper.n_fingers
    done = marker.is_file() and json.loads(marker.read_text()).get("key") == key
    if not done:
        resynthesize_gripper(base, d, crosstalk=CrossTalkConfig(**dataclasses.asdict(ct)), excitation=ex)
        if cond.scheme == "slots":
            for i in range(N):
                separate_slots(d / finger_file(i), d / f"separated_{i}.h5", finger=i, n_fingers=N, guard=ex.slot_guard)
        for i in range(N):  # stale multiple-input copies of an earlier recording
            (d / f"all_drives_{i}.h5").unlink(missing_ok=True)
        marker.write_text(json.dumps({"key": key}))
    if cond.references == "all":
        for i in range(N):
            if not (d / f"all_drives_{i}.h5").is_file():
                stack_references(d, d / f"all_drives_{i}.h5", finger=i)
        return [d / f"all_drives_{i}.h5" for i in range(N)]
    return [d / (f"separated_{i}.h5" if cond.scheme == "slots" else finger_file(i)) for i in range(N)]


def baseline_condition(conds: list[GripperCondition], cond: GripperCondition) -> GripperCondition | None:
    """The single-finger (cross-talk-free) condition ``cond`` is compared with: the first of its kind
    and scheme when there is one (e.g. ``alone mls transfer`` for the MLS rows: the same sequence
    without the neighbours), else the first of its kind; None for none."""
    alone = [c for c in conds if not c.crosstalk and c.kind == cond.kind]
    return next((c for c in alone if c.scheme == cond.scheme), alone[0] if alone else None)


def run_gripper_table(cfg, out_dir: Path, *, progress: bool = True) -> dict:
    """Simulate, re-synthesise, train and score every condition and finger; write results and tables."""
    from ..sim.gripper import GripperSimConfig
    from ..sim.gripper_generate import simulate_gripper
    from .table1 import run_table1

    gt = cfg.gripper_table
    sim_cfg = load_config(GripperSimConfig, gt.sim_config, gt.sim_overrides)
    tic = time.perf_counter()
    base = simulate_gripper(sim_cfg, Path(gt.data_dir) / f"{sim_cfg.name}-{config_hash(sim_cfg)}",
                            workers=cfg.data.workers or 1, progress=progress)
    sim_s = time.perf_counter() - tic
    N = sim_cfg.gripper.n_fingers
    per_sample, rows, runs = {}, [], {}
    for k, cond in enumerate(gt.conditions):
        paths = _condition_data(base, cond, sim_cfg, out_dir)
        for i, path in enumerate(paths):
            sep = separation_overrides(dataclasses.replace(sim_cfg.excitation, scheme=cond.scheme), i, N)
            if cond.references == "all":
                sep.append(f"features.other_drives={N - 1}")
            trows = [TableRow("POE-M", gt.poem_config, "audio", [f"features.kind={cond.kind}", *sep])]
            if k == 0:
                trows.insert(0, TableRow("Position-KNN", gt.knn_config, "servo positions"))
            t1 = Table1Config(rows=trows, train_overrides=gt.train_overrides, figure_samples=0, n_points=gt.n_points,
                              floors=False, bootstrap_resamples=gt.bootstrap_resamples, claims=[])
            run_dir = out_dir / slug(cond.label) / f"finger_{i}"
            with PoeDataset(path) as ds:
                res = run_table1(ds, t1, run_dir, seed=cfg.seed, figures=False, progress=progress)
            for r in res["rows"]:
                key = (r["label"] if r["label"] == "Position-KNN" else f"POE-M {cond.label}", i)
                per_sample[key] = np.asarray(res["per_sample"][r["label"]])
                runs[key] = r["run_dir"]
                rows.append({"method": r["label"], "condition": cond.label if r["label"] != "Position-KNN" else "any",
                             "finger": i, "mean": r["mean"], "max": r["max"], "n_test": res["n_test"]})
    _intervals(rows, per_sample, gt, cfg.seed)
    results = {"dataset": str(base), "n_samples": sim_cfg.sim.n_samples, "n_fingers": N,
               "simulate_seconds": sim_s, "rows": rows, "runs": {f"{a}|{b}": v for (a, b), v in runs.items()},
               "per_sample": {f"{a}|{b}": v.tolist() for (a, b), v in per_sample.items()}}
    if gt.figure:
        results["proprioceptor"] = _figure_and_benchmark(base, gt, runs, sim_cfg, out_dir)
    (out_dir / "results.json").write_text(json.dumps(results, indent=1))
    (out_dir / "table.md").write_text(table_markdown(results))
    return results


def _intervals(rows, per_sample, gt, seed) -> None:
    """95 % paired-bootstrap interval of each row's mean, and of its difference to its baseline."""
    conds = {c.label: c for c in gt.conditions}
    for r in rows:
        key = (r["method"] if r["method"] == "Position-KNN" else f"POE-M {r['condition']}", r["finger"])
        x = per_sample[key]
        r["ci95"] = paired_bootstrap(x, np.zeros_like(x), n_resamples=gt.bootstrap_resamples, seed=seed).ci95
        base = baseline_condition(gt.conditions, conds[r["condition"]]) if r["condition"] in conds else None
        if base is None or base.label == r["condition"]:
            continue
        y = per_sample[(f"POE-M {base.label}", r["finger"])]
        b = paired_bootstrap(x, y, n_resamples=gt.bootstrap_resamples, seed=seed)
        r.update(baseline=base.label, diff=b.difference, diff_ci95=list(b.ci95),
                 rel_diff=b.difference / float(np.mean(y)), rel_ci95=[v / float(np.mean(y)) for v in b.ci95],
                 within_10pct=bool(b.ci95[1] / float(np.mean(y)) <= 0.10))


def table_markdown(results: dict) -> str:
    lines = ["| method | condition | finger | mean (95 % CI) mm | max mm | vs baseline: diff (95 % CI) mm | rel. |",
             "|---|---|---|---|---|---|---|"]
    for r in results["rows"]:
        d = "" if "diff" not in r else f"{r['diff']:+.2f} ({r['diff_ci95'][0]:+.2f}, {r['diff_ci95'][1]:+.2f}) vs {r['baseline']}"
        rel = "" if "rel_diff" not in r else f"{100 * r['rel_diff']:+.0f} %"
        lines.append(f"| {r['method']} | {r['condition']} | {r['finger']} | {r['mean']:.2f} ({r['ci95'][0]:.2f}, "
                     f"{r['ci95'][1]:.2f}) | {r['max']:.2f} | {d} | {rel} |")
    p = results.get("proprioceptor")
    if p:
        lines += ["", f"GripperProprioceptor ({results['n_fingers']} fingers, {p['condition']}): "
                      f"{p['ms_per_frame']:.1f} ms per frame stateless, {p['ms_per_frame_stream']:.1f} ms streaming "
                      f"(median of {p['frames']} frames, one thread)"]
    return "\n".join(lines) + "\n"


def _figure_and_benchmark(base: Path, gt, runs, sim_cfg, out_dir: Path) -> dict:
    from .gripper_figure import figure_and_benchmark

    return figure_and_benchmark(lambda cond: condition_data_dir(out_dir, cond), gt, runs, sim_cfg, out_dir)


def _run_task(cfg, ds, out_dir: Path, progress: bool) -> dict:
    return run_gripper_table(cfg, out_dir, progress=progress)


def _check(cfg) -> None:
    if not Path(cfg.gripper_table.sim_config).is_file():
        raise InputError(f"gripper_table.sim_config: no such file {cfg.gripper_table.sim_config!r}")


TASK = register(Task("gripper_table", {"gripper_table": GripperTableConfig}, _run_task, ("results.json", "table.md"),
                     "per-finger Table I rows of a gripper: cross-talk, excitation schemes and their separation",
                     opens_dataset=False, check=_check))
