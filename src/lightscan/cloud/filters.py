"""Point-cloud cleaning through Open3D: voxel down-sampling and statistical outlier removal.

Both work on a :class:`~lightscan.cloud.io.PointCloudData` (mm) and return a new one with
the same comments and frame; colours, normals and per-point uncertainties follow their
points. Outlier removal keeps them for the points it keeps; the down-sampling averages
colours and normals per voxel and, when the cloud carries ``uncertainty_mm``, places each
voxel's point at the inverse-variance weighted mean of its points with the sigma of that
mean, ``1 / sqrt(sum 1 / sigma_i**2)``. Fusing several cameras' clouds doubles the points
where they overlap; a voxel of about the point spacing evens the density again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive
from lightscan.cloud.io import PointCloudData

__all__ = ["MIN_WEIGHT_SIGMA_MM", "CleanReport", "clean_cloud", "remove_statistical_outliers", "voxel_downsample"]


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


#: Smallest sigma (mm) used as a weight in the per-voxel inverse-variance mean, so a point
#: given as exact (sigma 0) dominates its voxel without dividing by zero.
MIN_WEIGHT_SIGMA_MM = 1e-9


def _voxel_weighted(cloud: PointCloudData, size: float) -> PointCloudData:
    """Per-voxel inverse-variance mean of the points, colours and normals, with the mean's sigma."""
    assert cloud.uncertainty_mm is not None
    points = cloud.points_mm
    origin = points.min(axis=0) - 0.5 * size
    keys = np.floor((points - origin) / size).astype(np.int64)
    _unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_vox = int(inverse.max()) + 1
    weight = 1.0 / np.maximum(cloud.uncertainty_mm, MIN_WEIGHT_SIGMA_MM) ** 2
    wsum = np.bincount(inverse, weights=weight, minlength=n_vox)

    def mean(values: np.ndarray) -> np.ndarray:
        cols = [np.bincount(inverse, weights=weight * values[:, k], minlength=n_vox) for k in range(values.shape[1])]
        return np.stack(cols, axis=1) / wsum[:, None]

    out_points = mean(points)
    colors = None
    if cloud.colors is not None:
        colors = np.clip(np.rint(mean(cloud.colors.astype(np.float64))), 0, 255).astype(np.uint8)
    normals = None
    if cloud.normals is not None:
        normals = mean(cloud.normals)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    sigma = 1.0 / np.sqrt(wsum)
    exact = np.bincount(inverse, weights=(cloud.uncertainty_mm == 0).astype(np.float64), minlength=n_vox) > 0
    sigma[exact] = 0.0
    return PointCloudData(out_points, colors, normals, cloud.comments, cloud.frame, sigma)


def voxel_downsample(cloud: PointCloudData, voxel_mm: float) -> PointCloudData:
    """One point per occupied ``voxel_mm`` cube: the mean of its points (and of their colours / normals).

    When the cloud carries ``uncertainty_mm`` the mean is weighted by ``1 / sigma**2`` and the
    voxel's point gets the sigma of that weighted mean, ``1 / sqrt(sum 1 / sigma_i**2)`` (mm):
    independent measurements of one spot combine into a more precise one.

    Parameters
    ----------
    cloud : PointCloudData
        The cloud (mm).
    voxel_mm : float
        Edge of the voxel cube (mm), > 0.

    Returns
    -------
    PointCloudData
        One point per occupied voxel, same comments and frame.

    Raises
    ------
    InputError
        ``voxel_mm`` not > 0.
    """
    size = check_positive(voxel_mm, "voxel_mm")
    if cloud.count == 0:
        return cloud
    if cloud.uncertainty_mm is not None:
        return _voxel_weighted(cloud, size)
    return _from_open3d(_to_open3d(cloud).voxel_down_sample(size), cloud)


def remove_statistical_outliers(
    cloud: PointCloudData, *, neighbors: int = 20, std_ratio: float = 3.0
) -> tuple[PointCloudData, np.ndarray]:
    """Drop points whose mean distance to their ``neighbors`` nearest is unusual.

    A point goes when that mean distance exceeds the cloud's mean of it by more than
    ``std_ratio`` standard deviations (Open3D's ``remove_statistical_outlier``). Colours,
    normals and ``uncertainty_mm`` of the kept points are kept.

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
    sigma = cloud.uncertainty_mm[keep] if cloud.uncertainty_mm is not None else None
    kept = PointCloudData(cloud.points_mm[keep], colors, normals, cloud.comments, cloud.frame, sigma)
    return kept, keep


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
