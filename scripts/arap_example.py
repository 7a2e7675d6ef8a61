"""Deform the POE finger mesh from moved key points with poe.arap and save a before/after picture.

    python scripts/arap_example.py --out runs/examples/arap_example.png --bend-deg 40

The same three steps work in a notebook::

    from poe.arap import SmoothedARAP
    solver = SmoothedARAP(V, F, handle_ids, lam=5e-4)     # weights + factorisation, once
    result = solver.solve(handle_positions)               # stateless; warm_start=True for streams
    result.vertices, result.energies, result.converged
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from poe.arap import SmoothedARAP


def load_mesh():
    """The default POE finger (mm), or a capsule of similar size if poe.finger is unavailable."""
    try:
        from poe.finger import default_finger
    except ImportError:
        import trimesh

        m = trimesh.creation.capsule(height=90.0, radius=12.0, count=[40, 40])
        V = np.asarray(m.vertices) + [0.0, 0.0, 57.0]
        F = np.asarray(m.faces)
        base = np.flatnonzero(V[:, 2] <= V[:, 2].min() + 5.0)
        order = np.argsort(V[:, 2])
        keys = np.array([order[int(q * (len(V) - 1))] for q in np.linspace(0.3, 1.0, 7)])
        return V, F, base, keys, "capsule (poe.finger missing)"
    finger = default_finger()
    # Surface ARAP moves what the handles pull: the cavity wall is joined to the outside only at
    # the base, so it would stay straight. Deform the outer surface (what the camera sees).
    outer = np.zeros(len(finger.vertices), dtype=bool)
    outer[finger.outer_ids] = True
    keep = outer[finger.faces].all(axis=1)
    used = np.unique(finger.faces[keep])
    new_id = np.full(len(finger.vertices), -1)
    new_id[used] = np.arange(len(used))
    V = finger.vertices[used]
    F = new_id[finger.faces[keep]]
    base = new_id[np.intersect1d(finger.base_ids, used)]
    if len(base) == 0:  # the outer wall starts above the clamp: fix its lowest ring
        base = np.flatnonzero(V[:, 2] <= V[:, 2].min() + 1e-6)
    keys = new_id[finger.keypoint_ids]
    return V, F, base, keys, "default POE finger, outer surface"


def bend(points, angle_rad, z0, length):
    """Constant-curvature bend in the y-z plane above height z0."""
    rho = length / angle_rad
    s = np.clip(points[:, 2] - z0, 0.0, None)
    out = points.copy()
    out[:, 1] = rho - (rho - points[:, 1]) * np.cos(s / rho)
    out[:, 2] = z0 + (rho - points[:, 1]) * np.sin(s / rho)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/examples/arap_example.png",
                    help="output picture (png); the default folder runs/ is ignored by git")
    ap.add_argument("--bend-deg", type=float, default=40.0, help="bend angle of the key points")
    ap.add_argument("--lam", type=float, default=5e-4, help="rotation smoothing weight")
    args = ap.parse_args(argv)

    V, F, base_ids, key_ids, name = load_mesh()
    z0 = V[base_ids, 2].max()
    targets = bend(V[key_ids], np.deg2rad(args.bend_deg), z0, V[:, 2].max() - z0)
    handle_ids = np.concatenate([base_ids, key_ids])
    handle_positions = np.vstack([V[base_ids], targets])

    solver = SmoothedARAP(V, F, handle_ids, lam=args.lam)
    result = solver.solve(handle_positions, max_iters=500, tol=1e-6)
    print(f"{name}: {len(V)} vertices, {result.iterations} iterations, converged={result.converged}, "
          f"energy {result.energies[0]:.4g} -> {result.energies[-1]:.4g}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10, 5))
    for k, (P, title) in enumerate([(V, "rest"), (result.vertices, f"ARAP, key points bent {args.bend_deg:g} deg")]):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.plot_trisurf(P[:, 0], P[:, 1], P[:, 2], triangles=F, color="0.8", edgecolor="none", alpha=0.9)
        ax.scatter(*V[key_ids].T if k == 0 else targets.T, color="red", s=25, depthshade=False)
        ax.set_title(title)
        ax.set_box_aspect(np.ptp(np.vstack([V, result.vertices]), axis=0))
        ax.view_init(elev=10, azim=0)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        lo, hi = np.vstack([V, result.vertices]).min(0), np.vstack([V, result.vertices]).max(0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print("saved", args.out)


if __name__ == "__main__":
    main()
