"""``task: gripper_table`` dispatches through poe-eval on a tiny gripper; the GripperProprioceptor
of its runs equals each finger's Proprioceptor on that finger's separated file."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from poe.cli import evaluate

REPO = Path(__file__).resolve().parents[2]
FAST = ["train.epochs=2", "train.max_minutes=0", "poem.eval_anchors=2", "poem.anchor_iters=5", "poem.max_iters=3"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gt")
    sim = ["sim.n_samples=10", "sim.trajectory.samples_per_trajectory=5", "sim.camera.n_points=150",
           "gripper.n_fingers=2", "grasp.probability=1.0"]
    args = ["--config", str(REPO / "configs/gripper_table.yaml"), "--no-progress", f"out_dir={tmp}",
            f"gripper_table.data_dir={tmp / 'data'}", f"gripper_table.sim_config={REPO / 'configs/sim/gripper_tiny.yaml'}",
            "gripper_table.sim_overrides=[" + ", ".join(sim) + "]", "gripper_table.train_overrides=[" + ", ".join(FAST) + "]",
            "gripper_table.n_points=200", "gripper_table.bootstrap_resamples=50", "gripper_table.figure=false",
            "gripper_table.conditions=[{label: alone transfer, crosstalk: false, scheme: independent, kind: transfer},"
            " {label: slots transfer, crosstalk: true, scheme: slots, kind: transfer},"
            " {label: all drives, crosstalk: true, scheme: independent, kind: transfer, references: all}]"]
    assert evaluate.main(args) == 0
    return tmp / "gripper_table"


def test_rows_and_intervals(run):
    res = json.loads((run / "results.json").read_text())
    rows = {(r["method"], r["condition"], r["finger"]): r for r in res["rows"]}
    assert set(rows) == {("Position-KNN", "any", 0), ("Position-KNN", "any", 1), ("POE-M", "alone transfer", 0),
                         ("POE-M", "alone transfer", 1), ("POE-M", "slots transfer", 0), ("POE-M", "slots transfer", 1),
                         ("POE-M", "all drives", 0), ("POE-M", "all drives", 1)}
    assert rows[("POE-M", "all drives", 0)]["baseline"] == "alone transfer"
    r = rows[("POE-M", "slots transfer", 1)]
    assert r["baseline"] == "alone transfer" and r["diff_ci95"][0] <= r["diff"] <= r["diff_ci95"][1]
    x = np.asarray(res["per_sample"]["POE-M slots transfer|1"])
    y = np.asarray(res["per_sample"]["POE-M alone transfer|1"])
    assert r["diff"] == pytest.approx(x.mean() - y.mean())
    assert "| POE-M | slots transfer | 1 |" in (run / "table.md").read_text()


def test_gripper_proprioceptor_matches_the_fingers(run):
    from poe.audio.excitation import ExcitationConfig
    from poe.data import PoeDataset
    from poe.data.gripper import GripperDataset
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    fingers = [Proprioceptor.from_run(run / "slots_transfer" / f"finger_{i}" / "models" / "poe_m") for i in range(2)]
    with GripperDataset(run / "data" / "crosstalk_slots") as g:
        gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots"), poses=g.poses)
        meshes = gp.meshes(g.audio(3), g.reference(3))
        palm = gp.meshes_palm(g.audio(3), g.reference(3))
        for i in range(2):
            with PoeDataset(run / "data" / "crosstalk_slots" / f"separated_{i}.h5") as sep:
                np.testing.assert_allclose(meshes[i], fingers[i].mesh(sep.audio(3), sep.reference(3)), atol=1e-9)
            np.testing.assert_allclose(palm[i], g.poses[i].to_palm(meshes[i]))
    with pytest.raises(ValueError, match=r"channels\[1\]: expected 6 channels \(finger 1's microphones\), got 5"):
        GripperProprioceptor(fingers, channels=[range(6), range(6, 11)])


def test_all_drives_files_and_proprioceptor(run):
    """``references: all``: each finger's file holds every loopback, own first; its features take every
    drive (other_drives = N - 1), and the GripperProprioceptor's default rows give the same meshes."""
    from poe.data import PoeDataset
    from poe.data.gripper import GripperDataset
    from poe.models.gripper import GripperProprioceptor, default_reference_rows
    from poe.models.proprioceptor import Proprioceptor

    d = run / "data" / "crosstalk_independent"
    fingers = [Proprioceptor.from_run(run / "all_drives" / f"finger_{i}" / "models" / "poe_m") for i in range(2)]
    assert [p.extractor.config.other_drives for p in fingers] == [1, 1]
    with GripperDataset(d) as g:
        gp = GripperProprioceptor(fingers, poses=g.poses)
        assert [list(r) for r in gp.reference_channels] == [[0, 1], [1, 0]]
        meshes = gp.meshes(g.audio(4), g.reference(4))
        for i in range(2):
            with PoeDataset(d / f"all_drives_{i}.h5") as a:
                want = np.concatenate([g.finger(i).reference(4), g.finger(1 - i).reference(4)])
                np.testing.assert_array_equal(a.reference(4), want)
                np.testing.assert_array_equal(a.background_reference,
                                              np.concatenate([g.finger(i).background_reference,
                                                              g.finger(1 - i).background_reference]))
                np.testing.assert_array_equal(a.audio(4), g.finger(i).audio(4))
                np.testing.assert_allclose(meshes[i], fingers[i].mesh(a.audio(4), a.reference(4)), atol=1e-9)
    assert default_reference_rows(2, 3, 2) == [2, 0, 1] and default_reference_rows(1, 3) == [1]
    with pytest.raises(ValueError, match=r"other_drives: expected 0 or n_fingers - 1 = 2 \(every other finger's "
                                         r"speaker\) for the default reference rows, got 1; pass reference_channels"):
        default_reference_rows(0, 3, 1)


