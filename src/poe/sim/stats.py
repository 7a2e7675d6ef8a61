"""Contact statistics of a twin dataset (docs/sim.md reports them for the default dataset).

``python -m poe.sim.stats data/sim/default-<hash>.h5`` prints them as JSON.

- *tip shift*: the tip-cap centroid of each contact sample against the same trajectory's last
  sample before the episode (the same servo goals: the arm works while the servos hold);
- *force*: the probe force of the contact samples (``samples/contact_force``);
- *outside the tendon-only workspace*: the distance from each contact sample's tip to the nearest
  tip of a sample without contact, compared with the same nearest-neighbour distance among the
  samples without contact (leave one out).
"""

from __future__ import annotations

import json
import sys

import numpy as np
from scipy.spatial import cKDTree

from ..data import PoeDataset

__all__ = ["contact_statistics", "tip_positions", "pre_contact_index"]


def tip_positions(ds: PoeDataset, cap_height: float = 104.0) -> np.ndarray:
    """Tip-cap centroid (N, 3) mm of every sample: the mean of the vertices above ``cap_height`` at rest."""
    cap = np.asarray(ds.finger.vertices)[:, 2] > cap_height
    return np.stack([ds.mesh_vertices(i)[cap].mean(axis=0) for i in range(len(ds))])


def pre_contact_index(contact: np.ndarray, trajectory: np.ndarray) -> np.ndarray:
    """For each sample, the last earlier sample of its trajectory without contact (-1: none)."""
    out = np.full(len(contact), -1)
    last = -1
    for i in range(len(contact)):
        if i == 0 or trajectory[i] != trajectory[i - 1]:
            last = -1
        out[i] = last
        if not contact[i]:
            last = i
    return out


def _quantiles(x: np.ndarray) -> dict:
    if not len(x):
        return {"n": 0}
    q = np.quantile(x, [0.0, 0.1, 0.5, 0.9, 1.0])
    return {"n": int(len(x)), "min": float(q[0]), "p10": float(q[1]), "median": float(q[2]), "p90": float(q[3]),
            "max": float(q[4]), "mean": float(np.mean(x))}


def contact_statistics(path, outside_mm: float = 5.0) -> dict:
    """Contact statistics of the dataset at ``path`` (needs ``mesh_vertices``); lengths mm, forces N."""
    with PoeDataset(path) as ds:
        if not ds.has_mesh:
            raise ValueError(f"{path}: contact statistics need the ground-truth meshes (store_mesh=true)")
        contact = np.asarray(ds.contact, bool)
        tips = tip_positions(ds)
        pre = pre_contact_index(contact, np.asarray(ds.trajectory))
        force = None if ds.contact_force is None else np.asarray(ds.contact_force, float)
        limit = (ds.attrs.get("config") or {}).get("contact", {}).get("force_limit")
    idx = np.flatnonzero(contact & (pre >= 0))
    shift = np.linalg.norm(tips[idx] - tips[pre[idx]], axis=1)
    free = np.flatnonzero(~contact)
    tree = cKDTree(tips[free])
    d_contact = tree.query(tips[contact])[0] if contact.any() else np.zeros(0)
    d_free = tree.query(tips[free], k=2)[0][:, 1] if len(free) > 1 else np.zeros(0)
    ref = float(np.quantile(d_free, 0.99)) if len(d_free) else float("nan")
    out = {"n_samples": int(len(contact)), "contact_share": float(contact.mean()),
           "tip_shift_vs_pre_contact": _quantiles(shift),
           "tip_distance_to_tendon_only_workspace": _quantiles(d_contact),
           "tendon_only_nn_distance": _quantiles(d_free),
           f"share_contact_tips_farther_than_{outside_mm:g}mm": float(np.mean(d_contact > outside_mm))
           if len(d_contact) else 0.0,
           "share_contact_tips_beyond_p99_of_tendon_only_nn": float(np.mean(d_contact > ref))
           if len(d_contact) else 0.0}
    if force is not None:
        out["contact_force"] = _quantiles(force[contact])
        out["force_without_contact_max"] = float(force[~contact].max()) if (~contact).any() else 0.0
        if limit:
            out["force_limit"] = float(limit)
            out["share_at_force_limit"] = float(np.mean(force[contact] >= 0.85 * limit)) if contact.any() else 0.0
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m poe.sim.stats DATASET.h5", file=sys.stderr)
        return 2
    print(json.dumps(contact_statistics(argv[0]), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
