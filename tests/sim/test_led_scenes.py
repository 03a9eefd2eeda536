"""Road scenes of the LED rig: shapes and sizes, the same physical scene at every resolution."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

import lightscan.sim.led_scenes as led_scenes
from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.sim.led_rig import LED_RIG_PRESETS, LedRig
from lightscan.sim.led_scenes import (
    ASPHALT_ALBEDO,
    ASPHALT_ROUGHNESS_MM,
    BLOCK_HEIGHT_MM,
    BUMP_HEIGHT_MM,
    GUTTER_DEPTH_MM,
    LED_SCENE_NAMES,
    LedScene,
    ground_truth_height,
    led_scene,
    slope_truth,
)

SMALL = ImageSize(480, 270)
#: The road's roughness reaches about 5 sigma somewhere on a frame, mm.
ROUGHNESS_PEAK_MM = 5 * ASPHALT_ROUGHNESS_MM
#: Two resolutions of a smooth shape agree to the bilinear interpolation error of the coarser
#: grid (curvature * pixel**2 / 8 with curvatures below ~0.1 / mm at 0.625 mm pixels) plus the
#: roughness sampled at other points, mm.
RESAMPLE_TOL_MM = 0.1 * 0.625**2 / 8 + 2 * ROUGHNESS_PEAK_MM


def small_rig() -> LedRig:
    return LedRig().with_size(SMALL)


def test_public_names() -> None:
    for name in led_scenes.__all__:
        assert hasattr(led_scenes, name), name


@pytest.mark.parametrize("name", LED_SCENE_NAMES)
def test_every_scene_has_the_rig_grid(name: str) -> None:
    rig = small_rig()
    scene = led_scene(name, rig)
    assert scene.name == name
    assert scene.shape == rig.image_size.shape
    assert scene.albedo_rgb.shape == (*rig.image_size.shape, 3)
    assert scene.pixel_mm == rig.pixel_mm
    assert not scene.height_mm.flags.writeable
    road = ~(scene.paint_mask | scene.specular_mask)
    assert abs(float(np.median(scene.albedo_rgb[road])) - ASPHALT_ALBEDO) < 0.02
    assert np.array_equal(scene.specular_mask, scene.gloss > 0)


def test_flat_road_roughness_and_texture() -> None:
    scene = led_scene("flat", LedRig.preset("800x600"))
    assert float(scene.height_mm.std()) == pytest.approx(ASPHALT_ROUGHNESS_MM, rel=0.3)
    grey = scene.albedo_rgb.mean(axis=-1)
    assert 0.05 < grey.std() / grey.mean() < 0.15, "mild variation"
    chroma = scene.albedo_rgb[..., 0] / scene.albedo_rgb[..., 2]
    assert np.abs(chroma - 1).max() < 0.1, "grey: bands within a few per cent"


def test_object_heights() -> None:
    rig = LedRig.preset("800x600")
    r0, c0 = 300, 400
    block = led_scene("block", rig).height_mm
    assert abs(block[r0, c0] - BLOCK_HEIGHT_MM) < ROUGHNESS_PEAK_MM
    gutter = led_scene("gutter", rig).height_mm
    assert abs(gutter[r0, c0] + GUTTER_DEPTH_MM) < ROUGHNESS_PEAK_MM
    assert np.ptp(gutter[:, c0]) < 2 * ROUGHNESS_PEAK_MM, "the gutter runs along y"
    bump = led_scene("bump", rig).height_mm
    assert abs(bump.max() - BUMP_HEIGHT_MM) < ROUGHNESS_PEAK_MM
    potholes = led_scene("potholes", rig).height_mm
    deepest = 0.35 * 0.09 * rig.field_mm[0]
    assert -deepest - ROUGHNESS_PEAK_MM < potholes.min() < -8.0
    cracks = led_scene("cracks", rig).height_mm
    assert -5.0 - ROUGHNESS_PEAK_MM < cracks.min() < -2.0
    assert (cracks < -1.0).mean() < 0.05, "narrow"


def test_block_and_gutter_sides_follow_side_deg() -> None:
    rig = LedRig.preset("800x600")
    for name, sign in (("block", 1.0), ("gutter", -1.0)):
        for side in (20.0, 30.0):
            scene = led_scene(name, rig, side_deg=side)
            dzdx, _ = slope_truth(scene)
            row = dzdx[300]
            # the chamfer's middle, away from the rounded edges: slope tan(side) (up toward the axis)
            target = sign * math.tan(math.radians(side))
            on_side = np.abs(row - target) < 0.1
            assert on_side.sum() > 20
            assert np.median(row[on_side]) == pytest.approx(target, abs=0.02)
    with pytest.raises(InputError, match="side_deg"):
        led_scene("bump", rig, side_deg=40)
    with pytest.raises(InputError, match="side_deg"):
        led_scene("block", rig, side_deg=90)


def test_masks() -> None:
    rig = small_rig()
    paint = led_scene("paint", rig)
    assert paint.paint_mask.mean() > 0.02
    coloured = np.abs(paint.albedo_rgb[..., 0] - paint.albedo_rgb[..., 2]) > 0.2
    assert np.array_equal(coloured, paint.paint_mask)
    assert np.all(paint.height_mm == led_scene("flat", rig).height_mm)
    wet = led_scene("wet", rig)
    assert wet.specular_mask.mean() > 0.02
    assert np.all(wet.albedo_rgb[wet.specular_mask].mean() < wet.albedo_rgb[~wet.specular_mask].mean())
    for name in ("flat", "block", "potholes"):
        scene = led_scene(name, rig)
        assert not scene.paint_mask.any() and not scene.specular_mask.any()


def _sampler(scene: LedScene, rig: LedRig) -> RegularGridInterpolator:
    x, y = rig.ground_xy_mm()
    return RegularGridInterpolator((y, x), scene.height_mm)


@pytest.mark.parametrize("name", ["block", "bump", "potholes"])
def test_same_physical_scene_at_each_resolution(name: str) -> None:
    rigs = [LedRig.preset(key) for key in LED_RIG_PRESETS]
    pixels = [rig.pixel_mm for rig in rigs]
    assert pixels[0] == pytest.approx(pixels[2] * 1920 / 800)
    width = rigs[0].field_mm[0]
    # common physical points inside every field (16:9 is the lowest), on a 4 mm grid
    xs = np.arange(-0.48 * width, 0.48 * width, 4.0)
    ys = np.arange(-0.26 * width, 0.26 * width, 4.0)
    pts = np.stack(np.meshgrid(ys, xs, indexing="ij"), axis=-1).reshape(-1, 2)
    scenes = [led_scene(name, rig, rng=5) for rig in rigs]
    heights = [_sampler(scene, rig)(pts) for scene, rig in zip(scenes, rigs, strict=True)]
    assert np.ptp(heights[0]) > 10.0, "the object is there"
    for other in heights[1:]:
        assert np.abs(other - heights[-1]).max() < RESAMPLE_TOL_MM
    # the object's volume (road roughness left out): the same to the pixel discretisation
    volumes = []
    for scene, rig in zip(scenes, rigs, strict=True):
        h = scene.height_mm
        volumes.append(float(h[np.abs(h) > ROUGHNESS_PEAK_MM].sum() * rig.pixel_mm**2))
    assert abs(volumes[0]) > 1e4, "mm^3"
    assert np.ptp(volumes) < 0.01 * np.abs(volumes).max()


def test_rng_makes_the_scene_and_the_road() -> None:
    rig = small_rig()
    a = led_scene("potholes", rig, rng=1)
    b = led_scene("potholes", rig, rng=np.random.default_rng(1))
    c = led_scene("potholes", rig, rng=2)
    assert np.array_equal(a.height_mm, b.height_mm) and np.array_equal(a.albedo_rgb, b.albedo_rgb)
    assert not np.array_equal(a.height_mm, c.height_mm)
    # the road depends on rng only: every scene with the same rng lies on the same road
    flat = led_scene("flat", rig, rng=1)
    assert np.array_equal(flat.albedo_rgb, led_scene("block", rig, rng=1).albedo_rgb)
    assert not np.array_equal(flat.albedo_rgb, led_scene("flat", rig, rng=2).albedo_rgb)


def test_truth_helpers() -> None:
    rig = small_rig()
    scene = led_scene("bump", rig)
    height = ground_truth_height(scene)
    assert np.array_equal(height, scene.height_mm)
    height[0, 0] = 99.0
    assert scene.height_mm[0, 0] != 99.0, "a copy"
    x, y = rig.ground_xy_mm()
    plane = dataclasses.replace(
        scene, height_mm=np.broadcast_to(0.2 * x[None, :] - 0.1 * y[:, None], scene.shape).copy()
    )
    dzdx, dzdy = slope_truth(plane)
    assert np.allclose(dzdx, 0.2) and np.allclose(dzdy, -0.1)
    with pytest.raises(InputError, match="LedScene"):
        slope_truth(height)  # type: ignore[arg-type]


def test_scene_validation() -> None:
    scene = led_scene("flat", small_rig())
    with pytest.raises(ShapeError, match="albedo_rgb"):
        dataclasses.replace(scene, albedo_rgb=scene.albedo_rgb[:, :, :2])
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        dataclasses.replace(scene, albedo_rgb=scene.albedo_rgb * 10)
    with pytest.raises(InputError, match="boolean"):
        dataclasses.replace(scene, paint_mask=np.zeros(scene.shape))
    bad = np.array(scene.height_mm)
    bad[3, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        dataclasses.replace(scene, height_mm=bad)
    with pytest.raises(InputError, match="gloss"):
        dataclasses.replace(scene, gloss=-np.ones(scene.shape))
    with pytest.raises(InputError, match="name"):
        led_scene("puddle", small_rig())
    with pytest.raises(InputError, match="LedRig"):
        led_scene("flat", "rig")  # type: ignore[arg-type]


def test_save_and_load(tmp_path: Path) -> None:
    scene = led_scene("wet", small_rig(), rng=4)
    path = scene.save(tmp_path / "wet.npz")
    again = LedScene.load(path)
    for key in ("height_mm", "albedo_rgb", "gloss", "paint_mask", "specular_mask"):
        assert np.array_equal(getattr(again, key), getattr(scene, key)), key
        assert getattr(again, key).dtype == getattr(scene, key).dtype
    assert (again.pixel_mm, again.name, again.shininess) == (scene.pixel_mm, scene.name, scene.shininess)
    with pytest.raises(OutputExistsError):
        scene.save(path)
    scene.save(path, overwrite=True)
    with pytest.raises(MissingFileError):
        LedScene.load(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError):
        LedScene.load(tmp_path / "bad.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz", "wet.npz"], "no temporary files left"