def _fingers_and_data(run, condition="slots_transfer", data="crosstalk_slots"):
    from poe.data.gripper import GripperDataset
    from poe.models.proprioceptor import Proprioceptor

    fingers = [Proprioceptor.from_run(run / condition / f"finger_{i}" / "models" / "poe_m") for i in range(2)]
    return fingers, GripperDataset(run / "data" / data)


def test_batched_steps_equal_each_finger_alone(run):
    """The batched features and the one ARAP batch give every finger, bit for bit, what its own
    Proprioceptor gives on its separated part (oracle: the finger-by-finger path)."""
    from poe.audio.excitation import ExcitationConfig
    from poe.models.gripper import GripperProprioceptor

    fingers, g = _fingers_and_data(run)
    with g:
        ex = ExcitationConfig(scheme="slots")
        gp = GripperProprioceptor(fingers, excitation=ex)
        assert gp.batched is not None
        for k in (0, 3, 7):
            parts = gp.split(g.audio(k), g.reference(k))
            feats = gp.features(g.audio(k), g.reference(k))
            meshes = gp.meshes(g.audio(k), g.reference(k))
            for i, (p, (c, r)) in enumerate(zip(fingers, parts)):
                np.testing.assert_array_equal(feats[i], p.usable_features(c, r))
                np.testing.assert_array_equal(meshes[i], p.mesh(c, r))
        slow = GripperProprioceptor(fingers, excitation=ex, batch=False)
        assert slow.batched is None
        for a, b in zip(slow.meshes(g.audio(5), g.reference(5)), gp.meshes(g.audio(5), g.reference(5))):
            np.testing.assert_array_equal(a, b)
        with pytest.raises(ValueError, match=r"features: expected 2 feature vectors \(one per finger\), got 1"):
            gp.meshes_from_features(feats[:1])


