"""The improved measurement: kernel vs NumPy reference, accuracy against Table 5.3."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.photometric.depth import measure_height, measure_height_numpy
from lightscan.photometric.evaluate import measured_object_height
from lightscan.photometric.rowwise import RowwiseParams, rowwise_height
from lightscan.photometric.virtual import virtual_calibration, virtual_frame
from lightscan.sim.led_scenes import BLOCK_HEIGHT_MM, GUTTER_DEPTH_MM, led_scene

#: Table 5.3's smallest mean error (1920x1200: 0.81 cm); the improved algorithm must be 4x better.
PUBLISHED_BEST_ERROR_MM = 8.1
TARGET_ERROR_MM = PUBLISHED_BEST_ERROR_MM / 4
#: Kernel and reference differ by float32 vs float64 rounding in q and the tables.
REFERENCE_MM = 0.05
#: Trials per object, as the published method's three measurements.
TRIALS = 3


def test_kernel_matches_the_numpy_reference(small_led_rig, small_led_calibration) -> None:
    scene = led_scene("block", small_led_rig, rng=21)
    frame = virtual_frame(small_led_rig, scene, rng=21)
    fast = measure_height(frame, small_led_calibration)
    ref = measure_height_numpy(frame, small_led_calibration)
    np.testing.assert_array_equal(fast.paint, ref.paint)
    np.testing.assert_array_equal(fast.specular, ref.specular)
    assert np.abs(fast.height_mm - ref.height_mm).max() < REFERENCE_MM


@pytest.mark.parametrize("name", ["block", "paint"])
def test_kernel_matches_the_reference_on_a_ragged_width(name, small_led_rig, small_led_calibration) -> None:
    """A width that is no multiple of the kernel's stretches and quarters (203 px) takes the tail paths."""
    rig = small_led_rig.with_size(ImageSize(203, 150))
    cal = virtual_calibration(rig, rng=2, curve=small_led_calibration.curve)
    scene = led_scene(name, rig, rng=21)
    frame = virtual_frame(rig, scene, rng=21)
    fast = measure_height(frame, cal)
    ref = measure_height_numpy(frame, cal)
    if name == "paint":
        assert fast.paint.any()  # the mark-growing path ran
    np.testing.assert_array_equal(fast.paint, ref.paint)
    assert np.abs(fast.height_mm - ref.height_mm).max() < REFERENCE_MM


@pytest.mark.parametrize(("name", "real_mm"), [("block", BLOCK_HEIGHT_MM), ("gutter", -GUTTER_DEPTH_MM)])
def test_mean_error_is_4x_below_the_published_figures(name, real_mm, small_led_rig, small_led_calibration) -> None:
    cal = small_led_calibration
    improved, faithful = [], []
    for trial in range(TRIALS):
        scene = led_scene(name, small_led_rig, rng=100 + trial)
        frame = virtual_frame(small_led_rig, scene, rng=100 + trial)
        improved.append(abs(measured_object_height(measure_height(frame, cal).height_mm, scene.height_mm) - real_mm))
        th = rowwise_height(
            frame, cal.rowwise_normalization, RowwiseParams(pixel_mm=cal.pixel_mm, slope_gain=cal.rowwise_gain)
        )
        faithful.append(abs(measured_object_height(th.height_mm, scene.height_mm) - real_mm))
    assert np.mean(improved) < TARGET_ERROR_MM
    assert np.mean(improved) < np.mean(faithful)


def test_flat_road_stays_flat(small_led_rig, small_led_calibration) -> None:
    scene = led_scene("flat", small_led_rig, rng=31)
    res = measure_height(virtual_frame(small_led_rig, scene, rng=31), small_led_calibration)
    assert np.percentile(np.abs(res.height_mm - scene.height_mm), 99) < TARGET_ERROR_MM


def test_input_errors(small_led_calibration) -> None:
    h, w = small_led_calibration.shape
    with pytest.raises(ShapeError, match="calibration's size"):
        measure_height(np.zeros((h, w + 1, 3), np.uint8), small_led_calibration)
    with pytest.raises(InputError, match="uint8"):
        measure_height(np.zeros((h, w, 3), np.float32), small_led_calibration)
    with pytest.raises(InputError, match="border_px"):
        measure_height(np.zeros((h, w, 3), np.uint8), small_led_calibration, border_px=0)


def test_object_height_definition() -> None:
    truth = np.zeros((40, 60))
    truth[15:25, 20:40] = 50.0
    measured = truth * 0.9 + 1.0
    assert measured_object_height(measured, truth) == pytest.approx(45.0)
    with pytest.raises(InputError, match="object"):
        measured_object_height(truth * 0, truth * 0)
