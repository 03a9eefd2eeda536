"""``lightscan acceptance``: the VDI/VDE 2634 Part 2 acceptance test on the virtual rig."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.table import Table

from lightscan._core.errors import InputError, OutputExistsError
from lightscan.cli._common import LightscanError, console, err_console, fail, progress

__all__ = ["register"]


class AcceptanceCodec(StrEnum):
    gray_phase = "gray_phase"
    heterodyne = "heterodyne"
    phase_cue = "phase_cue"
    gray = "gray"


def acceptance(
    out: Annotated[Path, typer.Option(help="Folder for report.html and results.json.")],
    codec: Annotated[
        AcceptanceCodec,
        typer.Option(help="Codec of the scans (gray_phase: Gray-code period order + phase shift, the most accurate)."),
    ] = AcceptanceCodec.gray_phase,
    steps: Annotated[int, typer.Option(min=3, help="Phase steps per fringe of a phase codec.")] = 8,
    mpe_pf: Annotated[float | None, typer.Option("--mpe-pf", help="MPE of P_F (mm).")] = None,
    mpe_ps: Annotated[float | None, typer.Option("--mpe-ps", help="MPE of P_S (mm).")] = None,
    mpe_sd: Annotated[float | None, typer.Option("--mpe-sd", help="MPE of SD (mm).")] = None,
    mpe_f: Annotated[float | None, typer.Option("--mpe-f", help="MPE of F (mm).")] = None,
    rig_scale: Annotated[
        float,
        typer.Option("--rig-scale", min=0.05, help="Resolution scale of the virtual rig (0.25: a quick run)."),
    ] = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of the simulated camera noise and the RANSAC draws.")] = 0,
    db: Annotated[
        str | None,
        typer.Option(
            help="Results database URL (default: the results store's default, when SQLAlchemy, the db extra, is installed)."
        ),
    ] = None,
    no_db: Annotated[bool, typer.Option("--no-db", help="Do not record the run in a results database.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace a report already in --out.")] = False,
) -> None:
    """Scan the guideline's artefacts (sphere x 11, dumbbell x 7, plate x 6) in the measuring volume.

    Prints P_F, P_S, SD and F (largest |value| over the poses) against their limits, with the
    points used and removed as outliers and each value's ratio to the rig's point noise, and
    writes report.html and results.json into --out.
    """
    from lightscan.measure.acceptance import (
        AcceptanceLimits,
        record_acceptance,
        run_acceptance,
        write_acceptance_report,
    )
    from lightscan.measure.report import HTML_NAME, JSON_NAME

    if db is not None and no_db:
        raise typer.BadParameter("give either --db URL or --no-db, not both", param_hint="--db")
    store = None
    try:
        if not overwrite:
            for name in (HTML_NAME, JSON_NAME):
                if (out / name).exists():
                    raise OutputExistsError(
                        f"--out: {str(out / name)!r} already exists; pass --overwrite to replace it"
                    )
        limits = AcceptanceLimits(p_f_mm=mpe_pf, p_s_mm=mpe_ps, sd_mm=mpe_sd, f_mm=mpe_f)
        params = {} if codec is AcceptanceCodec.gray else {"n_steps": steps}
        if not no_db:
            store = _open_store(db)  # before the run: a bad URL fails at once
        with progress() as report:
            result = run_acceptance(
                codec=codec.value, codec_params=params, limits=limits, rig_scale=rig_scale, rng=seed, progress=report
            )
        path = write_acceptance_report(result, out, overwrite=overwrite)
        run_id = None if store is None else record_acceptance(result, store, scan=str(out))
    except LightscanError as exc:
        fail(exc)
    finally:
        if store is not None:
            store.close()
    _print(result)
    console.print(f"report: {path}")
    if run_id is not None:
        console.print(f"recorded as run {run_id} in the results store {store.url if store is not None else ''}")


def _open_store(db: str | None) -> Any:
    """The results store of --db (or the default one); without --db a missing database extra is only a note."""
    try:
        from lightscan.measure.store import ResultsStore
    except ImportError:
        if db is not None:
            raise InputError(
                "--db: the results store needs SQLAlchemy (the db extra), which is not installed"
            ) from None
        err_console.print(
            "note: not recorded (the results store needs SQLAlchemy, the db extra); use --no-db to silence this"
        )
        return None
    return ResultsStore(db)


def _print(result: object) -> None:
    from lightscan.measure.acceptance import AcceptanceReport

    assert isinstance(result, AcceptanceReport)
    table = Table(title="VDI/VDE 2634-2 acceptance test (mm)", title_justify="left", box=box.SIMPLE_HEAD)
    columns = (
        ("parameter", 9),
        ("max |value|", 8),
        ("limit", 7),
        ("result", 6),
        ("points used/removed", 12),
        ("ratio to noise", 8),
        ("noise alone", 9),
    )
    for header, width in columns:
        justify = "left" if header in ("parameter", "result") else "right"
        table.add_column(header, justify=justify, width=width)  # type: ignore[arg-type]
    rows = result.table_rows()
    for row in rows:
        style = {"PASS": "green", "FAIL": "bold red"}.get(row[3])
        cells = list(row[:7])
        if style:
            cells[3] = f"[{style}]{row[3]}[/]"
        table.add_row(*cells)
    console.print(table)
    for row in rows:
        console.print(f"{row[0]}: largest at {row[7]}", highlight=False)
    sigma = "-" if result.noise_sigma_mm is None else f"{result.noise_sigma_mm:.4f} mm"
    size = result.volume.size_mm
    console.print(
        f"noise floor sigma {sigma} ({result.noise_source}); measuring volume "
        f"{size[0]:.0f} x {size[1]:.0f} x {size[2]:.0f} mm, L0 {result.volume.diagonal_mm:.1f} mm; "
        f"{len(result.poses)} poses"
    )
    verdict = {True: "[green]PASS[/]", False: "[bold red]FAIL[/]", None: "not judged (no --mpe-* given)"}[result.passed]
    console.print(f"result: {verdict}")


def register(app: typer.Typer) -> None:
    """Add ``acceptance`` to the lightscan app."""
    app.command()(acceptance)
