"""Multi-camera calibration workflows: several cameras sharing one projector, to one rig file and one report.

A rig of several cameras around one projector is calibrated from the same board
poses seen by every camera at once: each camera's sequences are decoded as in the
single-camera workflow (:func:`~lightscan.calibrate.workflow.collect_projector_views`),
the views are matched across cameras by name into
:class:`~lightscan.calibrate.multi.MultiView` s, and
:func:`~lightscan.calibrate.multi.calibrate_multi_camera` puts every camera and the
projector into camera 0's frame.

Disk layout
-----------
One folder per camera, ``cam0``, ``cam1``, ..., each laid out as a single-camera
calibration folder, with the same sequence names in every camera::

    calibration/
      cam0/calseq1/frameSeq_00.png ...   cam0/calseq2/...
      cam1/calseq1/frameSeq_00.png ...   cam1/calseq2/...

A camera that did not find the board in a view (or has no folder for that sequence)
takes no part in that view; the report names it with the reason.

Matching the numbering of symmetric boards
------------------------------------------
A checkerboard or a symmetric circle grid is the same after a half turn, so two cameras
may number its corners from opposite ends. Every camera reads the projector coordinates
of the corners, and one physical corner has one projector coordinate: each camera's
numbering is turned to the one whose projector coordinates agree with the first camera
that found the board in that view.

Outputs (in ``out``): ``rig.json`` with every camera (world frame = camera 0) and the
report (:mod:`lightscan.calibrate.report`) with the errors of each device, the views
each camera did not use and, for the virtual rig, the errors of each device against
the truth.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.boards import Board
from lightscan._core.errors import InputError, LightscanError, MissingFileError
from lightscan._core.files import ensure_new_dir
from lightscan._core.types import ImageSize
from lightscan.calibrate.multi import MultiCameraCalibration, MultiView, calibrate_multi_camera
from lightscan.calibrate.projector import ProjectorView
from lightscan.calibrate.report import ReportTable
from lightscan.calibrate.workflow import (
    CalibrationOptions,
    Progress,
    _natural_key,
    _no_progress,
    _write_rig,
    collect_projector_views,
    find_sequences,
    slstudio_calibration_codec,
)
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns._base import Codec

__all__ = [
    "DeviceTruthErrors",
    "MultiCalibrationRun",
    "calibrate_multi_rig_folder",
    "calibrate_multi_sequences",
    "calibrate_virtual_multi",
    "collect_multi_views",
    "find_camera_folders",
    "multi_truth_comparison",
]

_CAM_FOLDER = re.compile(r"cam(\d+)")
#: Fewest board points the cameras of one view must share (a homography needs 4; 6 as for ChArUco detections).
MIN_SHARED_POINTS = 6


@dataclass(frozen=True)
class DeviceTruthErrors:
    """Errors of one calibrated device against the true rig, with the pose in camera 0's frame.

    Attributes
    ----------
    device : str
        ``"camera 0"``, ``"camera 1"``, ..., ``"projector"``.
    fx_error_pct, fy_error_pct : float
        Relative focal-length errors (%).
    cx_error_px, cy_error_px : float
        Principal point errors (px).
    position_error_mm : float
        Distance between the estimated and the true centre of the device in camera 0's frame
        (0 for camera 0, which defines the frame).
    rotation_error_deg : float
        Angle of the rotation between the estimated and the true orientation in camera 0's frame.
    """

    device: str
    fx_error_pct: float
    fy_error_pct: float
    cx_error_px: float
    cy_error_px: float
    position_error_mm: float
    rotation_error_deg: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "device": self.device,
            "fx_error_pct": self.fx_error_pct,
            "fy_error_pct": self.fy_error_pct,
            "cx_error_px": self.cx_error_px,
            "cy_error_px": self.cy_error_px,
            "position_error_mm": self.position_error_mm,
            "rotation_error_deg": self.rotation_error_deg,
        }


@dataclass(frozen=True, eq=False)
class MultiCalibrationRun:
    """What a multi-camera calibration workflow produced.

    Attributes
    ----------
    result : MultiCameraCalibration
    calibration_path : Path or None
        ``rig.json`` (``None`` when nothing was written).
    report_path : Path or None
    not_used : dict of str to str
        ``"camera i / view"`` left out, with the reason (before and during the calibration).
    extra : dict
        Further figures (virtual rig: the detection errors of the corners of each camera).
    truth : tuple of DeviceTruthErrors
        Virtual rig: the errors of each camera and of the projector; empty otherwise.
    views : tuple of MultiView
        The matched views the calibration started from.
    """

    result: MultiCameraCalibration
    calibration_path: Path | None
    report_path: Path | None
    not_used: dict[str, str]
    extra: dict[str, Any] = field(default_factory=dict)
    truth: tuple[DeviceTruthErrors, ...] = ()
    views: tuple[MultiView, ...] = ()


# -- disk layout --------------------------------------------------------------------------------------------------------
def find_camera_folders(root: str | os.PathLike[str], n_cameras: int | None = None) -> list[Path]:
    """The camera folders ``cam0``, ``cam1``, ... of a multi-camera calibration folder.

    Parameters
    ----------
    root : path-like
    n_cameras : int, optional
        Expect exactly the folders ``cam0`` .. ``cam{n-1}`` (others are ignored). Default:
        detect them; a folder without any ``cam<i>`` sub-folder is a single-camera folder.

    Returns
    -------
    list of Path
        ``cam0``, ``cam1``, ... in camera order; empty when ``n_cameras`` is None and
        ``root`` has no ``cam<i>`` sub-folder.

    Raises
    ------
    MissingFileError
        ``root`` is not a folder, or a camera folder is missing (e.g. ``cam0`` and ``cam2``
        without ``cam1``).
    InputError
        ``n_cameras`` is not a positive integer.
    """
    p = Path(root)
    if not p.is_dir():
        raise MissingFileError(f"folder: calibration folder {str(p)!r} does not exist or is not a folder")
    if n_cameras is not None and (
        isinstance(n_cameras, bool) or not isinstance(n_cameras, (int, np.integer)) or n_cameras < 1
    ):
        raise InputError(f"n_cameras: expected a positive integer, got {n_cameras!r}")
    found: dict[int, Path] = {}
    for d in p.iterdir():
        m = _CAM_FOLDER.fullmatch(d.name)
        if m and d.is_dir():
            found.setdefault(int(m.group(1)), d)
    if n_cameras is None:
        if not found:
            return []
        n = max(found) + 1
    else:
        n = int(n_cameras)
    missing = [f"cam{k}" for k in range(n) if k not in found]
    if missing:
        have = ", ".join(f"cam{k}" for k in sorted(found)) or "none"
        raise MissingFileError(
            f"folder: expected camera folders cam0 .. cam{n - 1} in {str(p)!r}, "
            f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} missing (found: {have})"
        )
    return [found[k] for k in range(n)]


def _read_camera_sequences(
    cam_dirs: Sequence[Path], codec: Codec, pattern: str, progress: Progress
) -> list[list[tuple[str, np.ndarray]]]:
    """Read every camera's sequences, after checking that the cameras share sequences with equal frame counts."""
    from lightscan._core.images import read_image_stack

    per_cam = [find_sequences(d) for d in cam_dirs]
    names = [{s.name for s in seqs} for seqs in per_cam]
    common = set.intersection(*names)
    if not common:
        listing = "; ".join(
            f"{d.name} has {', '.join(sorted(n, key=_natural_key))}" for d, n in zip(cam_dirs, names, strict=True)
        )
        raise InputError(
            f"folder: the cameras share no sequence; expected the same sequence names in every camera folder ({listing})"
        )
    for name in sorted(common, key=_natural_key):
        counts = [
            sum(1 for f in (d / name).glob(pattern) if f.is_file() and not f.name.startswith(".")) for d in cam_dirs
        ]
        if len(set(counts)) > 1:
            what = ", ".join(f"{d.name}/{name} has {c}" for d, c in zip(cam_dirs, counts, strict=True))
            raise InputError(
                f"folder: expected the same number of frames of sequence {name!r} in every camera "
                f"({codec.n_frames} for codec {codec.name!r}), got: {what}"
            )
    total = sum(len(s) for s in per_cam)
    done = 0
    out = []
    for seqs in per_cam:
        stacks = []
        for d in seqs:
            stack, _ = read_image_stack(d, pattern=pattern, expected_count=codec.n_frames, codec_name=codec.name)
            stacks.append((d.name, stack))
            done += 1
            progress("reading", done, total)
        out.append(stacks)
    return out


