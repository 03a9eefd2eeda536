"""Point-cloud and mesh files: PLY (binary little-endian or ASCII), XYZ, OBJ, STL and E57.

PLY files written here hold one ``vertex`` element with ``x y z`` (``float`` by
default, ``double`` with ``dtype="float64"``), optionally ``nx ny nz`` (same type as
the points), ``red green blue`` (``uchar``) and ``uncertainty_mm`` (the per-point
standard uncertainty, same type as the points); a mesh adds a ``face`` element
(``list uchar int vertex_indices``). The header carries the comments ``units mm``
and, when given, ``frame <name>``, then the caller's comments. Such files open in
MeshLab, CloudCompare and Open3D.

=========  ========================  ==========================  ======================
format     cloud                     mesh                        round trip
=========  ========================  ==========================  ======================
PLY        :func:`write_ply`,        :func:`write_mesh`,         exact with float64,
           :func:`read_ply`          :func:`read_mesh`           float32 rounding else
XYZ        :func:`write_xyz`,        --                          ``0.5 * 10**-precision``
           :func:`read_xyz`                                      mm
OBJ        --                        :func:`write_mesh`,         exact (17 digits);
                                     :func:`read_mesh`           colours to 1/255
STL        --                        :func:`write_mesh`,         float32 rounding; no
                                     :func:`read_mesh`           colours or normals
E57        :func:`write_e57`,        --                          float32 metres (0.03 µm
           :func:`read_e57`                                      at 500 mm); colours
=========  ========================  ==========================  ======================

:func:`read_cloud` and :func:`write_cloud` pick the format from the file's suffix.
Every writer is atomic and refuses to replace a file unless ``overwrite=True``. E57
needs the optional package pye57 (``pip install lightscan[e57]``).
"""

from __future__ import annotations

import io
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_path
from lightscan._core.validation import check_choice, check_shape

__all__ = [
    "CLOUD_FORMATS",
    "MESH_FORMATS",
    "is_mesh_file",
    "MeshData",
    "PointCloudData",
    "read_cloud",
    "read_e57",
    "read_mesh",
    "read_ply",
    "read_xyz",
    "write_cloud",
    "write_e57",
    "write_mesh",
    "write_ply",
    "write_xyz",
]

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
#: PLY vertex property of the per-point standard uncertainty (mm).
_UNCERTAINTY = "uncertainty_mm"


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
    uncertainty_mm : (N,) float64 or None
        Standard uncertainty (1 sigma, mm) of each point, finite and >= 0.
    """

    points_mm: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    comments: tuple[str, ...] = ()
    frame: str | None = None
    uncertainty_mm: np.ndarray | None = None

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
        if self.uncertainty_mm is not None:
            sigma = np.asarray(check_shape(self.uncertainty_mm, (n,), "PointCloudData.uncertainty_mm"), np.float64)
            if not np.all(sigma >= 0):  # also refuses NaN
                raise InputError("PointCloudData.uncertainty_mm: expected finite values >= 0 (mm)")
            object.__setattr__(self, "uncertainty_mm", sigma)
        object.__setattr__(self, "comments", tuple(str(c) for c in self.comments))

    @property
    def count(self) -> int:
        """Number of points ``N``."""
        return int(self.points_mm.shape[0])


@dataclass(frozen=True)
class MeshData:
    """A triangle mesh: what :func:`read_mesh` returns and :func:`write_mesh` writes.

    Attributes
    ----------
    vertices_mm : (V, 3) float64
        Vertex coordinates in mm, finite.
    triangles : (F, 3) int64
        Vertex indices of each triangle, counter-clockwise seen from the front (the
        side the normals point to).
    colors : (V, 3) uint8 or None
        Per-vertex RGB colour.
    normals : (V, 3) float64 or None
        Per-vertex unit normals.
    comments : tuple of str
        Header comments (PLY, OBJ) in order.
    frame : str or None
        Coordinate frame named by a ``frame <name>`` comment.
    """

    vertices_mm: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    comments: tuple[str, ...] = ()
    frame: str | None = None

    def __post_init__(self) -> None:
        vertices = _check_points(self.vertices_mm, "MeshData.vertices_mm")
        object.__setattr__(self, "vertices_mm", vertices)
        n = vertices.shape[0]
        object.__setattr__(self, "triangles", _check_triangles(self.triangles, n, "MeshData.triangles"))
        if self.colors is not None:
            colors = check_shape(self.colors, (n, 3), "MeshData.colors")
            if colors.dtype != np.uint8:
                raise InputError(f"MeshData.colors: expected dtype uint8, got {colors.dtype}")
            object.__setattr__(self, "colors", colors)
        if self.normals is not None:
            check_shape(np.asarray(self.normals), (n, 3), "MeshData.normals")
            object.__setattr__(self, "normals", _check_points(self.normals, "MeshData.normals"))
        object.__setattr__(self, "comments", tuple(str(c) for c in self.comments))

    @property
    def n_vertices(self) -> int:
        """Number of vertices ``V``."""
        return int(self.vertices_mm.shape[0])

    @property
    def n_triangles(self) -> int:
        """Number of triangles ``F``."""
        return int(self.triangles.shape[0])

    def triangle_normals(self) -> np.ndarray:
        """Unit normal of each triangle ``(F, 3)`` (zero for degenerate triangles)."""
        v = self.vertices_mm
        t = self.triangles
        cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        norm = np.linalg.norm(cross, axis=1, keepdims=True)
        return np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)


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
    uncertainty_mm: np.ndarray | None = None,
    binary: bool = True,
    dtype: Literal["float32", "float64"] = "float32",
    frame: str | None = None,
    overwrite: bool = False,
    comments: tuple[str, ...] | list[str] = (),
) -> Path:
    """Write points (and optional colours, normals, uncertainties) to a PLY file, atomically.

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
    uncertainty_mm : (N,) array_like of float, optional
        Standard uncertainty (1 sigma, mm) per point, finite and >= 0; stored as the
        vertex property ``uncertainty_mm`` (CloudCompare shows it as a scalar field).
    binary : bool
        ``True`` for ``binary_little_endian`` (compact, fast), ``False`` for ``ascii``.
    dtype : {"float32", "float64"}
        Type of the stored coordinates, normals and uncertainties. ``"float32"`` (PLY
        ``float``, the type most viewers expect) keeps about 7 significant digits:
        0.06 µm at 1 m. ``"float64"`` (PLY ``double``) stores the values exactly.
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
        ``points_mm``, ``colors``, ``normals`` or ``uncertainty_mm`` has the wrong shape.
    InputError
        Non-finite rows (the message gives their count), ``colors`` not uint8, negative
        uncertainties, values beyond the float32 range with ``dtype="float32"``, a bad
        comment or ``dtype``.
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
    return _write_ply_file(
        path,
        points_mm,
        colors=colors,
        normals=normals,
        uncertainty_mm=uncertainty_mm,
        triangles=None,
        binary=binary,
        dtype=dtype,
        frame=frame,
        overwrite=overwrite,
        comments=comments,
    )


