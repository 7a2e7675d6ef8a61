"""Small learnable format-v1 datasets with a known answer, for the model tests.

Each sample has a latent bend ``u`` in [-1, 1]^2. The servo positions are linear in ``u``;
each microphone hears tones whose amplitudes depend smoothly on ``u``; the key points and
the cloud follow the displacement field ``d(p) = bend_mm * (z / L)^2 * (u0, u1, 0)``, applied
to the rest markers and to fixed samples of the rest outer surface.
"""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import default_finger

SR = 16000
N_CLIP = 4000
HIDDEN_MARKER = 1
TONES = np.array([600.0, 1500.0, 2700.0, 4100.0, 5600.0])


def displacement(points, u, finger, bend_mm=12.0):
    """(p, 3) displacement of rest ``points`` for latent ``u`` (2,)."""
    s = (np.asarray(points)[:, 2] / finger.config.length) ** 2
    return bend_mm * s[:, None] * np.array([u[0], u[1], 0.0])[None]


def make_learnable_dataset(path, n=60, *, seed=0, visible=True, cloud_points=300, finger=None, dead_mic=None):
    """Write a learnable synthetic dataset; returns the latents (n, 2). ``dead_mic``: a channel
    that is all zeros in every clip (the background keeps it, as when a wire breaks after start-up)."""
    from poe.data import DatasetWriter, Sample
    from poe.models.surface_samples import SurfaceSamples

    finger = finger or default_finger()
    rng = np.random.default_rng(seed)
    t = np.arange(N_CLIP) / SR
    mix = rng.normal(size=(finger.n_mics, len(TONES), 2))
    surf = SurfaceSamples(finger.vertices, finger.faces, 4 * cloud_points, seed=7,
                          face_mask=finger.outer_face_mask()).points(finger.vertices)

    def noise(shape, scale=0.01):
        return rng.normal(scale=scale, size=shape)

    bg = (noise((finger.n_mics, SR)) * 32767).astype(np.int16)
    # a slow random walk of the latent, as along a trajectory
    u = np.tanh(np.cumsum(rng.normal(scale=0.35, size=(n, 2)), axis=0))
    u[: min(n, 4)] = rng.uniform(-1, 1, size=(min(n, 4), 2))
    with DatasetWriter(path, finger=finger, sr=SR, background=bg, overwrite=True, attrs={"kind": "learnable"}) as w:
        for i in range(n):
            amp = 0.05 * np.exp(0.6 * np.tanh(mix @ u[i]))  # (mics, tones)
            clip = noise((finger.n_mics, N_CLIP)) + np.einsum("mk,kt->mt", amp, np.sin(2 * np.pi * TONES[:, None] * t))
            kp = finger.keypoint_positions + displacement(finger.keypoint_positions, u[i], finger)
            pick = rng.choice(len(surf), size=cloud_points, replace=False)
            cloud = surf[pick] + displacement(surf[pick], u[i], finger)
            vis = np.ones(finger.n_keypoints, bool) if visible else np.zeros(finger.n_keypoints, bool)
            if visible and i % 5 == 1:
                vis[i % finger.n_keypoints] = False
            vis[HIDDEN_MARKER] = False  # one marker the camera never sees
            if dead_mic is not None:
                clip[dead_mic] = 0.0
            w.append(Sample(audio=(clip * 32767).astype(np.int16),
                            servo_positions=np.round(2048 + 400 * u[i]).astype(int),
                            keypoints=kp, keypoint_visible=vis, cloud=cloud, timestamp=0.25 * i,
                            trajectory=i // 30,
                            mesh_vertices=finger.vertices + displacement(finger.vertices, u[i], finger)))
    return u


@pytest.fixture(scope="session")
def learnable(tmp_path_factory):
    """(path, latents) of a 60-sample learnable dataset (written once per session)."""
    path = tmp_path_factory.mktemp("models") / "learnable.h5"
    u = make_learnable_dataset(path)
    return path, u


@pytest.fixture(scope="session")
def no_keypoints(tmp_path_factory):
    """Path of a dataset whose markers are never visible."""
    path = tmp_path_factory.mktemp("models") / "no_keypoints.h5"
    make_learnable_dataset(path, n=20, visible=False)
    return path


def train_poem(ds, *, epochs: int, eval_anchors: int, **poem):
    """POE-M trained on the training split of ``ds`` (80:20 fit/validation); ``poem`` sets config fields."""
    from poe.data import validation_split
    from poe.models import POEM

    cfg = fast_config("poem", epochs=epochs, patience=epochs, batch_size=16)
    cfg.poem.eval_anchors = eval_anchors
    for key, value in poem.items():
        setattr(cfg.poem, key, value)
    from poe.models.train import seed_everything

    seed_everything(cfg.train.seed)  # as train_run does: the network's initialisation, whatever ran before
    model = POEM(cfg, ds.finger)
    fit, val = validation_split(ds.split["train"], 0.2)
    info = model.fit(ds, fit, val)
    return model, info


@pytest.fixture(scope="session")
def fitted_poem(learnable):
    """(dataset, POE-M, fit info): POE-M trained once per session on the learnable dataset."""
    from poe.data import PoeDataset

    path, _ = learnable
    ds = PoeDataset(path)
    model, info = train_poem(ds, epochs=120, eval_anchors=6)
    yield ds, model, info
    ds.close()


def fast_config(model: str, **train):
    """A RunConfig for tests: few epochs, no progress bar, CPU."""
    from poe.models import RunConfig, TrainConfig

    t = dict(epochs=30, batch_size=16, lr=3e-3, patience=30, progress=False, device="cpu", val_chamfer=False)
    t.update(train)
    return RunConfig(name=f"test_{model}", model=model, train=TrainConfig(**t))


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Run the model tests on one torch thread (small networks; robust on a shared 2-core CI box)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
