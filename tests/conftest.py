"""Shared fixtures: the default finger and small synthetic format-v1 datasets."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import default_finger


@pytest.fixture(scope="session")
def finger():
    return default_finger()


def make_synthetic_dataset(path, finger, n=12, *, seed=0, mesh=True, n_clip=4000, sr=16000, dtype=np.int16):
    """Write a small format-v1 file with random but well-formed content; returns the samples."""
    from poe.data import DatasetWriter, Sample

    rng = np.random.default_rng(seed)

    def audio(shape):
        x = rng.normal(scale=0.05, size=shape)
        return (x * 32767).astype(np.int16) if dtype == np.int16 else x.astype(np.float32)

    samples = []
    with DatasetWriter(path, finger=finger, sr=sr, background=audio((finger.n_mics, sr)), overwrite=True,
                       attrs={"kind": "synthetic"}) as w:
        for i in range(n):
            vis = rng.random(finger.n_keypoints) > 0.2
            kp = finger.keypoint_positions + rng.normal(size=(finger.n_keypoints, 3))
            s = Sample(audio=audio((finger.n_mics, n_clip)), servo_positions=rng.integers(1500, 2600, 2),
                       keypoints=kp, keypoint_visible=vis, cloud=rng.normal(size=(50 + 3 * i, 3)) * 10,
                       timestamp=0.1 * i, trajectory=i // 4, contact=bool(i % 3 == 0),
                       contact_point=rng.normal(size=3) if i % 3 == 0 else None, contact_depth=float(i % 3 == 0),
                       mesh_vertices=finger.vertices + 0.01 * i if mesh else None)
            w.append(s)
            samples.append(s)
    return samples


@pytest.fixture
def synthetic_dataset(tmp_path, finger):
    path = tmp_path / "synthetic.h5"
    samples = make_synthetic_dataset(path, finger)
    return path, samples
