import json

import numpy as np
import pytest

from poe.data import DatasetWriter, PoeDataset, Sample
from poe.eval import unidirectional_chamfer
from poe.experiments.arap_study import run_arap_study
from poe.experiments.config import ARAPStudyConfig


def bend(vertices, radius, axis_angle):
    """Analytic constant-curvature bend of the finger about its base (an inextensible centre line)."""
    c, s = np.cos(axis_angle), np.sin(axis_angle)
    u = vertices[:, 0] * c + vertices[:, 1] * s          # coordinate along the bending direction
    w = -vertices[:, 0] * s + vertices[:, 1] * c
    z = vertices[:, 2]
    phi = z / radius
    u2 = radius - (radius - u) * np.cos(phi)
    z2 = (radius - u) * np.sin(phi)
    return np.stack([u2 * c - w * s, u2 * s + w * c, z2], axis=1)


@pytest.fixture
def bent_dataset(tmp_path, finger):
    path = tmp_path / "bent.h5"
    rng = np.random.default_rng(0)
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        for i in range(10):
            V = bend(finger.vertices, radius=rng.uniform(90, 200), axis_angle=rng.uniform(0, 2 * np.pi))
            w.append(Sample(audio=np.zeros((6, 400), np.int16), servo_positions=[2048, 2048],
                            keypoints=V[finger.keypoint_ids], keypoint_visible=np.ones(7, bool),
                            cloud=V[finger.outer_ids], mesh_vertices=V))
    return path


def test_study_fits_better_than_the_rest_pose_and_writes_its_files(bent_dataset, tmp_path, finger):
    cfg = ARAPStudyConfig(lams=[0.0, 5e-4], n_samples=2, max_iters=25, curve_samples=1, surface_points=1500)
    with PoeDataset(bent_dataset) as ds:
        res = run_arap_study(ds, cfg, tmp_path / "out", progress=False)
        # Oracle for "no fit": the rest envelope compared with the bent one.
        env = finger.envelope
        baseline = max(unidirectional_chamfer(env.from_full(ds.mesh_vertices(i))[env.full_ids >= 0],
                                              env.vertices[env.full_ids >= 0]) for i in res["sample_indices"])
    assert len(res["rows"]) == 2
    for row in res["rows"]:
        assert np.isfinite(row["chamfer_mean"]) and np.isfinite(row["chamfer_max"])
        assert row["chamfer_max"] < 0.5 * baseline
        assert row["vertex_error_mean"] < row["vertex_error_max"] + 1e-12
    curve = res["curves"]["0.0"]["chamfer_mean"]
    assert len(curve) == 25 and curve[-1] < curve[0]
    energy = np.array(res["curves"]["0.0005"]["energy_mean"])
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])  # the default scheme descends
    for name in ("results.json", "table.md", "error_vs_lambda.png", "error_vs_iteration.png", "lambda_artefacts.png"):
        assert (tmp_path / "out" / name).is_file()
    assert json.loads((tmp_path / "out" / "results.json").read_text())["n_samples"] == 2


@pytest.mark.slow
def test_study_orders_lambdas_as_a_recomputation_does(bent_dataset, tmp_path, finger):
    """The study's per-lambda errors against fits redone here with poe.arap.deform (its own solver set-up)
    and scored on an independent set of as many surface samples."""
    from poe.arap import deform
    from poe.models.surface_samples import SurfaceSamples, envelope_outer_face_mask

    lams = [0.0, 1e-4, 1e-2]
    cfg = ARAPStudyConfig(lams=lams, n_samples=2, max_iters=20, curve_samples=1, surface_points=4000)
    env = finger.envelope
    dense = SurfaceSamples(env.vertices, env.faces, 4000, seed=5, face_mask=envelope_outer_face_mask(env))
    handles = np.concatenate([env.keypoint_ids, np.setdiff1d(env.base_ids, env.keypoint_ids)])
    with PoeDataset(bent_dataset) as ds:
        res = run_arap_study(ds, cfg, tmp_path / "out", progress=False)
        gts = [env.from_full(ds.mesh_vertices(i).astype(np.float64)) for i in res["sample_indices"]]
    chamfer, vertex = [], []
    for lam in lams:
        fits = [deform(env.vertices, env.faces, handles, gt[handles], lam=lam, max_iters=20, tol=0.0).vertices
                for gt in gts]
        chamfer.append(np.mean([unidirectional_chamfer(dense.points(gt), dense.points(f)) for gt, f in zip(gts, fits)]))
        vertex.append(np.mean([np.linalg.norm(f - gt, axis=1).mean() for gt, f in zip(gts, fits)]))
    reported = [r["chamfer_mean"] for r in res["rows"]]
    assert [r["lam"] for r in res["rows"]] == lams
    assert np.argsort(reported).tolist() == np.argsort(chamfer).tolist()
    assert reported == pytest.approx(chamfer, rel=0.05)
    assert [r["vertex_error_mean"] for r in res["rows"]] == pytest.approx(vertex, rel=1e-6)
    assert min(np.diff(sorted(chamfer))) > 0.05 * max(chamfer)        # the ordering is not a coin toss


def test_study_needs_ground_truth_meshes(tmp_path, finger):
    path = tmp_path / "nomesh.h5"
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        for _ in range(5):
            w.append(Sample(audio=np.zeros((6, 400), np.int16), servo_positions=[2048, 2048],
                            keypoints=finger.keypoint_positions, keypoint_visible=np.ones(7, bool),
                            cloud=finger.vertices[:50]))
    with PoeDataset(path) as ds:
        with pytest.raises(ValueError, match="needs ground-truth meshes"):
            run_arap_study(ds, ARAPStudyConfig(n_samples=1), tmp_path / "out", progress=False)
