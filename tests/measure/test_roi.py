"""Regions of interest and scan points: selection, combination, dict and string forms, files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan.measure import (
    AndROI,
    BoxROI,
    DistanceROI,
    MaskROI,
    PixelROI,
    PlaneFit,
    PolygonROI,
    ScanPoints,
    SphereFit,
    fit_plane,
    fit_sphere,
    load_scan_points,
    roi_from_dict,
    roi_from_string,
)
from lightscan.measure.roi import combine
from lightscan.scan.workflow import scan_virtual

H, W = 12, 16


@pytest.fixture
def scan() -> ScanPoints:
    """Points of the plane z = 500 + 0.5 u (mm), x = u, y = v; pixel (0, 0) invalid."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    pts = np.dstack([u, v, 500.0 + 0.5 * u])
    valid = np.ones((H, W), bool)
    valid[0, 0] = False
    pts[0, 0] = np.nan
    sigma = np.full((H, W), 0.01, np.float32)
    sigma[1, 1] = np.nan
    return ScanPoints(pts, valid, sigma, "world", "test")


def test_scan_points_accessors(scan):
    assert scan.shape == (H, W)
    assert scan.points().shape == (H * W - 1, 3)
    assert scan.points(require_sigma=True).shape == (H * W - 2, 3)
    sigma = scan.sigma()
    assert sigma is not None and sigma.shape == (H * W - 2,) and np.isfinite(sigma).all()
    uv = scan.pixels(PixelROI(2, 3, 4, 3))
    assert uv.tolist() == [[2.0, 3.0], [3.0, 3.0], [4.0, 3.0]]
    assert np.array_equal(scan.points(PixelROI(2, 3, 4, 3))[:, :2], uv)
    no_sigma = ScanPoints(scan.points_mm, scan.valid)
    assert no_sigma.sigma() is None
    with pytest.raises(InputError, match="no sigma_mm"):
        no_sigma.points(require_sigma=True)
    with pytest.raises(ShapeError, match="points_mm"):
        ScanPoints(np.zeros((H, W, 2)), scan.valid)


def test_box_pixel_polygon_mask_select(scan):
    box = BoxROI(np.array([2.0, 0.0, 0.0]), np.array([5.0, 100.0, 1000.0]))
    m = box.select(scan)
    assert m.sum() == 4 * H and m[:, 2:6].all()
    pix = PixelROI(0, 0, 3, 1)
    assert pix.select(scan).sum() == 4 * 2 - 1  # (0, 0) is invalid
    tri = PolygonROI(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]))
    t = tri.select(scan)
    assert t[2, 2] and not t[9, 9] and not t[0, 0]
    mask = np.zeros((H, W), bool)
    mask[5:7, 5:9] = True
    assert MaskROI(mask).select(scan).sum() == 8
    with pytest.raises(ShapeError, match="image shape"):
        MaskROI(np.ones((3, 3), bool)).select(scan)


def test_distance_roi_takes_a_band_of_a_fit(scan):
    plane = fit_plane(scan.points())
    near = DistanceROI(plane, 1e-6)
    assert near.select(scan).sum() == scan.valid.sum()
    # a nominal plane z = 500 + 0.5 u shifted by 0.2 mm along its normal: all points 0.2 mm away
    n = np.array([0.5, 0.0, -1.0]) / np.sqrt(1.25)
    shifted = PlaneFit.nominal(np.array([0.0, 0.0, 500.0]) + 0.2 * n, n)
    assert DistanceROI(shifted, 0.3, 0.1).select(scan).sum() == scan.valid.sum()
    assert DistanceROI(shifted, 0.1).select(scan).sum() == 0
    sphere = SphereFit.nominal([0.0, 0.0, 500.0], 5.0)
    d = np.abs(np.linalg.norm(scan.points_mm - [0.0, 0.0, 500.0], axis=-1) - 5.0)
    assert np.array_equal(DistanceROI(sphere, 1.0).select(scan), scan.valid & (d <= 1.0))
    with pytest.raises(InputError, match="max_distance_mm"):
        DistanceROI(plane, 0.1, 0.2)


def test_and_combines(scan):
    a = PixelROI(0, 0, 7, H - 1)
    b = BoxROI(np.array([4.0, -1.0, 0.0]), np.array([100.0, 100.0, 1000.0]))
    both = a & b
    assert isinstance(both, AndROI) and len(both.parts) == 2
    assert np.array_equal(both.select(scan), a.select(scan) & b.select(scan))
    three = both & PixelROI(0, 0, W, 2)
    assert len(three.parts) == 3
    assert np.array_equal(combine([a, b]).select(scan), both.select(scan))


