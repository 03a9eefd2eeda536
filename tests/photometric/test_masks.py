"""Paint and specular masks, and the claim: masked pixels carry < 1 % height errors above 5 mm."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.photometric.depth import measure_height
from lightscan.photometric.masks import green_share, paint_mask, specular_mask
from lightscan.photometric.virtual import balance_virtual_rig, virtual_calibration, virtual_frame, virtual_slope_curve
from lightscan.sim.led_rig import LedRig
from lightscan.sim.led_scenes import led_scene

#: The brief's claim: a masked pixel's height error above this counts as a failure ...
MASK_ERROR_MM = 5.0
#: ... and fewer than this fraction of a mask's pixels may fail.
MASK_FAIL_FRACTION = 0.01
#: Width (px) of the calibration plates' renders.
CURVE_WIDTH_PX = 480


def test_specular_mask_grows_the_clipped_pixels() -> None:
    frame = np.full((20, 30, 3), 100, np.uint8)
    frame[10, 15, 1] = 255
    m = specular_mask(frame, 250, grow_px=2)
    assert m[10, 15] and m[12, 15] and m[10, 13]
    assert not m[10, 18] and not m[0, 0]
    assert specular_mask(frame, 250, grow_px=0).sum() == 1
    with pytest.raises(InputError, match="grow_px"):
        specular_mask(frame, 250, grow_px=-1)
    with pytest.raises(ShapeError):
        specular_mask(frame[..., 0], 250)


def test_green_share_paint_mask() -> None:
    frame = np.full((4, 4, 3), 50, np.uint8)
    frame[0, 0] = (50, 150, 50)
    share = green_share(frame)
    assert share[1, 1] == pytest.approx(0.5)
    m = paint_mask(frame, share[1, 1], 0.2)
    assert m[0, 0] and m.sum() == 1


@pytest.fixture(scope="module")
def svga_rig_and_calibration():
    """The published method's smallest resolution (800x600), where the claim is made."""
    rig, _ = balance_virtual_rig(LedRig.preset("800x600"), rng=0)
    return rig, virtual_calibration(rig, rng=2, curve=virtual_slope_curve(rig, rng=1, width_px=CURVE_WIDTH_PX))


def test_glare_pixels_carry_no_large_error(svga_rig_and_calibration) -> None:
    rig, cal = svga_rig_and_calibration
    scene = led_scene("wet", rig, rng=11)
    frame = virtual_frame(rig, scene, rng=11)
    res = measure_height(frame, cal)
    err = np.abs(res.height_mm - scene.height_mm)
    fail = float(np.mean(err[scene.specular_mask] > MASK_ERROR_MM))
    assert fail < MASK_FAIL_FRACTION, f"{100 * fail:.2f} % of the wet pixels err by more than 5 mm"
    # the clipped highlights are found (the dimmer wet spots off the mirror lines need no mask)
    clipped = frame.max(axis=2) >= cal.saturation_dn
    assert clipped.any() and res.specular[clipped].all()


def _paint_run(rig, cal, seed: int) -> tuple[float, float, float]:
    scene = led_scene("paint", rig, rng=seed)
    res = measure_height(virtual_frame(rig, scene, rng=seed), cal)
    err = np.abs(res.height_mm - scene.height_mm)
    truth = scene.paint_mask
    return (
        float(np.mean(err[truth] > MASK_ERROR_MM)),
        float(np.mean(res.paint[truth])),
        float(np.mean(res.paint[~truth])),
    )


def test_paint_is_found(svga_rig_and_calibration) -> None:
    rig, cal = svga_rig_and_calibration
    _, found, false_alarm = _paint_run(rig, cal, 11)
    assert found > 0.95
    assert false_alarm < 0.05


def test_paint_pixels_carry_no_large_error(svga_rig_and_calibration) -> None:
    rig, cal = svga_rig_and_calibration
    fail, _, _ = _paint_run(rig, cal, 11)
    assert fail < MASK_FAIL_FRACTION, f"{100 * fail:.2f} % of the paint pixels err by more than 5 mm"


@pytest.mark.parametrize(("name", "seed"), [("block", 12), ("gutter", 12)])
def test_no_false_paint_on_slopes(name, seed, svga_rig_and_calibration) -> None:
    """The sides of the block and the gutter are slopes, not paint (this road patch has texture seeds)."""
    rig, cal = svga_rig_and_calibration
    scene = led_scene(name, rig, rng=seed)
    res = measure_height(virtual_frame(rig, scene, rng=seed), cal)
    assert not res.paint.any(), f"{int(res.paint.sum())} px taken as paint"
