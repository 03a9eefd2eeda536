"""Ray casting against the scene primitives, compound objects and meshes, checked against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan.geometry.pose import Pose
from lightscan.sim.scene import (
    Box,
    Cylinder,
    MeshObject,
    Plane,
    Scene,
    Sphere,
    dumbbell,
    make_scene,
    step_block,
)

EXACT_MM = 1e-9  # analytic float64 intersections: round-off at 500 mm is ~1e-13 mm
Z_AXIS = np.array([[0.0, 0.0, 1.0]])
ORIGIN = np.zeros((1, 3))


def _random_dirs(rng: np.random.Generator, n: int, towards: np.ndarray, spread: float) -> np.ndarray:
    d = towards / np.linalg.norm(towards) + spread * rng.standard_normal((n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# -- planes -------------------------------------------------------------------------------------------------------------
def test_plane_distance_is_closed_form() -> None:
    plane = Plane((0.0, 0.0, 500.0), (0.0, 0.0, -1.0))
    d = np.array([[0.3, -0.2, 1.0]])
    d /= np.linalg.norm(d)
    t, normals = plane.intersect(ORIGIN, d)
    assert t[0] == pytest.approx(500.0 / d[0, 2], abs=EXACT_MM)
    np.testing.assert_array_equal(normals, [[0.0, 0.0, -1.0]])


def test_plane_misses_parallel_and_backward_rays() -> None:
    plane = Plane((0.0, 0.0, 500.0), (0.0, 0.0, 1.0))
    t, _ = plane.intersect(np.zeros((2, 3)), np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    assert np.all(np.isinf(t))


def test_bounded_plane_is_a_square() -> None:
    plane = Plane((0.0, 0.0, 100.0), (0.0, 0.0, -1.0), half_extent_mm=10.0)
    origins = np.array([[9.9, 9.9, 0.0], [10.1, 0.0, 0.0], [0.0, -10.1, 0.0], [-9.9, 0.0, 0.0]])
    t, _ = plane.intersect(origins, np.repeat(Z_AXIS, 4, axis=0))
    np.testing.assert_array_equal(np.isfinite(t), [True, False, False, True])


# -- spheres ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset_mm", [0.0, 10.0, 39.0])
def test_sphere_distance_is_closed_form(offset_mm: float) -> None:
    r, zc = 40.0, 500.0
    sphere = Sphere((0.0, 0.0, zc), r)
    t, normals = sphere.intersect(np.array([[offset_mm, 0.0, 0.0]]), Z_AXIS)
    expected_t = zc - np.sqrt(r * r - offset_mm**2)
    assert t[0] == pytest.approx(expected_t, abs=EXACT_MM)
    expected_n = np.array([offset_mm, 0.0, -np.sqrt(r * r - offset_mm**2)]) / r
    np.testing.assert_allclose(normals[0], expected_n, atol=1e-12)


def test_sphere_miss_and_inside() -> None:
    sphere = Sphere((0.0, 0.0, 500.0), 40.0)
    t, _ = sphere.intersect(np.array([[40.001, 0.0, 0.0]]), Z_AXIS)
    assert np.isinf(t[0])
    t, _ = sphere.intersect(np.array([[0.0, 0.0, 500.0]]), Z_AXIS)  # from the centre: exit at r
    assert t[0] == pytest.approx(40.0, abs=EXACT_MM)


def test_sphere_hits_lie_on_the_sphere() -> None:
    rng = np.random.default_rng(1)
    c, r = np.array([12.0, -7.0, 480.0]), 33.0
    dirs = _random_dirs(rng, 20_000, c, 0.05)
    hit = Scene((Sphere(c, r),)).intersect(np.zeros(3), dirs)
    assert hit.hit.sum() > 1000
    p = hit.points_mm[hit.hit]
    assert np.abs(np.linalg.norm(p - c, axis=1) - r).max() <= EXACT_MM


# -- boxes --------------------------------------------------------------------------------------------------------------
def test_box_front_face_and_normal() -> None:
    box = Box((20.0, 30.0, 10.0), Pose(np.eye(3), (0.0, 0.0, 300.0)))
    t, normals = box.intersect(np.array([[5.0, -5.0, 0.0]]), Z_AXIS)
    assert t[0] == pytest.approx(295.0, abs=EXACT_MM)
    np.testing.assert_array_equal(normals[0], [0.0, 0.0, -1.0])


def test_rotated_box_edge_distance() -> None:
    # a cube of side 20 rotated 45 deg about z: its vertical edge is 10 sqrt(2) from the centre
    pose = Pose.from_rvec_tvec((0.0, 0.0, np.pi / 4), (100.0, 0.0, 0.0))
    box = Box((20.0, 20.0, 20.0), pose)
    t, _ = box.intersect(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    assert t[0] == pytest.approx(100.0 - 10.0 * np.sqrt(2.0), abs=EXACT_MM)


def test_box_from_inside_exits() -> None:
    box = Box((20.0, 20.0, 20.0), Pose(np.eye(3), (0.0, 0.0, 0.0)))
    t, normals = box.intersect(np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]))
    assert t[0] == pytest.approx(10.0, abs=EXACT_MM)
    np.testing.assert_array_equal(normals[0], [0.0, 1.0, 0.0])


def test_box_hits_lie_on_the_box_surface() -> None:
    rng = np.random.default_rng(2)
    pose = Pose.from_rvec_tvec((0.3, -0.4, 0.2), (5.0, 3.0, 450.0))
    size = np.array([30.0, 20.0, 40.0])
    dirs = _random_dirs(rng, 20_000, pose.translation_mm, 0.05)
    hit = Scene((Box(size, pose),)).intersect(np.zeros(3), dirs)
    assert hit.hit.sum() > 1000
    local = np.abs(pose.inverse().apply(hit.points_mm[hit.hit]))
    excess = local - size / 2
    assert excess.max() <= EXACT_MM  # inside or on the box
    assert np.abs(excess.max(axis=1)).max() <= EXACT_MM  # on one face
    assert np.all(np.einsum("ij,ij->i", hit.normals[hit.hit], dirs[hit.hit]) < 0)


def test_box_parallel_ray_on_the_slab_boundary() -> None:
    box = Box((20.0, 20.0, 20.0), Pose(np.eye(3), (0.0, 0.0, 100.0)))
    t, _ = box.intersect(np.array([[10.0, 0.0, 0.0], [10.5, 0.0, 0.0]]), np.repeat(Z_AXIS, 2, axis=0))
    assert t[0] == pytest.approx(90.0, abs=EXACT_MM)
    assert np.isinf(t[1])


# -- cylinders ----------------------------------------------------------------------------------------------------------
def _x_axis_cylinder(radius: float, length: float, z: float) -> Cylinder:
    # cylinder frame z -> world x
    rot = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    return Cylinder(radius, length, Pose(rot, (0.0, 0.0, z)))


def test_cylinder_side_and_cap_distances() -> None:
    cyl = _x_axis_cylinder(5.0, 40.0, 200.0)
    t, normals = cyl.intersect(np.array([[3.0, 0.0, 0.0]]), Z_AXIS)  # side, straight across the axis
    assert t[0] == pytest.approx(195.0, abs=EXACT_MM)
    np.testing.assert_allclose(normals[0], [0.0, 0.0, -1.0], atol=1e-12)
    t, normals = cyl.intersect(np.array([[0.0, 3.0, 0.0]]), Z_AXIS)
    assert t[0] == pytest.approx(200.0 - 4.0, abs=EXACT_MM)  # sqrt(25 - 9) = 4
    np.testing.assert_allclose(normals[0], [0.0, 0.6, -0.8], atol=1e-12)
    t, normals = cyl.intersect(np.array([[-100.0, 1.0, 200.0]]), np.array([[1.0, 0.0, 0.0]]))  # along the axis
    assert t[0] == pytest.approx(80.0, abs=EXACT_MM)
    np.testing.assert_allclose(normals[0], [-1.0, 0.0, 0.0], atol=1e-12)
    t, _ = cyl.intersect(np.array([[21.0, 0.0, 0.0]]), Z_AXIS)  # beyond the cap
    assert np.isinf(t[0])


def test_cylinder_hits_lie_on_the_surface() -> None:
    rng = np.random.default_rng(3)
    pose = Pose.from_rvec_tvec((0.5, 0.2, 0.0), (0.0, 0.0, 400.0))
    cyl = Cylinder(8.0, 50.0, pose)
    dirs = _random_dirs(rng, 20_000, pose.translation_mm, 0.05)
    hit = Scene((cyl,)).intersect(np.zeros(3), dirs)
    assert hit.hit.sum() > 1000
    local = pose.inverse().apply(hit.points_mm[hit.hit])
    radial = np.hypot(local[:, 0], local[:, 1])
    on_side = np.abs(radial - 8.0) <= EXACT_MM
    on_cap = np.abs(np.abs(local[:, 2]) - 25.0) <= EXACT_MM
    assert np.all(on_side | on_cap)
    assert radial.max() <= 8.0 + EXACT_MM and np.abs(local[:, 2]).max() <= 25.0 + EXACT_MM


# -- scenes and compound objects ---------------------------------------------------------------------------------------
def test_scene_takes_the_nearest_object_and_faces_normals_to_the_ray() -> None:
    back = Plane((0.0, 0.0, 600.0), (0.0, 0.0, 1.0))  # normal pointing away from the camera
    scene = Scene((back, Sphere((0.0, 0.0, 500.0), 20.0)))
    hit = scene.intersect(np.zeros(3), np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    np.testing.assert_array_equal(hit.object_index, [1, 0, -1])
    assert hit.t_mm[0] == pytest.approx(480.0, abs=EXACT_MM)
    assert hit.normals[1, 2] == pytest.approx(-1.0)  # flipped toward the camera
    assert np.isinf(hit.t_mm[2]) and np.all(np.isnan(hit.points_mm[2])) and np.isnan(hit.albedo[2])


def test_scene_t_min_skips_near_hits() -> None:
    scene = Scene((Sphere((0.0, 0.0, 500.0), 20.0),))
    hit = scene.intersect(np.zeros(3), Z_AXIS, t_min=490.0)
    assert hit.t_mm[0] == pytest.approx(520.0, abs=EXACT_MM)


def test_scene_validates_rays() -> None:
    scene = Scene((Sphere((0.0, 0.0, 500.0), 20.0),))
    with pytest.raises(ShapeError, match="dirs"):
        scene.intersect(np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(InputError, match="non-zero"):
        scene.intersect(np.zeros(3), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"Scene\.objects"):
        Scene(())


def test_dumbbell_geometry() -> None:
    a, b, bar = dumbbell((0.0, 0.0, 500.0), 15.0, 30.0, 4.0)
    assert np.linalg.norm(b.center_mm - a.center_mm) == pytest.approx(60.0, abs=EXACT_MM)
    assert bar.length_mm == pytest.approx(60.0)
    # a ray down the middle of the gap hits the bar at its radius
    t, _ = bar.intersect(ORIGIN, Z_AXIS)
    assert t[0] == pytest.approx(496.0, abs=EXACT_MM)
    with pytest.raises(InputError, match="bar_radius_mm"):
        dumbbell((0.0, 0.0, 500.0), 5.0, 10.0, 6.0)


def test_step_block_heights() -> None:
    table_z = 520.0
    world_from_block = Pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, table_z))
    boxes = step_block(world_from_block, step_heights_mm=(5.0, 10.0, 15.0), step_width_mm=20.0, base_height_mm=10.0)
    scene = Scene(boxes)
    origins = np.array([[-20.0, 0.0, 0.0], [0.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    hit = scene.intersect(origins, np.repeat(Z_AXIS, 3, axis=0))
    np.testing.assert_allclose(hit.t_mm, table_z - 10.0 - np.array([5.0, 10.0, 15.0]), atol=EXACT_MM)


@pytest.mark.parametrize("name", ["plane", "sphere", "steps", "dumbbell", "mesh"])
def test_make_scene_builds_every_demo(name: str) -> None:
    scene = make_scene(name, working_distance_mm=500.0)
    hit = scene.intersect(np.zeros(3), Z_AXIS)
    assert hit.hit[0]
    assert 400.0 < hit.t_mm[0] < 600.0


def test_make_scene_errors() -> None:
    with pytest.raises(InputError, match="'plane'"):
        make_scene("cube", working_distance_mm=500.0)  # type: ignore[arg-type]
    with pytest.raises(MissingFileError):
        make_scene("mesh", working_distance_mm=500.0, mesh_path="/nonexistent/part.ply")


def test_primitives_validate() -> None:
    with pytest.raises(InputError, match="radius_mm"):
        Sphere((0.0, 0.0, 0.0), -1.0)
    with pytest.raises(InputError, match="albedo"):
        Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), albedo=1.5)
    with pytest.raises(InputError, match="normal"):
        Plane((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(InputError, match="size_mm"):
        Box((1.0, 0.0, 1.0))


# -- meshes -------------------------------------------------------------------------------------------------------------
def _sphere_mesh(radius: float, centre: np.ndarray):
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=30)
    mesh.translate(centre)
    mesh.compute_vertex_normals()
    return mesh


def _tessellation_error_mm(vertices: np.ndarray, triangles: np.ndarray, radius: float) -> float:
    """Largest gap between a sphere and the inscribed triangles: r - sqrt(r^2 - circumradius^2)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    la, lb, lc = np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    circum = la * lb * lc / (4 * area)
    return float(radius - np.sqrt(radius**2 - circum.max() ** 2))


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".stl"])
def test_mesh_from_file_matches_the_analytic_sphere(tmp_path, suffix: str) -> None:
    import open3d as o3d

    r, c = 30.0, np.array([5.0, -3.0, 450.0])
    path = tmp_path / f"sphere{suffix}"
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):  # OBJ: "no triangle normals"
        assert o3d.io.write_triangle_mesh(str(path), _sphere_mesh(r, c))
    mesh = MeshObject.from_file(path)
    # the facets' gap to the sphere plus the vertices' rounding in the file (OBJ text, STL float32)
    storage = float(np.abs(np.linalg.norm(mesh.vertices - c, axis=1) - r).max())
    tol = _tessellation_error_mm(mesh.vertices, mesh.triangles, r) + storage + EXACT_MM
    rng = np.random.default_rng(4)
    dirs = _random_dirs(rng, 5000, c, 0.04)
    hit_mesh = Scene((mesh,)).intersect(np.zeros(3), dirs)
    hit_true = Scene((Sphere(c, r),)).intersect(np.zeros(3), dirs)
    both = hit_mesh.hit & hit_true.hit
    cos_slant = -np.einsum("ij,ij->i", hit_true.normals, dirs)
    steep = both & (cos_slant > 0.5)
    assert steep.sum() > 1000
    # a radial gap of at most tol is at most tol / cos along the ray
    assert np.abs(hit_mesh.t_mm[steep] - hit_true.t_mm[steep]).max() <= tol / 0.5
    dist = np.linalg.norm(hit_mesh.points_mm[hit_mesh.hit] - c, axis=1)
    assert dist.max() <= r + storage + EXACT_MM and dist.min() >= r - tol
    # away from the silhouette both agree on whether there is a surface
    rim = np.abs(np.linalg.norm(np.cross(dirs, c), axis=1) - r) < 1.0
    np.testing.assert_array_equal(hit_mesh.hit[~rim], hit_true.hit[~rim])


