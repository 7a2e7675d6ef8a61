"""From the twin to a robot: robot-only training, zero-shot and fine-tuning (``task: transfer``).

Against each stand-in for a robot (a twin config such as ``configs/sim/robot_a.yaml``, or any
format-v1 recording), POE-M (``transfer.model``) is scored on the stand-in's test split for

- **robot-only** training on the first N robot samples, N in ``transfer.n_values``;
- **zero-shot** from each twin: the model trained on the twin's own training split, unchanged;
- **fine-tuned** from each twin at each N (``init.from_run`` = the twin's run, :mod:`poe.models.transfer`).

The twins: ``transfer.twins`` (default: the default twin and the domain-randomised one,
``configs/sim/randomized.yaml``) plus, per stand-in, the **calibrated** twin: ``poe-calibrate``
(:func:`poe.calibrate.calibrate`, ``transfer.calibration``) on the stand-in's recording, limited to
its first ``calibration.max_samples`` samples (whole trajectories from the start, all inside every
N's training samples), then simulated at the twin size.

The robot test split is the last whole trajectories holding at least ``transfer.n_test`` samples;
the training pool is every other sample in recording order and N samples are its first N (a lab
records them in that order). Robot-only and twin runs early-stop on the validation part of their
own training samples (``train.val_fraction``); fine-tuning runs choose their learning rate and
epochs by cross-validation over whole trajectories (``init.select: cv``, the default,
:mod:`poe.models.finetune_select`; the choice is in each row's ``fine_tune_choice``). Runs are trained (or reused: same config, dataset file
and training split, :func:`poe.experiments.table1.train_or_reuse`) in parallel through
:func:`poe.parallel.run_jobs` (``transfer.workers``, ``transfer.backend``: process or ray): first
the twin runs, then every robot-only and fine-tuning run. Scores, intervals, targets, the table
and the learning-curve figure: :mod:`.transfer_report`. docs/calibration.md ("Transfer").
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ..parallel import run_jobs
from .registry import InputError, Task, register

logger = logging.getLogger(__name__)

__all__ = ["StandIn", "TwinSource", "CalibrationStep", "TransferConfig", "robot_split", "run_transfer"]

OUTPUT_FILES = ("results.json", "table.md", "learning_curve.png")


@dataclass
class StandIn:
    """A robot: a twin config to simulate (``sim_config`` + ``robot_samples``) or a recording (``path``).

    ``calibrated_config`` (optional): a finished ``poe-calibrate`` output YAML to use instead of
    calibrating here; ``calibrated_data`` (optional): the calibrated twin's dataset file;
    ``calibrate: false``: no calibrated twin for this stand-in.
    """

    name: str
    sim_config: str | None = None
    path: str | None = None
    calibrated_config: str | None = None
    calibrated_data: str | None = None
    calibrate: bool = True

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"transfer.standins[].name: expected a folder name, got {self.name!r}")
        if (self.sim_config is None) == (self.path is None):
            raise ValueError(f"transfer.standins[{self.name}]: expected exactly one of sim_config and path")


@dataclass
class TwinSource:
    """A twin to start from: a twin config (``sim_config`` + ``transfer.twin_overrides``) or a file (``path``)."""

    name: str
    sim_config: str | None = None
    path: str | None = None

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name == "calibrated":
            raise ValueError(f"transfer.twins[].name: expected a folder name other than 'calibrated', got {self.name!r}")
        if (self.sim_config is None) == (self.path is None):
            raise ValueError(f"transfer.twins[{self.name}]: expected exactly one of sim_config and path")


def _default_twins() -> list[TwinSource]:
    return [TwinSource("default", "configs/sim/default.yaml"), TwinSource("randomized", "configs/sim/randomized.yaml")]


@dataclass
class CalibrationStep:
    """The calibrated twin of each stand-in: ``poe-calibrate`` with ``config`` + ``overrides``.

    ``max_samples`` caps the compared samples (whole trajectories from the recording's start; it
    must not exceed the smallest N, so the calibration sees only samples every N trains on).
    ``enabled: false`` leaves the calibrated twin out.
    """

    enabled: bool = True
    config: str = "configs/calibrate.yaml"
    overrides: list[str] = field(default_factory=lambda: ["optimiser.max_nfev=8", "bootstrap=20"])
    max_samples: int = 30


@dataclass
class TransferConfig:
    """The grid of ``task: transfer`` (docs/calibration.md, "Transfer").

    Attributes
    ----------
    standins : list of StandIn
    robot_samples : int
        Samples simulated for a twin stand-in (``n_samples``): at least max(n_values) + n_test.
    n_test : int
        The robot test split: the last whole trajectories with at least this many samples.
    n_values : list of int
        Robot training samples N.
    twins : list of TwinSource
    twin_overrides : list of str
        Dotted SimConfig overrides of every simulated twin (the calibrated one too), e.g. ``n_samples=600``.
    calibration : CalibrationStep
    model, train_overrides, finetune_overrides
        The run config (POE-M, ``configs/poem.yaml``), overrides of every run, and of the
        fine-tuning runs only (e.g. ``init.freeze=hidden``).
    n_points : int or None
        Predictions rendered as this many points before scoring (as Table I).
    floors : bool
        Score the true shape in the model's representation (the floor) on each stand-in.
    bootstrap_resamples : int
    sim_workers : int or None
        Simulation / calibration worker processes.
    workers : int
        Training runs in parallel; ``backend``: ``process`` or ``ray``.
    """

    standins: list[StandIn] = field(default_factory=lambda: [StandIn("robot_a", "configs/sim/robot_a.yaml"),
                                                             StandIn("robot_b", "configs/sim/robot_b.yaml")])
    robot_samples: int = 1300
    n_test: int = 300
    n_values: list[int] = field(default_factory=lambda: [50, 100, 300, 1000])
    twins: list[TwinSource] = field(default_factory=_default_twins)
    twin_overrides: list[str] = field(default_factory=list)
    calibration: CalibrationStep = field(default_factory=CalibrationStep)
    model: str = "configs/poem.yaml"
    train_overrides: list[str] = field(default_factory=list)
    finetune_overrides: list[str] = field(default_factory=list)
    n_points: int | None = 6000
    floors: bool = True
    bootstrap_resamples: int = 10_000
    sim_workers: int | None = 1
    workers: int = 1
    backend: Literal["process", "ray"] = "process"

    def __post_init__(self) -> None:
        if not self.standins:
            raise ValueError("transfer.standins: expected at least one stand-in")
        names = [s.name for s in self.standins]
        if len(set(names)) != len(names):
            raise ValueError(f"transfer.standins: names must be unique, got {names}")
        if not self.n_values or any(isinstance(n, bool) or int(n) < 2 for n in self.n_values):
            raise ValueError(f"transfer.n_values: expected robot sample counts >= 2, got {self.n_values}")
        self.n_values = sorted(int(n) for n in set(self.n_values))
        if self.n_test < 1:
            raise ValueError(f"transfer.n_test: expected >= 1, got {self.n_test}")
        if self.robot_samples < max(self.n_values) + self.n_test:
            raise ValueError(f"transfer.robot_samples: expected at least max(n_values) + n_test = "
                             f"{max(self.n_values) + self.n_test}, got {self.robot_samples}")
        twins = [t.name for t in self.twins]
        if len(set(twins)) != len(twins):
            raise ValueError(f"transfer.twins: names must be unique, got {twins}")
        if self.calibration.enabled and self.calibration.max_samples > min(self.n_values):
            raise ValueError(f"transfer.calibration.max_samples: {self.calibration.max_samples} exceeds the smallest "
                             f"N ({min(self.n_values)}): the calibration would see samples a run at that N does not")
        if isinstance(self.workers, bool) or self.workers < 1:
            raise ValueError(f"transfer.workers: expected an int >= 1, got {self.workers!r}")


def robot_split(trajectory, n_test: int, pool_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(pool, test)`` sample indices of a robot recording with per-sample ``trajectory`` (n,).

    ``test``: the last whole trajectories (in order of first appearance) with at least ``n_test``
    samples; ``pool``: every other sample in recording order (its first N train a run at N).
    """
    traj = np.asarray(trajectory)
    order = list(dict.fromkeys(traj.tolist()))
    test_traj, count = [], 0
    for t in reversed(order):
        if count >= n_test:
            break
        test_traj.append(t)
        count += int(np.sum(traj == t))
    is_test = np.isin(traj, test_traj)
    pool, test = np.flatnonzero(~is_test), np.flatnonzero(is_test)
    if pool_size is not None and len(pool) < pool_size:
        raise ValueError(f"robot recording: {len(pool)} samples outside the test trajectories, fewer than "
                         f"max(n_values) = {pool_size}")
    return pool.astype(np.int64), test.astype(np.int64)


