"""Virtual devices, the default rig model and make_virtual_rig."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.rig import Camera, Projector
from lightscan.sim import (
    DEFAULT_BASELINE_MM,
    DEFAULT_WORKING_DISTANCE_MM,
    Renderer,
    RenderSettings,
    VirtualCamera,
    VirtualProjector,
    default_rig_model,
    make_scene,
    make_virtual_rig,
    scaled_rig_model,
)

EXACT_MM = 1e-9
EXACT_PX = 1e-9


# -- projector ----------------------------------------------------------------------------------------------------------
def test_projector_starts_black_and_keeps_a_copy() -> None:
    proj = VirtualProjector(ImageSize(32, 20))
    assert isinstance(proj, Projector)
    assert proj.current.shape == (20, 32) and not proj.current.any()
    image = np.full((20, 32), 77, np.uint8)
    proj.show(image)
    image[:] = 0
    assert np.all(proj.current == 77)
    with pytest.raises(ValueError, match="read-only"):
        proj.current[0, 0] = 1
    proj.show(np.zeros((20, 32, 3), np.uint8))
    assert proj.current.shape == (20, 32, 3)


def test_projector_validates_images() -> None:
    proj = VirtualProjector(ImageSize(32, 20))
    with pytest.raises(ShapeError, match=r"\(20, 32\).*\(32, 20\)"):
        proj.show(np.zeros((32, 20), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        proj.show(np.zeros((20, 32), np.uint16))
    with pytest.raises(InputError, match="ImageSize"):
        VirtualProjector((32, 20))  # type: ignore[arg-type]


# -- camera -------------------------------------------------------------------------------------------------------------
def test_camera_renders_what_the_projector_shows() -> None:
    model = scaled_rig_model(0.125)
    renderer = Renderer(make_scene("plane", working_distance_mm=DEFAULT_WORKING_DISTANCE_MM), model)
    proj = VirtualProjector(model.projector.size)
    cam = VirtualCamera(renderer, proj, rng=0)
    assert isinstance(cam, Camera)
    assert cam.size == model.cameras[0].size and cam.bit_depth == 8
    dark = cam.grab()
    proj.show(np.full(model.projector.size.shape, 255, np.uint8))
    bright = cam.grab()
    assert dark.shape == model.cameras[0].size.shape and bright.dtype == np.uint8
    assert bright.mean() > dark.mean() + 100
    again = cam.grab()
    assert np.any(again != bright)  # fresh noise every grab


def test_camera_rejects_a_mismatched_projector() -> None:
    model = scaled_rig_model(0.125)
    renderer = Renderer(make_scene("plane", working_distance_mm=DEFAULT_WORKING_DISTANCE_MM), model)
    with pytest.raises(InputError, match="size"):
        VirtualCamera(renderer, VirtualProjector(ImageSize(10, 10)))


# -- rig models ---------------------------------------------------------------------------------------------------------
def test_default_rig_geometry() -> None:
    model = default_rig_model()
    cam, proj = model.cameras[0], model.projector
    assert cam.size == ImageSize(1280, 1024) and proj.size == ImageSize(1280, 800)
    assert cam.fx == pytest.approx(2500.0) and proj.fx == pytest.approx(1800.0)
    assert cam.distortion[0] == pytest.approx(-0.05)
    world_from_proj = model.proj_from_world.inverse()
    centre = world_from_proj.translation_mm
    assert np.linalg.norm(centre) == pytest.approx(DEFAULT_BASELINE_MM, abs=EXACT_MM)
    assert centre[0] > 0  # to the camera's right
    # both optical axes pass through the convergence point on the camera axis
    target = np.array([0.0, 0.0, DEFAULT_WORKING_DISTANCE_MM])
    axis = world_from_proj.rotation[:, 2]
    assert np.linalg.norm(np.cross(target - centre, axis)) <= EXACT_MM
    uv = proj.project(model.proj_from_world.apply(target))
    np.testing.assert_allclose(uv, [proj.cx, proj.cy], atol=EXACT_PX)


def test_scaled_rig_keeps_the_fields_of_view() -> None:
    full, small = default_rig_model(), scaled_rig_model(0.25)
    assert small.cameras[0].size == ImageSize(320, 256) and small.projector.size == ImageSize(320, 200)
    for a, b in ((full.cameras[0], small.cameras[0]), (full.projector, small.projector)):
        assert b.fx * a.size.width == pytest.approx(a.fx * b.size.width)
    np.testing.assert_array_equal(full.proj_from_world.matrix, small.proj_from_world.matrix)
    with pytest.raises(InputError, match="scale"):
        scaled_rig_model(0.001)


def test_two_camera_rig_converges_on_the_same_point() -> None:
    model = default_rig_model(n_cameras=2)
    assert len(model.cameras) == 2
    target = np.array([0.0, 0.0, DEFAULT_WORKING_DISTANCE_MM])
    cam1 = model.cameras[1]
    uv = cam1.project(model.cams_from_world[1].apply(target))
    np.testing.assert_allclose(uv, [cam1.cx, cam1.cy], atol=EXACT_PX)
    with pytest.raises(InputError, match="n_cameras"):
        default_rig_model(n_cameras=5)  # type: ignore[arg-type]


# -- make_virtual_rig ---------------------------------------------------------------------------------------------------
def test_make_virtual_rig_wires_everything() -> None:
    model = default_rig_model(camera_size=ImageSize(160, 128), projector_size=ImageSize(160, 100), n_cameras=2)
    rig = make_virtual_rig("steps", model=model, settings=RenderSettings(bit_depth=10, exposure=800.0), rng=1)
    assert len(rig.cameras) == 2 and len(rig.renderers) == 2
    assert rig.cameras[0].projector is rig.projector
    truth = rig.truth(1)
    assert truth.shape == (128, 160) and truth.hit.all()
    rig.projector.show(np.full((100, 160), 255, np.uint8))
    frames = [cam.grab() for cam in rig.cameras]
    assert all(f.dtype == np.uint16 for f in frames)
    assert rig.cameras[0].bit_depth == 10
    with pytest.raises(InputError, match="camera_index"):
        rig.truth(2)


def test_make_virtual_rig_is_reproducible() -> None:
    model = scaled_rig_model(0.125)
    images = []
    for _ in range(2):
        rig = make_virtual_rig("sphere", model=model, rng=42)
        rig.projector.show(np.full(model.projector.size.shape, 128, np.uint8))
        images.append(rig.cameras[0].grab())
    np.testing.assert_array_equal(images[0], images[1])


def test_make_virtual_rig_validates() -> None:
    with pytest.raises(InputError, match="'plane'"):
        make_virtual_rig("teapot", model=scaled_rig_model(0.125))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="model"):
        make_virtual_rig("plane", model="default")  # type: ignore[arg-type]
