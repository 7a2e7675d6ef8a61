"""The paper's experiments on a dataset (the twin by default): Table I and the ARAP lambda study.

Not part of the core: it depends on :mod:`poe.sim` (to make the default dataset) and on
:mod:`poe.models`. Used by ``poe-eval``.
"""

from .config import ARAPStudyConfig, DataSource, EvalConfig, Table1Config, TableRow

__all__ = ["ARAPStudyConfig", "DataSource", "EvalConfig", "Table1Config", "TableRow", "run"]


def run(cfg: EvalConfig, *, progress: bool = True):
    """Run the experiment of ``cfg``; returns ``(results dict, output directory)``."""
    from pathlib import Path

    from ..config import save_config
    from ..data import PoeDataset
    from .data_source import resolve_dataset

    out = Path(cfg.out_dir) / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    path = resolve_dataset(cfg.data, progress=progress)
    with PoeDataset(path) as ds:
        if cfg.split == "trajectory":
            from ..data import trajectory_split

            ds.split = trajectory_split(ds.trajectory, 0.2, cfg.seed)
        if cfg.task == "table1":
            from .table1 import run_table1

            return run_table1(ds, cfg.table1, out, seed=cfg.seed, split_name=cfg.split), out
        from .arap_study import run_arap_study

        return run_arap_study(ds, cfg.arap_study, out, progress=progress), out