def test_batched_stream_equals_per_finger_previous_mesh_solves(run):
    """Streaming: frame 1 as a stateless call, later frames from each finger's previous mesh with
    the gripper's 2 iterations; oracle: each finger's own solver, one finger at a time."""
    from poe.audio.excitation import ExcitationConfig
    from poe.models.gripper import GripperProprioceptor

    fingers, g = _fingers_and_data(run)
    with g:
        gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots"), stream=True, warm_start="mesh")
        prev = [None, None]
        frames = (2, 3, 4, 5)
        for step, k in enumerate(frames):
            got = gp.meshes(g.audio(k), g.reference(k))
            for i, (p, (c, r)) in enumerate(zip(fingers, gp.split(g.audio(k), g.reference(k)))):
                kp = p.model.predict_keypoints(p.usable_features(c, r)[None])[0]
                m = p.model.mesher
                if step == 0:
                    want = p.mesh(c, r)
                else:
                    want = m.solver.solve(m.handle_positions(kp), max_iters=2,   # the gripper's STREAM_ITERS
                                          tol=m.tol, initial=prev[i]).vertices
                np.testing.assert_array_equal(got[i], want)
                prev[i] = want
        assert not np.array_equal(got[0], fingers[0].mesh(*gp.split(g.audio(5), g.reference(5))[0]))
        gp.reset()   # after a reset: a cold frame again
        again = gp.meshes(g.audio(5), g.reference(5))
        np.testing.assert_array_equal(again[0], fingers[0].mesh(*gp.split(g.audio(5), g.reference(5))[0]))
        # the default warm start: one ShapeStream per finger, 2 iterations, damped (oracle: each
        # finger's own stream with those settings; the gripper's streams run in lockstep)
        rot = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots"), stream=True)
        own = [p.stream(2, "damped") for p in fingers]
        for k in frames:
            got = rot.meshes(g.audio(k), g.reference(k))
            for i, (c, r) in enumerate(rot.split(g.audio(k), g.reference(k))):
                np.testing.assert_array_equal(got[i], own[i].mesh(c, r))
        # stream_iters and extrapolation reach each finger's ShapeStream (0: the model's
        # poem.stream_max_iters; oracle: p.stream(), 3 iterations, linear); refused without stream
        three = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots"), stream=True, stream_iters=0,
                                     extrapolation="linear")
        own3 = [p.stream() for p in fingers]
        for k in frames:
            got = three.meshes(g.audio(k), g.reference(k))
            for i, (c, r) in enumerate(three.split(g.audio(k), g.reference(k))):
                np.testing.assert_array_equal(got[i], own3[i].mesh(c, r))
        assert not np.array_equal(got[0], own[0].previous)   # 3 linear iterations are not the default
        with pytest.raises(ValueError, match=r"stream_iters: only with stream=True"):
            GripperProprioceptor(fingers, stream_iters=2)
        with pytest.raises(ValueError, match=r"stream_iters: expected an integer >= 0 \(0: each model's "
                                             r"poem.stream_max_iters\) or None, got -1"):
            GripperProprioceptor(fingers, stream=True, stream_iters=-1)


