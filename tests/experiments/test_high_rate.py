"""task: high_rate end to end on a tiny setting (two 0.4 s streams, a synthetic static dataset)."""

from __future__ import annotations

import json

import numpy as np

from poe.config import config_from_dict
from poe.data import open_dataset
from poe.experiments import registry
from poe.experiments.high_rate import envelope_error, run_high_rate


def test_envelope_error_is_zero_on_truth_and_shift_sized(finger):
    full = np.asarray(finger.vertices) + 0.0
    env = finger.envelope
    pred = np.asarray(env.vertices).copy()
    assert envelope_error(finger, pred, full) < 1e-9
    assert abs(envelope_error(finger, pred + [0.0, 3.0, 4.0], full) - 5.0) < 1e-9


def test_high_rate_runs_on_a_tiny_setting(tmp_path, finger):
    from tests.conftest import make_synthetic_dataset

    path = tmp_path / "syn.h5"
    make_synthetic_dataset(path, finger, n=16)
    cls = registry.config_class("high_rate")
    cfg = config_from_dict(cls, {
        "data": {"sim_config": "configs/sim/tiny.yaml"},
        "high_rate": {"model_overrides": ["train.epochs=1", "poem.eval_anchors=2", "poem.anchor_iters=3"],
                      "motion": {"duration_s": 0.4, "camera": False, "hold_s": [0.0, 0.1], "fem_rate": 10.0,
                                 "audio_hop_s": 0.02},
                      "train_streams": 1, "test_streams": 1, "windows_s": [0.05], "kinds": ["power"],
                      "stream_root": str(tmp_path / "streams"), "timing_frames": 3, "n_resamples": 50,
                      "block_s": 0.1, "causal_frames": 3, "causal_epochs": 2}})
    with open_dataset(path) as ds:
        res = run_high_rate(cfg, ds, tmp_path / "out", progress=False)
    rows = res["rows"]
    assert [(r["model"], r["kalman"]) for r in rows] == [("static 0.25 s (today)", False), ("static 0.25 s (today)", True),
                                                         ("moving 50 ms", False), ("moving 50 ms", True),
                                                         ("moving 50 ms causal 3", False)]
    assert rows[4]["n_windows"] == rows[2]["n_windows"] and set(rows[4]) >= {"vs_raw", "vs_kalman"}
    # windows every 10 ms from the first full window to the end of a 0.4 s stream
    assert rows[2]["n_windows"] == len(np.arange(800, 6401, 160))
    assert all(np.isfinite(r["mean"]) and r["ci95"][0] <= r["mean"] <= r["ci95"][1] for r in rows)
    assert rows[0]["vs_today_moving"]["difference"] == 0.0
    for name in ("results.json", "table.md", "error_vs_latency.png"):
        assert (tmp_path / "out" / name).is_file()
    assert json.loads((tmp_path / "out" / "results.json").read_text())["static"]["power"]["n"] > 0
