"""The measuring volume and the VDI/VDE 2634-2 artefacts placed in it.

- the volume's 8 corners project inside camera 0's and the projector's images (a box is inside
  the two convex fields exactly when its corners are), and it is the largest such box (growing
  it 1 % puts a corner outside);
- the artefacts have the guideline's proportions of L0 and every pose lies inside the volume;
- positions: spheres at the centre, near and far and all 8 corners; dumbbells along the 4 space
  diagonals + 3; plates facing the camera at 3 depths + 3 tilted;
- every pose is seen and lit on a small rig (ground truth of the renderer).
"""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError
from lightscan.geometry.pose import Pose
from lightscan.sim.artefacts import (
    ArtefactPose,
    Artefacts,
    MeasuringVolume,
    acceptance_poses,
    measuring_volume,
)
from lightscan.sim.default_rig import default_rig_model, scaled_rig_model
from lightscan.sim.parts import bench_rig_model
from lightscan.sim.renderer import Renderer
from lightscan.sim.scene import Box, Cylinder, Sphere

#: Growing the volume by this factor must put a corner out of view (it is the largest box).
GROWTH = 1.01
#: Least fraction of a sphere cap's or a plate face's camera pixels that the projector lights.
MIN_LIT_FRACTION = 0.75
#: Least camera pixels on each artefact element at scale 0.125 (160x128 camera).
MIN_PIXELS = 100


@pytest.fixture(scope="module")
def volume() -> MeasuringVolume:
    return measuring_volume(default_rig_model())


@pytest.fixture(scope="module")
def poses(volume):
    return acceptance_poses(volume)


def _seen(model, points_world: np.ndarray, margin_frac: float = 0.0) -> np.ndarray:
    cam, proj = model.cameras[0], model.projector
    ok = np.ones(len(points_world), bool)
    for device, pose in ((cam, model.cams_from_world[0]), (proj, model.proj_from_world)):
        uv = device.project(pose.apply(points_world))
        m = margin_frac * device.size.width
        ok &= (
            (uv[:, 0] >= m - 0.5)
            & (uv[:, 0] <= device.size.width - 0.5 - m)
            & (uv[:, 1] >= m - 0.5)
            & (uv[:, 1] <= device.size.height - 0.5 - m)
        )
    return ok


def test_volume_corners_seen_and_box_is_largest(volume) -> None:
    model = default_rig_model()
    assert np.all(_seen(model, volume.corners_mm()))
    assert volume.near_mm == pytest.approx(450.0) and volume.far_mm == pytest.approx(550.0)
    c = volume.centre_cam
    half = 0.5 * volume.size_mm[:2] * GROWTH
    bigger = MeasuringVolume(
        volume.near_mm, volume.far_mm, (c[0] - half[0], c[0] + half[0]), (c[1] - half[1], c[1] + half[1])
    )
    assert not np.all(_seen(model, bigger.corners_mm(), 0.02))
    assert volume.diagonal_mm == pytest.approx(float(np.linalg.norm(volume.size_mm)))
    # the same geometry at any resolution: the same volume
    assert measuring_volume(scaled_rig_model(0.25)).diagonal_mm == pytest.approx(volume.diagonal_mm, rel=1e-3)


def test_volume_round_trip_and_errors(volume) -> None:
    again = MeasuringVolume.from_dict(volume.to_dict())
    assert again.to_dict() == volume.to_dict()
    with pytest.raises(InputError, match="far_mm"):
        MeasuringVolume(500.0, 400.0, (-1.0, 1.0), (-1.0, 1.0))
    with pytest.raises(InputError, match="x_mm"):
        MeasuringVolume(400.0, 500.0, (1.0, -1.0), (-1.0, 1.0))
    with pytest.raises(FileFormatError, match="MeasuringVolume"):
        MeasuringVolume.from_dict({"near_mm": 1.0})
    with pytest.raises(InputError, match="far_mm"):
        measuring_volume(default_rig_model(), near_mm=500.0, far_mm=450.0)
    with pytest.raises(InputError, match="model"):
        measuring_volume("rig")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="seen by camera and projector"):
        measuring_volume(default_rig_model(), near_mm=10.0, far_mm=20.0)  # in front of the projector's field
    deep = measuring_volume(default_rig_model(), near_mm=400.0, far_mm=700.0)
    assert deep.size_mm[2] == pytest.approx(300.0) and np.all(_seen(default_rig_model(), deep.corners_mm()))


