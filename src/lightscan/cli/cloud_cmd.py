"""``lightscan cloud clean | mesh | convert | render``: point clouds and meshes on files and scan folders."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, progress

__all__ = ["register"]

cloud_app = typer.Typer(
    help="Point-cloud and mesh tools (PLY, XYZ, E57, OBJ, STL; mm). Inputs may be scan folders.", no_args_is_help=True
)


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


# --------------------------------------------------------------------------- mesh, convert, render


def _cloud_of(path: Path) -> Path:
    """A scan folder's fused cloud (``cloud_fused.ply``, several cameras) or ``cloud.ply``; or the file itself."""
    from lightscan._core.errors import MissingFileError

    if path.is_dir():
        if (path / "cloud_fused.ply").is_file():
            return path / "cloud_fused.ply"
        cloud = path / "cloud.ply"
        if not cloud.is_file():
            raise MissingFileError(f"input: scan folder {path} has no cloud.ply")
        return cloud
    return path


def _picture_source(path: Path) -> Path:
    """A scan folder's ``mesh.ply`` when it has one, else its ``cloud.ply``; or the file itself."""
    if path.is_dir() and (path / "mesh.ply").is_file():
        return path / "mesh.ply"
    return _cloud_of(path)


def _viewpoint(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"expected three numbers in mm such as 0,0,0, got {text!r}") from None
    return (x, y, z)


@cloud_app.command("mesh")
def mesh_cmd(
    source: Annotated[
        Path,
        typer.Argument(help="A point cloud (.ply, .xyz, .e57) or a scan folder (its cloud_fused.ply, else cloud.ply)."),
    ],
    out: Annotated[
        Path | None, typer.Option(help="Mesh file (.ply, .obj, .stl). Default: mesh.ply in the scan folder.")
    ] = None,
    method: Annotated[str, typer.Option(help="poisson (smooth, trimmed to the data) or ball-pivoting.")] = "poisson",
    voxel_mm: Annotated[
        float | None, typer.Option(help="Down-sample to one point per voxel of this edge (mm).")
    ] = None,
    depth: Annotated[int, typer.Option(help="Poisson octree depth (8 coarse .. 10 fine).")] = 9,
    density_quantile: Annotated[
        float, typer.Option(help="Poisson: drop this fraction of the vertices with the least support.")
    ] = 0.02,
    fill_holes_mm: Annotated[float | None, typer.Option(help="Fill holes up to this radius (mm).")] = None,
    largest_only: Annotated[bool, typer.Option(help="Keep only the largest connected piece.")] = False,
    viewpoint: Annotated[
        str, typer.Option(help="Camera position x,y,z (mm) in the cloud's frame; normals face it.")
    ] = "0,0,0",
    report: Annotated[Path | None, typer.Option(help="Also write the mesh report as JSON here.")] = None,
    ascii_: Annotated[bool, typer.Option("--ascii", help="Text PLY/STL instead of binary.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace existing output files.")] = False,
) -> None:
    """Build a triangle mesh from a point cloud (screened Poisson or ball pivoting) and report its topology."""
    import json

    from lightscan._core.errors import InputError, OutputExistsError
    from lightscan._core.files import atomic_write_text
    from lightscan.cloud.io import read_cloud, write_mesh
    from lightscan.cloud.mesh import MeshSettings, mesh_cloud, mesh_report

    view = _viewpoint(viewpoint)
    try:
        if out is None:
            if not source.is_dir():
                raise InputError("out: expected --out for a file input (only a scan folder has a default)")
            out = source / "mesh.ply"
        for target in (out, report):
            if target is not None and target.exists() and not overwrite:
                raise OutputExistsError(f"out: {target} exists; pass --overwrite to replace it")
        settings = MeshSettings(
            method=method.replace("-", "_"),  # type: ignore[arg-type]
            voxel_mm=voxel_mm,
            viewpoint_mm=view,
            poisson_depth=depth,
            density_quantile=density_quantile,
            fill_holes_mm=fill_holes_mm,
            keep_largest_component=largest_only,
        )
        with progress() as step:
            step("mesh", 0, 3)
            cloud = read_cloud(_cloud_of(source))
            step("mesh", 1, 3)
            mesh = mesh_cloud(cloud, settings)
            step("mesh", 2, 3)
            rep = mesh_report(mesh)
            write_mesh(out, mesh, binary=not ascii_, overwrite=overwrite)
            if report is not None:
                doc = {"mesh": str(out), "settings": settings.to_dict(), "report": rep.to_dict()}
                atomic_write_text(report, json.dumps(doc, indent=2) + "\n", overwrite=overwrite)
            step("mesh", 3, 3)
    except LightscanError as exc:
        fail(exc)
    table = Table(title=f"mesh of {source}", show_header=False, title_justify="left")
    table.add_row("points", f"{cloud.count:,}")
    table.add_row("vertices", f"{rep.n_vertices:,}")
    table.add_row("triangles", f"{rep.n_triangles:,}")
    table.add_row("components", f"{rep.n_components} (largest {100 * rep.largest_component_fraction:.1f} %)")
    table.add_row("non-manifold edges", str(rep.non_manifold_edges))
    table.add_row("boundary edges", str(rep.boundary_edges))
    table.add_row("self-intersecting", "yes" if rep.self_intersecting else "no")
    table.add_row("area", f"{rep.area_mm2:.1f} mm²")
    table.add_row("written", str(out))
    console.print(table)


