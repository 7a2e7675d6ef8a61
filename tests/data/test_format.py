import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from poe.data import DatasetWriter, PoeDataset, Sample, split_indices, validation_split


def test_round_trip(synthetic_dataset, finger):
    path, samples = synthetic_dataset
    with PoeDataset(path) as ds:
        assert len(ds) == len(samples)
        assert ds.sr == 16000 and ds.finger is finger and ds.has_mesh
        assert ds.attrs == {"kind": "synthetic"} and ds.source == "sim"
        np.testing.assert_array_equal(ds.channel_map, np.arange(6))
        for i, s in enumerate(samples):
            np.testing.assert_array_equal(ds.audio(i), s.audio)
            np.testing.assert_array_equal(ds.servo_positions[i], s.servo_positions)
            np.testing.assert_array_equal(ds.keypoint_visible[i], s.keypoint_visible)
            vis = s.keypoint_visible
            np.testing.assert_allclose(ds.keypoints[i][vis], s.keypoints[vis], rtol=1e-6)
            assert np.all(np.isnan(ds.keypoints[i][~vis]))
            np.testing.assert_allclose(ds.cloud(i), s.cloud, rtol=1e-6)
            np.testing.assert_allclose(ds.mesh_vertices(i), s.mesh_vertices, rtol=1e-6)
            assert ds.contact[i] == s.contact and ds.trajectory[i] == s.trajectory
            assert ds.timestamp[i] == pytest.approx(s.timestamp)
        idx = [5, 2, 5, 0]
        np.testing.assert_array_equal(ds.audio_batch(idx), np.stack([samples[i].audio for i in idx]))
        clouds = ds.clouds([3, 1])
        np.testing.assert_allclose(clouds[0], samples[3].cloud, rtol=1e-6)
        back = ds.sample(4)
        np.testing.assert_array_equal(back.audio, samples[4].audio)
        with pytest.raises(IndexError):
            ds.audio(len(samples))


def test_split_is_seeded_80_20_and_stored(synthetic_dataset):
    path, samples = synthetic_dataset
    with PoeDataset(path) as ds:
        expected = split_indices(len(samples), 0.2, 0)
        for k in ("train", "test"):
            np.testing.assert_array_equal(ds.split[k], expected[k])
    s = split_indices(1000, 0.2, 3)
    assert len(s["test"]) == 200 and len(np.intersect1d(s["train"], s["test"])) == 0
    assert np.array_equal(np.union1d(s["train"], s["test"]), np.arange(1000))
    assert not np.array_equal(split_indices(1000, 0.2, 4)["test"], s["test"])
    fit, val = validation_split(s["train"], 0.1)
    assert len(val) == 80 and len(np.intersect1d(fit, val)) == 0 and len(np.intersect1d(val, s["test"])) == 0


def test_torch_dataset_with_workers(synthetic_dataset):
    torch = pytest.importorskip("torch")
    from poe.data import TorchPoeDataset

    path, samples = synthetic_dataset
    tds = TorchPoeDataset(path, indices=[1, 3, 5, 7])
    loader = torch.utils.data.DataLoader(tds, batch_size=None, num_workers=2)
    got = {int(item["index"]): item for item in loader}
    assert sorted(got) == [1, 3, 5, 7]
    np.testing.assert_array_equal(np.asarray(got[3]["audio"]), samples[3].audio)
    with pytest.raises(ValueError, match=r"indices: expected values in \[0, 12\)"):
        TorchPoeDataset(path, indices=[0, 12])


def _edit(path, fn):
    with h5py.File(path, "a") as f:
        fn(f)


@pytest.mark.parametrize("edit, exc, match", [
    (lambda f: f.attrs.__setitem__("format_version", 2), ValueError, "format_version is 2, expected 1"),
    (lambda f: f.attrs.__delitem__("format_version"), ValueError, "missing attribute 'format_version'"),
    (lambda f: f["samples"].__delitem__("servo_positions"), ValueError, "missing field 'samples/servo_positions'"),
    (lambda f: f.__delitem__("audio"), ValueError, "missing field 'audio'"),
    (lambda f: (f["samples"].__delitem__("keypoints"), f["samples"].create_dataset("keypoints", data=np.zeros((12, 6, 3)))),
     ValueError, r"'samples/keypoints': expected shape \(N, 7, 3\)"),
    (lambda f: f["samples"]["servo_positions"].__setitem__(0, [0, 0]) or f["samples"].__delitem__("timestamp") or
     f["samples"].create_dataset("timestamp", data=np.full(12, np.nan)), ValueError, "'samples/timestamp' contains NaN"),
    (lambda f: f["samples"]["keypoints"].__setitem__((0, slice(None)), np.nan) or
     f["samples"]["keypoint_visible"].__setitem__(0, np.ones(7, bool)), ValueError, "NaN for a visible key point"),
    (lambda f: f["audio"].__delitem__("background") or f["audio"].create_dataset("background", data=np.zeros((5, 10))),
     ValueError, r"'audio/background': expected shape \(6, n\)"),
    (lambda f: f["finger"]["vertices"].__setitem__(0, [9, 9, 9]), ValueError, "does not match the mesh"),
])
def test_reader_errors(synthetic_dataset, edit, exc, match):
    path, _ = synthetic_dataset
    _edit(path, edit)
    with pytest.raises(exc, match=match):
        PoeDataset(path)


