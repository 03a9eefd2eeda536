"""``lightscan batch SPEC``: many scans through a pipeline on Dask, into a scan store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from lightscan.cli._common import LightscanError, console, err_console, fail, progress

__all__ = ["register"]


def batch(
    spec: Annotated[Path, typer.Argument(help="The batch spec (.toml, or .yaml / .yml with PyYAML).")],
    scheduler: Annotated[
        str | None,
        typer.Option(help="Address of a running Dask scheduler (tcp://host:8786); default: a local cluster."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(min=1, help="Worker processes of the local cluster (default: the spec's, else the CPUs)."),
    ] = None,
    retries: Annotated[
        int | None, typer.Option(min=0, help="Times a failed scan is tried again (default: the spec's).")
    ] = None,
    serial: Annotated[
        bool, typer.Option("--serial", help="Run the scans one by one in this process, without Dask.")
    ] = False,
    rebuild_index: Annotated[
        bool, typer.Option("--rebuild-index", help="Only rebuild the store's index from its scan folders.")
    ] = False,
) -> None:
    """Run every scan of SPEC (capture folders, virtual scans) through its pipeline into its scan store.

    Scans already complete in the store are skipped, so an interrupted batch is finished by
    running it again. Prints how many scans were made, skipped and failed, and the
    throughput; exits with code 1 when a scan failed.
    """
    from lightscan.batch import ScanStore, load_spec, run_batch

    try:
        the_spec = load_spec(spec)
        if rebuild_index:
            with ScanStore(the_spec.store, url=the_spec.results_url) as store:
                rep = store.rebuild_index()
            table = Table(title=f"index of {the_spec.store}", show_header=False, title_justify="left")
            table.add_row("complete scans", str(rep.n_scans))
            table.add_row("rows added", str(rep.n_added))
            table.add_row("rows removed", str(rep.n_removed))
            table.add_row("incomplete folders", ", ".join(rep.invalid) or "none")
            console.print(table)
            return
        with progress() as report:
            result = run_batch(the_spec, scheduler=scheduler, workers=workers, retries=retries, serial=serial,
                               progress=report)  # fmt: skip
    except LightscanError as exc:
        fail(exc)
    n_done = result.count("done")
    table = Table(title=f"batch {spec.name}", show_header=False, title_justify="left")
    table.add_row("store", str(result.store))
    table.add_row("scans", str(len(result.items)))
    table.add_row("made now", str(n_done))
    table.add_row("already in the store", str(result.count("skipped") + result.count("recorded")))
    table.add_row("failed", str(len(result.failed)))
    table.add_row("workers", str(result.workers))
    table.add_row("time", f"{result.elapsed_s:.1f} s")
    if n_done:
        table.add_row("throughput", f"{60.0 * n_done / result.elapsed_s:.1f} scans/min")
    console.print(table)
    for r in result.failed:
        err_console.print(f"[red]failed[/] {escape(r.key)}: {escape(r.error or '')}", highlight=False, soft_wrap=True)
    if result.failed:
        raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Add ``batch`` to the lightscan app."""
    app.command("batch")(batch)
