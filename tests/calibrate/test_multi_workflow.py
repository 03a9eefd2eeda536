"""The multi-camera calibration workflow: a virtual 2-camera rig live and from cam0/cam1 folders, against the truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import InputError, MissingFileError, OutputExistsError
from lightscan._core.images import write_image_stack
from lightscan.calibrate.multi_workflow import (
    calibrate_multi_rig_folder,
    calibrate_virtual_multi,
    collect_multi_views,
    find_camera_folders,
    multi_truth_comparison,
)
from lightscan.calibrate.projector import ProjectorView, calibrate_projector_camera
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.calibrate.workflow import CalibrationOptions
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns.registry import codec_from_name
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses, render_calibration_captures

BOARD = Board("checkerboard", 9, 7, 12.0)
OPTIONS = CalibrationOptions(board=BOARD)
SCALE = 0.4  # 512x410 cameras, 512x320 projector
N_VIEWS = 10
#: The view in which camera 1 is blinded (a uniform grey stack) for the missing-board cases.
BLIND_VIEW = "view_03"
#: Reprojection RMS vs the measured RMS error of the inputs (corner detection against the true pixels):
#: a least-squares fit leaves sqrt(1 - p/n) ~ 0.95 of the noise; allow 0.75 .. 1.25 (as for one camera).
RMS_RATIO_RANGE = (0.75, 1.25)
#: Errors allowed, in standard deviations of each camera's own pair calibration with the projector
#: (covariances scaled by that pair's measured residuals, see ``_pair_std``).
N_SIGMA = 4.0
#: The issue's requirement on the focal lengths.
MAX_FOCAL_REL_ERROR = 1e-3
#: Agreement of live and from-disk results: the PNG frames are lossless, so only float round-off.
SAME_RESULT_ATOL = 1e-9
#: Projector coordinates of one corner read through two cameras: the decoding noise (a few hundredths
#: of a pixel, see ``extra``) times a wide margin; a corner numbered from the wrong end is tens of px off.
SAME_CORNER_PX = 0.5


@pytest.fixture(scope="module")
def captures():
    rig = scaled_rig_model(SCALE, n_cameras=2)
    codec = codec_from_name("gray", rig.projector.size, axes="uv")
    poses = random_board_poses(rig, BOARD, N_VIEWS, rng=21)
    return render_calibration_captures(rig, BOARD, poses, codec, rng=22)


@pytest.fixture(scope="module")
def live(captures, tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "rig"
    return calibrate_virtual_multi(out, captures=captures, options=OPTIONS)


@pytest.fixture(scope="module")
def blinded(captures):
    """The captures with camera 1 blind in ``BLIND_VIEW``."""
    views = []
    for v in captures.views:
        if v.name == BLIND_VIEW:
            grey = np.full_like(v.stacks[1], 128)
            v = dataclasses.replace(v, stacks=(v.stacks[0], grey))
        views.append(v)
    return dataclasses.replace(captures, views=tuple(views))


def _pair_std(run, camera: int) -> dict:
    """Standard deviations of the jointly refined pair (``camera``, projector) from that camera's views of the run.

    OpenCV-style covariances scaled by the pair's measured residuals; the multi-camera fit uses
    these points and more, so its errors are bounded by the same standard deviations.
    """
    views = [ProjectorView(v.name, v.object_points, v.image_points[camera], v.projector_points[camera])
             for v in run.views if v.image_points[camera] is not None]  # fmt: skip
    rig = run.result.rig
    pair = calibrate_projector_camera(views, rig.cameras[camera].size, rig.projector.size)
    std = pair.parameter_std
    return {
        "camera": std["camera"],
        "projector": std["projector"],
        "rotation_rad": float(np.linalg.norm(std["cam_from_proj"]["rvec_rad"])),
        "translation_mm": float(np.linalg.norm(std["cam_from_proj"]["t_mm"])),
    }


def test_every_device_against_the_truth(live, captures) -> None:
    rig = captures.rig
    truth = {t.device: t for t in live.truth}
    for t in live.truth:
        print(f"{t.device:9s}: f {t.fx_error_pct:+.4f} {t.fy_error_pct:+.4f} %, c {t.cx_error_px:+.3f} "
              f"{t.cy_error_px:+.3f} px, position {t.position_error_mm:.4f} mm, rotation {t.rotation_error_deg:.4f} deg")  # fmt: skip
    stds = [_pair_std(live, i) for i in range(2)]
    intrinsics = [(f"camera {i}", rig.cameras[i], stds[i]["camera"]) for i in range(2)]
    intrinsics.append(("projector", rig.projector, stds[0]["projector"]))
    for name, model, std in intrinsics:
        t = truth[name]
        print(f"{name}: pair std fx {std['fx']:.3f} fy {std['fy']:.3f} cx {std['cx']:.3f} cy {std['cy']:.3f} px")
        assert abs(t.fx_error_pct) < 100 * MAX_FOCAL_REL_ERROR and abs(t.fy_error_pct) < 100 * MAX_FOCAL_REL_ERROR
        assert abs(t.fx_error_pct / 100 * model.fx) < N_SIGMA * std["fx"]
        assert abs(t.fy_error_pct / 100 * model.fy) < N_SIGMA * std["fy"]
        assert abs(t.cx_error_px) < N_SIGMA * std["cx"] and abs(t.cy_error_px) < N_SIGMA * std["cy"]
    # The projector in camera 0's frame is pair 0's pose itself.
    s0, s1 = stds
    tol = {"projector": (s0["rotation_rad"], s0["translation_mm"])}
    # Camera 1 in camera 0's frame chains both pairs: cam0_from_proj @ proj_from_cam1; a rotation error of
    # either pose moves camera 1's centre by that angle times the camera-projector distance.
    dist_mm = float(np.linalg.norm(rig.proj_from_cam(1).translation_mm))
    tol["camera 1"] = (
        float(np.hypot(s0["rotation_rad"], s1["rotation_rad"])),
        float(np.sqrt(s0["translation_mm"] ** 2 + s1["translation_mm"] ** 2
                      + (s0["rotation_rad"] ** 2 + s1["rotation_rad"] ** 2) * dist_mm**2)),
    )  # fmt: skip
    for name, (rot_std_rad, pos_std_mm) in tol.items():
        print(f"{name}: tolerance rotation {N_SIGMA * np.degrees(rot_std_rad):.4f} deg, "
              f"position {N_SIGMA * pos_std_mm:.4f} mm")  # fmt: skip
        assert truth[name].rotation_error_deg < N_SIGMA * np.degrees(rot_std_rad)
        assert truth[name].position_error_mm < N_SIGMA * pos_std_mm
    # camera 0 is the world frame
    assert truth["camera 0"].position_error_mm < 1e-9 and truth["camera 0"].rotation_error_deg < 1e-6
    assert np.allclose(live.result.rig.cams_from_world[0].matrix, np.eye(4), atol=1e-12)


def test_reprojection_errors_match_the_corner_noise(live) -> None:
    res, extra = live.result, live.extra
    pairs = [(f"camera {i}", res.camera_rms_px[i], extra[f"camera_{i}_corner_detection_rms_px"]) for i in range(2)]
    pairs.append(("projector", res.projector_rms_px, extra["projector_corner_rms_px"]))
    for name, rms, noise in pairs:
        print(f"{name}: RMS {rms:.4f} px / measured input noise {noise:.4f} px = {rms / noise:.3f}")
        assert RMS_RATIO_RANGE[0] < rms / noise < RMS_RATIO_RANGE[1]
    for i, errs in enumerate(res.camera_view_errors):
        n_missing = sum(1 for k in live.not_used if k.startswith(f"camera {i} / "))
        assert len(errs) == N_VIEWS - n_missing


def test_rig_file_and_report(live) -> None:
    back = load_rig_calibration(live.calibration_path)
    assert len(back.model.cameras) == 2 and back.camera_rms_px == pytest.approx(live.result.camera_rms_px)
    assert back == live.result.to_rig_calibration(back.source)
    assert np.allclose(back.model.cams_from_world[0].matrix, np.eye(4), atol=1e-12)
    text = live.report_path.read_text()
    for needle in ("camera 0", "camera 1", "Projector pose relative to camera 1", "Errors against the true rig",
                   "position error (mm)", "Errors per view"):  # fmt: skip
        assert needle in text


def test_a_camera_that_misses_the_board(blinded, tmp_path: Path) -> None:
    run = calibrate_virtual_multi(tmp_path / "rig", captures=blinded, options=OPTIONS)
    key = f"camera 1 / {BLIND_VIEW}"
    assert run.not_used[key].startswith("board not found")
    assert f"camera 0 / {BLIND_VIEW}" not in run.not_used
    names = [[e.name for e in errs] for errs in run.result.camera_view_errors]
    assert BLIND_VIEW in names[0] and BLIND_VIEW not in names[1]
    view = next(v for v in run.views if v.name == BLIND_VIEW)
    assert view.image_points[1] is None and view.image_points[0] is not None
    assert key in run.report_path.read_text()


def test_from_cam_folders_is_the_live_result(blinded, tmp_path: Path) -> None:
    root = tmp_path / "calib"
    for v in blinded.views:
        for i, stack in enumerate(v.stacks):
            write_image_stack(root / f"cam{i}" / v.name, stack)
    live = calibrate_virtual_multi(None, captures=blinded, options=OPTIONS)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("an earlier run")
    size = blinded.rig.projector.size
    with pytest.raises(OutputExistsError, match="not empty"):  # refused before anything is read
        calibrate_multi_rig_folder(root, out, projector_size=size, options=OPTIONS, codec=blinded.codec)
    disk = calibrate_multi_rig_folder(
        root, out, projector_size=size, options=OPTIONS, codec=blinded.codec, overwrite=True
    )
    assert [c.name for c in find_camera_folders(root)] == ["cam0", "cam1"]
    for a, b in zip((*live.result.rig.cameras, live.result.rig.projector),
                    (*disk.result.rig.cameras, disk.result.rig.projector), strict=True):  # fmt: skip
        assert np.allclose(a.matrix, b.matrix, atol=SAME_RESULT_ATOL)
        assert np.allclose(a.distortion, b.distortion, atol=SAME_RESULT_ATOL)
    for a, b in zip(live.result.rig.cams_from_world, disk.result.rig.cams_from_world, strict=True):
        assert np.allclose(a.matrix, b.matrix, atol=SAME_RESULT_ATOL)
    assert disk.not_used == live.not_used and f"camera 1 / {BLIND_VIEW}" in disk.not_used and not disk.truth
    assert load_rig_calibration(disk.calibration_path).model.cameras[1].size == blinded.rig.cameras[1].size
    assert (out / "notes.txt").exists()


def test_boards_numbered_from_opposite_ends_are_matched(captures) -> None:
    """Camera 1 upside down numbers the corners from the other end; the projector coordinates re-match them."""
    sequences = [[(v.name, v.stacks[0]) for v in captures.views[:3]],
                 [(v.name, v.stacks[1][:, ::-1, ::-1]) for v in captures.views[:3]]]  # fmt: skip
    views, not_used, _ = collect_multi_views(sequences, captures.codec, OPTIONS)
    assert not not_used and len(views) == 3
    for v in views:
        d = np.linalg.norm(v.projector_points[0] - v.projector_points[1], axis=1)
        assert np.nanmax(d) < SAME_CORNER_PX


def _fake_sequence(folder: Path, n_frames: int) -> None:
    write_image_stack(folder, np.zeros((n_frames, 8, 10), np.uint8))


def test_layout_errors(tmp_path: Path) -> None:
    size = scaled_rig_model(0.25).projector.size
    codec = codec_from_name("gray", size, axes="uv")
    n = codec.n_frames
    # a single-camera folder is not a multi-camera layout
    _fake_sequence(tmp_path / "single" / "calseq1", n)
    assert find_camera_folders(tmp_path / "single") == []
    # a missing camera folder: explicit count, or a gap in the numbering
    _fake_sequence(tmp_path / "one" / "cam0" / "calseq1", n)
    with pytest.raises(MissingFileError, match="cam1 is missing"):
        calibrate_multi_rig_folder(tmp_path / "one", None, projector_size=size, n_cameras=2, codec=codec)
    _fake_sequence(tmp_path / "gap" / "cam0" / "calseq1", n)
    _fake_sequence(tmp_path / "gap" / "cam2" / "calseq1", n)
    with pytest.raises(MissingFileError, match=r"cam1 is missing \(found: cam0, cam2\)"):
        find_camera_folders(tmp_path / "gap")
    with pytest.raises(MissingFileError, match="found none"):
        calibrate_multi_rig_folder(tmp_path / "single", None, projector_size=size, codec=codec)
    # cameras with no sequence in common
    _fake_sequence(tmp_path / "apart" / "cam0" / "calseq1", n)
    _fake_sequence(tmp_path / "apart" / "cam1" / "pose1", n)
    with pytest.raises(InputError, match=r"share no sequence.*cam0 has calseq1; cam1 has pose1"):
        calibrate_multi_rig_folder(tmp_path / "apart", None, projector_size=size, codec=codec)
    # one sequence with different frame counts in two cameras
    _fake_sequence(tmp_path / "counts" / "cam0" / "calseq1", n)
    _fake_sequence(tmp_path / "counts" / "cam1" / "calseq1", n - 1)
    with pytest.raises(InputError, match=f"cam0/calseq1 has {n}, cam1/calseq1 has {n - 1}"):
        calibrate_multi_rig_folder(tmp_path / "counts", None, projector_size=size, codec=codec)
    with pytest.raises(InputError, match="n_cameras"):
        find_camera_folders(tmp_path / "counts", 0)


def test_in_memory_errors(captures) -> None:
    codec = captures.codec
    seq0 = [(v.name, v.stacks[0]) for v in captures.views[:2]]
    with pytest.raises(InputError, match="share no sequence name"):
        collect_multi_views([seq0, [("other", captures.views[0].stacks[1])]], codec, OPTIONS)
    with pytest.raises(InputError, match="camera 1: view_00: expected"):
        collect_multi_views([seq0, [(n, s[:-1]) for n, s in seq0]], codec, OPTIONS)
    with pytest.raises(InputError, match="at least one camera"):
        collect_multi_views([], codec, OPTIONS)


def test_truth_comparison_of_a_moved_camera() -> None:
    rig = scaled_rig_model(0.25, n_cameras=2)
    assert all(t.position_error_mm < 1e-12 and t.rotation_error_deg < 1e-6 for t in multi_truth_comparison(rig, rig))
    shift = Pose.from_rvec_tvec((0.0, np.radians(0.5), 0.0), (1.0, 0.0, 0.0))
    # camera 1 moved in its own frame: 1 mm and 0.5 deg, measured in camera 0's frame
    moved = RigModel(
        rig.projector, rig.cameras, rig.proj_from_world, (rig.cams_from_world[0], shift @ rig.cams_from_world[1])
    )
    errs = {t.device: t for t in multi_truth_comparison(moved, rig)}
    assert errs["camera 1"].rotation_error_deg == pytest.approx(0.5, abs=1e-9)
    centre_true = rig.cams_from_world[1].inverse().translation_mm
    centre_moved = moved.cams_from_world[1].inverse().translation_mm
    assert errs["camera 1"].position_error_mm == pytest.approx(np.linalg.norm(centre_moved - centre_true), rel=1e-9)
    assert errs["projector"].position_error_mm < 1e-12 and errs["camera 0"].fx_error_pct == 0.0
    with pytest.raises(InputError, match="2 cameras"):
        multi_truth_comparison(rig, scaled_rig_model(0.25))
