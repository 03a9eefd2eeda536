"""``lightscan compare``: every codec on the same virtual scenes, one table, the claims checked."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, progress

__all__ = ["register"]


def _parse_codecs(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise typer.BadParameter("expected codec names separated by commas, e.g. gray,phase")
    return names


def compare(
    out: Annotated[Path, typer.Argument(help="Folder for comparison.csv/.md/.json/.png (new or empty).")] = Path(
        "comparison"
    ),
    codecs: Annotated[
        str | None, typer.Option("--codecs", help="Codecs to compare, comma separated (default: every registered one).")
    ] = None,
    rig_scale: Annotated[
        float, typer.Option("--rig-scale", help="Resolution scale of the default virtual rig (0.25: 320x256 camera).")
    ] = 0.25,
    speed: Annotated[
        float, typer.Option("--speed", help="Speed of the moving sphere in the table, mm per frame.")
    ] = 0.5,
    speeds: Annotated[
        str, typer.Option("--speeds", help="Speeds of the motion sweep, mm per frame, comma separated.")
    ] = "0,0.25,0.5,1,2,4",
    scenes: Annotated[
        str | None,
        typer.Option("--scenes", help="Scenes to run, comma separated: plane,steps,coloured,dark,noisy,gi,moving."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the camera noise.")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Write into a non-empty OUT folder.")] = False,
) -> None:
    """Scan every codec on the same virtual scenes and compare them.

    Plane (RMS, flatness, coverage), depth edges of a step block, a coloured and a dark
    surface, a noisy camera, a concave corner with interreflections and a sphere moving
    sideways; the table, the claims about the codec families checked against it, a
    figure and JSON go to OUT.
    """
    from lightscan._core.errors import OutputExistsError
    from lightscan.measure.codec_comparison import compare_codecs, evaluate_claims

    try:
        try:
            sweep = tuple(float(s) for s in speeds.split(",") if s.strip())
        except ValueError:
            raise typer.BadParameter(f"--speeds: expected numbers separated by commas, got {speeds!r}") from None
        # refuse a file or a non-empty folder before the long work, but create nothing yet: a refused or failed
        # comparison leaves no folder behind
        if out.exists() and (not out.is_dir() or (not overwrite and any(out.iterdir()))):
            raise OutputExistsError(
                f"out: {str(out)!r} exists and is {'not empty' if out.is_dir() else 'a file'}; "
                "pass --overwrite to write into it, or name a new folder"
            )
        with progress() as report:
            table = compare_codecs(
                _parse_codecs(codecs),
                rig_scale=rig_scale,
                speed_mm_per_frame=speed,
                speeds_mm_per_frame=sweep,
                rng=seed,
                scenarios=None if scenes is None else [x.strip() for x in scenes.split(",") if x.strip()],
                progress=lambda codec, done, total: report("compare", done, total),
            )
        paths = table.save(out, overwrite=True)
    except LightscanError as exc:
        fail(exc)
    shown = ("codec", "frames", "plane_rms_mm", "plane_coverage", "edge_outliers", "coloured_rms_mm", "moving_good")
    view = Table(title=f"codec comparison (rig scale {table.rig_scale:g})", title_justify="left")
    for col in shown:
        view.add_column(col.replace("_", " "))
    for row in table.rows:
        view.add_row(*(f"{v:.3g}" if isinstance(v, float) else str(v) for v in (getattr(row, c) for c in shown)))
    console.print(view)
    for claim in evaluate_claims(table):
        colour = {"confirmed": "green", "contradicted": "red"}.get(claim.verdict, "yellow")
        console.print(f"[{colour}]{claim.verdict}[/]: {claim.claim} ({claim.explanation})", highlight=False)
    for row in table.rows:
        for failure in row.failures:
            console.print(f"[yellow]{row.codec}[/] not measured on {failure}", highlight=False)
    for kind, path in paths.items():
        console.print(f"{kind}: {path}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``compare`` to ``app``."""
    app.command("compare")(compare)
