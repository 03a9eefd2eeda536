"""staged_dir / StagedDir: a folder appears complete or not at all; stale staging folders are cleared."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import OutputExistsError
from lightscan._core.files import STAGING_MARKER, StagedDir, clean_stale_staging, is_staging_name, staged_dir
from lightscan.scan.folder import ScanFolder, ScanManifest


def _names(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir())


def test_commit_puts_the_folder_in_place(tmp_path: Path) -> None:
    out = tmp_path / "result"
    with staged_dir(out) as work:
        (work / "a.txt").write_text("new")
        assert is_staging_name(work.name) and work.parent == tmp_path and not out.exists()
    assert _names(tmp_path) == ["result"] and (out / "a.txt").read_text() == "new"


def test_an_exception_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), staged_dir(tmp_path / "result") as work:
        (work / "half.txt").write_text("half")
        raise RuntimeError("stop")
    assert _names(tmp_path) == []


def test_overwrite_replaces_in_one_step_and_keeps_unwritten_files(tmp_path: Path) -> None:
    out = tmp_path / "result"
    out.mkdir()
    (out / "old.txt").write_text("old")
    (out / "keep.txt").write_text("kept")
    with pytest.raises(OutputExistsError, match="not empty"):
        StagedDir(out)
    staged = StagedDir(out, overwrite=True)
    (staged.path / "old.txt").unlink()
    (staged.path / "old.txt").write_text("new")
    assert (out / "old.txt").read_text() == "old"  # untouched until the commit
    assert staged.commit() == out
    assert (out / "old.txt").read_text() == "new" and (out / "keep.txt").read_text() == "kept"
    assert _names(tmp_path) == ["result"]


def test_stale_staging_of_a_dead_process_is_removed(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f"result{STAGING_MARKER}{pid}-abc"
    stale.mkdir()
    (stale / "half.txt").write_text("half")
    mine = tmp_path / f"result{STAGING_MARKER}{os.getpid()}-def"
    mine.mkdir()
    assert clean_stale_staging(tmp_path / "result") == [stale]
    assert _names(tmp_path) == [mine.name]  # a live process's staging folder is left alone


def test_a_staged_scan_folder_appears_with_its_manifest(tmp_path: Path) -> None:
    out = tmp_path / "scan"
    folder = ScanFolder.stage(out)
    folder.write_maps("cam0/decoded", valid=np.ones((2, 3), bool))
    assert not out.exists() and folder.destination == out
    folder.write_manifest(ScanManifest(codec={"name": "gray"}, rig_source="virtual"))
    assert folder.path == out and ScanFolder.open(out).read_maps("cam0/decoded")["valid"].all()
    assert _names(tmp_path) == ["scan"]
    with pytest.raises(ValueError), ScanFolder.stage(tmp_path / "other") as failed:
        failed.write_maps("m", a=np.zeros(2))
        raise ValueError("stop")
    assert _names(tmp_path) == ["scan"]