def test_reader_missing_and_not_hdf5(tmp_path):
    with pytest.raises(FileNotFoundError, match="dataset not found"):
        PoeDataset(tmp_path / "nope.h5")
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(OSError, match="not a readable HDF5 file"):
        PoeDataset(bad)


def test_nan_cloud_is_reported_on_access(synthetic_dataset):
    path, _ = synthetic_dataset
    _edit(path, lambda f: f["samples"]["cloud_points"].__setitem__(0, [np.nan, 0, 0]))
    with PoeDataset(path) as ds:
        with pytest.raises(ValueError, match="cloud_points' of sample 0 contains NaN"):
            ds.cloud(0)


def _sample(finger, rng, **kw):
    base = dict(audio=np.zeros((6, 400), np.int16), servo_positions=[2048, 2048], keypoints=finger.keypoint_positions,
                keypoint_visible=np.ones(7, bool), cloud=rng.normal(size=(20, 3)))
    base.update(kw)
    return Sample(**base)


@pytest.mark.parametrize("kw, match", [
    ({"audio": np.zeros((5, 400), np.int16)}, r"audio: expected shape \(6, n\)"),
    ({"audio": np.zeros((6, 400), np.int32)}, "audio: expected int16 or float32"),
    ({"keypoints": np.zeros((6, 3))}, r"keypoints: expected shape \(7, 3\)"),
    ({"keypoint_visible": np.ones(7, int)}, "keypoint_visible: expected a bool array"),
    ({"cloud": np.zeros((0, 3))}, "empty cloud"),
    ({"cloud": np.full((3, 3), np.nan)}, "cloud: contains NaN"),
    ({"servo_positions": [1.5, 2.0]}, "integer encoder ticks"),
    ({"mesh_vertices": np.zeros((10, 3))}, r"mesh_vertices: expected shape \(2544, 3\)"),
])
def test_writer_validates_samples(tmp_path, finger, kw, match):
    rng = np.random.default_rng(0)
    with DatasetWriter(tmp_path / "w.h5", finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        with pytest.raises(ValueError, match=match):
            w.append(_sample(finger, rng, **kw))


def test_writer_rejects_inconsistent_samples_and_overwrite(tmp_path, finger):
    rng = np.random.default_rng(0)
    path = tmp_path / "w.h5"
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        w.append(_sample(finger, rng))
        with pytest.raises(ValueError, match=r"audio: expected shape \(6, 400\)"):
            w.append(_sample(finger, rng, audio=np.zeros((6, 401), np.int16)))
        with pytest.raises(ValueError, match="mesh_vertices: must be given for every sample or for none"):
            w.append(_sample(finger, rng, mesh_vertices=finger.vertices))
    with pytest.raises(FileExistsError):
        DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16))
    with pytest.raises(ValueError, match="sr"):
        DatasetWriter(tmp_path / "x.h5", finger=finger, sr=0, background=np.zeros((6, 16), np.int16))
    with pytest.raises(ValueError, match="cannot resume: sr is 16000"):
        DatasetWriter(path, finger=finger, sr=8000, background=np.zeros((6, 1600), np.int16), resume=True)


CRASHING_WRITER = textwrap.dedent("""
    import os, sys
    import numpy as np
    from poe.data import DatasetWriter, Sample
    from poe.finger import default_finger
    f = default_finger()
    rng = np.random.default_rng(0)
    w = DatasetWriter(sys.argv[1], finger=f, sr=16000, background=np.zeros((6, 1600), np.int16), resume=True)
    start = len(w)
    for i in range(start, start + 5):
        w.append(Sample(audio=np.full((6, 400), i, np.int16), servo_positions=[i, i], keypoints=f.keypoint_positions,
                        keypoint_visible=np.ones(7, bool), cloud=np.full((10 + i, 3), float(i))))
    # Half of a sixth sample, then a hard crash: no close(), no flush, no exception handling.
    s = w._samples
    s["audio"].resize(start + 6, axis=0)
    s["audio"][start + 5] = 99
    os._exit(1)
""")


