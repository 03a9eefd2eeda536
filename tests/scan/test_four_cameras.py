"""Four cameras around one projector: occlusions filled and the overlap made more precise by weighted fusion.

The scene is a tray of deep square cells (walls 60 mm high, 40 mm apart): every camera looks
into the cells at another angle, so each misses floor and wall that the others see. The
truth is the surface the projector lights and some camera sees, sampled once per projector
pixel (:func:`~lightscan.scan.truth.true_visible_surface`); errors are distances to its
tangent planes. Coverage counts the tray's surface (the back plane, seen whole by every
camera, would only dilute it); the error counts the whole scene where two or more cameras
measured.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan.cloud.fusion import fuse_weighted, view_clouds_from_pointmaps
from lightscan.cloud.io import read_ply
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.pose import Pose
from lightscan.scan.folder import ScanFolder
from lightscan.scan.truth import COVERAGE_RADIUS_MM, TrueSurface, true_visible_surface
from lightscan.scan.workflow import FUSED_CLOUD_NAME, scan_virtual
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import Box, Plane, Scene

RIG_SCALE = 0.25
N_CAMERAS = 4
CELL_PITCH_MM, WALL_MM, WALL_HEIGHT_MM, N_CELLS = 40.0, 6.0, 60.0, 4
WORKING_DISTANCE_MM = 500.0
#: What the issue asks of four cameras: the fused cloud covers at least 25 % more of the true
#: visible surface than the best camera, and its RMS error in the overlap is at least 1.3x lower.
COVERAGE_GAIN_MIN = 1.25
OVERLAP_RMS_GAIN_MIN = 1.3
#: Where the views overlap the fused cloud keeps one point per surface spot, not one per view:
#: fewer points than the views together (at least the duplicates of one other view go).
DUPLICATE_SHARE_MIN = 0.3
#: PLY stores float32: ~7 significant digits, well under 1e-3 mm at 600 mm.
PLY_FLOAT32_TOL_MM = 1e-3


def crate_scene() -> Scene:
    """A tray of ``N_CELLS x N_CELLS`` deep cells on a base plate, a back plane behind (object 0)."""
    d, h, half = WORKING_DISTANCE_MM, WALL_HEIGHT_MM, N_CELLS * CELL_PITCH_MM / 2
    span = 2 * half + WALL_MM
    objects: list = [Plane(np.array([0.0, 0.0, d + h + 40.0]), np.array([0.0, 0.0, -1.0]), albedo=0.8)]
    objects.append(Box(np.array([span, span, 5.0]), Pose(np.eye(3), np.array([0.0, 0.0, d + h + 2.5])), 0.9))
    for k in range(N_CELLS + 1):
        c = -half + k * CELL_PITCH_MM
        objects.append(Box(np.array([WALL_MM, span, h]), Pose(np.eye(3), np.array([c, 0.0, d + h / 2])), 0.9))
        objects.append(Box(np.array([span, WALL_MM, h]), Pose(np.eye(3), np.array([0.0, c, d + h / 2])), 0.9))
    return Scene(tuple(objects))


@pytest.fixture(scope="module")
def four_camera_scan(tmp_path_factory):
    model = scaled_rig_model(RIG_SCALE, n_cameras=N_CAMERAS)
    rig = make_virtual_rig(crate_scene(), model=model, rng=0)
    out = tmp_path_factory.mktemp("four") / "scan"
    summary = scan_virtual(out, rig=rig, codec="phase_cue", codec_params={"axes": "uv"})
    folder = ScanFolder.open(out)
    pointmaps = [folder.read_maps(f"cam{i}/pointmap") for i in range(N_CAMERAS)]
    truths = [rig.truth(i) for i in range(N_CAMERAS)]
    part = range(1, len(rig.scene.objects))  # everything but the back plane
    surfaces = {
        "part": true_visible_surface(truths, model.projector.size, objects=part),
        "scene": true_visible_surface(truths, model.projector.size),
    }
    sigmas = [pm["sigma_mm"] for pm in pointmaps]
    pmaps = [PointMap(pm["points_mm"], pm["valid"], "world") for pm in pointmaps]
    fused = fuse_weighted(view_clouds_from_pointmaps(pmaps, sigmas, model))
    return summary, pmaps, fused, read_ply(out / FUSED_CLOUD_NAME), surfaces, truths


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def _part_errors(
    surface: TrueSurface, truth, points: np.ndarray, rows: np.ndarray, cols: np.ndarray, overlap: np.ndarray
) -> np.ndarray:
    """Errors (mm) of points measured at camera pixels ``(rows, cols)`` whose true point is on the part in the overlap.

    The error is the distance to the true tangent plane at the pixel's surface point.
    """
    on_part = truth.lit[rows, cols] & (truth.object_index[rows, cols] > 0)
    rows, cols, points = rows[on_part], cols[on_part], points[on_part]
    true_points = truth.points_mm[rows, cols]
    idx, _ = surface.errors(true_points)
    err = np.abs(np.einsum("ij,ij->i", points - true_points, truth.normals[rows, cols]))
    return err[overlap[idx]]


def test_every_camera_triangulates_its_own_axis(four_camera_scan) -> None:
    """Cameras beside the projector use its columns, those above and below its rows; all reconstruct the tray."""
    summary, pmaps, *_ = four_camera_scan
    for i, stats in enumerate(summary.per_camera):
        print(f"camera {i}: {stats['valid_pixels']} points, truth RMS {stats['truth_rms_error_mm']:.3f} mm")
        assert stats["coverage_of_lit"] > 0.8
        sigma = ScanFolder.open(summary.folder).read_maps(f"cam{i}/pointmap")["sigma_mm"]
        assert np.isfinite(sigma[pmaps[i].valid]).all()


def _views(summary) -> list:
    folder = ScanFolder.open(summary.folder)
    maps = [folder.read_maps(f"cam{i}/pointmap") for i in range(N_CAMERAS)]
    model = scaled_rig_model(RIG_SCALE, n_cameras=N_CAMERAS)
    pmaps = [PointMap(m["points_mm"], m["valid"], "world") for m in maps]
    return view_clouds_from_pointmaps(pmaps, [m["sigma_mm"] for m in maps], model)


def _coverage(surface: TrueSurface, singles: list[np.ndarray], fused: np.ndarray) -> tuple[np.ndarray, float]:
    """Each camera's covered samples ``(n, S)`` and the fused cloud's coverage over the best camera's."""
    covered = np.array([surface.covered(p) for p in singles])
    fused_fraction = float(surface.covered(fused).mean())
    best = float(covered.mean(axis=1).max())
    print(
        f"true visible surface {surface.count} samples; coverage within {COVERAGE_RADIUS_MM} mm: cameras "
        f"{', '.join(f'{c:.3f}' for c in covered.mean(axis=1))}, fused {fused_fraction:.3f} "
        f"(x{fused_fraction / best:.3f} the best camera)"
    )
    return covered, fused_fraction / best


