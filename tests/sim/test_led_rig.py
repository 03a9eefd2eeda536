"""The virtual two-colour LED rig: geometry, the photometric chain, shadows, gloss, noise."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import lightscan.sim.led_rig as led_rig
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.sim.led_rig import (
    DEFAULT_LED_CROSSTALK,
    LED_RIG_PRESETS,
    LedArray,
    LedRig,
    led_frame_signal,
    render_led_frame,
)
from lightscan.sim.led_scenes import LedScene, led_scene

#: A small rig (480x270, ~1 mm pixels) keeps the tests fast; the physics does not depend on it.
SMALL = ImageSize(480, 270)
#: float32 arithmetic of the signal (relative).
FLOAT32_REL = 1e-5
#: The 8-bit rounding noise is uniform: sigma 1/sqrt(12) DN.
ROUNDING_VAR_DN2 = 1.0 / 12.0
#: Pixels kept away from an edge where the block's edge rounding (2 mm) and the array's
#: penumbra blur the shadow boundary, mm.
SHADOW_MARGIN_MM = 4.0


def small_rig(**changes: object) -> LedRig:
    return dataclasses.replace(LedRig().with_size(SMALL), **changes)  # type: ignore[arg-type]


def uniform_scene(rig: LedRig, height: np.ndarray | None = None, albedo: float = 0.5) -> LedScene:
    shape = rig.image_size.shape
    return LedScene(
        height_mm=np.zeros(shape) if height is None else height,
        albedo_rgb=np.full((*shape, 3), albedo),
        gloss=np.zeros(shape),
        paint_mask=np.zeros(shape, bool),
        specular_mask=np.zeros(shape, bool),
        pixel_mm=rig.pixel_mm,
        name="uniform",
    )


def tilted_plane(rig: LedRig, tilt_deg: float) -> LedScene:
    """A plane through the axis whose normal leans ``tilt_deg`` toward the red array (+x)."""
    x, _ = rig.ground_xy_mm()
    height = np.broadcast_to(-math.tan(math.radians(tilt_deg)) * x[None, :], rig.image_size.shape).copy()
    return uniform_scene(rig, height)


def test_public_names() -> None:
    for name in led_rig.__all__:
        assert hasattr(led_rig, name), name


# --- the rig ----------------------------------------------------------------------------


def test_presets_keep_the_field_width() -> None:
    widths = []
    for name, size in LED_RIG_PRESETS.items():
        rig = LedRig.preset(name)
        assert rig.image_size == size
        assert rig.pixel_mm == pytest.approx(rig.camera_height_mm / rig.focal_px)
        widths.append(rig.field_mm[0])
    assert np.allclose(widths, widths[0], rtol=1e-12)
    assert LedRig.preset("SVGA").image_size == ImageSize(800, 600)
    assert LedRig.preset("1920x1080").pixel_mm == pytest.approx(LedRig().pixel_mm)
    with pytest.raises(InputError, match="800x600"):
        LedRig.preset("640x480")


def test_with_size_scales_the_pixel() -> None:
    rig = LedRig()
    half = rig.with_size(ImageSize(960, 540))
    assert half.pixel_mm == pytest.approx(2 * rig.pixel_mm)
    assert half.field_mm == pytest.approx(rig.field_mm)
    assert half.red == rig.red and half.crosstalk == rig.crosstalk


def test_round_trip_and_validation() -> None:
    rig = small_rig(read_noise_dn=1.5).with_power(blue=0.8)
    again = LedRig.from_dict(rig.to_dict())
    assert again == rig
    assert again.blue.power == 0.8
    with pytest.raises(InputError, match="version"):
        LedRig.from_dict({**rig.to_dict(), "version": 99})
    with pytest.raises(InputError, match="unknown keys"):
        LedRig.from_dict({**rig.to_dict(), "gain": 2})
    with pytest.raises(InputError, match="opposite sides"):
        LedRig(red=LedArray("red", (-350.0, 0.0, 400.0)))
    with pytest.raises(InputError, match="colour 'red'"):
        LedRig(red=LedArray("blue", (350.0, 0.0, 400.0)))
    with pytest.raises(InputError, match=r"LedArray.colour"):
        LedArray("green", (350.0, 0.0, 400.0))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="x != 0"):
        LedArray("red", (0.0, 0.0, 400.0))
    with pytest.raises(InputError, match="tilt_deg"):
        LedArray("red", (350.0, 0.0, 400.0), tilt_deg=100)
    with pytest.raises(InputError, match="crosstalk"):
        LedRig(crosstalk=((1, 0, 0), (1, 0, 0), (0, 0, 1)))
    with pytest.raises(InputError, match="power"):
        LedRig().with_power(red=-1.0)


def test_array_geometry() -> None:
    arr = LedRig().red
    assert arr.side == 1
    assert np.linalg.norm(arr.normal) == pytest.approx(1.0)
    # tilted 45 deg toward the axis: pointing down and toward -x
    assert arr.normal == pytest.approx([-math.sqrt(0.5), 0.0, -math.sqrt(0.5)])
    pts = arr.emitters_mm()
    assert pts.shape == (arr.samples[0] * arr.samples[1], 3)
    assert pts.mean(axis=0) == pytest.approx(arr.position_mm)
    # every emitter lies in the array's face (perpendicular to its normal)
    assert np.abs((pts - arr.position_mm) @ arr.normal).max() < 1e-9


# --- the photometric chain ------------------------------------------------------------


def test_flat_surface_gives_a_smooth_gradient_from_each_led() -> None:
    rig = small_rig(ambient_rgb=(0.0, 0.0, 0.0))
    scene = uniform_scene(rig)
    row = rig.image_size.height // 2
    for colour, channel, toward in (("red", 0, 1), ("blue", 2, -1)):
        signal = led_frame_signal(rig, scene, lights=(colour,))
        profile = signal[row, :, channel].astype(np.float64)
        steps = toward * np.diff(profile)
        assert np.all(steps > 0), f"{colour}: brighter toward its array"
        # smooth: the second difference is tiny next to the first (no emitter hot spots)
        assert np.abs(np.diff(profile, 2)).max() < 0.05 * np.abs(steps).max()
        column = signal[:, rig.image_size.width // 2, channel]
        assert np.argmax(column) in (row - 1, row), "brightest across the array at its middle"
        assert column == pytest.approx(column[::-1], rel=FLOAT32_REL)  # symmetric in y
        # the other array is off: its own channel only sees the cross-talk
        other = 2 - channel
        expected = DEFAULT_LED_CROSSTALK[other][channel] / DEFAULT_LED_CROSSTALK[channel][channel]
        assert np.allclose(signal[..., other], expected * signal[..., channel], rtol=FLOAT32_REL, atol=0)


def test_crosstalk_puts_the_stated_fraction_of_red_light_into_the_blue_channel() -> None:
    rig = small_rig(ambient_rgb=(0.0, 0.0, 0.0))
    scene = uniform_scene(rig, albedo=0.6)
    frame = render_led_frame(rig, scene, lights=("red",), rng=3).astype(np.float64)
    assert frame.max() < rig.max_dn, "no saturation in the channel that sees the light"
    stated = DEFAULT_LED_CROSSTALK[2][0] / DEFAULT_LED_CROSSTALK[0][0]  # 0.025
    measured = frame[..., 2].mean() / frame[..., 0].mean()
    # the mean of many rounded, noisy pixels: well inside 2 % of the fraction
    assert measured == pytest.approx(stated, rel=0.02)
    blue_only = render_led_frame(rig, scene, lights=("blue",), rng=3).astype(np.float64)
    stated_blue = DEFAULT_LED_CROSSTALK[0][2] / DEFAULT_LED_CROSSTALK[2][2]  # 0.05: a little more, as measured
    assert blue_only[..., 0].mean() / blue_only[..., 2].mean() == pytest.approx(stated_blue, rel=0.02)
    assert stated_blue > stated


def test_red_blue_ratio_rises_with_tilt_toward_the_red_array() -> None:
    rig = small_rig()
    tilts = np.linspace(-30.0, 30.0, 13)
    r0, c0 = rig.image_size.height // 2, rig.image_size.width // 2
    patch = (slice(r0 - 5, r0 + 5), slice(c0 - 5, c0 + 5))
    ratios, measured = [], []
    for tilt in tilts:
        scene = tilted_plane(rig, float(tilt))
        signal = led_frame_signal(rig, scene)
        ratios.append(float((signal[patch][..., 0] / signal[patch][..., 2]).mean()))
        frame = render_led_frame(rig, scene, rng=int(tilt) + 100).astype(np.float64)
        measured.append(frame[patch][..., 0].mean() / frame[patch][..., 2].mean())
    assert np.all(np.diff(ratios) > 0)
    assert np.all(np.diff(measured) > 0), "also in 8-bit noisy frames (patch means)"
    flat = led_frame_signal(rig, uniform_scene(rig))
    assert ratios[6] == pytest.approx(float((flat[patch][..., 0] / flat[patch][..., 2]).mean()), rel=1e-6)


def test_shadows_behind_the_block_away_from_each_led() -> None:
    rig = small_rig(ambient_rgb=(0.0, 0.0, 0.0))
    scene = led_scene("block", rig, side_deg=70.0)
    x, _ = rig.ground_xy_mm()
    row = rig.image_size.height // 2  # through the block: its profile in the row plane is exact
    half_top = 0.06 * rig.field_mm[0]
    run = 50.0 / math.tan(math.radians(70.0))
    for colour, channel in (("red", 0), ("blue", 2)):
        arr = rig.array(colour)
        s = arr.side  # the array's side; the shadow falls on the other side
        edge = -s * half_top  # the top's far edge seen from the array
        foot = edge - s * run
        ends = [edge - s * 50.0 * abs(lx - edge) / (lz - 50.0) for lx, lz in arr.axis_lines_xz()]
        far = -s * x  # distance from the axis, growing away from the array
        fully = (far > -s * foot + SHADOW_MARGIN_MM) & (far < min(-s * e for e in ends) - SHADOW_MARGIN_MM)
        lit = far > max(-s * e for e in ends) + SHADOW_MARGIN_MM
        near_side = s * x > half_top + run + SHADOW_MARGIN_MM  # ground on the array's side
        assert fully.sum() >= 5
        signal = led_frame_signal(rig, scene, lights=(colour,))[row, :, channel]
        unshadowed = led_frame_signal(rig, scene, lights=(colour,), shadows=False)[row, :, channel]
        assert np.all(signal[fully] == 0.0), f"{colour}: ground behind the block is dark"
        assert np.all(unshadowed[fully] > 0.0), f"{colour}: ... because of the cast shadow"
        assert np.all(signal[lit] > 0.0)
        assert np.array_equal(signal[near_side], unshadowed[near_side]), "nothing hides the near side"


def test_paint_changes_chromaticity() -> None:
    rig = small_rig()
    paint = led_scene("paint", rig)
    reference = led_frame_signal(rig, led_scene("flat", rig))
    frame = led_frame_signal(rig, paint)
    # normalised red/blue ratio: 1 on the road (same road under the paint scene), far off on paint
    ratio = (frame[..., 0] / reference[..., 0]) / (frame[..., 2] / reference[..., 2])
    red_paint = paint.paint_mask & (paint.albedo_rgb[..., 0] > paint.albedo_rgb[..., 2])
    blue_paint = paint.paint_mask & ~red_paint
    assert red_paint.any() and blue_paint.any()
    assert np.abs(ratio[~paint.paint_mask] - 1.0).max() < 1e-5
    assert np.median(ratio[red_paint]) > 2.0
    assert np.median(ratio[blue_paint]) < 0.5


def test_wet_spots_saturate() -> None:
    rig = small_rig()
    wet = led_scene("wet", rig)
    frame = render_led_frame(rig, wet, rng=1)
    saturated = (frame == rig.max_dn).any(axis=-1)
    assert saturated[wet.specular_mask].mean() > 0.9
    assert not saturated[~wet.specular_mask].any()
    matte = dataclasses.replace(wet, gloss=np.zeros(wet.shape))
    assert not (render_led_frame(rig, matte, rng=1) == rig.max_dn).any(), "the gloss saturates, not the albedo"


def test_ambient_only_and_power_off() -> None:
    rig = small_rig()
    scene = uniform_scene(rig)
    dark = led_frame_signal(rig, scene, lights=())
    expected = rig.exposure * np.asarray(rig.crosstalk) @ (0.5 * np.asarray(rig.ambient_rgb))
    assert np.allclose(dark, expected, rtol=FLOAT32_REL, atol=0)
    off = rig.with_power(red=0.0)
    assert np.array_equal(led_frame_signal(off, scene), led_frame_signal(rig, scene, lights=("blue",)))


# --- noise, determinism, input checks ---------------------------------------------------


def test_noise_model_and_determinism() -> None:
    rig = small_rig()
    scene = led_scene("bump", rig)
    a = render_led_frame(rig, scene, rng=7)
    b = render_led_frame(rig, scene, rng=np.random.default_rng(7))
    assert a.dtype == np.uint8 and a.shape == (*rig.image_size.shape, 3)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, render_led_frame(rig, scene, rng=8))
    signal = led_frame_signal(rig, scene)
    ok = (signal > 5) & (signal < rig.max_dn - 5)
    residual = a.astype(np.float64) - signal
    expected_var = rig.read_noise_dn**2 + signal * rig.max_dn / rig.full_well_electrons + ROUNDING_VAR_DN2
    z2 = residual[ok] ** 2 / expected_var[ok]
    # mean of ~350k chi-square(1)-like values: 1 within a few per cent
    assert z2.mean() == pytest.approx(1.0, abs=0.05)
    quiet = dataclasses.replace(rig, shot_noise=False, read_noise_dn=0.0)
    assert np.array_equal(render_led_frame(quiet, scene, rng=1), np.clip(np.rint(signal), 0, 255).astype(np.uint8))


def test_sixteen_bit_frames() -> None:
    rig = small_rig(bit_depth=12, exposure=440.0 * 16)
    frame = render_led_frame(rig, uniform_scene(rig), rng=0)
    assert frame.dtype == np.uint16 and int(frame.max()) <= 4095


def test_render_checks_its_inputs() -> None:
    rig = small_rig()
    other = LedRig.preset("800x600")
    with pytest.raises(ShapeError, match=r"\(270, 480\)"):
        render_led_frame(rig, led_scene("flat", other))
    scene = uniform_scene(rig)
    with pytest.raises(InputError, match="lights"):
        render_led_frame(rig, scene, lights=("green",))
    with pytest.raises(InputError, match="at most once"):
        render_led_frame(rig, scene, lights=("red", "red"))
    with pytest.raises(InputError, match="pixel_mm"):
        render_led_frame(rig, dataclasses.replace(scene, pixel_mm=2 * rig.pixel_mm))
    with pytest.raises(InputError, match="rng"):
        render_led_frame(rig, scene, rng="seed")  # type: ignore[arg-type]


def _reference_signal(rig: LedRig, scene: LedScene, lights: tuple[str, ...]) -> np.ndarray:
    """The module docstring's model written out in NumPy, emitter by emitter, without shadows."""
    x, y = rig.ground_xy_mm()
    px, py = np.meshgrid(x, y)
    pz = scene.height_mm
    dzdy, dzdx = np.gradient(pz, scene.pixel_mm)
    n = np.stack([-dzdx, -dzdy, np.ones_like(pz)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    view = np.stack([-px, -py, rig.camera_height_mm - pz], axis=-1)
    view /= np.linalg.norm(view, axis=-1, keepdims=True)
    radiance = scene.albedo_rgb * np.asarray(rig.ambient_rgb)
    for colour in lights:
        arr = rig.array(colour)
        emitters = arr.emitters_mm()
        weight = arr.power / len(emitters) * led_rig.REFERENCE_DISTANCE_MM**2
        diffuse = np.zeros(pz.shape)
        gloss = np.zeros(pz.shape)
        for e in emitters:
            d = e - np.stack([px, py, pz], axis=-1)
            r = np.linalg.norm(d, axis=-1)
            ld = d / r[..., None]
            cos_led = np.maximum(-(ld @ arr.normal), 0.0) ** arr.pattern_exponent
            ndl = (n * ld).sum(axis=-1)
            diffuse += cos_led * np.maximum(ndl, 0.0) / r**2
            half = ld + view
            half /= np.linalg.norm(half, axis=-1, keepdims=True)
            ndh = np.maximum((n * half).sum(axis=-1), 0.0)
            gloss += np.where(ndl > 0, cos_led * ndh**scene.shininess / r**2, 0.0)
        gloss *= (scene.shininess + 8.0) / 8.0 * scene.gloss
        emission = np.asarray(arr.emission_rgb)
        radiance = radiance + weight * (scene.albedo_rgb * diffuse[..., None] + gloss[..., None]) * emission
    return radiance @ (rig.exposure * np.asarray(rig.crosstalk)).T


def test_kernels_agree_with_the_numpy_model() -> None:
    # a rough, glossy, coloured surface and a non-Lambertian red array: every term of the model
    rig = LedRig().with_size(ImageSize(96, 64))
    rig = dataclasses.replace(rig, red=dataclasses.replace(rig.red, pattern_exponent=3.0, samples=(3, 2)))
    gen = np.random.default_rng(11)
    shape = rig.image_size.shape
    x, y = rig.ground_xy_mm()
    height = 30.0 * np.exp(-(x[None, :] ** 2 + y[:, None] ** 2) / 60.0**2) + gen.normal(0.0, 0.2, shape)
    scene = LedScene(
        height_mm=height,
        albedo_rgb=gen.uniform(0.1, 0.9, (*shape, 3)),
        gloss=gen.uniform(0.0, 1.0, shape) * (gen.uniform(size=shape) < 0.3),
        paint_mask=np.zeros(shape, bool),
        specular_mask=np.zeros(shape, bool),
        pixel_mm=rig.pixel_mm,
        name="oracle",
    )
    for lights in (("red",), ("blue",), ("red", "blue")):
        fast = led_frame_signal(rig, scene, lights=lights, shadows=False)
        reference = _reference_signal(rig, scene, lights)
        assert np.allclose(fast, reference, rtol=FLOAT32_REL, atol=FLOAT32_REL * reference.max()), lights


def test_shadow_test_agrees_with_a_brute_force_ray_march() -> None:
    rig = dataclasses.replace(LedRig().with_size(ImageSize(120, 40)), ambient_rgb=(0.0, 0.0, 0.0))
    gen = np.random.default_rng(5)
    x, _ = rig.ground_xy_mm()
    shape = rig.image_size.shape
    # steep random ridges: plenty of cast shadows from both sides
    height = np.maximum(0.0, 60.0 * np.sin(x[None, :] / 25.0 + gen.uniform(0, 6, (shape[0], 1))) - 20.0)
    scene = uniform_scene(rig, height, albedo=1.0)
    for colour, channel in (("red", 0), ("blue", 2)):
        arr = rig.array(colour)
        lit = np.zeros(shape)
        for lx, lz in arr.axis_lines_xz():
            for c in range(shape[1]):
                between = (x - lx) * (x[c] - lx) > 0
                between &= np.abs(x - lx) < np.abs(x[c] - lx)
                # the line from the point to the light, at the columns between them
                t = (x[between] - x[c]) / (lx - x[c])
                ray = height[:, c][:, None] + t[None, :] * (lz - height[:, c][:, None])
                lit[:, c] += ~np.any(height[:, between] > ray + 1e-9, axis=1)
        lit /= len(arr.axis_lines_xz())
        shadowed = led_frame_signal(rig, scene, lights=(colour,))[..., channel]
        open_sky = led_frame_signal(rig, scene, lights=(colour,), shadows=False)[..., channel]
        seen = open_sky > 0
        assert (lit[seen] < 1).mean() > 0.05, "the surface casts shadows"
        assert np.allclose(shadowed[seen] / open_sky[seen], lit[seen], atol=FLOAT32_REL)