# -- matching views across cameras --------------------------------------------------------------------------------------
def _board_ids(board: Board, view: ProjectorView) -> np.ndarray:
    """The index into ``board.object_points()`` of each point of ``view`` (its object points are copies of them)."""
    obj = board.object_points()
    d = np.abs(view.object_points[:, None, :] - obj[None, :, :]).sum(axis=2)
    ids = np.argmin(d, axis=1)
    if np.any(d[np.arange(len(ids)), ids] > 1e-6 * max(1.0, board.pitch_mm)):
        raise InputError(f"view {view.name!r}: its object points are not points of the {board.describe()} board")
    return ids


def _symmetries(board: Board) -> list[np.ndarray]:
    """Renumberings of the board's points that give the same printed board (identity first)."""
    n = board.n_points
    perms = [np.arange(n)]
    if board.kind in ("checkerboard", "circles"):
        perms.append(np.arange(n)[::-1].copy())  # half turn
        cols, rows = board.pattern_size
        if cols == rows:  # a square grid also looks the same after a quarter turn
            grid = np.arange(n).reshape(rows, cols)
            perms.append(np.rot90(grid, 1).reshape(-1).copy())
            perms.append(np.rot90(grid, 3).reshape(-1).copy())
    return perms


def _align_numbering(
    ref_ids: np.ndarray, ref_proj: np.ndarray, ids: np.ndarray, proj: np.ndarray, board: Board
) -> np.ndarray:
    """Renumber ``ids`` (with projector coordinates ``proj``) into the reference camera's numbering.

    Each symmetry ``perm`` of the board is tried as "this camera calls the reference's point
    ``k`` by ``perm[k]``"; the one whose projector coordinates agree best (median distance over
    the points both decoded) wins. Without any common decoded point the numbering is kept.
    """
    ref = np.full((board.n_points, 2), np.nan)
    ref[ref_ids] = ref_proj
    best, best_cost = np.arange(board.n_points), np.inf
    for perm in _symmetries(board):
        inv = np.argsort(perm)
        mine = np.full((board.n_points, 2), np.nan)
        mine[inv[ids]] = proj
        dist = np.linalg.norm(mine - ref, axis=1)
        dist = dist[np.isfinite(dist)]
        cost = float(np.median(dist)) if len(dist) else np.inf
        if cost < best_cost:
            best, best_cost = perm, cost
    return np.argsort(best)[ids]


