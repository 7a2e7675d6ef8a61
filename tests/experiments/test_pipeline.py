"""The main job end to end on a tiny twin dataset: every Table I row and the ARAP study."""

import json
from pathlib import Path

import numpy as np
import pytest

from poe.cli import evaluate

REPO = Path(__file__).resolve().parents[2]
FAST = ["train.epochs=2", "train.max_minutes=0", "deepsoro.prototype_points=128", "deepsoro.target_points=128",
        "poem.eval_anchors=2", "poem.anchor_iters=10", "poem.max_iters=5", "poem.surface_points=1000"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from poe.sim.testing import tiny_dataset

    return tiny_dataset(tmp_path_factory.mktemp("tiny"))


def test_table1_every_row_finite_and_files_written(tiny, tmp_path, capsys):
    overrides = [f"data.path={tiny}", f"out_dir={tmp_path}", "table1.figure_samples=2",
                 "table1.train_overrides=[" + ", ".join(FAST) + "]"]
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *overrides]) == 0
    out = tmp_path / "table1"
    results = json.loads((out / "results.json").read_text())
    labels = [r["label"] for r in results["rows"]]
    assert labels == ["Position-KNN", "POE-KNN", "POE-DeepSoRo", "POE-M -mic1", "POE-M -mic6", "POE-M"]
    for row in results["rows"]:
        for key in ("mean", "max", "median", "q1", "q3"):
            assert np.isfinite(row[key]), (row["label"], key)
        assert row["q1"] <= row["median"] <= row["q3"] <= row["max"]
        per = np.asarray(results["per_sample"][row["label"]])
        assert len(per) == results["n_test"] and per.mean() == pytest.approx(row["mean"])
    for name in ("table.md", "table.tex", "boxplot.png", "config.yaml", "predictions_poe_m.png",
                 "predictions_position_knn.png"):
        assert (out / name).is_file(), name
    assert (out / "models" / "poe_m" / "checkpoint.pt").is_file()
    results = json.loads((out / "results.json").read_text())
    printed = capsys.readouterr().out
    assert "| POE-M | audio (all mics) |" in printed and "paper mean (real)" in printed
    for row in results["rows"]:                 # floors: every row's output rendered as the same 6,000 points
        assert row["floor_mean"] is not None and 0 < row["floor_mean"] < row["mean"] + 5
        floors = results["per_sample_floor"][row["label"]]
        assert len(floors) == results["n_test"] and np.mean(floors) == pytest.approx(row["floor_mean"])
    assert results["n_points"] == 6000
    for claim in results["claims"]:
        assert claim["verdict"] in ("holds", "does not hold", "inconclusive", "not enough data", "not measurable")
        if claim["verdict"] != "not measurable":
            lo, hi = claim["ci95"]
            assert lo <= hi and claim["statistic"] in ("mean", "worst5_mean")
    assert "| floor |" in printed and "95 % paired bootstrap" in printed
    # a second run with nothing changed is the stored result (cache key: config, dataset, code)
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *overrides]) == 0
    cached = json.loads((out / "results.json").read_text())
    assert cached == results | {"cache_key": cached["cache_key"]} and results.get("cache_key") == cached["cache_key"]
    # a changed config recomputes, reusing every finished model run
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *overrides,
                          "table1.bootstrap_resamples=500"]) == 0
    again = json.loads((out / "results.json").read_text())
    assert all(r["reused"] for r in again["rows"]) and again["cache_key"] != cached["cache_key"]
    assert [r["mean"] for r in again["rows"]] == pytest.approx([r["mean"] for r in results["rows"]])
    # the dataset written again at the same path (as after the twin's code changed) retrains every row
    import h5py

    with h5py.File(tiny, "a") as f:
        written = f.attrs["created"]
        f.attrs["created"] = "2000-01-01T00:00:00+00:00"
    try:
        assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *overrides,
                              "table1.bootstrap_resamples=400"]) == 0
        rewritten = json.loads((out / "results.json").read_text())
        assert not any(r["reused"] for r in rewritten["rows"])
    finally:
        with h5py.File(tiny, "a") as f:
            f.attrs["created"] = written
    # a split by trajectory retrains (the training split changed) and keeps trajectories apart
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *overrides,
                          "split=trajectory"]) == 0
    by_traj = json.loads((out / "results.json").read_text())
    assert by_traj["split"] == "trajectory" and not any(r["reused"] for r in by_traj["rows"])
    from poe.data import PoeDataset, trajectory_split

    with PoeDataset(tiny) as ds:
        expected = trajectory_split(ds.trajectory, 0.2, 0)
        assert by_traj["test_indices"] == expected["test"].tolist()
        assert not set(ds.trajectory[expected["train"]]) & set(ds.trajectory[expected["test"]])
    assert "split by trajectory" in (out / "table.md").read_text()


def test_arap_study_from_a_simulated_config(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the twin's cache (data/sim/) goes here
    overrides = [f"data.sim_config={REPO / 'configs/sim/tiny.yaml'}", "data.sim_overrides=[n_samples=15]",
                 "data.workers=1", "arap_study.n_samples=2", "arap_study.max_iters=6", "arap_study.curve_samples=1",
                 "arap_study.surface_points=500", "arap_study.lams=[0.0, 5.0e-4]"]
    assert evaluate.main(["--config", str(REPO / "configs/arap_study.yaml"), "--no-progress", *overrides]) == 0
    out = tmp_path / "runs" / "arap_study"
    results = json.loads((out / "results.json").read_text())
    assert [r["lam"] for r in results["rows"]] == [0.0, 5e-4]
    assert all(np.isfinite(r["chamfer_mean"]) and np.isfinite(r["chamfer_max"]) for r in results["rows"])
    assert list((tmp_path / "data" / "sim").glob("tiny-*.h5"))
    assert "| 0.0005 |" in capsys.readouterr().out
    # nothing changed: the stored study is reused, not recomputed
    from poe.experiments import arap_study

    def fail(*args, **kwargs):
        raise AssertionError("recomputed an unchanged study")

    monkeypatch.setattr(arap_study, "run_arap_study", fail)
    assert evaluate.main(["--config", str(REPO / "configs/arap_study.yaml"), "--no-progress", *overrides]) == 0
    assert json.loads((out / "results.json").read_text()) == results
    assert "| 0.0005 |" in capsys.readouterr().out
    with pytest.raises(AssertionError, match="recomputed"):                    # a changed config is recomputed
        evaluate.main(["--config", str(REPO / "configs/arap_study.yaml"), "--no-progress", *overrides,
                       "arap_study.max_iters=7"])
