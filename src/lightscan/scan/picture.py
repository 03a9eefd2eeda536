"""The picture of a scan folder: ``view.png``, a shaded view of its cloud.

A point map is already an image, so each point's normal comes from finite differences
of its neighbours in the map (no nearest-neighbour search), and a regular subsample of
about :data:`VIEW_MAX_POINTS` points (every ``k``-th row and column of the maps) keeps the rendering quick at full resolution.
The view looks along camera 0's axis (the world frame of a scan is camera 0's frame).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lightscan._core.errors import InputError
from lightscan.cloud.fusion import FusedCloud
from lightscan.cloud.io import PointCloudData
from lightscan.cloud.render import render_cloud, save_png
from lightscan.geometry.pointmap import PointMap
from lightscan.scan.folder import ScanFolder

__all__ = ["VIEW_HEIGHT_PX", "VIEW_MAX_POINTS", "VIEW_NAME", "VIEW_WIDTH_PX", "pointmap_normals", "scan_view"]

#: File name of the picture in a scan folder.
VIEW_NAME = "view.png"
#: About the most points drawn (beyond it a grid subsample of the maps' pixels).
VIEW_MAX_POINTS = 200_000
#: Least distance (px) of the map neighbours whose differences give a point's normal: a few
#: pixels smooth the one-column depth steps of quantised decoders without blurring edges much.
NORMAL_SPAN_PX = 3
#: Share of each picture side the renderer fills (a 6 % margin each side), and the size of a
#: point's square as a multiple of the mean point spacing on the picture.
VIEW_FILL = 0.88
VIEW_SQUARE_FACTOR = 1.5
#: Size of the picture (px).
VIEW_WIDTH_PX = 800
VIEW_HEIGHT_PX = 600


def pointmap_normals(pmap: PointMap, index: np.ndarray | None = None, *, span_px: int = 1) -> np.ndarray:
    """Unit normals of valid points of ``pmap`` by finite differences in the map.

    The normal at a pixel is the cross product of the point map's central differences along
    the row and along the column; where a neighbour is missing the one-sided difference is
    used, and a pixel without any valid neighbour pair gets the view axis ``(0, 0, 1)``.
    Its sign is arbitrary (the renderer lights both sides).

    Parameters
    ----------
    pmap : PointMap
        Point map (mm) in any frame.
    index : (M,) int, optional
        Which valid points (indices into ``pmap.points()``, row-major); all by default.
    span_px : int
        Distance (px) of the neighbours differenced: more than 1 smooths the steps of a
        quantised decoder (a Gray code's depth changes in steps of one projector column).

    Returns
    -------
    (M, 3) float64
        One unit vector per point asked for.
    """
    rows, cols = np.nonzero(pmap.valid)
    if index is not None:
        rows, cols = rows[index], cols[index]
    h, w = pmap.valid.shape

    def at(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        rc, cc = np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)
        out = np.asarray(pmap.points_mm[rc, cc], np.float64)
        out[~(inside & pmap.valid[rc, cc])] = np.nan
        return out

    centre = at(rows, cols)

    def diff(dr: int, dc: int) -> np.ndarray:
        fwd = at(rows + dr, cols + dc) - centre
        bwd = centre - at(rows - dr, cols - dc)
        one = np.where(np.isfinite(fwd), fwd, bwd)
        return np.where(np.isfinite(fwd) & np.isfinite(bwd), 0.5 * (fwd + bwd), one)

    normals = np.cross(diff(0, span_px), diff(span_px, 0))
    length = np.linalg.norm(normals, axis=1)
    good = np.isfinite(length) & (length > 0)
    result = np.tile([0.0, 0.0, 1.0], (normals.shape[0], 1))
    result[good] = normals[good] / length[good, None]
    return result


def _on_grid(pmap: PointMap, stride: int) -> np.ndarray:
    """For each valid point of ``pmap`` (row-major): is its pixel on the ``stride`` grid of the map."""
    rows, cols = np.nonzero(pmap.valid)
    return (rows % stride == 0) & (cols % stride == 0)


def scan_view(
    pmaps: Sequence[PointMap],
    *,
    fused: FusedCloud | None = None,
    max_points: int = VIEW_MAX_POINTS,
    width: int = VIEW_WIDTH_PX,
    height: int = VIEW_HEIGHT_PX,
) -> np.ndarray | None:
    """A shaded picture of a scan's cloud: the point maps' points, or the fused cloud of several cameras.

    Parameters
    ----------
    pmaps : sequence of PointMap
        The cameras' point maps, in one frame (mm).
    fused : FusedCloud, optional
        The fused cloud of these maps (its points keep the normal of the map point they
        come from); drawn instead of the maps' points.
    max_points : int
        About the most points drawn: beyond it every ``k``-th row and column of the maps,
        ``k = ceil(sqrt(points / max_points))``.
    width, height : int
        Size of the picture (px).

    Returns
    -------
    (height, width, 3) uint8 or None
        ``None`` when there is no point to draw.

    Raises
    ------
    InputError
        No point map, or ``max_points`` < 1.
    """
    if not pmaps:
        raise InputError("pmaps: expected at least one point map, got none")
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 1:
        raise InputError(f"max_points: expected an integer >= 1, got {max_points!r}")
    total = fused.count if fused is not None else sum(p.count for p in pmaps)
    stride = max(1, int(np.ceil(np.sqrt(total / max_points))))
    on_grid = [_on_grid(p, stride) for p in pmaps]
    span = max(stride, NORMAL_SPAN_PX)
    if fused is not None:
        keep = np.zeros(fused.count, bool)
        for i, grid in enumerate(on_grid):
            mine = fused.view_index == i
            keep[mine] = grid[fused.source_index[mine]]
        points = fused.points_mm[keep]
        views, sources = fused.view_index[keep], fused.source_index[keep]
        normals = np.empty_like(points)
        for i, pmap in enumerate(pmaps):
            mine = views == i
            if mine.any():
                normals[mine] = pointmap_normals(pmap, sources[mine], span_px=span)
    else:
        picks = [np.flatnonzero(grid) for grid in on_grid]
        points = np.concatenate([p.points()[k] for p, k in zip(pmaps, picks, strict=True)])
        normals = np.concatenate([pointmap_normals(p, k, span_px=span) for p, k in zip(pmaps, picks, strict=True)])
    if points.shape[0] == 0:
        return None
    cloud = PointCloudData(points, None, normals)
    # squares a little larger than the mean spacing: a decoder's quantised columns leave no gaps
    spacing_px = np.sqrt(width * height * VIEW_FILL**2 / cloud.count)
    point_px = int(np.clip(np.ceil(VIEW_SQUARE_FACTOR * spacing_px), 1, 9))
    return render_cloud(cloud, mode="shaded", width=width, height=height, point_px=point_px)


def write_scan_view(folder: ScanFolder, pmaps: Sequence[PointMap], *, fused: FusedCloud | None = None) -> str | None:
    """Write ``view.png`` (:func:`scan_view`) into a scan folder; its name, or ``None`` when nothing was drawn."""
    image = scan_view(pmaps, fused=fused)
    if image is None:
        return None
    save_png(folder.path_of(VIEW_NAME), image, overwrite=True)
    return VIEW_NAME
