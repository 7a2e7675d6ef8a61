"""poe.calibrate.check: the target's residuals against constructed cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from poe.calibrate.check import (cluster_cut_interval, feature_split, raw_cut, shape_summary, target_residuals,
                                 vertex_distances)


def _constructed(n=4000, m=3, f=5, sd=2.0, seed=0):
    """d = known offset per (mic, bin) + i.i.d. noise of sd ``sd``."""
    rng = np.random.default_rng(seed)
    offset = rng.uniform(-3.0, 3.0, (m, f))
    return offset, offset[None] + sd * rng.standard_normal((n, m, f))


def test_split_recovers_known_offset_and_noise():
    offset, d = _constructed()
    s = feature_split(d)
    # oracle: the construction (sampling error of the mean ~ 2 / sqrt(4000) = 0.03 dB)
    assert s["systematic_db"] == pytest.approx(np.sqrt(np.mean(offset**2)), abs=0.03)
    assert s["random_db"] == pytest.approx(2.0, rel=0.02)
    np.testing.assert_allclose(s["mean"], offset, atol=0.15)
    np.testing.assert_allclose(s["systematic_per_mic"], np.sqrt(np.mean(offset**2, axis=1)), atol=0.05)
    np.testing.assert_allclose(s["random_per_mic"], 2.0, rtol=0.03)
    assert s["noise_in_systematic_db"] == pytest.approx(2.0 / np.sqrt(4000), rel=0.02)


def test_split_is_an_exact_decomposition_and_respects_bins():
    offset, d = _constructed(n=50, seed=1)
    bins = np.zeros(offset.shape, bool)
    bins[0, :2] = bins[2, 4] = True
    s = feature_split(d, bins)
    assert s["total_db"] ** 2 == pytest.approx(s["systematic_db"] ** 2 + s["random_db"] ** 2, rel=1e-12)
    # naive oracle on the selected cells only
    cells = d[:, bins]                                   # (n, 3)
    assert s["systematic_db"] == pytest.approx(np.sqrt(np.mean(cells.mean(axis=0) ** 2)), rel=1e-12)
    assert s["random_db"] == pytest.approx(np.sqrt(np.mean(cells.var(axis=0))), rel=1e-12)
    assert s["n_cells"] == 3 and np.isnan(s["systematic_per_mic"][1]) and np.isnan(s["mean"][1, 0])


def test_split_without_offset_is_noise_only():
    rng = np.random.default_rng(2)
    s = feature_split(3.0 * rng.standard_normal((900, 2, 4)))
    assert s["systematic_db"] == pytest.approx(3.0 / np.sqrt(900), rel=0.3)   # the mean's own noise
    assert s["random_db"] == pytest.approx(3.0, rel=0.03)


def test_split_validates_shapes():
    with pytest.raises(ValueError, match=r"d: expected shape \(n, m, f\) with n >= 1, got \(3, 4\)"):
        feature_split(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"bins: expected shape \(2, 3\), got \(3, 2\)"):
        feature_split(np.zeros((1, 2, 3)), np.ones((3, 2), bool))
    with pytest.raises(ValueError, match="at least one selected"):
        feature_split(np.zeros((1, 2, 3)), np.zeros((2, 3), bool))


def test_vertex_distances_of_a_known_displacement():
    rng = np.random.default_rng(3)
    truth = rng.normal(size=(4, 30, 3))
    shift = np.array([0.3, -0.4, 0.0])                   # |shift| = 0.5 mm on every vertex
    moved = truth + shift
    moved[1, :10] += np.array([0.0, 0.0, 1.2])            # sample 1: a third of its vertices 1.3 mm off
    dist = vertex_distances(moved, truth)
    np.testing.assert_allclose(dist["mean"], [0.5, (10 * 1.3 + 20 * 0.5) / 30, 0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(dist["rms"][1], np.sqrt((10 * 1.3**2 + 20 * 0.5**2) / 30), rtol=1e-12)
    assert vertex_distances(moved, truth, vertex_ids=np.arange(10, 30))["mean"][1] == pytest.approx(0.5)
    s = shape_summary(dist)
    assert s["mean_mm"] == pytest.approx(np.mean(dist["mean"]))
    all_d = np.linalg.norm(moved - truth, axis=2)
    assert s["rms_mm"] == pytest.approx(np.sqrt(np.mean(all_d**2)), rel=1e-12)
    with pytest.raises(ValueError, match=r"expected the same shape \(n, v, 3\), got \(4, 30, 3\) and \(4, 29, 3\)"):
        vertex_distances(moved, truth[:, :29])


def test_raw_cut_arithmetic():
    assert raw_cut(2.0, 0.5) == pytest.approx(0.75)
    assert raw_cut(1.0, 1.0) == 0.0
    assert raw_cut(1.0, 1.5) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="before: expected a residual > 0, got 0.0"):
        raw_cut(0.0, 1.0)


def test_cluster_cut_interval_contains_the_cut_and_is_exact_without_spread():
    groups = np.repeat(np.arange(6), 5)
    b = np.full(30, 2.0)
    c = cluster_cut_interval(b, 0.25 * b, lambda x, g: np.mean(x), groups, n_resamples=50)
    assert c["cut"] == pytest.approx(0.75) and c["ci95"] == pytest.approx([0.75, 0.75])
    rng = np.random.default_rng(4)
    b = 2.0 + rng.normal(size=30)
    a = 0.5 * b + 0.3 * rng.normal(size=30)
    c = cluster_cut_interval(b, a, lambda x, g: np.mean(x), groups, n_resamples=400)
    assert c["cut"] == pytest.approx(1 - a.mean() / b.mean())
    assert c["ci95"][0] < c["cut"] < c["ci95"][1] and c["n_clusters"] == 6
    with pytest.raises(ValueError, match="expected the same length n >= 1, got 30, 29, 30"):
        cluster_cut_interval(b, a[:29], lambda x, g: np.mean(x), groups)


def test_cluster_cut_interval_gives_each_drawn_cluster_its_own_label():
    groups = np.repeat([3, 1, 2], [4, 2, 5])
    seen = []

    def n_clusters(x, g):
        seen.append((len(np.unique(g)), len(x)))
        return 1.0

    cluster_cut_interval(np.ones(11), np.ones(11), n_clusters, groups, n_resamples=300)
    # oracle: unit_resamples draws 3 clusters per resample (sizes 4, 2, 5), each a label of its own
    assert all(k == 3 for k, _ in seen)
    assert {n for _, n in seen} >= {6, 8, 9, 11, 12, 15}


def test_cluster_robust_noise_of_the_mean_and_debiased_part():
    """No offset; noise shared by a trajectory (sd 1) plus per-clip noise (sd 2): var(mean) = 1/G + 4/n."""
    rng = np.random.default_rng(6)
    G, k, cells = 8, 25, (4, 60)
    traj = np.repeat(np.arange(G), k)
    d = rng.standard_normal((G,) + cells)[traj] + 2.0 * rng.standard_normal((G * k,) + cells)
    s = feature_split(d, groups=traj)
    expect = np.sqrt(1 / G + 4 / (G * k))               # 0.387; i.i.d. would say 2.24 / sqrt(200) = 0.158
    assert s["noise_in_systematic_db"] == pytest.approx(expect, rel=0.15)
    assert s["systematic_db"] == pytest.approx(expect, rel=0.15)
    assert s["systematic_debiased_db"] < 0.4 * s["systematic_db"]
    assert feature_split(d)["noise_in_systematic_db"] == pytest.approx(np.sqrt(5 / (G * k)), rel=0.05)
    offset, d2 = _constructed(n=400, sd=2.0, seed=7)
    s2 = feature_split(d2, groups=np.repeat(np.arange(16), 25))
    assert s2["systematic_debiased_db"] == pytest.approx(np.sqrt(np.mean(offset**2)), abs=0.05)
    with pytest.raises(ValueError, match=r"groups: expected shape \(400,\), got \(399,\)"):
        feature_split(d2, groups=np.zeros(399))


def test_target_residuals_removes_a_known_systematic_part():
    """before: offset + noise; after: a tenth of the offset + the same noise; floor: noise only."""
    offset, noise = _constructed(n=60, sd=1.0, seed=5)
    noise = noise - offset[None]
    traj = np.repeat(np.arange(6), 10)

    def twin(scale, shape_err):
        dist = {"mean": np.full(60, shape_err), "rms": np.full(60, shape_err)}
        return {"d": scale * offset[None] + noise, "shape_outer": dist, "shape_all": dist, "trajectory": traj,
                "converged": np.ones(60, bool)}

    out = target_residuals({"before": twin(1.0, 0.8), "after": twin(0.1, 0.2), "floor": twin(0.0, 0.0)},
                           np.ones(offset.shape, bool), n_resamples=200)
    c = out["cuts"]
    assert c["shape_mean_mm"]["cut"] == pytest.approx(0.75) and c["shape_mean_mm"]["removable_share_removed"] == \
        pytest.approx(0.75)
    sys_b = feature_split(offset[None] + noise, groups=traj)["systematic_db"]
    sys_a = feature_split(0.1 * offset[None] + noise, groups=traj)["systematic_db"]
    assert c["features_systematic_db"]["cut"] == pytest.approx(1 - sys_a / sys_b)
    assert c["features_systematic_db"]["cut"] > 0.8          # the noise's own mean keeps it below 0.9
    assert c["features_random_db"]["cut"] == pytest.approx(0.0, abs=1e-12)   # same noise: nothing removed
    assert out["floor"]["features"]["systematic_db"] < out["after"]["features"]["systematic_db"]


# -- end to end on a tiny stand-in ------------------------------------------------------------------
STANDIN = {"name": "tiny_standin", "seed": 7, "n_samples": 8, "trajectory": {"samples_per_trajectory": 4},
           "contact": {"episode_probability": 0.0}, "camera": {"n_points": 200},
           "fem": {"youngs_modulus": 0.42}, "servo": {"tendon_offsets": [-0.6, 0.1, -0.9, -0.3]}}


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    pytest.importorskip("gmsh")
    from poe.config import config_from_dict
    from poe.data import PoeDataset
    from poe.sim import simulate
    from poe.sim.config import SimConfig

    cfg = config_from_dict(SimConfig, STANDIN)
    path = simulate(cfg, tmp_path_factory.mktemp("check") / "standin.h5", workers=1, progress=False)
    with PoeDataset(path) as ds:
        yield cfg, ds


def test_true_twin_is_the_floor_and_a_wrong_one_is_not(standin):
    import dataclasses

    from poe.calibrate.check import device_response_db, reseeded, twin_residuals
    from poe.calibrate.replay import trajectory_runs
    from poe.calibrate.run import observations

    cfg, ds = standin
    obs, _ = observations(ds)
    assert [len(r) for r in trajectory_runs(ds.trajectory)] == [4, 4] and obs.use.all()
    true = twin_residuals(cfg, ds, obs, obs.use)
    soft = dataclasses.replace(cfg, fem=dataclasses.replace(cfg.fem, youngs_modulus=0.6))
    wrong = twin_residuals(dataclasses.replace(soft, seed=0), ds, obs, obs.use)   # other gains and ripple too
    # the replay of the true config reproduces the stored mesh up to the droop compensation (~0.03 mm)
    assert true["shape_outer"]["mean"].max() < 0.1 < wrong["shape_outer"]["mean"].mean()
    s_true = feature_split(true["d"], true["signal_bins"], true["trajectory"])
    s_wrong = feature_split(wrong["d"], true["signal_bins"], wrong["trajectory"])
    assert s_true["systematic_db"] < 0.5 < s_wrong["systematic_db"]
    freqs = np.linspace(300.0, 6000.0, 7)
    other = reseeded(cfg, ds.finger, 3)
    assert other.seed == 3
    np.testing.assert_allclose(device_response_db(other, ds.finger, freqs), device_response_db(cfg, ds.finger, freqs),
                               atol=1e-9)
