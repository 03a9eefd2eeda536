"""Stereo mode: calibrated cameras matched through decoded projector coordinates; the projector is not calibrated.

Each camera's captures are decoded on their own; every camera-0 pixel is matched, with sub-pixel
accuracy, to the place in each other camera that decoded the same projector coordinates (both
axes: :func:`~lightscan.geometry.stereo_match.match_projector_coordinates`; one axis, on the
epipolar line: :func:`~lightscan.geometry.stereo_match.match_along_epipolar`), and
the camera rays are intersected (:func:`~lightscan.geometry.stereo_match.triangulate_matches`),
each point with its ray residual and its predicted standard deviation from the decoders'
``uncertainty_px``. This is how OpenCV's structured_light module and 3DUNDERWORLD work; the
projector's pose and lens never enter.

The scan folder written by :func:`reconstruct_stereo`::

    manifest.json        codec, cameras, outputs, stats (points, residuals, predicted sigma)
    stereo.json          the camera calibration used (StereoRig JSON)
    cam<i>/captures/     the frames, in the codec's order
    cam<i>/decoded.npz   u_proj, v_proj, valid, contrast, uncertainty_px
    cam0/pointmap.npz    points_mm, valid, residual_mm, sigma_mm (camera 0's pixel grid), n_views
    cloud.ply            binary PLY: x y z (float32, mm), residual_mm and uncertainty_mm (the predicted
                         sigma), float32 mm
    cloud.xyz            ASCII x y z
    depth.png, depth_figure.png   camera 0's depth map
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan import __version__
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, MissingFileError
from lightscan._core.files import atomic_path
from lightscan._core.images import read_image_stack
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.calibrate.opencv_stereo import (
    StereoRig,
    load_opencv_stereo_calibration,
    load_stereo_rig,
    save_stereo_rig,
)
from lightscan.cloud.depth_image import depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.io import write_xyz
from lightscan.decode.opencv_layout import opencv_frame_order, reorder_opencv_stack
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.stereo_match import (
    DEFAULT_WINDOW_PX,
    StereoMatch,
    StereoPoints,
    match_along_epipolar,
    match_projector_coordinates,
    triangulate_matches,
)
from lightscan.patterns._base import Codec
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams
from lightscan.scan.folder import ScanFolder, ScanManifest, camera_entry
from lightscan.scan.picture import write_scan_view

__all__ = [
    "LAYOUTS",
    "StereoResult",
    "StereoSummary",
    "find_stereo_camera_folders",
    "load_stereo_calibration",
    "opencv_gray_codec",
    "reconstruct_stereo",
    "stereo_from_correspondences",
    "stereo_from_stacks",
]

#: Capture layouts: the codec's own frame order, or OpenCV structured_light's Gray-code order.
LAYOUTS = ("lightscan", "opencv")

ProgressCallback = Callable[[str, int, int], None]


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


def opencv_gray_codec(projector_size: ImageSize, *, min_contrast: float | None = None) -> GrayCodeCodec:
    """The Gray-code codec that decodes captures of ``cv2.structured_light.GrayCodePattern``.

    Columns then rows, pattern and inverse per bit (most significant first), white and black
    last: lightscan's ``gray`` codec with ``axes="uv"``, ``inverse=True``, ``references="last"``
    (see :mod:`lightscan.decode.opencv_layout`).

    Raises
    ------
    InputError
        For a projector size that is not an ImageSize or below 2x2.
    """
    params = GrayCodeParams(
        projector_size, axes="uv", code="gray", inverse=True, references="last", min_contrast=min_contrast
    )
    codec = GrayCodeCodec(params)
    opencv_frame_order(projector_size, codec.frame_labels())  # the layouts agree
    return codec


@dataclass(frozen=True)
class StereoResult:
    """Stereo reconstruction in memory: each camera's decode, the matches and the points (world = camera 0)."""

    correspondences: tuple[Correspondence, ...]
    matches: tuple[StereoMatch, ...]
    points: StereoPoints


