"""Per-point uncertainty and colours through outlier removal and voxel down-sampling."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.cloud.filters import clean_cloud, remove_statistical_outliers, voxel_downsample
from lightscan.cloud.io import PointCloudData

VOXEL_MM = 10.0
GRID = 12  # voxels per side of the test grid (GRID**2 voxels in a plane)
SIGMAS_MM = np.array([0.05, 0.1, 0.2, 0.4])  # four measurements of every spot, unequal precision
N_VOXELS = GRID * GRID
# The normalised error of an inverse-variance mean is standard normal per axis: its RMS over
# 3 * N_VOXELS samples is 1 within about 3 / sqrt(2 * 3 * N_VOXELS) (4 standard errors).
RMS_TOL = 4.0 / np.sqrt(2 * 3 * N_VOXELS)


def _grid_cloud(rng: np.random.Generator) -> tuple[PointCloudData, np.ndarray]:
    ii, jj = np.meshgrid(np.arange(GRID), np.arange(GRID), indexing="ij")
    centres = np.stack([ii.ravel() * VOXEL_MM, jj.ravel() * VOXEL_MM, np.zeros(N_VOXELS)], axis=1)
    points = np.repeat(centres, SIGMAS_MM.size, axis=0)
    sigma = np.tile(SIGMAS_MM, N_VOXELS)
    points = points + rng.normal(size=points.shape) * sigma[:, None]
    colors = np.tile(np.array([[0, 100, 200]], np.uint8), (points.shape[0], 1))
    colors[:: SIGMAS_MM.size] = [255, 100, 0]  # the most precise point of each spot is orange
    normals = np.tile([0.0, 0.0, 1.0], (points.shape[0], 1))
    cloud = PointCloudData(points, colors, normals, ("units mm",), "world", sigma)
    return cloud, centres


def test_voxel_sigma_is_inverse_variance_mean_sigma() -> None:
    cloud, centres = _grid_cloud(np.random.default_rng(3))
    out = voxel_downsample(cloud, VOXEL_MM)
    assert out.count == N_VOXELS
    assert out.uncertainty_mm is not None and out.colors is not None and out.normals is not None
    expected = 1.0 / np.sqrt(np.sum(1.0 / SIGMAS_MM**2))
    np.testing.assert_allclose(out.uncertainty_mm, expected, rtol=1e-12)
    order = _grid_order(out.points_mm)
    err = out.points_mm[order] - centres
    normalised_rms = float(np.sqrt(np.mean((err / out.uncertainty_mm[order, None]) ** 2)))
    plain_rms = float(np.sqrt(np.mean(np.sum((_plain_means(cloud) - centres) ** 2, axis=1) / 3)))
    weighted_rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1) / 3)))
    print(
        f"\nvoxel sigma {expected:.4f} mm, normalised RMS {normalised_rms:.3f}, "
        f"weighted RMS {weighted_rms:.4f} mm vs plain mean {plain_rms:.4f} mm"
    )
    assert abs(normalised_rms - 1.0) < RMS_TOL
    assert weighted_rms < plain_rms
    # colours are weighted too: the precise orange point dominates
    w = 1.0 / SIGMAS_MM**2
    red = np.rint((255 * w[0] + 0 * w[1:].sum()) / w.sum())
    assert np.all(out.colors[:, 0] == red)
    np.testing.assert_allclose(out.normals, np.tile([0.0, 0.0, 1.0], (N_VOXELS, 1)))
    assert out.comments == cloud.comments and out.frame == cloud.frame


def _plain_means(cloud: PointCloudData) -> np.ndarray:
    means = cloud.points_mm.reshape(N_VOXELS, SIGMAS_MM.size, 3).mean(axis=1)
    return means[_grid_order(means)]


def _grid_order(points: np.ndarray) -> np.ndarray:
    cell = np.rint(points[:, :2] / VOXEL_MM).astype(np.int64)
    return np.lexsort((cell[:, 1], cell[:, 0]))


def test_voxel_exact_point_keeps_zero_sigma() -> None:
    points = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [30.0, 0.0, 0.0]])
    cloud = PointCloudData(points, uncertainty_mm=np.array([0.0, 0.1, 0.1]))
    out = voxel_downsample(cloud, 1.0)
    assert out.uncertainty_mm is not None
    order = np.argsort(out.points_mm[:, 0])
    np.testing.assert_allclose(out.uncertainty_mm[order], [0.0, 0.1])
    np.testing.assert_allclose(out.points_mm[order][0], [0.0, 0.0, 0.0], atol=1e-6)


def test_voxel_without_uncertainty_stays_without() -> None:
    cloud, _ = _grid_cloud(np.random.default_rng(4))
    bare = PointCloudData(cloud.points_mm, cloud.colors, cloud.normals)
    out = voxel_downsample(bare, VOXEL_MM)
    assert out.count == N_VOXELS and out.uncertainty_mm is None and out.colors is not None


def test_outlier_removal_keeps_sigma_and_colours_of_kept_points() -> None:
    rng = np.random.default_rng(5)
    points = rng.uniform(0, 50, size=(2000, 3)) * [1, 1, 0.01]
    points[:5] += [0, 0, 500]  # far outliers
    sigma = np.arange(points.shape[0], dtype=np.float64) * 1e-3  # identifies each point
    colors = (np.arange(points.shape[0])[:, None] % 256 * np.ones(3)).astype(np.uint8)
    cloud = PointCloudData(points, colors, None, (), None, sigma)
    kept, mask = remove_statistical_outliers(cloud, neighbors=20, std_ratio=2.0)
    assert not mask[:5].any() and mask.sum() == kept.count
    assert kept.uncertainty_mm is not None and kept.colors is not None
    np.testing.assert_array_equal(kept.uncertainty_mm, sigma[mask])
    np.testing.assert_array_equal(kept.colors, colors[mask])


def test_clean_cloud_carries_uncertainty() -> None:
    cloud, _ = _grid_cloud(np.random.default_rng(6))
    out, report = clean_cloud(cloud, voxel_mm=VOXEL_MM, std_ratio=3.0, neighbors=8)
    assert out.uncertainty_mm is not None and out.uncertainty_mm.shape == (out.count,)
    assert report.n_output == out.count
    assert np.all(out.uncertainty_mm <= SIGMAS_MM.max() + 1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_voxel_size_refused(bad: float) -> None:
    cloud, _ = _grid_cloud(np.random.default_rng(7))
    with pytest.raises(InputError, match="voxel_mm"):
        voxel_downsample(cloud, bad)
