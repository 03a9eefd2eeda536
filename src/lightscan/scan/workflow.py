"""End-to-end scan workflows: capture (or load) → decode → triangulate → scan folder.

These are the library functions behind ``lightscan scan``, ``lightscan decode`` and
``lightscan reconstruct``; the command line only parses options and prints.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan import __version__
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration, save_rig_calibration
from lightscan.cloud.depth_image import depth_to_rgb, save_depth_figure, save_depth_png
from lightscan.cloud.io import write_ply, write_xyz
from lightscan.decode.correspondence import Correspondence
from lightscan.decode.reorder import reorder_free_running
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns._base import Codec
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.folder import ScanFolder, ScanManifest, camera_entry
from lightscan.scan.images import read_image_stack

__all__ = [
    "ProgressCallback",
    "ScanSummary",
    "decode_captures",
    "decode_stack",
    "reconstruct_captures",
    "reconstruct_stack",
    "scan_virtual",
]

#: ``progress(stage, done, total)``: called as work advances (stage is a short label).
ProgressCallback = Callable[[str, int, int], None]


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


@dataclass(frozen=True)
class ScanSummary:
    """What a workflow wrote and the figures it measured."""

    folder: Path
    n_points: int
    valid_fraction: float
    outputs: dict[str, str]
    stats: dict[str, Any] = field(default_factory=dict)


def decode_stack(codec: Codec, stack: np.ndarray, *, free_running: bool = False) -> Correspondence:
    """Decode one camera's capture stack, re-ordering a free-running capture first."""
    if stack.ndim != 3:
        raise InputError(f"captures: expected a (T, H, W) stack of grey frames, got shape {stack.shape}")
    if stack.shape[0] != codec.n_frames:
        raise InputError(f"captures: codec {codec.name!r} expects {codec.n_frames} frames, got {stack.shape[0]}")
    if free_running:
        black_index = getattr(codec, "black_index", None)
        if black_index is None:
            raise InputError(f"free_running: codec {codec.name!r} has no all-black frame to re-order by")
        stack, _ = reorder_free_running(stack, black_index)
    return codec.decode(stack)


def _write_outputs(
    folder: ScanFolder,
    corr: Correspondence,
    pmap: PointMap,
    *,
    texture: np.ndarray | None,
    progress: ProgressCallback,
) -> dict[str, str]:
    outputs: dict[str, str] = {}
    maps: dict[str, np.ndarray] = {"valid": corr.valid}
    if corr.u_proj is not None:
        maps["u_proj"] = corr.u_proj
    if corr.v_proj is not None:
        maps["v_proj"] = corr.v_proj
    if corr.contrast is not None:
        maps["contrast"] = corr.contrast
    folder.write_maps("cam0/decoded", **maps)
    outputs["decoded"] = "cam0/decoded.npz"
    pm: dict[str, np.ndarray] = {"points_mm": pmap.points_mm, "valid": pmap.valid}
    if pmap.residual_mm is not None:
        pm["residual_mm"] = pmap.residual_mm
    folder.write_maps("cam0/pointmap", **pm)
    outputs["pointmap"] = "cam0/pointmap.npz"
    progress("export", 1, 4)

    points = pmap.points()
    colors = None
    if texture is not None:
        grey = np.asarray(texture)[pmap.valid]
        scale = 255.0 / max(float(np.iinfo(texture.dtype).max) if texture.dtype.kind in "ui" else 1.0, 1e-12)
        g = np.clip(grey.astype(np.float64) * scale, 0, 255).astype(np.uint8)
        colors = np.repeat(g[:, None], 3, axis=1)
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
    progress("export", 4, 4)
    return outputs


def _point_stats(pmap: PointMap) -> dict[str, Any]:
    stats: dict[str, Any] = {"valid_pixels": pmap.count, "valid_fraction": round(float(pmap.valid.mean()), 6)}
    if pmap.count:
        z = pmap.points_mm[pmap.valid][:, 2]
        stats["depth_min_mm"] = float(np.min(z))
        stats["depth_max_mm"] = float(np.max(z))
    if pmap.residual_mm is not None and pmap.count:
        stats["median_ray_residual_mm"] = float(np.median(pmap.residual_mm[pmap.valid]))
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
) -> ScanSummary:
    texture = stack[0] if getattr(codec, "white_index", None) is None else stack[codec.white_index]  # type: ignore[attr-defined]
    outputs = _write_outputs(folder, corr, pmap, texture=texture, progress=progress)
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
    entry = camera_entry(0, n_frames=int(stack.shape[0]), size=size, dtype=str(stack.dtype))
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


