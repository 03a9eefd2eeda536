"""Point-cloud cleaning: voxel down-sampling keeps the surface and evens the density; outliers go, the surface stays."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.cloud.filters import clean_cloud, remove_statistical_outliers, voxel_downsample
from lightscan.cloud.io import PointCloudData

SEED = 31
#: Plane samples: 0.25 mm grid with 0.02 mm noise in z (a fused two-camera cloud is about this dense).
SPACING_MM = 0.25
NOISE_MM = 0.02


def _plane(n_side: int, rng: np.random.Generator, *, copies: int = 1) -> np.ndarray:
    g = np.arange(n_side) * SPACING_MM
    x, y = np.meshgrid(g, g)
    pts = np.stack([x.ravel(), y.ravel(), np.full(x.size, 500.0)], axis=1)
    pts = np.concatenate([pts] * copies)
    pts[:, 2] += rng.normal(0, NOISE_MM, len(pts))
    return pts


def test_voxel_downsample_evens_a_doubled_overlap() -> None:
    rng = np.random.default_rng(SEED)
    pts = _plane(80, rng, copies=2)  # two cameras saw the same patch: every spot twice
    colors = np.tile(np.array([[10, 200, 30]], np.uint8), (len(pts), 1))
    cloud = PointCloudData(pts, colors, comments=("units mm", "frame world"), frame="world")
    out = voxel_downsample(cloud, 2 * SPACING_MM)
    # one point per occupied 0.5 mm cube: the 20 x 20 mm patch has 40 x 40 of them
    assert 0.9 * 40 * 40 <= out.count <= 1.1 * 41 * 41
    # averaged points stay on the plane, closer than the noise (each is a mean of ~8 samples)
    assert np.abs(out.points_mm[:, 2] - 500.0).max() < 3 * NOISE_MM
    assert np.sqrt(np.mean((out.points_mm[:, 2] - 500.0) ** 2)) < NOISE_MM / 2
    assert (out.colors == [10, 200, 30]).all() and out.frame == "world" and out.comments == cloud.comments
    with pytest.raises(InputError, match="voxel_mm"):
        voxel_downsample(cloud, 0)


def test_statistical_outliers_are_removed_and_the_surface_kept() -> None:
    rng = np.random.default_rng(SEED + 1)
    surface = _plane(60, rng)
    strays = surface[rng.choice(len(surface), 40, replace=False)] + rng.uniform(2, 6, (40, 3)) * rng.choice(
        [-1, 1], (40, 3)
    )  # mixed-pixel style points 2-6 mm off the surface
    cloud = PointCloudData(np.concatenate([surface, strays]))
    kept, mask = remove_statistical_outliers(cloud, neighbors=20, std_ratio=2.0)
    assert mask[len(surface) :].sum() == 0  # every stray removed
    assert mask[: len(surface)].mean() > 0.99  # the surface kept
    assert kept.count == int(mask.sum())
    with pytest.raises(InputError, match="neighbors"):
        remove_statistical_outliers(cloud, neighbors=0)


def test_clean_cloud_order_and_report() -> None:
    rng = np.random.default_rng(SEED + 2)
    cloud = PointCloudData(np.concatenate([_plane(40, rng, copies=2), [[0.0, 0.0, 520.0]]]))
    out, rep = clean_cloud(cloud, voxel_mm=1.0, std_ratio=2.0)
    assert rep.n_input == cloud.count and rep.n_after_outliers == cloud.count - 1 and rep.n_output == out.count
    assert np.abs(out.points_mm[:, 2] - 500).max() < 0.1  # the stray point did not survive into a voxel mean
    with pytest.raises(InputError, match="neither"):
        clean_cloud(cloud)
