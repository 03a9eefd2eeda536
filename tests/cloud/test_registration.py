"""Registration of scans of one object from several poses: virtual turntable scans, FPFH + RANSAC + ICP, pose graph."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.cloud.registration import (
    PairRegistration,
    RegistrationSettings,
    ScanRegistration,
    register_pair,
    register_scans,
)
from lightscan.geometry.pose import Pose
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_pointmap
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import MeshObject, Scene

RIG_SCALE = 0.25
WORKING_DISTANCE_MM = 500.0
TURN_DEG = 30.0
#: The object fills about half the camera's view (its block 126 mm long), for enough points per scan.
OBJECT_SCALE = 1.8
#: A coarser global stage for the three-scan graph (three pairs): ICP still refines to ~1 mm pairs.
GRAPH_VOXEL_MM = 4.0
#: What the issue asks of two scans 30 degrees apart.
ROTATION_TOL_DEG = 0.1
TRANSLATION_TOL_MM = 0.1
#: After registration most of the source's points have a partner on the other scan, and the
#: partners sit closer than a misaligned pair's would: nearest-point distances between two
#: samplings of one surface (spacing ~1.4 mm here) fill about half the correspondence distance,
#: while distances spread evenly over it would give an RMS of ~0.77 of it.
FITNESS_MIN = 0.5
PAIR_RMS_FRACTION_MAX = 0.5


def _object_mesh() -> tuple[np.ndarray, np.ndarray]:
    """An object without symmetries (a block, a ball on one corner, a post on another), centred at the origin."""
    import open3d as o3d

    block = o3d.geometry.TriangleMesh.create_box(70.0, 30.0, 40.0)
    block.translate((-35.0, -15.0, -20.0))
    ball = o3d.geometry.TriangleMesh.create_sphere(14.0, resolution=30)
    ball.translate((25.0, -20.0, -12.0))
    post = o3d.geometry.TriangleMesh.create_cylinder(6.0, 45.0, resolution=30)
    post.rotate(o3d.geometry.get_rotation_matrix_from_xyz((np.pi / 2, 0.0, 0.0)), center=(0, 0, 0))
    post.translate((-22.0, -30.0, 5.0))
    wedge = o3d.geometry.TriangleMesh.create_cone(16.0, 25.0, resolution=24)
    wedge.translate((5.0, 0.0, -40.0))
    mesh = block + ball + post + wedge
    return OBJECT_SCALE * np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def _turntable(angle_deg: float) -> Pose:
    """World from object on a turntable: a turn about the vertical axis (world y) through the object's centre."""
    centre = np.array([0.0, 0.0, WORKING_DISTANCE_MM])
    turn = Pose.from_rvec_tvec((0.0, np.deg2rad(angle_deg), 0.0), (0.0, 0.0, 0.0))
    # tilt the object toward the camera so its top shows too
    tilt = Pose.from_rvec_tvec((np.deg2rad(-25.0), 0.0, 0.0), (0.0, 0.0, 0.0))
    return Pose(np.eye(3), centre) @ turn @ tilt


def _scan(world_from_object: Pose, seed: int) -> np.ndarray:
    vertices, triangles = _object_mesh()
    scene = Scene((MeshObject(world_from_object.apply(vertices), triangles),))
    rig = make_virtual_rig(scene, model=scaled_rig_model(RIG_SCALE), rng=seed)
    codec = codec_from_name("phase_cue", rig.model.projector.size)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    return captures_to_pointmap(codec, stack, rig.model).points()


@pytest.fixture(scope="module")
def turntable_scans() -> tuple[list[np.ndarray], list[Pose]]:
    poses = [_turntable(a) for a in (0.0, TURN_DEG, 2 * TURN_DEG)]
    return [_scan(p, seed) for seed, p in enumerate(poses)], poses


