"""Shared pieces of the command line: consoles, progress bars, error and summary printing."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table
from typer.core import TyperGroup

from lightscan._core.errors import LightscanError

__all__ = [
    "CommandGroup",
    "LightscanError",
    "console",
    "err_console",
    "fail",
    "parse_size",
    "progress",
    "summary_table",
]

console = Console(stderr=False)
err_console = Console(stderr=True)


@contextmanager
def progress() -> Iterator[Callable[[str, int, int], None]]:
    tasks: dict[str, TaskID] = {}
    with Progress(
        TextColumn("{task.description:<12}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    ) as bar:

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield report


class CommandGroup(TyperGroup):
    """The command group of ``lightscan``: an operating-system error a command did not
    handle (a name too long, no permission, a full disk) is one red line and exit code 1."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except OSError as exc:
            fail(exc)


def fail(exc: BaseException) -> NoReturn:
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def summary_table(summary: Any, title: str) -> None:
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_row("scan folder", str(summary.folder))
    table.add_row("points", f"{summary.n_points:,}")
    table.add_row("valid pixels", f"{100 * summary.valid_fraction:.1f} %")
    for key in ("truth_rms_error_mm", "truth_median_error_mm", "truth_p99_error_mm"):
        if key in summary.stats:
            table.add_row(key.replace("_", " "), f"{summary.stats[key]:.4f}")
    for name, rel in summary.outputs.items():
        table.add_row(name, rel)
    console.print(table)


def parse_size(text: str) -> Any:
    """``WIDTHxHEIGHT`` to an ImageSize, or a typer usage error."""
    from lightscan._core.types import ImageSize

    try:
        w, h = (int(x) for x in text.lower().split("x"))
        return ImageSize(w, h)
    except (ValueError, LightscanError):
        raise typer.BadParameter(f"expected WIDTHxHEIGHT in pixels such as 1280x800, got {text!r}") from None