def test_interrupted_writer_keeps_completed_samples_and_resumes(tmp_path, finger):
    path = tmp_path / "crash.h5"
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", CRASHING_WRITER, str(path)], capture_output=True, text=True)
        assert proc.returncode == 1, proc.stderr
    with PoeDataset(path) as ds:
        assert len(ds) == 10
        for i in range(10):
            assert np.all(ds.audio(i) == i)
            assert ds.cloud(i).shape == (10 + i, 3) and np.all(ds.cloud(i) == i)
            assert ds.servo_positions[i, 0] == i
        # No split was written (crash before close): it is derived from the seed.
        np.testing.assert_array_equal(ds.split["test"], split_indices(10, 0.2, 0)["test"])


def test_trajectory_split_keeps_trajectories_whole():
    from poe.data import trajectory_split

    rng = np.random.default_rng(0)
    traj = np.repeat(np.arange(40), rng.integers(5, 40, 40))
    s = trajectory_split(traj, 0.2, seed=1)
    assert len(np.intersect1d(s["train"], s["test"])) == 0
    assert np.array_equal(np.union1d(s["train"], s["test"]), np.arange(len(traj)))
    assert not set(traj[s["train"]]) & set(traj[s["test"]])
    # at least the asked share, and less than one more trajectory beyond it
    assert 0.2 * len(traj) <= len(s["test"]) < 0.2 * len(traj) + np.bincount(traj).max()
    assert not np.array_equal(trajectory_split(traj, 0.2, seed=2)["test"], s["test"])
    with pytest.raises(ValueError, match="at least 2 trajectories"):
        trajectory_split(np.zeros(10, int))


def test_file_without_contact_force_reads_it_as_absent(synthetic_dataset):
    path, samples = synthetic_dataset  # written without contact_force, like the collector without a force sensor
    with h5py.File(path, "r") as f:
        assert "contact_force" not in f["samples"]
    with PoeDataset(path) as ds:
        assert ds.contact_force is None and not ds.has_contact_force
        assert ds.sample(0).contact_force is None
        assert "contact_force=False" in repr(ds)


def test_contact_force_round_trips(tmp_path, finger):
    rng = np.random.default_rng(1)
    path = tmp_path / "force.h5"
    forces = [0.0, 1.25, 0.5, 3.0]
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        for k, force in enumerate(forces):
            w.append(_sample(finger, rng, contact=force > 0, contact_depth=force / 2, contact_force=force, timestamp=k))
        with pytest.raises(ValueError, match="contact_force: must be given for every sample or for none"):
            w.append(_sample(finger, rng))
    with h5py.File(path, "r") as f:  # the stored field itself, independent of the reader
        assert f["samples/contact_force"].dtype == np.float32 and f["samples/contact_force"].shape == (4,)
    with PoeDataset(path) as ds:
        assert ds.has_contact_force and ds.contact_force.dtype == np.float32
        np.testing.assert_array_equal(ds.contact_force, np.asarray(forces, np.float32))
        assert ds.sample(1).contact_force == 1.25
    # resuming keeps the rule: a file with forces takes only samples with forces
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16), resume=True) as w:
        with pytest.raises(ValueError, match="this file has contact_force"):
            w.append(_sample(finger, rng))
        w.append(_sample(finger, rng, contact_force=2.0))
    with PoeDataset(path) as ds:
        np.testing.assert_array_equal(ds.contact_force, np.asarray(forces + [2.0], np.float32))


