"""One random stream per subsystem, and the same dataset whatever the workers, threads and backend."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from poe.config import config_to_dict
from poe.sim import simulate
from poe.sim.streams import STREAM_KEYS, trajectory_streams
from poe.sim.testing import tiny_config
from poe.sim.trajectories import plan_trajectory

_SMALL = {"n_samples": 8, "trajectory": {"samples_per_trajectory": 4}, "camera": {"n_points": 300},
          "contact": {"episode_probability": 0.6}}


def _cfg(**sections):
    data = json.loads(json.dumps(_SMALL))
    for key, value in sections.items():
        data.setdefault(key, {}).update(value) if isinstance(value, dict) else data.__setitem__(key, value)
    return tiny_config(**data)


def _arrays(path) -> dict[str, np.ndarray]:
    """Every per-sample and audio array of a format-v1 file (the split and attributes aside)."""
    out = {}
    with h5py.File(path, "r") as f:
        for group in ("samples", "audio"):
            for name, ds in f[group].items():
                out[f"{group}/{name}"] = np.asarray(ds)
    return out


def _assert_same(a: dict, b: dict, names=None) -> None:
    names = sorted(a) if names is None else names
    assert sorted(a) == sorted(b)
    for name in names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    path = simulate(_cfg(), out_path=tmp_path_factory.mktemp("streams") / "base.h5", workers=1, progress=False)
    return _arrays(path)


_NOT_AUDIO = ["samples/servo_positions", "samples/mesh_vertices", "samples/cloud_points", "samples/cloud_offsets",
              "samples/keypoints", "samples/keypoint_visible", "samples/contact", "samples/contact_point",
              "samples/contact_force", "samples/contact_depth", "samples/timestamp", "samples/trajectory"]
_AUDIO = ["samples/audio", "samples/reference", "audio/background", "audio/background_reference"]


def test_stream_keys_are_distinct():
    assert len(set(STREAM_KEYS.values())) == len(STREAM_KEYS)
    a, b = trajectory_streams(0, 3), trajectory_streams(0, 3)
    assert a["encoder"].standard_normal() == b["encoder"].standard_normal()
    assert a["camera"].standard_normal() != a["encoder"].standard_normal()


def test_acoustic_settings_leave_servo_shapes_and_clouds_identical(baseline, tmp_path):
    cfg = _cfg(acoustics={"nuisance_scale": 0.0, "servo_noise": 0.01, "speaker_f0": 600.0})
    other = _arrays(simulate(cfg, out_path=tmp_path / "quiet.h5", workers=1, progress=False))
    _assert_same(baseline, other, _NOT_AUDIO)
    assert not np.array_equal(baseline["samples/audio"], other["samples/audio"])
    # the drive has its own stream: the same excitation whatever the nuisance levels (the speaker's f0 aside)
    cfg = _cfg(acoustics={"room_noise": 0.03, "self_noise": 0.0, "servo_noise": 0.0})
    other = _arrays(simulate(cfg, out_path=tmp_path / "noisy.h5", workers=1, progress=False))
    _assert_same(baseline, other, _NOT_AUDIO + ["samples/reference", "audio/background_reference"])
    assert not np.array_equal(baseline["samples/audio"], other["samples/audio"])


def test_camera_settings_leave_audio_servo_and_shapes_identical(baseline, tmp_path):
    cfg = _cfg(camera={"n_points": 300, "nuisances": False, "depth_noise": 0.3})
    other = _arrays(simulate(cfg, out_path=tmp_path / "cam.h5", workers=1, progress=False))
    _assert_same(baseline, other, _AUDIO + ["samples/servo_positions", "samples/mesh_vertices", "samples/contact"])
    assert not np.array_equal(baseline["samples/cloud_points"], other["samples/cloud_points"])


def test_arm_settings_leave_the_waypoints_identical():
    for tid in range(3):
        a = plan_trajectory(_cfg(), 25, trajectory_streams(0, tid)["trajectory"], trajectory_streams(0, tid)["arm"])
        # a capsule draws one more number per episode, a sweep-free arm fewer: the waypoints stay put
        cfg = _cfg(contact={"travel_scale": 0.5, "shape": "capsule", "sweep_probability": 0.0, "episode_probability": 0.6})
        b = plan_trajectory(cfg, 25, trajectory_streams(0, tid)["trajectory"], trajectory_streams(0, tid)["arm"])
        moves_a = [s.goal_ticks for s in a if s.episode is None]
        moves_b = [s.goal_ticks for s in b if s.episode is None]
        k = min(len(moves_a), len(moves_b))
        np.testing.assert_array_equal(moves_a[:k], moves_b[:k])
        assert any(s.new_contact for s in a)


def test_same_arrays_with_two_workers(baseline, tmp_path):
    _assert_same(baseline, _arrays(simulate(_cfg(), out_path=tmp_path / "w2.h5", workers=2, progress=False)))


_SCRIPT = """
import json, sys
from poe.config import config_from_dict
from poe.sim import SimConfig, simulate
cfg = config_from_dict(SimConfig, json.loads(sys.argv[1]))
simulate(cfg, out_path=sys.argv[2], workers=1, progress=False, backend=sys.argv[3])
"""


@pytest.mark.parametrize("omp", ["1", None])
def test_same_arrays_whatever_the_thread_settings(baseline, tmp_path, omp):
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(var, None)
        if omp is not None:
            env[var] = omp
    out = tmp_path / "sub.h5"
    subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(config_to_dict(_cfg())), str(out), "process"],
                   env=env, check=True, timeout=600)
    _assert_same(baseline, _arrays(out))


def test_same_arrays_with_ray(baseline, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray.h5"
    subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(config_to_dict(_cfg())), str(out), "ray"],
                   check=True, timeout=600)
    _assert_same(baseline, _arrays(out))


def test_resynthesized_audio_equals_a_full_simulation(baseline, tmp_path):
    from poe.sim import resynthesize

    source = tmp_path / "src.h5"
    simulate(_cfg(), out_path=source, workers=1, progress=False)
    new = _cfg(acoustics={"room_noise": 0.03, "servo_noise": 0.004, "temperature_drift": 0.1})
    full = _arrays(simulate(new, out_path=tmp_path / "full.h5", workers=1, progress=False))
    out = resynthesize(source, new.acoustics, tmp_path / "re.h5")
    again = _arrays(out)
    _assert_same(full, again)
    assert not np.array_equal(baseline["samples/audio"], again["samples/audio"])
    from poe.config import config_hash
    from poe.sim.generate import is_complete

    assert is_complete(out, new) and config_hash(new) != config_hash(_cfg())
    with pytest.raises(ValueError, match="sr, background_s and dtype must stay those of the source"):
        resynthesize(source, new.acoustics.__class__(background_s=0.5), tmp_path / "bad.h5")


def test_resynthesized_audio_of_another_clip_length_equals_a_full_simulation(tmp_path):
    """acoustics.clip_s may change: the clips (and the drive) are written at the new length, as a
    full simulation of that config writes them; everything else is the source's."""
    from poe.data import PoeDataset
    from poe.sim import resynthesize

    source = tmp_path / "src.h5"
    simulate(_cfg(), out_path=source, workers=1, progress=False)
    new = _cfg(acoustics={"clip_s": 0.1})
    full = _arrays(simulate(new, out_path=tmp_path / "full.h5", workers=1, progress=False))
    again = _arrays(resynthesize(source, new.acoustics, tmp_path / "re.h5"))
    _assert_same(full, again)
    with PoeDataset(tmp_path / "re.h5") as ds:
        assert ds.n_clip == 1600 and ds.reference_batch([0]).shape == (1, 1, 1600)
        assert ds.audio_format.clip_s == pytest.approx(0.1)
