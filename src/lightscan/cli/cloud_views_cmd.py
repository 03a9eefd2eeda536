"""``lightscan cloud fuse | register``: many views of one surface (several cameras, several poses)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, progress

__all__ = ["add_commands"]


def fuse_cmd(
    scan: Annotated[
        Path, typer.Argument(help="A scan folder with two or more cameras (cam<i>/pointmap.npz, rig.json).")
    ],
    out: Annotated[Path, typer.Option(help="Output PLY (binary, world frame = camera 0's, per-point uncertainty_mm).")],
    radius_mm: Annotated[
        float | None,
        typer.Option(help="Farthest a point of another camera may be to merge (mm); default 1.5x the point spacing."),
    ] = None,
    gate: Annotated[
        float, typer.Option(help="Merge only depths that agree within this many standard deviations.")
    ] = 3.0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output file.")] = False,
) -> None:
    """Merge the cameras of a scan where they overlap, weighted by each point's uncertainty; fill occlusions; drop duplicates."""
    from lightscan._core.errors import OutputExistsError
    from lightscan.cloud.fusion import FusionSettings
    from lightscan.scan.views import fuse_scan_folder

    try:
        if out.exists() and not overwrite:
            raise OutputExistsError(f"out: {out} exists; pass --overwrite to replace it")
        settings = FusionSettings(radius_mm=radius_mm, gate=gate)
        with progress() as report:
            report("fuse", 0, 1)
            fused = fuse_scan_folder(scan, out, settings, overwrite=overwrite)
            report("fuse", 1, 1)
    except LightscanError as exc:
        fail(exc)
    s = fused.summary()
    table = Table(title=f"fused {scan}", show_header=False, title_justify="left")
    table.add_row("input points", f"{s['n_input']:,}")
    for i, n in enumerate(s["points_per_view"]):
        table.add_row(f"kept from camera {i}", f"{n:,}")
    table.add_row("merged from 2+ cameras", f"{s['n_merged']:,}")
    table.add_row("duplicates and outliers removed", f"{s['duplicates_removed']:,}")
    table.add_row("output points", f"{s['n_points']:,}")
    if "median_sigma_mm" in s:
        table.add_row("median uncertainty", f"{s['median_sigma_mm']:.4f} mm")
    table.add_row("merge radius", f"{s['radius_mm']:.3f} mm")
    table.add_row("written", str(out))
    console.print(table)


def register_cmd(
    inputs: Annotated[
        list[Path], typer.Argument(help="Two or more PLY files or scan folders of one object (the first is the frame).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder: registration.json, merged.ply, scan<i>.ply.")],
    voxel_mm: Annotated[float, typer.Option(help="Voxel of the feature matching (mm); ~2-3x the point spacing.")] = 3.0,
    seed: Annotated[int, typer.Option(help="Seed of the random sampling (RANSAC), for repeatable runs.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Write into a non-empty output folder.")] = False,
) -> None:
    """Align scans of one object from several poses: features + RANSAC, point-to-plane ICP, pose-graph refinement."""
    from lightscan._core.errors import OutputExistsError
    from lightscan.cloud.registration import RegistrationSettings
    from lightscan.scan.views import register_cloud_files

    try:
        if out.is_dir() and any(out.iterdir()) and not overwrite:
            raise OutputExistsError(f"out: {out} is not empty; pass --overwrite to write into it")
        settings = RegistrationSettings(voxel_mm=voxel_mm)
        with progress() as report:
            report("register", 0, 1)
            done = register_cloud_files(inputs, out, settings, rng=seed, overwrite=overwrite)
            report("register", 1, 1)
    except LightscanError as exc:
        fail(exc)
    reg = done.registration
    table = Table(title=f"registered {len(done.inputs)} scans into {done.inputs[0]}'s frame", title_justify="left")
    for col in ("pair", "fitness", "RMS (mm)", "within (mm)"):
        table.add_column(col)
    for p in reg.pairs:
        table.add_row(f"{p.source} -> {p.target}", f"{p.fitness:.3f}", f"{p.rms_mm:.4f}", f"{p.max_distance_mm:.3f}")
    console.print(table)
    poses = Table(title="poses (into scan 0's frame)", title_justify="left")
    for col in ("scan", "rotation (deg)", "translation (mm)"):
        poses.add_column(col)
    import numpy as np

    for i, pose in enumerate(reg.world_from_scan):
        t = pose.translation_mm
        poses.add_row(str(i), f"{np.rad2deg(np.linalg.norm(pose.rvec)):.3f}", f"{t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}")
    console.print(poses)
    console.print(f"written: {', '.join(str(Path(out) / rel) for rel in done.outputs.values())}")


def add_commands(cloud_app: typer.Typer) -> None:
    """Add ``fuse`` and ``register`` to the ``cloud`` command group."""
    cloud_app.command("fuse")(fuse_cmd)
    cloud_app.command("register")(register_cmd)