@dataclass(frozen=True)
class StereoSummary:
    """What :func:`reconstruct_stereo` wrote and measured (``stats`` as in the manifest)."""

    folder: Path
    n_points: int
    valid_fraction: float
    outputs: dict[str, str]
    stats: dict[str, Any]


def load_stereo_calibration(
    paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], *, image_size: ImageSize | None = None
) -> StereoRig:
    """A stereo calibration from a lightscan ``stereo.json`` or OpenCV FileStorage files (XML/YAML).

    Raises
    ------
    MissingFileError, FileFormatError, CalibrationError, InputError
        As for :func:`~lightscan.calibrate.opencv_stereo.load_opencv_stereo_calibration` and
        :func:`~lightscan.calibrate.opencv_stereo.load_stereo_rig`.
    """
    files = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    if len(files) == 1 and Path(files[0]).suffix.lower() == ".json":
        return load_stereo_rig(files[0])
    return load_opencv_stereo_calibration(files, image_size=image_size)


def _check_codec(codec: Codec, layout: str) -> None:
    check_choice(layout, LAYOUTS, "layout")
    if not isinstance(codec, Codec):
        raise InputError(f"codec: expected a Codec, got {type(codec).__name__}")
    if layout == "opencv":
        opencv_frame_order(codec.projector_size, codec.frame_labels())


def stereo_from_correspondences(
    correspondences: Sequence[Correspondence], rig: StereoRig, *, window_px: int = DEFAULT_WINDOW_PX
) -> StereoResult:
    """Match camera 0 with every other camera through the decoded coordinates and triangulate.

    Both projector axes decoded: the match is where the other camera decoded the same ``(u_p, v_p)``
    (:func:`~lightscan.geometry.stereo_match.match_projector_coordinates`). One axis: the match is
    where the other camera decoded the same coordinate on the epipolar line
    (:func:`~lightscan.geometry.stereo_match.match_along_epipolar`; the rays then meet, so the
    residuals are ~0 and only ``sigma_mm`` describes the points).

    Parameters
    ----------
    correspondences : sequence of Correspondence
        One per camera of ``rig``, camera 0 first.
    rig : StereoRig
    window_px : int
        Half-size of the matching window (camera px).

    Returns
    -------
    StereoResult

    Raises
    ------
    InputError
        A count different from the rig's cameras, a correspondence without both axes.
    CalibrationError
        A correspondence whose image size is not its camera's.
    """
    corrs = tuple(correspondences)
    if len(corrs) != rig.n_cameras:
        raise InputError(f"correspondences: expected {rig.n_cameras} (one per camera), got {len(corrs)}")
    for i, corr in enumerate(corrs):
        rig.check_capture_size(i, *corr.shape)
    matches = []
    for k, corr in enumerate(corrs[1:], start=1):
        if corrs[0].axes == "uv" and corr.axes == "uv":
            matches.append(match_projector_coordinates(corrs[0], corr, window_px=window_px))
        else:
            pose = rig.cams_from_world[k] @ rig.cams_from_world[0].inverse()
            cams = (rig.cameras[0], rig.cameras[k])
            matches.append(match_along_epipolar(corrs[0], corr, cams, pose, window_px=window_px))
    points = triangulate_matches(corrs[0], matches, rig.cameras, rig.cams_from_world)
    return StereoResult(corrs, tuple(matches), points)


def _decode(codec: Codec, stack: np.ndarray, layout: str) -> Correspondence:
    if layout == "opencv":
        stack = reorder_opencv_stack(stack, codec.projector_size, codec.frame_labels())
    return codec.decode(codec.check_captures(stack))