def collect_multi_views(
    sequences: Sequence[Sequence[tuple[str, np.ndarray]]],
    codec: Codec,
    options: CalibrationOptions,
    *,
    progress: Progress = _no_progress,
) -> tuple[list[MultiView], dict[str, str], list[ImageSize]]:
    """Find the board and read projector coordinates in every camera's sequences, and match the views by name.

    Parameters
    ----------
    sequences : sequence of sequence of (name, (T, H, W) stack)
        Per camera, its sequences. The same board pose has the same name in every camera.
    codec : Codec
    options : CalibrationOptions

    Returns
    -------
    views : list of MultiView
        One per sequence name (natural order), with ``None`` for the cameras that did not
        find the board; the object points are those every camera that found it shares.
    not_used : dict of str to str
        ``"camera i / name"`` to the reason (board not found, no such sequence, ...).
    image_sizes : list of ImageSize
        One per camera.

    Raises
    ------
    InputError
        No camera, no sequence shared by every camera, mixed image sizes or a wrong number
        of frames in a camera (the camera is named).
    CalibrationError
        A camera found the board in none of its sequences (the camera is named).
    """
    per_cam = [list(s) for s in sequences]
    if not per_cam:
        raise InputError("sequences: expected the sequences of at least one camera, got none")
    names_per_cam = [[name for name, _ in seqs] for seqs in per_cam]
    common = set.intersection(*(set(n) for n in names_per_cam))
    if not common:
        raise InputError(
            "sequences: the cameras share no sequence name; expected the same board poses in every camera, got "
            + "; ".join(f"camera {i}: {', '.join(n) or 'none'}" for i, n in enumerate(names_per_cam))
        )
    all_names = sorted({n for ns in names_per_cam for n in ns}, key=_natural_key)
    board = options.board
    not_used: dict[str, str] = {}
    found: list[dict[str, tuple[np.ndarray, ProjectorView]]] = []
    sizes = []
    for i, seqs in enumerate(per_cam):

        def camera_progress(stage: str, done: int, total: int, i: int = i) -> None:
            progress(f"camera {i}", done, total)

        try:
            views, missed, size = collect_projector_views(seqs, codec, options, progress=camera_progress)
        except LightscanError as exc:
            raise type(exc)(f"camera {i}: {exc}") from None
        sizes.append(size)
        found.append({v.name: (_board_ids(board, v), v) for v in views})
        for name in all_names:
            if name in missed:
                not_used[f"camera {i} / {name}"] = missed[name]
            elif name not in names_per_cam[i]:
                not_used[f"camera {i} / {name}"] = "no sequence of this name for this camera"
    out = []
    for name in all_names:
        seen = [i for i in range(len(per_cam)) if name in found[i]]
        if not seen:
            continue
        ref_ids, ref_view = found[seen[0]][name]
        ids_of = {seen[0]: ref_ids}
        for i in seen[1:]:
            ids, v = found[i][name]
            ids_of[i] = _align_numbering(ref_ids, ref_view.projector_points, ids, v.projector_points, board)
        shared = sorted(set.intersection(*(set(ids_of[i].tolist()) for i in seen)))
        if len(shared) < MIN_SHARED_POINTS:
            for i in seen:
                not_used[f"camera {i} / {name}"] = (
                    f"the cameras share only {len(shared)} board points in this view, need {MIN_SHARED_POINTS}"
                )
            continue
        shared_ids = np.asarray(shared)
        imgs: list[np.ndarray | None] = [None] * len(per_cam)
        prjs: list[np.ndarray | None] = [None] * len(per_cam)
        for i in seen:
            v = found[i][name][1]
            row = {int(k): r for r, k in enumerate(ids_of[i])}
            take = np.array([row[int(k)] for k in shared_ids])
            imgs[i] = v.image_points[take]
            prjs[i] = v.projector_points[take]
        out.append(MultiView(name, board.object_points()[shared_ids], tuple(imgs), tuple(prjs)))
    return out, not_used, sizes