def _errors(estimate: Pose, truth: Pose, at_mm: np.ndarray) -> tuple[float, float]:
    """Rotation error (deg) and the displacement error at the point ``at_mm`` (mm) of ``estimate`` against ``truth``."""
    diff = estimate @ truth.inverse()
    angle = float(np.rad2deg(np.linalg.norm(diff.rvec)))
    return angle, float(np.linalg.norm(diff.apply(at_mm) - at_mm))


def test_two_scans_thirty_degrees_apart(turntable_scans) -> None:
    (scan_a, scan_b, _), poses = turntable_scans
    truth = poses[0] @ poses[1].inverse()  # scan B's points into scan A's frame
    result = register_pair(scan_b, scan_a, rng=0)
    centre = scan_a.mean(axis=0)
    rot_err, trans_err = _errors(result.target_from_source, truth, centre)
    applied = float(np.rad2deg(np.linalg.norm(result.target_from_source.rvec)))
    # the translation vector itself depends on where the frame's origin is (the camera, 500 mm away)
    raw = float(np.linalg.norm(result.target_from_source.translation_mm - truth.translation_mm))
    print(
        f"two scans {TURN_DEG:g} deg apart ({len(scan_b)} and {len(scan_a)} points): turn found {applied:.4f} deg, "
        f"rotation error {rot_err:.4f} deg, translation error at the object {trans_err:.4f} mm "
        f"(of the translation vector, about the camera: {raw:.4f} mm); "
        f"fitness {result.fitness:.3f}, RMS {result.rms_mm:.4f} mm (global stage: fitness "
        f"{result.global_fitness:.3f}, RMS {result.global_rms_mm:.3f} mm)"
    )
    assert rot_err <= ROTATION_TOL_DEG
    assert trans_err <= TRANSLATION_TOL_MM
    assert result.fitness >= FITNESS_MIN and result.rms_mm <= PAIR_RMS_FRACTION_MAX * result.max_distance_mm
    assert PairRegistration.from_dict(result.to_dict()) == result


def test_three_scans_pose_graph(turntable_scans) -> None:
    scans, poses = turntable_scans
    result = register_scans(scans, RegistrationSettings(voxel_mm=GRAPH_VOXEL_MM), rng=0)
    centre = scans[0].mean(axis=0)
    assert result.world_from_scan[0] == Pose.identity()
    for i in (1, 2):
        truth = poses[0] @ poses[i].inverse()
        rot_err, trans_err = _errors(result.world_from_scan[i], truth, centre)
        print(f"scan {i}: rotation error {rot_err:.4f} deg, translation error at the object {trans_err:.4f} mm")
        assert rot_err <= ROTATION_TOL_DEG and trans_err <= TRANSLATION_TOL_MM
    edges = {(p.source, p.target) for p in result.pairs}
    assert {(1, 0), (2, 1)} <= edges
    for p in result.pairs:
        print(f"pair {p.source}->{p.target}: fitness {p.fitness:.3f}, RMS {p.rms_mm:.4f} mm")
        assert p.rms_mm <= PAIR_RMS_FRACTION_MAX * p.max_distance_mm
    assert ScanRegistration.from_dict(result.to_dict()) == result


def test_bad_inputs() -> None:
    pts = np.random.default_rng(0).normal(size=(100, 3))
    with pytest.raises(ShapeError, match="source_mm"):
        register_pair(pts[:, :2], pts)
    with pytest.raises(InputError, match="target_mm"):
        register_pair(pts, pts[:5])
    with pytest.raises(InputError, match="at least two"):
        register_scans([pts])
    with pytest.raises(InputError, match="voxel_mm"):
        RegistrationSettings(voxel_mm=0.0)
    with pytest.raises(InputError, match="unknown keys"):
        RegistrationSettings.from_dict({"voxel": 1.0})
    assert RegistrationSettings.from_dict(RegistrationSettings(voxel_mm=1.0).to_dict()) == RegistrationSettings(1.0)
