"""The paper's experiments on a dataset (the twin by default): Table I, the ARAP lambda study,
and Table I over seeds.

Not part of the core: it depends on :mod:`poe.sim` (to make the default dataset) and on
:mod:`poe.models`. Used by ``poe-eval``.
"""

from .config import ARAPStudyConfig, DataSource, EvalConfig, SeedsConfig, Table1Config, TableRow

__all__ = ["ARAPStudyConfig", "DataSource", "EvalConfig", "InputError", "SeedsConfig", "Table1Config", "TableRow",
           "run"]

#: Files a finished run of each task has (a cached run missing one is recomputed).
OUTPUT_FILES = {"table1": ("results.json", "table.md", "table.tex", "boxplot.png"),
                "arap_study": ("results.json", "table.md", "error_vs_lambda.png", "error_vs_iteration.png"),
                "table1_seeds": ("results.json", "table.md")}


class InputError(ValueError):
    """The experiment's inputs (dataset, config) are unusable; raised before anything is written."""


def _open_dataset(cfg: EvalConfig, progress: bool):
    """Resolve and open the dataset, validating it and what the task needs from it."""
    from ..data import PoeDataset
    from .data_source import resolve_dataset

    where = "data.path" if cfg.data.path else f"data.sim_config ({cfg.data.sim_config})"
    try:
        path = resolve_dataset(cfg.data, progress=progress)
        ds = PoeDataset(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"{where}: {exc}") from exc
    try:
        if cfg.task == "arap_study" and not ds.has_mesh:
            raise InputError(f"{ds.path}: the ARAP study needs ground-truth meshes ('samples/mesh_vertices'), "
                             "which only simulated datasets have")
        if cfg.split == "trajectory":
            from ..data import trajectory_split

            ds.split = trajectory_split(ds.trajectory, 0.2, cfg.seed)
        if cfg.task != "arap_study" and (len(ds.split["test"]) == 0 or len(ds.split["train"]) < 2):
            raise InputError(f"{ds.path}: {len(ds)} samples are too few for a train/test split "
                             f"({len(ds.split['train'])} train, {len(ds.split['test'])} test)")
    except Exception:
        ds.close()
        raise
    return path, ds


def run(cfg: EvalConfig, *, progress: bool = True):
    """Run the experiment of ``cfg``; returns ``(results dict, output directory)``.

    The dataset is resolved and validated first (:class:`InputError` otherwise) and only then
    is ``out_dir/name`` created. A finished run whose cache key (:mod:`.cache`: config, dataset
    content, poe source) matches is returned as stored, without recomputing.
    """
    from pathlib import Path

    from ..config import save_config
    from .cache import cached_results, key_parts, store_key

    out = Path(cfg.out_dir) / cfg.name
    path, ds = _open_dataset(cfg, progress)
    with ds:
        try:
            parts = key_parts(cfg, path, out)
        except (OSError, ValueError) as exc:  # e.g. a row's training config that does not load
            raise InputError(f"table1.rows: {exc}") from exc
        hit = cached_results(out, parts, OUTPUT_FILES[cfg.task])
        if hit is not None:
            import logging

            logging.getLogger(__name__).info("%s: config, dataset and code unchanged; reusing %s", cfg.name, out)
            return hit, out
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.yaml")
        if cfg.task == "table1":
            from .table1 import run_table1

            results = run_table1(ds, cfg.table1, out, seed=cfg.seed, split_name=cfg.split)
        elif cfg.task == "arap_study":
            from .arap_study import run_arap_study

            results = run_arap_study(ds, cfg.arap_study, out, progress=progress)
        else:
            from .seeds import run_seeds

            results = run_seeds(cfg, path, out, progress=progress)
        if cfg.task == "table1":  # the model runs as they are now (trained by this run if they were not)
            parts["rows"] = key_parts(cfg, path, out)["rows"]
        store_key(out, results, parts)
    return results, out
