"""``table1.workers``: POE-M's rows (``train.threads: 1``) are trained and scored in worker processes
beside the others. That the numbers stay the same is tests/experiments/test_golden.py's Table I
check: it runs configs/table1.yaml (``workers: 2``) against numbers recorded with every row in turn
in one process (golden.json, record.py with ``table1.workers=1``)."""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest

from poe.experiments.config import Table1Config
from poe.experiments.registry import load_experiment
from poe.experiments.table1 import _start_workers

REPO = Path(__file__).resolve().parents[2]


def test_workers_is_validated():
    with pytest.raises(ValueError, match=r"table1.workers must be an int >= 1, got 0"):
        Table1Config(workers=0)
    with pytest.raises(ValueError, match=r"table1.workers must be an int >= 1, got True"):
        Table1Config(workers=True)


class _Pool:
    def __init__(self):
        self.jobs = []

    def submit(self, fn, *args):
        self.jobs.append(args)
        return types.SimpleNamespace(result=lambda: None)


def test_workers_take_the_one_thread_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = load_experiment(str(REPO / "configs/table1.yaml"), [f"out_dir={tmp_path}"])
    assert cfg.table1.workers == 2
    ds = types.SimpleNamespace(path=tmp_path / "d.h5", split={"train": np.arange(4), "test": np.arange(4, 6)})
    pool = _Pool()
    futures = _start_workers(pool, cfg.table1, ds, tmp_path, 0, [1])
    assert sorted(futures) == ["POE-M", "POE-M -mic1", "POE-M -mic6"]  # train.threads: 1 in their configs
    assert [a[3] for a in pool.jobs] == [ds.split] * 3 and all(a[2] == str(ds.path) for a in pool.jobs)
    assert all(a[1] is cfg.table1 and a[5:] == (0, [1]) for a in pool.jobs)
    assert {Path(a[4]).name for a in pool.jobs} == {"poe_m", "poe_m_mic1", "poe_m_mic6"}
