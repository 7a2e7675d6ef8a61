"""Benchmark poe.arap against Open3D in one process: whole calls, batches, streaming (issue 15).

Run from the repository root::

    python benchmarks/arap.py              # everything (about 10 minutes on a busy 2-core machine)
    python benchmarks/arap.py --quick      # meshes below 3k vertices, smaller batch check
    python benchmarks/arap.py --only batch-threads --only whole --quick   # some parts only
    python benchmarks/arap.py --only small --only streaming --baseline /tmp/arap_main   # against an older copy
    python benchmarks/arap.py --quick --baseline 2f239b6   # the same, the package of a git revision

0. **Small meshes** (issue 23 section 6): the whole 50-iteration ``deform`` call (``tol=0`` and the
   default tol) on icosphere(3) (642 vertices) and capsules of 486 and 678 vertices against Open3D's
   call, wall and CPU time (``time.process_time``), interleaved, in a fresh process with
   ``OMP_NUM_THREADS`` unset (Open3D on every core) and one with ``OMP_NUM_THREADS=1`` (both on one);
   ``--baseline DIR`` also times an older copy of the ``poe.arap`` package (its files, e.g. from
   ``git show main:src/poe/arap/<file>``, in ``DIR``; or ``--baseline REV``, a git revision, extracted
   here) and gives the largest difference of its results. ``plain tol=0``: ``anderson=0`` (Open3D's
   kind of iteration); the accelerated ones reach its 50-iteration energy at the iteration printed.
1. **Whole calls**, as a notebook user makes them: ``poe.arap.deform(V, F, ids, targets, lam=5e-4,
   max_iters=50, tol=0)`` (validation, weights, factorisation and 50 iterations) against Open3D's
   ``mesh.deform_as_rigid_as_possible(ids, targets, 50, energy=Smoothed, smoothed_alpha=5e-4)``
   (its own weights and factorisation inside every call; the TriangleMesh is built beforehand).
   Meshes generated here: trimesh icospheres and a capsule, the POE finger envelope at two
   resolutions, a non-manifold mesh (an icosphere with fins on 60 edges: those edges have three
   triangles) and a two-component mesh (the second component has no handle). Handles: the
   lowest 10 % of the vertices (along z) and the 5 highest, moved. ``deform default`` is the same
   call with the default ``tol=1e-6`` (it may stop before 50 iterations; ``it`` says when).
2b. **Batch against separate solves at 1 and 2 threads** (issue 23 section 6): icosphere(4), 5
   random handles, 8 frames, default ``tol``, in a fresh process per ``OMP_NUM_THREADS`` (1, 2);
   also says whether every frame is bit-identical to its separate solve.
2. **Batch**: 64 frames of the 2k finger envelope (key points bent by 0 to 0.6 rad), one
   ``solver.solve(frames (64, k, 3), max_iters=10, tol=0)`` against 64 separate ``solve`` calls
   with the same arguments (same starts: the rest pose; same iteration count).
3. **Streaming** on the default finger (warm start, key points moving <= 1 mm per frame,
   ``tol=1e-6``): converged fits per second and the time per frame (wall of the best run, CPU),
   five runs (with ``--baseline``, the older package's stream takes turns with this one).

``floor`` is what a whole call cannot go below with the kernels numpy and scipy offer here: the
set-up plus 50 times one iteration's unavoidable work (the two sparse products, the solve with three
right-hand sides, the rotation fit of every cell), timed on their own; ``ratio`` after it is that
floor over Open3D's whole call.

Every timing is the best of ``--repeats`` runs, the methods taking turns (the machine is shared;
the minimum is the least disturbed); the spread (median/best) is printed too. Ratios < 1 mean
poe.arap is faster. Targets (issue 15): whole calls <= 0.8x Open3D below 1.5k vertices, <= 0.45x
at 1.5k-6k, <= 0.4x at >= 6k; batch >= 3x the frames per second of separate calls; streaming
>= 200 converged fits per second.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # arap_baseline, beside this script
from arap_baseline import baseline_folder, load_baseline  # noqa: E402
from poe.arap import SmoothedARAP, deform  # noqa: E402


# ---------------------------------------------------------------------------------------- meshes
def _handles(V, shift):
    order = np.argsort(V[:, 2], kind="stable")
    base, top = order[: len(V) // 10], order[-5:]
    ids = np.concatenate([base, top])
    targets = V[ids].copy()
    targets[len(base):] += shift
    return ids, targets


def icosphere(level):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=level, radius=20.0)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def capsule(count):
    import trimesh

    m = trimesh.creation.capsule(height=80.0, radius=12.0, count=[count, count])
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def finger_envelope(edge_length):
    from poe.finger import FingerConfig
    from poe.finger.model import finger_from_config

    env = finger_from_config(FingerConfig(edge_length=edge_length)).envelope
    return np.array(env.vertices, np.float64), np.array(env.faces, np.int64)


def with_fins(V, F, count=60, seed=0):
    """Add a fin triangle (a new vertex off the surface) on ``count`` edges: non-manifold edges."""
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(F), size=count, replace=False)
    a, b = F[picks, 0], F[picks, 1]
    mid = 0.5 * (V[a] + V[b])
    new = mid + 0.6 * (mid - V[F[picks, 2]]) + 0.3 * np.linalg.norm(V[a] - V[b], axis=1)[:, None] * mid / np.linalg.norm(mid, axis=1)[:, None]
    ids = len(V) + np.arange(count)
    return np.vstack([V, new]), np.vstack([F, np.stack([b, a, ids], axis=1)])


def two_parts(V, F, V2, F2):
    """``(V, F)`` and, beside it, ``(V2, F2)`` (which gets no handle in the benchmark)."""
    off = np.array([np.ptp(V[:, 0]) + np.ptp(V2[:, 0]), 0.0, 0.0])
    return np.vstack([V, V2 + off]), np.vstack([F, F2 + len(V)])


def whole_call_problems(quick):
    probs = [("icosphere 3", *icosphere(3)), ("finger 2.26 mm", *finger_envelope(2.26)),
             ("capsule 45", *capsule(45)), ("icosphere 4", *icosphere(4)),
             ("non-manifold ico 4", *with_fins(*icosphere(4))),
             ("2 parts ico 4+3", *two_parts(*icosphere(4), *icosphere(3)))]
    if not quick:
        probs += [("finger 1.13 mm", *finger_envelope(1.13)), ("capsule 90", *capsule(90)),
                  ("icosphere 5", *icosphere(5))]
    out = []
    for name, V, F in probs:
        n_first = len(V) if not name.startswith("2 parts") else len(icosphere(4)[0])
        ids, targets = _handles(V[:n_first], shift=np.array([6.0, 0.0, -3.0]))
        out.append((name, V, F, ids, targets))
    return out


# ---------------------------------------------------------------------------------------- timing
def interleaved(fns, repeats, cpu=False):
    """All times (s) of several callables, ``repeats`` rounds, run in turns so they share the load;
    with ``cpu``, also their CPU times (``time.process_time``): ``(wall, cpu)``."""
    times = {k: [] for k in fns}
    cpus = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            times[k].append(time.perf_counter() - t)
            cpus[k].append(time.process_time() - c)
    wall = {k: np.asarray(v) for k, v in times.items()}
    return (wall, {k: np.asarray(v) for k, v in cpus.items()}) if cpu else wall


def kernel_floor(V, F, ids, repeats, iters=50, lam=5e-4):
    """Time (s) a whole call cannot go below with these kernels: the set-up (``SmoothedARAP``)
    plus ``iters`` times one iteration's unavoidable work, the two sparse products (right-hand
    sides ``B @ R`` and local-step matrices ``G @ X``), the solve with 3 right-hand sides and the
    rotation fit of the ``n`` cells (no energy, no acceleration, no start-up)."""
    from poe.arap.operators import sparse_times_rows
    from poe.arap.polar import RotationFitter

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        solver = SmoothedARAP(V, F, ids, lam=lam)
        setup = interleaved({"s": lambda: SmoothedARAP(V, F, ids, lam=lam)}, repeats)["s"].min()
    ops, n, nf = solver.operators, solver.n, solver.operators.nf
    # the single-frame path's own kernels: the buffer held by rows, one csr_matvec per coordinate
    XT = np.zeros((3, ops.new_buffer().shape[0]))
    XT[:, :n] = ops.rest.T
    XT[:, n:].reshape(3, 3, n)[...] = np.eye(3)[:, :, None]
    fitter = RotationFitter(n)
    M = sparse_times_rows(solver.local_operator, XT).reshape(3, 3, n).copy()
    b = np.zeros((nf, 3))

    def one_iteration():
        sparse_times_rows(ops.B, XT[:, n:])
        solver.solve_free(b)
        sparse_times_rows(solver.local_operator, XT)
        fitter.fit(M)

    per_iter = interleaved({"i": lambda: [one_iteration() for _ in range(10)]}, repeats)["i"].min() / 10
    return setup + iters * per_iter


def bench_whole_calls(problems, repeats, iters=50, lam=5e-4):
    import open3d as o3d

    smoothed = o3d.geometry.DeformAsRigidAsPossibleEnergy.Smoothed
    print(f"\n1. whole calls, {iters} iterations, lam={lam:g}: best of {repeats} (median/best in brackets), ms")
    print(f"{'mesh':>20} {'n':>6} | {'deform tol=0':>16} {'Open3D':>16} {'ratio':>5} | {'deform default':>14} {'it':>3} "
          f"{'ratio':>5} | {'unconstrained':>13} | {'floor':>6} {'ratio':>5}")
    for name, V, F, ids, targets in problems:
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32)))

        def o3d_call():
            out = mesh.deform_as_rigid_as_possible(o3d.utility.IntVector(ids.tolist()),
                                                   o3d.utility.Vector3dVector(targets), iters,
                                                   energy=smoothed, smoothed_alpha=lam)
            return np.asarray(out.vertices)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the handle-less part of "2 parts"
            ours = deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=0)
            default = deform(V, F, ids, targets, lam=lam, max_iters=iters)
            t = interleaved({"ours": lambda: deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=0),
                             "o3d": o3d_call,
                             "default": lambda: deform(V, F, ids, targets, lam=lam, max_iters=iters)}, repeats)
        b = {k: v.min() for k, v in t.items()}
        spread = {k: np.median(v) / v.min() for k, v in t.items()}
        floor = kernel_floor(V, F, ids, repeats, iters, lam)
        print(f"{name:>20} {len(V):>6} | {b['ours'] * 1e3:>8.1f} ({spread['ours']:.2f}) {b['o3d'] * 1e3:>8.1f} "
              f"({spread['o3d']:.2f}) {b['ours'] / b['o3d']:>5.2f} | {b['default'] * 1e3:>7.1f} ({spread['default']:.2f}) "
              f"{default.iterations:>3} {b['default'] / b['o3d']:>5.2f} | {len(ours.unconstrained_ids):>13} | "
              f"{floor * 1e3:>6.1f} {floor / b['o3d']:>5.2f}", flush=True)


def small_problems():
    """The small public meshes of issue 23: icosphere(3) (642 vertices), capsules of 486 and 678."""
    probs = [("icosphere 3", *icosphere(3)), ("capsule 22", *capsule(22)), ("capsule 26", *capsule(26))]
    return [(name, V, F, *_handles(V, shift=np.array([6.0, 0.0, -3.0]))) for name, V, F in probs]


def bench_small(repeats, baseline=None, iters=50, lam=5e-4):
    """Whole ``deform`` calls (tol=0 and the default tol) on the small meshes against Open3D, wall
    and CPU time (``time.process_time``), interleaved; with ``baseline``, the older package too."""
    import os

    import open3d as o3d

    smoothed = o3d.geometry.DeformAsRigidAsPossibleEnergy.Smoothed
    omp = os.environ.get("OMP_NUM_THREADS", "unset")
    print(f"\n0. small meshes, whole calls, {iters} iterations, OMP_NUM_THREADS={omp}, best of {repeats}, "
          f"load {os.getloadavg()[0]:.1f}: ms wall / ms CPU; ratios to Open3D's wall (CPU)", flush=True)
    for name, V, F, ids, targets in small_problems():
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32)))
        fns = {"o3d": lambda: mesh.deform_as_rigid_as_possible(o3d.utility.IntVector(ids.tolist()),
                                                               o3d.utility.Vector3dVector(targets), iters,
                                                               energy=smoothed, smoothed_alpha=lam)}
        impls = [("", deform)] + ([("base ", baseline.deform)] if baseline is not None else [])
        for tag, fn in impls:
            fns[tag + "tol=0"] = lambda fn=fn: fn(V, F, ids, targets, lam=lam, max_iters=iters, tol=0)
            fns[tag + "default"] = lambda fn=fn: fn(V, F, ids, targets, lam=lam, max_iters=iters)
        fns["plain tol=0"] = lambda: deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=0, anderson=0)
        e_plain = deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=0, anderson=0).energies[-1]
        reach = 1 + int(np.argmax(deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=0).energies <= e_plain))
        its = deform(V, F, ids, targets, lam=lam, max_iters=iters).iterations
        diff = None
        if baseline is not None:
            diff = max(np.abs(deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=t).vertices
                              - baseline.deform(V, F, ids, targets, lam=lam, max_iters=iters, tol=t).vertices).max()
                       for t in (0.0, 1e-6))
        wall, cpu = interleaved(fns, repeats, cpu=True)
        w = {k: v.min() for k, v in wall.items()}
        c = {k: v.min() for k, v in cpu.items()}
        row = " ".join(f"{k} {w[k] * 1e3:.1f}/{c[k] * 1e3:.1f}" for k in fns)
        ratios = " ".join(f"{k} {w[k] / w['o3d']:.2f} ({c[k] / c['o3d']:.2f})" for k in fns if k != "o3d")
        extra = ""
        if diff is not None:
            wr, cr = (f"{d['tol=0'] / d['base tol=0']:.2f} / {d['default'] / d['base default']:.2f}" for d in (w, c))
            extra = f"; new/base wall {wr}, CPU {cr} (tol=0 / default); max |new - base| {diff:.1e} mm"
        floor = kernel_floor(V, F, ids, repeats, iters, lam)  # the kernels alone (see the module docstring)
        print(f"   {name} ({len(V)} vertices, default tol: {its} iterations): {row}\n      ratios: {ratios}{extra}"
              f"\n      floor {floor * 1e3:.1f} ms wall, {floor / w['o3d']:.2f} of Open3D's wall; accelerated "
              f"iterations reach the plain {iters}-iteration energy at iteration {reach}", flush=True)


def bench_small_threads(repeats, baseline=None, threads=("unset", "1")):
    """:func:`bench_small` in a fresh process per ``OMP_NUM_THREADS`` (Open3D's OpenMP reads it at start)."""
    import os
    import subprocess
    import sys

    for th in threads:
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        env.update({} if th == "unset" else dict(OMP_NUM_THREADS=th, OPENBLAS_NUM_THREADS=th))
        cmd = [sys.executable, __file__, "--small-child", "--repeats", str(repeats)]
        subprocess.run(cmd + (["--baseline", baseline] if baseline else []), env=env, check=True)


def bend_keypoints(points, angle, z0, length):
    """Bend points about an axis parallel to x at height z0 (constant curvature over length)."""
    if abs(angle) < 1e-12:
        return points.copy()
    rho = length / angle
    out = points.copy()
    s = np.clip(points[:, 2] - z0, 0.0, None)
    phi = s / rho
    out[:, 1] = rho - (rho - points[:, 1]) * np.cos(phi)
    out[:, 2] = z0 + (rho - points[:, 1]) * np.sin(phi)
    return out


def finger_frames(env_vertices, base_ids, keypoint_ids, angles):
    V = env_vertices
    z0 = V[base_ids, 2].max()
    length = V[:, 2].max() - z0
    return np.stack([np.vstack([V[base_ids], bend_keypoints(V[keypoint_ids], a, z0, length)]) for a in angles])


def bench_batch(repeats, B=64, iters=10):
    from poe.finger import FingerConfig
    from poe.finger.model import finger_from_config

    env = finger_from_config(FingerConfig(edge_length=2.26)).envelope
    V, F = np.array(env.vertices), np.array(env.faces)
    ids = np.concatenate([env.base_ids, env.keypoint_ids])
    frames = finger_frames(V, env.base_ids, env.keypoint_ids, np.linspace(0.0, 0.6, B))
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    batch = solver.solve(frames, max_iters=iters, tol=0)
    diff = max(np.abs(batch.vertices[b] - solver.solve(frames[b], max_iters=iters, tol=0).vertices).max()
               for b in range(B))
    t = interleaved({"batch": lambda: solver.solve(frames, max_iters=iters, tol=0),
                     "separate": lambda: [solver.solve(f, max_iters=iters, tol=0) for f in frames]}, repeats)
    b = {k: v.min() for k, v in t.items()}
    print(f"\n2. batch of {B} frames, finger envelope ({len(V)} vertices), {iters} iterations, tol=0, lam=5e-4: "
          f"batch {b['batch'] * 1e3:.0f} ms ({B / b['batch']:.0f} frames/s, median/best "
          f"{np.median(t['batch']) / b['batch']:.2f}), separate {b['separate'] * 1e3:.0f} ms ({B / b['separate']:.0f} "
          f"frames/s, {np.median(t['separate']) / b['separate']:.2f}): {b['separate'] / b['batch']:.2f}x the frames "
          f"per second; max |batch - separate| = {diff:.1e} mm", flush=True)


def bench_batch_threads_child(repeats, B=8):
    """Issue 23 section 6's case in this process: icosphere(4), 5 random handles moved, B frames,
    default tol; one batch solve against B separate solves, interleaved."""
    import os

    import trimesh

    m = trimesh.creation.icosphere(subdivisions=4)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
    rng = np.random.default_rng(0)
    ids = rng.choice(len(V), 5, replace=False)
    frames = np.stack([V[ids] + 0.3 * rng.normal(size=(5, 3)) for _ in range(B)])
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    batch = solver.solve(frames)
    sep = [solver.solve(f) for f in frames]
    same = all(np.array_equal(batch.vertices[b], r.vertices) and batch.iterations[b] == r.iterations
               for b, r in enumerate(sep))
    t, c = interleaved({"batch": lambda: solver.solve(frames), "separate": lambda: [solver.solve(f) for f in frames]},
                       repeats, cpu=True)
    b = {k: v.min() for k, v in t.items()}
    bc = {k: v.min() for k, v in c.items()}
    print(f"   OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')} (load {os.getloadavg()[0]:.1f}): batch "
          f"{b['batch'] * 1e3:.0f} ms wall / {bc['batch'] * 1e3:.0f} ms CPU "
          f"(median/best {np.median(t['batch']) / b['batch']:.2f}), "
          f"separate {b['separate'] * 1e3:.0f} / {bc['separate'] * 1e3:.0f} ms "
          f"({np.median(t['separate']) / b['separate']:.2f}): batch/separate {b['batch'] / b['separate']:.2f} wall, "
          f"{bc['batch'] / bc['separate']:.2f} CPU; "
          f"iterations {batch.iterations.tolist()}; frames bit-identical to separate solves: {same}", flush=True)


def bench_batch_threads(repeats, threads=("1", "2")):
    """The same batch at each thread setting, each in a fresh process (BLAS reads it at start)."""
    import os
    import subprocess
    import sys

    print(f"\n2b. batch of 8 frames against 8 separate solves, icosphere(4) (2562 vertices), 5 random handles, "
          f"default tol, best of {repeats}, interleaved in each process:", flush=True)
    for th in threads:
        env = dict(os.environ, OMP_NUM_THREADS=th, OPENBLAS_NUM_THREADS=th)
        subprocess.run([sys.executable, __file__, "--batch-threads-child", "--repeats", str(repeats)], env=env,
                       check=True)


def _stream(solver, base_pos, seq):
    """One stream: ``(frames per second, CPU s per frame, iterations, converged, iterations of the
    second start-up frame)``. Start-up, not timed: the first frame from the rest pose, the second
    from the first's solution (no velocity yet to extrapolate the rotations with: many iterations)."""
    solver.reset()
    solver.solve(np.vstack([base_pos, seq[0]]), max_iters=1000, warm_start=True)
    first = solver.solve(np.vstack([base_pos, seq[1]]), max_iters=1000, warm_start=True).iterations
    t, c = time.perf_counter(), time.process_time()
    res = [solver.solve(np.vstack([base_pos, kp]), max_iters=1000, warm_start=True) for kp in seq[2:]]
    fps, cpu = (len(seq) - 2) / (time.perf_counter() - t), (time.process_time() - c) / (len(seq) - 2)
    return fps, cpu, [r.iterations for r in res], [r.converged for r in res], first


def bench_streaming(runs=5, frames=60, step_mm=1.0, baseline=None):
    import os

    from poe.finger import default_finger

    finger = default_finger()
    V, F = finger.vertices, finger.faces
    ids = np.concatenate([finger.base_ids, finger.keypoint_ids])
    z0 = V[finger.base_ids, 2].max()
    length = V[:, 2].max() - z0
    rest_kp = V[finger.keypoint_ids]
    # bend step chosen so that the key point moving most moves just under step_mm per frame
    dangle = step_mm / length
    seq = [bend_keypoints(rest_kp, k * dangle, z0, length) for k in range(frames + 1)]
    move = max(np.linalg.norm(b - a, axis=1).max() for a, b in zip(seq[:-1], seq[1:]))
    dangle *= 0.999 * step_mm / move
    seq = [bend_keypoints(rest_kp, k * dangle, z0, length) for k in range(1, frames + 1)]
    max_move = max(np.linalg.norm(b - a, axis=1).max() for a, b in zip([rest_kp] + seq[:-1], seq))
    base_pos = V[finger.base_ids]
    solvers = {"": SmoothedARAP(V, F, ids, lam=5e-4)}
    if baseline is not None:
        solvers["baseline "] = baseline.SmoothedARAP(V, F, ids, lam=5e-4)
    out = {tag: [] for tag in solvers}
    for _ in range(runs):  # the solvers take turns, one stream each
        for tag, solver in solvers.items():
            out[tag].append(_stream(solver, base_pos, seq))
    print(f"\n3. streaming on the default finger ({len(V)} vertices, lam=5e-4, tol=1e-6, warm_start=True, key points "
          f"move <= {max_move:.2f} mm/frame, {frames * dangle:.2f} rad in all), {runs} runs of {frames - 2} frames "
          f"after two start-up frames, load {os.getloadavg()[0]:.1f}:", flush=True)
    for tag, runs_ in out.items():
        fps, cpu = np.sort([r[0] for r in runs_]), np.asarray([r[1] for r in runs_])
        its, conv, first = sum((r[2] for r in runs_), []), sum((r[3] for r in runs_), []), runs_[0][4]
        print(f"   {tag}{', '.join(f'{x:.0f}' for x in fps)} converged fits/s (min {fps[0]:.0f}, median "
              f"{np.median(fps):.0f}, max {fps[-1]:.0f}); per frame {1e3 / fps[-1]:.2f} ms wall (best run), "
              f"{cpu.min() * 1e3:.2f} ms CPU; {np.mean(its):.1f} iterations/fit (max {max(its)}), all converged: "
              f"{all(conv)}; the second start-up frame took {first} iterations", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="meshes below 3k vertices only, 3 repeats")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", choices=["small", "whole", "batch", "batch-threads", "streaming"], action="append",
                    help="run only these parts (repeatable)")
    ap.add_argument("--baseline", help="an older poe.arap to time against (small meshes and streaming): a folder "
                                       "with a copy of the package, or a git revision (e.g. main)")
    ap.add_argument("--batch-threads-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--small-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else args.repeats
    if args.batch_threads_child:
        bench_batch_threads_child(repeats)
        return
    if args.small_child:
        bench_small(args.repeats, load_baseline(args.baseline))
        return
    args.baseline = baseline_folder(args.baseline)
    parts = set(args.only or ["small", "whole", "batch", "batch-threads", "streaming"])
    print("poe.arap benchmark,", time.strftime("%Y-%m-%d %H:%M"))
    if "small" in parts:
        bench_small_threads(max(7, args.repeats), args.baseline)
    problems = whole_call_problems(args.quick)
    small = [p for p in problems if len(p[1]) < 6000]
    large = [p for p in problems if len(p[1]) >= 6000]
    if "whole" in parts:
        bench_whole_calls(small, repeats)
        if large:
            bench_whole_calls(large, max(2, repeats - 2))
    if "batch" in parts:
        bench_batch(max(2, repeats - 2))
    if "batch-threads" in parts:
        bench_batch_threads(max(2, repeats - 2))
    if "streaming" in parts:
        bench_streaming(baseline=load_baseline(args.baseline))


if __name__ == "__main__":
    main()
