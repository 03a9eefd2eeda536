"""Circle grids through the rig calibration: the centre bias of imaged circles, its correction, projector reading."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from lightscan._core.boards import Board
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.images import write_image_stack
from lightscan._core.types import ImageSize
from lightscan.calibrate.boards import detect_board
from lightscan.calibrate.camera import BoardView, calibrate_camera
from lightscan.calibrate.circles import (
    DEFAULT_CORRECTION_ROUNDS,
    CircleView,
    calibrate_camera_circles,
    calibrate_circles,
    circle_centre_bias,
    circle_centres_in_projector,
    circle_image_centres,
    circle_radius_px,
)
from lightscan.calibrate.projector import projector_corners
from lightscan.calibrate.workflow import (
    CalibrationOptions,
    calibrate_camera_folder,
    calibrate_virtual,
    detection_image,
    slstudio_calibration_codec,
)
from lightscan.cli import calibrate_cmd
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses, render_calibration_captures

CIRCLES = Board("circles", 9, 7, 12.0)
ASYMMETRIC = Board("asymmetric_circles", 4, 11, 8.0)
N_VIEWS = 6
# Requirements on the virtual rig (as for the checkerboard's calibration).
MAX_FOCAL_REL_ERROR = 1e-3
MAX_PRINCIPAL_POINT_ERROR_PX = 1.0
MAX_BASELINE_REL_ERROR = 1e-3
MAX_ROTATION_ERROR_DEG = 0.05
#: The bias estimated from the calibration against the true one: the calibration's relative errors
#: (~1e-4 in focal length, a few 1e-3 in pose) leave far below a tenth of it.
MAX_RESIDUAL_BIAS_FRACTION = 0.1
#: Camera feature error after / before the correction. The bias (0.029 px RMS on the 9x7 grid, 0.017 px
#: on the 4x11 grid with its smaller circles) is as large as the detection noise, but the detected centres'
#: other errors are not independent of it, so the error falls to 0.72 and 0.83 of what it was (seed 5),
#: not to sqrt(1 - bias² / error²): require a clear fall, to at most 0.9.
MAX_CORRECTED_ERROR_RATIO = 0.9
#: Boundary polygon of a projected circle: its centroid converges as 1/n²; 4096 vertices give < 1e-6 px.
N_BOUNDARY = 4096
PINHOLE_CENTROID_TOL_PX = 1e-6
#: With lens distortion the centre is the centroid of the distorted ellipse (128 boundary samples)
#: against 4096 samples of the true circle: the polygon errors of both, far below 1e-4 px.
DISTORTED_CENTROID_TOL_PX = 1e-4
#: The ring fit against the corner fit at the true centres under the 3-step phase code.
MAX_RING_TO_CORNER_RATIO = 0.8
#: Contrast ratio of paper to print against the albedo ratio: the contrast (white minus black frame)
#: scales with the albedo, and the pixels compared lie 0.3 radii or more from the print's edge, where
#: the camera blur (0.5 px) mixes in little of the other side: a few per cent at most.
ALBEDO_RATIO_REL_TOL = 0.05

RIG = scaled_rig_model(0.5)
N_PHASE_VIEWS = 5


def _region_centroid(model: CameraModel, pose: Pose, centre: np.ndarray, radius: float) -> np.ndarray:
    """Area centroid of the image of a circle (shoelace formula over its projected boundary)."""
    t = np.linspace(0, 2 * np.pi, N_BOUNDARY, endpoint=False)
    ring = np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t), np.zeros_like(t)], axis=1)
    uv = model.project(pose.apply(ring))
    x, y = uv[:, 0], uv[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)


@pytest.mark.parametrize("distorted", [False, True])
def test_ellipse_centre_is_the_centroid_of_the_imaged_circle(distorted: bool) -> None:
    cam = RIG.cameras[0]
    if not distorted:
        cam = CameraModel(cam.size, cam.matrix)
    pose = Pose.from_rvec_tvec((0.5, -0.4, 0.2), (-40.0, -30.0, 450.0))
    centres = CIRCLES.object_points()
    radius = CIRCLES.circle_radius_mm()
    got = circle_image_centres(cam, pose, centres, radius)
    want = np.array([_region_centroid(cam, pose, c, radius) for c in centres])
    tol = DISTORTED_CENTROID_TOL_PX if distorted else PINHOLE_CENTROID_TOL_PX
    assert np.abs(got - want).max() < tol
    bias = circle_centre_bias(cam, pose, centres, radius)
    assert np.abs(bias).max() > 100 * tol  # a real bias at this tilt, not a rounding error
    # perspective bias grows as the square of the radius
    double = circle_centre_bias(cam, pose, centres, 2 * radius)
    assert np.allclose(np.linalg.norm(double, axis=1) / np.linalg.norm(bias, axis=1), 4.0, rtol=0.05)


def test_no_bias_facing_the_camera_and_bad_input() -> None:
    cam = CameraModel(ImageSize(640, 480), [[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]])
    facing = Pose.from_rvec_tvec((0, 0, 0), (-48.0, -36.0, 400.0))
    # a board parallel to the image plane maps circles to circles: no bias anywhere on it
    assert np.abs(circle_centre_bias(cam, facing, CIRCLES.object_points(), 3.6)).max() < 1e-9
    with pytest.raises(InputError, match="radius_mm"):
        circle_centre_bias(cam, facing, CIRCLES.object_points(), 0.0)
    with pytest.raises(ShapeError, match="centres_board"):
        circle_centre_bias(cam, facing, np.zeros((4, 2)), 1.0)
    with pytest.raises(InputError, match="z = 0"):
        circle_image_centres(cam, facing, np.array([[0.0, 0.0, 1.0]]), 1.0)
    with pytest.raises(InputError, match="circle grid"):
        circle_radius_px(np.zeros((117, 2)), Board("checkerboard", 13, 9, 10.0))


@pytest.fixture(scope="module")
def phase_views():
    """A few circle-grid views under the phase calibration codec, with their decoded maps."""
    codec = slstudio_calibration_codec(RIG.projector.size)
    poses = random_board_poses(RIG, CIRCLES, N_PHASE_VIEWS, rng=21)
    caps = render_calibration_captures(RIG, CIRCLES, poses, codec, rng=22)
    out = []
    for v in caps.views:
        det = detect_board(detection_image(v.stacks[0], codec), CIRCLES)
        assert det.found
        t_img, t_prj = v.image_points[0], v.projector_points
        flipped = np.abs(det.image_points - t_img).max() > 1
        if flipped:
            t_img, t_prj = t_img[::-1], t_prj[::-1]
        out.append((v, det, codec.decode(v.stacks[0]), t_img, t_prj, flipped))
    return out


def _board_distance_to_circles(view, board: Board) -> np.ndarray:
    """Per camera pixel, the distance (mm) on the board from the nearest circle centre (truth)."""
    cam, pose = RIG.cameras[0], RIG.cams_from_world[0] @ view.world_from_board
    rays = cam.pixel_rays()
    normal, origin = pose.rotation[:, 2], pose.translation_mm
    local = (rays * ((origin @ normal) / (rays @ normal))[..., None] - origin) @ pose.rotation
    obj = board.object_points()[:, :2]
    return np.min(np.linalg.norm(local[..., None, :2] - obj[None, None], axis=-1), axis=-1)


def test_rendered_circles_have_the_print_contrast_under_the_codes(phase_views) -> None:
    """The codes' contrast inside the discs and on the paper around them is in the ratio of the albedos."""
    white, black = 0.85, 0.15  # render_calibration_captures' defaults
    r = CIRCLES.circle_radius_mm()
    for v, _det, corr, *_ in phase_views[:1]:
        d = _board_distance_to_circles(v, CIRCLES)
        inside, ring = d < 0.7 * r, (d > 1.3 * r) & (d < 2 * r)
        ratio = np.median(corr.contrast[ring]) / np.median(corr.contrast[inside])
        assert ratio == pytest.approx(white / black, rel=ALBEDO_RATIO_REL_TOL)
        # the dark discs decode less often (low modulation): the reason the ring fit leaves them out
        assert corr.valid[ring].mean() > corr.valid[inside].mean()


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.sum(d**2, axis=1))))


