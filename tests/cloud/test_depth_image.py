"""Depth pictures: colour mapping, percentile scaling, invalid pixels, PNG outputs."""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib
import numpy as np
import pytest

from lightscan._core.errors import InputError, OutputExistsError, ShapeError
from lightscan.cloud.depth_image import depth_range, depth_to_rgb, save_depth_figure, save_depth_png

H, W = 240, 320


def _lut(name: str = "turbo") -> np.ndarray:
    return np.rint(matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)


@pytest.fixture
def ramp() -> tuple[np.ndarray, np.ndarray]:
    """Depth rising 500 → 700 mm left to right; a disc of invalid pixels with NaN depth."""
    depth = np.tile(np.linspace(500.0, 700.0, W), (H, 1))
    rr, cc = np.mgrid[:H, :W]
    valid = (rr - 120) ** 2 + (cc - 160) ** 2 > 40**2
    depth[~valid] = np.nan
    return depth, valid


def test_shape_dtype_and_invalid_black(ramp) -> None:
    depth, valid = ramp
    rgb = depth_to_rgb(depth, valid)
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    assert np.all(rgb[~valid] == 0)
    assert np.all(rgb[valid].max(axis=1) > 0)  # turbo has no black


def test_non_finite_depth_in_a_valid_pixel_is_drawn_black(ramp) -> None:
    depth, valid = ramp
    depth = depth.copy()
    depth[0, 0] = np.inf
    assert valid[0, 0]
    assert np.all(depth_to_rgb(depth, valid)[0, 0] == 0)


def test_default_range_is_1st_to_99th_percentile(ramp) -> None:
    depth, valid = ramp
    lo, hi = depth_range(depth, valid)
    assert lo == pytest.approx(np.percentile(depth[valid], 1))
    assert hi == pytest.approx(np.percentile(depth[valid], 99))
    rgb = depth_to_rgb(depth, valid)
    lut = _lut()
    below, above = valid & (depth <= lo), valid & (depth >= hi)
    assert below.any() and above.any()
    assert np.all(rgb[below] == lut[0]) and np.all(rgb[above] == lut[255])
    t = (depth[valid] - lo) / (hi - lo)
    expected = lut[np.rint(np.clip(t, 0, 1) * 255).astype(int)]
    np.testing.assert_array_equal(rgb[valid], expected)


def test_outliers_do_not_stretch_the_default_range(ramp) -> None:
    depth, valid = ramp
    spiky = depth.copy()
    spiky[valid & (np.arange(W) % 97 == 0)[None, :] & (np.arange(H) % 50 == 0)[:, None]] = 1e6
    assert (spiky == 1e6).sum() < 0.01 * valid.sum()
    _, hi = depth_range(spiky, valid)
    assert hi < 700.0 + 1e-9


def test_explicit_limits_and_other_colour_map(ramp) -> None:
    depth, valid = ramp
    rgb = depth_to_rgb(depth, valid, vmin_mm=550.0, vmax_mm=650.0, cmap="viridis")
    lut = _lut("viridis")
    t = np.clip((depth[valid] - 550.0) / 100.0, 0, 1)
    np.testing.assert_array_equal(rgb[valid], lut[np.rint(t * 255).astype(int)])


def test_all_invalid_and_constant_depth() -> None:
    depth = np.full((H, W), 600.0)
    none_valid = np.zeros((H, W), bool)
    assert np.all(depth_to_rgb(depth, none_valid) == 0)
    assert depth_range(depth, none_valid) == (0.0, 1.0)
    rgb = depth_to_rgb(depth, ~none_valid)
    assert np.all(rgb == _lut()[128])  # a constant depth sits mid-scale
    assert depth_range(depth, ~none_valid) == (599.5, 600.5)


def test_bad_inputs(ramp) -> None:
    depth, valid = ramp
    with pytest.raises(ShapeError, match="depth_mm"):
        depth_to_rgb(depth[None], valid)
    with pytest.raises(ShapeError, match="valid"):
        depth_to_rgb(depth, valid[:, :-1])
    with pytest.raises(InputError, match="bool"):
        depth_to_rgb(depth, valid.astype(np.uint8))
    with pytest.raises(InputError, match="vmin_mm < vmax_mm"):
        depth_to_rgb(depth, valid, vmin_mm=600.0, vmax_mm=600.0)
    with pytest.raises(InputError, match="vmax_mm"):
        depth_to_rgb(depth, valid, vmax_mm=np.nan)
    with pytest.raises(InputError, match=r"cmap.*'no-such-map'"):
        depth_to_rgb(depth, valid, cmap="no-such-map")


def test_save_depth_png_is_lossless(tmp_path: Path, ramp) -> None:
    depth, valid = ramp
    rgb = depth_to_rgb(depth, valid)
    path = save_depth_png(tmp_path / "depth.png", rgb)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back[..., ::-1], rgb)  # OpenCV reads BGR
    with pytest.raises(OutputExistsError):
        save_depth_png(path, rgb)
    with pytest.raises(InputError, match="uint8"):
        save_depth_png(tmp_path / "f.png", rgb.astype(np.float32))
    with pytest.raises(ShapeError):
        save_depth_png(tmp_path / "g.png", rgb[..., 0])


def test_save_depth_figure_png_size_and_content(tmp_path: Path, ramp) -> None:
    depth, valid = ramp
    path = save_depth_figure(tmp_path / "fig.png", depth, valid, title="ramp")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None
    assert image.shape == (600, 800, 3)  # default 8 x 6 in at 100 dpi
    # The colour map is drawn: many distinct colours, not a blank canvas.
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 100
    small = save_depth_figure(tmp_path / "small.png", depth, valid, figsize_in=(4, 3), dpi=50)
    assert cv2.imread(str(small)).shape == (150, 200, 3)
    with pytest.raises(OutputExistsError):
        save_depth_figure(path, depth, valid)
    save_depth_figure(path, depth, valid, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "small.png"]


def test_save_depth_figure_with_no_valid_pixel(tmp_path: Path) -> None:
    depth = np.full((H, W), np.nan)
    path = save_depth_figure(tmp_path / "empty.png", depth, np.zeros((H, W), bool))
    assert cv2.imread(str(path)).shape == (600, 800, 3)


def test_save_depth_figure_rejects_bad_size(tmp_path: Path, ramp) -> None:
    depth, valid = ramp
    with pytest.raises(InputError, match="dpi"):
        save_depth_figure(tmp_path / "x.png", depth, valid, dpi=0)
    with pytest.raises(InputError, match="figsize_in"):
        save_depth_figure(tmp_path / "x.png", depth, valid, figsize_in=(4, -1))
    assert not (tmp_path / "x.png").exists()
