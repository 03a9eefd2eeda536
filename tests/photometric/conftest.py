"""Shared fixtures: a small balanced virtual LED rig and its calibration (built once per session)."""

from __future__ import annotations

import pytest

from lightscan._core.types import ImageSize
from lightscan.photometric.calibrate import LedCalibration
from lightscan.photometric.virtual import balance_virtual_rig, virtual_calibration, virtual_slope_curve
from lightscan.sim.led_rig import LedRig

#: A quarter-size rig with the default field (500 mm wide): 1.25 mm pixels.
SMALL_SIZE = ImageSize(400, 300)
#: The curve's plates are rendered at this width (the default plates and heights).
CURVE_WIDTH_PX = 480


@pytest.fixture(scope="session")
def small_led_rig() -> LedRig:
    rig, _ = balance_virtual_rig(LedRig.preset("800x600").with_size(SMALL_SIZE), rng=0)
    return rig


@pytest.fixture(scope="session")
def small_led_calibration(small_led_rig: LedRig) -> LedCalibration:
    curve = virtual_slope_curve(small_led_rig, rng=1, width_px=CURVE_WIDTH_PX)
    return virtual_calibration(small_led_rig, rng=2, curve=curve)