# -- datasets ----------------------------------------------------------------------------------
def _resolve(sim_config: str | None, path: str | None, overrides, workers, progress: bool) -> Path:
    from .config import DataSource
    from .data_source import resolve_dataset

    try:
        return resolve_dataset(DataSource(path=path, sim_config=sim_config or "", sim_overrides=list(overrides),
                                          workers=workers), progress=progress)
    except (OSError, ValueError) as exc:
        raise InputError(f"transfer: {path or sim_config}: {exc}") from exc


def _calibrated_twin(cfg, standin: StandIn, robot: Path, out: Path, progress: bool) -> tuple[Path, dict]:
    """The calibrated twin's dataset of ``standin`` and the calibration's summary (calibrating here,
    or reusing a finished calibration of the same recording and settings)."""
    from ..calibrate import CalibrateConfig, calibrate
    from ..config import config_hash, load_config
    from ..sim import SimConfig, simulate
    from .cache import file_sha256

    tr, step = cfg.transfer, cfg.transfer.calibration
    info: dict = {"max_samples": step.max_samples, "overrides": list(step.overrides), "config": step.config}
    yaml_path = Path(standin.calibrated_config) if standin.calibrated_config else None
    if yaml_path is None:
        workers = [] if tr.sim_workers is None else [f"workers={tr.sim_workers}"]
        ccfg = load_config(CalibrateConfig, step.config, [*workers, *step.overrides, f"max_samples={step.max_samples}"])
        cal_dir = out / standin.name / "calibration"
        stamp = {"config": config_hash(ccfg, length=64), "recording": file_sha256(robot)}
        done = cal_dir / "stamp.json"
        if not (done.is_file() and json.loads(done.read_text()) == stamp and (cal_dir / f"{ccfg.name}.yaml").is_file()):
            tic = time.perf_counter()
            calibrate(ccfg, robot, cal_dir, progress=progress)
            done.write_text(json.dumps(stamp))
            info["wall_s"] = round(time.perf_counter() - tic, 1)
        yaml_path = cal_dir / f"{ccfg.name}.yaml"
        results = json.loads((cal_dir / "results.json").read_text()) if (cal_dir / "results.json").is_file() else {}
        info["estimates"] = {p["name"]: p["estimate"] for p in results.get("parameters", [])}
        info["timing"] = results.get("timing")
    info["calibrated_config"] = str(yaml_path)
    if standin.calibrated_data:
        return Path(standin.calibrated_data), info
    sim_cfg = load_config(SimConfig, yaml_path, list(tr.twin_overrides))
    return Path(simulate(sim_cfg, workers=tr.sim_workers, progress=progress)), info


