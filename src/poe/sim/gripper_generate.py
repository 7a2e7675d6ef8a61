"""Generate a gripper dataset: one format-v1 file per finger plus the grasp record (data/README.md).

Layout of ``<out>/`` (a directory)::

    gripper.json        config, its hash, mounting poses, the files, units
    finger_0.h5 ...     format-v1 datasets, one per finger, same samples in the same order and split
    grasp.npz           per sample: object shape code, centre, rotation, half extents (NaN: none)

Trajectories run on :func:`poe.parallel.run_jobs` (process pool or Ray); the same config gives
the same files whatever the number of workers. :func:`resynthesize_gripper` makes the audio again
for another excitation scheme or cross-talk setting from the stored states (no FEM).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import shutil
import time
from pathlib import Path

import h5py
import numpy as np

from ..config import config_from_dict, config_hash, config_to_dict
from ..data import DatasetWriter, PoeDataset, Sample
from ..data.gripper import GRASP_FILE, MANIFEST, SHAPE_CODES, finger_file
from .camera import VirtualCamera
from .gripper import FingerAudioState, GripperSimConfig, GripperTwin, gripper_record, grasp_rng
from .grasp import plan_grasp, sample_object
from .shard import single_threaded, trajectory_lengths
from .source import made_by_this_code, twin_source_hash
from .streams import ACOUSTIC_STREAMS, background_streams, trajectory_streams
from .trajectories import plan_trajectory

logger = logging.getLogger(__name__)

__all__ = ["simulate_gripper", "resynthesize_gripper", "simulate_gripper_trajectory"]

_GAP = 5.0


@functools.lru_cache(maxsize=2)
def _twin(cfg_json: str):
    cfg = config_from_dict(GripperSimConfig, json.loads(cfg_json))
    twin = GripperTwin(cfg)
    cams = [VirtualCamera(c.camera, t.finger.faces) for c, t in zip(twin.finger_configs, twin.twins)]
    return cfg, twin, cams


def _object_row(obj) -> np.ndarray:
    row = np.full(1 + 3 + 9 + 3, np.nan)
    if obj is not None:
        row[0] = SHAPE_CODES[obj.shape]
        row[1:4], row[4:13], row[13:16] = obj.centre, np.asarray(obj.rotation).ravel(), obj.half_extents
    return row


def _audio_of(twin, states, rngs, n):
    ys, refs = gripper_record(twin, states, n, rngs)
    am = twin.acoustics[0]
    return [am.to_dtype(y) for y in ys], [am.to_dtype(r) for r in refs]


def simulate_gripper_trajectory(cfg_json: str, tid: int) -> dict:
    """Simulate trajectory ``tid`` of every finger; per-finger lists of sample fields and the object rows."""
    with single_threaded():
        cfg, twin, cams = _twin(cfg_json)
        N, lengths = twin.n_fingers, trajectory_lengths(cfg.sim)
        streams = [trajectory_streams(c.seed, tid) for c in twin.finger_configs]
        obj = sample_object(cfg.grasp, grasp_rng(cfg.sim.seed, tid), twin.rest_surfaces_palm())
        plans = [plan_trajectory(c, lengths[tid], s["trajectory"], episode_rng=s["arm"]) if obj is None
                 else plan_grasp(c, lengths[tid], s["trajectory"], cfg.grasp.close_spread_deg)
                 for c, s in zip(twin.finger_configs, streams)]
        ac = cfg.sim.acoustics
        temps = [ac.temperature + ac.nuisance_scale * s["temperature"].normal(0.0, 0.5) for s in streams]
        twin.reset()
        t0 = tid * (cfg.sim.trajectory.samples_per_trajectory * cfg.sim.trajectory.dt + _GAP)
        out = {"fingers": [[] for _ in range(N)], "object": [], "seconds": [], "finger_contact": []}
        for k in range(lengths[tid]):
            tic = time.perf_counter()
            states = []
            mech = twin.step_fingers([p[k].goal_ticks for p in plans], [s["encoder"] for s in streams], obj)
            for i in range(N):   # each finger's own streams: the same draws as finger by finger
                st = mech[i]
                temps[i] += ac.nuisance("temperature_drift") * streams[i]["temperature"].standard_normal()
                touching = st["force"] > 0
                mesh32 = st["surface"].astype(np.float32)
                cp = st["point"] if touching else np.full(3, np.nan)
                states.append(FingerAudioState(mesh32, touching, cp, st["penetration"] if touching else 0.0,
                                               st["tensions"], temps[i]))
            if cfg.finger_contact.enabled:
                out["finger_contact"].append([[m["finger_force"], m["finger_penetration"]] for m in mech])
            ys, refs = _audio_of(twin, states, [{q: s[q] for q in ACOUSTIC_STREAMS} for s in streams], ac.n_clip)
            for i in range(N):
                st, s = mech[i], states[i]
                kp_ids = np.asarray(twin.twins[i].finger.keypoint_ids)
                cloud, kp, vis = cams[i].observe(st["surface"], kp_ids, streams[i]["camera"])
                out["fingers"][i].append(Sample(
                    audio=ys[i], reference=refs[i], tendon_tension=st["tensions"].astype(np.float32),
                    servo_positions=st["servo_positions"], keypoints=kp, keypoint_visible=vis, cloud=cloud,
                    timestamp=t0 + plans[i][k].time, trajectory=tid, contact=s.contact,
                    contact_point=s.contact_point if s.contact else None, contact_depth=s.contact_depth,
                    contact_force=float(st["force"]), mesh_vertices=s.mesh))
            out["object"].append(_object_row(obj))
            out["seconds"].append(time.perf_counter() - tic)
        return out


def _backgrounds(cfg_json: str, crosstalk=None, excitation=None):
    """Every finger's start-up recording at the centre pose (no object) and its loopback, raw dtype."""
    with single_threaded():
        cfg, twin, _ = _twin(cfg_json)
        rs = [background_streams(c.seed) for c in twin.finger_configs]
        states = []
        for i, t in enumerate(twin.twins):
            t.reset()
            st = twin.step_finger(i, np.full(2, float(cfg.sim.servo.center_tick)), rs[i]["encoder"], None)
            t.reset()
            states.append(FingerAudioState(st["surface"], False, np.full(3, np.nan), 0.0, np.zeros(0),
                                           cfg.sim.acoustics.temperature))
        ys, refs = gripper_record(twin, states, cfg.sim.acoustics.n_background,
                                  [{q: r[q] for q in ACOUSTIC_STREAMS} for r in rs], crosstalk=crosstalk,
                                  excitation=excitation)
        am = twin.acoustics[0]
        return [am.to_dtype(y) for y in ys], [am.to_dtype(r) for r in refs]


