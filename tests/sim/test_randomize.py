"""Domain randomisation (SimConfig.randomize): per-trajectory mechanics, seeded, within bounds, opt-in."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from poe.calibrate.parameters import PARAMETERS, randomization_ranges
from poe.config import config_hash, config_to_dict, load_config
from poe.sim import SimConfig
from poe.sim.randomize import trajectory_config, trajectory_parameters
from poe.sim.shard import simulate_shard
from poe.sim.testing import tiny_config

REPO = Path(__file__).resolve().parents[2]
RANGES = randomization_ranges()


def _cfg(seed=0, **kw):
    return dataclasses.replace(tiny_config(seed=seed, n_samples=9, trajectory={"samples_per_trajectory": 3}),
                               randomize=RANGES, **kw)


def test_default_twin_untouched():
    assert SimConfig().randomize == {} and "randomize" not in config_to_dict(SimConfig())
    assert config_hash(_cfg()) != config_hash(dataclasses.replace(_cfg(), randomize={}))
    assert trajectory_config(SimConfig(), 3) is not None and trajectory_parameters(SimConfig(), 3) == {}


def test_ranges_are_the_calibration_bounds_and_the_shipped_config_states_them():
    assert RANGES == {n: list(p.bounds) for n, p in PARAMETERS.items() if p.stage == "mechanics"}
    shipped = load_config(SimConfig, REPO / "configs/sim/randomized.yaml")
    assert {k: list(v) for k, v in shipped.randomize.items() if k != "servo.tendon_offsets"} == {
        k: v for k, v in RANGES.items() if not k.startswith("servo.tendon_offsets")}
    assert all(list(shipped.randomize["servo.tendon_offsets"]) == RANGES[f"servo.tendon_offsets[{k}]"]
               for k in range(4))
    default = load_config(SimConfig, REPO / "configs/sim/default.yaml")
    assert dataclasses.replace(shipped, randomize={}, name="default") == default   # nothing else differs


def test_each_trajectory_its_own_values_reproducible_by_seed_within_bounds():
    cfg = _cfg()
    draws = [trajectory_parameters(cfg, t) for t in range(40)]
    assert all(d == trajectory_parameters(_cfg(), t) for t, d in enumerate(draws))          # same seed, same draws
    assert draws[0] != trajectory_parameters(_cfg(seed=1), 0)                               # another seed, others
    values = np.array([[d[k] for k in sorted(RANGES)] for d in draws])                      # (40, 7)
    lo, hi = (np.array([RANGES[k][i] for k in sorted(RANGES)]) for i in (0, 1))
    assert np.all(values >= lo) and np.all(values <= hi)
    assert len({tuple(v) for v in values}) == 40                                            # all distinct
    # spread over the range, not clustered (uniform: sd = range / sqrt(12))
    np.testing.assert_allclose(values.std(axis=0) / (hi - lo), 1 / np.sqrt(12), atol=0.08)
    fixed = trajectory_config(cfg, 5)
    assert fixed.randomize == {} and fixed.fem.youngs_modulus == draws[5]["fem.youngs_modulus"]
    assert fixed.servo.tendon_offsets == tuple(draws[5][f"servo.tendon_offsets[{k}]"] for k in range(4))


def test_a_randomised_shard_is_its_trajectorys_fixed_twin():
    """Oracle: trajectory 1 of the randomised twin = trajectory 1 of the twin with its draws stated."""
    cfg = _cfg()
    got = simulate_shard(json.dumps(config_to_dict(cfg)), 1)
    want = simulate_shard(json.dumps(config_to_dict(trajectory_config(cfg, 1))), 1)
    plain = simulate_shard(json.dumps(config_to_dict(dataclasses.replace(cfg, randomize={}))), 1)
    for k in ("mesh_vertices", "servo_positions", "tendon_tension", "audio", "cloud_points"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    assert np.abs(got["mesh_vertices"] - plain["mesh_vertices"]).max() > 0.05              # the draw matters


def test_randomize_errors():
    with pytest.raises(ValueError, match=r"SimConfig.randomize: unknown parameter 'fem.poisson_ratio'; expected one "
                                         r"of \['fem.youngs_modulus', 'servo.play'"):
        SimConfig(randomize={"fem.poisson_ratio": [0.4, 0.5]})
    with pytest.raises(ValueError, match=r"SimConfig.randomize\[servo.play\]: expected finite lo < hi, got \[1.0, 0.5\]"):
        SimConfig(randomize={"servo.play": [1.0, 0.5]})
    with pytest.raises(ValueError, match=r"a tendon offset is named twice"):
        SimConfig(randomize={"servo.tendon_offsets": [-1, 0], "servo.tendon_offsets[2]": [-1, 0]})
    with pytest.raises(ValueError, match=r"randomization_ranges: only mechanical parameters are randomised, got "
                                         r"\['acoustics.mic_gain_db'\]"):
        randomization_ranges(["acoustics.mic_gain_db"])
