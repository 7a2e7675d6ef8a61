"""Table I over split seeds x training seeds: independent runs, aggregated per row and per claim."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from poe.cli import evaluate
from poe.experiments.seeds import aggregate

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, finger):
    from tests.conftest import make_synthetic_dataset

    path = tmp_path_factory.mktemp("seeds") / "synthetic.h5"
    make_synthetic_dataset(path, finger, n=30)
    return path


def _config(tmp_path, tiny, backend="process", workers=1) -> Path:
    cfg = yaml.safe_load((REPO / "configs/table1_seeds.yaml").read_text())
    cfg["data"] = {"path": str(tiny)}
    cfg["out_dir"] = str(tmp_path / "runs")
    cfg["seeds"] = {"split_seeds": [0, 1], "train_seeds": [0, 3], "backend": backend, "workers": workers}
    cfg["table1"]["rows"] = [{**r, "config": str(REPO / r["config"])} for r in cfg["table1"]["rows"][:2]]  # the KNNs
    cfg["table1"]["bootstrap_resamples"] = 200
    cfg["table1"]["floors"] = False                        # floors: test_pipeline.py and test_representation.py
    path = tmp_path / "seeds.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _check(tmp_path, tiny):
    out = tmp_path / "runs" / "table1_seeds"
    res = json.loads((out / "results.json").read_text())
    assert res["n_runs"] == 4
    assert [(r["split_seed"], r["train_seed"]) for r in res["runs"]] == [(0, 0), (0, 3), (1, 0), (1, 3)]
    runs = [json.loads((out / f"split{s}_train{t}" / "results.json").read_text()) for s in (0, 1) for t in (0, 3)]
    from poe.data import PoeDataset, split_indices

    with PoeDataset(tiny) as ds:
        for r in runs:                                       # each run on its own seeded split
            assert r["test_indices"] == split_indices(len(ds), 0.2, r["split_seed"])["test"].tolist()
    assert runs[0]["test_indices"] != runs[2]["test_indices"]
    for k, row in enumerate(res["rows"]):                   # mean and std across runs, recomputed
        means = [r["rows"][k]["mean"] for r in runs]
        assert row["mean"]["mean"] == pytest.approx(np.mean(means))
        assert row["mean"]["std"] == pytest.approx(np.std(means, ddof=1))
        assert row["floor_mean"] is None and row["max"]["values"] == [r["rows"][k]["max"] for r in runs]
    for k, claim in enumerate(res["claims"]):
        verdicts = [r["claims"][k]["verdict"] for r in runs]
        assert sum(claim["counts"].values()) == 4
        assert all(claim["counts"].get(v, 0) == verdicts.count(v) for v in set(verdicts))
    md = (out / "table.md").read_text()
    assert "| Position-KNN | servo positions |" in md and "±" in md and "holds" in md


def test_seeds_serial(tiny, tmp_path):
    assert evaluate.main(["--config", str(_config(tmp_path, tiny)), "--no-progress"]) == 0
    _check(tmp_path, tiny)


@pytest.mark.slow
def test_seeds_process_backend(tiny, tmp_path):
    assert evaluate.main(["--config", str(_config(tmp_path, tiny, "process", 2)), "--no-progress"]) == 0
    _check(tmp_path, tiny)


def test_aggregate_counts_verdicts():
    def run(mean, verdict):
        return {"split_seed": 0, "train_seed": 0, "n_test": 3, "rows": [{"label": "A", "input": "x", "mean": mean,
                "max": 2 * mean, "worst5_mean": mean, "median": mean, "floor_mean": None}],
                "claims": [{"claim": "c", "verdict": verdict, "difference": -1.0, "ci95": [-2.0, -0.5]}]}

    res = aggregate([run(1.0, "holds"), run(2.0, "holds"), run(4.0, "inconclusive")])
    assert res["rows"][0]["mean"]["mean"] == pytest.approx(7 / 3)
    assert res["rows"][0]["mean"]["std"] == pytest.approx(np.std([1.0, 2.0, 4.0], ddof=1))
    assert res["rows"][0]["floor_mean"] is None
    assert res["claims"][0]["counts"] == {"holds": 2, "does not hold": 0, "inconclusive": 1}
    with pytest.raises(ValueError, match="at least one Table I run"):
        aggregate([])


@pytest.mark.slow  # starting a local Ray takes 20-60 s on 2 cores
def test_ray_backend_gives_the_serial_results(tiny, tmp_path):
    ray = pytest.importorskip("ray")
    serial, remote = tmp_path / "serial", tmp_path / "ray"
    serial.mkdir()
    remote.mkdir()
    assert evaluate.main(["--config", str(_config(serial, tiny)), "--no-progress"]) == 0
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert evaluate.main(["--config", str(_config(remote, tiny, "ray", 2)), "--no-progress"]) == 0
    finally:
        ray.shutdown()
    _check(remote, tiny)
    for run in ("split0_train0", "split1_train3"):
        a, b = (json.loads((d / "runs" / "table1_seeds" / run / "results.json").read_text()) for d in (serial, remote))
        assert a["per_sample"] == b["per_sample"] and a["claims"] == b["claims"]