def test_push_equals_whole_window_features_and_streams(run):
    """push(): a continuous recording in uneven blocks; every window's meshes equal, frame by frame,
    the oracle's: each finger's FeatureExtractor.transform of the window (cut by latest_end), its
    MLP and its own ShapeStream; newest= solves only the newest windows; slots and missing
    references are refused."""
    from poe.audio.excitation import ExcitationConfig
    from poe.models.gripper import GripperProprioceptor

    fingers, g = _fingers_and_data(run, "all_drives", "crosstalk_independent")
    with g:
        rec = np.concatenate([g.audio(k) for k in range(3)], axis=1)
        ref = np.concatenate([g.reference(k) for k in range(3)], axis=1)
    ex = ExcitationConfig(scheme="independent")
    gp = GripperProprioceptor(fingers, excitation=ex, stream=True, hop_s=0.05)
    oracle = GripperProprioceptor(fingers, excitation=ex)
    own = [p.stream(2, "damped") for p in fingers]   # the gripper's stream defaults
    cuts = [0, 1000, 4100, 4101, 6000, 9000, rec.shape[1]]
    n_windows, w = 0, gp.feature_streams[0].window_samples
    hop = gp.feature_streams[0].hop_samples
    assert hop == 840 and w == 3948    # 0.05 s at 16 kHz: 10 FFT hops of 84
    for a, b in zip(cuts[:-1], cuts[1:]):
        done = gp.push(rec[:, a:b], ref[:, a:b])
        for k, meshes in enumerate(done):
            end = gp.latest_end - hop * (len(done) - 1 - k)
            feats = oracle.features(rec[:, end - w:end], ref[:, end - w:end])
            kps = oracle.keypoints(feats)
            for i in range(len(fingers)):
                np.testing.assert_allclose(meshes[i], own[i].shape_from_keypoints(kps[i]), rtol=0, atol=1e-8)
            n_windows += 1
    assert n_windows == 1 + (rec.shape[1] - w) // hop
    gp.reset()
    assert gp.latest_end is None
    assert len(gp.push(rec, ref, newest=2)) == 2   # every window's features, the newest two solved
    assert gp.latest_end == w + hop * (n_windows - 1)
    with pytest.raises(ValueError, match=r"references: finger 0's features \(kind='transfer'\) need the loopback rows"):
        gp.push(rec[:, :100])
    with pytest.raises(ValueError, match=r"block: expected shape \(channels, samples\), got \(100,\)"):
        gp.push(rec[0, :100], ref[:, :100])
    with pytest.raises(ValueError, match=r"newest: expected an integer >= 1 or None, got 0"):
        gp.push(rec[:, :100], ref[:, :100], newest=0)
    with pytest.raises(ValueError, match=r"push: the slots scheme gates each window to its loop"):
        GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots")).push(rec, ref)
    with pytest.raises(ValueError, match=r"hop_s: expected a positive float \(seconds between windows\), got 0"):
        GripperProprioceptor(fingers, hop_s=0)


def test_poe_live_gripper_replay(run, tmp_path):
    """poe-live on a gripper config replaying the gripper dataset: every saved frame equals a streaming
    GripperProprioceptor fed the same windows (cut here from the replayed channels by the frame's
    end), with each finger's background gated to its slot."""
    from poe.audio.excitation import ExcitationConfig, gate_slot
    from poe.cli import live
    from poe.hardware.gripper_live import GripperLiveConfig
    from poe.models import load
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    over = ["gripper.n_fingers=2", "audio.input_channels=16", "audio.reference_channels=[6, 14]",
            "audio.channel_maps=[[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13]]", "audio.excitation.scheme=slots",
            "max_frames=3", "hop_s=0.05", f"output={tmp_path / 'frames'}"]
    assert live.main(["--run", str(run / "slots_transfer"), "--config", str(REPO / "configs/gripper_live.yaml"),
                      "--replay", str(run / "data" / "crosstalk_slots"), *over]) == 0
    frames = [np.load(tmp_path / "frames" / f"frame_{k:06d}.npz") for k in range(3)]
    from poe.config import load_config

    cfg = load_config(GripperLiveConfig, REPO / "configs/gripper_live.yaml", over)
    rec = live.gripper_replay_recording(run / "data" / "crosstalk_slots", cfg.audio)
    mics = [c for m in cfg.audio.channel_maps for c in m]
    ex = ExcitationConfig(scheme="slots")
    props = []
    for i in range(2):
        m = load(run / "slots_transfer" / f"finger_{i}" / "models" / "poe_m")
        bg = gate_slot(rec[16000:32000, list(cfg.audio.channel_maps[i])].T, 4000, i, 2, ex.slot_guard)
        ref = gate_slot(rec[16000:32000, [cfg.audio.reference_channels[i]]].T, 4000, i, 2, ex.slot_guard)
        props.append(Proprioceptor(m, bg, 16000, background_reference=ref))
    # oracle: each finger's own stream (batch=False: not in lockstep) with the shipped config's settings
    gp = GripperProprioceptor(props, excitation=ex, stream=True, batch=False, stream_iters=2, extrapolation="damped")
    assert cfg.extrapolation == "damped" and cfg.stream_iters == 2
    for f in frames:
        e = int(f["end_frame"])
        assert e % 16000 == 0 and f["meshes"].shape == (2, len(props[0].model.mesher.rest_vertices), 3)
        want = gp.meshes(rec[e - 4000:e, mics].T, rec[e - 4000:e, list(cfg.audio.reference_channels)].T)
        np.testing.assert_allclose(f["meshes"], np.stack(want), atol=1e-9)
        np.testing.assert_allclose(f["palm"][1], cfg.gripper.mounting_poses()[1].to_palm(want[1]))