def test_artefact_proportions(volume) -> None:
    art = Artefacts.for_volume(volume)
    l0 = volume.diagonal_mm
    assert 0.10 * l0 <= art.sphere_diameter_mm <= 0.20 * l0
    assert 0.10 * l0 <= art.dumbbell_diameter_mm <= 0.20 * l0
    assert art.dumbbell_distance_mm >= 0.30 * l0
    assert art.plane_length_mm >= 0.5 * l0 and art.plane_width_mm >= 50.0
    assert art.check_guideline(volume) == []
    small = Artefacts(**{**art.to_dict(), "sphere_diameter_mm": 0.05 * l0})
    assert any("sphere diameter" in p for p in small.check_guideline(volume))
    assert Artefacts.from_dict(art.to_dict()) == art
    with pytest.raises(InputError, match="dumbbell_bar_radius_mm"):
        Artefacts(**{**art.to_dict(), "dumbbell_bar_radius_mm": art.dumbbell_diameter_mm})
    with pytest.raises(InputError, match="plane_width_mm"):
        Artefacts(**{**art.to_dict(), "plane_width_mm": 2 * art.plane_length_mm})


def test_poses_inside_volume_with_prescribed_positions(volume, poses) -> None:
    kinds = [p.kind for p in poses]
    assert (kinds.count("sphere"), kinds.count("dumbbell"), kinds.count("plane")) == (11, 7, 6)
    to_cam = volume.world_from_cam.inverse()
    size = volume.size_mm
    spheres = [p for p in poses if p.kind == "sphere"]
    centres = to_cam.apply(np.vstack([p.centres_mm for p in spheres]))
    r = spheres[0].radius_mm
    lo = np.array([volume.x_mm[0], volume.y_mm[0], volume.near_mm])
    hi = np.array([volume.x_mm[1], volume.y_mm[1], volume.far_mm])
    assert np.all(centres - r >= lo) and np.all(centres + r <= hi)
    # the 8 corners: every sign combination about the centre, each within 2 radii of its corner
    rel = centres - volume.centre_cam
    corners = {tuple(np.sign(x).astype(int)) for x in rel if np.all(np.abs(x) > 1.0)}
    assert len(corners) == 8
    corner_dist = [np.min(np.linalg.norm(volume.corners_cam() - c, axis=1)) for c in centres[3:]]
    assert max(corner_dist) <= 2 * np.sqrt(3) * r
    # near and far: the depth range is spanned
    assert centres[:, 2].min() - r <= volume.near_mm + 0.02 * volume.diagonal_mm
    assert centres[:, 2].max() + r >= volume.far_mm - 0.02 * volume.diagonal_mm

    dumbbells = [p for p in poses if p.kind == "dumbbell"]
    diagonals = [c - volume.corners_cam()[0] for c in volume.corners_cam()[1:]]
    space_diagonals = [
        d / np.linalg.norm(d) for d in (volume.corners_cam()[7 - i] - volume.corners_cam()[i] for i in range(4))
    ]
    assert diagonals  # the corner table is complete
    axes = [to_cam.apply_direction(p.centres_mm[1] - p.centres_mm[0]) for p in dumbbells]
    axes = [a / np.linalg.norm(a) for a in axes]
    for d in space_diagonals:
        assert any(abs(a @ d) > 1 - 1e-9 for a in axes), d
    for p in dumbbells:
        assert np.linalg.norm(p.centres_mm[1] - p.centres_mm[0]) == pytest.approx(p.distance_mm)
        assert np.all(volume.contains(p.centres_mm))

    plates = [p for p in poses if p.kind == "plane"]
    facing = [p for p in plates if abs(p.plane_normal[2]) > 1 - 1e-12]
    assert len(facing) == 3 and len({round(p.plane_point_mm[2], 3) for p in facing}) == 3
    tilted = [p for p in plates if abs(p.plane_normal[2]) < np.cos(np.deg2rad(20.0))]
    assert len(tilted) == 3
    for p in plates:
        box = p.scene.objects[0]
        assert isinstance(box, Box)
        signs = np.array([[(i >> 2 & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i & 1) * 2 - 1] for i in range(8)], float)
        assert np.all(volume.contains(box.world_from_box.apply(0.5 * signs * box.size_mm)))
        # the front face is the plane: its centre lies on the box's +z face
        front = box.world_from_box.apply(np.array([0.0, 0.0, 0.5 * box.size_mm[2]]))
        assert np.allclose(front, p.plane_point_mm)
        assert p.plane_size_mm[0] >= 0.5 * volume.diagonal_mm
    assert size[2] == pytest.approx(100.0)


