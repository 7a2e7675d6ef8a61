"""The finger's meridian profile: outer and cavity radii as functions of height."""

from __future__ import annotations

import numpy as np

from .config import FingerConfig

__all__ = ["outer_radius", "cavity_radius", "meridian_pieces"]


def outer_radius(cfg: FingerConfig, z: np.ndarray | float) -> np.ndarray:
    """Outer radius of the finger at heights ``z`` (mm); 0 above the tip.

    Parameters
    ----------
    cfg : FingerConfig
    z : (k,) float
    """
    z = np.asarray(z, dtype=float)
    zb = cfg.body_length
    cone = cfg.base_radius + (cfg.tip_radius - cfg.base_radius) * np.clip(z, 0, zb) / zb
    if cfg.tip_shape == "flat":
        return np.where((z >= 0) & (z <= cfg.length), cone, 0.0)
    h = cfg.tip_cap_height
    u = np.clip((z - zb) / h, 0.0, 1.0)
    cap = cfg.tip_radius * np.sqrt(np.clip(1.0 - u**2, 0.0, 1.0))
    r = np.where(z <= zb, cone, cap)
    return np.where((z >= 0) & (z <= cfg.length), r, 0.0)


def _cavity_end_height(cfg: FingerConfig) -> float:
    return cfg.cavity_depth - cfg.cavity_tip_radius


def cavity_radius(cfg: FingerConfig, z: np.ndarray | float) -> np.ndarray:
    """Radius of the central cavity at heights ``z`` (mm); 0 where there is no cavity.

    The cavity is a cone from ``cavity_base_radius`` at z = 0 to ``cavity_tip_radius`` at
    ``cavity_depth - cavity_tip_radius``, closed by a hemispherical end of that radius.
    """
    z = np.asarray(z, dtype=float)
    ze = _cavity_end_height(cfg)
    cone = cfg.cavity_base_radius + (cfg.cavity_tip_radius - cfg.cavity_base_radius) * np.clip(z, 0, ze) / ze
    u = np.clip((z - ze) / cfg.cavity_tip_radius, 0.0, 1.0)
    cap = cfg.cavity_tip_radius * np.sqrt(np.clip(1.0 - u**2, 0.0, 1.0))
    r = np.where(z <= ze, cone, cap)
    return np.where((z >= 0) & (z <= cfg.cavity_depth), r, 0.0)


def _ellipse_arc(center_z: float, a_r: float, a_z: float, n: int, upward: bool) -> np.ndarray:
    """Quarter ellipse from (a_r, center_z) to (0, center_z + a_z) (or the reverse)."""
    t = np.linspace(0.0, np.pi / 2, n)
    pts = np.stack([a_r * np.cos(t), center_z + a_z * np.sin(t)], axis=1)
    return pts if upward else pts[::-1]


def meridian_pieces(cfg: FingerConfig, resolution: float = 0.02) -> list[np.ndarray]:
    """The closed meridian as smooth pieces between sharp corners, pole to pole.

    Returns
    -------
    pieces : list of (k, 2) float
        Dense polylines of (r, z) in order: cavity (apex pole -> base inner edge), base
        annulus, outer wall (base outer edge -> tip pole). Consecutive pieces share their end points.
    """
    n = lambda length: max(8, int(np.ceil(length / resolution)))  # noqa: E731
    ze = _cavity_end_height(cfg)
    rc = cfg.cavity_tip_radius
    # Cavity: from the apex pole down to the base inner edge.
    cap_in = _ellipse_arc(ze, rc, rc, n(np.pi * rc / 2), upward=False)  # apex -> (rc, ze)
    cone_in = np.linspace([rc, ze], [cfg.cavity_base_radius, 0.0], n(np.hypot(ze, cfg.cavity_base_radius - rc)))
    cavity = np.concatenate([cap_in, cone_in[1:]])
    base = np.linspace([cfg.cavity_base_radius, 0.0], [cfg.base_radius, 0.0], n(cfg.base_radius - cfg.cavity_base_radius))
    zb = cfg.body_length
    cone_out = np.linspace([cfg.base_radius, 0.0], [cfg.tip_radius, zb], n(np.hypot(zb, cfg.base_radius - cfg.tip_radius)))
    if cfg.tip_shape == "rounded":
        h = cfg.tip_cap_height
        cap_out = _ellipse_arc(zb, cfg.tip_radius, h, n(np.pi * max(h, cfg.tip_radius) / 2), upward=True)
        outer = [np.concatenate([cone_out, cap_out[1:]])]
    else:
        disk = np.linspace([cfg.tip_radius, cfg.length], [0.0, cfg.length], n(cfg.tip_radius))
        outer = [cone_out, disk]
    return [cavity, base, *outer]