def test_ring_fit_reads_circle_centres_better_than_a_corner_fit(phase_views) -> None:
    ring, corner = [], []
    for _v, _det, corr, t_img, t_prj, _f in phase_views:
        ring.append(circle_centres_in_projector(corr, t_img, CIRCLES).points - t_prj)
        corner.append(projector_corners(corr, t_img).points - t_prj)
    ring_rms, corner_rms = _rms(np.concatenate(ring)), _rms(np.concatenate(corner))
    print(f"projector at the true centres: ring fit {ring_rms:.4f} px, corner fit {corner_rms:.4f} px")
    assert ring_rms < MAX_RING_TO_CORNER_RATIO * corner_rms


def test_projector_is_read_at_the_corrected_camera_centre(phase_views) -> None:
    """Read at the image of the true centre, the decoded maps give the projector image of the true centre.

    Subtracting the projector's own ellipse bias as well would correct twice: it makes the points worse.
    """
    read, twice, at_ellipse = [], [], []
    for v, det, corr, t_img, t_prj, flipped in phase_views:
        proj_from_board = RIG.proj_from_world @ v.world_from_board
        b = circle_centre_bias(RIG.projector, proj_from_board, CIRCLES.object_points(), CIRCLES.circle_radius_mm())
        b = b[::-1] if flipped else b
        p = circle_centres_in_projector(corr, t_img, CIRCLES).points
        read.append(p - t_prj)
        twice.append(p - b - t_prj)
        at_ellipse.append(circle_centres_in_projector(corr, det.image_points, CIRCLES).points - t_prj)
    r_read, r_twice, r_ellipse = (_rms(np.concatenate(e)) for e in (read, twice, at_ellipse))
    print(
        f"projector: at true centre {r_read:.4f}, minus projector bias {r_twice:.4f}, at ellipse centre {r_ellipse:.4f}"
    )
    assert r_read < r_twice and r_read < r_ellipse


