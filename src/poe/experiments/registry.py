"""The task registry of ``poe-eval``: one config envelope, one table of tasks.

Every experiment config has the same envelope (:class:`ExperimentConfig`: ``task``, ``name``,
``out_dir``, ``seed``, ``split``, ``data``) plus the sections of its task, chosen by ``task:``.
A task is a :class:`Task`: its sections (name -> config dataclass), its
``run(cfg, dataset, out_dir, progress) -> results dict`` and the files a finished run has.
``poe-eval`` (:func:`poe.experiments.runner.run`) resolves the dataset, the cache, logging and
errors once for all of them.

Adding a task: a module that defines its config class and ``run`` and calls
:func:`register` at import, plus one line in :data:`TASK_MODULES` (docs/experiments.md).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from .config import DataSource

__all__ = ["ExperimentConfig", "InputError", "Task", "TASK_MODULES", "config_class", "get_task", "load_experiment",
           "register", "tasks"]

#: Built-in tasks: name -> the module that registers it (imported when the task is first asked for).
TASK_MODULES = {
    "table1": "poe.experiments.table1",
    "arap_study": "poe.experiments.arap_study",
    "table1_seeds": "poe.experiments.seeds",
    "beyond": "poe.experiments.beyond",
    "contact_table": "poe.experiments.contact_table",
    "twin_sensitivity": "poe.experiments.sensitivity",
    "high_rate": "poe.experiments.high_rate",
    "gripper_table": "poe.experiments.gripper_table",
    "transfer": "poe.experiments.transfer",
}

_TASKS: dict[str, Task] = {}


class InputError(ValueError):
    """The experiment's inputs (dataset, config) are unusable; raised before anything is written."""


@dataclass
class ExperimentConfig:
    """The envelope every ``poe-eval`` config shares (its task's sections are added by :func:`config_class`).

    Attributes
    ----------
    task : str
        A registered task (``poe-eval --list``).
    name : str
        Output folder name under ``out_dir``.
    out_dir : str
        Where runs and results go (``runs/``).
    seed : int
    split : {"stored", "trajectory"}
        ``stored``: the dataset's own 80:20 split, random over samples as in the paper.
        ``trajectory``: whole trajectories go to the test part (``poe.data.trajectory_split``,
        20 %, seeded by ``seed``).
    data : DataSource
    """

    task: str = "table1"
    name: str = "table1"
    out_dir: str = "runs"
    seed: int = 0
    split: Literal["stored", "trajectory"] = "stored"
    data: DataSource = field(default_factory=DataSource)

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"name: expected a folder name without '/', got {self.name!r}")
        if self.task not in TASK_MODULES and self.task not in _TASKS:
            raise ValueError(f"task: expected one of {sorted(set(TASK_MODULES) | set(_TASKS))}, got {self.task!r}")


@dataclass(frozen=True)
class Task:
    """A registered experiment.

    Attributes
    ----------
    name : str
        The value of ``task:``.
    sections : dict of str -> dataclass type
        The config sections the task reads (``{"table1": Table1Config}``).
    run : callable
        ``run(cfg, dataset, out_dir, progress) -> dict``: ``cfg`` the task's config (envelope +
        sections), ``dataset`` the opened :class:`poe.data.PoeDataset` with the envelope's split
        applied (``None`` when ``opens_dataset`` is false: the task resolves ``cfg.data`` itself),
        ``out_dir`` the created output folder; returns the results written to ``results.json``.
    outputs : tuple of str
        Files of a finished run (a cached run missing one is recomputed).
    summary : str
        One line for ``poe-eval --list``.
    opens_dataset, needs_mesh, needs_split : bool
        The runner opens ``cfg.data``; refuses datasets without ground-truth meshes; refuses
        splits with no test sample or fewer than 2 training samples.
    cached : bool
        A finished run with the same config, dataset content and poe source is reused.
    check : callable or None
        ``check(cfg)``: validates the config before anything is written (raises :class:`InputError`).
    """

    name: str
    sections: dict[str, type]
    run: Callable[..., dict]
    outputs: tuple[str, ...]
    summary: str
    opens_dataset: bool = True
    needs_mesh: bool = False
    needs_split: bool = True
    cached: bool = True
    check: Callable[[Any], None] | None = None


def register(task: Task) -> Task:
    """Add ``task`` to the registry (a module calls this at import); returns it."""
    if not isinstance(task, Task):
        raise TypeError(f"task: expected a poe.experiments.Task, got {type(task).__name__}")
    _TASKS[task.name] = task
    config_class.cache_clear()
    return task


def get_task(name: str) -> Task:
    """The registered task ``name`` (importing its module first); ``ValueError`` naming the known tasks."""
    if name not in _TASKS and name in TASK_MODULES:
        importlib.import_module(TASK_MODULES[name])
    if name not in _TASKS:
        raise ValueError(f"task: expected one of {sorted(set(TASK_MODULES) | set(_TASKS))}, got {name!r}")
    return _TASKS[name]


def tasks() -> dict[str, Task]:
    """Every task, built-in and registered, by name (importing the built-in modules)."""
    for name in TASK_MODULES:
        get_task(name)
    return dict(sorted(_TASKS.items()))


@functools.lru_cache(maxsize=None)
def config_class(name: str) -> type:
    """The config dataclass of task ``name``: :class:`ExperimentConfig` plus the task's sections
    (each defaulting to its dataclass's defaults); ``task`` and ``name`` default to the task's name."""
    task = get_task(name)
    fields: list[Any] = [("task", str, field(default=name)), ("name", str, field(default=name))]
    fields += [(key, cls, field(default_factory=cls)) for key, cls in task.sections.items()]
    cls_name = "".join(p.capitalize() for p in name.split("_")) + "ExperimentConfig"
    cls = dataclasses.make_dataclass(cls_name, fields, bases=(ExperimentConfig,))
    cls.__module__ = __name__
    cls.__doc__ = f"The config of ``task: {name}`` (:class:`ExperimentConfig` + {', '.join(task.sections)})."
    globals()[cls_name] = cls  # picklable by name for worker processes
    return cls


def _task_of(path, overrides) -> str:
    from ..config import parse_overrides, peek_key

    task = None
    for key, value in parse_overrides(list(overrides)):
        if key == ["task"]:
            task = value
    if task is None:  # a missing or unreadable file: load_config says why
        task = peek_key(path, "task") or "table1"
    return str(task)


def load_experiment(path, overrides=()) -> Any:
    """The typed config of an experiment YAML plus dotted overrides (its class chosen by ``task:``).

    Raises ``OSError`` for a missing file and ``ValueError`` for an unknown task, key or value.
    """
    from ..config import load_config

    return load_config(config_class(_task_of(path, overrides)), path, list(overrides))