def stereo_from_stacks(
    stacks: Sequence[np.ndarray],
    rig: StereoRig,
    codec: Codec,
    *,
    layout: Literal["lightscan", "opencv"] = "lightscan",
    window_px: int = DEFAULT_WINDOW_PX,
    progress: ProgressCallback | None = None,
) -> StereoResult:
    """Decode every camera's stack (in ``layout`` order) and reconstruct in stereo.

    Raises
    ------
    InputError, ShapeError
        Bad layout, a codec without both axes or not matching the layout, a wrong frame count.
    CalibrationError
        A stack whose size is not its camera's.
    """
    _check_codec(codec, layout)
    report = progress or _no_progress
    stacks = list(stacks)
    if len(stacks) != rig.n_cameras:
        raise InputError(f"stacks: expected {rig.n_cameras} capture stacks (one per camera), got {len(stacks)}")
    corrs = []
    for i, stack in enumerate(stacks):
        rig.check_capture_size(i, int(stack.shape[1]), int(stack.shape[2]))
        report("decode", i, len(stacks))
        corrs.append(_decode(codec, stack, layout))
    report("decode", len(stacks), len(stacks))
    report("match and triangulate", 0, 1)
    result = stereo_from_correspondences(corrs, rig, window_px=window_px)
    report("match and triangulate", 1, 1)
    return result


def find_stereo_camera_folders(captures_dir: str | os.PathLike[str]) -> list[Path]:
    """The ``cam0/``, ``cam1/``, ... folders of a stereo capture folder, in order (at least two).

    A camera folder may hold its frames directly or in a ``captures/`` sub-folder (a scan
    folder's layout).

    Raises
    ------
    MissingFileError
        When the folder does not exist, or ``cam0/`` or ``cam1/`` is missing (named).
    """
    root = Path(captures_dir)
    if not root.is_dir():
        raise MissingFileError(
            f"captures_dir: expected a folder with cam0/ and cam1/, got {root}, which does not exist"
        )
    folders = []
    i = 0
    while (root / f"cam{i}").is_dir():
        sub = root / f"cam{i}"
        folders.append(sub / "captures" if (sub / "captures").is_dir() else sub)
        i += 1
    if len(folders) < 2:
        missing = "cam0/" if not folders else "cam1/"
        raise MissingFileError(
            f"captures_dir: a stereo capture needs the folders cam0/ and cam1/ (one per camera); {root} has no {missing}"
        )
    return folders


