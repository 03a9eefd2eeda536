"""OpenCV structured_light's Gray-code layout against the patterns OpenCV itself generates."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.opencv_layout import (
    opencv_frame_order,
    opencv_gray_frame_count,
    opencv_gray_labels,
    reorder_opencv_stack,
)
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams
from lightscan.scan.stereo import opencv_gray_codec


def _opencv_capture(size: ImageSize) -> np.ndarray:
    """OpenCV's pattern images, then white and black (its capture sample's order)."""
    pattern = cv2.structured_light.GrayCodePattern.create(size.width, size.height)
    ok, images = pattern.generate()
    assert ok
    black, white = pattern.getImagesForShadowMasks(np.zeros(size.shape, np.uint8), np.zeros(size.shape, np.uint8))
    return np.stack([*images, white, black])


@pytest.mark.parametrize("size", [ImageSize(80, 50), ImageSize(64, 32), ImageSize(100, 3)])
def test_opencv_frames_reordered_equal_the_codec_frames(size: ImageSize) -> None:
    capture = _opencv_capture(size)
    assert capture.shape[0] == opencv_gray_frame_count(size)
    codec = opencv_gray_codec(size)
    ordered = reorder_opencv_stack(capture, size, codec.frame_labels())
    np.testing.assert_array_equal(ordered, codec.generate())


def test_opencv_capture_decodes_to_every_projector_pixel() -> None:
    size = ImageSize(80, 50)
    codec = opencv_gray_codec(size)
    corr = codec.decode(reorder_opencv_stack(_opencv_capture(size), size, codec.frame_labels()))
    v, u = np.mgrid[0 : size.height, 0 : size.width]
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u_proj, u)
    np.testing.assert_array_equal(corr.v_proj, v)


def test_labels_small_example() -> None:
    assert opencv_gray_labels(ImageSize(4, 2)) == (
        "u bit 1",
        "u bit 1 inverse",
        "u bit 0",
        "u bit 0 inverse",
        "v bit 0",
        "v bit 0 inverse",
        "white",
        "black",
    )


def test_wrong_frame_count_is_explained() -> None:
    size = ImageSize(80, 50)
    codec = opencv_gray_codec(size)
    capture = _opencv_capture(size)
    with pytest.raises(
        ShapeError, match=r"has 28 frames \(2 x 7 column bits \+ 2 x 6 row bits \+ white \+ black\), got 27"
    ):
        reorder_opencv_stack(capture[:-1], size, codec.frame_labels())


def test_a_codec_outside_the_layout_is_refused() -> None:
    size = ImageSize(80, 50)
    u_only = GrayCodeCodec(GrayCodeParams(size, axes="u"))
    with pytest.raises(InputError, match="OpenCV's Gray-code layout"):
        opencv_frame_order(size, u_only.frame_labels())
    with pytest.raises(InputError, match="at least 2x2"):
        opencv_gray_labels(ImageSize(1, 8))


def test_decode_command_with_layout_opencv(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``lightscan decode --layout opencv`` on OpenCV's own frames (the projector looking at itself)."""
    from typer.testing import CliRunner

    from lightscan._core.images import write_image_stack
    from lightscan.cli.main import app

    size = ImageSize(80, 50)
    write_image_stack(tmp_path / "frames", _opencv_capture(size), prefix="img_")
    out = tmp_path / "decoded"
    args = ["decode", str(tmp_path / "frames"), "--projector-size", "80x50", "--layout", "opencv", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    with np.load(out / "cam0" / "decoded.npz") as maps:
        v, u = np.mgrid[0 : size.height, 0 : size.width]
        assert maps["valid"].all()
        np.testing.assert_array_equal(maps["u_proj"], u)
        np.testing.assert_array_equal(maps["v_proj"], v)
    bad = CliRunner().invoke(app, [*args[:-1], str(tmp_path / "d2"), "--codec", "phase"])
    assert bad.exit_code == 1 and "--layout opencv: expected --codec gray" in bad.output