def test_mesh_hits_are_refined_onto_the_triangle_plane() -> None:
    # one large triangle far from the origin: float32 ray casting alone would be off by ~1e-5 mm
    verts = np.array([[-100.0, -100.0, 700.0], [100.0, -100.0, 700.0], [0.0, 100.0, 710.0]])
    mesh = MeshObject(verts, [[0, 1, 2]])
    rng = np.random.default_rng(5)
    dirs = _random_dirs(rng, 2000, np.array([0.0, 0.0, 1.0]), 0.05)
    plane_n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    plane_n /= np.linalg.norm(plane_n)
    hit = Scene((mesh,)).intersect(np.zeros(3), dirs)
    assert hit.hit.sum() > 1000
    assert np.abs((hit.points_mm[hit.hit] - verts[0]) @ plane_n).max() <= EXACT_MM


def test_mesh_file_errors(tmp_path) -> None:
    with pytest.raises(MissingFileError, match="does not exist"):
        MeshObject.from_file(tmp_path / "missing.ply")
    bad_suffix = tmp_path / "part.xyz"
    bad_suffix.write_text("0 0 0\n")
    with pytest.raises(FileFormatError, match=r"\.ply"):
        MeshObject.from_file(bad_suffix)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"this is not a mesh\n")
    with pytest.raises(FileFormatError, match="no triangles"):
        MeshObject.from_file(garbage)


def test_mesh_validates_indices() -> None:
    with pytest.raises(InputError, match="indices"):
        MeshObject(np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(ShapeError):
        MeshObject(np.zeros((3, 2)), [[0, 1, 2]])
