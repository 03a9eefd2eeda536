"""Headless pictures of meshes and point clouds: a NumPy z-buffer rasterizer with Lambert shading.

No window, GPU or OpenGL context is needed, so pictures render the same on a server, in
CI and on a laptop. The view is orthographic (lengths on the picture are true to scale,
which is what the scale bar shows), looking along the camera's +z axis (x right, y down:
the picture a camera-frame scan's camera saw), turned by ``azimuth_rad`` about the
picture's vertical axis and ``elevation_rad`` about its horizontal axis, around the
centre of the object.

=========  ==============================================================================
mode       picture
=========  ==============================================================================
shaded     grey Lambert shading, light from the upper left of the viewer
colour     the vertex / point colours (grey where there are none) times the shading
height     a colour map of the height toward the viewer (turbo: near red, far blue, over
           the 1st to 99th percentile of the depths) times the shading
=========  ==============================================================================

Meshes are rasterized triangle by triangle with per-pixel interpolated vertex normals and
colours; clouds are splatted as squares of ``point_px`` pixels with the normals of the
cloud (estimated from the neighbours when it has none).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.files import atomic_path
from lightscan._core.validation import check_choice
from lightscan.cloud.io import MeshData, PointCloudData

__all__ = ["RENDER_MODES", "render_cloud", "render_mesh", "save_png"]

RENDER_MODES = ("shaded", "colour", "height")
PathLike = str | os.PathLike[str]
#: Direction the light travels in the view frame (x right, y down, z away from the viewer).
_LIGHT = np.array([0.35, 0.5, 1.0]) / np.linalg.norm([0.35, 0.5, 1.0])
_AMBIENT = 0.18
_BACKGROUND = np.array([255, 255, 255], dtype=np.uint8)
_MARGIN = 0.06
#: Pixel candidates handled at once by the rasterizer (bounds its memory).
_CHUNK = 1 << 21
_GREY = np.array([200, 200, 200], dtype=np.float64)


def _view_rotation(azimuth_rad: float, elevation_rad: float) -> np.ndarray:
    ca, sa = np.cos(azimuth_rad), np.sin(azimuth_rad)
    ce, se = np.cos(elevation_rad), np.sin(elevation_rad)
    about_y = np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])
    about_x = np.array([[1.0, 0.0, 0.0], [0.0, ce, -se], [0.0, se, ce]])
    return about_x @ about_y


class _View:
    """Object points (mm) to picture coordinates (px, px, depth mm) for an orthographic view."""

    def __init__(self, points: np.ndarray, width: int, height: int, azimuth_rad: float, elevation_rad: float):
        self.rotation = _view_rotation(azimuth_rad, elevation_rad)
        self.centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        q = (points - self.centre) @ self.rotation.T
        span = np.maximum(q.max(axis=0) - q.min(axis=0), 1e-9)
        self.px_per_mm = float(min(width * (1 - 2 * _MARGIN) / span[0], height * (1 - 2 * _MARGIN) / span[1]))
        self.offset = np.array([width / 2.0, height / 2.0]) - self.px_per_mm * 0.5 * (q.max(axis=0) + q.min(axis=0))[:2]
        self.width, self.height = width, height

    def project(self, points: np.ndarray) -> np.ndarray:
        q = (points - self.centre) @ self.rotation.T
        out = np.empty_like(q)
        out[:, :2] = q[:, :2] * self.px_per_mm + self.offset
        out[:, 2] = q[:, 2]
        return out

    def rotate(self, vectors: np.ndarray) -> np.ndarray:
        return vectors @ self.rotation.T


def _check_size(width: int, height: int) -> tuple[int, int]:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= value <= 8192:
            raise InputError(f"{name}: expected an integer number of pixels in 16..8192, got {value!r}")
    return int(width), int(height)


def _check_angle(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a finite angle in radians, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{name}: expected a finite angle in radians, got {value!r}")
    return v


def _shade(normals_view: np.ndarray) -> np.ndarray:
    """Two-sided Lambert term in [_AMBIENT, 1] of unit normals in the view frame."""
    lambert = np.abs(normals_view @ -_LIGHT)
    return _AMBIENT + (1.0 - _AMBIENT) * lambert


def _compose(
    mode: str, shade: np.ndarray, colours: np.ndarray | None, depth: np.ndarray, depth_range: tuple[float, float]
) -> np.ndarray:
    if mode == "shaded":
        base = np.broadcast_to(_GREY, (shade.size, 3))
    elif mode == "colour":
        base = np.broadcast_to(_GREY, (shade.size, 3)) if colours is None else colours
    else:
        from matplotlib import colormaps

        lo, hi = depth_range
        t = np.clip((hi - depth) / max(hi - lo, 1e-12), 0.0, 1.0)  # near = 1 (high)
        base = colormaps["turbo"](0.1 + 0.85 * t)[:, :3] * 255.0
        shade = 0.45 + 0.55 * shade
    return np.clip(base * shade[:, None], 0, 255).astype(np.uint8)


def _depth_range(depth: np.ndarray) -> tuple[float, float]:
    """The 1st to 99th percentile of the depths: a few stray points do not flatten the colour map."""
    lo, hi = np.percentile(depth, [1.0, 99.0])
    return float(lo), float(hi)


def _nearest_per_pixel(pix: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Indices of the nearest candidate (smallest depth) of each distinct pixel."""
    order = np.lexsort((depth, pix))
    first = np.ones(order.size, dtype=bool)
    first[1:] = pix[order[1:]] != pix[order[:-1]]
    return order[first]