def _truth_stats(pmap: PointMap, truth: Any) -> dict[str, Any]:
    """Compare a reconstruction with the virtual rig's ground truth."""
    both = pmap.valid & truth.lit
    stats: dict[str, Any] = {
        "truth_lit_pixels": int(truth.lit.sum()),
        "truth_shadow_pixels": int((truth.hit & truth.shadow).sum()),
        "reconstructed_in_shadow": int((pmap.valid & truth.shadow).sum()),
    }
    if both.any():
        err = np.linalg.norm(pmap.points_mm[both] - truth.points_mm[both], axis=-1)
        stats["truth_rms_error_mm"] = float(np.sqrt(np.mean(err**2)))
        stats["truth_median_error_mm"] = float(np.median(err))
        stats["truth_p99_error_mm"] = float(np.percentile(err, 99))
        stats["coverage_of_lit"] = float(both.sum() / max(int(truth.lit.sum()), 1))
    return stats


def scan_virtual(
    out: str | Path,
    *,
    scene: Literal["plane", "sphere", "steps", "dumbbell", "mesh"] = "plane",
    codec: str = "gray",
    codec_params: dict[str, Any] | None = None,
    mesh_path: str | Path | None = None,
    rig: Any = None,
    rng: np.random.Generator | int | None = 0,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Scan a scene on the virtual rig and write a complete scan folder.

    Parameters
    ----------
    out : path
        The scan folder to create (refused before any work if it exists and is
        not empty, unless ``overwrite``).
    scene : {"plane", "sphere", "steps", "dumbbell", "mesh"}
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

    Raises
    ------
    OutputExistsError
        When ``out`` is a non-empty folder and ``overwrite`` is False.
    InputError
        For an unknown scene or codec, or bad codec parameters.
    """
    from lightscan.patterns.registry import codec_from_name
    from lightscan.sim.default_rig import make_virtual_rig

    report = progress or _no_progress
    folder = ScanFolder.create(out, overwrite=overwrite)
    report("set up rig", 0, 1)
    vrig = rig if rig is not None else make_virtual_rig(scene, rng=rng, mesh_path=mesh_path)
    report("set up rig", 1, 1)
    model: RigModel = vrig.model
    the_codec = codec_from_name(codec, model.projector.size, **(codec_params or {}))
    frames = the_codec.generate()
    labels = the_codec.frame_labels() if hasattr(the_codec, "frame_labels") else None
    capture = Sequencer(vrig.projector, vrig.cameras).run(
        frames, labels=labels, progress=lambda done, total: report("capture", done, total)
    )
    stack = capture.stacks[0]
    folder.write_captures(0, stack)
    save_rig_calibration(folder.path_of("rig.json"), RigCalibration(model, source="virtual rig"), overwrite=True)
    report("decode", 0, 1)
    corr = the_codec.decode(stack)
    report("decode", 1, 1)
    report("triangulate", 0, 1)
    pmap = triangulate(corr, model, 0)
    report("triangulate", 1, 1)
    stats = _truth_stats(pmap, vrig.truth(0))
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
    progress: ProgressCallback | None = None,
) -> ScanSummary:
    """Decode captures from disk, triangulate with a calibration, write a scan folder.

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
        captures_dir, pattern=pattern, expected_count=codec.n_frames, codec_name=codec.name
    )
    calib.model.check_capture_size(0, stack.shape[1], stack.shape[2])
    folder = ScanFolder.create(out, overwrite=overwrite)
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
    report("decode", 0, 1)
    corr = decode_stack(codec, stack, free_running=free_running)
    report("decode", 1, 1)
    report("triangulate", 0, 1)
    pmap = triangulate(corr, calib.model, 0)
    report("triangulate", 1, 1)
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
    )
    return summary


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
    folder = ScanFolder.create(out, overwrite=overwrite)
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
