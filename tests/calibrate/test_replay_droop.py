"""The replay's droop compensation on the sample's own load (replay_droop_iterations) against the recorded truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from poe.calibrate.replay import replay, trajectory_runs
from poe.config import load_config
from poe.data import PoeDataset
from poe.sim import simulate
from poe.sim.config import SimConfig

ROOT = Path(__file__).resolve().parents[2]


def test_own_load_droop_replays_closer_to_the_recorded_surfaces(tmp_path):
    truth = load_config(SimConfig, str(ROOT / "configs/sim/robot_a.yaml"),
                        ["n_samples=8", "trajectory.samples_per_trajectory=8", "camera.n_points=300"])
    path = simulate(truth, tmp_path / "r.h5", workers=1, progress=False)
    with PoeDataset(path) as ds:
        cfg = dataclasses.replace(truth, finger=ds.finger.config)
        runs = trajectory_runs(ds.trajectory)
        readings = np.asarray(ds.servo_positions, float)
        recorded = np.stack([ds.sample(i).mesh_vertices for i in range(len(ds))]).astype(float)
        keep = ~np.asarray(ds.contact, bool)
    err = {}
    for n in (0, 2):
        surf = replay(cfg, readings, runs, droop_iterations=n)["surface"]
        err[n] = float(np.mean(np.sqrt(np.mean(np.sum((surf - recorded) ** 2, axis=2), axis=1))[keep]))
    # the recording's own twin, replayed from its encoder readings: only the droop compensation differs
    assert err[2] < 0.8 * err[0], err          # 0.0217 -> 0.0158 mm here (deterministic)