def _scale_bar(image: np.ndarray, px_per_mm: float) -> np.ndarray:
    """A black bar of a round length (1, 2, 5 x 10^k mm) near 1/5 of the width, bottom left."""
    import cv2

    h, w = image.shape[:2]
    target_mm = 0.2 * w / px_per_mm
    k = 10.0 ** np.floor(np.log10(target_mm))
    length_mm = max(m * k for m in (1.0, 2.0, 5.0) if m * k <= target_mm)
    length_px = round(length_mm * px_per_mm)
    x0, y0 = int(0.04 * w), int(h - 0.05 * h)
    thick = max(2, h // 150)
    out = image.copy()
    cv2.rectangle(out, (x0, y0 - thick), (x0 + length_px, y0), (0, 0, 0), thickness=-1)
    label = f"{length_mm:g} mm"
    scale = max(0.4, h / 1000.0)
    cv2.putText(out, label, (x0, y0 - 3 * thick), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), max(1, thick // 2),
                cv2.LINE_AA)  # fmt: skip
    return out


def render_mesh(
    mesh: MeshData,
    *,
    mode: Literal["shaded", "colour", "height"] = "shaded",
    width: int = 800,
    height: int = 600,
    azimuth_rad: float = 0.0,
    elevation_rad: float = 0.0,
    scale_bar: bool = True,
) -> np.ndarray:
    """Render a triangle mesh into an RGB picture.

    Parameters
    ----------
    mesh : MeshData
        At least one triangle; vertices in mm.
    mode : {"shaded", "colour", "height"}
        See the module docstring.
    width, height : int
        Picture size in px (16..8192).
    azimuth_rad, elevation_rad : float
        Turn of the view (radians) from the camera's view along +z.
    scale_bar : bool
        Draw a bar of a round length in mm (the view is orthographic).

    Returns
    -------
    (height, width, 3) uint8
        RGB picture on a white background.

    Raises
    ------
    InputError
        No triangles, a bad mode, size or angle.

    Examples
    --------
    >>> import numpy as np
    >>> tri = MeshData(np.array([[0.0, 0, 500], [10, 0, 500], [0, 10, 500]]), np.array([[0, 1, 2]]))
    >>> render_mesh(tri, width=64, height=48).shape
    (48, 64, 3)
    """
    check_choice(mode, RENDER_MODES, "mode")
    width, height = _check_size(width, height)
    az, el = _check_angle(azimuth_rad, "azimuth_rad"), _check_angle(elevation_rad, "elevation_rad")
    if not isinstance(mesh, MeshData):
        raise InputError(f"mesh: expected a MeshData, got {type(mesh).__name__}")
    if mesh.n_triangles == 0:
        raise InputError("mesh: expected at least one triangle, got none")
    used = np.unique(mesh.triangles)
    view = _View(mesh.vertices_mm[used], width, height, az, el)
    p = view.project(mesh.vertices_mm)
    normals = mesh.normals
    if normals is None:
        from lightscan.cloud.mesh import mesh_to_open3d

        m = mesh_to_open3d(mesh)
        m.compute_vertex_normals()
        normals = np.asarray(m.vertex_normals)
    n_view = view.rotate(normals)
    colours = None if mesh.colors is None else mesh.colors.astype(np.float64)

    tri = mesh.triangles
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    x0 = np.clip(np.ceil(lo[:, 0]).astype(np.int64), 0, width)
    x1 = np.clip(np.floor(hi[:, 0]).astype(np.int64), -1, width - 1)
    y0 = np.clip(np.ceil(lo[:, 1]).astype(np.int64), 0, height)
    y1 = np.clip(np.floor(hi[:, 1]).astype(np.int64), -1, height - 1)
    nx, ny = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    counts = np.where(np.abs(area) > 1e-12, nx * ny, 0)

    zbuf = np.full(width * height, np.inf)
    pix_all: list[np.ndarray] = []
    tri_all: list[np.ndarray] = []
    w_all: list[np.ndarray] = []
    ends = np.cumsum(counts)
    start_t = 0
    while start_t < tri.shape[0]:
        base = ends[start_t - 1] if start_t else 0
        stop_t = int(np.searchsorted(ends, base + _CHUNK, side="right"))
        stop_t = max(stop_t, start_t + 1)
        ts = np.arange(start_t, stop_t)
        cnt = counts[ts]
        owner = np.repeat(ts, cnt)
        if owner.size:
            offset = np.arange(owner.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            px = x0[owner] + offset % nx[owner]
            py = y0[owner] + offset // nx[owner]
            cx, cy = px.astype(np.float64), py.astype(np.float64)  # pixel centres at integer coordinates
            ao, bo, co = a[owner], b[owner], c[owner]
            ar = area[owner]
            w0 = ((bo[:, 0] - cx) * (co[:, 1] - cy) - (bo[:, 1] - cy) * (co[:, 0] - cx)) / ar
            w1 = ((co[:, 0] - cx) * (ao[:, 1] - cy) - (co[:, 1] - cy) * (ao[:, 0] - cx)) / ar
            w2 = 1.0 - w0 - w1
            inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
            depth = w0 * ao[:, 2] + w1 * bo[:, 2] + w2 * co[:, 2]
            pix = (py * width + px)[inside]
            depth = depth[inside]
            keep = _nearest_per_pixel(pix, depth)
            pix, depth = pix[keep], depth[keep]
            nearer = depth < zbuf[pix]
            pix, depth = pix[nearer], depth[nearer]
            zbuf[pix] = depth
            pix_all.append(pix)
            tri_all.append(owner[inside][keep][nearer])
            w_all.append(np.column_stack([w0, w1, w2])[inside][keep][nearer])
        start_t = stop_t
    image = np.empty((width * height, 3), dtype=np.uint8)
    image[:] = _BACKGROUND
    if pix_all:
        pix = np.concatenate(pix_all)
        t_idx = np.concatenate(tri_all)
        w = np.concatenate(w_all)
        # Later chunks may have overwritten earlier winners: keep the candidates that hold the buffer.
        depth_of = np.einsum("ij,ij->i", w, p[tri[t_idx], 2])
        final = np.isclose(depth_of, zbuf[pix], rtol=0, atol=1e-9)
        pix, t_idx, w = pix[final], t_idx[final], w[final]
        corners = tri[t_idx]
        nrm = np.einsum("ij,ijk->ik", w, n_view[corners])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        col = None if colours is None else np.einsum("ij,ijk->ik", w, colours[corners])
        depth = zbuf[pix]
        rng = _depth_range(p[used, 2])
        image[pix] = _compose(mode, _shade(nrm), col, depth, rng)
    out = image.reshape(height, width, 3)
    return _scale_bar(out, view.px_per_mm) if scale_bar else out


def render_cloud(
    cloud: PointCloudData,
    *,
    mode: Literal["shaded", "colour", "height"] = "shaded",
    width: int = 800,
    height: int = 600,
    azimuth_rad: float = 0.0,
    elevation_rad: float = 0.0,
    point_px: int | None = None,
    scale_bar: bool = True,
) -> np.ndarray:
    """Render a point cloud into an RGB picture (squares of ``point_px`` px per point).

    Parameters
    ----------
    cloud : PointCloudData
        At least one point (mm). Its normals shade it; without normals they are
        estimated from the 20 nearest neighbours (Open3D) and turned toward the viewer.
    mode, width, height, azimuth_rad, elevation_rad, scale_bar
        As for :func:`render_mesh`.
    point_px : int, optional
        Edge of each point's square (px); by default about the point spacing on the
        picture, so the surface looks closed.

    Returns
    -------
    (height, width, 3) uint8

    Raises
    ------
    InputError
        An empty cloud, a bad mode, size or ``point_px``.
    """
    check_choice(mode, RENDER_MODES, "mode")
    width, height = _check_size(width, height)
    if not isinstance(cloud, PointCloudData):
        raise InputError(f"cloud: expected a PointCloudData, got {type(cloud).__name__}")
    if cloud.count == 0:
        raise InputError("cloud: expected at least one point, got none")
    az, el = _check_angle(azimuth_rad, "azimuth_rad"), _check_angle(elevation_rad, "elevation_rad")
    view = _View(cloud.points_mm, width, height, az, el)
    p = view.project(cloud.points_mm)
    if point_px is None:
        filled = max(1.0, np.sqrt(width * height * (1 - 2 * _MARGIN) ** 2 / cloud.count))
        size = int(np.clip(np.ceil(filled * 0.9), 1, 9))
    else:
        if isinstance(point_px, bool) or not isinstance(point_px, (int, np.integer)) or not 1 <= point_px <= 64:
            raise InputError(f"point_px: expected an integer in 1..64, got {point_px!r}")
        size = int(point_px)
    normals = cloud.normals
    if normals is None:
        import open3d as o3d

        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points_mm))
        if cloud.count >= 3:
            pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
            normals = np.asarray(pc.normals)
        else:
            normals = np.tile(view.rotation[2], (cloud.count, 1))
    n_view = view.rotate(normals)
    offsets = np.arange(size) - (size - 1) // 2
    dx, dy = np.meshgrid(offsets, offsets)
    px = (np.rint(p[:, 0])[:, None] + dx.ravel()[None, :]).astype(np.int64)
    py = (np.rint(p[:, 1])[:, None] + dy.ravel()[None, :]).astype(np.int64)
    owner = np.repeat(np.arange(cloud.count), size * size)
    px, py = px.ravel(), py.ravel()
    ok = (px >= 0) & (px < width) & (py >= 0) & (py < height)
    pix, owner = (py * width + px)[ok], owner[ok]
    keep = _nearest_per_pixel(pix, p[owner, 2])
    pix, owner = pix[keep], owner[keep]
    image = np.empty((width * height, 3), dtype=np.uint8)
    image[:] = _BACKGROUND
    colours = None if cloud.colors is None else cloud.colors[owner].astype(np.float64)
    rng = _depth_range(p[:, 2])
    image[pix] = _compose(mode, _shade(n_view[owner]), colours, p[owner, 2], rng)
    out = image.reshape(height, width, 3)
    return _scale_bar(out, view.px_per_mm) if scale_bar else out


def save_png(path: PathLike, image: np.ndarray, *, overwrite: bool = False) -> Path:
    """Write an ``(H, W, 3)`` uint8 RGB picture as PNG, atomically.

    Raises
    ------
    InputError
        Not an ``(H, W, 3)`` uint8 array, or a path not ending in ``.png``.
    OutputExistsError, MissingFileError
        ``path`` exists and not ``overwrite``; its folder does not exist.
    """
    import cv2

    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InputError(f"image: expected an (H, W, 3) uint8 RGB array, got shape {arr.shape} dtype {arr.dtype}")
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"path: expected a file ending in .png, got {str(path)!r}")
    ok, data = cv2.imencode(".png", np.ascontiguousarray(arr[:, :, ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB array
        raise InputError("image: OpenCV could not encode it as PNG")
    with atomic_path(path, overwrite=overwrite) as tmp:
        tmp.write_bytes(data.tobytes())
    return Path(path)
