"""Calibration workflows: from capture folders on disk or from a live (virtual) rig, to a rig file and a report.

Capture folders
---------------
A *calibration folder* holds one sub-folder per board pose (a *sequence*), each with the
frames of the projected patterns in projection order, e.g. SLStudio's layout::

    calibration/
      calseq1/frameSeq_00.png ... frameSeq_11.png
      calseq2/...

For a camera-only calibration the folder may instead hold one image per board pose.
The board is found in the sequence's *detection image*: the all-white frame when the
codec has one, else the mean of all frames (for phase-shift sequences the mean of
every complete set of phase steps is the uniform illumination). Sequences whose board is
not found, or whose projector coordinates cannot be decoded, are not used; the report
names them with the reason.

Outputs (in ``out``): ``rig.json`` (the rig calibration file of
:mod:`lightscan.calibrate.rig_file`) or ``camera.json`` for a camera alone, and the
report (:mod:`lightscan.calibrate.report`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import CalibrationError, InputError, MissingFileError
from lightscan._core.files import StagedDir, atomic_write_text
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.calibrate.boards import Board, detect_board
from lightscan.calibrate.camera import BoardView, CameraCalibration, LensModel, calibrate_camera
from lightscan.calibrate.circles import (
    CIRCLE_KINDS,
    CameraCircleCalibration,
    CircleCalibration,
    CircleView,
    calibrate_camera_circles,
    calibrate_circles,
    circle_centres_in_projector,
    circle_radius_px,
    circle_window_px,
)
from lightscan.calibrate.multi import MultiCameraCalibration
from lightscan.calibrate.projector import (
    DEFAULT_WINDOW_PX,
    ProjectorView,
    StereoCalibration,
    calibrate_projector_camera,
    projector_corners,
)
from lightscan.calibrate.report import UNCERTAINTY_PLOT, ReportTable, plot_uncertainty_map, write_calibration_report
from lightscan.calibrate.rig_file import save_rig_calibration
from lightscan.calibrate.trust import TrustReport, assess_calibration
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns._base import Codec

__all__ = [
    "COMPARISON_CODECS",
    "COMPARISON_METHODS",
    "SLSTUDIO_BOARD",
    "BoardComparison",
    "BoardComparisonRow",
    "CalibrationOptions",
    "CalibrationRun",
    "calibrate_camera_folder",
    "calibrate_rig_folder",
    "calibrate_virtual",
    "collect_projector_views",
    "compare_boards",
    "detection_image",
    "circle_bias_truth",
    "feature_errors",
    "find_sequences",
    "slstudio_calibration_codec",
    "truth_comparison",
]

#: The board of SLStudio's example calibration sequences: 13 x 9 inner corners, 10 mm squares.
SLSTUDIO_BOARD = Board("checkerboard", 13, 9, 10.0)
REFINEMENTS = ("joint", "separate")
#: Decoded maps kept around a circle grid reach this far (camera px) beyond the projector fit's windows.
CROP_SLACK_PX = 4
_IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")

Progress = Callable[[str, int, int], None]


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


@dataclass(frozen=True)
class CalibrationOptions:
    """How a calibration is run.

    Attributes
    ----------
    board : Board
    camera_lens, projector_lens : LensModel
        Parameters to estimate.
    corner_method : {"local_polynomial", "local_homography"}
        How projector coordinates are read at the corners (see :mod:`lightscan.calibrate.projector`).
    window_px : int
        Half width of the corner window (camera px).
    refinement : {"joint", "separate"}
        ``"joint"``: bundle adjustment of both devices after the separate calibrations;
        ``"separate"``: Zhang per device and ``cv2.stereoCalibrate`` with fixed intrinsics.
    min_views : int
    outlier_factor : float or None
    circle_correction : bool
        Circle grids: correct the perspective bias of the circle centres and recalibrate
        (see :mod:`lightscan.calibrate.circles`); ignored for other boards.
    """

    board: Board = SLSTUDIO_BOARD
    camera_lens: LensModel = field(default_factory=LensModel)
    projector_lens: LensModel = field(default_factory=LensModel)
    corner_method: Literal["local_polynomial", "local_homography"] = "local_polynomial"
    window_px: int = DEFAULT_WINDOW_PX
    refinement: Literal["joint", "separate"] = "joint"
    min_views: int = 3
    outlier_factor: float | None = 3.0
    circle_correction: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.board, Board):
            raise InputError(f"CalibrationOptions.board: expected a Board, got {type(self.board).__name__}")
        check_choice(self.refinement, REFINEMENTS, "refinement")
        if not isinstance(self.circle_correction, bool):
            raise InputError(
                f"CalibrationOptions.circle_correction: expected True or False, got {self.circle_correction!r}"
            )

    @property
    def corrects_circles(self) -> bool:
        """The board is a circle grid and its centres are corrected."""
        return self.circle_correction and self.board.kind in CIRCLE_KINDS

    def to_dict(self) -> dict[str, Any]:
        return {
            "board": self.board.to_dict(),
            "camera_lens": self.camera_lens.to_dict(),
            "projector_lens": self.projector_lens.to_dict(),
            "corner_method": self.corner_method,
            "window_px": self.window_px,
            "refinement": self.refinement,
            "min_views": self.min_views,
            "outlier_factor": self.outlier_factor,
            "circle_correction": self.circle_correction,
        }


@dataclass(frozen=True, eq=False)
class CalibrationRun:
    """What a calibration workflow produced.

    Attributes
    ----------
    result : CameraCalibration or StereoCalibration
    calibration_path : Path or None
        ``rig.json`` or ``camera.json`` (``None`` when nothing was written).
    report_path : Path or None
    not_used : dict of str to str
        Sequences or views not used, with the reason (before and during the calibration).
    extra : dict
        Further figures (e.g. the comparison with the true rig).
    views : tuple
        The board views the calibration started from (:class:`ProjectorView` or
        :class:`BoardView`), to re-run it with other options without decoding again.
    trust : TrustReport or None
        Camera-projector calibrations: the 3-D self-check, the cross-validation (when run),
        the uncertainty map and the pose advice (:mod:`lightscan.calibrate.trust`);
        written to ``trust.json`` beside the rig file.
    """

    result: CameraCalibration | StereoCalibration
    calibration_path: Path | None
    report_path: Path | None
    not_used: dict[str, str]
    extra: dict[str, Any] = field(default_factory=dict)
    views: tuple[Any, ...] = ()
    trust: TrustReport | None = None


# -- inputs ---------------------------------------------------------------------------------------------------------------
def _natural_key(name: str) -> tuple[Any, ...]:
    from lightscan._core.images import natural_sort_key

    return natural_sort_key(name)


def find_sequences(root: str | os.PathLike[str]) -> list[Path]:
    """The sub-folders of ``root`` that hold images, in natural order.

    Raises
    ------
    MissingFileError
        ``root`` does not exist or is not a folder.
    InputError
        No sub-folder holds images.
    """
    p = Path(root)
    if not p.is_dir():
        raise MissingFileError(f"folder: calibration folder {str(p)!r} does not exist or is not a folder")
    subs = [
        d
        for d in p.iterdir()
        if d.is_dir()
        and not d.name.startswith(".")
        and any(f.suffix.lower() in _IMAGE_SUFFIXES for f in d.iterdir() if f.is_file())
    ]
    if not subs:
        raise InputError(
            f"folder: {str(p)!r} has no sub-folders with images; expected one folder of pattern frames per board pose "
            "(e.g. calseq1/, calseq2/, ...)"
        )
    return sorted(subs, key=lambda d: _natural_key(d.name))


def detection_image(stack: np.ndarray, codec: Codec | None = None) -> np.ndarray:
    """The image the board is found in: the codec's all-white frame if it has one, else the mean frame (float32)."""
    s = np.asarray(stack)
    white = codec.white_index if codec is not None else None
    if white is not None and 0 <= white < len(s):
        return s[white].astype(np.float32)
    return s.astype(np.float32).mean(axis=0)