@cloud_app.command("convert")
def convert_cmd(
    source: Annotated[Path, typer.Argument(help="Cloud (.ply .xyz .e57), mesh (.ply .obj .stl) or scan folder.")],
    target: Annotated[Path, typer.Argument(help="Output file; its suffix picks the format.")],
    ascii_: Annotated[bool, typer.Option("--ascii", help="Text PLY/STL instead of binary.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing output file.")] = False,
) -> None:
    """Convert between PLY, XYZ, E57 (clouds) and PLY, OBJ, STL (meshes); a mesh to a cloud keeps its vertices."""
    from lightscan._core.errors import InputError
    from lightscan.cloud.io import (
        CLOUD_FORMATS,
        MESH_FORMATS,
        PointCloudData,
        is_mesh_file,
        read_cloud,
        read_mesh,
        write_cloud,
        write_mesh,
    )

    try:
        src = _cloud_of(source)
        if target.resolve() == src.resolve():
            raise InputError(f"target: expected a new file, got the input itself ({src})")
        ext = target.suffix.lower().lstrip(".")
        mesh_in = is_mesh_file(src)
        if mesh_in and ext in MESH_FORMATS:
            mesh = read_mesh(src)
            write_mesh(target, mesh, binary=not ascii_, overwrite=overwrite)
            what = f"{mesh.n_triangles:,} triangles, {mesh.n_vertices:,} vertices"
        elif ext in CLOUD_FORMATS:
            if mesh_in:
                m = read_mesh(src)
                cloud = PointCloudData(m.vertices_mm, m.colors, m.normals, m.comments, m.frame)
            else:
                cloud = read_cloud(src)
            write_cloud(target, cloud, binary=not ascii_, overwrite=overwrite)
            what = f"{cloud.count:,} points"
        elif ext in MESH_FORMATS:
            raise InputError(f"target: {src} is a point cloud; build a mesh first with 'lightscan cloud mesh'")
        else:
            listed = ", ".join("." + e for e in CLOUD_FORMATS + MESH_FORMATS if e != "ply") + ", .ply"
            raise InputError(f"target: expected a file ending in one of {listed}, got {str(target)!r}")
    except LightscanError as exc:
        fail(exc)
    console.print(f"wrote {target}: {what}")


@cloud_app.command("render")
def render_cmd(
    source: Annotated[
        Path, typer.Argument(help="Mesh, cloud or scan folder (its mesh.ply if there is one, else cloud.ply).")
    ],
    out: Annotated[Path | None, typer.Option(help="PNG file. Default: render.png in the scan folder.")] = None,
    mode: Annotated[str, typer.Option(help="shaded, colour or height.")] = "shaded",
    width: Annotated[int, typer.Option(help="Picture width (px).")] = 800,
    height: Annotated[int, typer.Option(help="Picture height (px).")] = 600,
    azimuth_deg: Annotated[float, typer.Option(help="Turn the view about the vertical axis (degrees).")] = 0.0,
    elevation_deg: Annotated[float, typer.Option(help="Tilt the view about the horizontal axis (degrees).")] = 0.0,
    scale_bar: Annotated[bool, typer.Option(help="Draw a length scale bar (mm).")] = True,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing picture.")] = False,
) -> None:
    """Render a headless picture (PNG) of a mesh or a point cloud, as the camera saw it or turned."""
    import math

    from lightscan._core.errors import InputError, OutputExistsError
    from lightscan.cloud.io import is_mesh_file, read_cloud, read_mesh
    from lightscan.cloud.render import render_cloud, render_mesh, save_png

    try:
        if out is None:
            if not source.is_dir():
                raise InputError("out: expected --out for a file input (only a scan folder has a default)")
            out = source / "render.png"
        if out.exists() and not overwrite:
            raise OutputExistsError(f"out: {out} exists; pass --overwrite to replace it")
        src = _picture_source(source)
        angles = {"azimuth_rad": math.radians(azimuth_deg), "elevation_rad": math.radians(elevation_deg)}
        view = {"mode": mode, "width": width, "height": height, "scale_bar": scale_bar, **angles}
        if is_mesh_file(src):
            image = render_mesh(read_mesh(src), **view)  # type: ignore[arg-type]
        else:
            image = render_cloud(read_cloud(src), **view)  # type: ignore[arg-type]
        save_png(out, image, overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    console.print(f"wrote {out} ({width} x {height} px, {mode}, from {src})")


def register(app: typer.Typer) -> None:
    """Add ``cloud`` to the lightscan app."""
    from lightscan.cli import cloud_views_cmd

    cloud_views_cmd.add_commands(cloud_app)
    app.add_typer(cloud_app, name="cloud")
