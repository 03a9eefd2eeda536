"""Meshing: the virtual sphere's radius from the mesh, the real skull in one piece, settings and reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.cloud.filters import clean_cloud
from lightscan.cloud.io import MeshData, PointCloudData, read_ply
from lightscan.cloud.mesh import MeshReport, MeshSettings, mesh_cloud, mesh_report, mesh_to_open3d
from lightscan.measure.fit import fit_sphere

#: The issue's requirement: the radius fitted to the mesh vertices within 0.5 % of the truth (Poisson).
MAX_RADIUS_REL_ERROR = 0.005
#: Ball pivoting's vertices are the points its balls touched. With noise (0.75 mm RMS here) above the
#: 1 mm spacing the balls roll on the outer envelope: facing the camera they keep half the points,
#: 0.4 mm outside the sphere on average, at the rim nearly all. The fitted radius comes out 0.65 %
#: short and the centre 0.7 mm nearer the camera on this rig, so ball pivoting is held to 1 %.
MAX_RADIUS_REL_ERROR_BALL_PIVOTING = 0.01
#: Points farther than this from the sphere's centre are the back plane, not the sphere (mm): the
#: plane is 60 mm behind the centre, the Gray-code noise of the half-size rig ~1 mm.
SPHERE_CROP_MM = 48.0
#: Skull: the white frame's grey level above which a pixel lit the object (the table and the
#: background stay below it; 8-bit camera, the skull is 80..120).
SKULL_GREY_MIN = 40
#: Skull cloud preparation: about the point spacing at 400 mm (0.25 mm px) x 4, and the usual outlier test.
SKULL_VOXEL_MM = 1.0
SKULL_OUTLIER_STD = 2.0
#: "One main component": the largest holds at least this share of the triangles before any is dropped.
MIN_MAIN_COMPONENT_FRACTION = 0.95


@pytest.fixture(scope="module")
def sphere_scan(tmp_path_factory: pytest.TempPathFactory) -> tuple[PointCloudData, np.ndarray, float]:
    from lightscan.scan.workflow import scan_virtual
    from lightscan.sim import make_virtual_rig, scaled_rig_model

    rig = make_virtual_rig("sphere", model=scaled_rig_model(0.5), rng=0)
    sphere = rig.scene.objects[0]
    folder = tmp_path_factory.mktemp("sphere") / "scan"
    scan_virtual(folder, rig=rig, rng=0)
    cloud = read_ply(folder / "cloud.ply")
    near = np.linalg.norm(cloud.points_mm - sphere.center_mm, axis=1) < SPHERE_CROP_MM
    return PointCloudData(cloud.points_mm[near], frame=cloud.frame), sphere.center_mm, float(sphere.radius_mm)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["poisson", "ball_pivoting"])
def test_sphere_mesh_radius_within_half_a_percent(sphere_scan, method: str) -> None:
    cloud, centre, radius = sphere_scan
    mesh = mesh_cloud(cloud, MeshSettings(method=method, voxel_mm=1.0, poisson_depth=8))
    fit = fit_sphere(mesh.vertices_mm)
    rel = abs(fit.radius_mm - radius) / radius
    print(f"{method}: {mesh.n_triangles} triangles, radius {fit.radius_mm:.4f} mm (truth {radius}), rel {rel:.2e}")
    bound = MAX_RADIUS_REL_ERROR if method == "poisson" else MAX_RADIUS_REL_ERROR_BALL_PIVOTING
    assert rel <= bound
    if method == "poisson":  # ball pivoting's short radius comes with a centre 0.7 mm nearer the camera
        assert np.linalg.norm(fit.centre_mm - centre) <= MAX_RADIUS_REL_ERROR * radius
    # Normals face the camera at the origin: toward it from the front of the sphere.
    to_camera = -mesh.vertices_mm / np.linalg.norm(mesh.vertices_mm, axis=1, keepdims=True)
    assert np.mean(np.einsum("ij,ij->i", mesh.normals, to_camera) > 0) > 0.95
    rep = mesh_report(mesh)
    assert rep.largest_component_fraction >= MIN_MAIN_COMPONENT_FRACTION
    assert not rep.self_intersecting


def _hemisphere(n: int = 40, radius: float = 20.0) -> PointCloudData:
    """A cap of a sphere seen from the origin, points on a regular (theta, phi) grid, grey colours."""
    theta, phi = np.meshgrid(np.linspace(0, 0.45 * np.pi, n), np.linspace(0, 2 * np.pi, 2 * n, endpoint=False))
    pts = np.column_stack(
        [radius * np.sin(theta).ravel() * np.cos(phi).ravel(), radius * np.sin(theta).ravel() * np.sin(phi).ravel(),
         300.0 - radius * np.cos(theta).ravel()]
    )  # fmt: skip
    pts = np.unique(np.round(pts, 9), axis=0)
    grey = np.clip(pts[:, :1] * 4 + 128, 0, 255).astype(np.uint8)
    return PointCloudData(pts, colors=np.repeat(grey, 3, axis=1))


def test_colours_are_kept_and_follow_the_points() -> None:
    cloud = _hemisphere()
    for method in ("ball_pivoting", "poisson"):
        mesh = mesh_cloud(cloud, MeshSettings(method=method, voxel_mm=1.0, poisson_depth=8))
        assert mesh.colors is not None and mesh.colors.dtype == np.uint8
        from scipy.spatial import cKDTree

        _, idx = cKDTree(cloud.points_mm).query(mesh.vertices_mm)
        # A vertex's grey is its nearest point's grey (the ramp is 4 grey levels per mm).
        assert np.median(np.abs(mesh.colors[:, 0].astype(int) - cloud.colors[idx, 0].astype(int))) <= 4
    assert mesh_cloud(PointCloudData(cloud.points_mm)).colors is None


def test_hole_filling_and_largest_component() -> None:
    cloud = _hemisphere()
    # Cut a round hole (radius 3 mm) in the cap and add a small far-away island.
    hole = np.linalg.norm(cloud.points_mm[:, :2] - [8.0, 0.0], axis=1) < 3.0
    island = np.array([[100.0, 100.0, 300.0]]) + np.random.default_rng(2).uniform(0, 3, (30, 3)) * [1, 1, 0]
    pts = np.concatenate([cloud.points_mm[~hole], island])
    holed = PointCloudData(pts)
    plain = mesh_report(mesh_cloud(holed, MeshSettings(method="ball_pivoting")))
    filled_mesh = mesh_cloud(holed, MeshSettings(method="ball_pivoting", fill_holes_mm=5.0))
    filled = mesh_report(filled_mesh)
    coloured = PointCloudData(cloud.points_mm[~hole], colors=cloud.colors[~hole])
    assert mesh_cloud(coloured, MeshSettings(method="ball_pivoting", fill_holes_mm=5.0)).colors is not None
    largest = mesh_report(mesh_cloud(holed, MeshSettings(method="ball_pivoting", keep_largest_component=True)))
    assert plain.n_components >= 2
    assert filled.boundary_edges < plain.boundary_edges
    assert largest.n_components == 1
    assert largest.largest_component_fraction == 1.0


def test_self_intersection_found_and_agrees_with_open3d() -> None:
    # Two 20 x 20 mm grids crossing at right angles.
    u, v = np.meshgrid(np.linspace(-10, 10, 21), np.linspace(-10, 10, 21))
    idx = np.arange(u.size).reshape(u.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tri = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    flat = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    upright = np.column_stack([u.ravel(), np.zeros(u.size) + 0.05, v.ravel()])
    one = MeshData(flat, tri)
    crossed = MeshData(np.concatenate([flat, upright]), np.concatenate([tri, tri + u.size]))
    assert not mesh_report(one).self_intersecting
    rep = mesh_report(crossed)
    assert rep.self_intersecting == bool(mesh_to_open3d(crossed).is_self_intersecting()) is True
    assert rep.n_components == 2 and rep.non_manifold_edges == 0
    assert rep.area_mm2 == pytest.approx(2 * 400.0)
    assert mesh_report(one).boundary_edges == 4 * 20
    # One triangle far larger than the grid's, through it: still found, in few blocks.
    big = np.array([[-500.0, 0.05, -500.0], [500.0, 0.05, -500.0], [0.0, 0.05, 500.0]])
    pierced = MeshData(np.concatenate([flat, big]), np.concatenate([tri, [[u.size, u.size + 1, u.size + 2]]]))
    assert mesh_report(pierced).self_intersecting


def test_settings_and_report_round_trip_and_validation() -> None:
    s = MeshSettings(method="ball_pivoting", voxel_mm=0.5, ball_radii=(3.0, 1.5), fill_holes_mm=2.0)
    assert s.ball_radii == (1.5, 3.0)
    assert MeshSettings.from_dict(s.to_dict()) == s
    rep = mesh_report(mesh_cloud(_hemisphere(20)))
    assert MeshReport.from_dict(rep.to_dict()) == rep
    with pytest.raises(InputError, match=r"MeshSettings\.method.*'poisson', 'ball_pivoting'"):
        MeshSettings(method="marching")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="poisson_depth"):
        MeshSettings(poisson_depth=20)
    with pytest.raises(InputError, match="version"):
        MeshSettings.from_dict({**s.to_dict(), "version": 99})
    with pytest.raises(InputError, match="at least 10 points"):
        mesh_cloud(PointCloudData(np.zeros((5, 3)) + np.arange(5)[:, None]))


@pytest.mark.realdata
@pytest.mark.slow
def test_skull_meshes_into_one_main_component_without_self_intersections(slstudio_dir: Path) -> None:
    from lightscan._core.images import read_image_stack
    from lightscan.calibrate.rig_file import load_rig_calibration
    from lightscan.geometry.triangulate import triangulate
    from lightscan.patterns.registry import codec_from_name, slstudio_gray_params

    calib = load_rig_calibration(slstudio_dir / "calibration" / "calibration.xml")
    size = calib.model.projector.size
    codec = codec_from_name("gray", size, **dict(slstudio_gray_params(size)))
    stack, _ = read_image_stack(slstudio_dir / "skull_gray", expected_count=codec.n_frames)
    pmap = triangulate(codec.decode(stack), calib.model, 0)
    grey = stack[0][pmap.valid]
    lit = grey > SKULL_GREY_MIN
    cloud = PointCloudData(pmap.points()[lit], colors=np.repeat(grey[lit, None], 3, axis=1).astype(np.uint8))
    cleaned, _ = clean_cloud(cloud, voxel_mm=SKULL_VOXEL_MM, std_ratio=SKULL_OUTLIER_STD)
    mesh = mesh_cloud(cleaned, MeshSettings(method="ball_pivoting"))
    rep = mesh_report(mesh)
    print(f"skull: {cleaned.count} points -> {rep}")
    assert rep.largest_component_fraction >= MIN_MAIN_COMPONENT_FRACTION
    assert not rep.self_intersecting
    assert rep.non_manifold_edges == 0
    main = mesh_report(mesh_cloud(cleaned, MeshSettings(method="ball_pivoting", keep_largest_component=True)))
    assert main.n_components == 1 and not main.self_intersecting
    assert mesh.colors is not None
