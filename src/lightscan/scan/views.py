"""Many views of one surface from files: fuse a multi-camera scan folder, register scans of one object.

These are the library functions behind ``lightscan cloud fuse`` and ``lightscan cloud register``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lightscan import __version__
from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_write_text, ensure_new_dir
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.cloud.fusion import FusedCloud, FusionSettings, fuse_weighted, view_clouds_from_pointmaps
from lightscan.cloud.io import read_ply, write_ply
from lightscan.cloud.registration import RegistrationSettings, ScanRegistration, register_scans
from lightscan.geometry.pointmap import PointMap
from lightscan.scan.folder import ScanFolder

__all__ = ["RegisteredFiles", "fuse_scan_folder", "register_cloud_files", "scan_cloud_path"]

#: The cloud a scan folder is registered by: the weighted fusion when it has one, else every point.
_SCAN_CLOUDS = ("cloud_fused.ply", "cloud.ply")


def scan_cloud_path(path: str | Path) -> Path:
    """A scan folder's ``cloud_fused.ply`` (several cameras) or ``cloud.ply``; a file is itself.

    Raises
    ------
    MissingFileError
        No such file, or a folder with neither cloud.
    """
    p = Path(path)
    if p.is_dir():
        for name in _SCAN_CLOUDS:
            if (p / name).is_file():
                return p / name
        raise MissingFileError(f"input: scan folder {p} has no {' or '.join(_SCAN_CLOUDS)}")
    if not p.is_file():
        raise MissingFileError(f"input: no such file or scan folder: {p}")
    return p


def fuse_scan_folder(
    scan_dir: str | Path,
    out: str | Path,
    settings: FusionSettings | None = None,
    *,
    overwrite: bool = False,
) -> FusedCloud:
    """Fuse the cameras of a scan folder by uncertainty weights and write the result as PLY.

    Reads the folder's ``rig.json`` and every ``cam<i>/pointmap.npz`` listed by its manifest
    (world-frame points and ``sigma_mm``), fuses them with
    :func:`~lightscan.cloud.fusion.fuse_weighted` and writes ``out`` (binary PLY, world frame =
    camera 0's, with ``uncertainty_mm`` when every fused point has one).

    Raises
    ------
    MissingFileError, FileFormatError
        No such scan folder, a missing point map or calibration.
    InputError
        A folder with fewer than two cameras.
    OutputExistsError
        ``out`` exists and ``overwrite`` is False.
    """
    folder = ScanFolder.open(scan_dir)
    manifest = folder.read_manifest()
    n = len(manifest.cameras)
    if n < 2:
        raise InputError(f"scan_dir: fusion needs a scan with two or more cameras, {str(scan_dir)!r} has {n}")
    calib = load_rig_calibration(folder.path_of("rig.json"))
    pmaps, sigmas = [], []
    for i in range(n):
        maps = folder.read_maps(f"cam{i}/pointmap")
        try:
            pmaps.append(PointMap(maps["points_mm"], maps["valid"], "world"))
        except KeyError as exc:
            raise FileFormatError(f"scan_dir: cam{i}/pointmap.npz has no {exc.args[0]!r} array") from None
        sigmas.append(maps.get("sigma_mm"))
    fused = fuse_weighted(view_clouds_from_pointmaps(pmaps, sigmas, calib.model), settings)
    sigma = fused.sigma_mm if fused.count and np.isfinite(fused.sigma_mm).all() else None
    comments = (
        f"lightscan {__version__}",
        "frame world (camera 0)",
        f"uncertainty-weighted fusion of {n} cameras of {Path(scan_dir).name}",
        "units mm",
    )
    write_ply(out, fused.points_mm, uncertainty_mm=sigma, overwrite=overwrite, comments=comments)
    return fused


@dataclass(frozen=True)
class RegisteredFiles:
    """What :func:`register_cloud_files` wrote: the result and the files."""

    registration: ScanRegistration
    inputs: tuple[Path, ...]
    outputs: dict[str, str]


def register_cloud_files(
    inputs: Sequence[str | Path],
    out: str | Path,
    settings: RegistrationSettings | None = None,
    *,
    rng: np.random.Generator | int | None = 0,
    overwrite: bool = False,
) -> RegisteredFiles:
    """Register clouds (PLY files or scan folders) of one object into the first one's frame.

    Writes into the folder ``out``: ``registration.json`` (the poses and every pair's fitness
    and RMS, with the inputs and settings), ``merged.ply`` (every cloud moved into the first's
    frame) and ``scan<i>.ply`` (each cloud moved).

    Raises
    ------
    InputError
        Fewer than two inputs, or scans that do not overlap enough.
    MissingFileError, FileFormatError
        An input that does not exist or cannot be read.
    OutputExistsError
        ``out`` is a non-empty folder and ``overwrite`` is False.
    """
    if len(inputs) < 2:
        raise InputError(f"inputs: expected at least two clouds or scan folders, got {len(inputs)}")
    paths = tuple(scan_cloud_path(p) for p in inputs)
    clouds = [read_ply(p) for p in paths]
    out_dir = ensure_new_dir(out, overwrite=overwrite)
    result = register_scans([c.points_mm for c in clouds], settings, rng=rng)
    outputs: dict[str, str] = {}
    moved = []
    for i, (cloud, pose) in enumerate(zip(clouds, result.world_from_scan, strict=True)):
        pts = pose.apply(cloud.points_mm)
        moved.append(pts)
        write_ply(out_dir / f"scan{i}.ply", pts, colors=cloud.colors, overwrite=overwrite,
                  comments=(f"lightscan {__version__}", f"{paths[i]} registered into {paths[0].name}'s frame", "units mm"))  # fmt: skip
        outputs[f"scan{i}"] = f"scan{i}.ply"
    colours = [c.colors for c in clouds if c.colors is not None]
    merged_colours: np.ndarray | None = np.concatenate(colours) if len(colours) == len(clouds) else None
    write_ply(out_dir / "merged.ply", np.concatenate(moved), colors=merged_colours, overwrite=overwrite,
              comments=(f"lightscan {__version__}", f"{len(paths)} registered scans", "units mm"))  # fmt: skip
    outputs["merged"] = "merged.ply"
    record: dict[str, Any] = {
        **result.to_dict(),
        "inputs": [str(p) for p in paths],
        "settings": (settings or RegistrationSettings()).to_dict(),
        "lightscan_version": __version__,
    }
    atomic_write_text(out_dir / "registration.json", json.dumps(record, indent=2), overwrite=overwrite)
    outputs["registration"] = "registration.json"
    return RegisteredFiles(result, paths, outputs)
