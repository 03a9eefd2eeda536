"""Point-cloud cleaning through Open3D: voxel down-sampling and statistical outlier removal.

Both work on a :class:`~lightscan.cloud.io.PointCloudData` (mm) and return a new one with
the same comments and frame; colours and normals follow their points (averaged per voxel
by the down-sampling). Fusing several cameras' clouds doubles the points where they
overlap; a voxel of about the point spacing evens the density again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive
from lightscan.cloud.io import PointCloudData

__all__ = ["CleanReport", "clean_cloud", "remove_statistical_outliers", "voxel_downsample"]


def _to_open3d(cloud: PointCloudData):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points_mm))
    if cloud.colors is not None:
        pc.colors = o3d.utility.Vector3dVector(cloud.colors.astype(np.float64) / 255.0)
    if cloud.normals is not None:
        pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    return pc


def _from_open3d(pc, like: PointCloudData) -> PointCloudData:
    colors = None
    if like.colors is not None:
        colors = np.clip(np.rint(np.asarray(pc.colors) * 255.0), 0, 255).astype(np.uint8)
    normals = np.asarray(pc.normals).copy() if like.normals is not None else None
    return PointCloudData(np.asarray(pc.points).copy(), colors, normals, like.comments, like.frame)


def voxel_downsample(cloud: PointCloudData, voxel_mm: float) -> PointCloudData:
    """One point per occupied ``voxel_mm`` cube: the mean of its points (and of their colours / normals).

    Raises
    ------
    InputError
        ``voxel_mm`` not > 0.
    """
    size = check_positive(voxel_mm, "voxel_mm")
    if cloud.count == 0:
        return cloud
    return _from_open3d(_to_open3d(cloud).voxel_down_sample(size), cloud)


def remove_statistical_outliers(
    cloud: PointCloudData, *, neighbors: int = 20, std_ratio: float = 3.0
) -> tuple[PointCloudData, np.ndarray]:
    """Drop points whose mean distance to their ``neighbors`` nearest is unusual.

    A point goes when that mean distance exceeds the cloud's mean of it by more than
    ``std_ratio`` standard deviations (Open3D's ``remove_statistical_outlier``).

    Returns
    -------
    (PointCloudData, (N,) bool)
        The kept points and the mask of kept points of the input.

    Raises
    ------
    InputError
        ``neighbors`` not an integer >= 1, or ``std_ratio`` not > 0.
    """
    if isinstance(neighbors, bool) or not isinstance(neighbors, (int, np.integer)) or neighbors < 1:
        raise InputError(f"neighbors: expected an integer >= 1, got {neighbors!r}")
    ratio = check_positive(std_ratio, "std_ratio")
    keep = np.zeros(cloud.count, bool)
    if cloud.count <= neighbors:
        keep[:] = True
        return cloud, keep
    _pc, index = _to_open3d(cloud).remove_statistical_outlier(nb_neighbors=int(neighbors), std_ratio=ratio)
    keep[np.asarray(index, dtype=np.int64)] = True
    normals = cloud.normals[keep] if cloud.normals is not None else None
    colors = cloud.colors[keep] if cloud.colors is not None else None
    return PointCloudData(cloud.points_mm[keep], colors, normals, cloud.comments, cloud.frame), keep


@dataclass(frozen=True)
class CleanReport:
    """What :func:`clean_cloud` did: point counts before and after each step."""

    n_input: int
    n_after_outliers: int
    n_output: int
    voxel_mm: float | None
    std_ratio: float | None


def clean_cloud(
    cloud: PointCloudData,
    *,
    voxel_mm: float | None = None,
    std_ratio: float | None = None,
    neighbors: int = 20,
) -> tuple[PointCloudData, CleanReport]:
    """Outlier removal (when ``std_ratio`` is given), then voxel down-sampling (when ``voxel_mm`` is given).

    Outliers go first, so a stray point does not pull a voxel's mean away from the surface.

    Raises
    ------
    InputError
        Neither step asked for, or a bad parameter.
    """
    if voxel_mm is None and std_ratio is None:
        raise InputError("clean_cloud: expected voxel_mm and/or std_ratio, got neither")
    out = cloud
    if std_ratio is not None:
        out, _keep = remove_statistical_outliers(out, neighbors=neighbors, std_ratio=std_ratio)
    n_mid = out.count
    if voxel_mm is not None:
        out = voxel_downsample(out, voxel_mm)
    return out, CleanReport(cloud.count, n_mid, out.count, voxel_mm, std_ratio)
