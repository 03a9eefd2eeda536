"""``lightscan bench``: the decode / triangulation benchmark suite (``benchmarks/bench_decode.py``).

The suite is development tooling and lives in the source checkout, next to ``src/``
(``benchmarks/``); it is not part of the installed package. From an installed wheel
the command explains where to get it.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from lightscan.cli._common import LightscanError, console, err_console, fail, parse_size

__all__ = ["load_suite", "register"]

#: The checkout root when lightscan runs from ``src/`` (editable install): ``<root>/src/lightscan/cli``.
_CHECKOUT_ROOT = Path(__file__).resolve().parents[3]


def load_suite() -> Any:
    """Import ``benchmarks.bench_decode`` from the source checkout.

    Raises
    ------
    ModuleNotFoundError
        When lightscan does not run from a checkout that has ``benchmarks/``.
    """
    try:
        return importlib.import_module("benchmarks.bench_decode")
    except ModuleNotFoundError:
        if not (_CHECKOUT_ROOT / "benchmarks" / "bench_decode.py").is_file():
            raise ModuleNotFoundError(
                "the benchmark suite is in the source checkout (benchmarks/bench_decode.py), not in the installed "
                f"package; looked in {_CHECKOUT_ROOT}"
            ) from None
        sys.path.insert(0, str(_CHECKOUT_ROOT))
        return importlib.import_module("benchmarks.bench_decode")


def register(app: typer.Typer) -> None:
    """Add ``bench`` to the lightscan app."""

    @app.command("bench")
    def bench(
        size: Annotated[str, typer.Option(help="Camera size WIDTHxHEIGHT of the synthetic captures.")] = "1920x1200",
        repeat: Annotated[int, typer.Option(min=1, help="Best of N runs per measurement.")] = 5,
        peers: Annotated[
            bool, typer.Option(help="Also measure OpenCV structured_light and fringes (when installed).")
        ] = True,
        skip_slow: Annotated[
            bool, typer.Option(help="Skip OpenCV's spatial phase unwrapping (~15 s at 1920x1200).")
        ] = False,
    ) -> None:
        """Time lightscan's decoding and triangulation kernels against the NumPy reference, OpenCV, fringes and
        the memory-bandwidth floor, on synthetic captures; print the table and the targets."""
        camera_size = parse_size(size)
        try:
            suite = load_suite()
        except ModuleNotFoundError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(code=1) from None
        try:
            result = suite.run_suite(
                camera_size,
                repeat,
                peers=peers,
                skip_slow=skip_slow,
                progress=lambda msg: err_console.print(f"[dim]bench: {msg}[/]", highlight=False),
            )
        except LightscanError as exc:
            fail(exc)
        suite.render(result, console)