def test_dict_round_trips(scan, tmp_path):
    mask = np.zeros((H, W), bool)
    mask[2:9, 3:5] = True
    sphere = fit_sphere(np.random.default_rng(0).normal(size=(50, 3)) * [1, 1, 0.1] + [0, 0, 500])
    rois = [
        BoxROI(np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 600.0])),
        PixelROI(1, 2, 8, 9),
        PolygonROI(np.array([[0.0, 0.0], [9.0, 1.0], [3.0, 8.0]])),
        MaskROI(mask),
        DistanceROI(sphere, 2.0, 0.5),
        PixelROI(0, 0, 5, 5) & BoxROI(np.zeros(3), np.full(3, 1000.0)),
    ]
    for roi in rois:
        back = roi_from_dict(json.loads(json.dumps(roi.to_dict())))
        assert type(back) is type(roi)
        assert np.array_equal(back.select(scan), roi.select(scan))
    with pytest.raises(FileFormatError, match="kind"):
        roi_from_dict({"kind": "circle", "version": 1})
    with pytest.raises(FileFormatError, match="version"):
        roi_from_dict({**rois[0].to_dict(), "version": 7})
    with pytest.raises(FileFormatError, match="max_mm"):
        roi_from_dict({"kind": "box", "version": 1, "min_mm": [0, 0, 0]})


def test_string_forms(scan, tmp_path):
    mask = np.zeros((H, W), np.uint8)
    mask[4:6, 4:8] = 255
    png = tmp_path / "mask.png"
    cv2.imwrite(str(png), mask)
    fit = fit_plane(scan.points())
    ref = tmp_path / "plane.json"
    ref.write_text(json.dumps(fit.to_dict()))
    assert roi_from_string(f"mask:{png}").select(scan).sum() == 8
    assert roi_from_string("pixels:0,0,3,1").select(scan).sum() == 7
    assert roi_from_string("box:2,0,0,5,100,1000").select(scan).sum() == 4 * H
    assert roi_from_string("polygon:0,0,10,0,0,10").select(scan)[2, 2]
    assert roi_from_string(f"distance:{ref}:0.001").select(scan).sum() == scan.valid.sum()
    assert roi_from_string(f"distance:{ref}:0.5:1").select(scan).sum() == 0
    combined = roi_from_string(f"pixels:0,0,7,11 & mask:{png}")
    assert isinstance(combined, AndROI) and combined.select(scan).sum() == 8
    mask_roi = roi_from_string(f"mask:{png}")
    assert isinstance(mask_roi, MaskROI) and mask_roi.to_dict()["path"] == str(png)
    assert np.array_equal(MaskROI(png).mask, mask > 0)  # a path given as the mask is read
    for bad, match in [
        ("", "expected a string"),
        ("circle:1,2,3", "expected one of box"),
        ("box:1,2,3", "6 numbers"),
        ("pixels:a,b,c,d", "comma-separated numbers"),
        ("polygon:0,0,1,1", "at least 3 vertices"),
        ("pixels:5,0,1,1", "u_min <= u_max"),
        ("distance:x.json", "PATH:MAX"),
    ]:
        with pytest.raises(InputError, match=match):
            roi_from_string(bad)
    with pytest.raises(MissingFileError, match="does not exist"):
        roi_from_string(f"distance:{tmp_path / 'none.json'}:1")
    with pytest.raises(MissingFileError):
        roi_from_string(f"mask:{tmp_path / 'none.png'}")


def test_load_scan_points(tmp_path):
    summary = scan_virtual(tmp_path / "s", scene="sphere", codec="phase", rig_scale=0.125, rng=0)
    pts = load_scan_points(summary.folder)
    assert pts.frame == "world" and pts.source.endswith("cam0/pointmap.npz")
    assert pts.sigma_mm is not None and pts.sigma_mm.shape == pts.shape
    assert pts.valid.sum() > 100
    assert pts.viewpoint_mm is not None and np.array_equal(pts.viewpoint_mm, np.zeros(3))  # camera 0: the origin
    # a camera the scan does not have, a folder that is not there, a folder without a manifest
    with pytest.raises(MissingFileError, match=r"camera 3 .*cameras with point maps: \[0\]"):
        load_scan_points(summary.folder, camera_index=3)
    with pytest.raises(MissingFileError, match="does not exist"):
        load_scan_points(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileFormatError, match="manifest"):
        load_scan_points(tmp_path / "empty")
    with pytest.raises(InputError, match="camera_index"):
        load_scan_points(summary.folder, camera_index=-1)


def test_load_scan_points_of_a_second_camera(tmp_path):
    summary = scan_virtual(tmp_path / "s2", scene="plane", codec="phase", rig_scale=0.125, rng=0, n_cameras=2)
    cam1 = load_scan_points(summary.folder, camera_index=1)
    # the default rig's second camera sits at x = 2 x baseline = 300 mm (world = camera 0's frame)
    assert cam1.viewpoint_mm is not None and np.allclose(cam1.viewpoint_mm, [300.0, 0.0, 0.0], atol=1e-9)
    assert cam1.sigma_mm is not None and np.isfinite(cam1.sigma_mm[cam1.valid]).all()
    # its points are in the world frame: a plane fit with the right viewpoint finds the plane z = 500
    fit = fit_plane(cam1.points(require_sigma=True), sigma_mm=cam1.sigma(), viewpoint_mm=cam1.viewpoint_mm)
    assert abs(fit.offset_mm - 500.0) < 0.05 and abs(fit.normal[2] + 1) < 1e-3
