"""A fixed virtual structured-light camera: partial point cloud and red-marker key points.

The deformed surface (and the probe, which occludes but is segmented out by colour) is ray
cast with open3d's ``RaycastingScene`` from a pinhole camera; only what the camera sees is kept.
Depth noise acts along the ray; points seen at grazing angles (silhouette edges) are dropped with
rising probability or jittered; the cloud is randomly downsampled.  On top of this clean camera,
the errors of a real HSV pipeline (``TwinCameraConfig.nuisances``): a share of the cloud replaced by
mis-segmented points (the base plate, the arm's end-effector, mixed pixels / shadows behind the
silhouette), and marker detections that are missed, offset or swapped between neighbours.
"""

from __future__ import annotations

import numpy as np

from .._optional import require_package
from .config import TwinCameraConfig

__all__ = ["VirtualCamera", "vertex_normals"]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) of a triangle mesh."""
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


class VirtualCamera:
    """Ray-casting pinhole camera at a fixed pose.

    Parameters
    ----------
    config : TwinCameraConfig
    faces : (m, 3) int
        Triangles of the finger's rest mesh (the topology stays fixed).
    """

    def __init__(self, config: TwinCameraConfig, faces: np.ndarray):
        self.config = config
        self.faces = np.asarray(faces, dtype=np.int64)
        o3d = require_package("open3d", extra="sim", purpose="the virtual camera of the twin")
        self._o3d = o3d
        self.eye = np.asarray(config.position, dtype=float)
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            fov_deg=config.fov_deg, center=list(map(float, config.target)), eye=list(map(float, self.eye)),
            up=list(map(float, config.up)), width_px=int(config.width), height_px=int(config.height))
        self._rays = rays
        self._dirs = rays.numpy().reshape(-1, 6)[:, 3:].astype(np.float64)

    def _probe_mesh(self, probe) -> tuple[np.ndarray, np.ndarray]:
        """Triangles of the end-effector: a sphere, or a capsule (two spheres and a cylinder)."""
        o3d = self._o3d
        a, b, radius = np.asarray(probe.a, float), np.asarray(probe.b, float), float(probe.radius)
        parts = [(o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=12), a)]
        L = float(np.linalg.norm(b - a))
        if L > 1e-9:
            parts.append((o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=12), b))
            cyl = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=L, resolution=16, split=1)
            z = (b - a) / L
            x = np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0])
            x /= np.linalg.norm(x)
            cyl.rotate(np.stack([x, np.cross(z, x), z], axis=1), center=(0, 0, 0))
            parts.append((cyl, 0.5 * (a + b)))
        verts, tris, off = [], [], 0
        for mesh, centre in parts:
            v = np.asarray(mesh.vertices) + centre[None, :]
            verts.append(v)
            tris.append(np.asarray(mesh.triangles) + off)
            off += len(v)
        return np.concatenate(verts), np.concatenate(tris)

    def _scene(self, vertices: np.ndarray, probe):
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene()
        fid = scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                                  o3d.core.Tensor(np.ascontiguousarray(self.faces, dtype=np.uint32)))
        if probe is not None:
            sv, st = self._probe_mesh(probe)
            scene.add_triangles(o3d.core.Tensor(sv.astype(np.float32)), o3d.core.Tensor(st.astype(np.uint32)))
        return scene, fid

    def observe(self, vertices: np.ndarray, keypoint_ids: np.ndarray, rng: np.random.Generator,
                probe=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Partial cloud and markers of the deformed surface.

        Parameters
        ----------
        vertices : (n, 3) float
            Deformed rest-mesh vertices (mm).
        keypoint_ids : (7,) int
            Marker vertices.
        rng : numpy Generator
        probe : poe.sim.twin.Probe or None
            The arm's end-effector (sphere or capsule), which occludes the finger.

        Returns
        -------
        cloud : (p, 3) float32
            Visible finger points with noise, downsampled to at most ``n_points``.
        keypoints : (7, 3) float64
            Noisy marker positions (NaN where hidden).
        visible : (7,) bool
        """
        cfg = self.config
        scene, fid = self._scene(vertices, probe)
        ans = scene.cast_rays(self._rays)
        t = ans["t_hit"].numpy().reshape(-1)
        gid = ans["geometry_ids"].numpy().reshape(-1)
        normals = ans["primitive_normals"].numpy().reshape(-1, 3)
        hit = np.isfinite(t) & (gid == fid)
        d = self._dirs[hit]
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        cosang = np.abs(np.einsum("ij,ij->i", dn, normals[hit]))
        depth = t[hit] * np.linalg.norm(d, axis=1)
        # Segmentation errors at the silhouette: drop or jitter grazing points.
        if cfg.grazing_dropout > 0:
            keep = rng.random(len(cosang)) < np.clip(cosang / cfg.grazing_dropout, 0.0, 1.0)
        else:
            keep = np.ones(len(cosang), bool)
        depth = depth + cfg.depth_noise * rng.standard_normal(len(depth))
        edge = cosang < 2 * max(cfg.grazing_dropout, 1e-9)
        depth = depth + edge * cfg.edge_noise * rng.standard_normal(len(depth))
        pts = self.eye[None, :] + dn * depth[:, None]
        pts, dn, edge = pts[keep], dn[keep], edge[keep]
        if len(pts) > cfg.n_points:
            pick = np.sort(rng.choice(len(pts), cfg.n_points, replace=False))
            pts, dn, edge = pts[pick], dn[pick], edge[pick]
        if len(pts) == 0:  # never happens for a camera aimed at the finger; keep the format valid
            pts = np.asarray(vertices)[keypoint_ids[:1]]
        elif cfg.nuisances and cfg.missegmented_share > 0:
            pts = self._missegment(pts, dn, edge, vertices, probe, rng)
        kp, vis = self._markers(scene, fid, vertices, keypoint_ids, rng)
        if cfg.nuisances:
            kp, vis = self._marker_errors(kp, vis, rng)
        return pts.astype(np.float32), kp, vis

    def _missegment(self, pts, dn, edge, vertices, probe, rng):
        """Replace ``round(missegmented_share * len(pts))`` random points by mis-segmented ones.

        Each comes, with equal odds, from the base plate beside the finger (3-20 mm outside its foot),
        the end-effector's camera-facing side (only when there is one; else the base) or a mixed
        pixel behind a silhouette point (pushed 3-15 mm further along its ray).
        """
        n_bad = int(round(self.config.missegmented_share * len(pts)))
        if n_bad == 0:
            return pts
        pts = pts.copy()
        idx = rng.choice(len(pts), n_bad, replace=False)
        source = rng.integers(0, 3, n_bad)
        if probe is None:
            source[source == 1] = 0
        V = np.asarray(vertices)
        foot = float(np.hypot(V[:, 0], V[:, 1])[V[:, 2] < 0.5].max())
        cam_az = np.arctan2(self.eye[1], self.eye[0])
        edges = np.flatnonzero(edge) if edge.any() else np.arange(len(pts))
        for i, src in zip(idx, source):
            if src == 0:
                r, az = foot + rng.uniform(3.0, 20.0), cam_az + rng.uniform(-1.2, 1.2)
                pts[i] = [r * np.cos(az), r * np.sin(az), 0.0]
            elif src == 1:
                a, b = np.asarray(probe.a, float), np.asarray(probe.b, float)
                c = a + rng.random() * (b - a)
                v = rng.standard_normal(3)
                v /= np.linalg.norm(v)
                if v @ (self.eye - c) < 0:
                    v = -v
                pts[i] = c + probe.radius * v
            else:
                j = int(rng.choice(edges))
                pts[i] = pts[j] + dn[j] * rng.uniform(3.0, 15.0)
        return pts

    def _marker_errors(self, kp, vis, rng):
        """Missed, offset and swapped marker detections (a copy); hidden markers stay NaN."""
        cfg = self.config
        kp, vis = kp.copy(), vis.copy()
        if cfg.marker_miss > 0:
            missed = vis & (rng.random(len(vis)) < cfg.marker_miss)
            kp[missed], vis[missed] = np.nan, False
        if cfg.marker_offset > 0 and cfg.marker_offset_mm > 0:
            off = vis & (rng.random(len(vis)) < cfg.marker_offset)
            v = rng.standard_normal((int(off.sum()), 3))
            kp[off] += cfg.marker_offset_mm * v / np.linalg.norm(v, axis=1, keepdims=True)
        if cfg.marker_swap > 0 and rng.random() < cfg.marker_swap:
            pairs = np.flatnonzero(vis[:-1] & vis[1:])
            if pairs.size:
                i = int(rng.choice(pairs))
                kp[[i, i + 1]] = kp[[i + 1, i]]
        return kp, vis

    def _markers(self, scene, fid, vertices, keypoint_ids, rng):
        cfg = self.config
        o3d = self._o3d
        target = np.asarray(vertices)[keypoint_ids]
        d = target - self.eye[None, :]
        dist = np.linalg.norm(d, axis=1)
        rays = np.concatenate([np.repeat(self.eye[None, :], len(target), 0), d / dist[:, None]], axis=1)
        ans = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
        t = ans["t_hit"].numpy()
        gid = ans["geometry_ids"].numpy()
        vn = vertex_normals(np.asarray(vertices), self.faces)[keypoint_ids]
        facing = -np.einsum("ij,ij->i", vn, d / dist[:, None])
        visible = (gid == fid) & (t >= dist - 1.0) & (facing > cfg.marker_min_cos)
        kp = target + cfg.marker_noise * rng.standard_normal(target.shape)
        kp[~visible] = np.nan
        return kp, visible
