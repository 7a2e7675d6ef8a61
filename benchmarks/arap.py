"""Benchmark poe.arap against Open3D (smoothed ARAP) and libigl (spokes ARAP) in one process.

Run from the repository root::

    python benchmarks/arap.py                   # both problems at 2k, 8k, 20k vertices + streaming
    python benchmarks/arap.py --quick           # 2k only
    python benchmarks/arap.py --problem finger  # one problem

Problems (same meshes and handles for every library):

* ``finger``: the POE finger's outer envelope (the mesh POE-M deforms), resolution set by its edge
  length, handles = the base disk + the 7 key points, the key points bent by 0.6 rad; about 90 % of
  the vertices are free;
* ``capsule``: a trimesh capsule with the bottom and top 10 % of its height as handles (its caps
  hold most of the vertices, so only about 10 % are free at 2k: mostly a test of the local step).

Every timing is the best of ``--repeats`` runs, the methods taking turns (the machine is shared;
the minimum is the least disturbed). Ratios < 1 mean poe.arap is faster. Open3D builds its
weights and factorisation inside every call, so its 50 iterations are measured as
``(T(50 iterations) - T(1 iteration)) * 50 / 49``; poe.arap and libigl are timed without their
precomputation, which has its own columns. Targets (issue 3): per 50 iterations <= 0.5x Open3D
smoothed and <= 0.8x libigl; precomputation <= 2x libigl's; >= 200 converged fits per second when
streaming on the default finger mesh with targets moving <= 1 mm per frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from poe.arap import SmoothedARAP

# finger envelope edge lengths (mm) giving about 2k, 8k and 20k vertices; capsule counts
FINGER_EDGES = (2.26, 1.13, 0.715)
CAPSULE_COUNTS = (45, 90, 140)


def capsule_problem(count):
    import trimesh

    m = trimesh.creation.capsule(height=80.0, radius=12.0, count=[count, count])
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    z = V[:, 2]
    base = np.flatnonzero(z <= z.min() + 0.1 * np.ptp(z))
    tip = np.flatnonzero(z >= z.max() - 0.1 * np.ptp(z))
    ids = np.concatenate([base, tip])
    targets = V[ids].copy()
    targets[len(base):] += [25.0, 0.0, -10.0]
    return V, F, ids, targets


def finger_problem(edge_length, angle=0.6):
    from poe.finger import FingerConfig
    from poe.finger.model import finger_from_config

    env = finger_from_config(FingerConfig(edge_length=edge_length)).envelope
    V = np.array(env.vertices, dtype=np.float64)  # writeable copies (Open3D wants them)
    F = np.array(env.faces, dtype=np.int64)
    ids = np.concatenate([env.base_ids, env.keypoint_ids])
    z0 = V[env.base_ids, 2].max()
    length = V[:, 2].max() - z0
    targets = np.vstack([V[env.base_ids], bend_keypoints(V[env.keypoint_ids], angle, z0, length)])
    return V, F, ids, targets


def interleaved(fns, repeats):
    """Best-of-``repeats`` times of several callables, run in turns so they share the load."""
    best = {k: np.inf for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def bench_mesh(V, F, ids, targets, repeats, iters=50):
    import igl

    from poe.arap.open3d_compat import open3d_deform

    n = len(V)
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    solver0 = SmoothedARAP(V, F, ids, lam=0.0)
    compat = SmoothedARAP(V, F, ids, lam=5e-4, compat="open3d")
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_SPOKES
    data.max_iter = iters
    F64, b32 = np.ascontiguousarray(F), ids.astype(np.int32)
    igl.arap_precomputation(V, F64, 3, b32, data)
    fns = {
        # plain local/global steps (anderson=0): the same kind of iteration as Open3D and libigl
        "smooth": lambda: solver.solve(targets, max_iters=iters, tol=0, warm_start=False, anderson=0),
        "plain": lambda: solver0.solve(targets, max_iters=iters, tol=0, warm_start=False, anderson=0),
        # the default (Anderson-accelerated) iteration
        "accel": lambda: solver.solve(targets, max_iters=iters, tol=0, warm_start=False),
        "compat": lambda: compat.solve(targets, max_iters=iters),
        "o3d": lambda: open3d_deform(V, F, ids, targets, lam=5e-4, max_iters=iters),
        "o3d_1": lambda: open3d_deform(V, F, ids, targets, lam=5e-4, max_iters=1),
        "igl": lambda: igl.arap_solve(targets, data, V),
        "pre": lambda: SmoothedARAP(V, F, ids, lam=5e-4),
        "igl_pre": lambda: igl.arap_precomputation(V, F64, 3, b32, igl.ARAPData()),
    }
    r = interleaved(fns, repeats)
    r["o3d_iters"] = (r["o3d"] - r["o3d_1"]) * iters / (iters - 1)
    # the energy reached in 50 iterations, relative to the converged one
    acc = solver.solve(targets, max_iters=iters, tol=0, warm_start=False)
    plain = solver.solve(targets, max_iters=iters, tol=0, warm_start=False, anderson=0)
    ref = solver.solve(targets, max_iters=3000, tol=1e-10, warm_start=False)
    r.update(n=n, free=1.0 - len(ids) / n, factorization=solver.factorization,
             gap_plain=plain.energies[-1] / ref.energies[-1] - 1, gap_accel=acc.energies[-1] / ref.energies[-1] - 1)
    return r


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


def bend_sequence(rest_kp, dangle, frames, z0, length):
    """Key points bent by ``dangle`` more each frame; returns them and the largest move per frame."""
    seq = [bend_keypoints(rest_kp, k * dangle, z0, length) for k in range(1, frames + 1)]
    moves = [np.linalg.norm(b - a, axis=1).max() for a, b in zip([rest_kp] + seq[:-1], seq)]
    return seq, float(max(moves))


def bench_streaming(repeats, frames=60, step_mm=1.0):
    from poe.finger import default_finger

    finger = default_finger()
    V, F = finger.vertices, finger.faces
    ids = np.concatenate([finger.base_ids, finger.keypoint_ids])
    z0 = V[finger.base_ids, 2].max()
    length = V[:, 2].max() - z0
    rest_kp = V[finger.keypoint_ids]
    # bend step chosen so that the key point moving most moves just under step_mm per frame
    dangle = step_mm / length
    _, move = bend_sequence(rest_kp, dangle, frames, z0, length)
    dangle *= 0.999 * step_mm / move
    seq, max_move = bend_sequence(rest_kp, dangle, frames, z0, length)
    if max_move > step_mm:
        raise RuntimeError(f"streaming set-up: the key points move {max_move:.3f} mm > {step_mm} mm per frame")
    base_pos = V[finger.base_ids]
    solver = SmoothedARAP(V, F, ids, lam=5e-4)

    def run():
        solver.reset()
        first = solver.solve(np.vstack([base_pos, seq[0]]), max_iters=1000)
        its, conv = [], []
        t = time.perf_counter()
        for kp in seq[1:]:
            r = solver.solve(np.vstack([base_pos, kp]), max_iters=1000)
            its.append(r.iterations)
            conv.append(r.converged)
        return (time.perf_counter() - t), its, conv, first

    results = [run() for _ in range(repeats)]
    elapsed, its, conv, _ = min(results, key=lambda r: r[0])
    return dict(n=len(V), fps=(frames - 1) / elapsed, mean_iters=float(np.mean(its)), all_converged=all(conv),
                max_move=max_move, total_angle=frames * dangle)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2k vertices only")
    ap.add_argument("--problem", choices=("finger", "capsule", "both"), default="both")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    repeats = args.repeats
    problems = []
    if args.problem in ("finger", "both"):
        problems += [("finger", lambda e=e: finger_problem(e)) for e in FINGER_EDGES[:1 if args.quick else 3]]
    if args.problem in ("capsule", "both"):
        problems += [("capsule", lambda c=c: capsule_problem(c)) for c in CAPSULE_COUNTS[:1 if args.quick else 3]]
    print("per 50 iterations, best of", repeats, "(ms); ratios < 1: poe.arap faster")
    print("plain = anderson=0 (one local + one global step per iteration, like Open3D/libigl); "
          "accel = default (safeguarded Anderson); O3D call = Open3D incl. its set-up, O3D 50 it = without")
    print("E gap = energy after 50 iterations / converged energy - 1 (lam=5e-4); fact = poe.arap's factorisation")
    print(f"{'problem':>7} {'n':>6} {'free':>4} | {'plain 5e-4':>10} {'O3D call':>8} {'O3D 50 it':>9} {'ratio':>5} | "
          f"{'plain 0':>7} {'libigl':>7} {'ratio':>5} | {'compat':>7} {'ratio':>5} | {'accel':>7} {'ratio':>5} | "
          f"{'E gap plain':>11} {'accel':>9} | {'pre':>6} {'pre igl':>7} {'ratio':>5} | fact")
    for name, make in problems:
        r = bench_mesh(*make(), repeats)
        o3d = r["o3d_iters"]
        print(f"{name:>7} {r['n']:>6} {r['free']:>4.0%} | {r['smooth'] * 1e3:>10.1f} {r['o3d'] * 1e3:>8.1f} "
              f"{o3d * 1e3:>9.1f} {r['smooth'] / o3d:>5.2f} | "
              f"{r['plain'] * 1e3:>7.1f} {r['igl'] * 1e3:>7.1f} {r['plain'] / r['igl']:>5.2f} | "
              f"{r['compat'] * 1e3:>7.1f} {r['compat'] / o3d:>5.2f} | "
              f"{r['accel'] * 1e3:>7.1f} {r['accel'] / o3d:>5.2f} | {r['gap_plain']:>11.2e} "
              f"{r['gap_accel']:>9.2e} | "
              f"{r['pre'] * 1e3:>6.1f} {r['igl_pre'] * 1e3:>7.1f} {r['pre'] / r['igl_pre']:>5.2f} | "
              f"{r['factorization']}", flush=True)
    try:
        s = bench_streaming(repeats=min(repeats, 3))
    except ImportError as exc:  # poe.finger missing
        print("streaming skipped:", exc)
        return
    print(f"streaming on the default finger ({s['n']} vertices, lam=5e-4, tol=1e-6, warm start, "
          f"key points move <= {s['max_move']:.2f} mm/frame, {s['total_angle']:.2f} rad in all): "
          f"{s['fps']:.0f} converged fits/s, "
          f"{s['mean_iters']:.1f} iterations/fit, all converged: {s['all_converged']}")


if __name__ == "__main__":
    main()