def slstudio_calibration_codec(projector_size: ImageSize) -> Codec:
    """The codec of SLStudio's calibration sequences (3-step phase, 16 periods + 1-period cue, columns then rows).

    The ``phase_cue`` codec with :func:`lightscan.patterns.registry.slstudio_calibration_params`.
    """
    from lightscan.patterns.registry import codec_from_name, slstudio_calibration_params

    return codec_from_name("phase_cue", projector_size, **slstudio_calibration_params(projector_size))


def _check_sizes(sizes: dict[str, tuple[int, ...]]) -> ImageSize:
    if not sizes:
        raise CalibrationError("too few views: no captures were given")
    shapes = list(sizes.values())
    counts: dict[tuple[int, ...], int] = {}
    for s in shapes:
        counts[s] = counts.get(s, 0) + 1
    common = max(counts, key=lambda s: counts[s])
    for name, s in sizes.items():
        if s != common:
            raise InputError(
                f"mixed image sizes: {name} is {s[1]}x{s[0]} px but the other captures are {common[1]}x{common[0]} px; "
                "all views of one camera must have one size"
            )
    return ImageSize(common[1], common[0])


def _board_not_found_error(board: Board, n: int, reasons: dict[str, str]) -> CalibrationError:
    what = "inner corners" if board.kind == "checkerboard" else ("squares" if board.kind == "charuco" else "circles")
    return CalibrationError(
        f"board not found in any of the {n} views: expected a {board.describe()} board "
        f"({board.columns} x {board.rows} {what}); check the board size options "
        f"(first view: {next(iter(reasons.values()), '')})"
    )


def collect_projector_views(
    sequences: Sequence[tuple[str, np.ndarray]],
    codec: Codec,
    options: CalibrationOptions,
    *,
    progress: Progress = _no_progress,
) -> tuple[list[ProjectorView], dict[str, str], ImageSize]:
    """Find the board and read projector coordinates in every sequence.

    Parameters
    ----------
    sequences : sequence of (name, (T, H, W) stack)
    codec : Codec
        Decodes each stack into projector columns and rows.
    options : CalibrationOptions

    Returns
    -------
    views : list of ProjectorView
        The sequences whose board was found.
    not_used : dict of str to str
        The others, with the reason.
    image_size : ImageSize

    Raises
    ------
    InputError
        Mixed image sizes, or a stack with the wrong number of frames.
    CalibrationError
        The board is found in no sequence.
    """
    views, not_used, size, _circles = _collect(sequences, codec, options, progress, keep_maps=False)
    return views, not_used, size


