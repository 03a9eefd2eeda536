"""Scanning with two cameras sharing one projector on the virtual rig.

Each camera is decoded and triangulated on its own; the fused cloud is the
concatenation of their valid points in the world frame (camera 0's frame).
Tolerances come from the Gray-code quantization of the decoded projector column, as
in test_virtual_accuracy.py: the decoded column is the centre of the projector
column the surface point falls in, an error uniform over one projector pixel.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan.geometry.triangulate import triangulate
from lightscan.scan.folder import ScanFolder
from lightscan.scan.workflow import reconstruct_scan, scan_virtual
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import Sphere

#: 320x256 cameras, 320x200 projector: fast, same geometry as the desktop rig.
RIG_SCALE = 0.25
#: Std of a uniform quantization error over one projector column (px).
GRAY_QUANTIZATION_STD_PX = 1.0 / np.sqrt(12.0)
#: Measured RMS must lie within [LOW, HIGH] x the quantization-limited RMS (as for one camera).
RMS_FACTOR_LOW, RMS_FACTOR_HIGH = 0.5, 2.0
#: cloud.ply stores float32: ~7 significant digits, 0.06 um at 600 mm; allow 1e-3 mm.
PLY_FLOAT32_TOL_MM = 1e-3
#: A true point is hidden from camera 0 when camera 0's ray to it hits a surface this much nearer (mm).
OCCLUSION_MARGIN_MM = 1.0
#: Of the lit surface hidden from camera 0 but seen by camera 1, the fused cloud must cover this fraction
#: (the rest: pixels at occluding edges where the decode drops mixed stripes).
HIDDEN_COVERAGE_MIN = 0.9


@pytest.fixture(scope="module")
def two_camera_scan(tmp_path_factory):
    vrig = make_virtual_rig("sphere", model=scaled_rig_model(RIG_SCALE, n_cameras=2), rng=0)
    out = tmp_path_factory.mktemp("multi") / "scan"
    summary = scan_virtual(out, scene="sphere", rig=vrig)
    return vrig, summary


def _pointmap(folder: Path, i: int) -> tuple[np.ndarray, np.ndarray]:
    maps = ScanFolder.open(folder).read_maps(f"cam{i}/pointmap")
    return maps["points_mm"], maps["valid"]


def _quantization_rms_mm(vrig, camera_index: int, valid: np.ndarray) -> float:
    """RMS 3D error expected from a column error uniform over +-0.5 projector px, for one camera."""
    model = vrig.model
    truth = vrig.truth(camera_index)
    lit = truth.lit & np.isfinite(truth.u_proj)
    u = np.where(lit, truth.u_proj, np.nan)

    def points(shift: float) -> np.ndarray:
        corr = Correspondence(u + shift, None, lit.copy(), model.projector.size)
        return triangulate(corr, model, camera_index).points_mm

    step = np.linalg.norm(points(0.5) - points(-0.5), axis=-1)[valid & lit]
    step = step[np.isfinite(step)]
    return float(np.sqrt(np.mean(step**2)) * GRAY_QUANTIZATION_STD_PX)


def test_folder_layout_and_manifest(two_camera_scan) -> None:
    _vrig, summary = two_camera_scan
    manifest = json.loads((summary.folder / "manifest.json").read_text())
    assert [c["captures"] for c in manifest["cameras"]] == ["cam0/captures", "cam1/captures"]
    for i in (0, 1):
        for rel in (f"cam{i}/decoded.npz", f"cam{i}/pointmap.npz"):
            assert (summary.folder / rel).is_file(), rel
        assert (
            len(list((summary.folder / f"cam{i}" / "captures").glob("frame_*.png")))
            == manifest["cameras"][i]["n_frames"]
        )
        assert "truth_rms_error_mm" in manifest["cameras"][i]["stats"]
    for rel in manifest["outputs"].values():
        assert (summary.folder / rel).exists(), rel
    stats = manifest["stats"]
    assert stats["n_cameras"] == 2
    assert stats["points_per_camera"] == [c["stats"]["valid_pixels"] for c in manifest["cameras"]]
    assert stats["valid_pixels"] == sum(stats["points_per_camera"]) == summary.n_points
    assert "truth_rms_error_mm" in stats
    assert [s["valid_pixels"] for s in summary.per_camera] == stats["points_per_camera"]


def test_camera_zero_matches_a_one_camera_scan(two_camera_scan, tmp_path: Path) -> None:
    """Adding a camera changes nothing of camera 0's reconstruction (same noise stream)."""
    _vrig, summary = two_camera_scan
    one = make_virtual_rig("sphere", model=scaled_rig_model(RIG_SCALE, n_cameras=1), rng=0)
    single = scan_virtual(tmp_path / "one", scene="sphere", rig=one)
    assert single.per_camera == ()
    assert set(single.outputs) == {
        "decoded",
        "pointmap",
        "cloud_ply",
        "cloud_xyz",
        "depth_png",
        "depth_figure",
        "view",
        "captures",
        "calibration",
    }
    p1, v1 = _pointmap(single.folder, 0)
    p2, v2 = _pointmap(summary.folder, 0)
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(p1[v1], p2[v2])
    assert summary.per_camera[0]["truth_rms_error_mm"] == single.stats["truth_rms_error_mm"]


@pytest.mark.parametrize("camera_index", [0, 1])
def test_each_camera_is_quantization_limited(two_camera_scan, camera_index: int) -> None:
    vrig, summary = two_camera_scan
    _points, valid = _pointmap(summary.folder, camera_index)
    expected = _quantization_rms_mm(vrig, camera_index, valid)
    measured = summary.per_camera[camera_index]["truth_rms_error_mm"]
    print(f"camera {camera_index}: truth RMS {measured:.4f} mm, quantization-limited {expected:.4f} mm")
    assert RMS_FACTOR_LOW * expected <= measured <= RMS_FACTOR_HIGH * expected
    assert summary.per_camera[camera_index]["reconstructed_in_shadow"] == 0