def test_poe_live_gripper_replay_with_every_drive(run, tmp_path, monkeypatch):
    """poe-live with models whose features take every finger's drive: each finger's background gets
    every loopback, own first (against a FeatureExtractor built by hand from the background the loop
    recorded), and the saved frames equal a GripperProprioceptor built by hand on the same windows."""
    from poe.audio import FeatureExtractor
    from poe.cli import live
    from poe.config import load_config
    gripper_live = importlib.import_module("poe.hardware.gripper_live")
    from poe.hardware.gripper_live import GripperLiveConfig
    from poe.models.gripper import GripperProprioceptor

    seen = {}
    real = gripper_live._proprioceptor

    def spy(cfg, models, background, refs):
        seen.update(background=np.array(background), refs=np.array(refs))
        seen["gp"] = real(cfg, models, background, refs)
        return seen["gp"]

    monkeypatch.setattr(gripper_live, "_proprioceptor", spy)
    over = ["gripper.n_fingers=2", "audio.input_channels=16", "audio.reference_channels=[6, 14]",
            "audio.channel_maps=[[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13]]", "audio.excitation.scheme=independent",
            "max_frames=3", "hop_s=0.05", f"output={tmp_path / 'frames'}"]
    data = run / "data" / "crosstalk_independent"
    assert live.main(["--run", str(run / "all_drives"), "--config", str(REPO / "configs/gripper_live.yaml"),
                      "--replay", str(data), *over]) == 0
    bg, refs, gp = seen["background"], seen["refs"], seen["gp"]
    assert refs.shape[0] == 2
    for i, p in enumerate(gp.fingers):
        assert p.extractor.config.other_drives == 1
        want = FeatureExtractor(p.extractor.config, bg[6 * i:6 * i + 6],
                                background_reference=refs[[i, 1 - i]]).background_transfer
        np.testing.assert_allclose(p.extractor.background_transfer, want, rtol=1e-12)
    cfg = load_config(GripperLiveConfig, REPO / "configs/gripper_live.yaml", over)
    rec = live.gripper_replay_recording(data, cfg.audio)
    mics = [c for m in cfg.audio.channel_maps for c in m]
    fresh = GripperProprioceptor(gp.fingers, stream=True, stream_iters=cfg.stream_iters,
                                 extrapolation=cfg.extrapolation)   # the windows solved, in order
    w, hop, ends = gp.feature_streams[0].window_samples, gp.feature_streams[0].hop_samples, []
    for k in range(3):   # pushed: the streaming window (3948 samples), warm-started after the first
        f = np.load(tmp_path / "frames" / f"frame_{k:06d}.npz")
        e = int(f["end_frame"])
        ends.append(e)
        want = fresh.meshes(rec[e - w:e, mics].T, rec[e - w:e, list(cfg.audio.reference_channels)].T)
        np.testing.assert_allclose(f["meshes"], np.stack(want), atol=1e-8)
    assert all(b > a and (b - a) % hop == 0 for a, b in zip(ends[:-1], ends[1:]))


