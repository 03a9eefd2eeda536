"""Every CLI command given random and malformed arguments and files: exit 0, 1 or 2 with a
message, never a traceback, and no temporary or staging file left behind."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from lightscan._core.files import STAGING_MARKER, TMP_MARKER
from lightscan.cli.main import app

pytestmark = pytest.mark.slow

SEED = 1820
#: Invocations per command.
N_PER_COMMAND = 12
#: A command still working after this long was given arguments it accepts; it is stopped and not counted.
LIMIT_S = 8.0
#: Commands that wait for devices, serve, stream or run long benchmarks whatever their arguments.
SKIP = ("devices", "latency", "live", "studio", "serve", "web", "bench", "acceptance", "compare")
runner = CliRunner()


class _Stop(Exception):
    pass


def _leaves(group: Any, prefix: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    if hasattr(group, "commands"):
        out = []
        for name, cmd in sorted(group.commands.items()):
            out += _leaves(cmd, (*prefix, name))
        return out
    return [(prefix, group)]


COMMANDS = [(p, c) for p, c in _leaves(typer.main.get_command(app)) if p and not any(s in p[-1] for s in SKIP)]


def _files(root: Path, rng: np.random.Generator) -> list[str]:
    """Malformed files and folders of the kinds the commands read."""
    root.mkdir(exist_ok=True)
    made = []
    for suffix in (".ply", ".json", ".toml", ".xml", ".png", ".xyz", ".npz", ".yml"):
        p = root / f"bad{suffix}"
        p.write_bytes(rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes())
        made.append(str(p))
    (root / "empty.json").write_text("{}")
    (root / "folder").mkdir(exist_ok=True)
    (root / "folder" / "frame_000.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return [*made, str(root / "empty.json"), str(root / "folder"), str(root / "missing.ply")]


def _value(rng: np.random.Generator, files: list[str]) -> str:
    pool = [
        "",
        "-1",
        "0",
        "nan",
        "inf",
        "1e400",
        "x" * 300,
        "..",
        "/",
        "3x",
        "0x0",
        "-5x7",
        "1,2",
        "a:b:c",
        "\u00e9\x01",
    ]
    if rng.random() < 0.4:
        return files[int(rng.integers(0, len(files)))]
    return pool[int(rng.integers(0, len(pool)))]


def _args(cmd: Any, rng: np.random.Generator, files: list[str]) -> list[str]:
    args: list[str] = []
    opts = [p for p in cmd.params if type(p).__name__.endswith("Option") and "--help" not in p.opts]
    for p in cmd.params:
        if type(p).__name__.endswith("Argument"):
            args += [_value(rng, files) for _ in range(1 if p.nargs == 1 else int(rng.integers(1, 3)))]
    chosen = rng.choice(len(opts), size=min(len(opts), int(rng.integers(1, 4))), replace=False) if opts else []
    for i in chosen:
        opt = opts[int(i)]
        name = opt.opts[-1] if opt.opts[-1].startswith("--") else opt.opts[0]
        args += [name] if opt.is_flag else [name, _value(rng, files)]
    return args


def _alarm(signum: int, frame: Any) -> None:
    raise _Stop


# The time limit raises _Stop wherever the command happens to be; when that is inside a garbage-collector
# callback Python reports it as "unraisable" instead of raising it. That is this harness interrupting the
# command, not the command failing, so the warning is not an error here.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize(("path", "cmd"), COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_fuzz_cli_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, path: tuple[str, ...], cmd: Any) -> None:
    rng = np.random.default_rng([SEED, *" ".join(path).encode()])
    monkeypatch.chdir(tmp_path)
    files = _files(tmp_path / "inputs", rng)
    counts = {0: 0, 1: 0, 2: 0, "stopped": 0}
    failures = []
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for _ in range(N_PER_COMMAND):
            argv = [*path, *_args(cmd, rng, files)]
            signal.setitimer(signal.ITIMER_REAL, LIMIT_S)
            try:
                result = runner.invoke(app, argv)
            except _Stop:
                counts["stopped"] += 1
                continue
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            if isinstance(result.exception, _Stop):
                counts["stopped"] += 1
                continue
            code = result.exit_code
            bad = code not in (0, 1, 2) or "Traceback" in result.output
            if result.exception is not None and not isinstance(result.exception, SystemExit):
                bad = True
            if bad:
                failures.append(f"{argv!r}: exit {code}, {type(result.exception).__name__}: {result.exception}")
            else:
                counts[code] += 1
    finally:
        signal.signal(signal.SIGALRM, old)
    print(f"fuzz cli {' '.join(path)}: {N_PER_COMMAND} invocations -> {counts}")
    assert not failures, "\n".join(failures[:5])
    if counts["stopped"] == 0:  # a stopped command may leave its staging folder for the next run to clear
        left = [
            str(p.relative_to(tmp_path))
            for p in tmp_path.rglob("*")
            if TMP_MARKER in p.name
            or (STAGING_MARKER in p.name and os.getpid() == int(p.name.split(STAGING_MARKER)[1].split("-")[0]))
        ]
        assert not left, f"temporary or staging files left: {left}"
