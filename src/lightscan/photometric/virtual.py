"""The virtual LED rig as the default device: calibration frames and measurement frames.

==============================  =============================================================
function                        what it does
==============================  =============================================================
:func:`balance_virtual_rig`     the LED balance on a white plate, closed over the rig's blue
                                power (the automated dimmer)
:func:`plate_scene`             a plate tilted by a known slope about the v axis, folded into
                                a fine sawtooth so that its height stays within a few mm
:func:`virtual_calibration`     normalization frame, tilted plates -> :class:`LedCalibration`
:func:`virtual_frame`           a measurement frame of one of the rig's scenes
==============================  =============================================================

The tilted plates are rendered without cast shadows: a real tilted plate does not shadow
itself, and the sawtooth's folds are only a way of keeping it near the reference plane.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_positive
from lightscan.photometric.calibrate import (
    NORMALIZATION_SMOOTH_MM,
    LedBalance,
    LedCalibration,
    SlopeCurve,
    auto_balance,
    band_contrasts,
    fit_slope_curve,
)
from lightscan.photometric.rowwise import normalization_from_frame
from lightscan.sim.led_rig import LedRig, render_led_frame
from lightscan.sim.led_scenes import LedScene, led_scene

__all__ = [
    "CALIBRATION_SLOPES",
    "balance_virtual_rig",
    "plate_scene",
    "virtual_calibration",
    "virtual_frame",
    "virtual_slope_curve",
]

#: Tilts of the calibration plates (dz/du): tan of -65 ... 65 degrees.
CALIBRATION_SLOPES: tuple[float, ...] = tuple(float(np.tan(np.radians(a))) for a in range(-65, 66, 5))
#: Heights of the calibration plates (mm): the range of the scenes and a margin.
CALIBRATION_HEIGHTS_MM: tuple[float, ...] = (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
#: Plates at full resolution for the published algorithm's linear factor (dz/du, within its
#: linear range) and the paint test's tolerance.
GAIN_SLOPES: tuple[float, ...] = (-0.8, -0.4, -0.2, -0.1, 0.1, 0.2, 0.4, 0.8)
#: Width (px) at which the curve's plates are rendered, and its bands of columns.
CURVE_WIDTH_PX = 480
CURVE_BANDS = 24
#: Period of the sawtooth that folds a tilted plate (mm).
PLATE_PERIOD_MM = 8.0
#: Albedo of the white reference plate.
WHITE_ALBEDO = 0.5
#: Seed offset of the calibration's road patch (another patch than the measurements').
CALIBRATION_PATCH = 7_919


def plate_scene(
    rig: LedRig, slope: float, *, albedo: np.ndarray | None = None, height_mm: float = 0.0
) -> tuple[LedScene, np.ndarray]:
    """A plate of slope ``dz/du = slope`` folded into a sawtooth, and its usable pixels.

    Returns
    -------
    (LedScene, ndarray of bool (H, W))
        The scene and the pixels whose normal is the plate's (away from the folds).
    """
    h, w = rig.image_size.shape
    x, _ = rig.ground_xy_mm()
    period = max(PLATE_PERIOD_MM, 12 * rig.pixel_mm)
    phase = np.mod(x, period)
    row = height_mm + slope * (phase - period / 2)
    height = np.broadcast_to(row, (h, w)).copy()
    fold = np.abs(np.diff(phase, prepend=phase[0] - rig.pixel_mm)) > 2 * rig.pixel_mm
    bad = fold | np.roll(fold, -1) | np.roll(fold, 1) | np.roll(fold, 2) | np.roll(fold, -2)
    bad[:2] = True
    bad[-2:] = True
    valid = np.broadcast_to(~bad, (h, w)).copy()
    alb = np.full((h, w, 3), 0.30) if albedo is None else albedo
    scene = LedScene(
        height_mm=height,
        albedo_rgb=alb,
        gloss=np.zeros((h, w)),
        paint_mask=np.zeros((h, w), bool),
        specular_mask=np.zeros((h, w), bool),
        pixel_mm=rig.pixel_mm,
        name=f"plate {slope:+.3f}",
    )
    return scene, valid


def _white_scene(rig: LedRig) -> LedScene:
    h, w = rig.image_size.shape
    return LedScene(
        height_mm=np.zeros((h, w)),
        albedo_rgb=np.full((h, w, 3), WHITE_ALBEDO),
        gloss=np.zeros((h, w)),
        paint_mask=np.zeros((h, w), bool),
        specular_mask=np.zeros((h, w), bool),
        pixel_mm=rig.pixel_mm,
        name="white reference",
    )


def balance_virtual_rig(rig: LedRig, *, rng: np.random.Generator | int | None = 0) -> tuple[LedRig, LedBalance]:
    """Turn the blue array's power until a white plate's red and blue peaks agree.

    Returns
    -------
    (LedRig, LedBalance)
        The balanced rig and its balance.

    Raises
    ------
    CalibrationError
        If the peaks cannot be matched (see :func:`auto_balance`).
    """
    gen = as_rng(rng)
    white = _white_scene(rig)
    red_power = rig.red.power

    def capture(blue_power: float) -> np.ndarray:
        return render_led_frame(rig.with_power(blue=blue_power * red_power), white, rng=gen)

    factor, balance = auto_balance(capture, start_blue_power=rig.blue.power / max(red_power, 1e-12))
    return rig.with_power(blue=factor * red_power), balance


def virtual_slope_curve(
    rig: LedRig,
    *,
    rng: np.random.Generator | int | None = 0,
    slopes: tuple[float, ...] = CALIBRATION_SLOPES,
    heights_mm: tuple[float, ...] = CALIBRATION_HEIGHTS_MM,
    width_px: int = CURVE_WIDTH_PX,
    on_progress: Callable[[int, int], None] | None = None,
) -> SlopeCurve:
    """The ratio -> slope curve of a rig from tilted plates at several heights.

    The plates are rendered at ``width_px`` columns (same field of view): the curve is
    a function of the position in the field, so it serves every resolution.

    on_progress : callable, optional
        ``on_progress(done, total)`` after each plate.

    Returns
    -------
    SlopeCurve

    Raises
    ------
    CalibrationError
        If the plates do not give a usable curve.
    """
    gen = as_rng(rng)
    h = max(2, round(width_px * rig.image_size.height / rig.image_size.width))
    small = rig.with_size(ImageSize(width_px, h))
    patch = int(gen.integers(0, 2**31 - 1)) + CALIBRATION_PATCH
    flat = led_scene("flat", small, rng=patch)
    empty = render_led_frame(small, flat, rng=gen)
    norm = normalization_from_frame(empty, smooth_px=NORMALIZATION_SMOOTH_MM / small.pixel_mm)
    contrasts = np.empty((len(heights_mm), len(slopes), CURVE_BANDS))
    brightness = np.empty_like(contrasts)
    for j, z in enumerate(heights_mm):
        for i, s in enumerate(slopes):
            scene, valid = plate_scene(small, s, albedo=flat.albedo_rgb, height_mm=z)
            frame = render_led_frame(small, scene, shadows=False, rng=gen)
            contrasts[j, i], brightness[j, i] = band_contrasts(frame, norm, CURVE_BANDS, valid)
            if on_progress is not None:
                on_progress(j * len(slopes) + i + 1, len(slopes) * len(heights_mm))
    return fit_slope_curve(contrasts, brightness, slopes, heights_mm)


def virtual_calibration(
    rig: LedRig,
    *,
    rng: np.random.Generator | int | None = 0,
    curve: SlopeCurve | None = None,
) -> LedCalibration:
    """Calibrate the (balanced) virtual rig: empty road, tilted plates, white plate.

    Parameters
    ----------
    rig : LedRig
        The rig to calibrate (balance it first with :func:`balance_virtual_rig`).
    rng : numpy.random.Generator or int or None
        Noise and road patch of the calibration frames.
    curve : SlopeCurve, optional
        From :func:`virtual_slope_curve` of the same rig (any resolution); made here
        when not given.

    Returns
    -------
    LedCalibration

    Raises
    ------
    CalibrationError
        If the plates do not give a usable curve.
    """
    gen = as_rng(rng)
    slope_curve = virtual_slope_curve(rig, rng=gen) if curve is None else curve
    patch = int(gen.integers(0, 2**31 - 1)) + CALIBRATION_PATCH
    flat = led_scene("flat", rig, rng=patch)
    empty = render_led_frame(rig, flat, rng=gen)
    frames, masks = [], []
    for s in GAIN_SLOPES:
        scene, valid = plate_scene(rig, s, albedo=flat.albedo_rgb)
        frames.append(render_led_frame(rig, scene, shadows=False, rng=gen))
        masks.append(valid)
    white = render_led_frame(rig, _white_scene(rig), rng=gen)
    blue_side: Literal["left", "right"] = "left" if rig.blue.side < 0 else "right"
    return LedCalibration.from_frames(
        empty,
        slope_curve,
        frames,
        list(GAIN_SLOPES),
        pixel_mm=rig.pixel_mm,
        blue_side=blue_side,
        white_frame=white,
        plate_valid=masks,
        saturation_dn=float(rig.max_dn) - 5.0,
        meta={"rig": str(rig.image_size)},
    )


def virtual_frame(rig: LedRig, scene: str | LedScene, *, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """A measurement frame (both arrays on) of a named scene or a given one.

    Raises
    ------
    InputError
        An unknown scene name.
    """
    sc = led_scene(scene, rig, rng=rng) if isinstance(scene, str) else scene
    check_positive(sc.pixel_mm, "scene.pixel_mm")
    return render_led_frame(rig, sc, rng=int(as_rng(rng).integers(0, 2**31 - 1)) + 1)
