"""Re-synthesise the audio of a twin dataset from its stored states, without the FEM.

A noise-robustness sweep over ``acoustics.*`` levels needs the same shapes with other audio. The
twin's acoustics read only what its files store (float32 meshes, contact point and depth,
tendon tensions; :func:`poe.sim.shard.record_stored`) and draw from their own random streams
(:mod:`poe.sim.streams`), so the audio of a file can be made again for other acoustic settings
from the file alone, and equals what a full simulation with those settings writes (tested).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np

from ..config import config_from_dict, config_hash, config_to_dict
from ..data import PoeDataset
from .acoustics import AcousticModel
from .config import AcousticsConfig, SimConfig
from .shard import background_recording, record_stored, single_threaded
from .streams import ACOUSTIC_STREAMS, trajectory_streams

logger = logging.getLogger(__name__)

__all__ = ["resynthesize"]

_MECHANICS_ONLY = ("acoustics", "name")   # what may differ between the source's config and the new one


def _source_config(ds: PoeDataset) -> SimConfig:
    if ds.source != "sim" or "config" not in ds.attrs:
        raise ValueError(f"{ds.path}: not a twin dataset (source {ds.source!r}); only poe.sim files can be "
                         "re-synthesised")
    for name in ("mesh_vertices", "tendon_tension", "contact_force"):
        if (not ds.has_mesh if name == "mesh_vertices" else getattr(ds, name) is None):
            raise ValueError(f"{ds.path}: has no 'samples/{name}' (written by an older poe.sim or with "
                             "store_mesh=false); simulate it again instead")
    return config_from_dict(SimConfig, ds.attrs["config"])


def _audio(ds: PoeDataset, cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """(N, m, n_clip) audio and (N, 1, n_clip) loopback of every sample of ``ds`` under ``cfg``'s acoustics."""
    acoustic = AcousticModel(ds.finger, cfg.acoustics, seed=cfg.seed)
    ac = cfg.acoustics
    audio, refs = [], []
    streams, temperature, current = None, 0.0, None
    for i in range(len(ds)):
        tid = int(ds.trajectory[i])
        if tid != current:   # the samples of a trajectory are stored together, in order
            current, streams = tid, trajectory_streams(cfg.seed, tid)
            temperature = ac.temperature + ac.nuisance_scale * streams["temperature"].normal(0.0, 0.5)
        temperature += ac.nuisance("temperature_drift") * streams["temperature"].standard_normal()
        y, ref = record_stored(acoustic, ac.n_clip, {k: streams[k] for k in ACOUSTIC_STREAMS}, temperature,
                               ds.mesh_vertices(i), bool(ds.contact[i]), ds.contact_point[i],
                               float(ds.contact_depth[i]), ds.tendon_tension[i])
        audio.append(y)
        refs.append(ref)
    return np.stack(audio), np.stack(refs)


def _replace_clips(f: h5py.File, name: str, values: np.ndarray) -> None:
    """Replace dataset ``name`` (N, rows, n_clip) by ``values`` of another clip length, with the
    writer's layout (one clip per chunk, resizable along the samples) and the old dataset's attributes."""
    old = f[name]
    attrs = dict(old.attrs)
    n_total = old.shape[0]
    del f[name]
    tail = values.shape[1:]
    new = f.create_dataset(name, shape=(n_total, *tail), maxshape=(None, *tail), dtype=values.dtype,
                           chunks=(1, *tail))
    new[: len(values)] = values
    new.attrs.update(attrs)


def resynthesize(source, acoustics: AcousticsConfig, out_path, *, name: str | None = None,
                 overwrite: bool = False) -> Path:
    """Write a copy of twin dataset ``source`` with its audio made again under ``acoustics``.

    Parameters
    ----------
    source : path
        A complete format-v1 file written by :func:`poe.sim.simulate` (with meshes and tendon tensions).
    acoustics : AcousticsConfig
        The new acoustic settings; everything else (shapes, servo readings, clouds, split) is kept.
        ``clip_s`` may differ from the source's (the clips are then written at the new length);
        ``sr``, ``background_s`` and ``dtype`` may not.
    out_path : path
        The new file; its ``config`` and ``config_hash`` attributes are those of the source's config
        with ``acoustics`` replaced (and ``name``, if given), so :func:`poe.sim.simulate` of that
        config would reuse it.

    Returns
    -------
    Path of the new file. Its arrays equal those of a full simulation of the new config.
    """
    if not isinstance(acoustics, AcousticsConfig):
        raise TypeError(f"acoustics: expected an AcousticsConfig, got {type(acoustics).__name__}")
    out = Path(out_path)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite=True to replace it")
    with PoeDataset(source) as ds:
        old = _source_config(ds)
        cfg = replace(old, acoustics=acoustics, name=old.name if name is None else name)
        if (acoustics.sr, acoustics.background_s, acoustics.dtype) != (old.acoustics.sr, old.acoustics.background_s,
                                                                         old.acoustics.dtype):
            raise ValueError("acoustics: sr, background_s and dtype must stay those of the source "
                             f"({old.acoustics.sr} Hz, {old.acoustics.background_s} s, {old.acoustics.dtype}): "
                             "the file's layout depends on them")
        with single_threaded():
            audio, refs = _audio(ds, cfg)
        attrs = dict(ds.attrs)
    background, background_ref = background_recording(json.dumps(config_to_dict(cfg), sort_keys=True))
    attrs.update(config=config_to_dict(cfg), config_hash=config_hash(cfg))
    tmp = out.with_name(out.name + ".tmp")
    shutil.copyfile(source, tmp)
    with h5py.File(tmp, "a") as f:
        n = len(audio)
        for name, values in (("samples/audio", audio), ("samples/reference", refs)):
            if f[name].shape[2] == values.shape[2]:
                f[name][:n] = values
            else:   # another clip length (acoustics.clip_s): the clips' datasets as the writer makes them
                _replace_clips(f, name, values)
        f["audio/background"][...] = background
        f["audio/background_reference"][...] = background_ref
        f["samples/audio_finite"][:n] = True   # int16 / finite float audio by construction
        f.attrs["user_attrs"] = json.dumps(attrs, default=str)
    os.replace(tmp, out)
    logger.info("re-synthesised the audio of %s under new acoustics: %s", source, out)
    return out