def _depths(result, poses, env) -> list:
    """:func:`poe.sim.finger_contact.pair_depths` of every sample of one trajectory's result."""
    from .finger_contact import pair_depths

    fingers = result["fingers"]
    return [pair_depths(np.stack([p.to_palm(env.from_full(f[s].mesh_vertices)) for p, f in zip(poses, fingers)]),
                        env.faces) for s in range(len(fingers[0]))]


def _manifest(cfg: GripperSimConfig, twin: GripperTwin, h: str) -> dict:
    return {"format": "poe-gripper-1", "config": config_to_dict(cfg), "config_hash": h, "twin_source": twin_source_hash(),
            "n_fingers": twin.n_fingers, "n_samples": cfg.sim.n_samples,
            "files": [finger_file(i) for i in range(twin.n_fingers)],
            "mounting_poses": [{"rotation": p.rotation.tolist(), "translation": p.translation.tolist()}
                               for p in twin.poses],
            "units": {"length": "mm", "poses": "finger frame -> palm frame, p_palm = R p + t"}}


def simulate_gripper(cfg: GripperSimConfig, out_dir, *, workers: int = 1, backend: str = "process",
                     progress: bool = True) -> Path:
    """Simulate (or reuse) the gripper dataset of ``cfg`` into directory ``out_dir``; returns it."""
    if not isinstance(cfg, GripperSimConfig):
        raise TypeError(f"cfg: expected a GripperSimConfig, got {type(cfg).__name__}")
    from ..parallel import run_jobs

    out, h = Path(out_dir), config_hash(cfg)
    man = out / MANIFEST
    if man.is_file():
        cached = json.loads(man.read_text())
        if cached.get("config_hash") == h and made_by_this_code(cached.get("twin_source"), out):
            logger.info("reusing gripper dataset %s", out)
            return out
    cfg_json = json.dumps(config_to_dict(cfg), sort_keys=True)
    _, twin, _ = _twin(cfg_json)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    bgs, bg_refs = _backgrounds(cfg_json)
    writers = [DatasetWriter(out / finger_file(i), finger=t.finger, sr=cfg.sim.acoustics.sr, background=bgs[i],
                             background_reference=bg_refs[i], source="sim", overwrite=True, split_seed=cfg.sim.seed,
                             attrs={"generator": "poe.sim.gripper", "gripper_config_hash": h, "finger_index": i,
                                    "config": config_to_dict(twin.finger_configs[i])})
               for i, t in enumerate(twin.twins)]
    n_traj = len(trajectory_lengths(cfg.sim))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.sim.n_samples, unit="sample", desc=f"gripper {cfg.name}")
    done, rows, seconds, depths, fcs = {}, [], [], [], []
    env = twin.twins[0].finger.envelope if cfg.grasp.report_interpenetration else None
    nxt = 0
    try:
        for tid, res in run_jobs(simulate_gripper_trajectory, [(cfg_json, t) for t in range(n_traj)],
                                 backend=backend, workers=workers, threads=1, in_flight=2 * max(workers, 1),
                                 purpose="running gripper trajectories on a Ray cluster"):
            done[tid] = res
            while nxt in done:   # append in trajectory order
                r = done.pop(nxt)
                for i, w in enumerate(writers):
                    for s in r["fingers"][i]:
                        w.append(s)
                rows += r["object"]
                fcs += r["finger_contact"]
                seconds += r["seconds"]
                if env is not None:
                    depths += _depths(r, twin.poses, env)
                if bar is not None:
                    bar.update(len(r["object"]))
                nxt += 1
    finally:
        for w in writers:
            w.close()
        if bar is not None:
            bar.close()
    extra = {}
    if env is not None:
        from .finger_contact import summarise_depths

        extra["interpenetration"] = np.asarray(depths).reshape(len(rows), twin.n_fingers, twin.n_fingers)
        logger.info("finger-finger interpenetration: %s", summarise_depths(extra["interpenetration"]))
    if cfg.finger_contact.enabled:   # (S, N, 2): contact force of the other fingers (N), deepest point (mm)
        extra["finger_contact"] = np.asarray(fcs, dtype=np.float64).reshape(len(rows), twin.n_fingers, 2)
    np.savez(out / GRASP_FILE, object=np.asarray(rows), seconds=np.asarray(seconds), **extra)
    man.write_text(json.dumps(_manifest(cfg, twin, h), indent=1))
    logger.info("wrote gripper dataset %s (%d samples x %d fingers) in %.1f s", out, len(rows), twin.n_fingers,
                time.perf_counter() - tic)
    return out