# -- jobs --------------------------------------------------------------------------------------
def _score(model, path: str, test, n_points) -> list[float]:
    """Per-sample unidirectional Chamfer (mm) of ``model`` on samples ``test`` of the file at ``path``."""
    from ..data import PoeDataset
    from ..eval import evaluate_predictions
    from .representation import predict_points

    with PoeDataset(path) as ds:
        values = evaluate_predictions(ds.clouds(test), predict_points(model, ds, test, n_points))
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{path}: non-finite Chamfer distances")
    return [float(v) for v in values]


def _checkpoint_sha(run_dir) -> str | None:
    from .cache import file_sha256

    path = Path(run_dir) / "checkpoint.pt"
    return file_sha256(path) if path.is_file() else None


def _cached_score(model, model_sha, run_dir: Path, name: str, path: str, test, n_points) -> list[float]:
    """The scores of ``model`` (the run in ``run_dir``) on stand-in ``name``: the stored ones when the
    checkpoint, the file and the test indices are the same, computed (and stored) otherwise."""
    import hashlib

    from ..data import PoeDataset

    with PoeDataset(path) as ds:
        created = ds.created
    key = {"checkpoint": model_sha, "data": str(path), "created": created, "n_points": n_points,
           "test": hashlib.sha256(np.asarray(test, np.int64).tobytes()).hexdigest()}
    store = run_dir / f"scores_{name}.json"
    if store.is_file():
        stored = json.loads(store.read_text())
        if stored.get("key") == key:
            return stored["values"]
    values = _score(model, path, np.asarray(test, np.int64), n_points)
    store.write_text(json.dumps({"key": key, "values": values}))
    return values


