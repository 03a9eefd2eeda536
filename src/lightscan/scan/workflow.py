"""End-to-end scan workflows: capture (or load) → decode → triangulate → scan folder.

These are the library functions behind ``lightscan scan``, ``lightscan decode`` and
``lightscan reconstruct``; the command line only parses options and prints.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan import __version__
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError
from lightscan._core.images import read_image_stack
from lightscan._core.types import ImageSize
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration, save_rig_calibration
from lightscan.cloud.colour import point_colours
from lightscan.cloud.depth_image import depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.fusion import (
    FusedCloud,
    depth_along_camera,
    fuse_pointmaps,
    fuse_weighted,
    pointmap_in_world,
    view_clouds_from_pointmaps,
)
from lightscan.cloud.io import write_ply, write_xyz
from lightscan.decode.reorder import reorder_free_running
from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns._base import Codec
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.folder import ScanFolder, ScanManifest, camera_entry
from lightscan.scan.picture import write_scan_view
from lightscan.scan.truth import coverage_stats, fused_truth_stats, truth_stats

__all__ = [
    "ProgressCallback",
    "ScanSummary",
    "ViewMaps",
    "captures_to_maps",
    "captures_to_pointmap",
    "decode_captures",
    "decode_stack",
    "reconstruct_captures",
    "reconstruct_scan",
    "reconstruct_stack",
    "reconstruct_stacks",
    "scan_virtual",
]

#: ``progress(stage, done, total)``: called as work advances (stage is a short label).
ProgressCallback = Callable[[str, int, int], None]


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


@dataclass(frozen=True)
class ScanSummary:
    """What a workflow wrote and the figures it measured.

    For a scan with several cameras ``n_points``, ``valid_fraction`` and ``stats`` describe
    the fused cloud and ``per_camera`` holds each camera's own figures (also in the
    manifest's camera entries, key ``"stats"``); a one-camera scan leaves it empty.
    """

    folder: Path
    n_points: int
    valid_fraction: float
    outputs: dict[str, str]
    stats: dict[str, Any] = field(default_factory=dict)
    per_camera: tuple[dict[str, Any], ...] = ()


def decode_stack(codec: Codec, stack: np.ndarray, *, free_running: bool = False) -> Correspondence:
    """Decode one camera's capture stack, re-ordering a free-running capture first.

    A colour stack ``(T, H, W, 3)`` (RGB) is decoded from its grey levels by the codec's
    capture check (:meth:`~lightscan.patterns.Codec.check_captures`, through
    :func:`lightscan._core.colour.rgb_to_grey`); its colour serves the point colours.
    """
    stack = codec.check_captures(stack)
    if free_running:
        if codec.black_index is None:
            raise InputError(f"free_running: codec {codec.name!r} has no all-black frame to re-order by")
        stack, _ = reorder_free_running(stack, codec.black_index)
    return codec.decode(stack)


@dataclass(frozen=True)
class ViewMaps:
    """What one camera's captures give: the decoded correspondence and its point map (world frame)."""

    correspondence: Correspondence
    pointmap: PointMap


def captures_to_maps(
    codec: Codec, stack: np.ndarray, model: RigModel, camera_index: int = 0, *, free_running: bool = False
) -> ViewMaps:
    """Captures in memory -> correspondence and point map: the path ``scan``, ``reconstruct`` and the benchmark run.

    The codec's default (compiled) decode, then :func:`~lightscan.geometry.grid_triangulate.triangulate_fast`
    with ``method="auto"`` through the calibration's cached grid tables: one decoded coordinate, the camera
    ray against its projector plane (within
    :data:`~lightscan.geometry.grid_triangulate.FAST_TRIANGULATION_TOLERANCE_MM` of the exact
    ``triangulate``); both, the two depths along the camera ray combined by inverse-variance weights, with
    ``residual_mm`` (mm) in the point map (see ``triangulate_fast``).

    Parameters
    ----------
    codec : Codec
    stack : (T, H, W) array
        Camera ``camera_index``'s frames in the codec's order (a free-running capture is re-ordered first).
    model : RigModel
    camera_index : int
    free_running : bool

    Returns
    -------
    ViewMaps

    Raises
    ------
    InputError, ShapeError
        For a stack the codec cannot decode.
    CalibrationError
        When the captures or the codec do not fit the calibration.
    """
    corr = decode_stack(codec, stack, free_running=free_running)
    return ViewMaps(corr, triangulate_fast(corr, model, camera_index))


def captures_to_pointmap(
    codec: Codec, stack: np.ndarray, model: RigModel, camera_index: int = 0, *, free_running: bool = False
) -> PointMap:
    """The point map of :func:`captures_to_maps` (world frame, float64 mm; ``residual_mm`` when u and v are decoded).

    Examples
    --------
    >>> from lightscan.patterns.registry import codec_from_name
    >>> from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
    >>> from lightscan.rig.sequencer import Sequencer
    >>> rig = make_virtual_rig("plane", model=scaled_rig_model(0.125), rng=0)
    >>> codec = codec_from_name("gray", rig.model.projector.size)
    >>> stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    >>> pm = captures_to_pointmap(codec, stack, rig.model)
    >>> bool(pm.valid.mean() > 0.5)
    True
    """
    return captures_to_maps(codec, stack, model, camera_index, free_running=free_running).pointmap


