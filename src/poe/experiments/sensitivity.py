"""Table I over a grid of twin settings: where each of the paper's claims holds (``task: twin_sensitivity``).

Every grid point is one set of dotted :class:`poe.sim.SimConfig` overrides (the sensitivity knobs
of docs/sim.md) on top of ``data.sim_config`` + ``data.sim_overrides``; its dataset is simulated
(or reused: cached by config hash, :func:`poe.experiments.data_source.resolve_dataset`) in the
parent process, then every point's Table I runs as an independent job through the same worker
function as ``task: table1_seeds`` (:func:`poe.experiments.seeds.run_one`: random 80:20 split
seeded by ``seed``, figures off), over worker processes (``sensitivity.backend: process``) or
Ray tasks (``ray``). The design is the L9 orthogonal array (:func:`l9_design`, docs/twin_sensitivity.md)
or the full factorial. Output in ``<out_dir>/<name>/``: ``results.json``, ``table.md`` (one row
per point), ``verdicts.png`` (per claim, the verdict at each point) and ``point_<settings>/`` (each
point's Table I). A finished point whose config, dataset and poe source are unchanged is reused.

Standalone: ``python -m poe.experiments.sensitivity --config configs/twin_sensitivity.yaml``.

(Over 400 lines: the task's config, design, runner, table and figure are kept in one module so that
it stays a single new file next to the Table I machinery it reuses.)
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "SensitivityConfig",
    "SensitivityFactor",
    "design_points",
    "l9_design",
    "load_sensitivity_config",
    "main",
    "marginals",
    "plot_verdicts",
    "run_sensitivity",
    "sensitivity_markdown",
]

#: Output files of a finished sensitivity run.
OUTPUT_FILES = ("results.json", "table.md", "verdicts.png")
VERDICT_COLOURS = {"holds": "#4daf4a", "does not hold": "#e41a1c", "inconclusive": "#bdbdbd",
                   "not measurable": "#ffffff"}
#: The rows whose mean and tail every grid point reports.
REPORTED_ROWS = ("Position-KNN", "POE-M")


@dataclass
class SensitivityFactor:
    """One twin knob of the grid.

    Attributes
    ----------
    key : str
        Dotted :class:`poe.sim.SimConfig` field, e.g. ``contact.travel_scale``.
    levels : list of float
        Its values (three for the L9 design).
    label : str
        Short name in tables and figures (default: the last part of ``key``).
    """

    key: str
    levels: list[float]
    label: str = ""

    def __post_init__(self) -> None:
        if not self.key or any(not p for p in self.key.split(".")):
            raise ValueError(f"sensitivity.factors: expected a dotted SimConfig key, got {self.key!r}")
        if not self.levels:
            raise ValueError(f"sensitivity.factors[{self.key}].levels: expected at least one value")
        self.levels = [float(v) for v in self.levels]
        self.label = self.label or self.key.split(".")[-1]


def _default_factors() -> list[SensitivityFactor]:
    return [SensitivityFactor("contact.travel_scale", [0.5, 1.0, 2.0], "travel"),
            SensitivityFactor("servo.channel_friction", [0.0, 0.3, 0.6], "friction"),
            SensitivityFactor("acoustics.nuisance_scale", [0.5, 1.0, 2.0], "nuisance")]


@dataclass
class SensitivityConfig:
    """The grid of ``task: twin_sensitivity``.

    Attributes
    ----------
    factors : list of SensitivityFactor
    design : {"l9", "full"}
        ``l9``: the 9-run orthogonal array (2-4 factors of 3 levels, :func:`l9_design`);
        ``full``: every combination of levels.
    points : list of list of int, or None
        Explicit level indices per point (one per factor), instead of ``design``.
    backend : {"process", "ray"}
        How the points' Table I runs are executed in parallel (as ``seeds.backend``).
    workers : int or None
        Parallel Table I runs (None: all cores, at most the number of points).
    """

    factors: list[SensitivityFactor] = field(default_factory=_default_factors)
    design: Literal["l9", "full"] = "l9"
    points: list[list[int]] | None = None
    backend: Literal["process", "ray"] = "process"
    workers: int | None = None

    def __post_init__(self) -> None:
        if not self.factors:
            raise ValueError("sensitivity.factors: expected at least one factor")
        keys = [f.key for f in self.factors]
        if len(set(keys)) != len(keys):
            raise ValueError(f"sensitivity.factors: keys must be unique, got {keys}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"sensitivity.workers must be >= 1 or null, got {self.workers}")
        design_points(self)  # validates the design against the factors


def l9_design(n_factors: int = 3) -> np.ndarray:
    """The L9(3^4) orthogonal array, first ``n_factors`` columns, levels 0, 1, 2.

    Rows are ``(a, b, a + b + 2, a + 2 b + 1) mod 3`` for ``a, b`` in 0..2: in every pair of
    columns each of the nine level pairs occurs exactly once (each column pair is an invertible
    linear map of ``(a, b)`` mod 3). The constant offsets relabel levels (which keeps that
    property) so that the all-middle point ``(1, 1, 1, 1)`` is a row: with levels ordered
    low / default / high, the default twin is one of the nine points.

    Returns
    -------
    (9, n_factors) int
    """
    if not 1 <= n_factors <= 4:
        raise ValueError(f"n_factors: the L9 array has 1 to 4 columns, got {n_factors}")
    a, b = np.divmod(np.arange(9), 3)
    cols = np.stack([a, b, (a + b + 2) % 3, (a + 2 * b + 1) % 3], axis=1)
    return cols[:, :n_factors]


def design_points(cfg: SensitivityConfig) -> np.ndarray:
    """Level indices of every grid point, ``(n_points, n_factors)`` int."""
    n_levels = [len(f.levels) for f in cfg.factors]
    if cfg.points is not None:
        pts = np.asarray(cfg.points, dtype=int)
        if pts.ndim != 2 or pts.shape[1] != len(n_levels) or not len(pts):
            raise ValueError(f"sensitivity.points: expected (n_points, {len(n_levels)}) level indices, "
                             f"got shape {pts.shape}")
        if (pts < 0).any() or (pts >= np.asarray(n_levels)).any():
            raise ValueError(f"sensitivity.points: level indices must lie in [0, levels) = {n_levels}")
        return pts
    if cfg.design == "l9":
        if any(n != 3 for n in n_levels):
            raise ValueError(f"sensitivity.design l9: expected 3 levels per factor, got {n_levels}")
        return l9_design(len(n_levels))
    return np.asarray(list(itertools.product(*(range(n) for n in n_levels))), dtype=int).reshape(-1, len(n_levels))


def _point_overrides(cfg: SensitivityConfig, levels) -> list[str]:
    return [f"{f.key}={f.levels[int(k)]!r}" for f, k in zip(cfg.factors, levels)]


def load_sensitivity_config(path, overrides=()):
    """``(EvalConfig, SensitivityConfig)`` from a ``task: twin_sensitivity`` YAML plus dotted overrides.

    The ``sensitivity`` section is the grid; the rest is an :class:`EvalConfig` whose ``table1``
    runs at every point (its ``data`` is the base twin config of the grid).
    """
    import yaml

    from ..config import apply_overrides, config_from_dict
    from .config import EvalConfig

    path = Path(path)
    if not path.is_file():
        raise OSError(f"config file not found: {path}")
    data = apply_overrides(yaml.safe_load(path.read_text()) or {}, list(overrides))
    task = data.pop("task", "twin_sensitivity")
    if task != "twin_sensitivity":
        raise ValueError(f"{path}: task: expected 'twin_sensitivity', got {task!r}")
    sens = config_from_dict(SensitivityConfig, data.pop("sensitivity", None) or {})
    fields = {f.name for f in dataclasses.fields(EvalConfig)}
    if "sensitivity" in fields:  # once EvalConfig carries the grid itself
        data["sensitivity"] = dataclasses.asdict(sens)
    return config_from_dict(EvalConfig, {**data, "task": "table1" if "sensitivity" not in fields
                                         else "twin_sensitivity"}), sens


def _resolve_points(cfg, sens: SensitivityConfig, progress: bool) -> list[dict]:
    """Validate every point's twin config, then simulate (or reuse) each point's dataset."""
    from ..config import config_hash, load_config
    from ..sim import SimConfig
    from . import InputError
    from .config import DataSource
    from .data_source import resolve_dataset

    if cfg.data.path:
        raise InputError("data.path: the sensitivity map varies the twin; set data.sim_config instead")
    points = []
    for k, levels in enumerate(design_points(sens)):
        ov = [*cfg.data.sim_overrides, *_point_overrides(sens, levels)]
        try:
            sim = load_config(SimConfig, cfg.data.sim_config, ov)
        except (OSError, ValueError) as exc:
            raise InputError(f"sensitivity point {k} ({' '.join(ov)}): {exc}") from exc
        settings = {f.label: float(f.levels[int(v)]) for f, v in zip(sens.factors, levels)}
        points.append({"index": k, "levels": [int(v) for v in levels], "overrides": ov, "sim_hash": config_hash(sim),
                       "settings": settings, "dir": _point_dir(settings)})
    for p in points:
        t0 = time.perf_counter()
        src = DataSource(sim_config=cfg.data.sim_config, sim_overrides=p["overrides"], workers=cfg.data.workers)
        p["dataset"] = str(resolve_dataset(src, progress=progress))
        p["simulate_s"] = time.perf_counter() - t0
        logger.info("point %d %s: dataset %s (%.0f s)", p["index"], p["settings"], p["dataset"], p["simulate_s"])
    return points


def _point_dir(settings: dict) -> str:
    """A point's folder, named by its settings (so other designs over the same levels reuse it)."""
    import re

    return "point_" + "_".join(re.sub(r"[^A-Za-z0-9.]+", "-", f"{k}{v:g}") for k, v in settings.items())