def train_job(job: dict) -> dict:
    """One run: train (or reuse) on ``job["data"]`` with ``job["split"]`` (None: the file's stored
    split), then score on every ``job["score"]`` ``{standin: (path, test indices)}`` (scores of an
    unchanged checkpoint on the same test samples are reused). A fine-tuning run whose source run
    changed (``job["source"]``: its checkpoint's sha256) is trained again."""
    from ..data import PoeDataset
    from .config import TableRow
    from .table1 import train_or_reuse

    tic = time.perf_counter()
    run_dir = Path(job["run_dir"])
    source = _checkpoint_sha(job["source"]) if job.get("source") else None
    src_file = run_dir / "source.json"
    if source is not None and (not src_file.is_file() or json.loads(src_file.read_text()).get("sha256") != source):
        (run_dir / "summary.json").unlink(missing_ok=True)   # trained from another source: retrain
    row = TableRow(job["label"], job["model"], overrides=list(job["overrides"]))
    with PoeDataset(job["data"]) as ds:
        if job["split"] is not None:
            ds.split = {"train": np.asarray(job["split"][0], np.int64), "test": np.asarray(job["split"][1], np.int64)}
        model, summary, reused = train_or_reuse(row, [], ds, run_dir, progress=False)
    if source is not None:
        src_file.write_text(json.dumps({"run": str(job["source"]), "sha256": source}))
    t_train = time.perf_counter() - tic
    sha = _checkpoint_sha(run_dir)
    scores = {name: _cached_score(model, sha, run_dir, name, path, test, job["n_points"])
              for name, (path, test) in job["score"].items()}
    keep = ("n_fit", "n_val", "epochs", "best_epoch", "stopped", "train_seconds", "init_from_run", "init_freeze")
    kept = {k: summary.get(k) for k in keep}
    if summary.get("cv"):   # init.select=cv (poe.models.finetune_select): what the folds chose
        kept["fine_tune_choice"] = {k: summary["cv"].get(k) for k in ("folds", "rule", "lr", "epochs", "held_out_loss",
                                                                      "start_loss")}
    return {"label": job["label"], "run_dir": job["run_dir"], "reused": reused, "scores": scores,
            "summary": kept, "train_wall_s": round(t_train, 2),
            "wall_s": round(time.perf_counter() - tic, 2)}


def _jobs(cfg, robots: dict, twins: dict, out: Path) -> tuple[list[dict], list[dict]]:
    """(twin runs, robot runs): the job dicts of :func:`train_job`."""
    tr = cfg.transfer
    base = {"model": tr.model, "n_points": tr.n_points}
    scored = {name: (str(r["path"]), r["test"].tolist()) for name, r in robots.items()}
    sources = []
    for tname, t in twins.items():
        targets = {n: scored[n] for n in t["standins"]}
        sources.append({**base, "label": f"twin {tname}", "data": str(t["path"]), "split": None,
                        "overrides": list(tr.train_overrides), "run_dir": str(out / "models" / f"twin_{tname}"),
                        "score": targets, "start": t["label"], "n": None})
    runs = []
    for name, r in robots.items():
        for n in tr.n_values:
            split = (r["pool"][:n].tolist(), r["test"].tolist())
            one = {**base, "data": str(r["path"]), "split": split, "score": {name: scored[name]}, "n": n}
            runs.append({**one, "label": f"{name} robot-only N={n}", "start": "robot-only",
                         "overrides": list(tr.train_overrides), "run_dir": str(out / "models" / f"{name}_robot_n{n}")})
            for tname, t in twins.items():
                if name not in t["standins"]:
                    continue
                src = out / "models" / f"twin_{tname}"
                runs.append({**one, "label": f"{name} {t['label']} + fine-tuning N={n}", "start": t["label"],
                             "source": str(src),
                             "overrides": [*tr.train_overrides, *tr.finetune_overrides, f"init.from_run={src}"],
                             "run_dir": str(out / "models" / f"{name}_{tname}_ft_n{n}")})
    return sources, runs