# -- calibration --------------------------------------------------------------------------------------------------------
def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation ``a @ b.T`` (deg), accurate for small angles too (atan2 of its sine and cosine)."""
    d = a @ b.T
    sin2 = np.linalg.norm([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    return float(np.degrees(np.arctan2(sin2, np.trace(d) - 1)))


def _check_out(out: str | os.PathLike[str] | None, overwrite: bool) -> None:
    """Refuse an existing output before the (long) calibration, as writing it would (nothing is created)."""
    if out is not None and (Path(out).exists() or Path(out).is_symlink()):
        ensure_new_dir(out, overwrite=overwrite)


def multi_truth_comparison(result: MultiCameraCalibration | RigModel, truth: RigModel) -> tuple[DeviceTruthErrors, ...]:
    """Errors of each calibrated camera and of the projector against the true rig, in camera 0's frame.

    Parameters
    ----------
    result : MultiCameraCalibration or RigModel
    truth : RigModel
        The true rig, with as many cameras (any world frame: poses are compared in camera 0's).

    Returns
    -------
    tuple of DeviceTruthErrors
        ``camera 0``, ``camera 1``, ..., then ``projector``.

    Raises
    ------
    InputError
        Different camera counts.
    """
    est = result.rig if isinstance(result, MultiCameraCalibration) else result
    if len(est.cameras) != len(truth.cameras):
        raise InputError(f"truth: expected a rig with {len(est.cameras)} cameras, got {len(truth.cameras)}")

    def cam0_from(rig: RigModel, device_from_world: Pose) -> Pose:
        return rig.cams_from_world[0] @ device_from_world.inverse()

    devices = [(f"camera {i}", est.cameras[i], truth.cameras[i], i) for i in range(len(est.cameras))]
    devices.append(("projector", est.projector, truth.projector, -1))
    out = []
    for name, m, t, i in devices:
        pe = cam0_from(est, est.proj_from_world if i < 0 else est.cams_from_world[i])
        pt = cam0_from(truth, truth.proj_from_world if i < 0 else truth.cams_from_world[i])
        out.append(
            DeviceTruthErrors(
                name,
                100.0 * (m.fx / t.fx - 1),
                100.0 * (m.fy / t.fy - 1),
                m.cx - t.cx,
                m.cy - t.cy,
                float(np.linalg.norm(pe.translation_mm - pt.translation_mm)),
                _angle_deg(pe.rotation, pt.rotation),
            )
        )
    return tuple(out)


_TRUTH_HEADER = (
    "device",
    "fx error (%)",
    "fy error (%)",
    "cx error (px)",
    "cy error (px)",
    "position error (mm)",
    "rotation error (deg)",
)


def _truth_table(rows: Sequence[DeviceTruthErrors]) -> ReportTable:
    return ReportTable(
        "Errors against the true rig (poses in camera 0's frame)",
        _TRUTH_HEADER,
        tuple(tuple(r.to_dict().values()) for r in rows),
    )


def _calibrate(
    views: list[MultiView], sizes: list[ImageSize], projector_size: ImageSize, options: CalibrationOptions
) -> MultiCameraCalibration:
    return calibrate_multi_camera(
        views,
        sizes,
        projector_size,
        camera_lens=options.camera_lens,
        projector_lens=options.projector_lens,
        min_views=options.min_views,
        outlier_factor=options.outlier_factor,
    )


def _merged_not_used(not_used: dict[str, str], result: MultiCameraCalibration) -> dict[str, str]:
    out = dict(not_used)
    for k, v in result.rejected.items():
        out.setdefault(k, v)
    return out


def calibrate_multi_sequences(
    sequences: Sequence[Sequence[tuple[str, np.ndarray]]],
    out: str | os.PathLike[str] | None,
    *,
    projector_size: ImageSize,
    codec: Codec,
    options: CalibrationOptions | None = None,
    source: str = "",
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
) -> MultiCalibrationRun:
    """Calibrate several cameras and the projector from the decoded-in-memory sequences of every camera.

    Parameters
    ----------
    sequences : sequence of sequence of (name, (T, H, W) stack)
        Per camera, its sequences (the same board pose has the same name in every camera).
    out : path-like or None
        Output folder for ``rig.json`` and the report; ``None`` writes nothing.
    projector_size : ImageSize
    codec : Codec
    options : CalibrationOptions, optional
        Default: SLStudio's board. ``refinement`` is not used: the multi-camera fit is
        always a joint bundle adjustment.
    source : str
        Note stored in ``rig.json``.
    report_format : {"markdown", "html"}
    overwrite : bool
    progress : callable, optional

    Returns
    -------
    MultiCalibrationRun

    Raises
    ------
    InputError, CalibrationError
        See :func:`collect_multi_views` and :func:`~lightscan.calibrate.multi.calibrate_multi_camera`.
    OutputExistsError
        ``out`` is not empty and ``overwrite`` is false (checked before calibrating).
    """
    options = CalibrationOptions() if options is None else options
    if codec.projector_size != projector_size:
        raise InputError(f"codec: expected a codec for the {projector_size} projector, got {codec.projector_size}")
    _check_out(out, overwrite)
    views, not_used, sizes = collect_multi_views(sequences, codec, options, progress=progress)
    result = _calibrate(views, sizes, projector_size, options)
    run_not_used = _merged_not_used(not_used, result)
    if out is None:
        return MultiCalibrationRun(result, None, None, run_not_used, {}, (), tuple(views))
    rig_path, report = _write_rig(Path(out), result, not_used, options, source, {}, overwrite, report_format)
    return MultiCalibrationRun(result, rig_path, report, run_not_used, {}, (), tuple(views))


def calibrate_multi_rig_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str] | None,
    *,
    projector_size: ImageSize,
    n_cameras: int | None = None,
    options: CalibrationOptions | None = None,
    codec: Codec | None = None,
    pattern: str = "*.png",
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
) -> MultiCalibrationRun:
    """Calibrate several cameras and one projector from a folder ``cam0/``, ``cam1/``, ... of sequences.

    Parameters
    ----------
    folder : path-like
        ``folder/cam<i>/<sequence>/<frames>`` (see the module docstring).
    out : path-like or None
        Output folder for ``rig.json`` and the report; ``None`` writes nothing.
    projector_size : ImageSize
    n_cameras : int, optional
        Expect ``cam0`` .. ``cam{n-1}`` (default: every ``cam<i>`` folder found).
    options : CalibrationOptions, optional
        Default: SLStudio's board.
    codec : Codec, optional
        The codec of the sequences (default: SLStudio's, as for the single-camera workflow).
    pattern : str
        File name pattern of the frames.
    report_format : {"markdown", "html"}
    overwrite : bool
    progress : callable, optional

    Returns
    -------
    MultiCalibrationRun

    Raises
    ------
    MissingFileError
        Missing folder or camera folder (or no ``cam<i>`` folder at all).
    InputError
        No sequence shared by every camera, different frame counts of one sequence in two
        cameras, mixed image sizes, frame counts that do not fit the codec.
    CalibrationError
        A camera found no board, too few views.
    OutputExistsError
        ``out`` is not empty and ``overwrite`` is false (checked before reading anything).
    """
    options = CalibrationOptions() if options is None else options
    codec = slstudio_calibration_codec(projector_size) if codec is None else codec
    if codec.projector_size != projector_size:
        raise InputError(f"codec: expected a codec for the {projector_size} projector, got {codec.projector_size}")
    _check_out(out, overwrite)
    cam_dirs = find_camera_folders(folder, n_cameras)
    if not cam_dirs:
        raise MissingFileError(
            f"folder: expected camera folders cam0, cam1, ... in {str(Path(folder))!r}, found none "
            "(a single-camera folder is calibrated with calibrate_rig_folder)"
        )
    sequences = _read_camera_sequences(cam_dirs, codec, pattern, progress)
    source = (
        f"lightscan calibrate rig: {Path(folder).name}, {len(cam_dirs)} cameras, {options.board.describe()}, "
        f"codec {codec.name}"
    )
    return calibrate_multi_sequences(
        sequences,
        out,
        projector_size=projector_size,
        codec=codec,
        options=options,
        source=source,
        report_format=report_format,
        overwrite=overwrite,
        progress=progress,
    )


def _detection_errors(views: Sequence[MultiView], captures: Any, board: Board) -> dict[str, float]:
    """RMS of the detected corners and of the projector corners against the truth, per camera and all cameras (px)."""
    truth = {v.name: v for v in captures.views}
    obj = board.object_points()
    half_turn = np.arange(board.n_points)[::-1]
    n_cam = len(captures.rig.cameras)
    det: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    prj: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    for v in views:
        ids = np.array([int(np.argmin(np.abs(obj - p).sum(axis=1))) for p in v.object_points])
        t = truth[v.name]
        for i in range(n_cam):
            img, pp = v.image_points[i], v.projector_points[i]
            if img is None or pp is None:
                continue
            t_img, t_prj = t.image_points[i][ids], t.projector_points[ids]
            if np.nanmax(np.abs(img - t_img)) > 1.0:  # a symmetric board numbered from the other end
                t_img, t_prj = t.image_points[i][half_turn[ids]], t.projector_points[half_turn[ids]]
            det[i].append(img - t_img)
            ok = np.all(np.isfinite(pp), axis=1)
            prj[i].append((pp - t_prj)[ok])

    def rms(e: list[np.ndarray]) -> float:
        a = np.concatenate(e) if e else np.zeros((0, 2))
        return float(np.sqrt(np.mean(np.sum(a**2, axis=1)))) if len(a) else float("nan")

    out = {}
    for i in range(n_cam):
        out[f"camera_{i}_corner_detection_rms_px"] = rms(det[i])
        out[f"camera_{i}_projector_corner_rms_px"] = rms(prj[i])
    out["projector_corner_rms_px"] = rms([e for errs in prj for e in errs])
    return out


def calibrate_virtual_multi(
    out: str | os.PathLike[str] | None,
    *,
    rig: RigModel | None = None,
    n_views: int = 10,
    options: CalibrationOptions | None = None,
    codec: Codec | None = None,
    captures: Any = None,
    rng: np.random.Generator | int | None = 0,
    report_format: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    progress: Progress = _no_progress,
) -> MultiCalibrationRun:
    """Calibrate a virtual rig of several cameras from board captures rendered live, and compare with the truth.

    Parameters
    ----------
    out : path-like or None
    rig : RigModel, optional
        The true rig (default: :func:`~lightscan.sim.scaled_rig_model` ``(0.5, n_cameras=2)``).
    n_views : int
        Board poses (drawn with :func:`~lightscan.sim.board.random_board_poses`, seen whole by every device).
    options : CalibrationOptions, optional
        Default: a 9 x 7 checkerboard with 12 mm squares.
    codec : Codec, optional
        Patterns (default: Gray code on both axes with inverses).
    captures : CalibrationCaptureSet, optional
        Already rendered captures to calibrate instead of rendering new ones (their rig,
        board and codec are used; ``rig``, ``n_views`` and ``codec`` must then be left out).
    rng : Generator, int or None
        Poses and camera noise.

    Returns
    -------
    MultiCalibrationRun
        ``truth`` holds the errors of each device against the true rig
        (:func:`multi_truth_comparison`); ``extra`` the detection errors of the corners of
        each camera against their true pixels.

    Raises
    ------
    InputError
        ``captures`` given together with ``rig`` or ``codec``, or a board other than the options'.
    CalibrationError
        A camera with too few views.
    OutputExistsError
        ``out`` is not empty and ``overwrite`` is false (checked before rendering).
    """
    from lightscan._core.validation import as_rng
    from lightscan.patterns.registry import codec_from_name
    from lightscan.sim.board import random_board_poses, render_calibration_captures
    from lightscan.sim.default_rig import scaled_rig_model

    gen = as_rng(rng)
    _check_out(out, overwrite)
    if captures is not None:
        if rig is not None or codec is not None:
            raise InputError(
                "captures: expected rig and codec to be left out when captures are given (they carry both)"
            )
        rig, codec = captures.rig, captures.codec
        options = CalibrationOptions(board=captures.board) if options is None else options
        if options.board != captures.board:
            raise InputError(
                f"options.board: expected the board of the captures ({captures.board.describe()}), "
                f"got {options.board.describe()}"
            )
        n_views = len(captures.views)
    else:
        rig = scaled_rig_model(0.5, n_cameras=2) if rig is None else rig
        options = CalibrationOptions(board=Board("checkerboard", 9, 7, 12.0)) if options is None else options
        codec = codec_from_name("gray", rig.projector.size, axes="uv") if codec is None else codec
        poses = random_board_poses(rig, options.board, n_views, rng=gen)
        captures = render_calibration_captures(
            rig, options.board, poses, codec, rng=gen, progress=lambda d, t: progress("rendering", d, t)
        )
    assert rig is not None and codec is not None
    n_cam = len(rig.cameras)
    sequences = [[(v.name, v.stacks[i]) for v in captures.views] for i in range(n_cam)]
    views, not_used, sizes = collect_multi_views(sequences, codec, options, progress=progress)
    result = _calibrate(views, sizes, rig.projector.size, options)
    truth = multi_truth_comparison(result, rig)
    extra: dict[str, Any] = _detection_errors(views, captures, options.board)
    run_not_used = _merged_not_used(not_used, result)
    if out is None:
        return MultiCalibrationRun(result, None, None, run_not_used, extra, truth, tuple(views))
    source = (
        f"lightscan calibrate virtual: {n_cam} cameras, {n_views} rendered views, {options.board.describe()}, "
        f"codec {codec.name}"
    )
    rig_path, report = _write_rig(
        Path(out), result, not_used, options, source, extra, overwrite, report_format, (_truth_table(truth),)
    )
    return MultiCalibrationRun(result, rig_path, report, run_not_used, extra, truth, tuple(views))
