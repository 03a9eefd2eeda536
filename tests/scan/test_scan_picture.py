"""``view.png`` in scan folders: a shaded picture of the cloud from the point maps' own normals."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from lightscan.geometry.pointmap import PointMap
from lightscan.scan.folder import ScanFolder
from lightscan.scan.picture import VIEW_HEIGHT_PX, VIEW_NAME, VIEW_WIDTH_PX, pointmap_normals, scan_view
from lightscan.scan.workflow import scan_virtual
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

#: The sphere scene fills most of the picture (the renderer leaves a 6 % margin each side),
#: so well over a quarter of its pixels are drawn.
MIN_DRAWN_FRACTION = 0.25
#: A shaded sphere spans many grey levels (Lambert term from about 0.2 to 1).
MIN_GREY_SPREAD = 40
#: Finite differences of an exact plane give its normal to rounding.
PLANE_NORMAL_TOL = 1e-9


def _check_picture(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, f"{path} is not a readable PNG"
    assert image.shape == (VIEW_HEIGHT_PX, VIEW_WIDTH_PX, 3) and image.dtype == np.uint8
    grey = image.mean(axis=2)
    drawn = grey < 250  # the background is white
    print(f"{path.name}: {drawn.mean():.3f} of the pixels drawn, grey p5..p95 "
          f"{np.percentile(grey[drawn], 5):.0f}..{np.percentile(grey[drawn], 95):.0f}")  # fmt: skip
    assert drawn.mean() > MIN_DRAWN_FRACTION
    assert np.percentile(grey[drawn], 95) - np.percentile(grey[drawn], 5) > MIN_GREY_SPREAD
    return image


def test_one_camera_scan_folder_has_a_view(tmp_path: Path) -> None:
    rig = make_virtual_rig("sphere", model=scaled_rig_model(0.25), rng=0)
    summary = scan_virtual(tmp_path / "scan", scene="sphere", rig=rig)
    assert summary.outputs["view"] == VIEW_NAME
    assert ScanFolder.open(summary.folder).read_manifest().outputs["view"] == VIEW_NAME
    _check_picture(summary.folder / VIEW_NAME)


def test_multi_camera_scan_folder_views_the_fused_cloud(tmp_path: Path) -> None:
    rig = make_virtual_rig("sphere", model=scaled_rig_model(0.125, n_cameras=2), rng=0)
    summary = scan_virtual(tmp_path / "scan", scene="sphere", rig=rig)
    assert summary.outputs["view"] == VIEW_NAME
    _check_picture(summary.folder / VIEW_NAME)


def test_plane_normals_by_finite_differences() -> None:
    h, w = 40, 50
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    normal = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    x, y = u * 0.5, v * 0.5
    z = 400.0 - (normal[0] * x + normal[1] * y) / normal[2]
    valid = np.ones((h, w), bool)
    valid[10:15, 20:30] = False  # a hole: its rim falls back to one-sided differences
    valid[0, 0] = False
    pts = np.stack([x, y, z], axis=-1)
    pts[~valid] = np.nan
    got = pointmap_normals(PointMap(pts, valid, "cam0"))
    assert got.shape == (int(valid.sum()), 3)
    np.testing.assert_allclose(np.abs(got @ normal), 1.0, atol=PLANE_NORMAL_TOL)
    some = np.array([0, 7, 100])
    np.testing.assert_allclose(pointmap_normals(PointMap(pts, valid, "cam0"), some), got[some])


def test_full_resolution_view_time(capsys) -> None:
    """The picture of a full-resolution map (timed, printed; no timing assertion)."""
    size = scaled_rig_model(1.0).cameras[0].size
    h, w = size.height, size.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = (u - w / 2) * 0.1, (v - h / 2) * 0.1
    bump = np.sqrt(np.maximum(50.0**2 - x**2 - y**2, 0.0))
    pts = np.stack([x, y, 520.0 - bump], axis=-1)
    pmap = PointMap(pts, np.ones((h, w), bool), "cam0")
    start = time.perf_counter()
    image = scan_view([pmap])
    took = time.perf_counter() - start
    with capsys.disabled():
        print(f"\nview of a {w}x{h} point map ({pmap.count:,} points): {took:.2f} s")
    assert image is not None and image.shape == (VIEW_HEIGHT_PX, VIEW_WIDTH_PX, 3)
    assert (image.mean(axis=2) < 250).mean() > MIN_DRAWN_FRACTION