def resynthesize_gripper(src_dir, out_dir, *, crosstalk=None, excitation=None) -> Path:
    """Copy of gripper dataset ``src_dir`` with every finger's audio made again under another
    cross-talk setting and / or excitation scheme (the states as stored; equals a full simulation)."""
    src, out = Path(src_dir), Path(out_dir)
    man = json.loads((src / MANIFEST).read_text())
    cfg = config_from_dict(GripperSimConfig, man["config"])
    cfg = dataclasses.replace(cfg, crosstalk=crosstalk or cfg.crosstalk, excitation=excitation or cfg.excitation)
    cfg_json = json.dumps(config_to_dict(cfg), sort_keys=True)
    _, twin, _ = _twin(cfg_json)
    N, ac = twin.n_fingers, cfg.sim.acoustics
    dss = [PoeDataset(src / finger_file(i)) for i in range(N)]
    try:
        audio, refs = _resynth_audio(twin, dss, ac)
    finally:
        for d in dss:
            d.close()
    bgs, bg_refs = _backgrounds(cfg_json)
    out.mkdir(parents=True, exist_ok=True)
    for i in range(N):
        tmp = out / (finger_file(i) + ".tmp")
        shutil.copyfile(src / finger_file(i), tmp)
        with h5py.File(tmp, "a") as f:
            f["samples/audio"][...] = np.stack(audio[i])
            f["samples/reference"][...] = np.stack(refs[i])
            f["audio/background"][...] = bgs[i]
            f["audio/background_reference"][...] = bg_refs[i]
        tmp.replace(out / finger_file(i))
    shutil.copyfile(src / GRASP_FILE, out / GRASP_FILE)
    man.update(config=config_to_dict(cfg), config_hash=config_hash(cfg), twin_source=twin_source_hash())
    (out / MANIFEST).write_text(json.dumps(man, indent=1))
    return out


def _resynth_audio(twin, dss, ac):
    N = twin.n_fingers
    audio, refs = [[] for _ in range(N)], [[] for _ in range(N)]
    current, streams, temps = None, None, None
    with single_threaded():
        for k in range(len(dss[0])):
            tid = int(dss[0].trajectory[k])
            if tid != current:
                current = tid
                streams = [trajectory_streams(c.seed, tid) for c in twin.finger_configs]
                temps = [ac.temperature + ac.nuisance_scale * s["temperature"].normal(0.0, 0.5) for s in streams]
            states = []
            for i, d in enumerate(dss):
                temps[i] += ac.nuisance("temperature_drift") * streams[i]["temperature"].standard_normal()
                states.append(FingerAudioState(d.mesh_vertices(k), bool(d.contact[k]), d.contact_point[k],
                                               float(d.contact_depth[k]), d.tendon_tension[k], temps[i]))
            ys, rs = _audio_of(twin, states, [{q: s[q] for q in ACOUSTIC_STREAMS} for s in streams], ac.n_clip)
            for i in range(N):
                audio[i].append(ys[i])
                refs[i].append(rs[i])
    return audio, refs
