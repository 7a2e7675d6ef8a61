"""Benchmark ARAPLayer (torch, differentiable) against poe.arap.SmoothedARAP (numpy) in one process.

Run from the repository root::

    python benchmarks/arap_layer.py                  # B = 32 frames, iterations 3, 5, 10
    python benchmarks/arap_layer.py --iters 5 --repeats 3 --threads 1

Problem: the default finger's envelope (the mesh POE-M deforms), handles = the 7 key points and
the base disk (README order), ``B`` frames whose key points are bent by angles spread over
[0.1, 0.6] rad about random horizontal axes through the base, plus 0.3 mm noise.

Printed:

* gradient fidelity per iteration count: the layer's directional derivative against that of the
  converged solve (central differences), from the rest pose and from the converged solution;
* accuracy per iteration count: mean / max vertex distance (mm) from the start to the converged
  mesh (``SmoothedARAP.solve`` with Anderson acceleration, tol 1e-10) over the frames, and the
  layer's largest deviation from ``SmoothedARAP.solve(..., anderson=0, tol=0)`` at equal iterations;
* time for the B frames: the numpy solver's forward (one batched ``solve`` of the B frames, and one
  ``solve`` per frame; anderson=0, tol=0, no warm start: the same iterations), the layer's forward without autograd, its forward with
  autograd, and forward + backward (``loss = sum(V * C)`` for a fixed random ``C``), also from
  given positions and rotations (``initial=``, ``initial_rotations=`` of a converged solve); best of
  ``--repeats``, the methods taking turns (the machine is shared: the minimum is the least
  disturbed). Ratios are against the batched numpy forward of the same run. The last column is
  the numpy solve as POE-M runs it (Anderson acceleration, tol 1e-6, at most 25 iterations).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from poe.arap import SmoothedARAP
from poe.finger import default_finger
from poe.models.arap_layer import ARAPLayer


def bent_targets(env, handles, frames, seed=0):
    """(frames, h, 3) targets: the key points bent about random horizontal axes, base at rest."""
    V = np.asarray(env.vertices, np.float64)
    rng = np.random.default_rng(seed)
    kp = V[env.keypoint_ids]
    z0 = V[env.base_ids, 2].max()
    length = V[:, 2].max() - z0
    out = np.repeat(V[handles][None], frames, 0)
    for f, angle in enumerate(np.linspace(0.1, 0.6, frames)):
        az = rng.uniform(0.0, 2 * np.pi)
        c, s = np.cos(az), np.sin(az)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        p = kp @ Rz  # into a frame where the bend is in the y-z plane
        rho = length / angle
        phi = np.clip(p[:, 2] - z0, 0.0, None) / rho
        q = p.copy()
        q[:, 1] = rho - (rho - p[:, 1]) * np.cos(phi)
        q[:, 2] = z0 + (rho - p[:, 1]) * np.sin(phi)
        out[f, :len(kp)] = q @ Rz.T + rng.normal(0.0, 0.3, kp.shape)
    return out


def interleaved(fns, repeats):
    best = {k: np.inf for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def accuracy(env, handles, targets, lam, iters_list):
    solver = SmoothedARAP(env.vertices, env.faces, handles, lam=lam)
    conv = np.stack([solver.solve(t, max_iters=3000, tol=1e-10, warm_start=False).vertices for t in targets])
    rows = []
    for iters in iters_list:
        ref = np.stack([solver.solve(t, max_iters=iters, tol=0, anderson=0, warm_start=False).vertices
                        for t in targets])
        layer = ARAPLayer(env.vertices, env.faces, handles, lam=lam, iters=iters)
        with torch.no_grad():
            out = layer(torch.tensor(targets)).numpy()
        d = np.linalg.norm(ref - conv, axis=2)
        rows.append((iters, float(d.mean()), float(d.max()), float(np.abs(out - ref).max())))
    # the numpy solver as POE-M runs it (Anderson acceleration, tol 1e-6, at most 25 iterations)
    acc = np.stack([solver.solve(t, max_iters=25, tol=1e-6, warm_start=False).vertices for t in targets])
    d = np.linalg.norm(acc - conv, axis=2)
    rows.append(("numpy, Anderson, <= 25", float(d.mean()), float(d.max()), float("nan")))
    return rows


def gradient_fidelity(env, handles, targets, lam, iters_list, frames=4, eps=1e-3, seed=2):
    """Relative error of the layer's directional derivative (central differences of its forward,
    which equal its gradient to 1e-5, see the tests) against that of the converged solve, for a
    start at the rest pose and at the converged solution (positions and rotations, held fixed)."""
    solver = SmoothedARAP(env.vertices, env.faces, handles, lam=lam)
    rng = np.random.default_rng(seed)
    k = len(env.keypoint_ids)

    def conv(t):
        return solver.solve(t, max_iters=5000, tol=1e-13, warm_start=False)

    cases = []
    for t in targets[np.linspace(0, len(targets) - 1, frames).astype(int)]:
        u = np.zeros_like(t)
        u[:k] = rng.normal(size=(k, 3))  # key points only (the base stays clamped)
        c = conv(t)
        d_conv = (conv(t + eps * u).vertices - conv(t - eps * u).vertices) / (2 * eps)
        cases.append((t, u, c, d_conv))
    rows = []
    for iters in iters_list:
        layer = ARAPLayer(env.vertices, env.faces, handles, lam=lam, iters=iters)
        err_rest, err_fixed, cos_rest, cos_fixed = [], [], [], []
        for t, u, c, d_conv in cases:
            V0, R0 = torch.tensor(c.vertices)[None], torch.tensor(c.rotations)[None]
            with torch.no_grad():
                def f(x, start):
                    x = torch.tensor(x)[None]
                    return (layer(x) if start is None else layer(x, initial=start[0], initial_rotations=start[1]))[0].numpy()
                d_rest = (f(t + eps * u, None) - f(t - eps * u, None)) / (2 * eps)
                d_fix = (f(t + eps * u, (V0, R0)) - f(t - eps * u, (V0, R0))) / (2 * eps)
            scale = np.linalg.norm(d_conv)
            err_rest.append(np.linalg.norm(d_rest - d_conv) / scale)
            err_fixed.append(np.linalg.norm(d_fix - d_conv) / scale)
            cos_rest.append(np.sum(d_rest * d_conv) / (np.linalg.norm(d_rest) * scale))
            cos_fixed.append(np.sum(d_fix * d_conv) / (np.linalg.norm(d_fix) * scale))
        rows.append((iters, float(np.mean(err_rest)), float(np.mean(cos_rest)), float(np.mean(err_fixed)),
                     float(np.mean(cos_fixed))))
    return rows


def timings(env, handles, targets, lam, iters, repeats, solver_kind):
    solver = SmoothedARAP(env.vertices, env.faces, handles, lam=lam)
    layer = ARAPLayer(env.vertices, env.faces, handles, lam=lam, iters=iters, solver=solver_kind)
    C = torch.tensor(np.random.default_rng(1).normal(size=(len(targets), layer.n, 3)))
    x = torch.tensor(targets)

    def numpy_forward():  # one batched solve (the B frames at once)
        solver.solve(targets, max_iters=iters, tol=0, anderson=0)

    def numpy_per_frame():
        for t in targets:
            solver.solve(t, max_iters=iters, tol=0, anderson=0, warm_start=False)

    def numpy_anderson():
        solver.solve(targets, max_iters=25, tol=1e-6)

    def layer_nograd():
        with torch.no_grad():
            layer(x)

    def layer_forward():
        layer(x.clone().requires_grad_(True))

    def layer_fwd_bwd():
        xg = x.clone().requires_grad_(True)
        (layer(xg) * C).sum().backward()

    conv = [solver.solve(t, max_iters=200, tol=1e-9, warm_start=False) for t in targets]
    V0 = torch.tensor(np.stack([c.vertices for c in conv]))
    R0 = torch.tensor(np.stack([c.rotations for c in conv]))

    def layer_fwd_bwd_start():  # from given positions and rotations (a converged solve)
        xg = x.clone().requires_grad_(True)
        (layer(xg, initial=V0, initial_rotations=R0) * C).sum().backward()

    r = interleaved({"numpy": numpy_forward, "numpy_frames": numpy_per_frame, "anderson": numpy_anderson, "nograd": layer_nograd, "forward": layer_forward,
                     "fwd_bwd": layer_fwd_bwd, "fwd_bwd_start": layer_fwd_bwd_start}, repeats)
    return r, layer


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=32, help="batch size B (default 32)")
    ap.add_argument("--iters", type=int, nargs="+", default=[3, 5, 10], help="iteration counts to time")
    ap.add_argument("--accuracy-iters", type=int, nargs="+", default=[1, 2, 3, 5, 10, 20, 50])
    ap.add_argument("--timing-only", action="store_true", help="skip the accuracy and gradient tables")
    ap.add_argument("--lam", type=float, default=5e-4)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (POE-M trains with 1)")
    ap.add_argument("--solver", default="auto", choices=["auto", "scipy", "dense"])
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    env = default_finger().envelope
    handles = np.concatenate([env.keypoint_ids, env.base_ids])
    targets = bent_targets(env, handles, args.frames)
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"finger envelope: {len(env.vertices)} vertices, {len(handles)} handles, lam {args.lam:g}, "
          f"B = {args.frames}, torch {torch.__version__}, {args.threads} thread(s)")
    if not args.timing_only:
        print("\naccuracy (mm; vertex distance to the converged mesh, mean / max over the frames)")
        print("| iterations | mean | max | layer vs SmoothedARAP(anderson=0), max |")
        print("|---:|---:|---:|---:|")
        for iters, mean, mx, dev in accuracy(env, handles, targets, args.lam, args.accuracy_iters):
            print(f"| {iters} | {mean:.3f} | {mx:.3f} | {dev:.1e} |".replace("| nan |", "| - |"))
        print("\ngradient fidelity: relative error |J_layer u - J_conv u| / |J_conv u| and cosine of J_layer u with "
              "J_conv u (mean over 4 frames, random key-point direction u; J_conv: the converged solve)")
        print("| iterations | rest start: error | rest start: cosine | converged start: error | converged start: cosine |")
        print("|---:|---:|---:|---:|---:|")
        for iters, e_r, c_r, e_f, c_f in gradient_fidelity(env, handles, targets, args.lam, args.accuracy_iters):
            print(f"| {iters} | {e_r:.3f} | {c_r:.3f} | {e_f:.3f} | {c_f:.3f} |")
    print(f"\ntime for B = {args.frames} frames (ms, best of {args.repeats}; ratio to the numpy forward)")
    print("| iterations | solver | numpy forward (batch) | numpy, frame by frame | layer no-grad | layer forward | "
          "layer fwd+bwd | fwd+bwd from a converged start | numpy, Anderson, <= 25 iterations (batch) |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for iters in args.iters:
        r, layer = timings(env, handles, targets, args.lam, iters, args.repeats, args.solver)
        base = r["numpy"]
        cells = " | ".join(f"{1e3 * r[k]:.0f} ({r[k] / base:.2f}x)" for k in ("numpy_frames", "nograd", "forward", "fwd_bwd", "fwd_bwd_start",
                                                                    "anderson"))
        print(f"| {iters} | {layer.solver} | {1e3 * base:.0f} | {cells} |")


if __name__ == "__main__":
    main()