@pytest.fixture(scope="module", params=[CIRCLES, ASYMMETRIC], ids=lambda b: b.kind)
def virtual(request):
    board = request.param
    options = CalibrationOptions(board=board)
    return board, calibrate_virtual(None, rig=RIG, n_views=N_VIEWS, options=options, rng=5)


def test_circle_grid_calibrates_the_rig(virtual) -> None:
    board, run = virtual
    e = run.extra
    print(board.describe(), {k: round(v, 5) if isinstance(v, float) else v for k, v in e.items()})
    assert not run.not_used and len(run.result.views) == N_VIEWS
    for dev in ("camera", "projector"):
        assert (
            abs(e[f"{dev}_fx_rel_error"]) < MAX_FOCAL_REL_ERROR and abs(e[f"{dev}_fy_rel_error"]) < MAX_FOCAL_REL_ERROR
        )
        assert np.hypot(e[f"{dev}_cx_error_px"], e[f"{dev}_cy_error_px"]) < MAX_PRINCIPAL_POINT_ERROR_PX
    assert abs(e["baseline_rel_error"]) < MAX_BASELINE_REL_ERROR
    assert e["rotation_error_deg"] < MAX_ROTATION_ERROR_DEG


def test_bias_correction_removes_the_bias(virtual) -> None:
    _board, run = virtual
    e = run.extra
    assert e["circle_correction_converged"] and 1 <= e["circle_correction_rounds"] <= DEFAULT_CORRECTION_ROUNDS
    assert e["residual_circle_bias_rms_px"] < MAX_RESIDUAL_BIAS_FRACTION * e["true_circle_bias_rms_px"]
    assert e["corner_detection_rms_px"] < MAX_CORRECTED_ERROR_RATIO * e["uncorrected_detection_rms_px"]
    # the projector points are read again at the corrected centres, and get better with them
    assert e["projector_corner_rms_px"] < e["uncorrected_projector_corner_rms_px"]


def test_correction_can_be_switched_off() -> None:
    options = CalibrationOptions(board=ASYMMETRIC, circle_correction=False)
    run = calibrate_virtual(None, rig=scaled_rig_model(0.25), n_views=4, options=options, rng=3)
    assert "circle_bias_rms_px" not in run.extra and run.result.camera_rms_px < MAX_PRINCIPAL_POINT_ERROR_PX
    assert CalibrationOptions(board=CIRCLES).to_dict()["circle_correction"] is True
    with pytest.raises(InputError, match="circle_correction"):
        CalibrationOptions(board=CIRCLES, circle_correction="yes")  # type: ignore[arg-type]


