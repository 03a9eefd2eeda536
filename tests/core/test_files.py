"""Atomic writes: all or nothing, never clobber unless asked, no temporary files left."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lightscan._core import files as files_mod
from lightscan._core.errors import InputError, LightscanError, MissingFileError, OutputExistsError
from lightscan._core.files import (
    TMP_MARKER,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    ensure_new_dir,
    temporary_name,
)


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if TMP_MARKER in p.name]


class _Boom(RuntimeError):
    pass


def test_write_bytes_round_trip_and_no_temp_left(tmp_path: Path) -> None:
    data = bytes(range(256)) * 10
    out = atomic_write_bytes(tmp_path / "a.bin", data)
    assert out == tmp_path / "a.bin"
    assert out.read_bytes() == data
    assert _leftovers(tmp_path) == []


def test_write_refuses_existing_and_names_path_and_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with pytest.raises(OutputExistsError) as info:
        atomic_write_bytes(target, b"new")
    msg = str(info.value)
    assert str(target) in msg and "overwrite" in msg
    assert isinstance(info.value, FileExistsError) and isinstance(info.value, LightscanError)
    assert target.read_bytes() == b"old"
    atomic_write_bytes(target, b"new", overwrite=True)
    assert target.read_bytes() == b"new"
    assert _leftovers(tmp_path) == []


def test_text_is_written_verbatim(tmp_path: Path) -> None:
    text = "line one\r\nline two\nµm ünïcode\n"
    atomic_write_text(tmp_path / "t.txt", text)
    assert (tmp_path / "t.txt").read_bytes() == text.encode("utf-8")
    with pytest.raises(InputError, match="text"):
        atomic_write_text(tmp_path / "u.txt", b"bytes")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="data"):
        atomic_write_bytes(tmp_path / "v.bin", "str")  # type: ignore[arg-type]
    assert not (tmp_path / "u.txt").exists() and not (tmp_path / "v.bin").exists()


def test_temporary_name_is_hidden_next_to_target_with_suffix(tmp_path: Path) -> None:
    tmp = temporary_name(tmp_path / "cloud.ply")
    assert tmp.parent == tmp_path
    assert tmp.name.startswith(".cloud.ply" + TMP_MARKER)
    assert tmp.suffix == ".ply"
    assert temporary_name(tmp_path / "cloud.ply") != tmp


def test_failure_in_body_leaves_nothing_and_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "maps.npz"
    with pytest.raises(_Boom), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise _Boom
    assert not target.exists()
    assert _leftovers(tmp_path) == []

    target.write_bytes(b"old")
    with pytest.raises(_Boom), atomic_path(target, overwrite=True) as tmp:
        tmp.write_bytes(b"partial")
        raise _Boom
    assert target.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_failure_during_rename_removes_temp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")

    def broken_replace(src: object, dst: object) -> None:
        raise OSError("disk on fire")

    monkeypatch.setattr(files_mod.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"):
        atomic_write_bytes(target, b"new", overwrite=True)
    assert target.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_destination_created_meanwhile_is_not_clobbered(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    with pytest.raises(OutputExistsError), atomic_path(target) as tmp:
        tmp.write_bytes(b"mine")
        target.write_bytes(b"someone else's")
    assert target.read_bytes() == b"someone else's"
    assert _leftovers(tmp_path) == []


def test_body_that_writes_nothing_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="nothing was written"), atomic_path(tmp_path / "a.bin"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_missing_parent_and_folder_destination(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="does not exist"):
        atomic_write_bytes(tmp_path / "no" / "such" / "a.bin", b"x")
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputExistsError, match="folder"):
        atomic_write_bytes(tmp_path / "d", b"x", overwrite=True)
    assert (tmp_path / "d").is_dir()


def test_writer_that_picks_format_from_suffix_works(tmp_path: Path) -> None:
    np = pytest.importorskip("numpy")
    target = tmp_path / "maps.npz"
    with atomic_path(target) as tmp:
        np.savez_compressed(tmp, a=np.arange(5))  # would append ".npz" to a name without it
    with np.load(target) as z:
        assert z["a"].tolist() == [0, 1, 2, 3, 4]
    assert sorted(os.listdir(tmp_path)) == ["maps.npz"]


def test_ensure_new_dir(tmp_path: Path) -> None:
    nested = ensure_new_dir(tmp_path / "a" / "b")
    assert nested.is_dir()
    assert ensure_new_dir(nested) == nested  # empty: fine
    (nested / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="not empty") as info:
        ensure_new_dir(nested)
    assert "overwrite" in str(info.value)
    assert ensure_new_dir(nested, overwrite=True) == nested
    assert (nested / "keep.txt").read_text() == "mine"
    with pytest.raises(OutputExistsError, match="file"):
        ensure_new_dir(nested / "keep.txt", overwrite=True)
