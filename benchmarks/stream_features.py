"""Streaming feature cost per window: :class:`~poe.audio.StreamingFeatureExtractor` against a frozen
copy of its implementation before the per-window rewrite (issue 26), in the same run.

Every finger's stream is fed one hop (1/30 s) at a time, the new and the frozen (``Old*`` below)
extractor taking turns block by block (which one goes first alternates), CPU time of one thread
(``time.process_time``, one BLAS thread via threadpoolctl) around each ``push``. Every window's
feature vector must be bit-identical (``np.array_equal``) between the two, and so must the batch
features (:meth:`FeatureExtractor.transform_batch` of the same windows as whole clips, new against
the frozen batch path). Prints one JSON object: CPU ms per finger-window of both, ``new_over_old``,
the wall times, the load average before and after; ``adjugate_*``: a third stream per finger with
the opt-in ``inverse="adjugate"`` in the same rotation (its features differ from the default's by
rounding: the largest difference in dB).

    python benchmarks/stream_features.py --quick        # synthetic 3-finger drives, < 1 min
    python benchmarks/stream_features.py --runs /tmp/gt2/off/gripper_table/independent_all_drives_transfer \\
        --data /tmp/gt2/off/gripper_table/data/crosstalk_independent [--frames 60]

``--runs``/``--data``: finger i's feature extractor from ``<runs>/finger_<i>/models/poe_m`` and the
gripper dataset's recordings joined in time order (as ``benchmarks/gripper_proprioceptor.py`` plays
them), each finger's rows as :meth:`GripperProprioceptor.split` gives them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import scipy.fft

from poe.audio import FeatureConfig, FeatureExtractor, StreamingFeatureExtractor
from poe.audio import transfer as kinds
from poe.audio.frontend import frame_count
from poe.audio.spectrogram import power_to_db
from poe.audio.validation import as_float_audio

# The tests (tests/audio/test_stream_bits.py) load this file for the frozen code below (``Old*``/``old_*``).


# --- the frozen implementation (as of commit 800e920) ----------------------------------------------
def old_frame_spectrum(fe, x):
    frames = np.lib.stride_tricks.sliding_window_view(x, fe.n_fft, axis=-1)[..., :: fe.hop_length, :]
    weighted = frames * fe.window
    if fe.detrend:
        weighted -= frames.mean(axis=-1, keepdims=True) * fe.window
    return scipy.fft.rfft(weighted, axis=-1)[..., fe.band]


def old_frame_moments(fe, y, x, kind):
    if not kinds.needs_reference(kind):
        p = old_frame_spectrum(fe, y)
        return p.real**2 + p.imag**2
    xs = x if x.ndim == y.ndim else x[..., None, :]
    g, m = xs.shape[-2], y.shape[-2]
    spec = old_frame_spectrum(fe, np.concatenate([y, xs], axis=-2))
    Y, X = spec[..., :m, :, :], spec[..., m:, :, :]
    out = np.empty((*Y.shape[:-3], kinds.n_rows(kind, m, g), *Y.shape[-2:]), np.complex128)
    cx = np.conj(X)
    if g == 1:
        p = X.real**2
        p += X.imag**2
        out[..., :1, :, :] = p
    else:
        for a in range(g):
            np.multiply(cx[..., a : a + 1, :, :], X, out=out[..., a * g : (a + 1) * g, :, :])
    p = Y.real**2
    p += Y.imag**2
    out[..., g * g : g * g + m, :, :] = p
    for a in range(g):
        lo = g * g + m + a * m
        np.multiply(cx[..., a : a + 1, :, :], Y, out=out[..., lo : lo + m, :, :])
    if kind == "relative":
        np.multiply(np.conj(Y), Y[..., :1, :, :], out=out[..., g * g + m + g * m :, :, :])
    return out


def old_averaged_moments(fe, y, xs):
    m, g = y.shape[-2], xs.shape[-2]
    spec = old_frame_spectrum(fe, np.concatenate([y, xs], axis=-2))
    s = np.moveaxis(spec, -1, -3)
    c = np.matmul(np.conj(s[..., m:, :]), np.swapaxes(s, -1, -2))
    lead, f, n_frames = spec.shape[:-3], spec.shape[-1], spec.shape[-2]
    out = np.empty((*lead, kinds.n_rows("transfer", m, g), f), np.complex128)
    out[..., : g * g, :] = np.moveaxis(c[..., m:], -3, -1).reshape(*lead, g * g, f)
    out[..., g * g : g * g + m, :] = (spec[..., :m, :, :].real ** 2 + spec[..., :m, :, :].imag ** 2).sum(axis=-2)
    out[..., g * g + m :, :] = np.moveaxis(c[..., :m], -3, -1).reshape(*lead, g * m, f)
    out *= fe.scale / n_frames
    return out


def old_own_transfer(avg, n_mics, drives):
    sxx = avg[..., : drives * drives, :]
    sxy = avg[..., drives * drives + n_mics : drives * drives + n_mics + drives * n_mics, :]
    lead, f = avg.shape[:-2], avg.shape[-1]
    a = np.moveaxis(sxx.reshape(*lead, drives, drives, f), -1, -3)
    power = np.diagonal(a, axis1=-2, axis2=-1).real
    on = power > kinds._TINY
    d = np.where(on, 1.0 / np.sqrt(np.where(on, power, 1.0)), 0.0)
    scaled = d[..., :, None] * a * d[..., None, :]
    scaled = scaled + np.eye(drives) * (~on)[..., None, :]
    row = d[..., :1] * np.linalg.inv(scaled)[..., 0, :] * d
    b = sxy.reshape(*lead, drives, n_mics, f)
    return np.einsum("...fa,...amf->...mf", row, b)


def old_features(fx, avg):
    """``fx.features_from_moments(avg)`` with the frozen multiple-input transfer (the rest is unchanged)."""
    c = fx.config
    if c.drives == 1:
        return fx.features_from_moments(avg)
    h = old_own_transfer(avg, len(c.mic_indices), c.drives)
    level = h.real**2 + h.imag**2
    val = power_to_db(level, c.amin) if c.db else level
    out = val - fx._bg_ref
    return out.reshape(*out.shape[:-2], -1)


def old_drive(fx, reference, batch=False):
    layout = "(batch, r, samples)" if batch else "(r, samples)"
    ref = as_float_audio(reference, "reference", ndim=3 if batch else 2, min_samples=0, layout=layout)
    g = fx.config.drives
    if g == 1:
        return ref.mean(axis=-2)
    return ref.reshape(*ref.shape[:-2], g, ref.shape[-2] // g, ref.shape[-1]).mean(axis=-2)


def old_transform_batch(fx, clips, reference):
    """The frozen batch path of a reference kind (``FeatureExtractor.transform_batch``)."""
    x = fx.prepare(clips, "clips", batch=True)
    drive = old_drive(fx, reference, batch=True)
    if fx.config.drives > 1:
        avg = old_averaged_moments(fx.front_end, x, drive)
    else:
        avg = fx.front_end.average(old_frame_moments(fx.front_end, x, drive, fx.config.kind))
    return old_features(fx, avg)


class OldStream:
    """The frozen ``StreamingFeatureExtractor`` (``reuse_frames=True``, reference kinds)."""

    def __init__(self, new: StreamingFeatureExtractor) -> None:
        self.fx, c = new.extractor, new.extractor.config
        self.m, self.g, self.cap, self.step = len(c.mic_indices), c.drives, new._frames_per_window, new._unit_step
        self.ring = np.zeros((kinds.n_rows(c.kind, self.m, self.g), self.cap, c.n_freqs), np.complex128)
        self.pos = 0
        self.pending = np.zeros((self.m + self.g, 0))
        self.done, self.next_emit = 0, self.cap

    def _write(self, x):
        n = x.shape[1]
        if n >= self.cap:
            self.ring[:] = x[:, n - self.cap :]
            self.pos = 0
            return
        end = self.pos + n
        if end <= self.cap:
            self.ring[:, self.pos : end] = x
        else:
            first = self.cap - self.pos
            self.ring[:, self.pos :] = x[:, :first]
            self.ring[:, : n - first] = x[:, first:]
        self.pos = end % self.cap

    def push(self, block, reference):
        fx, c = self.fx, self.fx.config
        x = fx.prepare(block, "block", min_samples=0)
        drive = old_drive(fx, reference)
        x = np.concatenate([x, drive.reshape(self.g, -1)], axis=0)
        buf = np.concatenate([self.pending, x], axis=1) if self.pending.shape[1] else x
        n = frame_count(buf.shape[1], c.n_fft, c.hop_length)
        if n == 0:
            self.pending = buf.copy()
            return []
        raw_drive = buf[self.m] if self.g == 1 else buf[self.m :]
        units = old_frame_moments(fx.front_end, buf[: self.m], raw_drive, c.kind)
        self.pending = buf[:, n * c.hop_length :].copy()
        out, pos = [], 0
        while pos < n:
            take = min(self.next_emit - self.done, n - pos)
            self._write(units[:, pos : pos + take])
            pos += take
            self.done += take
            if self.done == self.next_emit:
                out.append(old_features(fx, fx.front_end.average(self.ring)))
                self.next_emit += self.step
        return out


# --- inputs ------------------------------------------------------------------------------------------
def _synthetic(seconds: float, seed: int = 0):
    """Three 'fingers' of 6 mics hearing 3 drives (own first), transfer with other_drives=2, plus a
    one-drive transfer+coherence finger: [(extractor, mics (6, n), drives (r, n))]."""
    rng = np.random.default_rng(seed)
    n, sr = int(seconds * 16000), 16000
    drives = 0.3 * rng.uniform(-1, 1, (3, n + sr))
    mix = rng.standard_normal((3, 3, 6, 1)) * 0.1
    out = []
    for i in range(3):
        order = [i] + [j for j in range(3) if j != i]
        x = drives[order]
        y = np.einsum("am,an->mn", mix[i, :, :, 0], x) + 0.01 * rng.standard_normal((6, n + sr))
        y = np.clip(y, -1, 1)
        kind, ref = ("transfer", x) if i < 2 else ("transfer+coherence", x[:1])
        cfg = FeatureConfig(kind=kind, other_drives=2 if i < 2 else 0)
        fx = FeatureExtractor(cfg, y[:, :sr], background_reference=ref[:, :sr])
        out.append((fx, y[:, sr:], ref[:, sr:]))
    return out


def _recorded(runs: Path, data: Path, frames: int):
    from poe.audio.excitation import ExcitationConfig
    from poe.data.gripper import GripperDataset
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    with GripperDataset(data) as g:
        fingers = [Proprioceptor.from_run(runs / f"finger_{i}" / "models" / "poe_m") for i in range(g.n_fingers)]
        n = min(frames, len(g))
        clips = [(g.audio(k), g.reference(k)) for k in range(n)]
    rec, ref = np.concatenate([c for c, _ in clips], axis=1), np.concatenate([r for _, r in clips], axis=1)
    gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme="independent"))
    return [(p.extractor, c, r) for p, (c, r) in zip(fingers, gp.split(rec, ref))]


# --- the measurement ---------------------------------------------------------------------------------
def measure(inputs, max_batch: int = 64) -> dict:
    from threadpoolctl import threadpool_limits

    out = {"loadavg_before": [round(v, 2) for v in os.getloadavg()]}
    with threadpool_limits(limits=1):
        streams = {"new": [StreamingFeatureExtractor(fx) for fx, _, _ in inputs]}
        streams["old"] = [OldStream(s) for s in streams["new"]]
        streams["adjugate"] = [StreamingFeatureExtractor(fx, inverse="adjugate") for fx, _, _ in inputs]
        hop, first = streams["new"][0].hop_samples, streams["new"][0].window_samples
        total = min(y.shape[1] for _, y, _ in inputs)
        cpu, wall, windows = dict.fromkeys(streams, 0.0), dict.fromkeys(streams, 0.0), 0
        feats = {key: [[] for _ in inputs] for key in streams}
        names = list(streams)
        for k, start in enumerate([0, *range(first, total - hop + 1, hop)]):
            stop = first if k == 0 else start + hop
            order = names[k % 3:] + names[: k % 3]   # who goes first rotates
            for i, (fx, y, r) in enumerate(inputs):
                for which in order:
                    s = streams[which][i]
                    t0, c0 = time.perf_counter(), time.process_time()
                    got = s.push(y[:, start:stop], r[:, start:stop])
                    if k:  # the first window (a whole window's frames) is not timed
                        cpu[which] += time.process_time() - c0
                        wall[which] += time.perf_counter() - t0
                    feats[which][i] += got
            windows += k > 0   # (each hop after the first window completes one window)
        for i in range(len(inputs)):
            a, b = np.array(feats["new"][i]), np.array(feats["old"][i])
            if not (a.shape == b.shape and np.array_equal(a, b)):   # (not assert: also under python -O)
                raise AssertionError(f"stream {i}: the features differ from the frozen code")
            adj_diff = max(adj_diff if i else 0.0, float(np.abs(np.array(feats["adjugate"][i]) - a).max()))
        # the batch path: the same windows as whole clips
        batch_windows = 0
        for fx, y, r in inputs:
            starts = list(range(0, total - 4000 + 1, hop))[:max_batch]
            clips = np.stack([y[:, s : s + 4000] for s in starts])
            refs = np.stack([r[:, s : s + 4000] for s in starts])
            new_b, old_b = fx.transform_batch(clips, reference=refs), old_transform_batch(fx, clips, refs)
            if not np.array_equal(new_b, old_b):
                raise AssertionError("transform_batch differs from the frozen batch path")
            batch_windows += len(starts)
    n = windows * len(inputs)
    if sum(len(f) for f in feats["new"]) != n + len(inputs):
        raise AssertionError("expected one window per hop")
    out.update({"streams": len(inputs), "windows": windows, "finger_windows": n,
                "new_cpu_ms_per_finger_window": round(1000 * cpu["new"] / n, 4),
                "old_cpu_ms_per_finger_window": round(1000 * cpu["old"] / n, 4),
                "new_wall_ms_per_finger_window": round(1000 * wall["new"] / n, 4),
                "old_wall_ms_per_finger_window": round(1000 * wall["old"] / n, 4),
                "new_over_old_cpu": round(cpu["new"] / cpu["old"], 4),
                "adjugate_cpu_ms_per_finger_window": round(1000 * cpu["adjugate"] / n, 4),
                "adjugate_over_old_cpu": round(cpu["adjugate"] / cpu["old"], 4),
                "adjugate_max_abs_diff_db": adj_diff,
                "bit_identical_stream": True, "bit_identical_batch_windows": batch_windows,
                "loadavg_after": [round(v, 2) for v in os.getloadavg()]})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="synthetic drives and microphones (no runs needed)")
    p.add_argument("--runs", type=Path, help="a gripper_table condition folder (finger_<i>/models/poe_m)")
    p.add_argument("--data", type=Path, help="that condition's gripper dataset")
    p.add_argument("--frames", type=int, default=60, help="recordings joined into the stream (4000 samples each)")
    p.add_argument("--seconds", type=float, default=8.0, help="--quick: stream length")
    a = p.parse_args(argv)
    if a.quick or a.runs is None:
        inputs, source = _synthetic(a.seconds), "synthetic"
    else:
        if a.data is None:
            p.error("--runs needs --data")
        inputs, source = _recorded(a.runs, a.data, a.frames), str(a.runs)
    t0 = time.perf_counter()
    res = {"source": source, **measure(inputs)}
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