def _collect(
    sequences: Sequence[tuple[str, np.ndarray]],
    codec: Codec,
    options: CalibrationOptions,
    progress: Progress,
    keep_maps: bool,
) -> tuple[list[ProjectorView], dict[str, str], ImageSize, list[CircleView]]:
    """:func:`collect_projector_views`, and for circle grids (``keep_maps``) the views the centre correction needs."""
    board = options.board
    sizes = {name: tuple(np.shape(stack)[1:3]) for name, stack in sequences}
    size = _check_sizes(sizes)
    views: list[ProjectorView] = []
    circle_views: list[CircleView] = []
    not_used: dict[str, str] = {}
    circles = board.kind in CIRCLE_KINDS
    for k, (name, stack) in enumerate(sequences):
        if len(stack) != codec.n_frames:
            raise InputError(f"{name}: expected {codec.n_frames} frames for codec {codec.name!r}, got {len(stack)}")
        det = detect_board(detection_image(stack, codec), board)
        if not det.found:
            not_used[name] = f"board not found ({det.reason})"
            progress("sequences", k + 1, len(sequences))
            continue
        corr = codec.decode(stack)
        obj = board.object_points()[det.point_ids]
        if circles:
            pc = circle_centres_in_projector(corr, det.image_points, board)
            if keep_maps:
                margin = circle_window_px(circle_radius_px(det.image_points, board)) + CROP_SLACK_PX
                circle_views.append(CircleView.cropped(name, obj, det.image_points, corr, margin))
        else:
            pc = projector_corners(corr, det.image_points, method=options.corner_method, window_px=options.window_px)
        views.append(ProjectorView(name, obj, det.image_points, pc.points))
        progress("sequences", k + 1, len(sequences))
    if not views:
        raise _board_not_found_error(board, len(sequences), not_used)
    return views, not_used, size, circle_views


def _calibrate_pair(
    views: list[ProjectorView], size: ImageSize, projector_size: ImageSize, options: CalibrationOptions
) -> StereoCalibration:
    return calibrate_projector_camera(
        views,
        size,
        projector_size,
        camera_lens=options.camera_lens,
        projector_lens=options.projector_lens,
        min_views=options.min_views,
        outlier_factor=options.outlier_factor,
        joint=options.refinement == "joint",
    )


def _calibrate_board(
    views: list[ProjectorView],
    circle_views: list[CircleView],
    size: ImageSize,
    projector_size: ImageSize,
    options: CalibrationOptions,
) -> tuple[StereoCalibration, CircleCalibration | None, list[ProjectorView]]:
    """The pair calibration; for circle grids with the centre correction (then also the corrected views)."""
    if not (options.corrects_circles and circle_views):
        return _calibrate_pair(views, size, projector_size, options), None, views
    circ = calibrate_circles(circle_views, options.board, lambda vs: _calibrate_pair(vs, size, projector_size, options))
    return circ.result, circ, list(circ.views)


def _assess(
    result: StereoCalibration,
    views: list[ProjectorView],
    size: ImageSize,
    projector_size: ImageSize,
    options: CalibrationOptions,
    cross_validate: bool,
    advise: bool,
    progress: Progress,
) -> tuple[TrustReport, dict[str, Any]]:
    """The trust report of a pair calibration (cross-validation re-runs :func:`_calibrate_pair`), and its headline figures."""
    calibrate = partial(_calibrate_pair, size=size, projector_size=projector_size, options=options)
    trust = assess_calibration(
        result,
        views,
        board=options.board,
        calibrate=calibrate if cross_validate else None,
        advise=advise,
        progress=lambda d, t: progress("cross-validation", d, t),
    )
    return trust, trust.summary()


def _circle_extra(circ: CircleCalibration | CameraCircleCalibration | None) -> tuple[dict[str, Any], list[ReportTable]]:
    """Figures and a report table of the circle-centre correction."""
    if circ is None:
        return {}, []
    last = circ.rounds[-1]
    extra: dict[str, Any] = {
        "circle_bias_rms_px": last.bias_rms_px,
        "circle_bias_max_px": last.bias_max_px,
        "circle_correction_rounds": len(circ.rounds) - 1,
        "circle_correction_converged": circ.converged,
    }
    camera_only = isinstance(circ, CameraCircleCalibration)
    if isinstance(circ, CameraCircleCalibration):
        extra["uncorrected_camera_rms_px"] = circ.uncorrected.rms_px
    else:
        extra["uncorrected_camera_rms_px"] = circ.uncorrected.camera_rms_px
        extra["uncorrected_projector_rms_px"] = circ.uncorrected.projector_rms_px
    header = ["round", "camera RMS (px)", "projector RMS (px)", "bias RMS (px)", "bias max (px)", "bias change (px)"]
    rows = [[r.round, r.camera_rms_px, r.projector_rms_px, r.bias_rms_px, r.bias_max_px, r.change_max_px]
            for r in circ.rounds]  # fmt: skip
    if camera_only:
        del header[2]
        for row in rows:
            del row[2]
    table = ReportTable(
        "Circle centre correction (round 0: detected ellipse centres)", tuple(header), tuple(tuple(r) for r in rows)
    )
    return extra, [table]


def _write_rig(
    out: Path,
    result: StereoCalibration | MultiCameraCalibration,
    not_used: dict[str, str],
    options: CalibrationOptions,
    source: str,
    extra: dict[str, Any],
    overwrite: bool,
    fmt: Literal["markdown", "html"],
    tables: Sequence[ReportTable] = (),
    trust: TrustReport | None = None,
) -> tuple[Path, Path]:
    """Write ``rig.json``, ``trust.json`` (with ``trust``) and the report into ``out`` (a new or empty folder unless ``overwrite``).

    The files are written into a staging folder next to ``out`` that replaces ``out`` in one
    step at the end, so an interrupted calibration leaves the previous folder or none.
    """
    staged = StagedDir(out, overwrite=overwrite)
    work = staged.path
    try:
        rig_path, report = _write_rig_files(
            work, result, not_used, options, source, extra, overwrite, fmt, tables, trust
        )
    except BaseException:
        staged.discard()
        raise
    final = staged.commit()
    return final / rig_path.relative_to(work), final / report.relative_to(work)


