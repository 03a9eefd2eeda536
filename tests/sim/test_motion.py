"""Moving objects on the virtual rig: a velocity per object, frame k sees each object moved by v * k."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import as_rng
from lightscan.geometry.pose import Pose
from lightscan.scan.workflow import scan_virtual
from lightscan.sim import make_scene, scaled_rig_model
from lightscan.sim.devices import VirtualProjector
from lightscan.sim.motion import (
    MovingCamera,
    SceneMotion,
    make_moving_rig,
    render_moving_sequence,
    translate_object,
)
from lightscan.sim.renderer import Renderer
from lightscan.sim.scene import Box, Cylinder, MeshObject, Plane, Scene, Sphere

#: Camera focal length of the quarter-scale default rig (px): 2500 px at full scale.
FOCAL_PX = 2500.0 * 0.25
WORKING_DISTANCE_MM = 500.0


def test_per_second_is_velocity_over_frame_rate_and_round_trips() -> None:
    motion = SceneMotion.per_second({1: (0.0, 0.0, 30.0), 0: (12.0, 0.0, 0.0)}, frame_rate_hz=60.0)
    assert motion.velocity_mm_per_frame(1) == (0.0, 0.0, 0.5)
    assert motion.velocity_mm_per_frame(0) == (0.2, 0.0, 0.0)
    assert motion.velocity_mm_per_frame(5) == (0.0, 0.0, 0.0)
    assert motion.moving_objects == (0, 1)
    assert motion.speed_mm_per_frame() == pytest.approx(0.5)
    again = SceneMotion.from_dict(json.loads(json.dumps(motion.to_dict())))
    assert again == motion


@pytest.mark.parametrize(
    ("velocities", "error"),
    [
        ({-1: (1.0, 0.0, 0.0)}, InputError),
        ({0: (1.0, 0.0)}, ShapeError),
        ({0: (np.nan, 0.0, 0.0)}, InputError),
    ],
)
def test_bad_velocities_are_refused(velocities: dict, error: type) -> None:
    with pytest.raises(error):
        SceneMotion.per_frame(velocities)


def test_bad_frame_rate_and_missing_object_are_refused() -> None:
    with pytest.raises(InputError, match="frame_rate_hz"):
        SceneMotion.per_second({0: (1.0, 0.0, 0.0)}, frame_rate_hz=0.0)
    with pytest.raises(InputError, match="object 3 is not in the scene"):
        SceneMotion.per_frame({3: (1.0, 0.0, 0.0)}).scene_at(make_scene("plane"), 1)


@pytest.mark.parametrize(
    "obj",
    [
        Plane(np.array([0.0, 0.0, 500.0]), np.array([0.0, 0.0, -1.0])),
        Sphere(np.array([0.0, 0.0, 500.0]), 40.0),
        Box(np.array([50.0, 50.0, 20.0]), Pose(np.eye(3), np.array([0.0, 0.0, 500.0]))),
        Cylinder(20.0, 100.0, Pose(np.eye(3), np.array([0.0, 0.0, 500.0]))),
    ],
    ids=["plane", "sphere", "box", "cylinder"],
)
def test_translated_objects_are_hit_exactly_the_offset_further(obj: object) -> None:
    offset = np.array([0.0, 0.0, 7.5])
    moved = translate_object(obj, offset)
    origins = np.zeros((3, 3))
    dirs = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0], [0.0, -0.01, 1.0]])
    t0 = Scene((obj,)).intersect(origins, dirs).points_mm
    t1 = Scene((moved,)).intersect(origins, dirs).points_mm
    # the rays are almost parallel to the offset: the hit moves by the offset along z, up to the ray slope
    np.testing.assert_allclose(t1[:, 2] - t0[:, 2], 7.5, atol=0.01)


def test_a_translated_mesh_has_its_vertices_moved() -> None:
    verts = np.array([[-50.0, -50.0, 500.0], [50.0, -50.0, 500.0], [0.0, 50.0, 500.0]])
    moved = translate_object(MeshObject(verts, np.array([[0, 1, 2]]), albedo=0.5), (1.0, -2.0, 3.0))
    np.testing.assert_allclose(moved.vertices, verts + np.array([1.0, -2.0, 3.0]))
    assert moved.albedo == 0.5 and moved.triangles.tolist() == [[0, 1, 2]]


def test_an_object_without_translation_is_refused() -> None:
    with pytest.raises(InputError, match="translated"):
        translate_object(object(), (1.0, 0.0, 0.0))


def test_sphere_moves_in_the_image_by_v_k_f_over_z() -> None:
    """The sphere's image centroid moves ``v k f / z`` px per frame (pinhole, mild distortion near the centre)."""
    model = scaled_rig_model(0.25)
    scene = make_scene("sphere")
    motion = SceneMotion.per_frame({0: (2.0, 0.0, 0.0)})
    centroids = []
    for k in range(3):
        truth = Renderer(motion.scene_at(scene, k), model).truth
        cols = np.nonzero(truth.object_index == 0)[1]
        centroids.append(cols.mean())
    steps = np.diff(centroids)
    print(f"sphere image steps {steps} px per frame, expected {2.0 * FOCAL_PX / WORKING_DISTANCE_MM:.3f}")
    # the sphere's silhouette centroid sits slightly off the centre's projection; use the pinhole step
    np.testing.assert_allclose(steps, 2.0 * FOCAL_PX / WORKING_DISTANCE_MM, rtol=0.03)
    # the back plane stands still
    assert motion.scene_at(scene, 2).objects[1] is scene.objects[1]


