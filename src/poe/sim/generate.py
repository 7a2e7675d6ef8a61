"""Generate a twin dataset: shards on a process pool (or Ray), resumable, cached by config hash and
the twin's source (:func:`poe.sim.source.twin_source_hash`: a file made by other twin code is
simulated again, with a warning).

Layout while running (next to the output ``<out>.h5``):

- ``<out>.partial.h5``: the format-v1 file being written (samples appended in shard order);
- ``<out>.shards-<hash>-<source>/shard_00012.npz``: finished shards not yet appended (plain arrays, no pickles).

An interrupted run resumes: the partial file keeps every completed sample, cached shards are
reused, and only the missing shards are simulated again.  When every sample is written the
partial file is renamed to ``<out>.h5``; asking again for the same config returns it at once.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from ..config import config_hash, config_to_dict
from ..data import DatasetWriter, PoeDataset, Sample
from ..finger import finger_from_config
from .config import SimConfig
from .source import made_by_this_code, twin_source_hash
from .shard import background_recording, shard_layout, simulate_shard, trajectory_lengths
from .twin import tendon_preload

logger = logging.getLogger(__name__)

__all__ = ["simulate", "default_output_path", "is_complete"]


def default_output_path(cfg: SimConfig, root: str | Path = "data/sim") -> Path:
    """``<root>/<name>-<config hash>.h5`` (relative to the working directory by default)."""
    return Path(root) / f"{cfg.name}-{config_hash(cfg)}.h5"


def is_complete(path: Path, cfg: SimConfig) -> bool:
    """Whether ``path`` is a finished dataset of exactly this config, made by this twin code
    (a file of this config made by other twin code: False, with a warning)."""
    if not path.is_file():
        return False
    try:
        with PoeDataset(path) as ds:
            if len(ds) != cfg.n_samples or ds.attrs.get("config_hash") != config_hash(cfg):
                return False
            made_by = ds.attrs.get("twin_source")
    except (OSError, ValueError, KeyError):
        return False
    return made_by_this_code(made_by, path)


def _same_config(path: Path, h: str) -> bool:
    """Whether the partial file ``path`` was written for config hash ``h`` by this twin code."""
    try:
        with PoeDataset(path) as ds:
            return ds.attrs.get("config_hash") == h and ds.attrs.get("twin_source") == twin_source_hash()
    except (OSError, ValueError, KeyError):
        return False


def _save_shard(path: Path, arrays: dict) -> None:
    tmp = path.with_name(path.stem + f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _load_shard(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError):
        return None


def _samples(arrays: dict, store_mesh: bool):
    off = arrays["cloud_offsets"]
    for i in range(len(arrays["timestamp"])):
        cp = arrays["contact_point"][i]
        yield Sample(audio=arrays["audio"][i], reference=arrays["reference"][i],
                     tendon_tension=arrays["tendon_tension"][i], servo_positions=arrays["servo_positions"][i],
                     keypoints=arrays["keypoints"][i], keypoint_visible=arrays["keypoint_visible"][i],
                     cloud=arrays["cloud_points"][off[i]:off[i + 1]], timestamp=float(arrays["timestamp"][i]),
                     trajectory=int(arrays["trajectory"][i]), contact=bool(arrays["contact"][i]),
                     contact_point=None if not np.all(np.isfinite(cp)) else cp,
                     contact_depth=float(arrays["contact_depth"][i]),
                     contact_force=float(arrays["contact_force"][i]),
                     mesh_vertices=arrays["mesh_vertices"][i] if store_mesh else None)


def _run_shards(cfg_json: str, todo: list[int], workers: int, backend: str):
    """Yield (shard index, arrays) as shards finish, in any order (:func:`poe.parallel.run_jobs`)."""
    from ..parallel import run_jobs

    for k, arrays in run_jobs(simulate_shard, [(cfg_json, s) for s in todo], backend=backend, workers=workers,
                              threads=1, in_flight=2 * workers, purpose="running twin shards on a Ray cluster"):
        yield todo[k], arrays


def _dataset_attrs(cfg: SimConfig, h: str) -> dict:
    """File attributes of a twin dataset (config, its hash, tendon constants, units; with
    ``randomize``, ``randomized_parameters``: each trajectory's drawn values)."""
    extra = {}
    if cfg.randomize:
        from .randomize import trajectory_parameters

        extra["randomized_parameters"] = [trajectory_parameters(cfg, t) for t in range(len(trajectory_lengths(cfg)))]
    return {**extra, "config": config_to_dict(cfg), "config_hash": h, "generator": "poe.sim", "twin_source": twin_source_hash(),
            "tendon_preload_mm": [float(v) for v in tendon_preload(cfg)],
            "tendon_stiffness_n_per_mm": float(cfg.servo.tendon_stiffness),
            "audio_scale": 1.0 / 32768 if cfg.acoustics.dtype == "int16" else 1.0,
            "units": {"length": "mm", "time": "s", "servo_positions": "XC330 ticks (4096/rev)"}}


def _open_writer(cfg: SimConfig, partial: Path, h: str, finger, cfg_json: str) -> DatasetWriter:
    """The writer of the partial file: resumed when it was written for this config, else new."""
    if partial.exists() and not _same_config(partial, h):
        logger.warning("discarding %s: it was written for another config or by other twin code", partial)
        partial.unlink()
    background, background_reference = background_recording(cfg_json)
    fmt = cfg.acoustics.audio_format(finger.n_mics)
    return DatasetWriter(partial, finger=finger, sr=fmt.sr, background=background, source="sim",
                         background_reference=background_reference,
                         attrs=_dataset_attrs(cfg, h), resume=partial.exists(), overwrite=not partial.exists(),
                         split_seed=cfg.seed)


class _ShardFlusher:
    """Appends finished shards to the writer in shard order (a shard waits for those before it;
    the samples of a half-written shard are skipped) and deletes each shard's file once written."""

    def __init__(self, writer: DatasetWriter, shard_start: np.ndarray, shard_dir: Path, store_mesh: bool):
        self.writer, self.shard_start, self.shard_dir, self.store_mesh = writer, shard_start, shard_dir, store_mesh
        self.next = int(np.searchsorted(shard_start, len(writer), side="right") - 1)
        self.ready: dict = {}
        self.bar = None

    def flush(self) -> None:
        while self.next in self.ready:
            arrays = self.ready.pop(self.next)
            skip = len(self.writer) - int(self.shard_start[self.next])  # samples of a half-written shard
            for k, sample in enumerate(_samples(arrays, self.store_mesh)):
                if k >= skip:
                    self.writer.append(sample)
                    if self.bar is not None:
                        self.bar.update(1)
            (self.shard_dir / f"shard_{self.next:05d}.npz").unlink(missing_ok=True)
            self.next += 1


def _pending_shards(shard_dir: Path, first: int, count: int) -> tuple[list[int], dict]:
    """Shards ``first .. count - 1`` still to simulate, and those already saved (loaded)."""
    todo, ready = [], {}
    for s in range(first, count):
        cached = _load_shard(shard_dir / f"shard_{s:05d}.npz")
        if cached is not None:
            ready[s] = cached
        else:
            todo.append(s)
    return todo, ready


def _log_stats(stats: dict, cfg: SimConfig) -> None:
    """Log the contact and FEM statistics of the shards simulated in this call."""
    force = np.concatenate(stats["contact_force"])
    logger.info("contact: %.1f%% of the simulated samples, force median %.2f N, max %.2f N "
                "(limit %.2f N)", 100 * np.mean(force > 0), np.median(force[force > 0]) if np.any(force > 0)
                else 0.0, force.max(), cfg.contact.force_limit)
    it = np.concatenate(stats["iterations"])
    logger.info("FEM: %.1f Newton iterations per sample on average (max %d), %.1f%% converged; "
                "%.3f s compute per sample", it.mean(), it.max(),
                100 * np.concatenate(stats["converged"]).mean(), np.concatenate(stats["seconds"]).mean())


def simulate(config: SimConfig, out_path: str | Path | None = None, workers: int | None = None,
             progress: bool = True, backend: str = "process") -> Path:
    """Generate (or reuse) the twin dataset of ``config``; returns the format-v1 file path.

    Parameters
    ----------
    config : SimConfig
    out_path : path, optional
        Output file; default :func:`default_output_path` (``data/sim/<name>-<hash>.h5``).
    workers : int, optional
        Worker processes (default: all CPUs, at most the number of shards); 0 or 1 runs in-process.
    progress : bool
        Show a tqdm progress bar with ETA.
    backend : {"process", "ray"}
        ``"ray"`` runs the same shards as Ray tasks (``pip install 'poe[ray]'``).

    Returns
    -------
    Path of the finished file; the same config and seed give the same samples.
    """
    if not isinstance(config, SimConfig):
        raise TypeError(f"config: expected a SimConfig, got {type(config).__name__}")
    if backend not in ("process", "ray"):
        raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")
    cfg = config
    out = Path(out_path) if out_path is not None else default_output_path(cfg)
    h = config_hash(cfg)
    if is_complete(out, cfg):
        logger.info("reusing cached twin dataset %s", out)
        return out
    shards = shard_layout(cfg)
    lengths = trajectory_lengths(cfg)
    shard_sizes = [sum(lengths[t] for t in traj) for traj in shards]
    shard_start = np.concatenate([[0], np.cumsum(shard_sizes)])
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    workers = max(1, min(workers, len(shards)))
    cfg_json = json.dumps(config_to_dict(cfg), sort_keys=True)
    finger = finger_from_config(cfg.finger)
    partial = out.with_name(out.stem + ".partial.h5")
    shard_dir = out.with_name(out.stem + f".shards-{h}-{twin_source_hash()[:12]}")  # no shards of other code
    shard_dir.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    writer = _open_writer(cfg, partial, h, finger, cfg_json)
    flusher = _ShardFlusher(writer, shard_start, shard_dir, cfg.store_mesh)
    try:
        done = len(writer)
        todo, flusher.ready = _pending_shards(shard_dir, flusher.next, len(shards))
        if progress:
            from tqdm.auto import tqdm

            flusher.bar = tqdm(total=cfg.n_samples, initial=done, unit="sample", desc=f"poe-simulate {cfg.name}")
        logger.info("%d of %d samples done; simulating %d shards on %d %s worker(s)", done, cfg.n_samples,
                    len(todo), workers, backend)
        flusher.flush()
        stats = {"iterations": [], "converged": [], "seconds": [], "contact_force": []}
        for s, arrays in _run_shards(cfg_json, todo, workers, backend):
            _save_shard(shard_dir / f"shard_{s:05d}.npz", arrays)
            for key in stats:
                stats[key].append(arrays[key])
            flusher.ready[s] = arrays
            flusher.flush()
        if stats["iterations"]:
            _log_stats(stats, cfg)
        flusher.flush()
        n_written = len(writer)
    finally:
        if flusher.bar is not None:
            flusher.bar.close()
        writer.close()
    if n_written != cfg.n_samples:
        raise RuntimeError(f"twin dataset incomplete: {n_written} of {cfg.n_samples} samples written")
    os.replace(partial, out)
    shutil.rmtree(shard_dir, ignore_errors=True)
    logger.info("wrote %s (%d samples) in %.1f s", out, n_written, time.perf_counter() - tic)
    return out
