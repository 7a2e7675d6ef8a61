"""poe-collect / poe-live entry points."""

from __future__ import annotations

import numpy as np
import pytest

from pathlib import Path

from poe.cli import collect as collect_cli
from poe.cli import live as live_cli

# a hung device must fail the test, not the CI run
pytestmark = pytest.mark.timeout(120)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
COLLECT_YAML = str(CONFIGS / "collect.yaml")
LIVE_YAML = str(CONFIGS / "live.yaml")


def test_collect_dry_run_writes_a_readable_dataset_and_resumes(tmp_path):
    from poe.data import open_dataset

    out = tmp_path / "dry.h5"
    args = ["--config", COLLECT_YAML, "--dry-run", "--no-progress", f"output={out}",
            "trajectory.samples=3", "trajectory.dwell_s=0", "servo.profile_velocity=0", "audio.background_s=0.3"]
    assert collect_cli.main(args) == 0
    assert collect_cli.main([*args[:-4], "trajectory.samples=4", *args[-3:]]) == 0
    with open_dataset(out) as ds:
        assert len(ds) == 4 and ds.sr == 16000
        s = ds.sample(3)
        assert s.audio.shape == (6, 4000) and s.keypoint_visible.any() and len(s.cloud) > 1000
    assert (tmp_path / "dry.collect.yaml").is_file()


def test_collect_rejects_a_bad_config(tmp_path, capsys):
    assert collect_cli.main(["--config", COLLECT_YAML, "servo.baudrate=12345"]) == 2
    assert "servo.baudrate: expected one of" in capsys.readouterr().err
    assert collect_cli.main(["--config", COLLECT_YAML, "servo.prot=1"]) == 2
    assert "unknown key 'servo.prot'" in capsys.readouterr().err


def test_collect_without_hardware_fails_cleanly(tmp_path, capsys, caplog):
    args = ["--config", COLLECT_YAML, "--no-progress", f"output={tmp_path / 'x.h5'}", "pointcloud.calibration=null",
            f"servo.port={tmp_path / 'ttyUSB7'}", "audio.device=poe-no-such-device"]
    rc = collect_cli.main(args)
    err = capsys.readouterr().err + caplog.text
    assert rc in (1, 2) and "completed samples are kept" not in err
    assert f"nothing was written ({tmp_path / 'x.h5'} was not created)" in err


def test_live_missing_run_fails_cleanly(tmp_path):
    assert live_cli.main(["--run", str(tmp_path / "nope"), "--config", LIVE_YAML]) == 1


def _played(factory, n: int) -> np.ndarray:
    """The first ``n`` frames (n, 8) a replay stream of ``factory`` delivers to its callback."""
    import time

    got = []
    stream = factory(samplerate=16000, callback=lambda i, o, k, t, s: got.append(i.copy()), channels=(8, 1),
                     dtype="int16", blocksize=0)
    stream.realtime = False
    stream.start()
    while sum(len(g) for g in got) < n:
        time.sleep(0.001)
    stream.stop()
    return np.concatenate(got)[:n]


def test_replay_factory_puts_dataset_audio_on_the_mapped_device_channels(tmp_path):
    from poe.data import DatasetWriter, Sample
    from poe.finger import default_finger

    finger = default_finger()
    path = tmp_path / "rec.h5"
    rng = np.random.default_rng(0)
    bg = rng.integers(-100, 100, (6, 1600)).astype(np.int16)
    clip = rng.integers(-100, 100, (6, 400)).astype(np.int16)
    with DatasetWriter(path, finger=finger, sr=16000, background=bg) as w:
        w.append(Sample(audio=clip, servo_positions=[2048, 2048], keypoints=finger.keypoint_positions,
                        keypoint_visible=np.ones(7, bool), cloud=np.zeros((5, 3))))
    factory = live_cli.replay_factory(path, 8, (7, 6, 5, 4, 3, 2))
    device = _played(factory, 2000)
    np.testing.assert_array_equal(device[:1600, 7], bg[0])
    np.testing.assert_array_equal(device[1600:2000, 2], clip[5])
    assert np.all(device[:, :2] == 0)
    # a file without the speaker drive, for a model that needs it: one line naming the file and field
    with pytest.raises(ValueError, match=r"rec\.h5: has no 'samples/reference' \(recorded without a loopback channel\); "
                                         r"features.kind='transfer' needs the speaker drive$"):
        live_cli.replay_factory(path, 8, (2, 3, 4, 5, 6, 7), (0, 1), require_reference="transfer")


