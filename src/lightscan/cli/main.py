"""``lightscan``: structured-light 3D measurement from the command line.

One typer app; each command module registers its sub-commands. Each command
parses its options, calls one library function and prints a summary. Library
errors become one red line and exit code 1; no tracebacks.
"""

from __future__ import annotations

import sys

import typer

from lightscan import __version__
from lightscan.cli import (
    acceptance_cmd,
    batch_cmd,
    bench_cmd,
    calibrate_cmd,
    cloud_cmd,
    compare_cmd,
    correct_cmd,
    devices_cmd,
    measure_cmd,
    photometric_cmd,
    results_cmd,
    scan_cmd,
    studio_cmd,
)
from lightscan.cli._common import CommandGroup, console, err_console

app = typer.Typer(
    name="lightscan",
    help="Structured-light 3D measurement: scan on the virtual rig, decode and reconstruct captures on disk.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=CommandGroup,
)
scan_cmd.register(app)
calibrate_cmd.register(app)
devices_cmd.register(app)
bench_cmd.register(app)
cloud_cmd.register(app)
results_cmd.register(app)
acceptance_cmd.register(app)
measure_cmd.register(app)
photometric_cmd.register(app)
correct_cmd.register(app)
batch_cmd.register(app)
studio_cmd.register(app)
compare_cmd.register(app)


@app.command()
def version() -> None:
    """Print the lightscan version."""
    console.print(f"lightscan {__version__}")


def main() -> None:
    """Entry point of the ``lightscan`` console script."""
    try:
        app()
    except KeyboardInterrupt:
        err_console.print("[red]interrupted[/]")
        sys.exit(130)


if __name__ == "__main__":
    main()
