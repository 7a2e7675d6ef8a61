"""configs/clip_length.yaml (issue 22): a twin_sensitivity sweep of acoustics.clip_s, and its figure script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]


def test_config_sweeps_the_clip_length_of_one_twin():
    from poe.experiments import load_experiment
    from poe.experiments.sensitivity import _point_specs, check_config

    cfg = load_experiment(str(REPO / "configs/clip_length.yaml"))
    check_config(cfg)
    assert cfg.task == "twin_sensitivity"
    (factor,) = cfg.sensitivity.factors
    assert factor.key == "acoustics.clip_s" and factor.levels == [0.05, 0.1, 0.25, 0.5]
    points = _point_specs(cfg, cfg.sensitivity)
    assert [p["overrides"][-1] for p in points] == [f"acoustics.clip_s={s}" for s in (0.05, 0.1, 0.25, 0.5)]
    assert {r.label for r in cfg.table1.rows} >= {"POE-KNN power", "POE-KNN transfer", "POE-M power_relative"}


def test_frames_per_clip_length():
    sys.path.insert(0, str(REPO / "scripts"))
    from clip_length_figure import frames

    # (n - 168) // 84 + 1 frames of 168 samples, hop 84, at 16 kHz
    assert [frames(s) for s in (0.05, 0.1, 0.25, 0.5)] == [(int(s * 16000) - 168) // 84 + 1
                                                             for s in (0.05, 0.1, 0.25, 0.5)] == [8, 18, 46, 94]


@pytest.mark.slow  # a tiny twin and one re-synthesis at another clip length: 10-40 s on the shared machine
def test_tiny_sweep_same_shapes_other_clip_length(tmp_path):
    from poe.data import PoeDataset
    from poe.experiments import load_experiment, run

    cfg = yaml.safe_load((REPO / "configs/clip_length.yaml").read_text())
    cfg["out_dir"] = str(tmp_path / "runs")
    cfg["data"] = {"sim_config": str(REPO / "configs/sim/tiny.yaml"), "workers": 1,
                   "sim_overrides": ["n_samples=16", "trajectory.samples_per_trajectory=8", "camera.n_points=300"]}
    cfg["sensitivity"].update(points=[[0], [1]], factors=[{"key": "acoustics.clip_s", "label": "clip_s",
                                                          "levels": [0.1, 0.25]}])
    cfg["table1"]["rows"] = [{**r, "config": str(REPO / r["config"])} for r in cfg["table1"]["rows"]
                             if r["label"] in ("Position-KNN", "POE-KNN transfer")]
    cfg["table1"].update(bootstrap_resamples=200, min_samples=1)
    path = tmp_path / "clip.yaml"
    path.write_text(yaml.safe_dump(cfg))
    import os

    cwd = os.getcwd()
    os.chdir(tmp_path)   # the twins are cached under ./data/sim
    try:
        run(load_experiment(str(path)), progress=False)
    finally:
        os.chdir(cwd)
    out = tmp_path / "runs" / "clip_length"
    res = json.loads((out / "results.json").read_text())
    n_clip = []
    for p in res["points"]:
        with PoeDataset(tmp_path / p["dataset"]) as ds:
            n_clip.append(ds.n_clip)
    assert n_clip == [1600, 4000]
    per = [json.loads((out / p["dir"] / "results.json").read_text())["per_sample"] for p in res["points"]]
    np.testing.assert_array_equal(per[0]["Position-KNN"], per[1]["Position-KNN"])   # the same shapes
    assert not np.array_equal(per[0]["POE-KNN transfer"], per[1]["POE-KNN transfer"])
    script = subprocess.run([sys.executable, str(REPO / "scripts/clip_length_figure.py"), str(out)],
                            capture_output=True, text=True, timeout=120, check=True)
    assert "0.1 s (18 frames)" in script.stdout and "POE-KNN transfer" in script.stdout
    assert (out / "clip_length.png").stat().st_size > 5000