def test_replay_factory_puts_the_reference_on_the_loopback_channels(tmp_path):
    from poe.data import DatasetWriter, Sample, open_dataset
    from poe.finger import default_finger

    finger = default_finger()
    path = tmp_path / "ref.h5"
    rng = np.random.default_rng(1)
    bg, bg_ref = (rng.integers(-100, 100, (k, 1600)).astype(np.int16) for k in (6, 2))
    clip, ref = (rng.integers(-100, 100, (k, 400)).astype(np.int16) for k in (6, 2))
    with DatasetWriter(path, finger=finger, sr=16000, background=bg, background_reference=bg_ref) as w:
        w.append(Sample(audio=clip, reference=ref, servo_positions=[2048, 2048], keypoints=finger.keypoint_positions,
                        keypoint_visible=np.ones(7, bool), cloud=np.zeros((5, 3))))
    factory = live_cli.replay_factory(path, 8, (0, 1, 2, 3, 4, 5), (6, 7), require_reference="transfer")
    with open_dataset(path) as ds:
        assert ds.has_reference
    device = _played(factory, 2000)
    np.testing.assert_array_equal(device[:1600, 6:].T, bg_ref)
    np.testing.assert_array_equal(device[1600:2000, 6:].T, ref)
    np.testing.assert_array_equal(device[1600:2000, :6].T, clip)


def test_collect_train_live_chain_with_a_real_poem_run(tmp_path):
    """poe-collect --dry-run -> a POE-M run (poe.models) -> poe-live --replay, headless frames."""
    from poe.data import open_dataset
    from poe.finger import default_finger
    from poe.models.config import POEMConfig, RunConfig, TrainConfig
    from poe.models.train import train_run

    data = tmp_path / "d.h5"
    assert collect_cli.main(["--config", COLLECT_YAML, "--dry-run", "--no-progress", f"output={data}",
                             "trajectory.samples=10", "trajectory.dwell_s=0", "servo.profile_velocity=0",
                             "audio.settle_s=0.0"]) == 0
    cfg = RunConfig(name="p", model="poem", poem=POEMConfig(max_iters=2, surface_points=300),
                    train=TrainConfig(epochs=1, progress=False, val_chamfer=False, device="cpu"))
    with open_dataset(data) as ds:
        train_run(cfg, ds, tmp_path / "run")
    frames = tmp_path / "frames"
    assert live_cli.main(["--run", str(tmp_path / "run"), "--config", LIVE_YAML, "--replay", str(data),
                          "display=headless", "duration_s=0.8", f"output={frames}"]) == 0
    files = sorted(frames.glob("frame_*.npz"))
    assert files
    finger = default_finger()
    frame = np.load(files[0])
    assert frame["vertices"].shape == finger.envelope.vertices.shape  # POE-M's mesh is the outer envelope
    np.testing.assert_array_equal(frame["faces"], finger.envelope.faces)


def test_collect_resume_with_another_trajectory_is_refused_unless_forced(tmp_path, capsys):
    from poe.data import open_dataset

    out = tmp_path / "dry.h5"
    args = ["--config", COLLECT_YAML, "--dry-run", "--no-progress", f"output={out}", "trajectory.dwell_s=0",
            "servo.profile_velocity=0", "audio.background_s=0.3"]
    assert collect_cli.main([*args, "trajectory.samples=2"]) == 0
    capsys.readouterr()
    # another seed is another trajectory: refused before anything is appended, naming the field
    assert collect_cli.main([*args, "trajectory.samples=3", "trajectory.seed=1"]) == 2
    err = capsys.readouterr().err
    assert "cannot resume: recorded with other settings (trajectory.seed: file 0, config 1)" in err
    assert "--force" in err
    with open_dataset(out) as ds:
        assert len(ds) == 2
    # more samples of the same trajectory is a plain resume; forcing appends the other trajectory
    assert collect_cli.main([*args, "trajectory.samples=3", "trajectory.seed=1", "--force"]) == 0
    with open_dataset(out) as ds:
        assert len(ds) == 3


