"""Atomic file writes and safe output folders.

Every file lightscan writes goes through these helpers: the content is written to a
temporary file in the destination's folder and then renamed onto the destination in
one step (``os.replace``), so a reader never sees a half-written file and a failed
write leaves nothing behind. Nothing is overwritten unless ``overwrite=True``.

Temporary files are named ``.<name>.tmp-<random><suffix>`` (for example
``.cloud.ply.tmp-3f9a0c1d2b7e4a60.ply``): hidden, next to the destination, and ending
in the destination's suffix so that writers which pick the format from the file name
(OpenCV, matplotlib, ``numpy.savez``) still work.

Whole output folders (scans, calibrations) are built under a staging name
``<name>.partial-<pid>-<random>`` next to the destination and renamed into place at
the end (:func:`staged_dir`, :class:`StagedDir`): a process killed at any point
leaves the previous folder or the complete new one, and the staging folders of dead
processes are removed the next time (:func:`clean_stale_staging`). Code that lists
result folders skips names for which :func:`is_staging_name` is true.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import secrets
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

from lightscan._core.errors import InputError, MissingFileError, OutputExistsError

__all__ = [
    "STAGING_MARKER",
    "TMP_MARKER",
    "StagedDir",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "clean_stale_staging",
    "ensure_new_dir",
    "is_staging_name",
    "staged_dir",
    "temporary_name",
]

#: Marker in the names of temporary files (readers of folders skip hidden names).
TMP_MARKER = ".tmp-"


def temporary_name(path: str | os.PathLike[str]) -> Path:
    """Return a fresh temporary path next to ``path``: ``.<name>.tmp-<random><suffix>``."""
    p = Path(path)
    return p.with_name(f".{p.name}{TMP_MARKER}{secrets.token_hex(8)}{p.suffix}")


def _check_destination(p: Path, overwrite: bool) -> None:
    if p.is_dir():
        raise OutputExistsError(f"path: {str(p)!r} is a folder; refusing to replace a folder with a file")
    if not overwrite and (p.exists() or p.is_symlink()):
        raise OutputExistsError(f"path: {str(p)!r} already exists; pass overwrite=True to replace it")
    parent = p.parent
    if not parent.is_dir():
        raise MissingFileError(f"path: the folder {str(parent)!r} of {p.name!r} does not exist; create it first")


def _fsync_file(p: Path) -> None:
    with open(p, "rb") as f:
        os.fsync(f.fileno())


def _publish(tmp: Path, dest: Path, overwrite: bool) -> None:
    """Move ``tmp`` onto ``dest`` atomically; without ``overwrite`` never clobber."""
    if overwrite:
        os.replace(tmp, dest)
        return
    # A hard link fails atomically if ``dest`` appeared meanwhile; fall back to a
    # check-then-replace on file systems without hard links.
    try:
        os.link(tmp, dest)
    except FileExistsError:
        raise OutputExistsError(
            f"path: {str(dest)!r} already exists (created while writing); pass overwrite=True to replace it"
        ) from None
    except OSError:
        if dest.exists():
            raise OutputExistsError(f"path: {str(dest)!r} already exists; pass overwrite=True to replace it") from None
        os.replace(tmp, dest)
        return
    os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is renamed onto ``path``.

    The temporary path (see :func:`temporary_name`) is in the same folder as ``path``
    and does not exist yet: the body of the ``with`` block creates it. When the block
    finishes without an exception, the file is flushed to disk and renamed onto
    ``path`` with ``os.replace``; when it raises, the temporary file is removed and the
    exception propagates, leaving ``path`` untouched.

    Parameters
    ----------
    path : path-like
        The destination file. Its folder must exist.
    overwrite : bool
        Replace ``path`` if it exists. Without it an existing ``path`` is an error,
        both before the block runs and at the moment of the rename.

    Yields
    ------
    Path
        The temporary path to write to.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false, or ``path`` is a folder.
    MissingFileError
        The folder of ``path`` does not exist, or the block wrote nothing.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "maps.npz"
    >>> with atomic_path(out) as tmp:
    ...     np.savez_compressed(tmp, a=np.zeros(3))
    >>> out.exists()
    True
    """
    dest = Path(path)
    _check_destination(dest, overwrite)
    tmp = temporary_name(dest)
    try:
        yield tmp
        if not tmp.exists():
            raise MissingFileError(f"path: nothing was written to the temporary file for {str(dest)!r}")
        _fsync_file(tmp)
        _publish(tmp, dest, overwrite)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`); return ``path``.

    Raises
    ------
    InputError
        ``data`` is not bytes-like.
    OutputExistsError, MissingFileError
        As for :func:`atomic_path`.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InputError(f"data: expected bytes, got {type(data).__name__}")
    dest = Path(path)
    with atomic_path(dest, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        f.write(data)
    return dest


def atomic_write_text(
    path: str | os.PathLike[str], text: str, *, overwrite: bool = False, encoding: str = "utf-8"
) -> Path:
    """Write ``text`` to ``path`` atomically, encoded with ``encoding``; return ``path``.

    The text is written as given: no newline translation on any platform.

    Raises
    ------
    InputError
        ``text`` is not a str.
    OutputExistsError, MissingFileError
        As for :func:`atomic_path`.
    """
    if not isinstance(text, str):
        raise InputError(f"text: expected a str, got {type(text).__name__}")
    return atomic_write_bytes(path, text.encode(encoding), overwrite=overwrite)


def ensure_new_dir(path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """Create the folder ``path`` (and its parents) for new output; return it.

    An existing empty folder is accepted. An existing non-empty folder is accepted
    only with ``overwrite=True``, and nothing in it is deleted: writers then replace
    the files they write and leave every other file alone.

    Raises
    ------
    OutputExistsError
        ``path`` is an existing file, or a non-empty folder and ``overwrite`` is false.
    """
    p = Path(path)
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise OutputExistsError(f"path: {str(p)!r} exists and is a file, not a folder")
        if not overwrite and any(p.iterdir()):
            raise OutputExistsError(
                f"path: the folder {str(p)!r} exists and is not empty; pass overwrite=True to write into it "
                "(files written are replaced, other files are kept)"
            )
        return p
    p.mkdir(parents=True, exist_ok=True)
    return p


# --------------------------------------------------------------------------- staged folders

#: Marker in the names of staging folders (``<name>.partial-<pid>-<random>``); never a result.
STAGING_MARKER = ".partial-"
_RENAME_EXCHANGE = 2  # Linux renameat2 flag: swap two paths atomically
_AT_FDCWD = -100


def is_staging_name(name: str) -> bool:
    """Whether ``name`` (a file or folder name) is a staging folder of :func:`staged_dir`."""
    return STAGING_MARKER in str(name)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` in one step (Linux ``renameat2``); False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _fsync_dir(p: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(p, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def clean_stale_staging(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the staging folders of ``path`` left by processes that no longer run; return them.

    A staging folder ``<name>.partial-<pid>-<random>`` whose process is gone is an
    interrupted write and is deleted. A previous version set aside during a replace
    (``...-old``) is put back when ``path`` itself is missing, so an interrupted
    replace leaves the previous state.
    """
    dest = Path(path)
    parent = dest.parent
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    prefix = f"{dest.name}{STAGING_MARKER}"
    for entry in sorted(parent.iterdir()):
        if not entry.name.startswith(prefix):
            continue
        pid_text = entry.name[len(prefix) :].split("-", 1)[0]
        if not pid_text.isdigit() or _pid_alive(int(pid_text)):
            continue
        if entry.name.endswith("-old") and entry.is_dir() and not (dest.exists() or dest.is_symlink()):
            with contextlib.suppress(OSError):
                os.rename(entry, dest)
                continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                entry.unlink()
        removed.append(entry)
    return removed


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


class StagedDir:
    """A folder built under a staging name and put in place in one step.

    ``StagedDir(path)`` creates ``<path>.partial-<pid>-<random>`` next to ``path``;
    write into :attr:`path`, then :meth:`commit` renames it onto ``path`` (an
    existing folder, with ``overwrite``, is swapped out in one step and removed),
    or :meth:`discard` deletes it. A process killed before the commit leaves the
    previous ``path`` untouched and a staging folder that the next ``StagedDir``
    for the same ``path`` removes (:func:`clean_stale_staging`).

    Parameters
    ----------
    path : path-like
        The folder to make. It may exist if empty, or with ``overwrite``.
    overwrite : bool
        Replace an existing non-empty folder. Its files are first linked into the
        staging folder, so files the writer does not replace are kept.

    Raises
    ------
    OutputExistsError
        ``path`` is a file, or a non-empty folder and ``overwrite`` is false.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
        dest = Path(path)
        if dest.exists() or dest.is_symlink():
            if not dest.is_dir():
                raise OutputExistsError(f"path: {str(dest)!r} exists and is a file, not a folder")
            if not overwrite and any(dest.iterdir()):
                raise OutputExistsError(
                    f"path: the folder {str(dest)!r} exists and is not empty; pass overwrite=True to replace it "
                    "(files not written again are kept)"
                )
        dest.parent.mkdir(parents=True, exist_ok=True)
        clean_stale_staging(dest)
        self._final = dest
        self._overwrite = bool(overwrite)
        self._staging = dest.with_name(f"{dest.name}{STAGING_MARKER}{os.getpid()}-{secrets.token_hex(6)}")
        if overwrite and dest.is_dir() and any(dest.iterdir()):
            shutil.copytree(dest, self._staging, symlinks=True, copy_function=_link_or_copy)
        else:
            self._staging.mkdir()
        self._state = "open"

    @property
    def path(self) -> Path:
        """Where to write now: the staging folder, or the final folder after :meth:`commit`."""
        return self._final if self._state == "committed" else self._staging

    @property
    def final(self) -> Path:
        """The folder the content ends up in."""
        return self._final

    @property
    def committed(self) -> bool:
        """Whether :meth:`commit` has run."""
        return self._state == "committed"

    def commit(self) -> Path:
        """Put the staging folder in place of :attr:`final`; return :attr:`final`.

        Raises
        ------
        OutputExistsError
            :attr:`final` became a non-empty folder meanwhile and ``overwrite`` is false
            (the staging folder is discarded).
        InputError
            The staged folder was discarded already.
        """
        if self._state == "committed":
            return self._final
        if self._state != "open":
            raise InputError(f"staged folder: {str(self._final)!r} was discarded; nothing to commit")
        dest = self._final
        for name in os.listdir(self._staging):  # leftovers of interrupted atomic writes
            if name.startswith(".") and TMP_MARKER in name:
                with contextlib.suppress(OSError):
                    os.unlink(self._staging / name)
        occupied = dest.is_dir() and any(dest.iterdir())
        if occupied and not self._overwrite:
            self.discard()
            raise OutputExistsError(f"path: the folder {str(dest)!r} was filled while writing; nothing replaced")
        if occupied:
            if _exchange(self._staging, dest):
                shutil.rmtree(self._staging, ignore_errors=True)
            else:
                old = self._staging.with_name(self._staging.name + "-old")
                os.rename(dest, old)
                os.rename(self._staging, dest)
                shutil.rmtree(old, ignore_errors=True)
        else:
            try:
                os.rename(self._staging, dest)  # replaces an empty folder
            except OSError as exc:
                self.discard()
                raise OutputExistsError(f"path: cannot put the new folder at {str(dest)!r}: {exc}") from None
        _fsync_dir(dest.parent)
        self._state = "committed"
        return dest

    def discard(self) -> None:
        """Delete the staging folder (nothing happens to :attr:`final`)."""
        if self._state == "open":
            shutil.rmtree(self._staging, ignore_errors=True)
            self._state = "discarded"


@contextlib.contextmanager
def staged_dir(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a staging folder for ``path``; on success it replaces ``path`` in one step.

    When the block raises, the staging folder is deleted and ``path`` is left as it
    was. See :class:`StagedDir`.

    Raises
    ------
    OutputExistsError
        ``path`` is a file, or a non-empty folder and ``overwrite`` is false.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "result"
    >>> with staged_dir(out) as tmp:
    ...     _ = (tmp / "a.txt").write_text("done")
    >>> (out / "a.txt").read_text()
    'done'
    """
    staged = StagedDir(path, overwrite=overwrite)
    try:
        yield staged.path
    except BaseException:
        staged.discard()
        raise
    staged.commit()