def test_moving_camera_renders_frame_k_on_the_scene_at_frame_k() -> None:
    model = scaled_rig_model(0.25)
    scene = make_scene("sphere")
    motion = SceneMotion.per_frame({0: (1.5, 0.0, -1.0)})
    projector = VirtualProjector(model.projector.size)
    cam = MovingCamera(scene, motion, model, projector, rng=7)
    pattern = np.full((200, 320), 255, np.uint8)
    projector.show(pattern)
    grabs = [cam.grab() for _ in range(3)]
    gen = as_rng(7)
    expected = [Renderer(motion.scene_at(scene, k), model).render(pattern, gen) for k in range(3)]
    for got, want in zip(grabs, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    cam.restart()
    assert cam.frame == 0
    stack = render_moving_sequence(np.stack([pattern] * 3), scene, motion, model, rng=7)
    np.testing.assert_array_equal(stack, np.stack(expected))


def test_no_motion_is_the_static_render() -> None:
    model = scaled_rig_model(0.25)
    scene = make_scene("plane")
    frames = np.stack([np.full((200, 320), v, np.uint8) for v in (0, 128, 255)])
    stack = render_moving_sequence(frames, scene, SceneMotion(), model, rng=3)
    gen = as_rng(3)
    r = Renderer(scene, model)
    np.testing.assert_array_equal(stack, np.stack([r.render(f, gen) for f in frames]))


#: Static 4-step phase-shift error on the quarter-scale plane (about 0.1 mm) plus the spread of the
#: phase of a mix of positions around their mean: well inside this (mm).
MIX_TOL_MM = 0.3


def test_scan_virtual_of_a_receding_plane_reconstructs_its_mean_position(tmp_path) -> None:
    """``scan_virtual(rig=make_moving_rig(...))``: a plane receding 1 mm per frame, 4-step phase shift.

    The truth is frame 0. The four frames see the plane 0, 1, 2, 3 mm behind it; a uniform
    shift of the fringes' phase by the same amount in every frame averages out, so the decoded
    depth is the mean position, 1.5 mm behind frame 0.
    """
    model = scaled_rig_model(0.25)
    speed, n_frames = 1.0, 4
    rig = make_moving_rig(make_scene("plane"), SceneMotion.per_frame({0: (0.0, 0.0, speed)}), model=model, rng=0)
    moving = scan_virtual(tmp_path / "moving", codec="phase", rig=rig, rng=0)
    mean_shift = speed * (n_frames - 1) / 2
    print(f"median error against frame 0: {moving.stats['truth_median_error_mm']:.3f} mm, mean shift {mean_shift} mm")
    assert abs(moving.stats["truth_median_error_mm"] - mean_shift) < MIX_TOL_MM
