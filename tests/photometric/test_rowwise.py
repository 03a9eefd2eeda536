"""The published algorithm: each equation on hand-made data, then the whole chain on the virtual rig."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.photometric.rowwise import (
    ROWWISE_L,
    ROWWISE_TAU1,
    RowwiseParams,
    flat_level,
    integrate_row_from_start,
    normalization_from_frame,
    pixel_size_mm,
    rowwise_height,
)
from lightscan.photometric.virtual import virtual_frame
from lightscan.sim.led_scenes import BLOCK_HEIGHT_MM, led_scene

#: The published method's own block error (Table 5.3, 800x600): the faithful algorithm is expected
#: to land in that range on the virtual rig, not better by an order of magnitude.
PUBLISHED_800_ERROR_MM = 16.3


def test_rowwise_constants() -> None:
    assert ROWWISE_TAU1 == 0.1
    assert ROWWISE_L == 0.6


def test_pixel_size_follows_eq_3_7_3_8() -> None:
    # Table 3.1: f = 1.53 mm, sensor 22.0 mm, 1920 px; at 500 mm a pixel covers 500 * 22 / (1.53 * 1920) mm.
    assert pixel_size_mm(500.0, 1.53, 22.0, 1920) == pytest.approx(500.0 * 22.0 / (1.53 * 1920), rel=1e-12)
    with pytest.raises(InputError, match="focal_mm"):
        pixel_size_mm(500.0, 0.0, 22.0, 1920)


def test_flat_level_eq_3_3_to_3_6() -> None:
    # A steep object (ratio 2.0) outside the band l = 0.6 of the temporary mean: FinalMean is the flat level.
    steep = np.concatenate([np.full(90, 1.0), np.full(10, 2.0)])
    assert steep.mean() == pytest.approx(1.1)
    assert flat_level(steep) == pytest.approx(1.0)
    # A milder object (1.3) is inside l = 0.6 of the temporary mean: eq. 3.5 takes it back in,
    # so FinalMean is the plain mean of the row (the published bias towards the object).
    mild = np.concatenate([np.full(80, 1.0), np.full(20, 1.3)])
    assert flat_level(mild) == pytest.approx(mild.mean())
    # An outlier far outside both bands is excluded twice.
    row = np.concatenate([np.full(99, 1.0), [50.0]])
    assert flat_level(row) == pytest.approx(1.0)


def test_integration_starts_at_the_first_slope_eq_3_9() -> None:
    steps = np.array([0.0, 0.0, 1.0, 1.0, 0.0, -1.0, 0.0])
    z = integrate_row_from_start(steps)
    np.testing.assert_allclose(z, [0, 0, 0, 1, 2, 2, 1])


def _ramp_frame(h: int, w: int, slope_start: int, slope_end: int, ratio: float) -> np.ndarray:
    """Blue on the left: a slope rising to the right has blue/red = ratio over [start, end)."""
    frame = np.full((h, w, 3), 100, dtype=np.uint8)
    frame[:, slope_start:slope_end, 2] = np.uint8(round(100 * np.sqrt(ratio)))
    frame[:, slope_start:slope_end, 0] = np.uint8(round(100 / np.sqrt(ratio)))
    return frame


def test_both_directions_agree_on_a_clean_ramp() -> None:
    h, w = 20, 200
    empty = np.full((h, w, 3), 100, dtype=np.uint8)
    frame = _ramp_frame(h, w, 60, 100, 1.44)  # blue/red 1.44, red/blue 0.694
    params = RowwiseParams(pixel_mm=1.0, slope_gain=1.0, kernel_px=1)
    res = rowwise_height(frame, normalization_from_frame(empty), params)
    ratio = round(100 * 1.2) / round(100 / 1.2)
    # FinalMean of the row: the slope pixels lie within l = 0.6 of the flat level, so eq. 3.5
    # keeps them and the flat level is the row's mean; the blue pass climbs by
    # (ratio - FinalMean) per slope pixel and ignores the flat pixels (|1 - FinalMean| < tau1).
    final_mean = (160 * 1.0 + 40 * ratio) / 200
    assert flat_level(res.ratio_br[10]) == pytest.approx(final_mean, rel=1e-6)
    assert res.height_blue_mm[10, 150] == pytest.approx(40 * (ratio - final_mean), rel=1e-4)
    assert res.height_blue_mm[10, 10] == 0.0
    # the red pass from the right: red/blue - 1 < 0 going leftwards means climbing down the far side
    assert res.slope_mask[10, 80] and not res.slope_mask[10, 10]
    np.testing.assert_allclose(res.height_mm, 0.5 * (res.height_blue_mm + res.height_red_mm))


def test_shape_errors() -> None:
    empty = np.full((10, 20, 3), 100, dtype=np.uint8)
    norm = normalization_from_frame(empty)
    with pytest.raises(ShapeError, match="frame"):
        rowwise_height(np.zeros((10, 21, 3), np.uint8), norm, RowwiseParams(pixel_mm=1.0))
    with pytest.raises(ShapeError):
        normalization_from_frame(np.zeros((10, 20), np.uint8))
    with pytest.raises(InputError, match="kernel_px"):
        RowwiseParams(pixel_mm=1.0, kernel_px=4)


def test_params_round_trip() -> None:
    p = RowwiseParams(pixel_mm=0.26, blue_side="right", slope_gain=0.55)
    assert RowwiseParams.from_dict(p.to_dict()) == p


def test_faithful_block_overreads_steep_sides(small_led_rig, small_led_calibration) -> None:
    """The 5 cm block with 30 degree sides: the linear ratio -> slope model over-reads them.

    Blue/red grows much faster than linearly once a side nears the red array's grazing
    angle, so the published chain (gain fitted on gentle tilts) measures the block too high.
    """
    cal = small_led_calibration
    scene = led_scene("block", small_led_rig, rng=5)
    frame = virtual_frame(small_led_rig, scene, rng=5)
    params = RowwiseParams(pixel_mm=cal.pixel_mm, slope_gain=cal.rowwise_gain)
    res = rowwise_height(frame, cal.rowwise_normalization, params)
    top = scene.height_mm > BLOCK_HEIGHT_MM - 0.5
    measured = float(np.median(res.height_mm[top]))
    assert measured > BLOCK_HEIGHT_MM
    road = np.abs(scene.height_mm) < 0.5
    # away from the block's rows the road stays flat: rows without slopes integrate nothing
    rows_without = ~np.any(np.abs(scene.height_mm) > 0.5, axis=1)
    assert np.abs(res.height_mm[rows_without][:, :]).max() < 0.5 * BLOCK_HEIGHT_MM
    assert road.any()
