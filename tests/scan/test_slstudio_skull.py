"""Real captures: SLStudio's Gray-code skull scan against its published point cloud.

The reference ``pointCloud.mat`` was produced by SLStudio from the same frames and
``calibration.xml``. SLStudio resamples its decoded map onto the undistorted camera
grid, so reference pixel (r, c) is an *undistorted* pixel position; we compare in 3D
and map reference points back to raw pixels with the camera model for coverage.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import io as sio
from scipy.spatial import cKDTree

from lightscan._core.images import read_image_stack
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name, slstudio_gray_params

pytestmark = pytest.mark.realdata

#: The issue's requirements.
MIN_COVERAGE = 0.95
MAX_MEDIAN_DISTANCE_MM = 0.2


@pytest.fixture(scope="module")
def skull(slstudio_dir: Path):
    calib = load_rig_calibration(slstudio_dir / "calibration" / "calibration.xml")
    size = calib.model.projector.size
    codec = codec_from_name("gray", size, **dict(slstudio_gray_params(size)))
    stack, _ = read_image_stack(slstudio_dir / "skull_gray", expected_count=codec.n_frames)
    corr = codec.decode(stack)
    pmap = triangulate(corr, calib.model, 0)
    ref = sio.loadmat(str(slstudio_dir / "skull_gray" / "pointCloud.mat"))["xyz"].astype(np.float64)
    return calib, corr, pmap, ref


def test_skull_reference_is_what_the_readme_says(skull) -> None:
    _, _, _, ref = skull
    assert ref.shape == (1352, 1688, 3)
    assert int(np.isfinite(ref).all(axis=-1).sum()) == 93876


def test_skull_coverage_and_distance(skull) -> None:
    calib, _corr, pmap, ref = skull
    ref_valid = np.isfinite(ref).all(axis=-1)
    ref_pts = ref[ref_valid]

    # coverage: each reference point, projected into the (distorted) camera image,
    # lands on a pixel that we reconstructed
    cam = calib.model.cameras[0]
    uv = np.rint(cam.project(ref_pts)).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.size.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.size.height)
    covered = np.zeros(len(ref_pts), dtype=bool)
    covered[inside] = pmap.valid[uv[inside, 1], uv[inside, 0]]
    coverage = float(covered.mean())

    # distance: from each reference point to the nearest point we reconstructed
    ours = pmap.points()
    dist, _ = cKDTree(ours).query(ref_pts, k=1)
    median = float(np.median(dist))
    print(
        f"skull: {pmap.count} points reconstructed, reference {len(ref_pts)}; coverage {100 * coverage:.2f} %, "
        f"median distance {median:.4f} mm, p90 {np.percentile(dist, 90):.4f} mm"
    )
    assert coverage >= MIN_COVERAGE
    assert median <= MAX_MEDIAN_DISTANCE_MM
