"""Several cameras' point maps into one cloud: the world frame, per-camera depth, fusion by concatenation.

The rig's world frame is camera 0's. :func:`~lightscan.geometry.triangulate.triangulate`
already returns world-frame points; maps in a camera's own frame are moved here. The
fused cloud is every camera's valid points, camera 0's first (no resampling: each point
keeps its own camera's measurement).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lightscan._core.errors import InputError
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel

__all__ = ["depth_along_camera", "fuse_pointmaps", "grey_colors", "pointmap_in_world"]


def pointmap_in_world(pmap: PointMap, model: RigModel, camera_index: int) -> PointMap:
    """``pmap`` expressed in the world frame (triangulate already gives it; camera frames are moved)."""
    if pmap.frame == "world":
        return pmap
    if pmap.frame != f"cam{camera_index}":
        raise InputError(f"pmap.frame: expected 'world' or 'cam{camera_index}', got {pmap.frame!r}")
    world_from_cam = model.cams_from_world[camera_index].inverse()
    points = np.full(pmap.points_mm.shape, np.nan)
    points[pmap.valid] = world_from_cam.apply(pmap.points_mm[pmap.valid])
    return PointMap(points, pmap.valid, "world", pmap.residual_mm)


def depth_along_camera(pmap: PointMap, model: RigModel, camera_index: int) -> np.ndarray:
    """``(H, W)`` depth along camera ``camera_index``'s axis (mm) of a world-frame point map, NaN where invalid."""
    depth = np.full(pmap.valid.shape, np.nan)
    depth[pmap.valid] = model.cams_from_world[camera_index].apply(pmap.points_mm[pmap.valid])[:, 2]
    return depth


def grey_colors(texture: np.ndarray, valid: np.ndarray) -> np.ndarray:
    grey = np.asarray(texture)[valid]
    scale = 255.0 / max(float(np.iinfo(texture.dtype).max) if texture.dtype.kind in "ui" else 1.0, 1e-12)
    g = np.clip(grey.astype(np.float64) * scale, 0, 255).astype(np.uint8)
    return np.repeat(g[:, None], 3, axis=1)


def fuse_pointmaps(
    pmaps: Sequence[PointMap], colors: Sequence[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(points (N, 3), colors (N, 3) uint8 or None)``: the valid points of every map, in order.

    Parameters
    ----------
    pmaps : sequence of PointMap
        World-frame maps (``frame == "world"``).
    colors : sequence of (n_i, 3) uint8 arrays, optional
        One per map, for its valid points in row-major order.

    Raises
    ------
    InputError
        A map not in the world frame, or colours that do not match the points.
    """
    for i, p in enumerate(pmaps):
        if p.frame != "world":
            raise InputError(f"pmaps[{i}]: expected a world-frame point map, got frame {p.frame!r}")
    points = np.concatenate([p.points() for p in pmaps]) if pmaps else np.empty((0, 3))
    if colors is None:
        return points, None
    if len(colors) != len(pmaps):
        raise InputError(f"colors: expected one array per point map ({len(pmaps)}), got {len(colors)}")
    for i, (p, c) in enumerate(zip(pmaps, colors, strict=True)):
        if np.shape(c) != (p.count, 3):
            raise InputError(f"colors[{i}]: expected shape ({p.count}, 3), got {np.shape(c)}")
    return points, np.concatenate(colors).astype(np.uint8) if colors else np.empty((0, 3), np.uint8)
