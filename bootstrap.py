#!/usr/bin/env python3
"""Set up lightscan in a local virtual environment and run its main job or its tests.

Usage (from the repository root, with only Python >= 3.11 and pip on the machine)::

    python3 bootstrap.py scan [lightscan scan options]   # set up, then scan on the virtual rig
    python3 bootstrap.py test [pytest options]           # set up, then lint, type-check and test

Set-up is idempotent: it creates ``.venv`` beside this file, installs the system
library Open3D needs (libusb-1.0) with apt-get where it is missing and we are root,
(re)installs the package when ``pyproject.toml`` changed and compiles the kernels the
default scan runs. It prints the time of each step.
"""

from __future__ import annotations

import ctypes.util
import hashlib
import os
import shutil
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".lightscan-installed"


def say(msg: str) -> None:
    print(f"[bootstrap] {msg}", flush=True)


def run(cmd: list[str], **kw: object) -> None:
    say(" ".join(str(c) for c in cmd))
    subprocess.run(cmd, check=True, **kw)  # type: ignore[call-overload]


def ensure_system_libraries() -> None:
    """Open3D loads libusb-1.0 at import; install it with apt-get where possible."""
    if not sys.platform.startswith("linux") or ctypes.util.find_library("usb-1.0"):
        return
    apt = shutil.which("apt-get")
    if apt is None:
        say("libusb-1.0 is missing and apt-get is not available: install libusb-1.0 with your package manager")
        sys.exit(1)
    prefix = [] if os.geteuid() == 0 else (["sudo"] if shutil.which("sudo") else None)
    if prefix is None:
        say("libusb-1.0 is missing: run 'sudo apt-get install libusb-1.0-0' and try again")
        sys.exit(1)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    run([*prefix, apt, "update", "-qq"], env=env)
    run([*prefix, apt, "install", "-y", "-qq", "libusb-1.0-0"], env=env)


#: Kernel groups the default ``lightscan scan`` runs (Gray code on uint8 captures, then the
#: triangulation tables), compiled at set-up, one process per group so that both cores work.
#: Every other kernel compiles on its first use and is cached on disk like these.
SETUP_KERNEL_GROUPS = ("gray", "triangulate")
SETUP_KERNEL_DTYPES = "uint8"
#: Before the tests, the other groups for every capture dtype, in two processes of about equal
#: work (the tests would otherwise compile them one after the other on one core). Compiled once:
#: later runs load them from the cache in well under a second.
TEST_KERNEL_GROUPS = (("phase",), ("gray", "gray_into", "gray_stream", "triangulate", "tables", "points"))
TEST_KERNEL_DTYPES = "uint8,uint16,float32,float64"


def compile_kernels(batches: tuple[tuple[str, ...], ...], dtypes: str) -> float:
    """Compile numba kernel groups, one process per batch of groups; return the wall time (s)."""
    start = time.perf_counter()
    code = (
        "import sys; from lightscan.decode.kernels import warm_up; "
        "warm_up(groups=tuple(sys.argv[1].split(',')), dtypes=tuple(sys.argv[2].split(',')))"
    )
    procs = [(batch, subprocess.Popen([str(PY), "-c", code, ",".join(batch), dtypes])) for batch in batches]
    failed = [batch for batch, proc in procs if proc.wait() != 0]
    if failed:
        say(f"compiling the kernel groups {failed} failed (see above)")
        sys.exit(1)
    return time.perf_counter() - start


def ensure_venv() -> None:
    if not PY.exists():
        say(f"creating virtual environment {VENV}")
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text().strip() == digest:
        return
    start = time.perf_counter()
    run([str(PY), "-m", "pip", "install", "-q", "--upgrade", "pip"])
    run([str(PY), "-m", "pip", "install", "-q", "-e", f"{ROOT}[dev]"])
    installed = time.perf_counter() - start
    say(f"installed in {installed:.1f} s")
    # compile the default scan's kernels once now (cached on disk) so that the first scan does not pay for them
    say(f"compiling the kernels of the default scan ({', '.join(SETUP_KERNEL_GROUPS)}; one process each)")
    batches = tuple((group,) for group in SETUP_KERNEL_GROUPS)
    say(f"kernels compiled in {compile_kernels(batches, SETUP_KERNEL_DTYPES):.1f} s")
    STAMP.write_text(digest)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("scan", "test"):
        print(__doc__)
        return 2
    ensure_system_libraries()
    ensure_venv()
    job, rest = argv[0], argv[1:]
    env = dict(os.environ, MPLBACKEND="Agg")
    if job == "scan":
        args = rest or ["--out", "scans/demo", "--overwrite"]
        start = time.perf_counter()
        code = subprocess.call([str(BIN / "lightscan"), "scan", *args], cwd=ROOT, env=env)
        say(f"scan finished in {time.perf_counter() - start:.1f} s")
        return code
    checks = [
        [str(BIN / "ruff"), "check", "src", "tests", "benchmarks", "bootstrap.py"],
        [str(BIN / "ruff"), "format", "--check", "src", "tests", "benchmarks", "bootstrap.py"],
        [str(PY), "-m", "mypy"],
        [str(BIN / "lint-imports")],  # the layer contract of pyproject.toml [tool.importlinter]
    ]
    for cmd in checks:
        cmd = [c for c in cmd if c not in ("benchmarks",) or (ROOT / c).exists()]
        say(" ".join(Path(cmd[0]).name if i == 0 else c for i, c in enumerate(cmd)))
        if subprocess.call(cmd, cwd=ROOT, env=env) != 0:
            say("static checks failed")
            return 1
    say("compiling (or loading) every kernel the tests use, in two processes")
    say(f"kernels ready in {compile_kernels(TEST_KERNEL_GROUPS, TEST_KERNEL_DTYPES):.1f} s")
    return subprocess.call([str(PY), "-m", "pytest", *rest], cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