def test_fused_cloud_is_both_cameras_in_the_world_frame(two_camera_scan) -> None:
    vrig, summary = two_camera_scan
    cloud = np.loadtxt(summary.folder / "cloud.xyz", ndmin=2)
    p0, v0 = _pointmap(summary.folder, 0)
    p1, v1 = _pointmap(summary.folder, 1)
    assert cloud.shape == (int(v0.sum() + v1.sum()), 3)
    np.testing.assert_allclose(cloud[: v0.sum()], p0[v0], atol=PLY_FLOAT32_TOL_MM)
    np.testing.assert_allclose(cloud[v0.sum() :], p1[v1], atol=PLY_FLOAT32_TOL_MM)
    import open3d as o3d

    assert len(o3d.io.read_point_cloud(str(summary.folder / "cloud.ply")).points) == cloud.shape[0]

    # camera 1's fused points lie on the true sphere (world frame), to the quantization error
    sphere = next(o for o in vrig.scene.objects if isinstance(o, Sphere))
    centre = np.asarray(sphere.center_mm, dtype=float)
    truth1 = vrig.truth(1)
    on_sphere = truth1.hit & (np.abs(np.linalg.norm(truth1.points_mm - centre, axis=-1) - sphere.radius_mm) < 1e-6)
    sel = v1 & truth1.lit & on_sphere
    assert sel.sum() > 1000
    radial = np.linalg.norm(p1[sel] - centre, axis=-1) - sphere.radius_mm
    rms = float(np.sqrt(np.mean(radial**2)))
    expected = _quantization_rms_mm(vrig, 1, v1)
    print(f"camera 1 on the true sphere: radial RMS {rms:.4f} mm ({sel.sum()} points)")
    assert rms <= RMS_FACTOR_HIGH * expected
    # the same points left in camera 1's frame would be far off the sphere (the check can tell frames apart)
    in_cam1 = vrig.model.cams_from_world[1].apply(p1[sel])
    wrong = np.linalg.norm(in_cam1 - centre, axis=-1) - sphere.radius_mm
    assert np.sqrt(np.mean(wrong**2)) > 5 * rms


def test_surface_hidden_from_camera_zero_is_covered(two_camera_scan) -> None:
    """The lit surface camera 0 cannot see (behind the sphere's edge) comes from camera 1."""
    vrig, summary = two_camera_scan
    model = vrig.model
    truth1 = vrig.truth(1)
    _p1, v1 = _pointmap(summary.folder, 1)
    _p0, v0 = _pointmap(summary.folder, 0)
    lit = truth1.lit
    targets = truth1.points_mm[lit]
    # inside camera 0's image?
    uv = model.cameras[0].project(model.cams_from_world[0].apply(targets))
    h, w = model.cameras[0].size.shape
    with np.errstate(invalid="ignore"):
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < h - 0.5)
    # cast camera 0's ray to each true point: something nearer blocks it?
    origin = model.cams_from_world[0].inverse().translation_mm
    offsets = targets - origin
    dist = np.linalg.norm(offsets, axis=-1)
    hit = vrig.scene.intersect(origin, offsets / dist[:, None])
    hidden = inside & (hit.t_mm < dist - OCCLUSION_MARGIN_MM)
    region = np.zeros_like(lit)
    region[lit] = hidden
    covered = region & v1
    fraction = covered.sum() / region.sum()
    print(
        f"lit surface hidden from camera 0 but seen by camera 1: {region.sum()} px, {fraction:.3f} reconstructed; "
        f"fused {summary.n_points} = {int(v0.sum())} + {int(v1.sum())} points, "
        f"coverage gain {summary.stats['coverage_gain']:.3f}"
    )
    assert region.sum() > 500
    assert fraction >= HIDDEN_COVERAGE_MIN
    # the library's own count (depth-map visibility test) agrees with this ray cast within 10 %
    assert summary.stats["points_hidden_from_camera0"] == pytest.approx(int(covered.sum()), rel=0.1)
    assert summary.stats["points_new_vs_camera0"] >= summary.stats["points_hidden_from_camera0"]
    assert summary.stats["coverage_gain"] == pytest.approx(summary.stats["points_new_vs_camera0"] / int(v0.sum()))


def test_reconstruct_scan_from_disk_reproduces_the_scan(two_camera_scan, tmp_path: Path) -> None:
    _vrig, summary = two_camera_scan
    again = reconstruct_scan(summary.folder, tmp_path / "again")
    assert [s["valid_pixels"] for s in again.per_camera] == summary.stats["points_per_camera"]
    for i in (0, 1):
        pa, va = _pointmap(again.folder, i)
        pb, vb = _pointmap(summary.folder, i)
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_allclose(pa[va], pb[vb], atol=1e-9)
    manifest = ScanFolder.open(again.folder).read_manifest()
    assert len(manifest.cameras) == 2
    assert manifest.stats["valid_pixels"] == summary.n_points


def test_bad_camera_counts(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="n_cameras"):
        scan_virtual(tmp_path / "a", n_cameras=5, rig_scale=RIG_SCALE)
    one = make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=0)
    with pytest.raises(InputError, match="n_cameras"):
        scan_virtual(tmp_path / "b", rig=one, n_cameras=2)
    with pytest.raises(InputError, match="rig_scale"):
        scan_virtual(tmp_path / "c", rig=one, rig_scale=0.5)
