"""Image stacks on disk: a folder of frames ↔ a ``(T, H, W)`` or ``(T, H, W, 3)`` array.

Frames are read in natural order of their names (``frame_2`` before ``frame_10``) and
keep their dtype (8- or 16-bit integers, or float TIFF): nothing is rescaled.

Colour: arrays are RGB (red first) everywhere in lightscan; the BGR order of OpenCV's
codecs is converted here, once, when reading and writing. Reading has three modes:

============================ ==============================================================
arguments                    colour files give
============================ ==============================================================
default (``to_gray=None``)   grey ``(H, W)`` through :func:`lightscan._core.colour.rgb_to_grey`
                             (0.299 R + 0.587 G + 0.114 B, rounded, in the file's dtype)
``to_gray=False``            a :class:`ShapeError` (grey files only)
``colour=True``              RGB ``(H, W, 3)`` as stored (an alpha channel is dropped)
============================ ==============================================================

Grey files are ``(H, W)`` in every mode; a stack whose frames mix grey and colour is
refused with the first differing file named. Frames are written as lossless PNG (uint8,
uint16) or TIFF (also float32), grey or RGB, each one atomically.

Names starting with ``.`` are skipped when reading: they are hidden files, among them
the temporary files of an interrupted write (see :mod:`lightscan._core.files`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np

from lightscan._core.colour import rgb_to_grey
from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError, ShapeError
from lightscan._core.files import atomic_write_bytes

__all__ = ["encode_image", "natural_sort_key", "read_image", "read_image_stack", "write_image_stack"]

PathLike = str | os.PathLike[str]

_DIGITS = re.compile(r"(\d+)")
#: dtypes each written format holds losslessly.
_FORMAT_DTYPES = {
    ".png": (np.dtype(np.uint8), np.dtype(np.uint16)),
    ".tif": (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)),
}
_COLOUR_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))


def natural_sort_key(name: str) -> tuple[object, ...]:
    """Sort key that orders the digit runs of ``name`` by value: ``f2`` < ``f10``.

    Text parts compare case-insensitively; the name itself breaks ties.
    """
    parts = _DIGITS.split(name)
    # ``split`` with a group alternates text (even index) and digits (odd index).
    return (*(int(t) if i % 2 else t.casefold() for i, t in enumerate(parts)), name)


def _size_str(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"


def _kind(shape: tuple[int, ...]) -> str:
    return "colour (H, W, 3)" if len(shape) == 3 else "grey (H, W)"


def _check_modes(to_gray: bool | None, colour: bool) -> bool:
    """Whether colour images are converted to grey; refuses ``colour=True`` with ``to_gray=True``."""
    if not isinstance(colour, (bool, np.bool_)):
        raise InputError(f"colour: expected True or False, got {colour!r}")
    if colour and to_gray:
        raise InputError("to_gray: expected None or False with colour=True (colour keeps RGB), got True")
    return (not colour) if to_gray is None else bool(to_gray)


def read_image(path: PathLike, *, to_gray: bool | None = None, colour: bool = False) -> np.ndarray:
    """Read one image file as an ``(H, W)`` or RGB ``(H, W, 3)`` array in its own dtype.

    Parameters
    ----------
    path : path-like
        A PNG, TIFF or BMP file (any format OpenCV decodes; lossless ones are meant).
    to_gray : bool or None
        Convert a colour image to grey (``None``: unless ``colour``); ``False`` without
        ``colour`` refuses colour images (see the module notes).
    colour : bool
        Return a colour image as RGB ``(H, W, 3)`` (grey images stay ``(H, W)``).

    Returns
    -------
    (H, W) or (H, W, 3) ndarray
        In the file's dtype (uint8, uint16, float32 ...), RGB channel order.

    Raises
    ------
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        The file is not a readable image (corrupt, truncated or another format).
    ShapeError
        A colour image with ``to_gray=False`` and not ``colour``.
    InputError
        ``colour=True`` together with ``to_gray=True``.
    """
    convert = _check_modes(to_gray, colour)
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: image file {str(p)!r} does not exist")
    try:
        buf = np.frombuffer(p.read_bytes(), dtype=np.uint8)
        image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    except (OSError, cv2.error) as exc:
        raise FileFormatError(f"image file {str(p)!r} cannot be read: {exc}") from None
    if image is None:
        raise FileFormatError(f"image file {str(p)!r} is not a readable image (corrupt, or not PNG/TIFF/BMP)")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        channels = image.shape[2]
        if not convert and not colour:
            raise ShapeError(
                f"image file {str(p)!r}: expected a grey image (H, W), got a colour image of shape {image.shape}; "
                "pass to_gray=True to convert it or colour=True to keep it"
            )
        if channels not in (3, 4) or image.dtype not in _COLOUR_DTYPES:
            raise FileFormatError(f"image file {str(p)!r}: cannot read a {channels}-channel {image.dtype} image")
        rgb = np.ascontiguousarray(image[:, :, 2::-1])  # OpenCV's BGR(A) -> RGB
        image = rgb_to_grey(rgb) if convert else rgb
    if image.ndim not in (2, 3):
        raise FileFormatError(f"image file {str(p)!r}: unexpected image shape {image.shape}")
    return image


def read_image_stack(
    folder: PathLike,
    *,
    pattern: str = "*.png",
    expected_count: int | None = None,
    to_gray: bool | None = None,
    codec_name: str | None = None,
    colour: bool = False,
) -> tuple[np.ndarray, list[Path]]:
    """Read the frames of a capture folder into a ``(T, H, W)`` or ``(T, H, W, 3)`` stack.

    Parameters
    ----------
    folder : path-like
        The capture folder.
    pattern : str
        Glob pattern of the frame files, relative to ``folder`` (``"*.png"``,
        ``"frameSeq_*.png"``, ``"*.tif"``). Hidden names (``.*``) are skipped.
    expected_count : int, optional
        Number of frames there must be (e.g. ``codec.n_frames``).
    to_gray : bool or None
        Convert colour frames to grey (``None``: unless ``colour``); ``False`` without
        ``colour`` refuses colour frames (see the module notes).
    codec_name : str, optional
        Only used to say whose frame count ``expected_count`` is in the error message.
    colour : bool
        Keep colour frames as RGB: the stack is ``(T, H, W, 3)`` if the frames are colour,
        ``(T, H, W)`` if they are grey.

    Returns
    -------
    stack : (T, H, W) or (T, H, W, 3) ndarray
        The frames in natural name order, in their file dtype (uint8, uint16, ...).
    files : list of Path
        The file of each frame, in the same order.

    Raises
    ------
    MissingFileError
        ``folder`` does not exist or is not a folder.
    FileFormatError
        No file matches ``pattern``; a file is not a readable image (it is named);
        frames differ in size, dtype or channels (grey and colour mixed; the first
        differing file and both values are named).
    ShapeError
        The number of frames differs from ``expected_count``; a colour frame with
        ``to_gray=False``.
    InputError
        ``colour=True`` together with ``to_gray=True``; a bad ``pattern``.

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> folder = tempfile.mkdtemp()
    >>> _ = write_image_stack(folder, np.zeros((3, 4, 5), np.uint16))
    >>> stack, files = read_image_stack(folder, expected_count=3)
    >>> stack.shape, stack.dtype, files[0].name
    ((3, 4, 5), dtype('uint16'), 'frame_000.png')
    """
    _check_modes(to_gray, colour)
    root = Path(folder)
    if not root.exists():
        raise MissingFileError(f"folder: capture folder {str(root)!r} does not exist")
    if not root.is_dir():
        raise MissingFileError(f"folder: capture folder {str(root)!r} is a file, not a folder")
    if not isinstance(pattern, str) or not pattern:
        raise InputError(f"pattern: expected a non-empty glob pattern such as '*.png', got {pattern!r}")
    if expected_count is not None and (
        isinstance(expected_count, bool) or not isinstance(expected_count, (int, np.integer)) or expected_count < 1
    ):
        raise InputError(f"expected_count: expected a positive integer or None, got {expected_count!r}")
    try:
        files = [f for f in root.glob(pattern) if f.is_file() and not f.name.startswith(".")]
    except (NotImplementedError, ValueError) as exc:
        raise InputError(f"pattern: expected a glob pattern relative to the folder, got {pattern!r} ({exc})") from None
    files.sort(key=lambda f: natural_sort_key(f.relative_to(root).as_posix()))
    if not files:
        others = sorted(f.name for f in root.iterdir() if not f.name.startswith("."))
        hint = f"; it holds {', '.join(others[:5])}{', ...' if len(others) > 5 else ''}" if others else "; it is empty"
        raise FileFormatError(f"capture folder {str(root)!r} has no files matching {pattern!r}{hint}")
    if expected_count is not None and len(files) != expected_count:
        whose = f" for codec {codec_name}" if codec_name else ""
        raise ShapeError(
            f"expected {int(expected_count)} frames{whose}, found {len(files)} in {str(root)!r} (pattern {pattern!r})"
        )

    first = read_image(files[0], to_gray=to_gray, colour=colour)
    stack = np.empty((len(files), *first.shape), dtype=first.dtype)
    stack[0] = first
    for i, f in enumerate(files[1:], start=1):
        image = read_image(f, to_gray=to_gray, colour=colour)
        if image.ndim != first.ndim:
            raise FileFormatError(
                f"frame {f.name!r} is {_kind(image.shape)} but the first frame {files[0].name!r} is "
                f"{_kind(first.shape)} (in {str(root)!r}); all frames must be grey or all colour"
            )
        if image.shape != first.shape:
            raise FileFormatError(
                f"frame {f.name!r} is {_size_str(image.shape)} px but the first frame {files[0].name!r} is "
                f"{_size_str(first.shape)} px (in {str(root)!r})"
            )
        if image.dtype != first.dtype:
            raise FileFormatError(
                f"frame {f.name!r} is {image.dtype} but the first frame {files[0].name!r} is {first.dtype} "
                f"(in {str(root)!r}); all frames must have one dtype"
            )
        stack[i] = image
    return stack, files


def _frame_regex(prefix: str, suffix: str = ".png") -> re.Pattern[str]:
    return re.compile(re.escape(prefix) + r"\d+" + re.escape(suffix))


def encode_image(image: np.ndarray, suffix: str = ".png") -> bytes:
    """Lossless file bytes of one grey ``(H, W)`` or RGB ``(H, W, 3)`` image (``suffix`` ``.png`` or ``.tif``).

    Raises
    ------
    InputError
        A dtype the format does not hold losslessly, or another suffix.
    ShapeError
        Not ``(H, W)`` or ``(H, W, 3)``.
    FileFormatError
        OpenCV cannot encode it.
    """
    if suffix not in _FORMAT_DTYPES:
        raise InputError(f"suffix: expected one of {sorted(_FORMAT_DTYPES)}, got {suffix!r}")
    arr = np.asarray(image)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ShapeError(f"image: expected shape (H, W) or (H, W, 3), got {arr.shape}")
    if arr.dtype not in _FORMAT_DTYPES[suffix]:
        names = " or ".join(str(d) for d in _FORMAT_DTYPES[suffix])
        raise InputError(f"image: expected dtype {names} (lossless {suffix}), got {arr.dtype}")
    bgr = arr[:, :, ::-1] if arr.ndim == 3 else arr  # RGB -> OpenCV's BGR
    ok, buf = cv2.imencode(suffix, np.ascontiguousarray(bgr))
    if not ok:
        raise FileFormatError(f"image: OpenCV could not encode a {arr.shape} {arr.dtype} image as {suffix}")
    return bytes(buf.tobytes())


def write_image_stack(
    folder: PathLike,
    stack: np.ndarray,
    *,
    prefix: str = "frame_",
    overwrite: bool = False,
    suffix: str = ".png",
) -> list[Path]:
    """Write a ``(T, H, W)`` or RGB ``(T, H, W, 3)`` stack as lossless files ``<prefix>000.png`` ... .

    The folder (and its parents) is created when missing. Each file is written
    atomically. The index has at least 3 digits (more when ``T > 1000``), so
    natural and plain name order agree.

    Without ``overwrite`` the write is refused before any file is written if the
    folder already holds a frame ``<prefix><digits><suffix>``. With ``overwrite`` the
    frames are replaced, and frames ``<prefix><digits><suffix>`` beyond the new count
    (left from a longer earlier stack) are deleted so that reading the folder gives
    exactly this stack; no other file is touched.

    Parameters
    ----------
    folder : path-like
    stack : (T, H, W) or (T, H, W, 3) array
        At least one frame; grey, or RGB (red first). uint8 or uint16 for PNG, also
        float32 for TIFF.
    prefix : str
        File name prefix (no path separators).
    overwrite : bool
    suffix : {".png", ".tif"}
        File format.

    Returns
    -------
    list of Path
        The files written, in frame order.

    Raises
    ------
    ShapeError
        ``stack`` is not ``(T, H, W)`` or ``(T, H, W, 3)`` with ``T >= 1``.
    InputError
        A dtype the format does not store losslessly; a bad ``prefix`` or ``suffix``.
    OutputExistsError
        Frames exist and ``overwrite`` is false.
    """
    arr = np.asarray(stack)
    if arr.ndim not in (3, 4) or (arr.ndim == 4 and arr.shape[3] != 3) or arr.shape[0] < 1 or 0 in arr.shape:
        raise ShapeError(f"stack: expected shape (T, H, W) or (T, H, W, 3) with T >= 1, got {arr.shape}")
    if suffix not in _FORMAT_DTYPES:
        raise InputError(f"suffix: expected one of {sorted(_FORMAT_DTYPES)}, got {suffix!r}")
    if arr.dtype not in _FORMAT_DTYPES[suffix]:
        names = " or ".join(str(d) for d in _FORMAT_DTYPES[suffix])
        raise InputError(f"stack: expected dtype {names} (lossless {suffix}), got {arr.dtype}")
    if not isinstance(prefix, str) or "/" in prefix or "\\" in prefix or prefix.startswith("."):
        raise InputError(f"prefix: expected a file name prefix without path separators or leading '.', got {prefix!r}")
    root = Path(folder)
    if root.exists() and not root.is_dir():
        raise OutputExistsError(f"folder: {str(root)!r} exists and is a file, not a folder")
    root.mkdir(parents=True, exist_ok=True)
    n = arr.shape[0]
    width = max(3, len(str(n - 1)))
    paths = [root / f"{prefix}{i:0{width}d}{suffix}" for i in range(n)]
    frame_re = _frame_regex(prefix, suffix)
    existing = sorted((f for f in root.iterdir() if frame_re.fullmatch(f.name)), key=lambda f: natural_sort_key(f.name))
    if existing and not overwrite:
        raise OutputExistsError(
            f"folder: {str(root)!r} already holds {len(existing)} frame(s) named {prefix}<n>{suffix} "
            f"(first {existing[0].name!r}); pass overwrite=True to replace them"
        )
    for i, path in enumerate(paths):
        atomic_write_bytes(path, encode_image(arr[i], suffix), overwrite=overwrite)
    keep = {p.name for p in paths}
    for stale in existing:
        if stale.name not in keep:
            stale.unlink(missing_ok=True)
    return paths
