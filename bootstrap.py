#!/usr/bin/env python3
"""Set up lightscan in a local virtual environment and run its main job or its tests.

Usage (from the repository root, with only Python >= 3.11 and pip on the machine)::

    python3 bootstrap.py scan [lightscan scan options]   # set up, then scan on the virtual rig
    python3 bootstrap.py test [pytest options]           # set up, then lint, type-check and test

Set-up is idempotent: it creates ``.venv`` beside this file, installs the system
library Open3D needs (libusb-1.0) with apt-get where it is missing and we are root,
and (re)installs the package when ``pyproject.toml`` changed.
"""

from __future__ import annotations

import ctypes.util
import hashlib
import os
import shutil
import subprocess
import sys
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


def ensure_venv() -> None:
    if not PY.exists():
        say(f"creating virtual environment {VENV}")
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text().strip() == digest:
        return
    run([str(PY), "-m", "pip", "install", "-q", "--upgrade", "pip"])
    run([str(PY), "-m", "pip", "install", "-q", "-e", f"{ROOT}[dev]"])
    # compile the numba kernels once now (cached on disk) so the first scan does not pay for it
    run(
        [
            str(PY),
            "-c",
            "from lightscan.decode.kernels import warm_up; print('kernels compiled in %.1f s' % warm_up()['total'])",
        ]
    )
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
        return subprocess.call([str(BIN / "lightscan"), "scan", *args], cwd=ROOT, env=env)
    checks = [
        [str(BIN / "ruff"), "check", "src", "tests", "benchmarks", "bootstrap.py"],
        [str(BIN / "ruff"), "format", "--check", "src", "tests", "benchmarks", "bootstrap.py"],
        [str(PY), "-m", "mypy"],
    ]
    for cmd in checks:
        cmd = [c for c in cmd if c not in ("benchmarks",) or (ROOT / c).exists()]
        say(" ".join(Path(cmd[0]).name if i == 0 else c for i, c in enumerate(cmd)))
        if subprocess.call(cmd, cwd=ROOT, env=env) != 0:
            say("static checks failed")
            return 1
    return subprocess.call([str(PY), "-m", "pytest", *rest], cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
