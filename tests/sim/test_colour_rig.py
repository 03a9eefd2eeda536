"""Colour in the virtual rig: RGB albedo and textures, the RGB camera, projector primaries, coloured lights."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.rig.devices import Camera, LightSource
from lightscan.sim import (
    Box,
    CameraColour,
    Checker,
    ColourPatches,
    DirectionalLight,
    Plane,
    PointLight,
    Renderer,
    RenderSettings,
    Scene,
    Sphere,
    make_scene,
    make_virtual_rig,
    scaled_rig_model,
)
from lightscan.sim.scene import MONO_RESPONSE_RGB

WD = 500.0
TOWARD_CAMERA = np.array([0.0, 0.0, -1.0])
QUIET = {"noise": False, "blur_sigma_px": 0.0}
#: float32 arithmetic of the renderer (DN at ~200 DN full signal).
FLOAT32_DN_TOL = 1e-3


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.125)


def _white(renderer: Renderer) -> np.ndarray:
    return np.full(renderer.projector_size.shape, 255, np.uint8)


# -------------------------------------------------------------------------------------------- scenes


def test_albedo_is_a_scalar_or_an_rgb_triple() -> None:
    assert Plane((0, 0, WD), TOWARD_CAMERA, albedo=0.5).albedo == 0.5
    assert Sphere((0, 0, WD), 10.0, albedo=[0.2, 0.4, 0.6]).albedo == (0.2, 0.4, 0.6)
    for bad in (1.5, (0.1, 0.2), (0.1, 0.2, 1.1), "red"):
        with pytest.raises(InputError, match="albedo"):
            Plane((0, 0, WD), TOWARD_CAMERA, albedo=bad)
    with pytest.raises(InputError, match="texture"):
        Plane((0, 0, WD), TOWARD_CAMERA, texture="checker")  # type: ignore[arg-type]


def test_hit_gives_rgb_albedo_only_for_colour_scenes() -> None:
    dirs = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]])
    grey = Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=0.7),)).intersect(np.zeros(3), dirs)
    assert grey.albedo_rgb is None and np.all(grey.albedo == 0.7)
    rgb = (0.8, 0.2, 0.1)
    hit = Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=rgb),)).intersect(np.zeros(3), dirs)
    assert hit.albedo_rgb is not None
    np.testing.assert_array_equal(hit.albedo_rgb, [rgb, rgb])
    np.testing.assert_allclose(hit.albedo, np.dot(rgb, MONO_RESPONSE_RGB))


def test_textures_in_mm_on_plane_sphere_and_box_faces() -> None:
    checker = Checker(square_mm=10.0, colour_a=(1.0, 0.0, 0.0), colour_b=(0.0, 0.0, 1.0))
    plane = Plane((0, 0, WD), TOWARD_CAMERA, texture=checker)
    # the in-plane axes of a plane facing the camera run along the camera's x and y: squares alternate every 10 mm
    colours = plane.albedo_at(np.array([[5.0, 5.0, WD], [15.0, 5.0, WD], [15.0, 15.0, WD], [-5.0, -5.0, WD]]))
    assert colours.shape == (4, 3)
    np.testing.assert_array_equal(colours[0], colours[2])
    np.testing.assert_array_equal(colours[0], colours[3])
    assert set(map(tuple, colours[:2])) == {(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}
    sphere = Sphere((0, 0, WD), 20.0, texture=ColourPatches(patch_mm=10.0, colours=((1, 0, 0), (0, 1, 0))))
    np.testing.assert_array_equal(
        sphere.albedo_at(np.array([[5.0, 0.0, WD - 19.0], [15.0, 0.0, WD - 10.0]])), [[1, 0, 0], [0, 1, 0]]
    )
    box = Box((40.0, 40.0, 40.0), texture=checker)
    # the z face (x, y) and the x face (y, z) of the box are indexed in its own frame
    np.testing.assert_array_equal(
        box.albedo_at(np.array([[5.0, 5.0, 20.0], [20.0, 15.0, 5.0]])), [[1, 0, 0], [0, 0, 1]]
    )
    hit = Scene((plane,)).intersect(np.zeros(3), np.array([[5.0, 5.0, WD], [15.0, 5.0, WD]]))
    assert hit.albedo_rgb is not None
    np.testing.assert_array_equal(hit.albedo_rgb, colours[:2])


def test_texture_validation() -> None:
    with pytest.raises(InputError, match="square_mm"):
        Checker(square_mm=0.0)
    with pytest.raises(InputError, match=r"colours\[1\]"):
        ColourPatches(colours=((0.1, 0.2, 0.3), (2.0, 0.0, 0.0)))
    with pytest.raises(InputError, match="at least one"):
        ColourPatches(colours=())


# -------------------------------------------------------------------------------------------- settings


def test_colour_settings_validate_and_round_trip_through_json() -> None:
    s = RenderSettings(colour=CameraColour(white_balance=(1.2, 1.0, 1.5)), projector_primaries=(1.0, 0.9, 0.8))
    again = RenderSettings.from_dict(json.loads(json.dumps(s.to_dict())))
    assert again == s and again.channels == 3
    assert RenderSettings.from_dict(RenderSettings().to_dict()) == RenderSettings()
    with pytest.raises(InputError, match="crosstalk"):
        CameraColour(crosstalk=((1, 0, 0), (1, 0, 0), (0, 0, 1)))  # not invertible
    with pytest.raises(InputError, match="crosstalk"):
        CameraColour(crosstalk=((1, -0.1, 0), (0, 1, 0), (0, 0, 1)))
    with pytest.raises(InputError, match="white_balance"):
        CameraColour(white_balance=(1.0, 0.0, 1.0))
    with pytest.raises(InputError, match="projector_primaries"):
        RenderSettings(projector_primaries=(1.0, 0.0, 1.0))
    with pytest.raises(InputError, match="colour"):
        RenderSettings(colour="rgb")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="unknown keys"):
        CameraColour.from_dict({"gain": 1})


# -------------------------------------------------------------------------------------------- camera


def test_white_balanced_rgb_camera_sees_a_white_surface_white(model) -> None:
    scene = Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=1.0),))
    r = Renderer(scene, model, settings=RenderSettings(colour=CameraColour(), **QUIET))
    img = r.expected(_white(r))
    assert img.shape == (*model.cameras[0].size.shape, 3)
    np.testing.assert_allclose(img[..., 0], img[..., 1], atol=FLOAT32_DN_TOL)
    np.testing.assert_allclose(img[..., 2], img[..., 1], atol=FLOAT32_DN_TOL)
    # the same signal as the mono camera: exposure * (cos + ambient) for albedo 1
    mono = Renderer(scene, model, settings=RenderSettings(**QUIET)).expected(_white(r))
    np.testing.assert_allclose(img[..., 1], mono, atol=FLOAT32_DN_TOL)


def test_crosstalk_mixes_primaries_into_channels(model) -> None:
    cc = CameraColour(white_balance=(1.0, 1.0, 1.0))
    r = Renderer(
        make_scene("plane", working_distance_mm=WD), model, settings=RenderSettings(colour=cc, ambient=0.0, **QUIET)
    )
    red = np.zeros((*r.projector_size.shape, 3), np.uint8)
    red[..., 0] = 255
    img = r.expected(red)
    white = r.expected(_white(r))
    black = np.zeros(r.projector_size.shape, np.uint8)
    dark = r.expected(black)
    signal = (img - dark)[r.truth.lit]
    full = (white - dark)[r.truth.lit]
    # channel c sees crosstalk[c][0] of the red primary, relative to all three primaries
    m = np.asarray(cc.crosstalk)
    np.testing.assert_allclose(signal / full, np.broadcast_to(m[:, 0] / m.sum(axis=1), signal.shape), rtol=1e-5)


def test_camera_albedo_and_white_reference_predict_the_white_frame(model) -> None:
    settings = RenderSettings(colour=CameraColour(), **QUIET)
    r = Renderer(make_scene("textured", working_distance_mm=WD), model, settings=settings)
    predicted = r.white_reference_dn()[..., None] * r.camera_albedo()
    img = r.expected(_white(r))
    lit = r.truth.lit
    np.testing.assert_allclose(img[lit], predicted[lit], rtol=1e-5)
    truth = r.truth
    assert truth.albedo_rgb is not None and truth.albedo_rgb.shape == (*truth.shape, 3)
    assert not truth.albedo_rgb.flags.writeable


def test_rgb_noise_is_per_channel_and_reproducible(model) -> None:
    scene = Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=0.5),))
    r = Renderer(scene, model, settings=RenderSettings(colour=CameraColour(), blur_sigma_px=0.0))
    a, b = r.render(_white(r), rng=3), r.render(_white(r), rng=3)
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape[-1] == 3
    expected = r.expected(_white(r))
    residual = a.astype(float) - expected
    s = r.settings
    sigma = np.sqrt(expected.mean() / s.electrons_per_dn + s.read_noise_dn**2 + 1 / 12)
    for c in range(3):
        assert abs(residual[..., c].std() / sigma - 1) < 0.1
    # independent noise in each channel
    assert abs(np.corrcoef(residual[..., 0].ravel(), residual[..., 1].ravel())[0, 1]) < 0.1


def test_mono_camera_weighs_coloured_albedo_and_rgb_patterns(model) -> None:
    rgb = (0.8, 0.3, 0.1)
    r = Renderer(Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=rgb),)), model, settings=RenderSettings(**QUIET))
    grey = Renderer(
        Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=float(np.dot(rgb, MONO_RESPONSE_RGB))),)),
        model,
        settings=RenderSettings(**QUIET),
    )
    img = r.expected(_white(r))
    assert img.shape == model.cameras[0].size.shape
    np.testing.assert_allclose(img, grey.expected(_white(r)), rtol=1e-5)


def test_projector_primaries_scale_each_band(model) -> None:
    scene = make_scene("plane", working_distance_mm=WD)
    base = RenderSettings(colour=CameraColour(white_balance=(1.0, 1.0, 1.0)), ambient=0.0, **QUIET)
    dim_blue = RenderSettings(**{**base.__dict__, "projector_primaries": (1.0, 1.0, 0.5)})
    blue = np.zeros((*model.projector.size.shape, 3), np.uint8)
    blue[..., 2] = 255
    a = Renderer(scene, model, settings=base)
    b = Renderer(scene, model, settings=dim_blue)
    lit = a.truth.lit
    ratio = (b.expected(blue) - b.expected(np.zeros_like(blue)))[lit] / (
        a.expected(blue) - a.expected(np.zeros_like(blue))
    )[lit]
    np.testing.assert_allclose(ratio, 0.5, rtol=1e-5)


# -------------------------------------------------------------------------------------------- lights


def test_a_red_point_light_adds_lambertian_red_light(model) -> None:
    pos = (0.0, 0.0, 0.0)  # at the camera: the plane faces it
    light = PointLight(pos, colour_rgb=(1.0, 0.0, 0.0), intensity=0.4, reference_distance_mm=WD)
    cc = CameraColour(crosstalk=((1, 0, 0), (0, 1, 0), (0, 0, 1)))
    scene = Scene((Plane((0, 0, WD), TOWARD_CAMERA, albedo=0.5),))
    rig = make_virtual_rig(scene, model=model, settings=RenderSettings(colour=cc, **QUIET), rng=0, lights=(light,))
    black = np.zeros(model.projector.size.shape, np.uint8)
    rig.projector.show(black)
    dev = rig.lights[0]
    assert isinstance(dev, LightSource) and isinstance(rig.cameras[0], Camera)
    r = rig.renderers[0]
    dev.off()
    dark = r.expected(black, light_rgb=[dev.rgb_power])
    dev.on()
    lit = r.expected(black, light_rgb=[dev.rgb_power])
    added = (lit - dark)[rig.truth(0).hit]
    # centre pixel: cos = 1, distance = WD: exposure * intensity * albedo, red channel only
    h, w = r.camera_size.shape
    centre = (lit - dark)[h // 2, w // 2]
    np.testing.assert_allclose(centre, [r.settings.exposure * 0.4 * 0.5, 0.0, 0.0], atol=0.05)
    assert np.all(added[:, 1:] == 0) and np.all(added[:, 0] > 0)
    # the camera reads the device state at every grab
    dev.set_intensity(0.0)
    np.testing.assert_allclose(rig.cameras[0].grab().astype(float), np.rint(dark), atol=0)


def test_lights_cast_shadows(model) -> None:
    centre = np.array([0.0, 0.0, WD - 60.0])
    blocker = Sphere(centre, 30.0, albedo=0.5)
    plane = Plane((0, 0, WD), TOWARD_CAMERA, albedo=0.5)
    direction = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)  # oblique: the shadow falls beside the sphere
    light = DirectionalLight(direction=tuple(direction), intensity=0.5)
    r = Renderer(Scene((blocker, plane)), model, settings=RenderSettings(ambient=0.0, **QUIET), lights=(light,))
    black = np.zeros(model.projector.size.shape, np.uint8)
    added = r.expected(black) - r.expected(black, light_rgb=np.zeros((1, 3)))
    truth = r.truth
    on_plane = truth.object_index == 1
    # distance of the sphere centre from each plane point's ray toward the light
    rel = centre - truth.points_mm
    along = rel @ -direction
    miss_mm = np.linalg.norm(rel + along[..., None] * direction, axis=-1)
    behind = on_plane & (miss_mm < 28.0)
    clear = on_plane & (miss_mm > 32.0)
    assert behind.sum() > 50 and clear.sum() > 50
    assert np.all(added[behind] == 0)
    cos = float(direction[2])
    np.testing.assert_allclose(added[clear], r.settings.exposure * 0.5 * 0.5 * cos, rtol=1e-5)


def test_light_validation(model) -> None:
    with pytest.raises(InputError, match="colour_rgb"):
        PointLight((0, 0, 0), colour_rgb=(1.0, 0.0))
    with pytest.raises(InputError, match="direction"):
        DirectionalLight(direction=(0.0, 0.0, 0.0))
    r = Renderer(make_scene("plane", working_distance_mm=WD), model, lights=(PointLight((0, 0, 0)),))
    with pytest.raises(InputError, match="light_rgb"):
        r.expected(_white(r), light_rgb=np.zeros((2, 3)))
    with pytest.raises(InputError, match="lights"):
        Renderer(make_scene("plane", working_distance_mm=WD), model, lights=("lamp",))  # type: ignore[arg-type]


def test_projector_accepts_grey_and_rgb_frames_only(model) -> None:
    rig = make_virtual_rig("plane", model=model, rng=0)
    hp, wp = model.projector.size.shape
    rig.projector.show(np.zeros((hp, wp, 3), np.uint8))
    with pytest.raises(ShapeError):
        rig.projector.show(np.zeros((hp, wp, 4), np.uint8))
