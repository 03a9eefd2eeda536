"""The renderer's ground truth (geometry) and its photometric chain (gamma, shading, noise, saturation)."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.geometry.pose import Pose
from lightscan.sim import Box, Plane, Renderer, RenderSettings, Scene, Sphere, make_scene, scaled_rig_model

EXACT_MM = 1e-9  # analytic float64 ray casting
EXACT_PX = 1e-9
# the core's fixed-point undistortion stops once a step is below 1e-7 (normalized); it contracts by ~k r^2 ~ 0.01
# per step, so the ray through a decoded pixel misses the true point by < ~1e-9 normalized ~ 5e-7 mm at 500 mm
PROJECTOR_RAY_TOL_MM = 1e-6
FLOAT32_DN = 1e-3  # float32 image arithmetic on ~200 DN
WD = 500.0
SCALE = 0.25  # 320x256 camera, 320x200 projector


@pytest.fixture(scope="module")
def rig():
    return scaled_rig_model(SCALE)


@pytest.fixture(scope="module")
def quiet() -> RenderSettings:
    """Noise-free, unblurred: the signal is exactly the photometric model."""
    return RenderSettings(noise=False, blur_sigma_px=0.0)


def _uniform(rig, level: int) -> np.ndarray:
    return np.full(rig.projector.size.shape, level, dtype=np.uint8)


# -- geometry -----------------------------------------------------------------------------------------------------------
def test_perpendicular_plane_depth_is_exact(rig) -> None:
    truth = Renderer(make_scene("plane", working_distance_mm=WD), rig).truth
    assert truth.hit.all()
    assert np.abs(truth.depth_mm - WD).max() <= EXACT_MM
    assert truth.lit.all()  # the default rig's projector covers the whole view at the working distance


def test_plane_perpendicular_to_a_posed_camera(rig) -> None:
    from lightscan.sim import default_rig_model

    two = default_rig_model(camera_size=rig.cameras[0].size, projector_size=rig.projector.size, n_cameras=2)
    world_from_cam1 = two.cams_from_world[1].inverse()
    axis = world_from_cam1.rotation[:, 2]
    d = 430.0
    plane = Plane(world_from_cam1.translation_mm + d * axis, -axis)
    truth = Renderer(Scene((plane,)), two, camera_index=1).truth
    assert truth.hit.all()
    assert np.abs(truth.depth_mm - d).max() <= EXACT_MM


def test_sphere_points_lie_on_the_sphere(rig) -> None:
    truth = Renderer(make_scene("sphere", working_distance_mm=WD), rig).truth
    on_sphere = truth.object_index == 0
    assert on_sphere.sum() > 1000
    p = truth.points_mm[on_sphere]
    assert np.abs(np.linalg.norm(p - [0.0, 0.0, WD], axis=1) - 40.0).max() <= EXACT_MM
    # depth is the camera-frame z of the world point (camera 0 = world)
    np.testing.assert_allclose(truth.depth_mm[on_sphere], p[:, 2], atol=EXACT_MM)


@pytest.mark.parametrize("name", ["plane", "steps", "sphere"])
def test_projector_coordinates_are_consistent(rig, name: str) -> None:
    truth = Renderer(make_scene(name, working_distance_mm=WD), rig).truth
    lit = truth.lit
    uv = np.stack([truth.u_proj[lit], truth.v_proj[lit]], axis=-1)
    # re-projection of the world points
    reproj = rig.projector.project(rig.proj_from_world.apply(truth.points_mm[lit]))
    assert np.abs(reproj - uv).max() <= EXACT_PX
    # and the projector ray through (u_p, v_p) passes through the point (what triangulation relies on)
    world_from_proj = rig.proj_from_world.inverse()
    dirs = world_from_proj.apply_direction(rig.projector.pixel_rays(uv))
    offset = truth.points_mm[lit] - world_from_proj.translation_mm
    assert np.linalg.norm(np.cross(offset, dirs), axis=1).max() <= PROJECTOR_RAY_TOL_MM
    # unlit pixels carry no projector coordinate
    assert np.all(np.isnan(truth.u_proj[~lit])) and np.all(np.isnan(truth.v_proj[~lit]))


def test_truth_is_read_only(rig) -> None:
    truth = Renderer(make_scene("plane", working_distance_mm=WD), rig).truth
    with pytest.raises(ValueError, match="read-only"):
        truth.depth_mm[0, 0] = 1.0


# -- shadows ------------------------------------------------------------------------------------------------------------
BOX_HALF_MM = 15.0
BOX_FRONT_MM, BOX_BACK_MM, PLANE_MM = 460.0, 480.0, 520.0


@pytest.fixture(scope="module")
def box_scene() -> Scene:
    box = Box((2 * BOX_HALF_MM, 2 * BOX_HALF_MM, BOX_BACK_MM - BOX_FRONT_MM), Pose(np.eye(3), (0.0, 0.0, 470.0)), 0.7)
    return Scene((box, Plane((0.0, 0.0, PLANE_MM), (0.0, 0.0, -1.0), albedo=0.8)))


def test_box_casts_its_shadow_away_from_the_projector(rig, box_scene) -> None:
    truth = Renderer(box_scene, rig).truth
    proj_x = rig.proj_from_world.inverse().translation_mm[0]
    assert proj_x > 0  # the projector is on the camera's +x side
    shadow = truth.shadow
    assert shadow.sum() > 100
    assert np.all(truth.object_index[shadow] == 1)  # on the back plane (the box's visible faces are lit)
    x = truth.points_mm[shadow][:, 0]
    assert x.max() < -BOX_HALF_MM  # on the side away from the projector
    # closed form in the plane y = 0: the far edge is the shadow of the box's front-left edge; the near edge is
    # where the box hides the plane from the camera
    far_edge = proj_x + (-BOX_HALF_MM - proj_x) * PLANE_MM / BOX_FRONT_MM
    near_edge = -BOX_HALF_MM * PLANE_MM / BOX_FRONT_MM
    row = np.abs(truth.points_mm[..., 1]) < 1.0
    x_row = truth.points_mm[shadow & row][:, 0]
    pixel_mm = PLANE_MM / rig.cameras[0].fx
    assert x_row.min() == pytest.approx(far_edge, abs=1.5 * pixel_mm)
    assert x_row.max() == pytest.approx(near_edge, abs=1.5 * pixel_mm)


def test_shadowed_pixels_receive_only_ambient(rig, box_scene, quiet) -> None:
    renderer = Renderer(box_scene, rig, settings=quiet)
    shadow = renderer.truth.shadow
    white = renderer.expected(_uniform(rig, 255))
    black = renderer.expected(_uniform(rig, 0))
    ambient_dn = quiet.exposure * quiet.ambient * 0.8
    np.testing.assert_allclose(white[shadow], ambient_dn, atol=FLOAT32_DN)
    np.testing.assert_array_equal(white[shadow], black[shadow])
    assert np.all(white[renderer.truth.lit] > black[renderer.truth.lit] + 100)
    image = renderer.render(_uniform(rig, 255))
    assert np.all(image[shadow] == round(ambient_dn))


# -- photometry ---------------------------------------------------------------------------------------------------------
def test_lambert_shading_at_the_view_centre(rig, quiet) -> None:
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=quiet)
    truth = renderer.truth
    v, u = 128, 160
    p = truth.points_mm[v, u]
    to_proj = rig.proj_from_world.inverse().translation_mm - p
    cos = np.dot(to_proj, [0.0, 0.0, -1.0]) / np.linalg.norm(to_proj)  # the plane faces the rig: normal -z
    expected = quiet.exposure * 0.9 * (cos + quiet.ambient)
    assert renderer.expected(_uniform(rig, 255))[v, u] == pytest.approx(expected, abs=FLOAT32_DN)
    flat = Renderer(
        make_scene("plane", working_distance_mm=WD),
        rig,
        settings=RenderSettings(noise=False, blur_sigma_px=0.0, shading="flat"),
    )
    assert flat.expected(_uniform(rig, 255))[v, u] == pytest.approx(
        quiet.exposure * 0.9 * (1 + quiet.ambient), abs=FLOAT32_DN
    )


def test_bilinear_sampling_of_a_ramp_with_gamma(rig) -> None:
    gamma = 2.2
    settings = RenderSettings(
        noise=False, blur_sigma_px=0.0, projector_gamma=gamma, projector_black_level=0.0, ambient=0.0, shading="flat"
    )
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=settings)
    wp = rig.projector.size.width
    ramp = np.round(np.arange(wp) * 255.0 / (wp - 1)).astype(np.uint8)
    pattern = np.broadcast_to(ramp, rig.projector.size.shape).copy()
    image = renderer.expected(pattern)
    truth = renderer.truth
    light = (ramp / 255.0) ** gamma
    expected = settings.exposure * 0.9 * np.interp(truth.u_proj, np.arange(wp), light)
    np.testing.assert_allclose(image, expected, atol=FLOAT32_DN)


@pytest.mark.parametrize("gamma", [1.0, 2.2])
def test_uniform_levels_follow_the_power_law(rig, gamma: float) -> None:
    settings = RenderSettings(
        noise=False, blur_sigma_px=0.0, projector_gamma=gamma, projector_black_level=0.0, ambient=0.0
    )
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=settings)
    white = renderer.expected(_uniform(rig, 255))
    for level in (16, 64, 128, 200):
        ratio = renderer.expected(_uniform(rig, level)) / white
        np.testing.assert_allclose(ratio, (level / 255.0) ** gamma, rtol=1e-5)


def test_black_level_and_ambient_offsets(rig, quiet) -> None:
    renderer = Renderer(
        make_scene("plane", working_distance_mm=WD),
        rig,
        settings=RenderSettings(noise=False, blur_sigma_px=0.0, shading="flat"),
    )
    black = renderer.expected(_uniform(rig, 0))
    s = renderer.settings
    np.testing.assert_allclose(black, s.exposure * 0.9 * (s.projector_black_level + s.ambient), atol=FLOAT32_DN)


def test_noise_matches_shot_read_and_quantization(rig) -> None:
    settings = RenderSettings()
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=settings)
    pattern = _uniform(rig, 128)
    mean_dn = renderer.expected(pattern)
    rng = np.random.default_rng(7)
    n_frames = 120
    stack = np.stack([renderer.render(pattern, rng) for _ in range(n_frames)]).astype(np.float64)
    predicted_var = mean_dn / settings.electrons_per_dn + settings.read_noise_dn**2 + 1.0 / 12.0
    measured_var = stack.var(axis=0, ddof=1)
    ratio = np.sqrt(measured_var.mean() / predicted_var.mean())
    assert ratio == pytest.approx(1.0, abs=0.10)
    # rounding is unbiased: the mean over frames and pixels matches the signal
    assert stack.mean() == pytest.approx(float(mean_dn.mean()), abs=0.02)


def test_saturation_clips_at_full_scale(rig) -> None:
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=RenderSettings(exposure=400.0))
    image = renderer.render(_uniform(rig, 255), rng=0)
    assert image.dtype == np.uint8 and image.max() == 255
    assert np.all(image == 255)
    deep = Renderer(
        make_scene("plane", working_distance_mm=WD), rig, settings=RenderSettings(bit_depth=12, exposure=5000.0)
    )
    image = deep.render(_uniform(rig, 255), rng=0)
    assert image.dtype == np.uint16 and image.max() == 4095


def test_rng_reproducibility(rig) -> None:
    renderer = Renderer(make_scene("sphere", working_distance_mm=WD), rig)
    pattern = _uniform(rig, 150)
    a = renderer.render(pattern, np.random.default_rng(3))
    b = renderer.render(pattern, np.random.default_rng(3))
    c = renderer.render(pattern, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    np.testing.assert_array_equal(renderer.render(pattern, 11), renderer.render(pattern, 11))


def test_colour_pattern_seen_by_a_mono_camera(rig, quiet) -> None:
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig, settings=quiet)
    grey = _uniform(rig, 180)
    rgb = np.repeat(grey[..., None], 3, axis=2)
    np.testing.assert_allclose(renderer.expected(rgb), renderer.expected(grey), atol=FLOAT32_DN)
    red = np.zeros_like(rgb)
    red[..., 0] = 255
    assert renderer.expected(red).mean() < renderer.expected(_uniform(rig, 255)).mean() / 2


def test_blur_preserves_a_uniform_field(rig) -> None:
    sharp = Renderer(
        make_scene("plane", working_distance_mm=WD),
        rig,
        settings=RenderSettings(noise=False, blur_sigma_px=0.0, shading="flat"),
    )
    blurred = Renderer(
        make_scene("plane", working_distance_mm=WD),
        rig,
        settings=RenderSettings(noise=False, blur_sigma_px=1.5, shading="flat"),
    )
    np.testing.assert_allclose(
        blurred.expected(_uniform(rig, 100)), sharp.expected(_uniform(rig, 100)), atol=FLOAT32_DN
    )
    stripes = np.zeros(rig.projector.size.shape, np.uint8)
    stripes[:, ::8] = 255
    assert blurred.expected(stripes).std() < sharp.expected(stripes).std()


def test_pattern_validation(rig) -> None:
    renderer = Renderer(make_scene("plane", working_distance_mm=WD), rig)
    with pytest.raises(ShapeError, match=r"\(200, 320\)"):
        renderer.render(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        renderer.render(np.zeros(rig.projector.size.shape, np.float32))
    with pytest.raises(InputError, match="camera_index"):
        Renderer(make_scene("plane", working_distance_mm=WD), rig, camera_index=1)


def test_sphere_in_front_of_nothing_leaves_background_black(rig, quiet) -> None:
    renderer = Renderer(Scene((Sphere((0.0, 0.0, WD), 30.0),)), rig, settings=quiet)
    truth = renderer.truth
    assert 0 < truth.hit.mean() < 1
    assert np.all(np.isnan(truth.depth_mm[~truth.hit]))
    assert np.all(renderer.expected(_uniform(rig, 255))[~truth.hit] == 0)


# -- settings -----------------------------------------------------------------------------------------------------------
def test_settings_validation_and_round_trip() -> None:
    s = RenderSettings(bit_depth=10, projector_gamma=2.2, falloff_reference_mm=500.0)
    assert RenderSettings.from_dict(s.to_dict()) == s
    assert s.max_dn == 1023 and s.dtype == np.uint16
    with pytest.raises(InputError, match="bit_depth"):
        RenderSettings(bit_depth=0)
    with pytest.raises(InputError, match="'lambert', 'flat'"):
        RenderSettings(shading="phong")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="ambient"):
        RenderSettings(ambient=-0.1)
    with pytest.raises(InputError, match="unknown keys"):
        RenderSettings.from_dict({"gain": 2})


def test_inverse_square_falloff(rig) -> None:
    base = RenderSettings(noise=False, blur_sigma_px=0.0, shading="flat")
    near = Renderer(make_scene("plane", working_distance_mm=400.0), rig, settings=base)
    fall = Renderer(
        make_scene("plane", working_distance_mm=400.0),
        rig,
        settings=RenderSettings(
            noise=False, blur_sigma_px=0.0, shading="flat", ambient=0.0, falloff_reference_mm=500.0
        ),
    )
    truth = fall.truth
    dist = np.linalg.norm(truth.points_mm - rig.proj_from_world.inverse().translation_mm, axis=-1)
    ambient = base.exposure * base.ambient * 0.9
    np.testing.assert_allclose(
        fall.expected(_uniform(rig, 255)),
        (near.expected(_uniform(rig, 255)) - ambient) * (500.0 / dist) ** 2,
        rtol=1e-5,
    )
