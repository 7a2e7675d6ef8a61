"""The twin replays a recording's own servo sequence, trajectory by trajectory, in parallel.

A recording stores the encoders' *present* positions, which droop under the tendon load (the
servos' P controller, ``servo.servo_compliance`` ticks per N). The replay commands
``reading + compliance * load`` with the load of the previous replayed state (the trajectory's
first sample: no load), resets the twin at each trajectory's start (``trajectory.rest_start``) and
steps every sample, contact samples included (no probe: they keep the play state moving), so the
samples the calibration compares see the same servo history as the recording.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json

import numpy as np

from ..config import config_from_dict, config_to_dict
from ..parallel import run_jobs
from ..sim.config import SimConfig
from ..sim.shard import single_threaded
from ..sim.twin import FingerTwin

__all__ = ["replay_trajectory", "replay", "trajectory_runs", "replay_config"]


def replay_config(cfg: SimConfig, tolerance: float = 1.0) -> SimConfig:
    """``cfg`` with the FEM's force and length tolerances times ``tolerance`` (the replays' solver only).

    At the twin's tolerances (2e-3 N, 2e-3 mm) a solve can stop up to ~0.3 mm from the equilibrium
    at single samples (against a 1000x tighter solve; the median sample 0.002 mm): as much as a
    finite-difference step of the modulus moves the surface. ``tolerance`` 0.1 brings that below
    0.02 mm for about 5-8 % more Newton iterations (docs/calibration.md). 1.0 returns ``cfg`` itself.
    """
    if tolerance == 1.0:
        return cfg
    if not tolerance > 0:
        raise ValueError(f"tolerance: expected > 0, got {tolerance}")
    fem = cfg.fem
    return dataclasses.replace(cfg, fem=dataclasses.replace(fem, tol_force=fem.tol_force * tolerance,
                                                            tol_length=fem.tol_length * tolerance))


@functools.lru_cache(maxsize=2)
def _twin(cfg_json: str) -> FingerTwin:
    return FingerTwin(config_from_dict(SimConfig, json.loads(cfg_json)))


def replay_trajectory(cfg_json: str, readings: np.ndarray, droop_iterations: int = 0) -> dict[str, np.ndarray]:
    """Replay encoder ``readings`` (k, 2) of one trajectory from rest.

    ``droop_iterations`` > 0: the droop compensation uses the sample's *own* load, by fixed-point
    iteration (each iteration one trial step from the saved state, then restored) instead of the
    previous sample's: at robot_a's true parameters the replayed surface then differs from the
    recorded one by about 0.010 instead of 0.029-0.039 mm RMS, for ``1 + droop_iterations`` solves
    per sample (docs/calibration.md, "Interval coverage").

    Returns ``surface`` (k, n, 3) float32 (deformed rest-mesh vertices), ``tensions`` (k, t) and
    ``converged`` (k,) bool.
    """
    with single_threaded():
        twin = _twin(cfg_json)
        twin.reset()
        cfg = twin.config.servo
        rng = np.random.default_rng(0)   # encoder noise of the replay's own readings: unused
        surf, ten, conv = [], [], []
        for r in np.asarray(readings, dtype=float):
            load = _load(twin)
            for _ in range(int(droop_iterations)):
                saved = (copy.deepcopy(twin.servo), twin.x.copy(), twin.tensions.copy())
                twin.step(r + cfg.servo_compliance * load, rng)
                load = _load(twin)
                twin.servo, twin.x, twin.tensions = saved
            state = twin.step(r + cfg.servo_compliance * load, rng)
            surf.append(state.surface.astype(np.float32))
            ten.append(state.tensions)
            conv.append(state.result.converged)
    return {"surface": np.stack(surf), "tensions": np.stack(ten), "converged": np.asarray(conv)}


def _load(twin: FingerTwin) -> np.ndarray:
    """Per servo, the tension difference of its tendon pair (N): what droops its encoder."""
    return np.array([twin.tensions[a] - twin.tensions[b] for a, b in twin.servo.servo_tendons])


def trajectory_runs(trajectory: np.ndarray) -> list[np.ndarray]:
    """Sample indices of each trajectory, in file order (consecutive runs of equal ids)."""
    t = np.asarray(trajectory)
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    return np.split(np.arange(len(t)), starts[1:])


def replay(cfg: SimConfig, readings: np.ndarray, runs: list[np.ndarray], *, workers: int = 1,
           backend: str = "process", droop_iterations: int = 0) -> dict[str, np.ndarray]:
    """Replay every trajectory of ``runs`` (sample indices into ``readings`` (N, 2)); FEM in parallel.

    The trajectories are jobs of :func:`poe.parallel.run_jobs` (the simulator's process / Ray
    backends). Returns the arrays of :func:`replay_trajectory` for all N samples, in order (zeros
    for the samples of trajectories not in ``runs``).
    """
    cfg_json = json.dumps(config_to_dict(cfg), sort_keys=True)
    jobs = [(cfg_json, np.asarray(readings)[idx], int(droop_iterations)) for idx in runs]
    parts: dict[int, dict] = {}
    for k, out in run_jobs(replay_trajectory, jobs, backend=backend, workers=workers, threads=1,
                           purpose="replaying trajectories for poe-calibrate"):
        parts[k] = out
    n = len(readings)   # rows of samples not replayed stay zero
    first = parts[0]
    result = {key: np.zeros((n,) + v.shape[1:], v.dtype) for key, v in first.items()}
    for k, idx in enumerate(runs):
        for key in result:
            result[key][idx] = parts[k][key]
    return result