def _run_all(jobs: list[dict], tr, progress: bool) -> list[dict]:
    from tqdm.auto import tqdm

    results: list = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc="transfer runs", disable=not progress, leave=False)
    for k, res in run_jobs(train_job, [(j,) for j in jobs], backend=tr.backend, workers=tr.workers, threads=1,
                           purpose="the transfer grid on a Ray cluster"):
        results[k] = res
        logger.info("%s: %s in %.0f s", res["label"], "reused" if res["reused"] else "trained", res["wall_s"])
        bar.update(1)
    bar.close()
    return results


def _prepare(cfg, out: Path, progress: bool) -> tuple[dict, dict, dict]:
    """Robot recordings (path, pool, test), twins (path, label, stand-ins scored) and calibrations."""
    from ..data import PoeDataset

    tr = cfg.transfer
    robots, calibrations = {}, {}
    for s in tr.standins:
        path = _resolve(s.sim_config, s.path, [f"n_samples={tr.robot_samples}"] if s.sim_config else [],
                        tr.sim_workers, progress)
        with PoeDataset(path) as ds:
            pool, test = robot_split(ds.trajectory, tr.n_test, max(tr.n_values))
        robots[s.name] = {"path": path, "pool": pool, "test": test}
    twins = {t.name: {"path": _resolve(t.sim_config, t.path, tr.twin_overrides if t.sim_config else [],
                                       tr.sim_workers, progress), "label": t.name, "standins": list(robots)}
             for t in tr.twins}
    if tr.calibration.enabled:
        for s in (s for s in tr.standins if s.calibrate):
            path, info = _calibrated_twin(cfg, s, robots[s.name]["path"], out, progress)
            twins[f"calibrated_{s.name}"] = {"path": path, "label": "calibrated", "standins": [s.name]}
            calibrations[s.name] = info
    return robots, twins, calibrations


def run_transfer(cfg, out: Path, *, progress: bool = True) -> dict:
    """The whole grid of ``cfg.transfer`` into ``out``; returns the results (:mod:`.transfer_report`)."""
    from .transfer_report import report

    tic = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    robots, twins, calibrations = _prepare(cfg, out, progress)
    t_data = time.perf_counter() - tic
    sources, runs = _jobs(cfg, robots, twins, out)
    done = _run_all(sources, cfg.transfer, progress)
    done += _run_all(runs, cfg.transfer, progress)
    jobs = sources + runs
    timing = {"data_and_calibration_s": round(t_data, 1), "total_s": round(time.perf_counter() - tic, 1)}
    return report(cfg, out, robots, twins, calibrations, jobs, done, timing)


def _run_task(cfg, ds, out: Path, progress: bool) -> dict:
    return run_transfer(cfg, out, progress=progress)


def _check(cfg) -> None:
    from ..config import load_config
    from ..models.config import RunConfig

    try:
        rc = load_config(RunConfig, cfg.transfer.model, [*cfg.transfer.train_overrides, *cfg.transfer.finetune_overrides])
    except (OSError, ValueError) as exc:
        raise InputError(f"transfer.model: {exc}") from exc
    if rc.model not in ("poem", "deepsoro"):
        raise InputError(f"transfer.model: fine-tuning needs a POE-M or POE-DeepSoRo config, got model {rc.model!r}")


TASK = register(Task("transfer", {"transfer": TransferConfig}, _run_task, OUTPUT_FILES,
                     "Robot-only, zero-shot and fine-tuned POE-M against stand-ins for a robot (learning curve)",
                     opens_dataset=False, cached=False, check=_check))