def test_camera_alone_from_circle_images(phase_views, tmp_path: Path) -> None:
    """``calibrate camera`` with a circle grid: the same correction without a projector."""
    views, truth = [], []
    for v, det, _corr, t_img, _t_prj, _f in phase_views:
        views.append(BoardView(v.name, CIRCLES.object_points(), det.image_points))
        truth.append(t_img)
        (tmp_path / "images").mkdir(exist_ok=True)
        png = detection_image(v.stacks[0]).round().clip(0, 255).astype(np.uint8)
        assert cv2.imwrite(str(tmp_path / "images" / f"{v.name}.png"), png)
    circ = calibrate_camera_circles(views, CIRCLES, lambda vs: calibrate_camera(vs, RIG.cameras[0].size))
    assert circ.converged and np.isnan(circ.rounds[0].projector_rms_px)
    before = _rms(np.concatenate([v.image_points - t for v, t in zip(views, truth, strict=True)]))
    after = _rms(np.concatenate([v.image_points - t for v, t in zip(circ.views, truth, strict=True)]))
    print(f"camera alone: feature error {before:.4f} -> {after:.4f} px")
    assert after < MAX_CORRECTED_ERROR_RATIO * before
    run = calibrate_camera_folder(tmp_path / "images", tmp_path / "out", options=CalibrationOptions(board=CIRCLES))
    assert run.extra["circle_correction_converged"] and run.extra["circle_bias_rms_px"] > 0
    assert "Circle centre correction" in (tmp_path / "out" / "report.md").read_text()


def test_calibrate_circles_checks_its_input(phase_views) -> None:
    v, det, corr, *_ = phase_views[0]
    view = CircleView(v.name, CIRCLES.object_points(), det.image_points, corr)
    with pytest.raises(InputError, match="circle grid"):
        calibrate_circles([view], Board("checkerboard", 9, 7, 12.0), lambda vs: None)  # type: ignore[arg-type,return-value]
    with pytest.raises(InputError, match="rounds"):
        calibrate_circles([view], CIRCLES, lambda vs: None, rounds=0)  # type: ignore[arg-type,return-value]
    with pytest.raises(ShapeError, match="detected_points"):
        CircleView(v.name, CIRCLES.object_points(), det.image_points[:5], corr)
    # a crop of the maps reads the same projector points as the whole maps
    crop = CircleView.cropped(v.name, CIRCLES.object_points(), det.image_points, corr, 40)
    assert crop.correspondence.shape[0] < corr.shape[0] and crop.origin != (0, 0)
    whole = circle_centres_in_projector(corr, det.image_points, CIRCLES).points
    local = circle_centres_in_projector(crop.correspondence, det.image_points - np.array(crop.origin), CIRCLES).points
    np.testing.assert_allclose(local, whole, atol=1e-9)


def _app() -> typer.Typer:
    app = typer.Typer()
    calibrate_cmd.register(app)

    @app.command()
    def other() -> None:  # a second command keeps "calibrate" a sub-command group
        pass

    return app


def test_cli_rig_folder_with_a_circle_grid(phase_views, tmp_path: Path) -> None:
    """``calibrate rig`` on SLStudio-style sequences of a circle grid: corrected, in the report and rig.json."""
    for k, (v, *_rest) in enumerate(phase_views):
        write_image_stack(tmp_path / "seq" / f"calseq{k + 1}", v.stacks[0], prefix="frameSeq_")
    size = f"{RIG.projector.size.width}x{RIG.projector.size.height}"
    board = ["--board", "circles", "--columns", "9", "--rows", "7", "--pitch-mm", "12"]

    def run(out: str, *more: str):
        args = ["calibrate", "rig", str(tmp_path / "seq"), "--projector-size", size, "--out", str(tmp_path / out)]
        return CliRunner().invoke(_app(), [*args, *board, *more])

    res = run("out")
    assert res.exit_code == 0, res.output
    assert "circle correction converged" in res.output and (tmp_path / "out" / "rig.json").exists()
    assert "Circle centre correction" in (tmp_path / "out" / "report.md").read_text()
    off = run("off", "--no-circle-correction")
    assert off.exit_code == 0, off.output
    assert "circle correction" not in off.output


def test_cli_virtual_with_a_circle_grid(tmp_path: Path) -> None:
    app = _app()
    args = ["calibrate", "virtual", "--out", str(tmp_path / "v"), "--views", "4", "--scale", "0.25",
            "--board", "asymmetric_circles", "--columns", "4", "--rows", "11", "--pitch-mm", "8"]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "circle bias rms px" in res.output and "residual circle bias" in res.output
    report = (tmp_path / "v" / "report.md").read_text()
    assert "Circle centre correction" in report and "asymmetric_circles 4x11" in report