def _view_maps(
    corr: Correspondence, pmap: PointMap, model: RigModel | None, camera_index: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The arrays of ``cam<i>/decoded.npz`` and ``cam<i>/pointmap.npz``.

    ``decoded``: valid, u_proj / v_proj / contrast / uncertainty_px (what the codec gives);
    ``pointmap``: points_mm, valid, residual_mm (u and v decoded), sigma_mm (float32, mm, the
    standard deviation of each point along its camera ray, when the codec gives
    ``uncertainty_px`` and the rig is known; see :func:`~lightscan.geometry.uncertainty.point_sigma_mm`).
    """
    maps: dict[str, np.ndarray] = {"valid": corr.valid}
    for key in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
        if getattr(corr, key) is not None:
            maps[key] = getattr(corr, key)
    pm: dict[str, np.ndarray] = {"points_mm": pmap.points_mm, "valid": pmap.valid}
    if pmap.residual_mm is not None:
        pm["residual_mm"] = pmap.residual_mm
    if corr.uncertainty_px is not None and model is not None:
        pm["sigma_mm"] = np.where(pmap.valid, point_sigma_mm(corr, model, camera_index), np.float32(np.nan))
    return maps, pm


def _write_outputs(
    folder: ScanFolder,
    corr: Correspondence,
    pmap: PointMap,
    *,
    texture: np.ndarray | None,
    progress: ProgressCallback,
    model: RigModel | None = None,
) -> dict[str, str]:
    outputs: dict[str, str] = {}
    maps, pm = _view_maps(corr, pmap, model, 0)
    folder.write_maps("cam0/decoded", **maps)
    outputs["decoded"] = "cam0/decoded.npz"
    folder.write_maps("cam0/pointmap", **pm)
    outputs["pointmap"] = "cam0/pointmap.npz"
    progress("export", 1, 4)

    points = pmap.points()
    colors = None if texture is None else point_colours(texture, pmap.valid)
    comments = (f"lightscan {__version__}", f"frame {pmap.frame}", "units mm")
    write_ply(folder.path_of("cloud.ply"), points, colors=colors, overwrite=True, comments=comments)
    outputs["cloud_ply"] = "cloud.ply"
    progress("export", 2, 4)
    write_xyz(folder.path_of("cloud.xyz"), points, overwrite=True)
    outputs["cloud_xyz"] = "cloud.xyz"
    progress("export", 3, 4)
    depth = pmap.depth_mm
    save_depth_png(folder.path_of("depth.png"), depth_to_rgb(depth, pmap.valid), overwrite=True)
    save_depth_figure(
        folder.path_of("depth_figure.png"), depth, pmap.valid, title="depth map (camera 0)", overwrite=True
    )
    outputs["depth_png"] = "depth.png"
    outputs["depth_figure"] = "depth_figure.png"
    if view := write_scan_view(folder, [pmap]):
        outputs["view"] = view
    progress("export", 4, 4)
    return outputs


def _point_stats(pmap: PointMap) -> dict[str, Any]:
    stats: dict[str, Any] = {"valid_pixels": pmap.count, "valid_fraction": round(float(pmap.valid.mean()), 6)}
    if pmap.count:
        z = pmap.points_mm[pmap.valid][:, 2]
        stats["depth_min_mm"] = float(np.min(z))
        stats["depth_max_mm"] = float(np.max(z))
    if pmap.residual_mm is not None and np.isfinite(pmap.residual_mm[pmap.valid]).any():
        # NaN where one coordinate was used alone (see triangulate_fast): not a residual
        stats["median_ray_residual_mm"] = float(np.nanmedian(pmap.residual_mm[pmap.valid]))
    return stats


def _finish(
    folder: ScanFolder,
    codec: Codec,
    corr: Correspondence,
    pmap: PointMap,
    *,
    rig_source: str,
    stack: np.ndarray,
    extra_stats: dict[str, Any],
    notes: str,
    progress: ProgressCallback,
    extra_outputs: dict[str, str] | None = None,
    model: RigModel | None = None,
) -> ScanSummary:
    outputs = _write_outputs(folder, corr, pmap, texture=_texture_of(codec, stack), progress=progress, model=model)
    outputs["captures"] = "cam0/captures"
    outputs["calibration"] = "rig.json"
    outputs.update(extra_outputs or {})
    stats = {**_point_stats(pmap), **extra_stats}
    folder.write_manifest(_manifest(codec, stack, rig_source=rig_source, outputs=outputs, stats=stats, notes=notes))
    return ScanSummary(folder.path, pmap.count, float(pmap.valid.mean()), outputs, stats)


def _manifest(
    codec: Codec,
    stack: np.ndarray,
    *,
    rig_source: str,
    outputs: dict[str, str],
    stats: dict[str, Any],
    notes: str,
    captures: str | None = None,
) -> ScanManifest:
    size = ImageSize(int(stack.shape[2]), int(stack.shape[1]))
    entry = camera_entry(0, n_frames=int(stack.shape[0]), size=size, channels=_channels(stack), dtype=str(stack.dtype))
    if captures is not None:
        entry["captures"] = captures
    return ScanManifest(
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        lightscan_version=__version__,
        codec=codec.to_dict(),
        rig_source=rig_source,
        cameras=(entry,),
        outputs=outputs,
        stats=stats,
        notes=notes,
    )


# --------------------------------------------------------------------------- several cameras


def _texture_of(codec: Codec, stack: np.ndarray) -> np.ndarray:
    """The frame the point colours come from (``(H, W)`` or RGB ``(H, W, 3)``, the capture's dtype).

    The white frame when the codec has one: the camera's own picture of the surface under
    white light, white-balanced as the camera balances it. Otherwise the mean of all frames:
    every codec's frames light each projector pixel evenly on average (a bit and its
    inverse, the N steps of a fringe), so the mean is an evenly lit picture at about half
    the white level -- never a stripe or fringe pattern. A grey capture gives grey colours.
    """
    if codec.white_index is not None:
        return stack[codec.white_index]
    mean = stack.mean(axis=0, dtype=np.float64)
    if np.issubdtype(stack.dtype, np.integer):
        return np.rint(mean).astype(stack.dtype)
    return mean.astype(stack.dtype)


def _channels(stack: np.ndarray) -> int:
    """1 for a grey ``(T, H, W)`` stack, 3 for an RGB ``(T, H, W, 3)`` one."""
    return 3 if stack.ndim == 4 else 1


def _finish_multi(
    folder: ScanFolder,
    codec: Codec,
    corrs: Sequence[Correspondence],
    pmaps: Sequence[PointMap],
    stacks: Sequence[np.ndarray],
    model: RigModel,
    *,
    rig_source: str,
    camera_stats: Sequence[dict[str, Any]],
    extra_stats: dict[str, Any],
    notes: str,
    progress: ProgressCallback,
    extra_outputs: dict[str, str] | None = None,
) -> ScanSummary:
    """Write the per-camera maps, the fused world-frame cloud and the manifest of a multi-camera scan.

    Layout: ``cam<i>/captures``, ``cam<i>/decoded.npz``, ``cam<i>/pointmap.npz`` (world
    frame) and, for ``i >= 1``, ``cam<i>/depth.png`` / ``cam<i>/depth_figure.png`` (depth
    along camera ``i``'s axis); at the top ``cloud.ply`` / ``cloud.xyz`` (all cameras'
    valid points, world frame = camera 0's frame, camera 0's first), ``cloud_fused.ply`` (the
    cameras merged by uncertainty weights where they overlap, duplicates removed, each point's
    ``uncertainty_mm``; :func:`~lightscan.cloud.fusion.fuse_weighted`; its counts in the
    manifest's ``stats["fusion"]``), ``depth.png`` /
    ``depth_figure.png`` (camera 0), ``view.png`` (a shaded picture of the fused cloud,
    :mod:`lightscan.scan.picture`) and ``rig.json``. Output names: camera 0's keep the
    one-camera names (``decoded``, ``pointmap``, ``captures``); the others are prefixed
    ``cam<i>_``.
    """
    n = len(pmaps)
    outputs: dict[str, str] = {}
    entries = []
    colors_all, per_camera, sigmas = [], [], []
    total_steps = 2 * n + 3
    step = 0
    for i in range(n):
        corr, pmap, stack = corrs[i], pmaps[i], stacks[i]
        prefix = "" if i == 0 else f"cam{i}_"
        maps, pm = _view_maps(corr, pmap, model, i)
        sigmas.append(pm.get("sigma_mm"))
        folder.write_maps(f"cam{i}/decoded", **maps)
        folder.write_maps(f"cam{i}/pointmap", **pm)
        outputs[f"{prefix}decoded"] = f"cam{i}/decoded.npz"
        outputs[f"{prefix}pointmap"] = f"cam{i}/pointmap.npz"
        outputs[f"{prefix}captures"] = f"cam{i}/captures"
        step += 1
        progress("export", step, total_steps)
        depth = depth_along_camera(pmap, model, i)
        where = "" if i == 0 else f"cam{i}/"
        save_depth_png(folder.path_of(f"{where}depth.png"), depth_to_rgb(depth, pmap.valid), overwrite=True)
        save_depth_figure(
            folder.path_of(f"{where}depth_figure.png"),
            depth,
            pmap.valid,
            title=f"depth map (camera {i})",
            overwrite=True,
        )
        outputs[f"{prefix}depth_png"] = f"{where}depth.png"
        outputs[f"{prefix}depth_figure"] = f"{where}depth_figure.png"
        step += 1
        progress("export", step, total_steps)
        colors_all.append(point_colours(_texture_of(codec, stack), pmap.valid))
        stats_i = {**_point_stats(pmap), **camera_stats[i]}
        per_camera.append(stats_i)
        size = ImageSize(int(stack.shape[2]), int(stack.shape[1]))
        entries.append(
            camera_entry(
                i,
                n_frames=int(stack.shape[0]),
                size=size,
                channels=_channels(stack),
                dtype=str(stack.dtype),
                stats=stats_i,
            )
        )

    points, colors = fuse_pointmaps(pmaps, colors_all)
    comments = (f"lightscan {__version__}", "frame world (camera 0)", f"fused from {n} cameras", "units mm")
    write_ply(folder.path_of("cloud.ply"), points, colors=colors, overwrite=True, comments=comments)
    outputs["cloud_ply"] = "cloud.ply"
    step += 1
    progress("export", step, total_steps)
    write_xyz(folder.path_of("cloud.xyz"), points, overwrite=True)
    outputs["cloud_xyz"] = "cloud.xyz"
    step += 1
    progress("export", step, total_steps)
    fusion, fused = _write_weighted_fusion(folder, pmaps, sigmas, model, colors_all)
    outputs["fused_ply"] = FUSED_CLOUD_NAME
    if view := write_scan_view(folder, pmaps, fused=fused):
        outputs["view"] = view
    progress("export", total_steps, total_steps)
    outputs["calibration"] = "rig.json"
    outputs.update(extra_outputs or {})

    n_pixels = sum(int(p.valid.size) for p in pmaps)
    stats: dict[str, Any] = {
        "n_cameras": n,
        "valid_pixels": int(points.shape[0]),
        "valid_fraction": round(float(points.shape[0] / max(n_pixels, 1)), 6),
        "points_per_camera": [p.count for p in pmaps],
    }
    if points.shape[0]:
        stats["depth_min_mm"] = float(np.min(points[:, 2]))
        stats["depth_max_mm"] = float(np.max(points[:, 2]))
    stats["fusion"] = fusion
    stats.update(extra_stats)
    manifest = ScanManifest(
        created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        lightscan_version=__version__,
        codec=codec.to_dict(),
        rig_source=rig_source,
        cameras=tuple(entries),
        outputs=outputs,
        stats=stats,
        notes=notes,
    )
    folder.write_manifest(manifest)
    return ScanSummary(
        folder.path, int(points.shape[0]), stats["valid_fraction"], outputs, manifest.stats, tuple(per_camera)
    )


#: A projector coordinate carries depth for a camera only when the camera centre is offset from the
#: projector's along that coordinate's axis (x for u, y for v, projector frame) by at least this
#: fraction of the baseline. Below it the coordinate's depth sensitivity is over 20 times worse
#: than along the full baseline (its inverse-variance weight under 1/400) and its triangulation
#: planes all but contain the camera ray.
MIN_AXIS_BASELINE_FRACTION = 0.05


def _triangulable_axes(model: RigModel, camera_index: int) -> tuple[str, ...]:
    """The projector coordinates (``"u"``, ``"v"``) that give camera ``camera_index`` a depth.

    In a rig of cameras around one projector, a camera beside the projector triangulates with
    the columns (u), one above or below it with the rows (v), one on a diagonal with both.
    """
    centre = model.proj_from_cam(camera_index).translation_mm
    baseline = float(np.linalg.norm(centre))
    axes = tuple(a for a, k in (("u", 0), ("v", 1)) if abs(centre[k]) >= MIN_AXIS_BASELINE_FRACTION * baseline)
    return axes or ("u", "v")


def _keep_triangulable(corr: Correspondence, model: RigModel, camera_index: int) -> Correspondence:
    """``corr`` without a decoded coordinate that camera ``camera_index`` cannot triangulate with."""
    usable = _triangulable_axes(model, camera_index)
    keep = [a for a in corr.axes if a in usable]
    if not keep:
        raise CalibrationError(
            f"codec: camera {camera_index} is offset from the projector along {' and '.join(usable)} only, the codec "
            f"decodes {corr.axes!r}; decode both axes (e.g. axes='uv') for cameras above or below the projector"
        )
    if len(keep) == len(corr.axes):
        return corr
    return Correspondence(
        corr.u_proj if "u" in keep else None,
        corr.v_proj if "v" in keep else None,
        corr.valid,
        corr.projector_size,
        contrast=corr.contrast,
        uncertainty_px=corr.uncertainty_px,
    )


#: The scan folder's uncertainty-weighted fusion of several cameras (``cloud.ply`` keeps every point).
FUSED_CLOUD_NAME = "cloud_fused.ply"


def _write_weighted_fusion(
    folder: ScanFolder,
    pmaps: Sequence[PointMap],
    sigmas: Sequence[np.ndarray | None],
    model: RigModel,
    colors: Sequence[np.ndarray],
) -> tuple[dict[str, Any], FusedCloud]:
    """Fuse the cameras by :func:`~lightscan.cloud.fusion.fuse_weighted`, write ``cloud_fused.ply``, return its summary and the cloud.

    The PLY carries each point's fused standard deviation (``uncertainty_mm``) when every
    point has one (the codec states its per-pixel uncertainty).
    """
    views = view_clouds_from_pointmaps(pmaps, sigmas, model, colors)
    fused = fuse_weighted(views)
    sigma = fused.sigma_mm if fused.count and np.isfinite(fused.sigma_mm).all() else None
    comments = (
        f"lightscan {__version__}",
        "frame world (camera 0)",
        f"uncertainty-weighted fusion of {len(pmaps)} cameras",
        "units mm",
    )
    write_ply(
        folder.path_of(FUSED_CLOUD_NAME),
        fused.points_mm,
        colors=fused.colors,
        uncertainty_mm=sigma,
        overwrite=True,
        comments=comments,
    )
    return fused.summary(), fused


def _decode_and_triangulate(
    codec: Codec,
    stacks: Sequence[np.ndarray],
    model: RigModel,
    *,
    free_running: bool,
    progress: ProgressCallback,
) -> tuple[list[Correspondence], list[PointMap]]:
    """Decode each camera's stack on its own and triangulate it with its camera index (world frame).

    A coordinate that camera ``i`` cannot triangulate with (see :func:`_triangulable_axes`) is
    dropped from its correspondence first.
    """
    n = len(stacks)
    corrs, pmaps = [], []
    progress("decode and triangulate", 0, n)
    for i, stack in enumerate(stacks):
        corr = _keep_triangulable(decode_stack(codec, stack, free_running=free_running), model, i)
        view = ViewMaps(corr, triangulate_fast(corr, model, i))
        corrs.append(view.correspondence)
        pmaps.append(pointmap_in_world(view.pointmap, model, i))
        progress("decode and triangulate", i + 1, n)
    return corrs, pmaps


def scan_virtual(
    out: str | Path,
    *,
    scene: Literal["plane", "sphere", "steps", "dumbbell", "mesh", "textured"] = "plane",
    codec: str = "gray",
    codec_params: dict[str, Any] | None = None,
    mesh_path: str | Path | None = None,
    rig: Any = None,
    rng: np.random.Generator | int | None = 0,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    n_cameras: int | None = None,
    rig_scale: float = 1.0,
    camera_channels: int = 1,
) -> ScanSummary:
    """Scan a scene on the virtual rig and write a complete scan folder.

    With one camera the folder holds ``cam0/`` and camera 0's cloud. With several
    cameras sharing the projector, each camera is decoded and triangulated on its own
    (``cam<i>/captures``, ``cam<i>/decoded.npz``, ``cam<i>/pointmap.npz``, world frame) and
    ``cloud.ply`` / ``cloud.xyz`` hold the fused cloud: the valid points of every camera
    in the rig's world frame (camera 0's frame); ``cloud_fused.ply`` merges the cameras where
    they overlap by each point's uncertainty, without duplicates, with per-point
    ``uncertainty_mm`` (:func:`~lightscan.cloud.fusion.fuse_weighted`). The manifest lists every camera with
    its own ground-truth error (``cameras[i]["stats"]``); its ``stats`` describe the
    fused cloud (error, ``points_per_camera``, ``coverage_gain``: the points the other
    cameras add where camera 0 reconstructed nothing, as a fraction of camera 0's points).

    Parameters
    ----------
    out : path
        The scan folder to create (refused before any work if it exists and is
        not empty, unless ``overwrite``).
    scene : {"plane", "sphere", "steps", "dumbbell", "mesh", "textured"}
        ``"textured"``: the sphere scene with colour patches (see
        :func:`~lightscan.sim.scene.make_scene`).
    codec : str
        Registered codec name (see :func:`lightscan.patterns.registry.codec_from_name`).
    codec_params : dict, optional
        Parameters of the codec besides the projector size.
    mesh_path : path, optional
        Triangle mesh (PLY/OBJ/STL) for ``scene="mesh"``.
    rig : VirtualRig, optional
        A ready virtual rig (else the default desktop rig with ``scene``).
    rng : Generator or int or None
        Randomness of the camera noise.
    n_cameras : int, optional
        Cameras to scan with: 1 to 4 for the default rig (default 1; cameras around the
        projector, see :func:`~lightscan.sim.default_rig.default_rig_model`); for a given
        ``rig``, its first ``n_cameras`` cameras (default all of them).
    rig_scale : float
        Resolution scale of the default rig (:func:`~lightscan.sim.default_rig.scaled_rig_model`;
        e.g. 0.25 for a quick 320x256 scan); not allowed with ``rig``.
    camera_channels : {1, 3}
        1: monochrome virtual cameras (grey captures, grey point colours); 3: RGB cameras
        (:class:`~lightscan.sim.colour.CameraColour` defaults, white balanced for the
        projector's white): RGB captures (``cam<i>/captures`` as RGB PNG, the manifest's
        ``channels`` 3), decoded from their grey levels, and each point coloured with its
        pixel in the white frame. Not allowed with ``rig`` (it has its own cameras).

    Raises
    ------
    OutputExistsError
        When ``out`` is a non-empty folder and ``overwrite`` is False.
    InputError
        For an unknown scene or codec, bad codec parameters, or a camera count the rig
        does not have.
    """
    from lightscan.patterns.registry import codec_from_name
    from lightscan.sim.colour import CameraColour
    from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
    from lightscan.sim.renderer import RenderSettings

    report = progress or _no_progress
    n_cams = _check_n_cameras(n_cameras, rig)
    if rig is not None and rig_scale != 1.0:
        raise InputError(f"rig_scale: expected 1.0 with a ready rig (it has its own resolution), got {rig_scale!r}")
    if isinstance(rig_scale, bool) or not isinstance(rig_scale, (int, float)) or not rig_scale > 0:
        raise InputError(f"rig_scale: expected a number > 0, got {rig_scale!r}")
    if camera_channels not in (1, 3) or isinstance(camera_channels, bool):
        raise InputError(f"camera_channels: expected 1 (mono) or 3 (RGB), got {camera_channels!r}")
    if rig is not None and camera_channels != 1:
        raise InputError("camera_channels: expected 1 with a ready rig (its cameras are what they are), got 3")
    settings = RenderSettings(colour=CameraColour()) if camera_channels == 3 else None
    folder = ScanFolder.stage(out, overwrite=overwrite)
    with folder:  # a failure deletes the staging folder
        report("set up rig", 0, 1)
        if rig is not None:
            vrig = rig
        elif n_cams == 1 and rig_scale == 1.0:
            vrig = make_virtual_rig(scene, rng=rng, mesh_path=mesh_path, settings=settings)
        else:
            rig_model = scaled_rig_model(float(rig_scale), n_cameras=n_cams)  # type: ignore[arg-type]
            vrig = make_virtual_rig(scene, model=rig_model, rng=rng, mesh_path=mesh_path, settings=settings)
        report("set up rig", 1, 1)
        model: RigModel = vrig.model
        the_codec = codec_from_name(codec, model.projector.size, **(codec_params or {}))
        frames = the_codec.generate()
        labels = the_codec.frame_labels()
        capture = Sequencer(vrig.projector, vrig.cameras[:n_cams]).run(
            frames, labels=labels, progress=lambda done, total: report("capture", done, total)
        )
        if n_cams > 1:
            return _scan_virtual_multi(folder, the_codec, vrig, capture.stacks, scene=scene, progress=report)
        stack = capture.stacks[0]
        folder.write_captures(0, stack)
        save_rig_calibration(folder.path_of("rig.json"), RigCalibration(model, source="virtual rig"), overwrite=True)
        report("decode and triangulate", 0, 1)
        view = captures_to_maps(the_codec, stack, model, 0)
        corr, pmap = view.correspondence, view.pointmap
        report("decode and triangulate", 1, 1)
        stats = truth_stats(pmap, vrig.truth(0))
        return _finish(
            folder,
            the_codec,
            corr,
            pmap,
            rig_source="virtual",
            stack=stack,
            extra_stats=stats,
            notes=f"virtual rig, scene {scene!r}",
            progress=report,
            model=model,
        )


def _check_n_cameras(n_cameras: Any, rig: Any) -> int:
    """The number of cameras to scan with (see :func:`scan_virtual`)."""
    from lightscan.sim.default_rig import MULTI_CAMERA_COUNTS

    available = len(rig.model.cameras) if rig is not None else max(MULTI_CAMERA_COUNTS)
    if n_cameras is None:
        return len(rig.model.cameras) if rig is not None else 1
    if isinstance(n_cameras, bool) or not isinstance(n_cameras, (int, np.integer)) or not 1 <= n_cameras <= available:
        where = "the rig has" if rig is not None else "the default rig offers"
        raise InputError(f"n_cameras: expected 1..{available} ({where} {available}), got {n_cameras!r}")
    return int(n_cameras)


def _scan_virtual_multi(
    folder: ScanFolder,
    codec: Codec,
    vrig: Any,
    stacks: Sequence[np.ndarray],
    *,
    scene: str,
    progress: ProgressCallback,
) -> ScanSummary:
    model: RigModel = vrig.model
    for i, stack in enumerate(stacks):
        folder.write_captures(i, stack)
    save_rig_calibration(folder.path_of("rig.json"), RigCalibration(model, source="virtual rig"), overwrite=True)
    corrs, pmaps = _decode_and_triangulate(codec, stacks, model, free_running=False, progress=progress)
    truths = [vrig.truth(i) for i in range(len(stacks))]
    camera_stats = [truth_stats(p, t) for p, t in zip(pmaps, truths, strict=True)]
    fused = {**fused_truth_stats(pmaps, truths), **coverage_stats(model, pmaps, truths)}
    return _finish_multi(
        folder,
        codec,
        corrs,
        pmaps,
        stacks,
        model,
        rig_source="virtual",
        camera_stats=camera_stats,
        extra_stats=fused,
        notes=f"virtual rig, scene {scene!r}, {len(stacks)} cameras",
        progress=progress,
    )


def _check_codec_fits(codec: Codec, model: RigModel) -> None:
    if codec.projector_size != model.projector.size:
        raise InputError(
            f"codec: made for a {codec.projector_size} projector, the calibration's projector is {model.projector.size}"
        )


def reconstruct_captures(
    captures_dir: str | Path,
    calibration: str | Path | RigCalibration,
    codec: Codec,
    out: str | Path,
    *,
    pattern: str = "*.png",
    free_running: bool = False,
    overwrite: bool = False,
    colour: bool = False,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Decode captures from disk, triangulate with a calibration, write a scan folder.

    With ``colour``, colour frames are kept as RGB: the scan folder stores them so, the
    codec decodes their grey levels (:func:`~lightscan.patterns.rgb_to_grey`) and every
    point gets its pixel's colour in the white frame. Grey frames stay grey either way.

    Raises
    ------
    MissingFileError, FileFormatError, ShapeError
        For a missing folder, unreadable or mixed-size images, or the wrong frame count.
    CalibrationError
        When the calibration's camera size differs from the captures'.
    OutputExistsError
        When ``out`` is a non-empty folder and ``overwrite`` is False.
    """
    calib = calibration if isinstance(calibration, RigCalibration) else load_rig_calibration(calibration)
    _check_codec_fits(codec, calib.model)
    stack, _files = read_image_stack(
        captures_dir, pattern=pattern, expected_count=codec.n_frames, codec_name=codec.name, colour=colour
    )
    calib.model.check_capture_size(0, stack.shape[1], stack.shape[2])
    folder = ScanFolder.stage(out, overwrite=overwrite)
    with folder:  # a failure deletes the staging folder
        source = str(calibration) if not isinstance(calibration, RigCalibration) else (calib.source or "in memory")
        return reconstruct_stack(
            stack,
            calib,
            codec,
            folder,
            rig_source=source,
            notes=f"reconstructed from {captures_dir}",
            free_running=free_running,
            progress=progress,
        )


def reconstruct_stack(
    stack: np.ndarray,
    calib: RigCalibration,
    codec: Codec,
    folder: ScanFolder,
    *,
    rig_source: str,
    notes: str = "",
    free_running: bool = False,
    extra_outputs: dict[str, str] | None = None,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Write a capture stack into an open scan folder, decode, triangulate and export.

    ``extra_outputs`` names files the caller already wrote into the folder (relative
    paths) so that the manifest lists them.
    """
    report = progress or _no_progress
    _check_codec_fits(codec, calib.model)
    calib.model.check_capture_size(0, stack.shape[1], stack.shape[2])
    folder.write_captures(0, stack)
    save_rig_calibration(folder.path_of("rig.json"), calib, overwrite=True)
    report("decode and triangulate", 0, 1)
    view = captures_to_maps(codec, stack, calib.model, 0, free_running=free_running)
    corr, pmap = view.correspondence, view.pointmap
    report("decode and triangulate", 1, 1)
    summary = _finish(
        folder,
        codec,
        corr,
        pmap,
        rig_source=rig_source,
        stack=stack,
        extra_stats={},
        notes=notes,
        progress=report,
        extra_outputs=extra_outputs,
        model=calib.model,
    )
    return summary


def reconstruct_stacks(
    stacks: Sequence[np.ndarray],
    calib: RigCalibration,
    codec: Codec,
    folder: ScanFolder,
    *,
    rig_source: str,
    notes: str = "",
    free_running: bool = False,
    extra_outputs: dict[str, str] | None = None,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """:func:`reconstruct_stack` for several cameras sharing the projector (stack ``i`` is camera ``i``).

    One stack gives exactly what :func:`reconstruct_stack` gives. Several write the
    per-camera maps and the fused world-frame cloud (layout in :func:`scan_virtual`).

    Raises
    ------
    InputError
        No stacks, or more stacks than the calibration has cameras.
    CalibrationError
        A stack's size differs from its camera's in the calibration.
    """
    stacks = list(stacks)
    if not stacks:
        raise InputError("stacks: expected one capture stack per camera, got none")
    n_model = len(calib.model.cameras)
    if len(stacks) > n_model:
        raise InputError(f"stacks: the calibration has {n_model} camera(s), got {len(stacks)} capture stacks")
    if len(stacks) == 1:
        return reconstruct_stack(
            stacks[0],
            calib,
            codec,
            folder,
            rig_source=rig_source,
            notes=notes,
            free_running=free_running,
            extra_outputs=extra_outputs,
            progress=progress,
        )
    report = progress or _no_progress
    _check_codec_fits(codec, calib.model)
    for i, stack in enumerate(stacks):
        if stack.ndim not in (3, 4) or (stack.ndim == 4 and stack.shape[3] != 3):
            raise InputError(
                f"stacks[{i}]: expected a (T, H, W) grey or (T, H, W, 3) RGB stack, got shape {stack.shape}"
            )
        calib.model.check_capture_size(i, stack.shape[1], stack.shape[2])
    for i, stack in enumerate(stacks):
        folder.write_captures(i, stack)
    save_rig_calibration(folder.path_of("rig.json"), calib, overwrite=True)
    corrs, pmaps = _decode_and_triangulate(codec, stacks, calib.model, free_running=free_running, progress=report)
    return _finish_multi(
        folder,
        codec,
        corrs,
        pmaps,
        stacks,
        calib.model,
        rig_source=rig_source,
        camera_stats=[{} for _ in stacks],
        extra_stats={},
        notes=notes,
        progress=report,
        extra_outputs=extra_outputs,
    )


def reconstruct_scan(
    scan_dir: str | Path,
    out: str | Path,
    *,
    calibration: str | Path | RigCalibration | None = None,
    codec: Codec | None = None,
    free_running: bool = False,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Reconstruct a scan folder again from its captures, with every camera its manifest lists.

    Parameters
    ----------
    scan_dir : path
        A complete scan folder (with ``manifest.json``); camera ``i`` is the manifest's
        ``cameras[i]``, its frames the ``frame_*.png`` of its ``captures`` folder.
    out : path
        The new scan folder.
    calibration : path or RigCalibration, optional
        Default: the scan's own ``rig.json``.
    codec : Codec, optional
        Default: the codec of the manifest.

    Raises
    ------
    MissingFileError, FileFormatError
        No such scan folder, no valid manifest, missing or unreadable captures or calibration.
    InputError
        A manifest without cameras, or more cameras than the calibration has.
    CalibrationError
        The captures do not fit the calibration.
    OutputExistsError
        When ``out`` is a non-empty folder and ``overwrite`` is False.
    """
    from lightscan.patterns.registry import codec_from_dict

    source_folder = ScanFolder.open(scan_dir)
    manifest = source_folder.read_manifest()
    if not manifest.cameras:
        raise InputError(f"scan_dir: the manifest of {str(scan_dir)!r} lists no cameras")
    the_codec = codec if codec is not None else codec_from_dict(dict(manifest.codec))
    if calibration is None:
        calibration = source_folder.path_of("rig.json")
    calib = calibration if isinstance(calibration, RigCalibration) else load_rig_calibration(calibration)
    _check_codec_fits(the_codec, calib.model)
    if len(manifest.cameras) > len(calib.model.cameras):
        raise CalibrationError(
            f"calibration: the scan has {len(manifest.cameras)} cameras, the calibration {len(calib.model.cameras)}"
        )
    stacks = []
    for i, entry in enumerate(manifest.cameras):
        rel = Path(entry["captures"])
        where = rel if rel.is_absolute() else source_folder.path / rel
        stack, _ = read_image_stack(
            where,
            pattern="frame_*.png",
            expected_count=the_codec.n_frames,
            codec_name=the_codec.name,
            colour=entry.get("channels", 1) == 3,
        )
        calib.model.check_capture_size(i, stack.shape[1], stack.shape[2])
        stacks.append(stack)
    folder = ScanFolder.stage(out, overwrite=overwrite)
    with folder:  # a failure deletes the staging folder
        source = str(calibration) if not isinstance(calibration, RigCalibration) else (calib.source or "in memory")
        return reconstruct_stacks(
            stacks,
            calib,
            the_codec,
            folder,
            rig_source=source,
            notes=f"reconstructed from scan {scan_dir}",
            free_running=free_running,
            progress=progress,
        )


def decode_captures(
    captures_dir: str | Path,
    codec: Codec,
    out: str | Path,
    *,
    pattern: str = "*.png",
    free_running: bool = False,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Decode captures from disk to projector coordinates (no calibration needed).

    Writes ``cam0/decoded.npz`` (u_proj, v_proj, valid, contrast), a colour-mapped
    picture of each decoded coordinate (``decoded_u.png`` / ``decoded_v.png``) and a
    manifest into the folder ``out``.
    """
    report = progress or _no_progress
    stack, _files = read_image_stack(
        captures_dir, pattern=pattern, expected_count=codec.n_frames, codec_name=codec.name
    )
    folder = ScanFolder.stage(out, overwrite=overwrite)
    with folder:  # a failure deletes the staging folder
        report("decode", 0, 1)
        corr = decode_stack(codec, stack, free_running=free_running)
        report("decode", 1, 1)
        maps: dict[str, np.ndarray] = {"valid": corr.valid}
        outputs: dict[str, str] = {"decoded": "cam0/decoded.npz"}
        for axis, values in (("u", corr.u_proj), ("v", corr.v_proj)):
            if values is None:
                continue
            maps[f"{axis}_proj"] = values
            limit = codec.projector_size.width if axis == "u" else codec.projector_size.height
            save_depth_png(
                folder.path_of(f"decoded_{axis}.png"),
                depth_to_rgb(values, corr.valid, vmin_mm=0.0, vmax_mm=float(limit - 1)),
                overwrite=True,
            )
            outputs[f"decoded_{axis}"] = f"decoded_{axis}.png"
        if corr.contrast is not None:
            maps["contrast"] = corr.contrast
        folder.write_maps("cam0/decoded", **maps)
        stats = {"valid_pixels": int(corr.valid.sum()), "valid_fraction": round(corr.valid_fraction, 6)}
        manifest = _manifest(
            codec,
            stack,
            rig_source="none (decode only)",
            outputs=outputs,
            stats=stats,
            notes=f"decoded from {captures_dir}",
            captures=str(Path(captures_dir).resolve()),
        )
        folder.write_manifest(manifest)
        return ScanSummary(folder.path, 0, corr.valid_fraction, outputs, stats)