def _write_rig_files(
    out: Path,
    result: StereoCalibration | MultiCameraCalibration,
    not_used: dict[str, str],
    options: CalibrationOptions,
    source: str,
    extra: dict[str, Any],
    overwrite: bool,
    fmt: Literal["markdown", "html"],
    tables: Sequence[ReportTable] = (),
    trust: TrustReport | None = None,
) -> tuple[Path, Path]:
    rig_path = save_rig_calibration(out / "rig.json", result.to_rig_calibration(source), overwrite=overwrite)
    images: list[tuple[str, str]] = []
    if trust is not None:
        atomic_write_text(out / "trust.json", json.dumps(trust.to_dict(), indent=2) + "\n", overwrite=overwrite)
        tables = [*tables, *trust.tables()]
        if trust.uncertainty is not None:
            plot_uncertainty_map(trust.uncertainty, out / UNCERTAINTY_PLOT, overwrite)
            images.append((UNCERTAINTY_PLOT, "Calibration uncertainty of a point on depth slices of the board volume"))
    report = write_calibration_report(
        out,
        result,
        title="Rig calibration report",
        board_text=options.board.describe(),
        not_used=not_used,
        extra=extra,
        fmt=fmt,
        overwrite=overwrite,
        tables=tables,
        images=images,
    )
    return rig_path, report


def calibrate_rig_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    *,
    projector_size: ImageSize,
    options: CalibrationOptions | None = None,
    codec: Codec | None = None,
    pattern: str = "*.png",
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
    cross_validate: bool = True,
    advise: bool = False,
) -> CalibrationRun:
    """Calibrate a camera and a projector from a folder of calibration sequences.

    Parameters
    ----------
    folder : path-like
        One sub-folder of frames per board pose (SLStudio's ``calseq*`` layout).
    out : path-like or None
        Output folder for ``rig.json`` and the report; ``None`` writes nothing.
    projector_size : ImageSize
    options : CalibrationOptions, optional
        Default: SLStudio's board, :class:`LensModel` defaults, joint refinement.
    codec : Codec, optional
        The codec of the sequences (default: SLStudio's, :func:`slstudio_calibration_codec`).
    pattern : str
        File name pattern of the frames.
    report_format : {"markdown", "html"}
    overwrite : bool
    progress : callable, optional
        ``progress(stage, done, total)``.
    cross_validate : bool
        Hold out each view in turn and measure it with the calibration of the others
        (:func:`~lightscan.calibrate.trust.cross_validate`); a weakly constrained
        calibration also gets pose advice.
    advise : bool
        Advise the board poses to add even when the calibration is not weakly constrained.

    Returns
    -------
    CalibrationRun
        With the :class:`~lightscan.calibrate.trust.TrustReport` (3-D self-check of every
        used view, cross-validation, uncertainty map, pose advice) in ``trust`` and its
        headline figures in ``extra``.

    Raises
    ------
    MissingFileError, InputError, CalibrationError
        Missing folder, mixed image sizes, board not found, too few views.
    """
    from lightscan._core.images import read_image_stack

    options = CalibrationOptions() if options is None else options
    codec = slstudio_calibration_codec(projector_size) if codec is None else codec
    if codec.projector_size != projector_size:
        raise InputError(f"codec: expected a codec for the {projector_size} projector, got {codec.projector_size}")
    seqs = find_sequences(folder)
    sequences = []
    for k, d in enumerate(seqs):
        stack, _ = read_image_stack(d, pattern=pattern, expected_count=codec.n_frames, codec_name=codec.name)
        sequences.append((d.name, stack))
        progress("reading", k + 1, len(seqs))
    views, not_used, size, circle_views = _collect(
        sequences, codec, options, progress, keep_maps=options.corrects_circles
    )
    result, circ, corrected = _calibrate_board(views, circle_views, size, projector_size, options)
    extra, tables = _circle_extra(circ)
    trust, trust_extra = _assess(result, corrected, size, projector_size, options, cross_validate, advise, progress)
    extra.update(trust_extra)
    all_not_used = {**not_used, **result.rejected}
    used = ", ".join(v.name for v in result.views)
    source = f"lightscan calibrate rig: {Path(folder).name}, {options.board.describe()}, views {used}"
    if out is None:
        return CalibrationRun(result, None, None, all_not_used, extra, tuple(views), trust)
    rig_path, report = _write_rig(
        Path(out), result, not_used, options, source, extra, overwrite, report_format, tables, trust
    )
    return CalibrationRun(result, rig_path, report, all_not_used, extra, tuple(views), trust)