def _point_key(cfg_dict: dict, dataset: str) -> str:
    from .cache import file_sha256, source_hash

    blob = json.dumps({"cfg": cfg_dict, "dataset": file_sha256(dataset), "source": source_hash()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _execute(args: list[tuple], backend: str, workers: int):
    """Yield ``(job index, results)`` of :func:`poe.experiments.seeds.run_one` over ``args`` as they finish."""
    from .seeds import run_one

    if backend == "ray":
        from .._optional import require_package

        ray = require_package("ray", extra="ray", purpose="running the sensitivity grid on a Ray cluster")
        if not ray.is_initialized():
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(run_one)
        pending = {remote.remote(*a): k for k, a in enumerate(args)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(done[0]), ray.get(done[0])
        return
    if workers <= 1:
        for k, a in enumerate(args):
            yield k, run_one(*a)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_one, *a): k for k, a in enumerate(args)}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


def _summarise_point(p: dict, res: dict) -> dict:
    rows = {r["label"]: {"mean": r["mean"], "worst5_mean": r["worst5_mean"], "max": r["max"]} for r in res["rows"]}
    return {**p, "n_test": res["n_test"], "n_test_contact": res["n_test_contact"], "rows": rows,
            "claims": [{"claim": c["claim"], "verdict": c["verdict"], "difference": c["difference"],
                        "ci95": c["ci95"]} for c in res["claims"]]}


def run_sensitivity(cfg, sens: SensitivityConfig | None = None, *, progress: bool = True):
    """Run Table I at every grid point; returns ``(results dict, output directory)``.

    ``cfg`` is an :class:`EvalConfig` (its ``table1`` runs at each point, its ``data`` is the base
    twin); ``sens`` the grid (default: ``cfg.sensitivity``).
    """
    from ..config import config_to_dict, save_config

    sens = cfg.sensitivity if sens is None else sens
    t_start = time.perf_counter()
    points = _resolve_points(cfg, sens, progress)
    out = Path(cfg.out_dir) / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    (out / "sensitivity.json").write_text(json.dumps(dataclasses.asdict(sens), indent=1))
    t_sim = time.perf_counter() - t_start
    workers = min(len(points), sens.workers or os.cpu_count() or 1)
    threads = max(1, (os.cpu_count() or 1) // workers)
    todo, args, summaries = [], [], {}
    for p in points:
        inner = config_to_dict(dataclasses.replace(cfg, name=p["dir"]))
        inner["task"] = "table1"
        inner.pop("sensitivity", None)
        p["key"] = _point_key(inner, p["dataset"])
        pdir = out / p["dir"]
        done = pdir / "point.json"
        if done.is_file() and json.loads(done.read_text()).get("key") == p["key"]:
            logger.info("point %d: config, dataset and code unchanged; reusing %s", p["index"], pdir)
            summaries[p["index"]] = {**json.loads(done.read_text())["summary"], "reused": True}
            continue
        todo.append(p)
        args.append((p["dataset"], inner, str(pdir), cfg.seed, 0, threads))
    logger.info("sensitivity: %d points (%d to run), %d %s worker(s)", len(points), len(todo), workers, sens.backend)
    from tqdm.auto import tqdm

    bar = tqdm(total=len(todo), desc="sensitivity points", disable=not progress)
    for j, res in _execute(args, sens.backend, min(workers, max(1, len(todo)))):
        p = todo[j]
        s = {**_summarise_point(p, res), "reused": False}
        (out / p["dir"] / "point.json").write_text(json.dumps({"key": p["key"], "summary": s}, indent=1))
        summaries[p["index"]] = s
        bar.update()
    bar.close()
    results = {"design": "points" if sens.points is not None else sens.design,
               "factors": [dataclasses.asdict(f) for f in sens.factors], "base_sim_config": cfg.data.sim_config,
               "base_sim_overrides": list(cfg.data.sim_overrides), "rows": [r.label for r in cfg.table1.rows],
               "backend": sens.backend, "workers": workers, "simulate_s": t_sim,
               "wall_s": time.perf_counter() - t_start, "points": [summaries[p["index"]] for p in points]}
    results["claims"] = [c["claim"] for c in results["points"][0]["claims"]]
    results["marginals"] = marginals(results)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "table.md").write_text(sensitivity_markdown(results))
    plot_verdicts(results, out / "verdicts.png")
    return results, out


def marginals(results: dict) -> list[dict]:
    """Per claim, factor and level: how many of the points at that level hold / do not hold / are inconclusive."""
    out = []
    for c, claim in enumerate(results["claims"]):
        for i, f in enumerate(results["factors"]):
            for k, level in enumerate(f["levels"]):
                verdicts = [p["claims"][c]["verdict"] for p in results["points"] if p["levels"][i] == k]
                out.append({"claim": c, "factor": f["label"], "level": level,
                            "counts": {v: verdicts.count(v) for v in VERDICT_COLOURS if verdicts.count(v)}})
    return out


def _fmt(row: dict | None, key: str) -> str:
    return "n/a" if row is None or row.get(key) is None else f"{row[key]:.2f}"


def sensitivity_markdown(results: dict) -> str:
    """The sensitivity table: one row per grid point (settings, mean / worst-5 % of the reported
    rows, the verdict of every claim), the claims' legend and the per-level verdict counts."""
    labels = [f["label"] for f in results["factors"]]
    claims = results["claims"]
    head = ["#", *labels, "test (contact)"]
    for r in REPORTED_ROWS:
        head += [f"{r} mean", f"{r} worst 5 %"]
    head += [f"C{c + 1}" for c in range(len(claims))]
    lines = [f"Table I at {len(results['points'])} twin settings ({results['design']} design; base "
             f"`{results['base_sim_config']}` {' '.join(results['base_sim_overrides'])}; rows: "
             f"{', '.join(results['rows'])}). Unidirectional Chamfer distance on each point's test split, mm; "
             "worst 5 % = mean of the worst 5 % of the test samples. Verdicts: 95 % bootstrap intervals "
             "(docs/evaluation.md).", "",
             "| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for p in results["points"]:
        cells = [str(p["index"]), *(f"{p['settings'][l]:g}" for l in labels), f"{p['n_test']} ({p['n_test_contact']})"]
        for r in REPORTED_ROWS:
            cells += [_fmt(p["rows"].get(r), "mean"), _fmt(p["rows"].get(r), "worst5_mean")]
        cells += [c["verdict"] for c in p["claims"]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Claims:", ""] + [f"- C{c + 1}: {text}" for c, text in enumerate(claims)]
    lines += ["", "Verdicts per factor level (points at that level: holds / does not hold / inconclusive):", "",
              "| claim | " + " | ".join(f"{f['label']} = {v:g}" for f in results["factors"] for v in f["levels"]) + " |",
              "|---|" + "---|" * sum(len(f["levels"]) for f in results["factors"])]
    for c in range(len(claims)):
        cells = [f"C{c + 1}"]
        for m in (m for m in results["marginals"] if m["claim"] == c):
            n = m["counts"]
            cells.append(f"{n.get('holds', 0)} / {n.get('does not hold', 0)} / {n.get('inconclusive', 0)}"
                         + (f" (+{n['not measurable']} n/m)" if n.get("not measurable") else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_verdicts(results: dict, path) -> None:
    """One panel per claim: the grid as a matrix of the first two factors' levels (when each pair
    occurs at most once, as in the L9 array; the other factors' levels are written in the cells),
    else a strip of the points; each cell coloured by the claim's verdict there."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    f = results["factors"]
    pts = results["points"]
    pairs = [tuple(p["levels"][:2]) for p in pts]
    matrix = len(f) >= 2 and len(set(pairs)) == len(pairs)
    shape = (len(f[0]["levels"]), len(f[1]["levels"])) if matrix else (1, len(pts))
    n = len(results["claims"])
    fig, axes = plt.subplots(1, n, figsize=(0.9 * shape[1] * n + 1.5, 0.9 * shape[0] + 2.2), squeeze=False)
    for c, ax in enumerate(axes[0]):
        img = np.full((*shape, 3), 0.96)  # cells outside the design: light grey
        for j, p in enumerate(pts):
            r, q = (p["levels"][0], p["levels"][1]) if matrix else (0, j)
            img[r, q] = matplotlib.colors.to_rgb(VERDICT_COLOURS[p["claims"][c]["verdict"]])
            rest = p["levels"][2:] if matrix else p["levels"]
            names = f[2:] if matrix else f
            ax.text(q, r, "\n".join(f"{g['label'][:4]} {g['levels'][k]:g}" for g, k in zip(names, rest)) or f"#{j}",
                    ha="center", va="center", fontsize=6)
        ax.imshow(img, origin="lower", aspect="equal")
        if matrix:
            ax.set_xticks(range(shape[1]), [f"{v:g}" for v in f[1]["levels"]])
            ax.set_yticks(range(shape[0]), [f"{v:g}" for v in f[0]["levels"]])
            ax.set_xlabel(f[1]["label"])
            ax.set_ylabel(f[0]["label"])
        else:
            ax.set_xticks(range(len(pts)), [str(p["index"]) for p in pts])
            ax.set_yticks([])
        ax.set_title(textwrap.fill(f"C{c + 1}: {results['claims'][c].split(' (')[0]}", 30), fontsize=8)
    handles = [Patch(facecolor=col, edgecolor="k", label=v) for v, col in VERDICT_COLOURS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle("Claims of Table I over the twin grid (C1..: table.md)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``python -m poe.experiments.sensitivity --config configs/twin_sensitivity.yaml [overrides]``."""
    import argparse
    import sys

    from . import InputError

    p = argparse.ArgumentParser(prog="python -m poe.experiments.sensitivity", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True)
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. sensitivity.workers=1")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    try:
        cfg, sens = load_sensitivity_config(args.config, args.overrides)
    except (OSError, ValueError) as exc:
        print("sensitivity: error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        _, out = run_sensitivity(cfg, sens, progress=not args.no_progress)
    except InputError as exc:
        print("sensitivity: error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    print((out / "table.md").read_text())
    print(f"results in {out}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
