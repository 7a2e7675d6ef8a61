"""``task: high_rate``: shape error at the newest audio sample while the finger moves (issue 27).

The task's dataset (``data:``) is the static twin; the moving-twin streams are simulated from the same
``SimConfig`` (:mod:`poe.sim.moving`, same finger, device constants and background), ``train_streams``
for training and ``test_streams`` for scoring. For every feature kind:

- **today's pipeline**: POE-M (``model_config``) trained on the static samples (0.25 s clips), scored
  on the static test samples and on the test streams (0.25 s windows every ``baseline_hop_s``);
- **short windows**: POE-M trained on windows of each ``windows_s`` cut from the training streams
  (ending at every camera frame, labelled with that frame's markers: :func:`poe.data.stream_windows.window_dataset`),
  scored on the test streams every ``hops_s``, raw and through the constant-velocity Kalman filter on
  its key points (:class:`poe.models.temporal.ConstantVelocityKalman`).

Every stream estimate is scored against the ground-truth shape **at the newest audio sample** of its
window (also, for reference, at the window centre): the mean distance (mm) of the predicted envelope's
outer-wall and tip vertices to the same vertices of the true mesh. Meshes of a stream are solved frame
after frame with the live path's warm start (:class:`poe.models.proprioceptor.ShapeStream`).
Intervals: 95 % paired bootstrap over ``block_s`` blocks of the test streams (window errors within a
block are strongly correlated, the blocks are the units), and over samples for the static test set.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..sim.motion import MotionConfig
from ..sim.motion_contact import StreamContactConfig
from .registry import Task, register

logger = logging.getLogger(__name__)

__all__ = ["HighRateConfig", "run_high_rate", "evaluate_stream", "envelope_error"]

OUTPUT_FILES = ("results.json", "table.md", "error_vs_latency.png")


@dataclass
class HighRateConfig:
    """The ``high_rate:`` section."""

    model_config: str = "configs/poem.yaml"
    model_overrides: list[str] = field(default_factory=list)
    motion: MotionConfig = field(default_factory=lambda: MotionConfig(duration_s=12.0))
    contact: StreamContactConfig = field(default_factory=StreamContactConfig)   # opt-in contact episodes
    train_streams: int = 4
    test_streams: int = 1
    stream_root: str = "data/sim/streams"
    windows_s: list[float] = field(default_factory=lambda: [0.02, 0.05, 0.1, 0.25])
    hops_s: list[float] = field(default_factory=lambda: [0.01])
    kinds: list[str] = field(default_factory=lambda: ["power", "power_relative"])
    baseline_window_s: float = 0.25
    baseline_hop_s: float = 0.0315
    kalman_accel_std: float = 2000.0   # mm / s^1.5
    kalman_meas_std: float = 3.0       # mm
    block_s: float = 1.0
    n_resamples: int = 2000
    timing_frames: int = 100           # frames timed one by one (features + key points + ARAP) per setting
    causal_frames: int = 0             # > 0: also a causal sequence model over this many feature frames (poe.models.causal)
    causal_epochs: int = 150

    def __post_init__(self) -> None:
        if self.train_streams < 1 or self.test_streams < 1:
            raise ValueError(f"train_streams, test_streams: expected >= 1, got {self.train_streams}, {self.test_streams}")
        if not self.windows_s or min(self.windows_s) <= 0 or not self.hops_s or min(self.hops_s) <= 0:
            raise ValueError("windows_s, hops_s: expected non-empty lists of positive seconds")


def envelope_error(finger, predicted, truth_full) -> float:
    """Mean distance (mm) of the envelope's outer-wall and tip vertices of ``predicted`` (ne, 3) to the
    same vertices of the full-mesh ``truth_full`` (n, 3)."""
    env = finger.envelope
    ok = np.asarray(env.full_ids) >= 0
    d = np.asarray(predicted)[ok] - np.asarray(truth_full)[np.asarray(env.full_ids)[ok]]
    return float(np.linalg.norm(d, axis=1).mean())


def evaluate_stream(model, stream, window_s: float, hop_s: float, kalman: dict | None, timing_frames: int = 0,
                    causal=None) -> dict:
    """Score ``model`` on windows of ``stream`` (a :class:`poe.data.stream.StreamFile`) every ``hop_s``.

    ``causal``: a :class:`poe.models.causal.CausalKeypointModel` over the window features on this hop
    grid replaces the model's key points (its mesher still meshes them).
    Returns arrays ``t`` (newest-sample times, s), ``error`` (at the newest sample), ``error_centre``,
    and ``frame_ms`` (per-frame compute of the first ``timing_frames`` frames, features to mesh).
    """
    from ..models.proprioceptor import Proprioceptor
    from ..models.temporal import ConstantVelocityKalman

    sr = stream.sr
    n_win, hop = int(round(window_s * sr)), max(1, int(round(hop_s * sr)))
    ends = np.arange(n_win, stream.n_audio + 1, hop)
    needs = model.input.needs_reference
    p = Proprioceptor(model, stream.background, sr, background_reference=stream.background_reference if needs else None)
    fx = p.extractor
    wins = np.stack([stream.window(int(e), n_win)[0] for e in ends])
    refs = np.stack([stream.window(int(e), n_win)[1] for e in ends]) if fx.needs_reference else None
    X = fx.transform_batch(wins, reference=refs)
    kp = model.predict_keypoints(X)
    if causal is not None:
        from ..models.causal import frame_sequences

        kp = np.where(np.isnan(kp), np.nan, causal.predict(frame_sequences(X, causal.k)))
    t = ends / sr
    if kalman is not None:
        kf = ConstantVelocityKalman(kp[0].size, **kalman)
        shape = kp.shape
        kp = kf.filter(kp.reshape(len(kp), -1), t).reshape(shape)
    s = p.stream()
    meshes = [s.shape_from_keypoints(k) for k in kp]
    truth = stream.mesh_at(t)
    centre = stream.mesh_at(t - 0.5 * n_win / sr)
    err = np.array([envelope_error(model.finger, m, v) for m, v in zip(meshes, truth)])
    err_c = np.array([envelope_error(model.finger, m, v) for m, v in zip(meshes, centre)])
    frame_ms = []
    s2 = p.stream()
    kf2 = ConstantVelocityKalman(kp[0].size, **kalman) if kalman is not None else None
    for j in range(min(timing_frames, len(ends))):
        tic = time.perf_counter()
        ref = None if refs is None else refs[j]
        k = model.predict_keypoints(fx.transform(wins[j], reference=ref)[None])[0]
        if kf2 is not None:
            k = kf2.step(k.ravel(), t[j]).reshape(k.shape)
        s2.shape_from_keypoints(k)
        frame_ms.append(1e3 * (time.perf_counter() - tic))
    return {"t": t, "error": err, "error_centre": err_c, "frame_ms": np.asarray(frame_ms)}


def _train(hr: HighRateConfig, kind: str, ds, out_dir: Path, progress: bool, window_s: float | None = None):
    from ..config import load_config
    from ..models.config import RunConfig
    from ..models.run import train_run

    extra = [] if window_s is None else [f"features.clip_s={window_s}"]     # the live window of the run
    cfg = load_config(RunConfig, hr.model_config, [*hr.model_overrides, f"features.kind={kind}", *extra])
    model, _ = train_run(cfg, ds, out_dir, progress=progress)
    return model


def _stream_files(cfg, hr: HighRateConfig, progress: bool):
    from ..config import load_config
    from ..data.stream import StreamFile
    from ..sim.config import SimConfig
    from ..sim.moving import StreamSimConfig, simulate_streams

    sim = load_config(SimConfig, cfg.data.sim_config, cfg.data.sim_overrides)
    scfg = StreamSimConfig(sim=sim, motion=hr.motion, contact=hr.contact)
    n = hr.train_streams + hr.test_streams
    paths = simulate_streams(scfg, range(n), hr.stream_root, progress=progress)
    return paths[:hr.train_streams], [StreamFile(p) for p in paths[hr.train_streams:]]


def _train_causal(model, train_paths, w: float, h: float, hr: HighRateConfig, seed: int):
    """A :class:`poe.models.causal.CausalKeypointModel` on the training streams: at every camera frame,
    the ``causal_frames`` windows of ``w`` s ending at it every ``h`` s -> its observed markers."""
    from ..data.stream import StreamFile
    from ..models.causal import CausalKeypointModel
    from ..models.proprioceptor import Proprioceptor

    seqs, kps, vis = [], [], []
    for path in train_paths:
        st = StreamFile(path)
        n_win, hop, k = int(round(w * st.sr)), max(1, int(round(h * st.sr))), hr.causal_frames
        p = Proprioceptor(model, st.background, st.sr,
                          background_reference=st.background_reference if model.input.needs_reference else None)
        cam = np.round(st.data.camera_time * st.sr).astype(int)
        ok = np.flatnonzero(cam - (k - 1) * hop - n_win >= 0)
        ends = (cam[ok][:, None] - hop * np.arange(k - 1, -1, -1)[None]).ravel()
        wins = [st.window(int(e), n_win) for e in ends]
        refs = np.stack([r for _, r in wins]) if p.extractor.needs_reference else None
        X = p.extractor.transform_batch(np.stack([a for a, _ in wins]), reference=refs)
        seqs.append(X.reshape(len(ok), k, -1))
        kps.append(st.data.keypoints[ok])
        vis.append(st.data.keypoint_visible[ok])
    S = np.concatenate(seqs)
    cm = CausalKeypointModel(S.shape[2], model.finger.n_keypoints, hr.causal_frames,
                             np.asarray(model.finger.keypoint_positions), seed=seed)
    return cm.fit(S, np.concatenate(kps), np.concatenate(vis), epochs=hr.causal_epochs)


def _score_streams(model, tests, w, h, kalman, hr, causal=None):
    parts = [evaluate_stream(model, s, w, h, kalman, hr.timing_frames if i == 0 else 0, causal)
             for i, s in enumerate(tests)]
    blocks = np.concatenate([i * 100000 + np.floor(p["t"] / hr.block_s).astype(int) for i, p in enumerate(parts)])
    err = np.concatenate([p["error"] for p in parts])
    err_c = np.concatenate([p["error_centre"] for p in parts])
    ub = np.unique(blocks)
    return {"window_s": w, "hop_s": h, "kalman": kalman is not None, "n_windows": int(len(err)),
            "mean": float(err.mean()), "mean_centre": float(err_c.mean()),
            "block_means": [float(err[blocks == b].mean()) for b in ub], "blocks": ub.tolist(),
            "frame_ms_p50": float(np.median(parts[0]["frame_ms"])) if len(parts[0]["frame_ms"]) else None,
            "frame_ms_p95": float(np.percentile(parts[0]["frame_ms"], 95)) if len(parts[0]["frame_ms"]) else None}


def run_high_rate(cfg, ds, out_dir, progress: bool = True) -> dict:
    """Run the experiment (module doc); writes ``results.json``, ``table.md`` and the figure."""
    from ..data.stream_windows import window_dataset
    from ..data import open_dataset

    hr: HighRateConfig = cfg.high_rate
    out = Path(out_dir)
    tic = time.perf_counter()
    train_paths, tests = _stream_files(cfg, hr, progress)
    t_streams = time.perf_counter() - tic
    kalman = {"accel_std": hr.kalman_accel_std, "meas_std": hr.kalman_meas_std}
    rows, static = [], {}
    test_idx = np.asarray(ds.split["test"])
    for kind in hr.kinds:
        base = _train(hr, kind, ds, out / "models" / f"static_{kind}", progress)
        X = base.inputs(ds, test_idx)
        meshes = base.predict_meshes(X)
        static[kind] = [envelope_error(ds.finger, m, ds.mesh_vertices(int(i))) for m, i in zip(meshes, test_idx)]
        for kal in (None, kalman):
            r = _score_streams(base, tests, hr.baseline_window_s, hr.baseline_hop_s, kal, hr)
            rows.append({"kind": kind, "model": "static 0.25 s (today)", **r})
        for w in hr.windows_s:
            wpath = out / "windows" / f"w{int(round(w * 1000)):03d}ms.h5"
            if not wpath.exists():
                window_dataset(train_paths, w, wpath, split_seed=cfg.seed)
            with open_dataset(wpath) as wds:
                model = _train(hr, kind, wds, out / "models" / f"{kind}_w{int(round(w * 1000)):03d}ms", progress, w)
                n_train = len(wds.split["train"])
            for h in hr.hops_s:
                for kal in (None, kalman):
                    r = _score_streams(model, tests, w, h, kal, hr)
                    rows.append({"kind": kind, "model": f"moving {int(round(w * 1000))} ms", "n_train": n_train, **r})
                if hr.causal_frames > 0:   # the causal sequence model over this window's features
                    cm = _train_causal(model, train_paths, w, h, hr, cfg.seed)
                    r = _score_streams(model, tests, w, h, None, hr, causal=cm)
                    rows.append({"kind": kind, "model": f"moving {int(round(w * 1000))} ms causal {hr.causal_frames}",
                                 "n_train": n_train, **r})
            logger.info("high_rate: %s %.3f s done (%.0f s)", kind, w, time.perf_counter() - tic)
    results = _summarise(hr, rows, static)
    results.update({"stream_s": t_streams, "wall_s": time.perf_counter() - tic, "n_static_test": int(len(test_idx)),
                    "n_static_train": int(len(ds.split["train"])), "config": dataclasses.asdict(hr)})
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    from .high_rate_report import high_rate_markdown, plot_error_vs_latency

    (out / "table.md").write_text(high_rate_markdown(results))
    plot_error_vs_latency(results, out / "error_vs_latency.png")
    return results


def _summarise(hr: HighRateConfig, rows: list, static: dict) -> dict:
    """Intervals: each row's mean (block bootstrap), its difference to today's pipeline on the moving
    data (paired over blocks) and its ratio to today's pipeline on static samples."""
    from ..eval.bootstrap import group_bootstrap, paired_bootstrap

    R = hr.n_resamples
    for r in rows:
        b = np.asarray(r["block_means"])
        r["ci95"] = list(paired_bootstrap(b, np.zeros_like(b), n_resamples=R).ci95)
        base = next(x for x in rows if x["kind"] == r["kind"] and x["model"].startswith("static") and not x["kalman"])
        common = sorted(set(r["blocks"]) & set(base["blocks"]))      # blocks both have windows in
        bx = np.array([r["block_means"][r["blocks"].index(u)] for u in common])
        by = np.array([base["block_means"][base["blocks"].index(u)] for u in common])
        d = paired_bootstrap(bx, by, n_resamples=R)
        r["vs_today_moving"] = {"difference": d.difference, "ci95": list(d.ci95)}
        s = np.asarray(static[r["kind"]])
        g = group_bootstrap(b, s, n_resamples=R)
        r["vs_today_static"] = {"ratio": float(b.mean() / s.mean()), "difference": g.difference, "ci95": list(g.ci95),
                                "ratio_ci95": _ratio_interval(b, s, R)}
        if " causal " in r["model"]:   # against the same window's per-window estimate, raw and Kalman-filtered
            same = r["model"].split(" causal ")[0]
            for kal in (False, True):
                other = next(x for x in rows if x["kind"] == r["kind"] and x["model"] == same and x["kalman"] is kal
                             and x["hop_s"] == r["hop_s"])
                d = paired_bootstrap(b, np.asarray(other["block_means"]), n_resamples=R)
                r["vs_kalman" if kal else "vs_raw"] = {"difference": d.difference, "ci95": list(d.ci95)}
    st = {k: {"mean": float(np.mean(v)), "ci95": list(paired_bootstrap(np.asarray(v), np.zeros(len(v)),
                                                                       n_resamples=R).ci95), "n": len(v)}
          for k, v in static.items()}
    return {"rows": rows, "static": st}


def _ratio_interval(x: np.ndarray, y: np.ndarray, n_resamples: int, seed: int = 0) -> list:
    """95 % percentile interval of mean(x) / mean(y), x and y resampled independently."""
    rng = np.random.default_rng(seed)
    rx = x[rng.integers(0, len(x), (n_resamples, len(x)))].mean(axis=1)
    ry = y[rng.integers(0, len(y), (n_resamples, len(y)))].mean(axis=1)
    return [float(v) for v in np.percentile(rx / ry, [2.5, 97.5])]


def _run_task(cfg, ds, out_dir: Path, progress: bool) -> dict:
    return run_high_rate(cfg, ds, out_dir, progress=progress)


TASK = register(Task("high_rate", {"high_rate": HighRateConfig}, _run_task, OUTPUT_FILES,
                     "shape error at the newest audio sample of a moving finger vs window and hop (issue 27)",
                     needs_mesh=True))