def _check_uncertainty(values: np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.asarray(values)
    check_shape(arr, (n,), name)
    if arr.dtype.kind not in "iuf":
        raise InputError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{name}: expected finite values >= 0 (mm), got {int(np.sum(~(arr >= 0)))} that are not")
    return arr


def _check_triangles(triangles: np.ndarray, n_vertices: int, name: str) -> np.ndarray:
    arr = np.asarray(triangles)
    check_shape(arr, (None, 3), name)
    if arr.size and arr.dtype.kind not in "iu":
        raise InputError(f"{name}: expected integer vertex indices, got dtype {arr.dtype}")
    arr = arr.astype(np.int64, copy=False)
    if arr.size and (arr.min() < 0 or arr.max() >= n_vertices):
        raise InputError(
            f"{name}: expected vertex indices in 0..{n_vertices - 1}, got {int(arr.min())}..{int(arr.max())}"
        )
    return arr


def _write_ply_file(
    path: PathLike,
    points_mm: np.ndarray,
    *,
    colors: np.ndarray | None,
    normals: np.ndarray | None,
    uncertainty_mm: np.ndarray | None,
    triangles: np.ndarray | None,
    binary: bool,
    dtype: Literal["float32", "float64"],
    frame: str | None,
    overwrite: bool,
    comments: tuple[str, ...] | list[str],
) -> Path:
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
    if uncertainty_mm is not None:
        fields.append((_UNCERTAINTY, np_type))
        columns.append(_check_uncertainty(uncertainty_mm, n, "uncertainty_mm"))
    faces = None if triangles is None else _check_triangles(triangles, n, "triangles")
    header_comments = _header_comments(frame, comments)

    lines = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    lines += [f"comment {c}" for c in header_comments]
    lines.append(f"element vertex {n}")
    for name, code in fields:
        lines.append(f"property {ply_type if code == np_type else 'uchar'} {name}")
    if faces is not None:
        lines += [f"element face {faces.shape[0]}", "property list uchar int vertex_indices"]
    lines.append("end_header")
    header = ("\n".join(lines) + "\n").encode("ascii")

    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        f.write(header)
        if binary:
            table = np.empty(n, dtype=np.dtype(fields))
            for (name, _), column in zip(fields, columns, strict=True):
                table[name] = column
            table.tofile(f)
            if faces is not None:
                face_table = np.empty(faces.shape[0], dtype=np.dtype([("n", "u1"), ("i", "<i4", (3,))]))
                face_table["n"] = 3
                face_table["i"] = faces
                face_table.tofile(f)
        else:
            if n:
                # Round the coordinates to the stored type first, so ASCII and binary files agree.
                store = np.float32 if dtype == "float32" else np.float64
                table2d = np.column_stack([c.astype(store).astype(np.float64) for c in columns])
                _write_rows(f, table2d, [ascii_fmt if code == np_type else "%d" for _, code in fields])
            if faces is not None and faces.shape[0]:
                _write_rows(f, np.column_stack([np.full(faces.shape[0], 3), faces]), ["%d"] * 4)
    return Path(path)


# --------------------------------------------------------------------------- PLY reading


@dataclass
class _Element:
    name: str
    count: int
    properties: list[tuple[str, str]]  # (name, numpy code); "list:<count code>:<item code>" for lists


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
            if len(words) == 5 and words[1] == "list" and words[2] in _PLY_TYPES and words[3] in _PLY_TYPES:
                code = f"list:{_PLY_TYPES[words[2]]}:{_PLY_TYPES[words[3]]}"
                elements[-1].properties.append((words[4], code))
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
    if any(code.startswith("list") for _, code in element.properties):
        raise FileFormatError(
            f"{where}: element {element.name!r} with list properties comes before 'vertex'; cannot skip it"
        )
    size = np.dtype([(n, "<" + c) for n, c in element.properties]).itemsize * element.count
    if len(f.read(size)) != size:
        raise FileFormatError(f"{where}: the file ends inside element {element.name!r}")


@dataclass
class _PlyContents:
    comments: list[str]
    n: int
    props: dict[str, str]
    columns: dict[str, np.ndarray]
    faces: np.ndarray | None  # (F, 3) int64 after fan triangulation; None without a face element


def _read_binary_faces(f: BinaryIO, element: _Element, where: str) -> np.ndarray:
    if len(element.properties) != 1 or not element.properties[0][1].startswith("list"):
        raise FileFormatError(
            f"{where}: the face element must hold one list property (vertex_indices), has {element.properties}"
        )
    _, count_code, index_code = element.properties[0][1].split(":")
    if element.count == 0:
        return np.empty((0, 3), dtype=np.int64)
    count_size, index_size = np.dtype(count_code).itemsize, np.dtype(index_code).itemsize
    start = f.tell()
    fixed = np.dtype([("n", "<" + count_code), ("i", "<" + index_code, (3,))])
    data = f.read(fixed.itemsize * element.count)
    if len(data) == fixed.itemsize * element.count:
        table = np.frombuffer(data, dtype=fixed)
        if np.all(table["n"] == 3):
            return table["i"].astype(np.int64)
    # Polygons of several sizes: walk them one by one and triangulate each as a fan.
    f.seek(start)
    out: list[np.ndarray] = []
    for _ in range(element.count):
        raw = f.read(count_size)
        if len(raw) != count_size:
            raise FileFormatError(f"{where}: the file ends inside element 'face'")
        k = int(np.frombuffer(raw, dtype="<" + count_code)[0])
        raw = f.read(k * index_size)
        if len(raw) != k * index_size:
            raise FileFormatError(f"{where}: the file ends inside element 'face'")
        out.append(_fan(np.frombuffer(raw, dtype="<" + index_code).astype(np.int64), where))
    return np.concatenate(out) if out else np.empty((0, 3), dtype=np.int64)


def _fan(polygon: np.ndarray, where: str) -> np.ndarray:
    if polygon.size < 3:
        raise FileFormatError(f"{where}: a face has {polygon.size} vertices; expected at least 3")
    k = polygon.size
    return np.column_stack([np.full(k - 2, polygon[0]), polygon[1:-1], polygon[2:]])


def _read_ascii_faces(text: io.TextIOWrapper, element: _Element, where: str) -> np.ndarray:
    if len(element.properties) != 1 or not element.properties[0][1].startswith("list"):
        raise FileFormatError(
            f"{where}: the face element must hold one list property (vertex_indices), has {element.properties}"
        )
    out: list[np.ndarray] = []
    for _ in range(element.count):
        line = text.readline()
        if not line:
            raise FileFormatError(f"{where}: the file ends inside element 'face'")
        try:
            values = [int(w) for w in line.split()]
        except ValueError:
            raise FileFormatError(f"{where}: bad face line {line.strip()!r}") from None
        if not values or len(values) != values[0] + 1:
            raise FileFormatError(f"{where}: bad face line {line.strip()!r}")
        try:
            out.append(_fan(np.asarray(values[1:], dtype=np.int64), where))
        except OverflowError:
            raise FileFormatError(f"{where}: a vertex index beyond 64 bits in face line {line.strip()!r}") from None
    return np.concatenate(out) if out else np.empty((0, 3), dtype=np.int64)


def _read_ply_file(p: Path) -> _PlyContents:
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
        if any(code.startswith("list") for code in props.values()):
            raise FileFormatError(f"{where}: the vertex element has list properties; expected scalar properties")
        if not {"x", "y", "z"} <= props.keys():
            raise FileFormatError(f"{where}: the vertex element has no x, y, z properties (has {list(props)})")
        for group in (("nx", "ny", "nz"), ("red", "green", "blue")):
            present = [g for g in group if g in props]
            if present and len(present) != 3:
                raise FileFormatError(f"{where}: vertex has {present} but not all of {list(group)}")
        if "red" in props and any(props[c] != "u1" for c in ("red", "green", "blue")):
            raise FileFormatError(f"{where}: colour properties must be uchar, got {props['red']!r}")

        text = io.TextIOWrapper(f, encoding="ascii", newline=None) if fmt == "ascii" else None
        faces = None
        try:
            for element in elements[: names.index("vertex")]:
                _skip_element(f, text, element, where)
            n = vertex.count
            prop_names = [name for name, _ in vertex.properties]
            if len(set(prop_names)) != len(prop_names):
                raise FileFormatError(f"{where}: a vertex property is declared twice: {prop_names}")
            columns: dict[str, np.ndarray] = {}
            if text is None:
                dtype = np.dtype([(name, "<" + code) for name, code in vertex.properties])
                need = dtype.itemsize * n
                data = f.read(need)
                if len(data) != need:
                    raise FileFormatError(
                        f"{where}: truncated: {n} vertices need {need} bytes, the file has {len(data)}"
                    )
                table = np.frombuffer(data, dtype=dtype, count=n)
                columns = {name: np.asarray(table[name]) for name, _ in vertex.properties}
            else:
                rows = _read_ascii_rows(text, n, len(vertex.properties), where)
                for i, (name, code) in enumerate(vertex.properties):
                    # Decimal text of a PLY 'float' is rounded to float32, as a binary file stores it.
                    columns[name] = rows[:, i].astype(np.float32) if code == "f4" else rows[:, i]
            after = elements[names.index("vertex") + 1 :]
            if "face" in [e.name for e in after]:
                for element in after:
                    if element.name == "face":
                        if text is None:
                            faces = _read_binary_faces(f, element, where)
                        else:
                            faces = _read_ascii_faces(text, element, where)
                        break
                    _skip_element(f, text, element, where)
        finally:
            if text is not None:
                text.detach()
    if faces is not None and faces.size and (faces.min() < 0 or faces.max() >= n):
        raise FileFormatError(f"{where}: face vertex indices outside 0..{n - 1}")
    return _PlyContents(comments, n, props, columns, faces)


def _cloud_from_ply(c: _PlyContents, where: str) -> PointCloudData:
    n = c.n

    def stack(names: tuple[str, str, str]) -> np.ndarray:
        with np.errstate(invalid="ignore"):  # a signalling NaN in the file stays a NaN
            return np.stack([c.columns[k].astype(np.float64) for k in names], axis=1).reshape(n, 3)

    points = stack(("x", "y", "z"))
    normals = stack(("nx", "ny", "nz")) if "nx" in c.props else None
    colors = None
    if "red" in c.props:
        raw = np.stack([c.columns[k] for k in ("red", "green", "blue")], axis=1).reshape(n, 3)
        if raw.dtype != np.uint8:  # ASCII values parsed as float
            if not (np.all(raw == np.round(raw)) and np.all((raw >= 0) & (raw <= 255))):
                raise FileFormatError(f"{where}: colour values must be integers in 0..255")
            raw = raw.astype(np.uint8)
        colors = np.ascontiguousarray(raw)
    uncertainty = None
    if _UNCERTAINTY in c.props:
        uncertainty = c.columns[_UNCERTAINTY].astype(np.float64)
        if not np.all(uncertainty >= 0):
            raise FileFormatError(f"{where}: {_UNCERTAINTY} values must be finite and >= 0")
    frame = None
    for comment in c.comments:
        if comment.startswith("frame "):
            frame = comment[len("frame ") :].strip()
    return PointCloudData(
        points_mm=points,
        colors=colors,
        normals=normals,
        comments=tuple(c.comments),
        frame=frame,
        uncertainty_mm=uncertainty,
    )


def read_ply(path: PathLike) -> PointCloudData:
    """Read the vertices of a PLY file.

    Reads ``ascii`` and ``binary_little_endian`` PLY files with a ``vertex`` element
    holding scalar ``x y z`` (any PLY number type), optionally ``nx ny nz``,
    ``red green blue`` (``uchar``) and ``uncertainty_mm``; other vertex properties are
    ignored, and so are the faces of a mesh (read them with :func:`read_mesh`).
    Coordinates are returned as float64 as stored; lightscan's files are in mm (the
    comment ``units mm``).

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
    return _cloud_from_ply(_read_ply_file(p), f"PLY file {str(p)!r}")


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


# --------------------------------------------------------------------------- meshes: PLY, OBJ, STL

MESH_FORMATS = ("ply", "obj", "stl")
CLOUD_FORMATS = ("ply", "xyz", "e57")
#: Bytes of a binary STL header (free text) and of one triangle record.
_STL_HEADER_BYTES = 80
_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _suffix(path: PathLike, choices: tuple[str, ...], name: str) -> str:
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in choices:
        listed = ", ".join("." + c for c in choices)
        raise InputError(f"{name}: expected a file ending in one of {listed}, got {str(path)!r}")
    return ext


def write_mesh(
    path: PathLike,
    mesh: MeshData,
    *,
    binary: bool = True,
    dtype: Literal["float32", "float64"] = "float32",
    overwrite: bool = False,
) -> Path:
    """Write a triangle mesh as PLY, OBJ or STL (chosen by the file's suffix), atomically.

    ==========  ==================================================================
    suffix      what is stored
    ==========  ==================================================================
    ``.ply``    vertices, triangles, vertex normals and colours, comments and frame
                (``binary`` or ASCII; ``dtype`` as for :func:`write_ply`)
    ``.obj``    ASCII: ``v x y z [r g b]`` (colours as 0..1), ``vn``, ``f`` lines,
                comments as ``#`` lines; 17 significant digits (exact)
    ``.stl``    triangles only, float32 (binary or ASCII); facet normals from the
                vertices; no colours or vertex normals (the format has none)
    ==========  ==================================================================

    Parameters
    ----------
    path : path-like
        Destination; its suffix picks the format.
    mesh : MeshData
    binary : bool
        Binary PLY/STL (default) or ASCII. OBJ is always text.
    dtype : {"float32", "float64"}
        PLY coordinate type.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        Unknown suffix, ``mesh`` not a :class:`MeshData`.
    OutputExistsError, MissingFileError
        ``path`` exists and not ``overwrite``; its folder does not exist.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> tri = MeshData(np.array([[0.0, 0, 500], [10, 0, 500], [0, 10, 500]]), np.array([[0, 1, 2]]))
    >>> out = write_mesh(pathlib.Path(tempfile.mkdtemp()) / "t.obj", tri)
    >>> read_mesh(out).n_triangles
    1
    """
    ext = _suffix(path, MESH_FORMATS, "path")
    if not isinstance(mesh, MeshData):
        raise InputError(f"mesh: expected a MeshData, got {type(mesh).__name__}")
    if ext == "ply":
        return _write_ply_file(
            path,
            mesh.vertices_mm,
            colors=mesh.colors,
            normals=mesh.normals,
            uncertainty_mm=None,
            triangles=mesh.triangles,
            binary=binary,
            dtype=dtype,
            frame=mesh.frame,
            overwrite=overwrite,
            comments=mesh.comments,
        )
    if ext == "obj":
        return _write_obj(path, mesh, overwrite)
    return _write_stl(path, mesh, binary, overwrite)


def read_mesh(path: PathLike) -> MeshData:
    """Read a triangle mesh from PLY, OBJ or STL (by the file's suffix).

    Polygons with more than three corners are split into triangle fans. STL files
    (binary or ASCII, detected from the content) share no vertices: equal corner
    coordinates are merged into one vertex, in order of first appearance.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    MeshData

    Raises
    ------
    InputError
        Unknown suffix.
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        A malformed file, or a PLY file without faces (a point cloud: use :func:`read_ply`).
    """
    ext = _suffix(path, MESH_FORMATS, "path")
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: mesh file {str(p)!r} does not exist")
    if ext == "ply":
        where = f"PLY file {str(p)!r}"
        contents = _read_ply_file(p)
        if contents.faces is None:
            raise FileFormatError(f"{where}: no 'face' element; it is a point cloud (read it with read_ply)")
        cloud = _cloud_from_ply(contents, where)
        return MeshData(cloud.points_mm, contents.faces, cloud.colors, cloud.normals, cloud.comments, cloud.frame)
    if ext == "obj":
        return _read_obj(p)
    return _read_stl(p)


def is_mesh_file(path: PathLike) -> bool:
    """``True`` for ``.obj`` and ``.stl`` files and for PLY files with a ``face`` element.

    Only a PLY file's header is read.

    Raises
    ------
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        A ``.ply`` file whose header cannot be read.
    """
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: file {str(p)!r} does not exist")
    ext = p.suffix.lower().lstrip(".")
    if ext in ("obj", "stl"):
        return True
    if ext != "ply":
        return False
    with open(p, "rb") as f:
        _, _, elements = _read_header(f, f"PLY file {str(p)!r}")
    return any(e.name == "face" for e in elements)


def _frame_of(comments: list[str]) -> str | None:
    frame = None
    for c in comments:
        if c.startswith("frame "):
            frame = c[len("frame ") :].strip()
    return frame


def _write_obj(path: PathLike, mesh: MeshData, overwrite: bool) -> Path:
    comments = _header_comments(mesh.frame, mesh.comments)
    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        f.write("".join(f"# {c}\n" for c in comments).encode("ascii"))
        if mesh.n_vertices:
            if mesh.colors is not None:
                table = np.column_stack([mesh.vertices_mm, mesh.colors.astype(np.float64) / 255.0])
                _write_rows(f, table, ["v %.17g"] + ["%.17g"] * 2 + ["%.6f"] * 3)
            else:
                _write_rows(f, mesh.vertices_mm, ["v %.17g", "%.17g", "%.17g"])
            if mesh.normals is not None:
                _write_rows(f, mesh.normals, ["vn %.17g", "%.17g", "%.17g"])
        if mesh.n_triangles:
            one = mesh.triangles + 1
            if mesh.normals is not None:
                table = np.repeat(one, 2, axis=1)
                _write_rows(f, table, ["f %d//%d", "%d//%d", "%d//%d"])
            else:
                _write_rows(f, one, ["f %d", "%d", "%d"])
    return Path(path)


def _obj_index(token: str, count: int, where: str, lineno: int) -> int:
    try:
        i = int(token)
    except ValueError:
        raise FileFormatError(f"{where}: line {lineno}: bad face index {token!r}") from None
    if i == 0 or abs(i) > count:
        raise FileFormatError(f"{where}: line {lineno}: face index {i} outside 1..{count}")
    return i - 1 if i > 0 else count + i


def _obj_fast(text: str, where: str) -> MeshData | None:
    """Vectorized reading of the common OBJ layout (``v`` with 3 or 6 numbers, triangles with
    positive indices); ``None`` for anything else, which the general reader handles."""
    lines = text.splitlines()
    v_rows = [ln[2:] for ln in lines if ln.startswith("v ")]
    vn_rows = [ln[3:] for ln in lines if ln.startswith("vn ")]
    f_rows = [ln[2:] for ln in lines if ln.startswith("f ")]
    comments = [ln.strip()[1:].strip() for ln in lines if ln.lstrip().startswith("#")]
    known = len(v_rows) + len(vn_rows) + len(f_rows) + len(comments)
    if known != sum(1 for ln in lines if ln.strip()) or not v_rows:
        return None  # other statements (vt, o, g, usemtl ...) or oddly spaced lines
    try:
        v = np.array(" ".join(v_rows).split(), dtype=np.float64)
        joined = " ".join(f_rows)
        if "-" in joined:
            return None  # relative indices
        firsts = re.sub(r"/\S*", "", joined).split()
        if len(firsts) != 3 * len(f_rows):
            return None  # polygons
        idx = np.array(firsts, dtype=np.int64) - 1
        pairs = np.array(re.findall(r"(\d+)/\d*/(\d+)", joined), dtype=np.int64).reshape(-1, 2)
        normals_follow = bool(np.all(pairs[:, 0] == pairs[:, 1]))
        vn = np.array(" ".join(vn_rows).split(), dtype=np.float64) if vn_rows else None
    except (ValueError, OverflowError):
        return None
    n = len(v_rows)
    if v.size not in (3 * n, 6 * n) or (vn is not None and vn.size != 3 * len(vn_rows)):
        return None
    v = v.reshape(n, -1)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise FileFormatError(f"{where}: face index outside 1..{n}")
    col = None
    if v.shape[1] == 6:
        if v[:, 3:].min() < 0 or v[:, 3:].max() > 1:
            raise FileFormatError(f"{where}: vertex colours must be in 0..1")
        col = np.rint(v[:, 3:] * 255.0).astype(np.uint8)
    nrm = vn.reshape(-1, 3) if vn is not None and len(vn_rows) == n and normals_follow else None
    return MeshData(v[:, :3].copy(), idx.reshape(-1, 3), col, nrm, tuple(comments), _frame_of(comments))


def _read_obj(p: Path) -> MeshData:
    where = f"OBJ file {str(p)!r}"
    vertices: list[list[float]] = []
    colors: list[list[float]] = []
    normals: list[list[float]] = []
    faces: list[int] = []  # flat (F * 3) vertex indices
    normals_follow_vertices = True
    comments: list[str] = []
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{where}: not UTF-8 text") from None
    fast = _obj_fast(text, where)
    if fast is not None:
        return fast
    for lineno, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        key = words[0]
        try:
            if key == "#":
                comments.append(line.strip()[1:].strip())
            elif key == "v":
                if len(words) not in (4, 5, 7):
                    raise ValueError(line)
                vertices.append([float(w) for w in words[1:4]])
                if len(words) == 7:
                    colors.append([float(w) for w in words[4:7]])
            elif key == "vn":
                normals.append([float(w) for w in words[1:4]])
            elif key == "f":
                parts = [w.split("/") for w in words[1:]]
                if len(parts) < 3:
                    raise FileFormatError(f"{where}: line {lineno}: a face needs at least 3 vertices")
                idx = [_obj_index(q[0], len(vertices), where, lineno) for q in parts]
                if any(len(q) == 3 and q[2] and q[2] != q[0] for q in parts):
                    normals_follow_vertices = False
                for k in range(1, len(idx) - 1):  # a fan for polygons
                    faces += (idx[0], idx[k], idx[k + 1])
        except ValueError:
            raise FileFormatError(f"{where}: line {lineno}: cannot read {line.strip()!r}") from None
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    col = None
    if colors:
        if len(colors) != len(vertices):
            raise FileFormatError(f"{where}: {len(colors)} of {len(vertices)} vertices have colours; expected all")
        c = np.asarray(colors)
        if c.min() < 0 or c.max() > 1:
            raise FileFormatError(f"{where}: vertex colours must be in 0..1")
        col = np.rint(c * 255.0).astype(np.uint8)
    nrm = None
    if normals and len(normals) == len(vertices) and normals_follow_vertices:
        nrm = np.asarray(normals, dtype=np.float64)
    tri = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return MeshData(v, tri, col, nrm, tuple(comments), _frame_of(comments))


def _write_stl(path: PathLike, mesh: MeshData, binary: bool, overwrite: bool) -> Path:
    corners = mesh.vertices_mm.astype(np.float32)[mesh.triangles]
    normals = mesh.triangle_normals().astype(np.float32)
    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "xb") as f:
        if binary:
            text = f"lightscan mesh; {_UNITS_COMMENT}" + (f"; frame {mesh.frame}" if mesh.frame else "")
            f.write(text.encode("ascii")[:_STL_HEADER_BYTES].ljust(_STL_HEADER_BYTES, b" "))
            f.write(np.uint32(mesh.n_triangles).tobytes())
            table = np.zeros(mesh.n_triangles, dtype=_STL_DTYPE)
            table["normal"] = normals
            table["v"] = corners
            table.tofile(f)
        else:
            f.write(b"solid lightscan\n")
            if mesh.n_triangles:
                rows = np.concatenate([normals, corners.reshape(-1, 9)], axis=1).astype(np.float64)
                first = ["facet normal %.9g", "%.9g", "%.9g\n outer loop\n  vertex %.9g", "%.9g"]
                rest = ["%.9g\n  vertex %.9g", "%.9g", "%.9g\n  vertex %.9g", "%.9g", "%.9g\n endloop\nendfacet"]
                fmt = [*first, *rest]
                _write_rows(f, rows, fmt)
            f.write(b"endsolid lightscan\n")
    return Path(path)


def _read_stl(p: Path) -> MeshData:
    where = f"STL file {str(p)!r}"
    data = p.read_bytes()
    corners: np.ndarray
    if len(data) >= _STL_HEADER_BYTES + 4:
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=_STL_HEADER_BYTES)[0])
        binary = len(data) == _STL_HEADER_BYTES + 4 + n * _STL_DTYPE.itemsize
    else:
        binary = False
    comments: list[str] = []
    if binary:
        table = np.frombuffer(data, dtype=_STL_DTYPE, count=n, offset=_STL_HEADER_BYTES + 4)
        with np.errstate(invalid="ignore"):  # a signalling NaN: refused below as non-finite
            corners = table["v"].astype(np.float64).reshape(-1, 3)
        header = data[:_STL_HEADER_BYTES].decode("ascii", errors="replace").strip(" \x00")
        comments = [c.strip() for c in header.split(";")[1:] if c.strip()]
    else:
        if not data.lstrip().startswith(b"solid"):
            raise FileFormatError(f"{where}: neither binary STL (size does not match) nor ASCII STL ('solid ...')")
        values: list[float] = []
        try:
            for line in data.decode("ascii").splitlines():
                words = line.split()
                if words[:1] == ["vertex"]:
                    values += [float(w) for w in words[1:4]]
        except (UnicodeDecodeError, ValueError):
            raise FileFormatError(f"{where}: cannot read the ASCII STL vertex lines") from None
        if len(values) % 9:
            raise FileFormatError(f"{where}: the vertex count is not a multiple of 3")
        with np.errstate(over="ignore"):  # beyond float32: inf, refused below as non-finite
            corners = np.asarray(values, dtype=np.float32).astype(np.float64).reshape(-1, 3)  # STL is float32
    if corners.size and not np.isfinite(corners).all():
        raise FileFormatError(f"{where}: non-finite vertex coordinates")
    if corners.size == 0:
        return MeshData(np.empty((0, 3)), np.empty((0, 3), dtype=np.int64), comments=tuple(comments))
    unique, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # vertices in order of first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    triangles = rank[inverse.reshape(-1)].reshape(-1, 3)
    return MeshData(unique[order], triangles, comments=tuple(comments), frame=_frame_of(comments))


# --------------------------------------------------------------------------- E57

#: E57 stores metres; lightscan works in mm.
_MM_PER_M = 1000.0


def _pye57() -> Any:
    try:
        import pye57
    except ImportError:
        raise InputError("E57 files need the optional package pye57: pip install lightscan[e57]") from None
    return pye57


def write_e57(path: PathLike, cloud: PointCloudData, *, overwrite: bool = False) -> Path:
    """Write a point cloud as one E57 scan (ASTM E2807), atomically.

    Coordinates are stored in metres as E57 requires (``points_mm / 1000``, single
    precision as pye57 writes them: a relative rounding of at most 6e-8, 0.03 µm at
    500 mm), colours as 8-bit ``colorRed/Green/Blue``. Normals and uncertainties are not stored
    (E57 has no standard field for them).

    Parameters
    ----------
    path : path-like
        Destination ``.e57`` file.
    cloud : PointCloudData
        At least one point.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        pye57 is not installed (``pip install lightscan[e57]``), an empty cloud.
    OutputExistsError, MissingFileError
        ``path`` exists and not ``overwrite``; its folder does not exist.
    """
    pye57 = _pye57()
    if not isinstance(cloud, PointCloudData):
        raise InputError(f"cloud: expected a PointCloudData, got {type(cloud).__name__}")
    if cloud.count == 0:
        raise InputError("cloud: E57 cannot store an empty scan; expected at least one point, got 0")
    pts_m = cloud.points_mm / _MM_PER_M
    data: dict[str, np.ndarray] = {
        "cartesianX": pts_m[:, 0].copy(),
        "cartesianY": pts_m[:, 1].copy(),
        "cartesianZ": pts_m[:, 2].copy(),
    }
    if cloud.colors is not None:
        data["colorRed"] = cloud.colors[:, 0].copy()
        data["colorGreen"] = cloud.colors[:, 1].copy()
        data["colorBlue"] = cloud.colors[:, 2].copy()
    name = f"lightscan {cloud.frame}" if cloud.frame else "lightscan"
    with atomic_path(path, overwrite=overwrite) as tmp:
        e57 = pye57.E57(str(tmp), mode="w")
        try:
            e57.write_scan_raw(data, name=name)
        finally:
            e57.close()
    return Path(path)


def read_e57(path: PathLike) -> PointCloudData:
    """Read every scan of an E57 file into one cloud (mm), each scan moved by its pose.

    Returns
    -------
    PointCloudData
        Points in mm in the file's common frame; colours when every scan has them.

    Raises
    ------
    InputError
        pye57 is not installed (``pip install lightscan[e57]``).
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        Not a readable E57 file, or no scans.
    """
    pye57 = _pye57()
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"path: E57 file {str(p)!r} does not exist")
    try:
        e57 = pye57.E57(str(p), mode="r")
    except Exception as exc:  # libE57 raises its own exception types
        raise FileFormatError(f"E57 file {str(p)!r}: cannot be read: {exc}") from None
    try:
        if e57.scan_count == 0:
            raise FileFormatError(f"E57 file {str(p)!r}: holds no scans")
        points, colors = [], []
        for i in range(e57.scan_count):
            try:
                scan = e57.read_scan(i, colors=True, ignore_missing_fields=True)
            except Exception as exc:
                raise FileFormatError(f"E57 file {str(p)!r}: scan {i} cannot be read: {exc}") from None
            xyz = np.column_stack([scan["cartesianX"], scan["cartesianY"], scan["cartesianZ"]]).astype(np.float64)
            points.append(xyz * _MM_PER_M)
            if "colorRed" in scan:
                colors.append(np.column_stack([scan["colorRed"], scan["colorGreen"], scan["colorBlue"]]))
    finally:
        e57.close()
    col = np.concatenate(colors).astype(np.uint8) if len(colors) == len(points) else None
    return PointCloudData(np.concatenate(points), colors=col, comments=(_UNITS_COMMENT,))


# --------------------------------------------------------------------------- any cloud file


def read_cloud(path: PathLike) -> PointCloudData:
    """Read a point cloud from ``.ply``, ``.xyz`` or ``.e57`` (by suffix); the vertices of an ``.obj``/``.stl`` mesh.

    Raises
    ------
    InputError
        Unknown suffix; ``.e57`` without pye57.
    MissingFileError, FileFormatError
        As for the format's reader.
    """
    ext = _suffix(path, (*CLOUD_FORMATS, "obj", "stl"), "path")
    if ext == "ply":
        return read_ply(path)
    if ext == "xyz":
        return PointCloudData(read_xyz(path))
    if ext == "e57":
        return read_e57(path)
    mesh = read_mesh(path)
    return PointCloudData(mesh.vertices_mm, mesh.colors, mesh.normals, mesh.comments, mesh.frame)


def write_cloud(path: PathLike, cloud: PointCloudData, *, binary: bool = True, overwrite: bool = False) -> Path:
    """Write a point cloud as ``.ply`` (all fields), ``.xyz`` (points only) or ``.e57`` (by suffix).

    Raises
    ------
    InputError
        Unknown suffix; ``.e57`` without pye57.
    OutputExistsError, MissingFileError
        As for the format's writer.
    """
    ext = _suffix(path, CLOUD_FORMATS, "path")
    if not isinstance(cloud, PointCloudData):
        raise InputError(f"cloud: expected a PointCloudData, got {type(cloud).__name__}")
    if ext == "ply":
        return write_ply(
            path,
            cloud.points_mm,
            colors=cloud.colors,
            normals=cloud.normals,
            uncertainty_mm=cloud.uncertainty_mm,
            binary=binary,
            frame=cloud.frame,
            overwrite=overwrite,
            comments=cloud.comments,
        )
    if ext == "xyz":
        return write_xyz(path, cloud.points_mm, overwrite=overwrite)
    return write_e57(path, cloud, overwrite=overwrite)
