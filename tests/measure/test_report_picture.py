"""Rendered views of the measured points in measurement reports (self-contained PNG, region in orange)."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan._core.errors import InputError, ShapeError
from lightscan.cli.main import app
from lightscan.measure.report import MeasurementReport, cloud_view_png
from lightscan.scan.workflow import scan_virtual
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

#: Orange is shaded (0.18..1 of (240, 130, 30)): its red exceeds its green, and green its blue,
#: by over 0.18 * 100 levels; grey has equal channels (to rounding).
COLOUR_MARGIN = 15
GREY_SPREAD = 3
#: A point is drawn as a square of at most 9 px (the renderer's cap): the region's edge in the
#: picture is known to that.
POINT_SQUARE_PX = 9
#: The scale bar and its (anti-aliased, grey) label sit in the bottom rows of a 600 px picture.
SCALE_BAR_TOP_PX = 520


def _decode(png: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image[:, :, ::-1]  # RGB


def _orange_and_grey(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r, g, b = (image[..., k].astype(int) for k in range(3))
    orange = (r - g > COLOUR_MARGIN) & (g - b > COLOUR_MARGIN)
    white = (r > 250) & (g > 250) & (b > 250)
    grey = (np.abs(r - g) <= GREY_SPREAD) & (np.abs(g - b) <= GREY_SPREAD) & ~white & (r > 60)
    return orange, grey


def test_region_is_drawn_where_it_is() -> None:
    v, u = np.mgrid[0:120, 0:160].astype(np.float64)
    points = np.stack([u - 80, v - 60, 300 + 0.05 * u], axis=-1).reshape(-1, 3)
    normals = np.tile([0.0, 0.0, 1.0], (points.shape[0], 1))
    left = points[:, 0] < 0
    image = _decode(cloud_view_png(points, highlight=left, normals=normals))
    assert image.shape == (600, 800, 3)
    orange, grey = _orange_and_grey(image[:SCALE_BAR_TOP_PX])
    cols = np.nonzero(orange)[1]
    print(f"\norange {orange.mean():.3f}, grey {grey.mean():.3f} of the picture")
    assert orange.mean() > 0.2 and grey.mean() > 0.2
    # the region (x < 0) lies left of the middle of the picture
    assert np.all(cols < 400 + POINT_SQUARE_PX)
    assert np.all(np.nonzero(grey)[1] >= 400 - POINT_SQUARE_PX)
    report = MeasurementReport("view")
    report.figure(cloud_view_png(points, highlight=left, normals=normals), "view")
    assert report.html().count("data:image/png;base64,") == 1


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError, match="points_mm"):
        cloud_view_png(np.zeros((4, 2)))
    with pytest.raises(InputError, match="points_mm"):
        cloud_view_png(np.zeros((0, 3)))
    with pytest.raises(ShapeError, match="highlight"):
        cloud_view_png(np.zeros((4, 3)), highlight=np.ones(3, bool))


def test_measure_report_embeds_the_view_with_the_region(tmp_path: Path) -> None:
    rig = make_virtual_rig("plane", model=scaled_rig_model(0.25), rng=0)
    scan = scan_virtual(tmp_path / "scan", scene="plane", rig=rig)
    out = tmp_path / "report"
    roi = "box:-1000,-1000,0,0,1000,100000"  # the half of the plane at x < 0
    result = CliRunner().invoke(
        app, ["measure", "flatness", str(scan.folder), "--roi", roi, "--out", str(out), "--no-db"],
        catch_exceptions=False,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    page = (out / "report.html").read_text()
    found = re.search(
        r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)" alt="Rendered view of the scan, the measured points', page
    )
    assert found, "the report has no rendered view of the scan"
    image = _decode(base64.b64decode(found.group(1)))
    orange, grey = _orange_and_grey(image[:SCALE_BAR_TOP_PX])
    print(f"\nreport view: orange {orange.mean():.3f}, grey {grey.mean():.3f} of the picture")
    assert orange.mean() > 0.1 and grey.mean() > 0.1
    # x grows to the right in the view: the region's pixels lie left of the rest
    assert np.median(np.nonzero(orange)[1]) < np.median(np.nonzero(grey)[1])