def test_ctrl_c_reaches_only_the_collector_and_torque_off_is_verified(tmp_path):
    """A real SIGINT to the dry-run collector's process group (what a terminal's Ctrl-C sends)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from poe.data import open_dataset

    pytest.importorskip("dynamixel_sdk")
    out = tmp_path / "dry.h5"
    # -X faulthandler: if it hangs after the SIGINT, a SIGABRT prints every thread's stack into the log
    cmd = [sys.executable, "-X", "faulthandler", "-m", "poe.cli.collect", "--config", COLLECT_YAML, "--dry-run",
           "--no-progress",
           f"output={out}", "trajectory.samples=500", "trajectory.dwell_s=0.02", "audio.background_s=0.3"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)  # its own process group, like a job in a terminal
    try:
        deadline = time.monotonic() + 60
        while True:  # wait until it is collecting (the file follows the writer: SWMR)
            assert proc.poll() is None, proc.stdout.read()
            try:
                with open_dataset(out) as ds:
                    if len(ds) >= 2:
                        break
            except (OSError, ValueError):
                pass
            assert time.monotonic() < deadline, "the dry run wrote no samples within 60 s"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # collector and every child still in its group
        try:
            log, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGABRT)
            log, _ = proc.communicate(timeout=30)
            pytest.fail("the collector still ran 60 s after SIGINT; its threads when aborted:\n" + log)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, log
    # the final message reports what happened per servo, read back over the bus ...
    assert "servo 1: torque off (read back 0); servo 2: torque off (read back 0)" in log, log
    assert "NOT confirmed" not in log and "I/O error" not in log
    # ... and the emulator's own registers, read through its control pipe, agree
    assert "dry run: emulator registers after the run: servo 1 torque_enable=0, servo 2 torque_enable=0" in log, log
    with open_dataset(out) as ds:
        assert len(ds) >= 2


def _dry_run_with_dead_channel(monkeypatch, channel):
    """The dry run's replayed noise recording with one device channel all zeros (an unplugged mic)."""
    from poe.hardware import microphones

    real = microphones.ReplayStream

    def replay(recording, *args, **kwargs):
        recording = np.array(recording)
        recording[:, channel] = 0
        return real(recording, *args, **kwargs)

    monkeypatch.setattr(microphones, "ReplayStream", replay)


def test_collect_refuses_a_dead_mic_in_one_line_unless_allowed(tmp_path, capsys, monkeypatch):
    from poe.data import open_dataset

    _dry_run_with_dead_channel(monkeypatch, 3)  # channel_map [0..5]: device channel 3 is mic4
    out = tmp_path / "dry.h5"
    args = ["--config", COLLECT_YAML, "--dry-run", "--no-progress", f"output={out}", "trajectory.samples=2",
            "trajectory.dwell_s=0", "servo.profile_velocity=0", "audio.background_s=0.3"]
    capsys.readouterr()
    assert collect_cli.main(args) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("poe-collect:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("poe-collect: background: mic4 dead (")
    assert "refusing to collect with a dead microphone (mic4)" in lines[0] and "--allow-bad-mics" in lines[0]
    assert "servo 1: torque off (read back 0); servo 2: torque off (read back 0)" in lines[0]
    assert not out.exists()
    # the flag (or allow_bad_mics=true) lets it run; the samples say which microphone was dead
    assert collect_cli.main([*args, "--allow-bad-mics"]) == 0
    with open_dataset(out) as ds:
        assert len(ds) == 2
        assert [ds.mic_statuses(i) for i in range(2)] == [("ok", "ok", "ok", "dead", "ok", "ok")] * 2


def test_collect_missing_calibration_says_nothing_was_written(tmp_path, capsys):
    out = tmp_path / "x.h5"
    rc = collect_cli.main(["--config", COLLECT_YAML, "--no-progress", f"output={out}",
                           f"pointcloud.calibration={tmp_path / 'missing.yaml'}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.splitlines() == [f"poe-collect: error: calibration file not found: {tmp_path / 'missing.yaml'}; "
                                f"nothing was written ({out} was not created)"]
    assert "kept" not in err and not out.exists()


def test_collect_without_the_hardware_extra_is_one_line(tmp_path, capsys, monkeypatch):
    """No dynamixel-sdk (nor sounddevice): the lazy import fails as it does on a machine without them."""
    import importlib

    import poe._optional as optional

    real = importlib.import_module

    def no_hardware_packages(name, *a, **kw):
        if name in ("dynamixel_sdk", "sounddevice"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **kw)

    monkeypatch.setattr(optional.importlib, "import_module", no_hardware_packages)
    out = tmp_path / "x.h5"
    rc = collect_cli.main(["--config", COLLECT_YAML, "--no-progress", f"output={out}", "pointcloud.calibration=null"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "poe[hardware]" in err and f"nothing was written ({out} was not created)" in err
    assert "kept" not in err


def test_kept_samples_counts_what_the_file_holds(tmp_path, finger):
    from tests.conftest import make_synthetic_dataset

    assert collect_cli.kept_samples(tmp_path / "none.h5") == f"nothing was written ({tmp_path / 'none.h5'} was not created)"
    make_synthetic_dataset(tmp_path / "five.h5", finger, n=5)
    assert collect_cli.kept_samples(tmp_path / "five.h5") == f"the 5 completed sample(s) are kept in {tmp_path / 'five.h5'}"
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    assert collect_cli.kept_samples(tmp_path / "junk.h5") == f"{tmp_path / 'junk.h5'} holds no completed sample"


def test_sigterm_and_ctrl_c_exit_statuses():
    import signal

    assert collect_cli.EXIT_SIGINT == 130 and collect_cli.EXIT_SIGTERM == 143 == 128 + signal.SIGTERM
    assert issubclass(collect_cli.Terminated, KeyboardInterrupt)  # stops the collector as Ctrl-C does
    assert "143" in collect_cli.build_parser().format_help() and "130" in collect_cli.build_parser().format_help()
