"""A fixed virtual structured-light camera: partial point cloud and red-marker key points.

The deformed surface (and the probe, which occludes but is segmented out by colour) is ray
cast with open3d's ``RaycastingScene`` from a pinhole camera; only what the camera sees is kept.
Depth noise acts along the ray; points seen at grazing angles (silhouette edges) are dropped with
rising probability or jittered (segmentation errors); the cloud is randomly downsampled.
"""

from __future__ import annotations

import numpy as np

from .._optional import require_package
from .config import CameraConfig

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
    config : CameraConfig
    faces : (m, 3) int
        Triangles of the finger's rest mesh (the topology stays fixed).
    """

    def __init__(self, config: CameraConfig, faces: np.ndarray):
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

    def _scene(self, vertices: np.ndarray, probe: tuple[np.ndarray, float] | None):
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene()
        fid = scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
                                  o3d.core.Tensor(np.ascontiguousarray(self.faces, dtype=np.uint32)))
        if probe is not None:
            centre, radius = probe
            sph = o3d.geometry.TriangleMesh.create_sphere(radius=float(radius), resolution=12)
            sv = np.asarray(sph.vertices) + np.asarray(centre)[None, :]
            scene.add_triangles(o3d.core.Tensor(sv.astype(np.float32)),
                                o3d.core.Tensor(np.asarray(sph.triangles).astype(np.uint32)))
        return scene, fid

    def observe(self, vertices: np.ndarray, keypoint_ids: np.ndarray, rng: np.random.Generator,
                probe: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Partial cloud and markers of the deformed surface.

        Parameters
        ----------
        vertices : (n, 3) float
            Deformed rest-mesh vertices (mm).
        keypoint_ids : (7,) int
            Marker vertices.
        rng : numpy Generator
        probe : (centre (3,), radius) or None
            A probe sphere that occludes the finger.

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
        pts = pts[keep]
        if len(pts) > cfg.n_points:
            pts = pts[np.sort(rng.choice(len(pts), cfg.n_points, replace=False))]
        if len(pts) == 0:  # never happens for a camera aimed at the finger; keep the format valid
            pts = np.asarray(vertices)[keypoint_ids[:1]]
        kp, vis = self._markers(scene, fid, vertices, keypoint_ids, rng)
        return pts.astype(np.float32), kp, vis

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
