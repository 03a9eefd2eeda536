"""Point-cloud files: PLY (binary little-endian or ASCII) and ASCII XYZ.

PLY files written here hold one ``vertex`` element with ``x y z`` (``float`` by
default, ``double`` with ``dtype="float64"``), optionally ``nx ny nz`` (same type as
the points) and ``red green blue`` (``uchar``). The header carries the comments
``units mm`` and, when given, ``frame <name>``, then the caller's comments. Such files
open in MeshLab, CloudCompare and Open3D.

:func:`read_ply` reads those files and generic vertex PLYs in ``ascii`` or
``binary_little_endian`` format; elements after ``vertex`` (faces of a mesh, ...) are
ignored. XYZ files are one ``x y z`` line per point in mm (no colour: the common
plain-text exchange format).
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_path
from lightscan._core.validation import check_choice, check_shape

__all__ = ["PointCloudData", "read_ply", "read_xyz", "write_ply", "write_xyz"]

PathLike = str | os.PathLike[str]

#: PLY scalar type names → little-endian NumPy type codes.
_PLY_TYPES: dict[str, str] = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_COORD_TYPE = {"float32": ("float", "<f4", "%.9g"), "float64": ("double", "<f8", "%.17g")}
#: Longest PLY header read before giving up (bytes); real headers are a few hundred.
_MAX_HEADER_BYTES = 1 << 20
_UNITS_COMMENT = "units mm"


@dataclass(frozen=True)
class PointCloudData:
    """Points read from (or to be written to) a point-cloud file.

    Attributes
    ----------
    points_mm : (N, 3) float64
        Point coordinates in mm, in the frame named by ``frame``.
    colors : (N, 3) uint8 or None
        Per-point RGB colour.
    normals : (N, 3) float64 or None
        Per-point normal vectors.
    comments : tuple of str
        Every header comment of the file, in order (``"units mm"``, ``"frame cam0"``, ...).
    frame : str or None
        The frame named by a ``frame <name>`` comment, ``None`` when the file has none.
    """

    points_mm: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    comments: tuple[str, ...] = ()
    frame: str | None = None

    def __post_init__(self) -> None:
        points = np.asarray(check_shape(self.points_mm, (None, 3), "PointCloudData.points_mm"), dtype=np.float64)
        object.__setattr__(self, "points_mm", points)
        n = points.shape[0]
        if self.colors is not None:
            colors = check_shape(self.colors, (n, 3), "PointCloudData.colors")
            if colors.dtype != np.uint8:
                raise InputError(f"PointCloudData.colors: expected dtype uint8, got {colors.dtype}")
            object.__setattr__(self, "colors", colors)
        if self.normals is not None:
            normals = np.asarray(check_shape(self.normals, (n, 3), "PointCloudData.normals"), dtype=np.float64)
            object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "comments", tuple(str(c) for c in self.comments))

    @property
    def count(self) -> int:
        """Number of points ``N``."""
        return int(self.points_mm.shape[0])


# --------------------------------------------------------------------------- validation


def _check_points(points_mm: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(points_mm)
    check_shape(arr, (None, 3), name)
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr).all(axis=1)
    bad = int(arr.shape[0] - np.count_nonzero(finite))
    if bad:
        raise InputError(
            f"{name}: {bad} of {arr.shape[0]} rows are not finite (NaN or inf); "
            "pass only valid points (e.g. PointMap.points())"
        )
    return arr


def _check_comment(text: object, name: str) -> str:
    if not isinstance(text, str):
        raise InputError(f"{name}: expected a str, got {type(text).__name__}")
    if "\n" in text or "\r" in text or not text.isascii():
        raise InputError(f"{name}: expected one line of ASCII text, got {text!r}")
    return text


def _header_comments(frame: str | None, comments: tuple[str, ...] | list[str]) -> list[str]:
    user = [_check_comment(c, f"comments[{i}]") for i, c in enumerate(comments)]
    for c in user:
        if c.split()[:1] == ["units"] and c.strip() != _UNITS_COMMENT:
            raise InputError(f"comments: {c!r} contradicts the unit of points_mm (the file says {_UNITS_COMMENT!r})")
    out = [] if _UNITS_COMMENT in user else [_UNITS_COMMENT]
    if frame is not None:
        frame_comment = "frame " + _check_comment(frame, "frame")
        for c in user:
            if c.startswith("frame ") and c != frame_comment:
                raise InputError(f"comments: {c!r} contradicts frame={frame!r}")
        if frame_comment not in user:
            out.append(frame_comment)
    return out + user


# --------------------------------------------------------------------------- PLY writing

#: Rows formatted per chunk by :func:`_write_rows` (bounds the memory of the text).
_ROWS_PER_CHUNK = 1 << 16


def _write_rows(f: BinaryIO, table: np.ndarray, fmts: list[str]) -> None:
    """Write ``table`` (rows by columns) as text lines, one ``%`` format per column.

    Same text as ``numpy.savetxt`` with ``delimiter=" "``, about twice as fast: one
    ``%`` operation formats a whole chunk of rows.
    """
    line = " ".join(fmts) + "\n"
    for start in range(0, table.shape[0], _ROWS_PER_CHUNK):
        chunk = table[start : start + _ROWS_PER_CHUNK]
        f.write(((line * chunk.shape[0]) % tuple(chunk.ravel().tolist())).encode("ascii"))


def write_ply(
    path: PathLike,
    points_mm: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    binary: bool = True,
    dtype: Literal["float32", "float64"] = "float32",
    frame: str | None = None,
    overwrite: bool = False,
    comments: tuple[str, ...] | list[str] = (),
) -> Path:
    """Write points (and optional colours and normals) to a PLY file, atomically.

    Parameters
    ----------
    path : path-like
        Destination file; its folder must exist.
    points_mm : (N, 3) array_like of float
        Point coordinates in mm. Every row must be finite.
    colors : (N, 3) uint8, optional
        RGB colour per point (no rescaling is done: convert to uint8 first).
    normals : (N, 3) array_like of float, optional
        Normal per point, finite.
    binary : bool
        ``True`` for ``binary_little_endian`` (compact, fast), ``False`` for ``ascii``.
    dtype : {"float32", "float64"}
        Type of the stored coordinates and normals. ``"float32"`` (PLY ``float``,
        the type most viewers expect) keeps about 7 significant digits: 0.06 µm at
        1 m. ``"float64"`` (PLY ``double``) stores the values exactly.
    frame : str, optional
        Name of the coordinate frame, written as the comment ``frame <name>``.
    overwrite : bool
        Replace an existing file.
    comments : sequence of str
        Extra header comments, one ASCII line each. ``units mm`` is always written
        (once); a ``units`` comment saying anything else is refused.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShapeError
        ``points_mm``, ``colors`` or ``normals`` does not have shape ``(N, 3)``.
    InputError
        Non-finite rows (the message gives their count), ``colors`` not uint8, values
        beyond the float32 range with ``dtype="float32"``, a bad comment or ``dtype``.
    OutputExistsError, MissingFileError
        ``path`` exists and not ``overwrite``; its folder does not exist.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "cloud.ply"
    >>> _ = write_ply(out, np.array([[0.0, 1.0, 500.0]]), frame="cam0")
    >>> read_ply(out).points_mm
    array([[  0.,   1., 500.]])
    """
    check_choice(dtype, tuple(_COORD_TYPE), "dtype")
    ply_type, np_type, ascii_fmt = _COORD_TYPE[dtype]
    points = _check_points(points_mm, "points_mm")
    n = points.shape[0]
    if dtype == "float32" and n and float(np.abs(points).max()) > float(np.finfo(np.float32).max):
        raise InputError("points_mm: values exceed the float32 range; pass dtype='float64'")
    fields: list[tuple[str, str]] = [("x", np_type), ("y", np_type), ("z", np_type)]
    columns: list[np.ndarray] = [points[:, 0], points[:, 1], points[:, 2]]
    if normals is not None:
        check_shape(np.asarray(normals), (n, 3), "normals")
        nrm = _check_points(normals, "normals")
        fields += [("nx", np_type), ("ny", np_type), ("nz", np_type)]
        columns += [nrm[:, 0], nrm[:, 1], nrm[:, 2]]
    if colors is not None:
        col = check_shape(np.asarray(colors), (n, 3), "colors")
        if col.dtype != np.uint8:
            raise InputError(
                f"colors: expected dtype uint8, got {col.dtype}; convert explicitly (no rescaling is done)"
            )
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        columns += [col[:, 0], col[:, 1], col[:, 2]]
    header_comments = _header_comments(frame, comments)

    lines = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    lines += [f"comment {c}" for c in header_comments]
    lines.append(f"element vertex {n}")
    for name, code in fields:
        lines.append(f"property {ply_type if code == np_type else 'uchar'} {name}")
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")

    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        f.write(header)
        if binary:
            table = np.empty(n, dtype=np.dtype(fields))
            for (name, _), column in zip(fields, columns, strict=True):
                table[name] = column
            table.tofile(f)
        elif n:
            # Round the coordinates to the stored type first, so ASCII and binary files agree.
            store = np.float32 if dtype == "float32" else np.float64
            table2d = np.column_stack([c.astype(store).astype(np.float64) for c in columns])
            _write_rows(f, table2d, [ascii_fmt if code == np_type else "%d" for _, code in fields])
    return Path(path)


# --------------------------------------------------------------------------- PLY reading


@dataclass
class _Element:
    name: str
    count: int
    properties: list[tuple[str, str]]  # (name, numpy code); code "list" for list properties


def _read_header(f: BinaryIO, where: str) -> tuple[str, list[str], list[_Element]]:
    first = f.readline(16)
    if first.rstrip(b"\r\n") != b"ply":
        raise FileFormatError(f"{where}: not a PLY file (it does not start with the line 'ply')")
    fmt = ""
    comments: list[str] = []
    elements: list[_Element] = []
    total = len(first)
    while True:
        raw = f.readline(_MAX_HEADER_BYTES)
        total += len(raw)
        if not raw or total > _MAX_HEADER_BYTES:
            raise FileFormatError(f"{where}: the PLY header has no 'end_header' line")
        try:
            line = raw.decode("ascii").rstrip("\r\n")
        except UnicodeDecodeError:
            raise FileFormatError(f"{where}: the PLY header is not ASCII text") from None
        words = line.split()
        if not words:
            continue
        key = words[0]
        if key == "end_header":
            break
        if key == "comment":
            comments.append(line[len("comment") :].strip())
        elif key == "obj_info":
            continue
        elif key == "format":
            if len(words) != 3:
                raise FileFormatError(f"{where}: bad PLY format line {line!r}")
            if words[1] not in ("ascii", "binary_little_endian"):
                raise FileFormatError(
                    f"{where}: PLY format {words[1]!r} is not supported; expected 'ascii' or 'binary_little_endian'"
                )
            if words[2] != "1.0":
                raise FileFormatError(f"{where}: PLY version {words[2]!r} is not supported; expected '1.0'")
            fmt = words[1]
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise FileFormatError(f"{where}: bad PLY element line {line!r}")
            elements.append(_Element(words[1], int(words[2]), []))
        elif key == "property":
            if not elements:
                raise FileFormatError(f"{where}: PLY property before any element: {line!r}")
            if len(words) == 5 and words[1] == "list":
                elements[-1].properties.append((words[4], "list"))
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                elements[-1].properties.append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise FileFormatError(f"{where}: bad PLY property line {line!r}")
        else:
            raise FileFormatError(f"{where}: unknown PLY header line {line!r}")
    if not fmt:
        raise FileFormatError(f"{where}: the PLY header has no 'format' line")
    return fmt, comments, elements


def _skip_element(f: BinaryIO, text: io.TextIOWrapper | None, element: _Element, where: str) -> None:
    if text is not None:
        for _ in range(element.count):
            if not text.readline():
                raise FileFormatError(f"{where}: the file ends inside element {element.name!r}")
        return
    if any(code == "list" for _, code in element.properties):
        raise FileFormatError(
            f"{where}: element {element.name!r} with list properties comes before 'vertex'; cannot skip it"
        )
    size = np.dtype([(n, "<" + c) for n, c in element.properties]).itemsize * element.count
    if len(f.read(size)) != size:
        raise FileFormatError(f"{where}: the file ends inside element {element.name!r}")


def read_ply(path: PathLike) -> PointCloudData:
    """Read the vertices of a PLY file.

    Reads ``ascii`` and ``binary_little_endian`` PLY files with a ``vertex`` element
    holding scalar ``x y z`` (any PLY number type), optionally ``nx ny nz`` and
    ``red green blue`` (``uchar``); other vertex properties and elements after the
    vertices are ignored. Coordinates are returned as float64 as stored; lightscan's
    files are in mm (the comment ``units mm``).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    PointCloudData

    Raises
    ------
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        Not a PLY file, big-endian or another unsupported format, no ``vertex``
        element, no ``x y z``, list properties in the vertices, a partial set of
        normal or colour properties, non-``uchar`` colours, or a truncated file.
    """
    p = Path(path)
    where = f"PLY file {str(p)!r}"
    if not p.is_file():
        raise MissingFileError(f"path: PLY file {str(p)!r} does not exist")
    with open(p, "rb") as f:
        fmt, comments, elements = _read_header(f, where)
        names = [e.name for e in elements]
        if "vertex" not in names:
            raise FileFormatError(f"{where}: no 'vertex' element (elements: {names})")
        vertex = elements[names.index("vertex")]
        props = dict(vertex.properties)
        if any(code == "list" for code in props.values()):
            raise FileFormatError(f"{where}: the vertex element has list properties; expected scalar properties")
        if not {"x", "y", "z"} <= props.keys():
            raise FileFormatError(f"{where}: the vertex element has no x, y, z properties (has {list(props)})")
        for group in (("nx", "ny", "nz"), ("red", "green", "blue")):
            present = [g for g in group if g in props]
            if present and len(present) != 3:
                raise FileFormatError(f"{where}: vertex has {present} but not all of {list(group)}")
        has_normals = "nx" in props
        has_colors = "red" in props
        if has_colors and any(props[c] != "u1" for c in ("red", "green", "blue")):
            raise FileFormatError(f"{where}: colour properties must be uchar, got {props['red']!r}")

        text = io.TextIOWrapper(f, encoding="ascii", newline=None) if fmt == "ascii" else None
        try:
            for element in elements[: names.index("vertex")]:
                _skip_element(f, text, element, where)
            n = vertex.count
            if text is None:
                dtype = np.dtype([(name, "<" + code) for name, code in vertex.properties])
                need = dtype.itemsize * n
                data = f.read(need)
                if len(data) != need:
                    raise FileFormatError(
                        f"{where}: truncated: {n} vertices need {need} bytes, the file has {len(data)}"
                    )
                table = np.frombuffer(data, dtype=dtype, count=n)

                def column(name: str) -> np.ndarray:
                    return np.asarray(table[name])
            else:
                rows = _read_ascii_rows(text, n, len(vertex.properties), where)
                index = {name: i for i, (name, _) in enumerate(vertex.properties)}

                def column(name: str) -> np.ndarray:
                    values = rows[:, index[name]]
                    # Decimal text of a PLY 'float' is rounded to float32, as a binary file stores it.
                    return values.astype(np.float32) if props[name] == "f4" else values
        finally:
            if text is not None:
                text.detach()

    points = np.stack([column(c).astype(np.float64) for c in ("x", "y", "z")], axis=1).reshape(n, 3)
    normals = None
    if has_normals:
        normals = np.stack([column(c).astype(np.float64) for c in ("nx", "ny", "nz")], axis=1).reshape(n, 3)
    colors = None
    if has_colors:
        raw = np.stack([column(c) for c in ("red", "green", "blue")], axis=1).reshape(n, 3)
        if raw.dtype != np.uint8:  # ASCII values parsed as float
            if not (np.all(raw == np.round(raw)) and np.all((raw >= 0) & (raw <= 255))):
                raise FileFormatError(f"{where}: colour values must be integers in 0..255")
            raw = raw.astype(np.uint8)
        colors = np.ascontiguousarray(raw)
    frame = None
    for c in comments:
        if c.startswith("frame "):
            frame = c[len("frame ") :].strip()
    return PointCloudData(points_mm=points, colors=colors, normals=normals, comments=tuple(comments), frame=frame)


def _read_ascii_rows(text: io.TextIOWrapper, n: int, ncols: int, where: str) -> np.ndarray:
    if n == 0:
        return np.empty((0, ncols), dtype=np.float64)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": reported below as truncation
            rows = np.loadtxt(text, dtype=np.float64, max_rows=n, ndmin=2, comments=None)
    except ValueError as exc:
        raise FileFormatError(f"{where}: bad vertex data: {exc}") from None
    if rows.shape[0] != n:
        raise FileFormatError(f"{where}: truncated: expected {n} vertex lines, found {rows.shape[0]}")
    if rows.shape[1] != ncols:
        raise FileFormatError(f"{where}: expected {ncols} values per vertex line, found {rows.shape[1]}")
    return rows


# --------------------------------------------------------------------------- XYZ


def write_xyz(path: PathLike, points_mm: np.ndarray, *, overwrite: bool = False, precision: int = 4) -> Path:
    """Write points as ASCII ``x y z`` lines (mm), atomically.

    Parameters
    ----------
    path : path-like
        Destination file; its folder must exist.
    points_mm : (N, 3) array_like of float
        Finite point coordinates in mm.
    overwrite : bool
        Replace an existing file.
    precision : int
        Digits after the decimal point (fixed notation). The default 4 rounds to
        0.1 µm, far below any structured-light resolution; the round-trip error is
        at most ``0.5 * 10**-precision`` mm.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShapeError
        ``points_mm`` is not ``(N, 3)``.
    InputError
        Non-finite rows, or ``precision`` not an integer in 0..17.
    OutputExistsError, MissingFileError
        As for :func:`lightscan._core.files.atomic_path`.
    """
    if isinstance(precision, bool) or not isinstance(precision, (int, np.integer)) or not 0 <= precision <= 17:
        raise InputError(f"precision: expected an integer in 0..17, got {precision!r}")
    points = _check_points(points_mm, "points_mm")
    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        _write_rows(f, points, [f"%.{int(precision)}f"] * 3)
    return Path(path)


def read_xyz(path: PathLike) -> np.ndarray:
    """Read an ASCII ``x y z`` file into an ``(N, 3)`` float64 array (mm).

    Blank lines and ``#`` comments are skipped; an empty file gives ``(0, 3)``.

    Raises
    ------
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        A line that is not three numbers.
    """
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: XYZ file {str(p)!r} does not exist")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data" for an empty file
            rows = np.loadtxt(p, dtype=np.float64, ndmin=2, comments="#")
    except (ValueError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"XYZ file {str(p)!r}: expected lines of three numbers 'x y z': {exc}") from None
    if rows.size == 0:
        return np.empty((0, 3), dtype=np.float64)
    if rows.shape[1] != 3:
        raise FileFormatError(f"XYZ file {str(p)!r}: expected 3 numbers per line, found {rows.shape[1]}")
    return rows
