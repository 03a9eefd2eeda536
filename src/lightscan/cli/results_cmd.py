"""``lightscan results``: list, export and plot the measurements in the results database."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail

__all__ = ["register"]

results_app = typer.Typer(
    help="The results database: list, export and plot stored measurements (SQLite by default, PostgreSQL by URL).",
    no_args_is_help=True,
)

#: Rows ``results list`` shows when --limit is not given.
DEFAULT_LIST_ROWS = 100

Db = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Database URL, e.g. sqlite:///results.sqlite or postgresql://user@host/db "
        "(default: $LIGHTSCAN_RESULTS_URL, else lightscan-results.sqlite in the current folder).",
    ),
]
Quantity = Annotated[str | None, typer.Option(help="Only this quantity (e.g. P_F, step_height).")]
Inspection = Annotated[str | None, typer.Option(help="Only runs of this inspection (e.g. coplanarity).")]
Scan = Annotated[str | None, typer.Option(help="Only runs of this scan (folder path or id, as stored).")]
Since = Annotated[
    str | None,
    typer.Option(help="Only runs measured at or after this time: ISO 8601, e.g. 2026-03-01 or 2026-03-01T08:00+01:00 "
                 "(no offset: UTC)."),
]  # fmt: skip
Until = Annotated[str | None, typer.Option(help="Only runs measured before this time (ISO 8601, as --since).")]
Overwrite = Annotated[bool, typer.Option(help="Replace an existing output file.")]


def _time(text: str | None, option: str) -> datetime | None:
    if text is None:
        return None
    try:
        t = datetime.fromisoformat(text.strip())
    except ValueError:
        raise typer.BadParameter(
            f"expected an ISO 8601 date or time such as 2026-03-01 or 2026-03-01T08:00:00+01:00, got {text!r}",
            param_hint=option,
        ) from None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t


def _filters(
    inspection: str | None, scan: str | None, since: str | None, until: str | None, **more: Any
) -> dict[str, Any]:
    return {"inspection": inspection, "scan": scan, "since": _time(since, "--since"), "until": _time(until, "--until"),
            **more}  # fmt: skip


def _check_out(out: Path, overwrite: bool) -> None:
    from lightscan._core.errors import OutputExistsError

    if out.exists() and not overwrite:
        raise OutputExistsError(f"out: {out} exists; pass --overwrite to replace it")


def _open(db: str | None) -> Any:
    from lightscan.measure.store import ResultsStore

    return ResultsStore(db)


#: The fields of ``results list``: name, justification, cell of a row.
_FIELDS: dict[str, tuple[str, Any]] = {
    "run": ("right", lambda r: str(r.run_id)),
    "time (UTC)": ("left", lambda r: r.measured_at.strftime("%Y-%m-%d %H:%M")),
    "inspection": ("left", lambda r: r.inspection),
    "scan": ("left", lambda r: r.scan or "-"),
    "quantity": ("left", lambda r: r.quantity),
    "feature": ("left", lambda r: r.feature or "-"),
    "value ± u": ("right", lambda r: _value(r)),
    "limits": ("left", lambda r: _limits(r)),
    "verdict": ("left", lambda r: {True: "[green]pass[/]", False: "[bold red]FAIL[/]", None: ""}[r.passed]),
}
#: Columns: fields stacked in one cell (one line each) to fit a terminal.
_COLUMNS = (("run",), ("time (UTC)",), ("inspection", "scan"), ("quantity", "feature"), ("value ± u",), ("limits",),
            ("verdict",))  # fmt: skip
#: Fields that move to the title when they are the same on every row shown.
_MAY_MOVE = ("inspection", "scan", "quantity", "feature")


def _table(rows: list[Any], url: str) -> Table:
    cells = {name: [cell(r) for r in rows] for name, (_, cell) in _FIELDS.items()}
    constant = [n for n in _MAY_MOVE if len(rows) > 1 and len(set(cells[n])) == 1 and cells[n][0] != "-"]
    common = ", ".join(f"{n} {cells[n][0]}" for n in constant)
    title = f"{len(rows)} measurements" + (f" ({common})" if common else "")
    table = Table(title=title, caption=url, title_justify="left", caption_justify="left")
    columns = [fields for fields in ([f for f in group if f not in constant] for group in _COLUMNS) if fields]
    for fields in columns:
        table.add_column(" / ".join(fields), justify=_FIELDS[fields[0]][0], no_wrap=fields[0] in ("run", "verdict"))  # type: ignore[arg-type]
    for i in range(len(rows)):
        table.add_row(*("\n".join(cells[f][i] for f in fields) for fields in columns))
    return table


def _value(row: Any) -> str:
    u = "" if row.uncertainty is None else f" ± {row.uncertainty:.2g}"
    return f"{row.value:.6g}{u} {row.unit}"


def _limits(row: Any) -> str:
    lo, hi = row.lower_limit, row.upper_limit
    if lo is None and hi is None:
        return ""
    if lo is None:
        return f"<= {hi:.6g}"
    if hi is None:
        return f">= {lo:.6g}"
    return f"{lo:.6g} .. {hi:.6g}"


@results_app.command("list")
def list_cmd(
    quantity: Quantity = None,
    inspection: Inspection = None,
    scan: Scan = None,
    since: Since = None,
    until: Until = None,
    limit: Annotated[
        int, typer.Option(min=1, help="Show the latest this many measurements (oldest first).")
    ] = DEFAULT_LIST_ROWS,
    db: Db = None,
) -> None:
    """Show stored measurements, oldest first, with their run, limits and verdict."""
    filters = _filters(inspection, scan, since, until, quantity=quantity)
    try:
        with _open(db) as store:
            rows = store.measurements(**filters, limit=limit + 1)
            url = store.url
    except LightscanError as exc:
        fail(exc)
    more = len(rows) > limit
    rows = rows[-limit:]
    if not rows:
        console.print(f"no measurements match in {url}")
        return
    console.print(_table(rows, url))
    if more:
        console.print(f"(the latest {limit} matching measurements; --limit shows more)")


@results_app.command("export")
def export_cmd(
    out: Annotated[Path, typer.Argument(help="Output CSV file.")],
    quantity: Quantity = None,
    inspection: Inspection = None,
    scan: Scan = None,
    since: Since = None,
    until: Until = None,
    limit: Annotated[int | None, typer.Option(min=1, help="Only the latest this many measurements.")] = None,
    overwrite: Overwrite = False,
    db: Db = None,
) -> None:
    """Write the matching measurements to a CSV file (one row per measurement with its run's fields)."""
    filters = _filters(inspection, scan, since, until, quantity=quantity, limit=limit)
    try:
        _check_out(out, overwrite)
        with _open(db) as store:
            n = store.export_csv(out, overwrite=overwrite, **filters)
    except LightscanError as exc:
        fail(exc)
    console.print(f"wrote {n} measurements to {out}")


@results_app.command("trend")
def trend_cmd(
    quantity: Annotated[str, typer.Argument(help="The quantity to plot (e.g. P_F).")],
    out: Annotated[Path, typer.Option(help="Output image (PNG, SVG or PDF by its suffix).")],
    inspection: Inspection = None,
    scan: Scan = None,
    since: Since = None,
    until: Until = None,
    limit: Annotated[int | None, typer.Option(min=1, help="Only the latest this many values.")] = None,
    overwrite: Overwrite = False,
    db: Db = None,
) -> None:
    """Plot a quantity over time: values with ±1 standard uncertainty, the limits, failures ringed in red."""
    from lightscan.measure.store import plot_trend

    filters = _filters(inspection, scan, since, until, quantity=quantity, limit=limit)
    try:
        _check_out(out, overwrite)
        with _open(db) as store:
            rows = store.measurements(**filters)
        if not rows:
            from lightscan._core.errors import InputError

            raise InputError(f"quantity: no measurements of {quantity!r} match the filters in {store.url}")
        plot_trend(rows, out, overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    failed = sum(r.passed is False for r in rows)
    console.print(f"plotted {len(rows)} values of {quantity} ({failed} failed) to {out}")


def register(app: typer.Typer) -> None:
    """Add ``results`` to the lightscan app."""
    app.add_typer(results_app, name="results")