def test_gripper_live_ctrl_c_keeps_the_frames(run, tmp_path):
    from poe.config import load_config
    from poe.hardware.gripper_audio import GripperAudio
    from poe.hardware.gripper_live import GripperLiveConfig, run_gripper_live
    from poe.cli import live

    over = ["gripper.n_fingers=2", "audio.input_channels=16", "audio.reference_channels=[6, 14]",
            "audio.channel_maps=[[0, 1, 2, 3, 4, 5], [8, 9, 10, 11, 12, 13]]", "audio.excitation.scheme=slots",
            "hop_s=0.01", f"output={tmp_path / 'frames'}", f"run={run / 'slots_transfer'}"]
    cfg = load_config(GripperLiveConfig, REPO / "configs/gripper_live.yaml", over)
    audio = GripperAudio(cfg.audio, stream_factory=live.gripper_replay_factory(run / "data" / "crosstalk_slots", cfg.audio))

    def stop_at_two(k, meshes):
        if k == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_gripper_live(cfg, audio=audio, on_frame=stop_at_two)
    assert not audio.running
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["frame_000000.npz", "frame_000001.npz"]
    with pytest.raises(FileNotFoundError, match=r"run: no model for finger\(s\)"):
        run_gripper_live(load_config(GripperLiveConfig, REPO / "configs/gripper_live.yaml",
                                     [*over[:-1], f"run={tmp_path}"]))


def test_fast_keypoints_equal_predict_keypoints(run):
    """GripperProprioceptor.keypoints (FastKeypoints, the checks hoisted) gives every finger the bits
    of its own model.predict_keypoints, with and without a dead microphone's features."""
    fingers, g = _fingers_and_data(run)
    from poe.audio.excitation import ExcitationConfig
    from poe.models.gripper import GripperProprioceptor

    with g:
        gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="slots"))
        feats = gp.features(g.audio(4), g.reference(4))
        assert fingers[0].model.handles_dead_mics      # the table trains with microphone dropout
        dead = [f.copy() for f in feats]
        n = len(fingers[0].model.input.config.mic_indices)
        dead[1].reshape(n, -1)[2] = -120.0             # finger 1's mic 2: far below the background
        assert fingers[1].model.dead_mics(dead[1][None])[0, 2]
        for fs in (feats, dead):
            got = gp.keypoints(fs)
            for p, x, kp in zip(fingers, fs, got):
                np.testing.assert_array_equal(kp, p.model.predict_keypoints(np.asarray(x)[None])[0])
        assert not np.array_equal(got[1], gp.keypoints(feats)[1])
        with pytest.raises(ValueError, match=r"inputs: expected shape \(k, \d+\), got \(1, 3\)"):
            gp.keypoints([np.zeros(3), feats[1]])


def test_condition_validation_quotes_what_is_expected():
    from poe.experiments.gripper_table import GripperCondition

    with pytest.raises(ValueError, match=r"gripper_table.conditions\['x'\].references: expected 'own' or 'all', "
                                         r"got 'every'"):
        GripperCondition("x", references="every")
    with pytest.raises(ValueError, match=r"references: 'all' \(the multiple-input transfer\) needs kind "
                                         r"'transfer', got 'power'"):
        GripperCondition("x", kind="power", references="all")
    with pytest.raises(ValueError, match=r"references: 'all' with scheme 'slots'"):
        GripperCondition("x", scheme="slots", references="all")
    assert GripperCondition("x", references="all").references == "all"


def test_baseline_condition_prefers_the_same_scheme():
    """A condition's baseline: the first cross-talk-free condition of its kind and scheme, else the
    first of its kind, else None (oracle: the hand-picked labels)."""
    from poe.experiments.gripper_table import GripperCondition, baseline_condition, default_conditions

    conds = default_conditions()
    by = {c.label: c for c in conds}
    want = {"naive transfer": "alone transfer", "independent transfer": "alone transfer",
            "mls transfer": "alone mls transfer", "mls all-drives transfer": "alone mls transfer",
            "bands transfer": "alone transfer", "naive power": "alone power", "alone mls transfer": "alone mls transfer"}
    for label, base in want.items():
        assert baseline_condition(conds, by[label]).label == base, label
    assert baseline_condition(conds[2:], GripperCondition("x", True, "same", "power")) is None