def calibrate_camera_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    *,
    options: CalibrationOptions | None = None,
    pattern: str = "*.png",
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
) -> CalibrationRun:
    """Calibrate a camera alone: from images (one per board pose) or sequence sub-folders (their mean frame).

    Writes ``camera.json`` (the :class:`~lightscan.geometry.CameraModel` with its errors) and the report.

    Raises
    ------
    MissingFileError, InputError, CalibrationError
        Missing folder, no images, mixed image sizes, board not found, too few views.
    """
    from lightscan._core.images import read_image, read_image_stack

    options = CalibrationOptions() if options is None else options
    root = Path(folder)
    if not root.is_dir():
        raise MissingFileError(f"folder: calibration folder {str(root)!r} does not exist or is not a folder")
    images = sorted(
        (f for f in root.glob(pattern) if f.is_file() and not f.name.startswith(".")),
        key=lambda f: _natural_key(f.name),
    )
    named: list[tuple[str, np.ndarray]] = []
    if images:
        for k, f in enumerate(images):
            named.append((f.name, read_image(f).astype(np.float32)))
            progress("reading", k + 1, len(images))
    else:
        seqs = find_sequences(root)
        for k, d in enumerate(seqs):
            stack, _ = read_image_stack(d, pattern=pattern)
            named.append((d.name, detection_image(stack)))
            progress("reading", k + 1, len(seqs))
    size = _check_sizes({n: tuple(img.shape[:2]) for n, img in named})
    views, not_used = [], {}
    for n, img in named:
        det = detect_board(img, options.board)
        if det.found:
            views.append(BoardView.from_detection(n, options.board, det))
        else:
            not_used[n] = f"board not found ({det.reason})"
    if not views:
        raise _board_not_found_error(options.board, len(named), not_used)
    calibrate = partial(
        calibrate_camera,
        image_size=size,
        lens_model=options.camera_lens,
        min_views=options.min_views,
        outlier_factor=options.outlier_factor,
    )
    circ = calibrate_camera_circles(views, options.board, calibrate) if options.corrects_circles else None
    result = calibrate(views) if circ is None else circ.result
    extra, tables = _circle_extra(circ)
    all_not_used = {**not_used, **result.rejected}
    if out is None:
        return CalibrationRun(result, None, None, all_not_used, extra, tuple(views))
    staged = StagedDir(Path(out), overwrite=overwrite)  # put in place in one step at the end
    out_dir = staged.path
    doc = {
        "format": "lightscan-camera",
        "version": 1,
        "camera": result.camera.to_dict(),
        "rms_px": result.rms_px,
        "views": list(result.view_names),
        "not_used": all_not_used,
        "board": options.board.to_dict(),
    }
    try:
        cam_path = atomic_write_text(out_dir / "camera.json", json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
        report = write_calibration_report(
            out_dir,
            result,
            title="Camera calibration report",
            board_text=options.board.describe(),
            not_used=not_used,
            extra=extra,
            fmt=report_format,
            overwrite=overwrite,
            tables=tables,
        )
    except BaseException:
        staged.discard()
        raise
    final = staged.commit()
    cam_path, report = final / cam_path.relative_to(out_dir), final / report.relative_to(out_dir)
    return CalibrationRun(result, cam_path, report, all_not_used, extra, tuple(views))


def truth_comparison(result: StereoCalibration, truth: RigModel, camera_index: int = 0) -> dict[str, float]:
    """Errors of a camera-projector calibration against the true rig (relative focal errors, px, mm, degrees)."""
    cam, proj = truth.cameras[camera_index], truth.projector
    pfc = truth.proj_from_cam(camera_index)
    d_rot = result.proj_from_cam.rotation @ pfc.rotation.T
    angle = float(np.degrees(np.arccos(np.clip((np.trace(d_rot) - 1) / 2, -1.0, 1.0))))
    b_true = float(np.linalg.norm(pfc.translation_mm))
    return {
        "camera_fx_rel_error": result.camera.fx / cam.fx - 1,
        "camera_fy_rel_error": result.camera.fy / cam.fy - 1,
        "camera_cx_error_px": result.camera.cx - cam.cx,
        "camera_cy_error_px": result.camera.cy - cam.cy,
        "projector_fx_rel_error": result.projector.fx / proj.fx - 1,
        "projector_fy_rel_error": result.projector.fy / proj.fy - 1,
        "projector_cx_error_px": result.projector.cx - proj.cx,
        "projector_cy_error_px": result.projector.cy - proj.cy,
        "baseline_rel_error": result.baseline_mm / b_true - 1,
        "translation_error_mm": float(np.linalg.norm(result.proj_from_cam.translation_mm - pfc.translation_mm)),
        "rotation_error_deg": angle,
    }


def calibrate_virtual(
    out: str | os.PathLike[str] | None,
    *,
    rig: RigModel | None = None,
    n_views: int = 10,
    options: CalibrationOptions | None = None,
    codec: Codec | None = None,
    rng: np.random.Generator | int | None = 0,
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
    cross_validate: bool = False,
    advise: bool = False,
) -> CalibrationRun:
    """Calibrate the virtual rig from board captures rendered live, and compare with its true parameters.

    Parameters
    ----------
    out : path-like or None
    rig : RigModel, optional
        The true rig (default: :func:`~lightscan.sim.scaled_rig_model` ``(0.5)``, 640x512 camera).
    n_views : int
        Board poses (drawn with :func:`~lightscan.sim.board.random_board_poses`).
    options : CalibrationOptions, optional
        Default: a 9 x 7 checkerboard with 12 mm squares.
    codec : Codec, optional
        Patterns (default: Gray code on both axes with inverses).
    rng : Generator, int or None
        Poses and camera noise.
    cross_validate : bool
        Hold out each view in turn (off by default here: it re-runs the calibration once per view).
    advise : bool
        Advise the board poses to add.

    Returns
    -------
    CalibrationRun
        ``trust`` holds the 3-D self-check (and cross-validation, uncertainty, advice), its
        headline figures are in ``extra``. ``extra`` also holds the errors against the true rig (see :func:`truth_comparison`) and
        the error of the features against their true pixels (``corner_detection_rms_px``,
        ``projector_corner_rms_px``). For circle grids with the correction also: the same
        errors from the detected ellipse centres (``uncorrected_*``), the bias subtracted
        (``circle_bias_rms_px``, ``circle_bias_max_px``), the true bias and what is left of
        it (:func:`circle_bias_truth`), and the rounds.

    Raises
    ------
    InputError, CalibrationError
        Bad arguments, a board too big for the fields of view, too few usable views.
    """
    from lightscan._core.validation import as_rng
    from lightscan.patterns.registry import codec_from_name
    from lightscan.sim.board import random_board_poses, render_calibration_captures
    from lightscan.sim.default_rig import scaled_rig_model

    gen = as_rng(rng)
    rig = scaled_rig_model(0.5) if rig is None else rig
    options = CalibrationOptions(board=Board("checkerboard", 9, 7, 12.0)) if options is None else options
    codec = codec_from_name("gray", rig.projector.size, axes="uv") if codec is None else codec
    poses = random_board_poses(rig, options.board, n_views, rng=gen)
    captures = render_calibration_captures(
        rig, options.board, poses, codec, rng=gen, progress=lambda d, t: progress("rendering", d, t)
    )
    sequences = [(v.name, v.stacks[0]) for v in captures.views]
    views, not_used, size, circle_views = _collect(
        sequences, codec, options, progress, keep_maps=options.corrects_circles
    )
    result, circ, corrected = _calibrate_board(views, circle_views, size, rig.projector.size, options)
    circle_extra, tables = _circle_extra(circ)
    extra: dict[str, Any] = dict(truth_comparison(result, rig))
    errs = feature_errors(corrected, captures)
    extra["corner_detection_rms_px"] = errs["camera_rms_px"]
    extra["projector_corner_rms_px"] = errs["projector_rms_px"]
    if circ is not None:
        before = feature_errors(list(circ.uncorrected_views), captures)
        extra["uncorrected_detection_rms_px"] = before["camera_rms_px"]
        extra["uncorrected_projector_corner_rms_px"] = before["projector_rms_px"]
        extra.update(circle_extra)
        extra.update(circle_bias_truth(circ, captures))
    trust, trust_extra = _assess(result, corrected, size, rig.projector.size, options, cross_validate, advise, progress)
    extra.update(trust_extra)
    all_not_used = {**not_used, **result.rejected}
    if out is None:
        return CalibrationRun(result, None, None, all_not_used, extra, tuple(views), trust)
    source = f"lightscan calibrate virtual: {n_views} rendered views, {options.board.describe()}, codec {codec.name}"
    rig_path, report = _write_rig(
        Path(out), result, not_used, options, source, extra, overwrite, report_format, tables, trust
    )
    return CalibrationRun(result, rig_path, report, all_not_used, extra, tuple(views), trust)


def _truth_for(view: ProjectorView, truth: Any, camera_index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """True camera and projector pixels of a view's points, in the view's numbering (a half turn undone)."""
    t_img = truth.image_points[camera_index]
    t_prj = truth.projector_points
    if np.nanmax(np.abs(view.image_points - t_img)) > 1.0:  # a symmetric board numbered from the other end
        t_img, t_prj = t_img[::-1], t_prj[::-1]
    return t_img, t_prj


def circle_bias_truth(circ: CircleCalibration, captures: Any, camera_index: int = 0) -> dict[str, float]:
    """The estimated circle-centre bias against the true one (virtual rig), in px.

    Returns
    -------
    dict
        ``true_circle_bias_rms_px`` (the bias of the detected ellipse centres under the
        true camera and board poses: what is left without the correction) and
        ``residual_circle_bias_rms_px`` (true minus subtracted bias: what is left with it).

    Raises
    ------
    InputError
        A view that is not in ``captures``.
    """
    from lightscan.calibrate.circles import circle_centre_bias

    rig, board = captures.rig, captures.board
    truth_by_name = {v.name: v for v in captures.views}
    true_b, resid = [], []
    for view, used_bias in zip(circ.uncorrected_views, circ.camera_bias_px, strict=True):
        if view.name not in truth_by_name:
            raise InputError(f"circ: view {view.name!r} is not one of the rendered views {sorted(truth_by_name)}")
        t = truth_by_name[view.name]
        cam_from_board = rig.cams_from_world[camera_index] @ t.world_from_board
        b = circle_centre_bias(
            rig.cameras[camera_index], cam_from_board, board.object_points(), board.circle_radius_mm()
        )
        if np.nanmax(np.abs(view.image_points - t.image_points[camera_index])) > 1.0:
            b = b[::-1]
        true_b.append(b)
        resid.append(b - used_bias)

    def rms(parts: list[np.ndarray]) -> float:
        d = np.concatenate(parts)
        return float(np.sqrt(np.nanmean(np.sum(d**2, axis=1))))

    return {"true_circle_bias_rms_px": rms(true_b), "residual_circle_bias_rms_px": rms(resid)}


def feature_errors(views: Sequence[ProjectorView], captures: Any, camera_index: int = 0) -> dict[str, float]:
    """Errors of the board features against the virtual rig's truth (px): RMS and 95th percentile of the distance.

    Parameters
    ----------
    views : sequence of ProjectorView
        Board views named as the rendered views of ``captures``.
    captures : CalibrationCaptureSet
        The rendered capture set with its ground truth (:func:`~lightscan.sim.board.render_calibration_captures`).
    camera_index : int

    Returns
    -------
    dict
        ``camera_rms_px``, ``camera_p95_px`` (detected or corrected camera points),
        ``projector_rms_px``, ``projector_p95_px`` (projector coordinates read at them,
        over the points read) and ``n_camera_points``, ``n_projector_points``.

    Raises
    ------
    InputError
        A view that is not in ``captures``.
    """
    truth_by_name = {v.name: v for v in captures.views}
    cam, prj = [], []
    for v in views:
        if v.name not in truth_by_name:
            raise InputError(f"views: view {v.name!r} is not one of the rendered views {sorted(truth_by_name)}")
        t_img, t_prj = _truth_for(v, truth_by_name[v.name], camera_index)
        cam.append(np.linalg.norm(v.image_points - t_img, axis=1))
        prj.append(np.linalg.norm((v.projector_points - t_prj)[v.projector_valid], axis=1))
    dc = np.concatenate(cam) if cam else np.zeros(0)
    dc = dc[np.isfinite(dc)]
    dp = np.concatenate(prj) if prj else np.zeros(0)

    def rms(d: np.ndarray) -> float:
        return float(np.sqrt(np.mean(d**2))) if len(d) else float("nan")

    def p95(d: np.ndarray) -> float:
        return float(np.percentile(d, 95)) if len(d) else float("nan")

    return {
        "camera_rms_px": rms(dc),
        "camera_p95_px": p95(dc),
        "projector_rms_px": rms(dp),
        "projector_p95_px": p95(dp),
        "n_camera_points": float(len(dc)),
        "n_projector_points": float(len(dp)),
    }


# -- chessboard vs circle grid under projected codes (virtual rig) ------------------------------------------------------
#: Codecs of :func:`compare_boards`: the phase calibration codec (:func:`slstudio_calibration_codec`) and the Gray code.
COMPARISON_CODECS = ("phase", "gray")
#: How the features of a row of :func:`compare_boards` were read.
COMPARISON_METHODS = ("corners", "circles_as_corners", "circles", "circles_corrected")


@dataclass(frozen=True)
class BoardComparisonRow:
    """One board, codec and reading method of :func:`compare_boards`, against the virtual rig's truth.

    Attributes
    ----------
    board : str
        The board (:meth:`Board.describe`).
    codec : {"phase", "gray"}
    method : {"corners", "circles_as_corners", "circles", "circles_corrected"}
        ``corners``: checkerboard corners, projector read by the local polynomial;
        ``circles_as_corners``: circle (ellipse) centres read in the projector as corners are
        (the whole window, the dark disc included, contrast weights); ``circles``: ellipse
        centres, projector fitted over the bright ring (:func:`~lightscan.calibrate.circles.circle_centres_in_projector`);
        ``circles_corrected``: as ``circles`` with the perspective bias corrected.
    camera_feature_rms_px, camera_feature_p95_px : float
        Distance of the camera feature points from their true pixels (px): RMS and 95th percentile.
    projector_feature_rms_px, projector_feature_p95_px : float
        Likewise for the projector coordinates read at them (projector px).
    camera_rms_px, projector_rms_px : float
        Reprojection RMS of the calibration from these features (px).
    camera_focal_rel_error, projector_focal_rel_error : float
        Largest of ``|fx / fx_true - 1|``, ``|fy / fy_true - 1|``.
    camera_principal_error_px, projector_principal_error_px : float
        Distance of the calibrated principal point from the true one (px).
    """

    board: str
    codec: str
    method: str
    camera_feature_rms_px: float
    camera_feature_p95_px: float
    projector_feature_rms_px: float
    projector_feature_p95_px: float
    camera_rms_px: float
    projector_rms_px: float
    camera_focal_rel_error: float
    projector_focal_rel_error: float
    camera_principal_error_px: float
    projector_principal_error_px: float

    def __post_init__(self) -> None:
        check_choice(self.codec, COMPARISON_CODECS, "BoardComparisonRow.codec")
        check_choice(self.method, COMPARISON_METHODS, "BoardComparisonRow.method")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class BoardComparison:
    """The outcome of :func:`compare_boards`: one row per codec and reading method.

    Attributes
    ----------
    rows : tuple of BoardComparisonRow
    n_views : int
        Board poses, the same for every board.
    """

    rows: tuple[BoardComparisonRow, ...]
    n_views: int

    def row(self, codec: str, method: str) -> BoardComparisonRow:
        """The row of ``codec`` and ``method``.

        Raises
        ------
        InputError
            No such row.
        """
        for r in self.rows:
            if r.codec == codec and r.method == method:
                return r
        have = ", ".join(f"{r.codec}/{r.method}" for r in self.rows)
        raise InputError(f"row: no comparison row {codec}/{method}; the rows are {have}")

    def to_dict(self) -> dict[str, Any]:
        return {"format": "lightscan-board-comparison", "version": 1, "n_views": self.n_views,
                "rows": [r.to_dict() for r in self.rows]}  # fmt: skip


def _comparison_row(
    board: Board, codec: str, method: str, views: Sequence[ProjectorView], result: StereoCalibration, captures: Any
) -> BoardComparisonRow:
    errs = feature_errors(views, captures)
    t = truth_comparison(result, captures.rig)
    return BoardComparisonRow(
        board=board.describe(),
        codec=codec,
        method=method,
        camera_feature_rms_px=errs["camera_rms_px"],
        camera_feature_p95_px=errs["camera_p95_px"],
        projector_feature_rms_px=errs["projector_rms_px"],
        projector_feature_p95_px=errs["projector_p95_px"],
        camera_rms_px=result.camera_rms_px,
        projector_rms_px=result.projector_rms_px,
        camera_focal_rel_error=max(abs(t["camera_fx_rel_error"]), abs(t["camera_fy_rel_error"])),
        projector_focal_rel_error=max(abs(t["projector_fx_rel_error"]), abs(t["projector_fy_rel_error"])),
        camera_principal_error_px=float(np.hypot(t["camera_cx_error_px"], t["camera_cy_error_px"])),
        projector_principal_error_px=float(np.hypot(t["projector_cx_error_px"], t["projector_cy_error_px"])),
    )


def compare_boards(
    *,
    rig: RigModel | None = None,
    checkerboard: Board | None = None,
    circles: Board | None = None,
    n_views: int = 10,
    codecs: Sequence[str] = COMPARISON_CODECS,
    options: CalibrationOptions | None = None,
    rng: np.random.Generator | int | None = 0,
    progress: Progress = _no_progress,
) -> BoardComparison:
    """Checkerboard corners against circle-grid centres under projected codes, on the virtual rig.

    Both boards are rendered at the same poses (drawn for the checkerboard, whose outline
    holds the circle grid's) with the same camera noise, under each codec; each set is
    calibrated, and the camera and projector feature points are compared with the truth.

    Parameters
    ----------
    rig : RigModel, optional
        Default :func:`~lightscan.sim.scaled_rig_model` ``(0.5)``.
    checkerboard, circles : Board, optional
        Default: a 9 x 7 checkerboard (12 mm squares) and a 9 x 7 circle grid (12 mm pitch):
        the same number of features at the same spacing.
    n_views : int
    codecs : sequence of {"phase", "gray"}
        ``"phase"``: :func:`slstudio_calibration_codec` (3-step phase, 16 periods + cue);
        ``"gray"``: Gray code on both axes with inverses.
    options : CalibrationOptions, optional
        Lens models, refinement (the board is replaced).
    rng : Generator, int or None
        Poses and camera noise.

    Returns
    -------
    BoardComparison
        Per codec the rows ``corners``, ``circles_as_corners``, ``circles``, ``circles_corrected``.

    Raises
    ------
    InputError
        Boards of the wrong kind, unknown codecs, a circle grid that sticks out of the checkerboard.
    CalibrationError
        A calibration failed.
    """
    from dataclasses import replace

    from lightscan._core.validation import as_rng
    from lightscan.patterns.registry import codec_from_name
    from lightscan.sim.board import random_board_poses, render_calibration_captures
    from lightscan.sim.default_rig import scaled_rig_model

    rig = scaled_rig_model(0.5) if rig is None else rig
    checker = Board("checkerboard", 9, 7, 12.0) if checkerboard is None else checkerboard
    circ_board = Board("circles", 9, 7, 12.0) if circles is None else circles
    if checker.kind != "checkerboard":
        raise InputError(f"checkerboard: expected a checkerboard, got a {checker.kind!r} board")
    if circ_board.kind not in CIRCLE_KINDS:
        raise InputError(
            f"circles: expected a circle grid ({', '.join(CIRCLE_KINDS)}), got a {circ_board.kind!r} board"
        )
    cx0, cx1, cy0, cy1 = checker.extent_mm()
    ox0, ox1, oy0, oy1 = circ_board.extent_mm()
    if ox0 < cx0 or ox1 > cx1 or oy0 < cy0 or oy1 > cy1:
        raise InputError(
            f"circles: the {circ_board.describe()} board must fit inside the {checker.describe()} board's outline "
            "(the poses are drawn for the checkerboard)"
        )
    codecs = list(codecs)
    for c in codecs:
        check_choice(c, COMPARISON_CODECS, "codecs")
    base = CalibrationOptions() if options is None else options
    gen = as_rng(rng)
    poses = random_board_poses(rig, checker, n_views, rng=gen)
    noise_seed = int(gen.integers(2**31))
    rows: list[BoardComparisonRow] = []
    for ci, name in enumerate(codecs):
        codec = (
            slstudio_calibration_codec(rig.projector.size)
            if name == "phase"
            else codec_from_name("gray", rig.projector.size, axes="uv")
        )
        for bi, board in enumerate((checker, circ_board)):
            opts = replace(base, board=board, circle_correction=True)
            captures = render_calibration_captures(rig, board, poses, codec, rng=noise_seed)
            progress("comparison", 2 * ci + bi + 1, 2 * len(codecs))
            seqs = [(v.name, v.stacks[0]) for v in captures.views]
            views, _not_used, size, circle_views = _collect(seqs, codec, opts, _no_progress, keep_maps=True)
            if board.kind == "checkerboard":
                result = _calibrate_pair(views, size, rig.projector.size, opts)
                rows.append(_comparison_row(board, name, "corners", views, result, captures))
                continue
            as_corners = []
            for cv in circle_views:
                local = cv.detected_points - np.asarray(cv.origin, dtype=np.float64)
                pc = projector_corners(cv.correspondence, local, method=opts.corner_method, window_px=opts.window_px)
                as_corners.append(ProjectorView(cv.name, cv.object_points, cv.detected_points, pc.points))
            result = _calibrate_pair(as_corners, size, rig.projector.size, opts)
            rows.append(_comparison_row(board, name, "circles_as_corners", as_corners, result, captures))
            calibrate = partial(_calibrate_pair, size=size, projector_size=rig.projector.size, options=opts)
            circ = calibrate_circles(circle_views, board, calibrate)
            rows.append(_comparison_row(board, name, "circles", circ.uncorrected_views, circ.uncorrected, captures))
            rows.append(_comparison_row(board, name, "circles_corrected", circ.views, circ.result, captures))
    return BoardComparison(tuple(rows), len(poses))