@pytest.mark.parametrize("force, exc, match", [
    (np.nan, ValueError, "contact_force: expected a finite float, got nan"),
    ("1 N", TypeError, "contact_force: expected a number, got str"),
])
def test_writer_validates_contact_force(tmp_path, finger, force, exc, match):
    rng = np.random.default_rng(0)
    with DatasetWriter(tmp_path / "w.h5", finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        with pytest.raises(exc, match=match):
            w.append(_sample(finger, rng, contact_force=force))


def test_reader_names_samples_with_nan_contact_force(tmp_path, finger):
    rng = np.random.default_rng(0)
    path = tmp_path / "f.h5"
    with DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        for _ in range(4):
            w.append(_sample(finger, rng, contact_force=1.0))
    _edit(path, lambda f: f["samples/contact_force"].__setitem__(slice(1, 4, 2), np.nan))
    with pytest.raises(ValueError, match=r"'samples/contact_force' contains NaN or inf in samples \[1, 3\]"):
        PoeDataset(path)


def test_audio_format_describes_the_recordings(tmp_path, finger):
    from poe.audio import AudioFormat

    rng = np.random.default_rng(0)
    path = tmp_path / "fmt.h5"
    with DatasetWriter(path, finger=finger, sr=8000, background=np.zeros((6, 4000), np.int16)) as w:
        w.append(_sample(finger, rng, audio=np.zeros((6, 1600), np.int16)))
    with PoeDataset(path) as ds:
        fmt = ds.audio_format
    # 1600 samples at 8 kHz = 0.2 s; 4000 background samples = 0.5 s
    assert fmt == AudioFormat(sr=8000, n_channels=6, clip_s=0.2, background_s=0.5)
    assert fmt.clip_samples == 1600 and fmt.background_samples == 4000


def test_sample_nan_error_names_the_entries(finger):
    cloud = np.zeros((4, 3))
    cloud[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"cloud: contains NaN or inf at index \[\(2, 1\)\]"):
        _sample(finger, np.random.default_rng(0), cloud=cloud).validated(n_mics=6, n_keypoints=7)


PACED_WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from poe.data import DatasetWriter, Sample
    from poe.finger import default_finger
    f = default_finger()
    w = DatasetWriter(sys.argv[1], finger=f, sr=16000, background=np.zeros((6, 1600), np.int16))
    print("created", flush=True)
    i = 0
    for line in sys.stdin:  # one command per line: a number of samples to append, or "close"
        if line.strip() == "close":
            break
        for _ in range(int(line)):
            w.append(Sample(audio=np.full((6, 400), i, np.int16), servo_positions=[i, i], keypoints=f.keypoint_positions,
                            keypoint_visible=np.ones(7, bool), cloud=np.full((10 + i, 3), float(i)), timestamp=i))
            i += 1
        print(len(w), flush=True)
    w.close()
    print("closed", flush=True)
""")


@pytest.mark.timeout(60)
def test_reader_follows_a_file_being_written(tmp_path, finger):
    path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-c", PACED_WRITER, str(path)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, bufsize=1)

    def command(text):
        proc.stdin.write(text + "\n")
        return proc.stdout.readline().strip()

    try:
        assert proc.stdout.readline().strip() == "created"
        # before the first sample the file is not yet followable: a clear message, not "corrupt"
        with pytest.raises(OSError, match="another process has the file open for writing"):
            PoeDataset(path)
        # a second writer is refused while the first one runs
        with pytest.raises(OSError, match="another process is writing this dataset"):
            DatasetWriter(path, finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16), resume=True)
        assert command("2") == "2"
        with PoeDataset(path) as ds:
            assert ds.swmr and len(ds) == 2
            np.testing.assert_array_equal(ds.timestamp, [0, 1])
            assert command("3") == "5"
            assert len(ds) == 2  # unchanged until refreshed
            assert ds.refresh() == 5 and len(ds) == 5
            for i in range(5):
                assert np.all(ds.audio(i) == i) and ds.cloud(i).shape == (10 + i, 3)
            np.testing.assert_array_equal(ds.servo_positions[:, 0], np.arange(5))
            assert command("close") == "closed"
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with PoeDataset(path) as ds:  # closed normally: a plain read, with the stored split
        assert not ds.swmr and len(ds) == 5
        with h5py.File(path, "r") as f:
            assert int(f["split"].attrs["n_samples"]) == 5
    assert not (tmp_path / "live.h5.writer.lock").exists()


def test_writer_names_the_sample_with_nan_audio(tmp_path, finger):
    rng = np.random.default_rng(0)
    with DatasetWriter(tmp_path / "w.h5", finger=finger, sr=16000, background=np.zeros((6, 1600), np.int16)) as w:
        for _ in range(3):
            w.append(_sample(finger, rng, audio=np.zeros((6, 400), np.float32)))
        audio = np.zeros((6, 400), np.float32)
        audio[4, 17] = np.nan
        with pytest.raises(ValueError, match=r"sample 3: audio: contains NaN or inf at index \[\(4, 17\)\]"):
            w.append(_sample(finger, rng, audio=audio))
        with pytest.raises(TypeError, match="append: expected a poe.data.Sample, got dict"):
            w.append({"audio": audio})
    with pytest.raises(TypeError, match="sr: expected an integer sample rate in Hz, got float"):
        DatasetWriter(tmp_path / "x.h5", finger=finger, sr=16000.0, background=np.zeros((6, 16), np.int16))
