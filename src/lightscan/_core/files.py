"""Atomic file writes and safe output folders.

Every file lightscan writes goes through these helpers: the content is written to a
temporary file in the destination's folder and then renamed onto the destination in
one step (``os.replace``), so a reader never sees a half-written file and a failed
write leaves nothing behind. Nothing is overwritten unless ``overwrite=True``.

Temporary files are named ``.<name>.tmp-<random><suffix>`` (for example
``.cloud.ply.tmp-3f9a0c1d2b7e4a60.ply``): hidden, next to the destination, and ending
in the destination's suffix so that writers which pick the format from the file name
(OpenCV, matplotlib, ``numpy.savez``) still work.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from lightscan._core.errors import InputError, MissingFileError, OutputExistsError

__all__ = ["TMP_MARKER", "atomic_path", "atomic_write_bytes", "atomic_write_text", "ensure_new_dir", "temporary_name"]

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