def test_fused_cloud_covers_more_and_is_more_precise(four_camera_scan) -> None:
    """The tray's true visible surface: covered by how much, and how well measured where two or more cameras measured."""
    _summary, pmaps, fused, _file, surfaces, truths = four_camera_scan
    surface = surfaces["part"]
    singles = [p.points() for p in pmaps]
    covered, coverage_gain = _coverage(surface, singles, fused.points_mm)
    _coverage(surfaces["scene"], singles, fused.points_mm)  # printed: the whole scene, back plane included
    overlap = covered.sum(axis=0) >= 2
    single_rms, fused_err = [], []
    for i, (pmap, truth) in enumerate(zip(pmaps, truths, strict=True)):
        rows, cols = np.nonzero(pmap.valid)
        single_rms.append(_rms(_part_errors(surface, truth, pmap.points_mm[rows, cols], rows, cols, overlap)))
        mine = fused.view_index == i
        src = fused.source_index[mine]
        fused_err.append(_part_errors(surface, truth, fused.points_mm[mine], rows[src], cols[src], overlap))
    fused_rms = _rms(np.concatenate(fused_err))
    best_rms = min(single_rms)
    print(
        f"overlap ({int(overlap.sum())} samples) RMS error to the true surface of the tray: cameras "
        f"{', '.join(f'{r:.4f}' for r in single_rms)} mm, fused {fused_rms:.4f} mm "
        f"(x{best_rms / fused_rms:.3f} lower than the best camera)"
    )
    assert coverage_gain >= COVERAGE_GAIN_MIN
    assert best_rms / fused_rms >= OVERLAP_RMS_GAIN_MIN


def test_fused_cloud_file_carries_uncertainty_and_no_duplicates(four_camera_scan) -> None:
    summary, pmaps, in_memory, fused, _surfaces, _truths = four_camera_scan
    stats = summary.stats["fusion"]
    n_input = sum(p.count for p in pmaps)
    assert stats["n_input"] == n_input
    assert fused.count == stats["n_points"] == in_memory.count == n_input - stats["duplicates_removed"]
    np.testing.assert_allclose(fused.points_mm, in_memory.points_mm, atol=PLY_FLOAT32_TOL_MM)
    assert stats["duplicates_removed"] >= DUPLICATE_SHARE_MIN * n_input
    assert fused.uncertainty_mm is not None and fused.uncertainty_mm.shape == (fused.count,)
    # merged points are more certain than any camera's points on their own
    median_single = float(np.median(np.concatenate([v.sigma_mm for v in _views(summary)])))
    assert stats["median_sigma_mm"] < median_single
    assert sum(stats["points_per_view"]) == fused.count
    assert summary.outputs["fused_ply"] == FUSED_CLOUD_NAME


def test_default_rig_offers_four_cameras(tmp_path: Path) -> None:
    model = scaled_rig_model(0.125, n_cameras=4)
    target = np.array([0.0, 0.0, WORKING_DISTANCE_MM])
    centres = [p.inverse().translation_mm for p in model.cams_from_world]
    projector = model.proj_from_world.inverse().translation_mm
    for i, cam in enumerate(model.cameras):
        uv = cam.project(model.cams_from_world[i].apply(target))
        np.testing.assert_allclose(uv, [cam.cx, cam.cy], atol=1e-6)
    # all four at the same distance pattern around the projector: left, right, above, below
    offsets = np.array(centres) - projector
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 150.0 * np.ones(4), atol=1e-9)
