"""``lightscan cloud clean``: outlier removal and voxel down-sampling of a PLY point cloud."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail

__all__ = ["register"]

cloud_app = typer.Typer(help="Point-cloud tools (PLY in, PLY out; mm).", no_args_is_help=True)


@cloud_app.command("clean")
def clean_cmd(
    cloud: Annotated[Path, typer.Argument(help="Input PLY (e.g. a scan folder's cloud.ply).")],
    out: Annotated[Path, typer.Option(help="Output PLY.")],
    voxel_mm: Annotated[
        float | None, typer.Option(help="Voxel edge (mm): one averaged point per voxel. ~ the point spacing.")
    ] = None,
    outliers_std: Annotated[
        float | None,
        typer.Option(help="Drop points whose mean neighbour distance is this many std above the cloud's mean."),
    ] = None,
    neighbors: Annotated[int, typer.Option(help="Neighbours for the outlier statistic.")] = 20,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output file.")] = False,
) -> None:
    """Remove statistical outliers (--outliers-std) and/or even the density (--voxel-mm) of a point cloud."""
    from lightscan._core.errors import InputError, OutputExistsError
    from lightscan.cloud.filters import clean_cloud
    from lightscan.cloud.io import read_ply, write_ply

    try:
        if out.resolve() == cloud.resolve():
            raise InputError(f"out: expected a new file, got the input itself ({cloud})")
        if out.exists() and not overwrite:
            raise OutputExistsError(f"out: {out} exists; pass --overwrite to replace it")
        data = read_ply(cloud)
        cleaned, rep = clean_cloud(data, voxel_mm=voxel_mm, std_ratio=outliers_std, neighbors=neighbors)
        comments = [
            *cleaned.comments,
            f"cleaned by lightscan: outliers_std {outliers_std}, voxel_mm {voxel_mm}, from {rep.n_input} points",
        ]
        write_ply(out, cleaned.points_mm, colors=cleaned.colors, normals=cleaned.normals, overwrite=overwrite,
                  comments=comments)  # fmt: skip
    except LightscanError as exc:
        fail(exc)
    table = Table(title=f"cleaned {cloud}", show_header=False, title_justify="left")
    table.add_row("input points", f"{rep.n_input:,}")
    if outliers_std is not None:
        table.add_row("after outlier removal", f"{rep.n_after_outliers:,}")
    table.add_row("output points", f"{rep.n_output:,}")
    table.add_row("written", str(out))
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add ``cloud`` to the lightscan app."""
    app.add_typer(cloud_app, name="cloud")
