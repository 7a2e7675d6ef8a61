"""task: transfer on a tiny grid: dispatch through poe-eval, the robot split, the rows against an
independent scoring of the same runs, fine-tuning from the twin runs, reuse, config errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from poe.cli import evaluate
from poe.experiments.transfer import StandIn, TransferConfig, robot_split
from poe.experiments.transfer_report import within

REPO = Path(__file__).resolve().parents[2]
FAST = ["train.epochs=3", "train.patience=3", "train.progress=false", "poem.eval_anchors=2", "poem.anchor_iters=5",
        "poem.max_iters=3", "poem.surface_points=400"]


def test_robot_split_takes_the_last_whole_trajectories():
    traj = np.repeat([0, 1, 2, 3], [5, 5, 4, 3])                  # 17 samples
    pool, test = robot_split(traj, 5)
    np.testing.assert_array_equal(test, np.arange(10, 17))          # trajectories 3 (3) and 2 (4): >= 5 samples
    np.testing.assert_array_equal(pool, np.arange(10))
    with pytest.raises(ValueError, match=r"10 samples outside the test trajectories, fewer than max\(n_values\) = 12"):
        robot_split(traj, 5, 12)


def test_config_errors():
    with pytest.raises(ValueError, match=r"transfer.standins\[x\]: expected exactly one of sim_config and path"):
        StandIn("x")
    with pytest.raises(ValueError, match=r"transfer.robot_samples: expected at least max\(n_values\) \+ n_test = 1300, "
                                         r"got 1000"):
        TransferConfig(robot_samples=1000)
    with pytest.raises(ValueError, match=r"transfer.calibration.max_samples: 30 exceeds the smallest N \(20\)"):
        TransferConfig(n_values=[20, 100])


def test_within_verdicts_against_a_known_ratio():
    rng = np.random.default_rng(0)
    b = rng.uniform(1, 2, 400)
    assert within(1.1 * b, b, 1.2, 500, 0)["verdict"] == "holds"
    assert within(1.5 * b, b, 1.2, 500, 0)["verdict"] == "does not hold"
    t = within(1.2 * b + rng.normal(0, 0.3, 400), b, 1.2, 500, 0)
    assert t["verdict"] == "inconclusive" and t["ratio_ci95"][0] < 1.2 < t["ratio_ci95"][1]


@pytest.fixture(scope="module")
def tiny_files(tmp_path_factory):
    from tests.models.conftest import make_learnable_dataset

    d = tmp_path_factory.mktemp("transfer")
    files = {}
    for name, seed in (("robot", 0), ("twin", 1), ("calibrated", 2)):
        files[name] = d / f"{name}.h5"
        make_learnable_dataset(files[name], n=90, seed=seed)   # 3 trajectories of 30
    return files


def _config(tmp_path, files) -> Path:
    cfg = {"task": "transfer", "name": "tiny", "out_dir": str(tmp_path / "runs"), "seed": 0,
           "transfer": {"standins": [{"name": "robot", "path": str(files["robot"]),
                                      "calibrated_config": "configs/sim/tiny.yaml",
                                      "calibrated_data": str(files["calibrated"])}],
                        "robot_samples": 90, "n_test": 20, "n_values": [20, 40],
                        "twins": [{"name": "default", "path": str(files["twin"])}],
                        "calibration": {"max_samples": 10}, "model": "configs/poem.yaml", "train_overrides": FAST,
                        "n_points": 400, "bootstrap_resamples": 200, "workers": 1}}
    path = tmp_path / "transfer_tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_tiny_grid_dispatches_and_scores_what_it_trained(tiny_files, tmp_path, capsys):
    from poe.data import PoeDataset
    from poe.eval import unidirectional_chamfer
    from poe.models import load

    path = _config(tmp_path, tiny_files)
    assert evaluate.main(["--config", str(path), "--no-progress"]) == 0
    out = tmp_path / "runs" / "tiny"
    assert all((out / f).is_file() for f in ("results.json", "table.md", "learning_curve.png"))
    res = json.loads((out / "results.json").read_text())
    rows = {(r["start"], r["n"]): r for r in res["rows"]}
    assert set(rows) == {(s, n) for s in ("robot-only", "default", "calibrated") for n in (20, 40)} | {
        ("default", None), ("calibrated", None)}
    test = np.arange(60, 90)                                     # the last trajectory
    assert res["robots"]["robot"]["test_indices"] == test.tolist()
    # oracle: the zero-shot row is the twin run scored here, sample by sample
    with PoeDataset(tiny_files["robot"]) as ds:
        model = load(rows[("default", None)]["run_dir"])
        want = [unidirectional_chamfer(ds.cloud(int(i)), p)
                for i, p in zip(test, model.predict_dataset(ds, test, n_points=400))]
    got = next(p["values"] for p in res["per_sample"] if p["start"] == "default" and p["n"] is None)
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert rows[("default", None)]["mean"] == pytest.approx(np.mean(want))
    # robot runs trained on the first N samples (fit + validation), fine-tuning from the twin run
    assert rows[("robot-only", 20)]["n_fit"] + rows[("robot-only", 20)]["n_val"] == 20
    ft = json.loads((Path(rows[("calibrated", 40)]["run_dir"]) / "summary.json").read_text())
    assert ft["init_from_run"] == str(out / "models" / "twin_calibrated_robot") and ft["n_fit"] + ft["n_val"] == 40
    # init.select=cv (the default): 40 samples = trajectories 0 and 1 -> 2 folds; the choice is in the row
    assert ft["n_val"] == 0 and rows[("calibrated", 40)]["fine_tune_choice"]["folds"] == 2
    assert rows[("calibrated", 40)]["fine_tune_choice"]["epochs"] == ft["cv"]["epochs"] == ft["best_epoch"]
    assert set(res["targets"]["robot"]) >= {"reference", "zero-shot from the calibrated twin within 2x of robot-only"}
    assert "| robot-only |" in (out / "table.md").read_text()
    comp = {(c["n"], c["b"]): c for c in res["comparisons"]}
    assert set(comp) == {(None, "default"), (20, "default"), (40, "default")}
    cal = next(p["values"] for p in res["per_sample"] if p["start"] == "calibrated" and p["n"] is None)
    assert comp[(None, "default")]["difference"] == pytest.approx(np.mean(cal) - np.mean(want))
    # a second run reuses every model run
    assert evaluate.main(["--config", str(path), "--no-progress"]) == 0
    again = json.loads((out / "results.json").read_text())
    assert all(r["reused"] for r in again["rows"]) and again["per_sample"] == res["per_sample"]


def test_shipped_configs_load():
    from poe.experiments.registry import load_experiment

    for name in ("transfer", "transfer_small"):
        cfg = load_experiment(REPO / "configs" / f"{name}.yaml")
        assert cfg.task == "transfer" and cfg.transfer.calibration.max_samples <= min(cfg.transfer.n_values)