def test_each_scene_holds_only_its_artefact(poses) -> None:
    for p in poses:
        types = sorted(type(o).__name__ for o in p.scene.objects)
        expected = {"sphere": ["Sphere"], "dumbbell": ["Cylinder", "Sphere", "Sphere"], "plane": ["Box"]}[p.kind]
        assert types == expected, p.label
    d = next(p for p in poses if p.kind == "dumbbell")
    spheres = [o for o in d.scene.objects if isinstance(o, Sphere)]
    bar = next(o for o in d.scene.objects if isinstance(o, Cylinder))
    assert np.allclose([s.center_mm for s in spheres], d.centres_mm)
    assert bar.radius_mm == pytest.approx(d.bar_radius_mm)


def test_every_pose_is_seen_and_lit() -> None:
    model = scaled_rig_model(0.125)
    for p in acceptance_poses(measuring_volume(model)):
        truth = Renderer(p.scene, model).truth
        for k, obj in enumerate(p.scene.objects):
            if isinstance(obj, Cylinder):
                continue
            mine = truth.object_index == k
            assert mine.sum() >= MIN_PIXELS, (p.label, k, int(mine.sum()))
            assert (truth.lit & mine).sum() / mine.sum() >= MIN_LIT_FRACTION, p.label


def test_pose_round_trip(poses) -> None:
    model = scaled_rig_model(0.125)
    for p in poses:
        again = ArtefactPose.from_dict(p.to_dict())
        d1, d2 = p.to_dict(), again.to_dict()
        assert d1.keys() == d2.keys(), p.label
        for key, value in d1.items():
            if isinstance(value, str):
                assert d2[key] == value
            else:
                assert np.allclose(d2[key], value, rtol=0, atol=1e-9), (p.label, key)
        # the rebuilt scene renders the same geometry
        a, b = Renderer(p.scene, model).truth, Renderer(again.scene, model).truth
        assert np.array_equal(a.object_index, b.object_index), p.label
        assert np.allclose(a.depth_mm[a.hit], b.depth_mm[b.hit], atol=1e-9), p.label
    with pytest.raises(FileFormatError, match="ArtefactPose"):
        ArtefactPose.from_dict({"kind": "sphere", "label": "x"})
    with pytest.raises(FileFormatError, match="kind"):
        ArtefactPose.from_dict({**poses[0].to_dict(), "kind": "cube"})


def test_small_volume_gets_a_narrower_plate_reported() -> None:
    """A bench rig's 67 x 53 x 30 mm volume has no room for a 50 mm wide plate along its diagonals."""
    small = measuring_volume(bench_rig_model(0.125))
    art = Artefacts.for_volume(small)
    assert art.plane_width_mm == pytest.approx(0.2 * small.diagonal_mm)
    assert any("plane width" in p for p in art.check_guideline(small))
    kinds = [p.kind for p in acceptance_poses(small, art)]
    assert kinds.count("plane") == 6


def test_pose_errors(volume) -> None:
    art = Artefacts.for_volume(volume)
    with pytest.raises(InputError, match="sphere"):
        acceptance_poses(volume, Artefacts(**{**art.to_dict(), "sphere_diameter_mm": 150.0}))
    with pytest.raises(InputError, match="dumbbell"):
        acceptance_poses(volume, Artefacts(**{**art.to_dict(), "dumbbell_distance_mm": 400.0}))
    with pytest.raises(InputError, match="plate"):
        acceptance_poses(volume, Artefacts(**{**art.to_dict(), "plane_length_mm": 400.0}))
    with pytest.raises(InputError, match="volume"):
        acceptance_poses("volume")  # type: ignore[arg-type]
    shifted = MeasuringVolume(
        volume.near_mm, volume.far_mm, volume.x_mm, volume.y_mm, Pose.from_rvec_tvec((0.0, 0.1, 0.0), (5.0, 0.0, 0.0))
    )
    for p in acceptance_poses(shifted):
        if p.kind != "plane":
            assert np.all(shifted.contains(p.centres_mm)), p.label