def _write_ply(path: Path, points: np.ndarray, scalars: dict[str, np.ndarray], comments: Sequence[str]) -> None:
    """Binary little-endian PLY: x y z and float32 scalar properties per point."""
    names = ["x", "y", "z", *scalars]
    table = np.empty(points.shape[0], dtype=[(n, "<f4") for n in names])
    for j, n in enumerate("xyz"):
        table[n] = points[:, j]
    for n, values in scalars.items():
        table[n] = values
    header = ["ply", "format binary_little_endian 1.0", *(f"comment {c}" for c in comments)]
    header += [f"element vertex {points.shape[0]}", *(f"property float {n}" for n in names), "end_header"]
    with atomic_path(path, overwrite=True) as tmp, open(tmp, "xb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(table.tobytes())


def _stats(result: StereoResult, rig: StereoRig) -> dict[str, Any]:
    pts = result.points
    stats: dict[str, Any] = {
        "mode": "stereo",
        "n_cameras": rig.n_cameras,
        "valid_pixels": pts.count,
        "valid_fraction": round(float(pts.valid.mean()), 6),
        "decoded_pixels_per_camera": [int(c.valid.sum()) for c in result.correspondences],
        "matched_pixels_per_camera": [m.count for m in result.matches],
        "baseline_mm": [round(rig.baseline_mm(k), 6) for k in range(1, rig.n_cameras)],
    }
    if pts.count:
        z = pts.points_mm[pts.valid][:, 2]
        res = pts.residual_mm[pts.valid]
        stats["depth_min_mm"] = float(np.min(z))
        stats["depth_max_mm"] = float(np.max(z))
        stats["median_ray_residual_mm"] = float(np.median(res))
        stats["p99_ray_residual_mm"] = float(np.percentile(res, 99))
        if pts.sigma_mm is not None:
            stats["predicted_rms_sigma_mm"] = float(np.sqrt(np.mean(pts.sigma_mm[pts.valid] ** 2)))
    return stats


def reconstruct_stereo(
    captures_dir: str | os.PathLike[str],
    calibration: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | StereoRig,
    out: str | os.PathLike[str],
    *,
    codec: Codec | None = None,
    projector_size: ImageSize | None = None,
    layout: Literal["lightscan", "opencv"] = "lightscan",
    pattern: str = "*.png",
    window_px: int = DEFAULT_WINDOW_PX,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> StereoSummary:
    """Reconstruct a stereo capture folder (``cam0/``, ``cam1/``, ...) with a camera calibration.

    Parameters
    ----------
    captures_dir : path
        A folder with one sub-folder of frames per camera, ``cam0/``, ``cam1/``, ... (frames
        directly inside, or in ``cam<i>/captures/``), in projection order.
    calibration : path, sequence of paths or StereoRig
        OpenCV FileStorage file(s) (see :mod:`lightscan.calibrate.opencv_stereo`) or a
        lightscan ``stereo.json``.
    out : path
        The scan folder to create (layout in the module notes).
    codec : Codec, optional
        The codec of the captures (both axes decoded, or one: matched along the epipolar line).
        Default: the Gray code of ``layout``
        for ``projector_size`` (``"opencv"``: :func:`opencv_gray_codec`; ``"lightscan"``:
        ``gray`` with ``axes="uv"`` and inverses).
    projector_size : ImageSize, optional
        The projector's resolution (px); needed when ``codec`` is not given (the projector is
        not calibrated, so nothing else knows it).
    layout : {"lightscan", "opencv"}
        Frame order of the captures: the codec's own, or OpenCV structured_light's Gray-code
        order (pattern and inverse per bit, columns then rows, white and black last).
    pattern : str
        File name pattern of the frames.
    window_px : int
        Half-size of the matching window (camera px).
    overwrite : bool
        Allow writing into a non-empty ``out``.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    StereoSummary

    Raises
    ------
    MissingFileError
        No capture folder, no ``cam0/`` or ``cam1/``, a missing calibration file.
    FileFormatError
        Unreadable frames or calibration.
    ShapeError
        A camera folder with the wrong number of frames for the codec or layout.
    CalibrationError
        Captures whose image size is not the calibration's, or a calibration for another size.
    InputError
        Bad options (no codec and no projector size, a layout the codec does not fit, a
        calibration with another number of cameras).
    OutputExistsError
        When ``out`` is a non-empty folder and ``overwrite`` is False.

    Examples
    --------
    >>> summary = reconstruct_stereo("captures", "stereo_calib.yml", "scans/stereo",
    ...                              projector_size=ImageSize(1024, 768), layout="opencv")  # doctest: +SKIP
    >>> summary.stats["median_ray_residual_mm"]  # doctest: +SKIP
    0.05...
    """
    report = progress or _no_progress
    check_choice(layout, LAYOUTS, "layout")
    if codec is None:
        if projector_size is None:
            raise InputError("projector_size: expected the projector's ImageSize (needed without a codec), got None")
        codec = (
            opencv_gray_codec(projector_size)
            if layout == "opencv"
            else GrayCodeCodec(GrayCodeParams(projector_size, axes="uv", inverse=True))
        )
    _check_codec(codec, layout)
    rig = calibration if isinstance(calibration, StereoRig) else load_stereo_calibration(calibration)
    folders = find_stereo_camera_folders(captures_dir)
    if len(folders) != rig.n_cameras:
        raise InputError(
            f"captures_dir: the calibration has {rig.n_cameras} cameras, {captures_dir} has {len(folders)} "
            f"camera folders (cam0/ ... cam{len(folders) - 1}/)"
        )
    stacks = []
    for i, where in enumerate(folders):
        report("read", i, len(folders))
        n_expected = codec.n_frames
        stack, _ = read_image_stack(
            where, pattern=pattern, expected_count=n_expected, codec_name=f"{codec.name} ({layout} layout)"
        )
        rig.check_capture_size(i, int(stack.shape[1]), int(stack.shape[2]))
        stacks.append(stack)
    report("read", len(folders), len(folders))
    folder = ScanFolder.create(out, overwrite=overwrite)
    result = stereo_from_stacks(stacks, rig, codec, layout=layout, window_px=window_px, progress=report)
    ordered = [
        reorder_opencv_stack(s, codec.projector_size, codec.frame_labels()) if layout == "opencv" else s for s in stacks
    ]
    return _write_folder(folder, result, rig, codec, ordered, layout=layout, source=str(captures_dir), progress=report)


def _write_folder(
    folder: ScanFolder,
    result: StereoResult,
    rig: StereoRig,
    codec: Codec,
    stacks: Sequence[np.ndarray],
    *,
    layout: str,
    source: str,
    progress: ProgressCallback,
) -> StereoSummary:
    n = len(stacks)
    total = n + 3
    outputs: dict[str, str] = {}
    entries = []
    for i, (stack, corr) in enumerate(zip(stacks, result.correspondences, strict=True)):
        folder.write_captures(i, stack)
        maps: dict[str, np.ndarray] = {"valid": corr.valid}
        for key in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
            if getattr(corr, key) is not None:
                maps[key] = getattr(corr, key)
        folder.write_maps(f"cam{i}/decoded", **maps)
        prefix = "" if i == 0 else f"cam{i}_"
        outputs[f"{prefix}captures"] = f"cam{i}/captures"
        outputs[f"{prefix}decoded"] = f"cam{i}/decoded.npz"
        size = ImageSize(int(stack.shape[2]), int(stack.shape[1]))
        entries.append(camera_entry(i, n_frames=int(stack.shape[0]), size=size, dtype=str(stack.dtype)))
        progress("export", i + 1, total)
    pts = result.points
    pm: dict[str, np.ndarray] = {
        "points_mm": pts.points_mm,
        "valid": pts.valid,
        "residual_mm": pts.residual_mm,
        "n_views": pts.n_views,
    }
    if pts.sigma_mm is not None:
        pm["sigma_mm"] = pts.sigma_mm.astype(np.float32)
    folder.write_maps("cam0/pointmap", **pm)
    outputs["pointmap"] = "cam0/pointmap.npz"
    save_stereo_rig(folder.path_of("stereo.json"), rig, overwrite=True)
    outputs["calibration"] = "stereo.json"
    progress("export", n + 1, total)
    xyz = pts.points_mm[pts.valid]
    scalars = {"residual_mm": pts.residual_mm[pts.valid]}
    if pts.sigma_mm is not None:
        scalars["uncertainty_mm"] = pts.sigma_mm[pts.valid]
    comments = (f"lightscan {__version__}", "frame world (camera 0)", f"stereo from {n} cameras", "units mm")
    _write_ply(folder.path_of("cloud.ply"), xyz, scalars, comments)
    outputs["cloud_ply"] = "cloud.ply"
    write_xyz(folder.path_of("cloud.xyz"), xyz, overwrite=True)
    outputs["cloud_xyz"] = "cloud.xyz"
    progress("export", n + 2, total)
    depth = pts.points_mm[..., 2]
    save_depth_png(folder.path_of("depth.png"), depth_to_rgb(depth, pts.valid), overwrite=True)
    save_depth_figure(
        folder.path_of("depth_figure.png"), depth, pts.valid, title="depth map (camera 0, stereo)", overwrite=True
    )
    outputs["depth_png"] = "depth.png"
    outputs["depth_figure"] = "depth_figure.png"
    if view := write_scan_view(folder, [PointMap(pts.points_mm, pts.valid, "world")]):
        outputs["view"] = view
    progress("export", total, total)
    stats = {**_stats(result, rig), "layout": layout}
    manifest = ScanManifest(
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        lightscan_version=__version__,
        codec=codec.to_dict(),
        rig_source=rig.source or "stereo calibration",
        cameras=tuple(entries),
        outputs=outputs,
        stats=stats,
        notes=f"stereo reconstruction of {source} ({layout} layout); the projector is not calibrated",
    )
    folder.write_manifest(manifest)
    return StereoSummary(folder.path, pts.count, float(pts.valid.mean()), outputs, manifest.stats)
