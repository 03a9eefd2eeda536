"""Several cameras' point maps into one cloud: the world frame, per-camera depth, fusion.

The rig's world frame is camera 0's. :func:`~lightscan.geometry.triangulate.triangulate`
already returns world-frame points; maps in a camera's own frame are moved here.

Two fusions:

- :func:`fuse_pointmaps` concatenates every camera's valid points, camera 0's first (each
  point keeps its own camera's measurement; overlaps hold the points of every camera).
- :func:`fuse_weighted` merges the views where they overlap, by inverse-variance weights
  from each point's standard deviation along its camera ray (``sigma_mm`` of the scan
  folder's point maps, :func:`~lightscan.geometry.uncertainty.point_sigma_mm`):

  1. every point ``p`` of view ``i`` (camera centre ``c``, unit ray ``d``, distance ``t``
     along it, sigma ``s``) gets a surface normal ``n`` from its view's neighbours
     (Open3D, oriented toward the camera);
  2. in each other view ``j`` one partner ``q`` is chosen independently of the points' noise:
     with the views' :class:`ViewImage`, ``q`` is view ``j``'s point at the pixel ``p``
     projects to (``p``'s noise moves it along its ray, which camera ``j`` sees as an
     epipolar line: a fraction of a pixel per millimetre); without, the point within
     ``radius_mm`` nearest to ``p``'s ray among its 8 nearest (a KD-tree). The nearest to
     ``p`` itself would favour a ``q`` whose noise put it at ``p``'s depth and correlate the
     two. ``q`` must lie within ``radius_mm`` of ``p``'s ray, and is moved onto that ray
     through the local tangent plane: ``t_j = n.(q - c) / n.d``,
     with variance ``s_q**2 (n.d_q)**2 / (n.d)**2`` (``q``'s noise lies along *its* ray);
  3. ``t_j`` joins only if it agrees with ``t`` within ``gate`` combined standard
     deviations and the two normals agree (so a point across an occluding edge, on another
     surface, is never merged);
  4. the fused point is ``c + t_f d`` with ``t_f`` the inverse-variance mean of ``t`` and the
     joined ``t_j``; its standard deviation is ``1 / sqrt(sum of the weights)``;
  5. outliers go: a point that no other view confirms although another view has points
     within twice ``radius_mm`` (inside the overlap, where a true surface point would have
     been confirmed: it lies off the surface, a pixel mixed across a depth edge, or its
     partner is), and a point that another camera looked through (it lies in front of the
     surface that camera saw at its pixel; needs the views' :class:`ViewImage`). Points
     that only their own camera saw (the occlusions of the others) are kept;
  6. duplicates go: a point that was merged with a point of another view measured more
     precisely (smaller own sigma; the lower view index on a tie) is dropped, since that
     point's fused value holds the same measurements.

  Only one point per other view joins a fused point, so the gain in precision comes from
  the independent views, not from smoothing over neighbours of one view. The weights
  assume the views' noise independent, as camera noise is; errors that the views share
  (a calibration bias, Gray-code quantization of the same projector stripe) do not
  average out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = [
    "FUSION_FORMAT_VERSION",
    "FusedCloud",
    "FusionSettings",
    "ViewCloud",
    "ViewImage",
    "depth_along_camera",
    "fuse_pointmaps",
    "fuse_weighted",
    "grey_colors",
    "pointmap_in_world",
    "view_clouds_from_pointmaps",
]

FUSION_FORMAT_VERSION = 1
#: |n . d| below which a ray grazes the local surface and its depth cannot be moved onto
#: another ray through the tangent plane (about 84 degrees from the normal).
GRAZING_COS = 0.1


def pointmap_in_world(pmap: PointMap, model: RigModel, camera_index: int) -> PointMap:
    """``pmap`` expressed in the world frame (triangulate already gives it; camera frames are moved)."""
    if pmap.frame == "world":
        return pmap
    if pmap.frame != f"cam{camera_index}":
        raise InputError(f"pmap.frame: expected 'world' or 'cam{camera_index}', got {pmap.frame!r}")
    world_from_cam = model.cams_from_world[camera_index].inverse()
    points = np.full(pmap.points_mm.shape, np.nan)
    points[pmap.valid] = world_from_cam.apply(pmap.points_mm[pmap.valid])
    return PointMap(points, pmap.valid, "world", pmap.residual_mm)


def depth_along_camera(pmap: PointMap, model: RigModel, camera_index: int) -> np.ndarray:
    """``(H, W)`` depth along camera ``camera_index``'s axis (mm) of a world-frame point map, NaN where invalid."""
    depth = np.full(pmap.valid.shape, np.nan)
    depth[pmap.valid] = model.cams_from_world[camera_index].apply(pmap.points_mm[pmap.valid])[:, 2]
    return depth


def grey_colors(texture: np.ndarray, valid: np.ndarray) -> np.ndarray:
    grey = np.asarray(texture)[valid]
    scale = 255.0 / max(float(np.iinfo(texture.dtype).max) if texture.dtype.kind in "ui" else 1.0, 1e-12)
    g = np.clip(grey.astype(np.float64) * scale, 0, 255).astype(np.uint8)
    return np.repeat(g[:, None], 3, axis=1)


def fuse_pointmaps(
    pmaps: Sequence[PointMap], colors: Sequence[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """``(points (N, 3), colors (N, 3) uint8 or None)``: the valid points of every map, in order.

    Parameters
    ----------
    pmaps : sequence of PointMap
        World-frame maps (``frame == "world"``).
    colors : sequence of (n_i, 3) uint8 arrays, optional
        One per map, for its valid points in row-major order.

    Raises
    ------
    InputError
        A map not in the world frame, or colours that do not match the points.
    """
    for i, p in enumerate(pmaps):
        if p.frame != "world":
            raise InputError(f"pmaps[{i}]: expected a world-frame point map, got frame {p.frame!r}")
    points = np.concatenate([p.points() for p in pmaps]) if pmaps else np.empty((0, 3))
    if colors is None:
        return points, None
    if len(colors) != len(pmaps):
        raise InputError(f"colors: expected one array per point map ({len(pmaps)}), got {len(colors)}")
    for i, (p, c) in enumerate(zip(pmaps, colors, strict=True)):
        if np.shape(c) != (p.count, 3):
            raise InputError(f"colors[{i}]: expected shape ({p.count}, 3), got {np.shape(c)}")
    return points, np.concatenate(colors).astype(np.uint8) if colors else np.empty((0, 3), np.uint8)


# --------------------------------------------------------------------------- weighted fusion


@dataclass(frozen=True)
class ViewImage:
    """What a camera's image adds to its points: the camera, its pose and its depth map.

    With it, :func:`fuse_weighted` can tell whether another view's point lies in front of the
    surface this camera saw (so the camera looked through it: that point floats, e.g. a
    pixel mixed across a depth edge) or behind it (hidden from this camera: no evidence).

    Attributes
    ----------
    camera : CameraModel
    cam_from_world : Pose
    depth_mm : (H, W) float64
        Depth along the camera axis of its valid points (mm), NaN elsewhere.
    index_map : (H, W) int64 or None
        Index of each pixel's point among the view's points, -1 where none. With it, a point
        of another view finds its partner here at the pixel it projects to.
    """

    camera: CameraModel
    cam_from_world: Pose
    depth_mm: np.ndarray
    index_map: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.camera, CameraModel):
            raise InputError(f"ViewImage.camera: expected a CameraModel, got {type(self.camera).__name__}")
        if not isinstance(self.cam_from_world, Pose):
            raise InputError(f"ViewImage.cam_from_world: expected a Pose, got {type(self.cam_from_world).__name__}")
        if np.shape(self.depth_mm) != self.camera.size.shape:
            raise ShapeError(
                f"ViewImage.depth_mm: expected shape {self.camera.size.shape}, got {np.shape(self.depth_mm)}"
            )
        if self.index_map is not None and np.shape(self.index_map) != self.camera.size.shape:
            raise ShapeError(
                f"ViewImage.index_map: expected shape {self.camera.size.shape}, got {np.shape(self.index_map)}"
            )

    def _pixels(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(depth in this camera, row, col of the nearest pixel, inside the image)`` of world points."""
        pts_cam = self.cam_from_world.apply(points_mm)
        with np.errstate(invalid="ignore"):
            uv = self.camera.project(pts_cam)
        h, w = self.camera.size.shape
        inside = np.isfinite(uv).all(axis=1)
        col = np.rint(np.where(inside, uv[:, 0], -1)).astype(np.int64)
        row = np.rint(np.where(inside, uv[:, 1], -1)).astype(np.int64)
        inside &= (col >= 0) & (col < w) & (row >= 0) & (row < h)
        return pts_cam[:, 2], np.where(inside, row, 0), np.where(inside, col, 0), inside

    def depth_at(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(depth of each world point in this camera, this camera's depth at its nearest pixel)`` (mm, NaN outside)."""
        z, row, col, inside = self._pixels(points_mm)
        seen = np.full(points_mm.shape[0], np.nan)
        seen[inside] = self.depth_mm[row[inside], col[inside]]
        return z, seen

    def point_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Index of this view's point at the pixel each world point projects to, -1 where none (needs ``index_map``)."""
        if self.index_map is None:
            return np.full(points_mm.shape[0], -1, np.int64)
        _, row, col, inside = self._pixels(points_mm)
        return np.where(inside, self.index_map[row, col], -1).astype(np.int64)


@dataclass(frozen=True)
class ViewCloud:
    """One camera's points for :func:`fuse_weighted`.

    Attributes
    ----------
    points_mm : (N, 3) float64
        World-frame points (mm), all finite.
    sigma_mm : (N,) float64
        Standard deviation of each point along its camera ray (mm); NaN where unknown
        (such a point is kept but never merged).
    centre_mm : (3,) float64
        The camera centre in the world frame (mm): the rays start here.
    colors : (N, 3) uint8 or None
    image : ViewImage or None
        The camera's image geometry, for the free-space test (step 5 of the module docstring).
    """

    points_mm: np.ndarray
    sigma_mm: np.ndarray
    centre_mm: np.ndarray
    colors: np.ndarray | None = None
    image: ViewImage | None = None

    def __post_init__(self) -> None:
        pts = np.asarray(self.points_mm, np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ShapeError(f"ViewCloud.points_mm: expected shape (N, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise InputError("ViewCloud.points_mm: expected finite points (mm), got NaN or inf")
        n = pts.shape[0]
        sigma = np.asarray(self.sigma_mm, np.float64)
        if sigma.shape != (n,):
            raise ShapeError(f"ViewCloud.sigma_mm: expected shape ({n},), got {sigma.shape}")
        if np.any(sigma[np.isfinite(sigma)] <= 0):
            raise InputError("ViewCloud.sigma_mm: expected values > 0 (mm) or NaN")
        centre = np.asarray(self.centre_mm, np.float64).reshape(-1)
        if centre.shape != (3,) or not np.isfinite(centre).all():
            raise ShapeError(f"ViewCloud.centre_mm: expected 3 finite values, got {np.shape(self.centre_mm)}")
        if self.image is not None and not isinstance(self.image, ViewImage):
            raise InputError(f"ViewCloud.image: expected a ViewImage, got {type(self.image).__name__}")
        if self.colors is not None and np.shape(self.colors) != (n, 3):
            raise ShapeError(f"ViewCloud.colors: expected shape ({n}, 3), got {np.shape(self.colors)}")
        object.__setattr__(self, "points_mm", pts)
        object.__setattr__(self, "sigma_mm", sigma)
        object.__setattr__(self, "centre_mm", centre)
        if self.colors is not None:
            object.__setattr__(self, "colors", np.asarray(self.colors, np.uint8))

    @property
    def count(self) -> int:
        return int(self.points_mm.shape[0])


@dataclass(frozen=True)
class FusionSettings:
    """Parameters of :func:`fuse_weighted`.

    ============== ===== ====================================================================
    field          unit  meaning
    ============== ===== ====================================================================
    radius_mm      mm    farthest a point of another view may be to join; ``None``: 1.5 times
                         the median spacing of neighbouring points (the coarsest view's)
    gate           --    a point joins when its depth on the ray agrees within this many
                         combined standard deviations
    neighbours     --    points of the own view that estimate each normal
    max_normal_deg deg   largest angle between the two points' normals that still joins
    ============== ===== ====================================================================
    """

    radius_mm: float | None = None
    gate: float = 3.0
    neighbours: int = 24
    max_normal_deg: float = 30.0

    def __post_init__(self) -> None:
        if self.radius_mm is not None:
            object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "FusionSettings.radius_mm"))
        object.__setattr__(self, "gate", check_positive(self.gate, "FusionSettings.gate"))
        if (
            isinstance(self.neighbours, bool)
            or not isinstance(self.neighbours, (int, np.integer))
            or self.neighbours < 3
        ):
            raise InputError(f"FusionSettings.neighbours: expected an integer >= 3, got {self.neighbours!r}")
        deg = check_positive(self.max_normal_deg, "FusionSettings.max_normal_deg")
        if deg >= 90.0:
            raise InputError(f"FusionSettings.max_normal_deg: expected an angle in (0, 90) degrees, got {deg!r}")
        object.__setattr__(self, "max_normal_deg", deg)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": FUSION_FORMAT_VERSION,
            "radius_mm": self.radius_mm,
            "gate": self.gate,
            "neighbours": int(self.neighbours),
            "max_normal_deg": self.max_normal_deg,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FusionSettings:
        if not isinstance(data, dict):
            raise InputError(f"FusionSettings: expected a mapping, got {type(data).__name__}")
        version = data.get("version", FUSION_FORMAT_VERSION)
        if version != FUSION_FORMAT_VERSION:
            raise InputError(f"FusionSettings.version: expected {FUSION_FORMAT_VERSION}, got {version!r}")
        known = {"radius_mm", "gate", "neighbours", "max_normal_deg"}
        unknown = set(data) - known - {"version"}
        if unknown:
            raise InputError(f"FusionSettings: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        return cls(**{k: data[k] for k in known if k in data})


@dataclass(frozen=True)
class FusedCloud:
    """The cloud of :func:`fuse_weighted`.

    Attributes
    ----------
    points_mm : (M, 3) float64
        Fused world-frame points (mm).
    sigma_mm : (M,) float64
        Standard deviation of each fused point along its ray (mm); NaN where its view gave none.
    colors : (M, 3) uint8 or None
        Each point's colour in its own view (``None`` unless every view has colours).
    view_index : (M,) int64
        The view whose ray the point lies on.
    source_index : (M,) int64
        The point's index among that view's points.
    n_views : (M,) int64
        Views whose measurements the point combines (1 = seen by its own view only).
    radius_mm : float
        The neighbourhood radius used.
    n_input : int
        Points of all views together.
    """

    points_mm: np.ndarray
    sigma_mm: np.ndarray
    colors: np.ndarray | None
    view_index: np.ndarray
    source_index: np.ndarray
    n_views: np.ndarray
    radius_mm: float
    n_input: int

    def __post_init__(self) -> None:
        m = np.shape(self.points_mm)[0] if np.ndim(self.points_mm) == 2 else -1
        if np.shape(self.points_mm) != (m, 3):
            raise ShapeError(f"FusedCloud.points_mm: expected shape (M, 3), got {np.shape(self.points_mm)}")
        for name in ("sigma_mm", "view_index", "source_index", "n_views"):
            if np.shape(getattr(self, name)) != (m,):
                raise ShapeError(f"FusedCloud.{name}: expected shape ({m},), got {np.shape(getattr(self, name))}")
        if self.colors is not None and np.shape(self.colors) != (m, 3):
            raise ShapeError(f"FusedCloud.colors: expected shape ({m}, 3), got {np.shape(self.colors)}")

    @property
    def count(self) -> int:
        return int(self.points_mm.shape[0])

    def summary(self) -> dict[str, Any]:
        """Counts of the fusion (JSON-ready): points in and out, merged points, duplicates removed."""
        merged = self.n_views > 1
        sigma = self.sigma_mm[np.isfinite(self.sigma_mm)]
        out: dict[str, Any] = {
            "version": FUSION_FORMAT_VERSION,
            "n_input": int(self.n_input),
            "n_points": self.count,
            "n_merged": int(merged.sum()),
            "duplicates_removed": int(self.n_input - self.count),
            "radius_mm": float(self.radius_mm),
            "points_per_view": np.bincount(self.view_index, minlength=int(self.view_index.max(initial=-1)) + 1)
            .astype(int)
            .tolist(),
        }
        if sigma.size:
            out["median_sigma_mm"] = float(np.median(sigma))
        return out


def view_clouds_from_pointmaps(
    pmaps: Sequence[PointMap],
    sigmas: Sequence[np.ndarray | None],
    model: RigModel,
    colors: Sequence[np.ndarray] | None = None,
) -> list[ViewCloud]:
    """One :class:`ViewCloud` (with its :class:`ViewImage`) per world-frame point map (camera ``i`` = map ``i`` of ``model``).

    Parameters
    ----------
    pmaps : sequence of PointMap
        World-frame maps.
    sigmas : sequence of (H, W) arrays or None
        Each map's ``sigma_mm`` (mm, along the camera ray); ``None`` = unknown everywhere.
    model : RigModel
        Gives the camera centres.
    colors : sequence of (n_i, 3) uint8, optional
        Colours of each map's valid points (row-major).

    Raises
    ------
    InputError
        More maps than the rig has cameras, a map not in the world frame, or lengths that differ.
    ShapeError
        A sigma map of another shape than its point map.
    """
    if len(sigmas) != len(pmaps):
        raise InputError(f"sigmas: expected one per point map ({len(pmaps)}), got {len(sigmas)}")
    if len(pmaps) > len(model.cameras):
        raise InputError(f"pmaps: the rig has {len(model.cameras)} camera(s), got {len(pmaps)} point maps")
    if colors is not None and len(colors) != len(pmaps):
        raise InputError(f"colors: expected one array per point map ({len(pmaps)}), got {len(colors)}")
    views = []
    for i, pmap in enumerate(pmaps):
        if pmap.frame != "world":
            raise InputError(f"pmaps[{i}]: expected a world-frame point map, got frame {pmap.frame!r}")
        sigma_map = sigmas[i]
        if sigma_map is None:
            sigma = np.full(pmap.count, np.nan)
        else:
            if np.shape(sigma_map) != pmap.valid.shape:
                raise ShapeError(f"sigmas[{i}]: expected shape {pmap.valid.shape}, got {np.shape(sigma_map)}")
            sigma = np.asarray(sigma_map, np.float64)[pmap.valid]
        centre = model.cams_from_world[i].inverse().translation_mm
        index_map = np.full(pmap.valid.shape, -1, np.int64)
        index_map[pmap.valid] = np.arange(pmap.count)
        image = ViewImage(model.cameras[i], model.cams_from_world[i], depth_along_camera(pmap, model, i), index_map)
        views.append(ViewCloud(pmap.points(), sigma, centre, None if colors is None else colors[i], image))
    return views


def _median_spacing(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    if points.shape[0] < 2:
        return 0.0
    dist, _ = cKDTree(points).query(points, k=2)
    return float(np.median(dist[:, 1]))


def _normals_toward(points: np.ndarray, centre: np.ndarray, neighbours: int) -> np.ndarray:
    """Unit normals of ``points`` from their ``neighbours`` nearest (Open3D), facing ``centre``."""
    import open3d as o3d

    if points.shape[0] < 3:
        return np.full(points.shape, np.nan)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(min(neighbours, points.shape[0]))))
    normals = np.asarray(pc.normals).copy()
    flip = np.einsum("ij,ij->i", normals, centre - points) < 0
    normals[flip] *= -1
    return normals


@dataclass(frozen=True)
class _Merged:
    """One view's points after merging with the others (internal)."""

    t_mm: np.ndarray  # fused distance along each point's ray
    sigma_mm: np.ndarray  # its standard deviation (NaN: unknown)
    n_views: np.ndarray  # views combined
    duplicate: np.ndarray  # merged with a more precise point of another view


#: Candidates (nearest in 3-D) among which the partner in another view is the one nearest to the
#: point's ray.
N_CANDIDATES = 8


def _partner_at_pixel(
    points: np.ndarray, rays: np.ndarray, other: ViewCloud, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """The other view's point at the pixel each point projects to, if it lies within ``radius`` of the point's ray.

    A point's noise moves it along its own ray, whose picture in the other camera is an
    epipolar line: the pixel it lands on barely depends on that noise (a fraction of a pixel
    per millimetre), so the partner is chosen independently of both points' noise.
    """
    assert other.image is not None
    idx = other.image.point_at(points)
    found = idx >= 0
    safe = np.where(found, idx, 0)
    offset = other.points_mm[safe] - points
    along = np.einsum("nj,nj->n", offset, rays)
    off_ray = np.einsum("nj,nj->n", offset, offset) - along**2
    return safe, found & (off_ray <= radius**2)


def _nearest_to_ray(
    points: np.ndarray, rays: np.ndarray, others: np.ndarray, tree: Any, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the index of the other view's point within ``radius`` nearest to the point's *ray*.

    A point's noise moves it along its own ray, so the distance from a candidate to that ray
    does not depend on it. Nearest to the point itself would prefer a candidate whose noise
    happens to put it at the same depth, correlating the two measurements and spoiling their
    average. Returns ``(indices, found)``.
    """
    k = int(min(N_CANDIDATES, others.shape[0]))
    dist, idx = tree.query(points, k=k, distance_upper_bound=radius)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    valid = np.isfinite(dist)
    safe = np.where(valid, idx, 0)
    offset = others[safe] - points[:, None, :]
    along = np.einsum("nkj,nj->nk", offset, rays)
    tangential = np.einsum("nkj,nkj->nk", offset, offset) - along**2
    tangential = np.where(valid, tangential, np.inf)
    best = np.argmin(tangential, axis=1)
    rows = np.arange(len(points))
    return safe[rows, best], valid[rows, best]


def _merge_view(
    i: int,
    views: Sequence[ViewCloud],
    trees: Sequence[Any],
    rays: Sequence[np.ndarray],
    ranges: Sequence[np.ndarray],
    normals: Sequence[np.ndarray],
    radius: float,
    gate: float,
    cos_normal: float,
) -> _Merged:
    """Steps 2-5 of the module docstring for the points of view ``i``."""
    vi = views[i]
    d_i, n_i, t_i, s_i = rays[i], normals[i], ranges[i], vi.sigma_mm
    known = np.isfinite(s_i)
    w_sum = np.where(known, 1.0 / np.where(known, s_i, 1.0) ** 2, 0.0)
    wt_sum = w_sum * t_i
    n_views = np.ones(vi.count, np.int64)
    duplicate = np.zeros(vi.count, bool)
    nd_i = np.einsum("ij,ij->i", n_i, d_i)
    for j, vj in enumerate(views):
        tree = trees[j]
        if j == i or tree is None or vi.count == 0:
            continue
        if vj.image is not None and vj.image.index_map is not None:
            q_all, found = _partner_at_pixel(vi.points_mm, d_i, vj, radius)
        else:
            q_all, found = _nearest_to_ray(vi.points_mm, d_i, vj.points_mm, tree, radius)
        hit = np.flatnonzero(found & known & (np.abs(nd_i) > GRAZING_COS))
        if not hit.size:
            continue
        q_idx = q_all[hit]
        s_q = vj.sigma_mm[q_idx]
        n = n_i[hit]
        nd_q = np.einsum("ij,ij->i", n, rays[j][q_idx])
        ok = np.isfinite(s_q) & (np.abs(nd_q) > GRAZING_COS)
        ok &= np.einsum("ij,ij->i", n, normals[j][q_idx]) >= cos_normal
        hit, q_idx, s_q, n, nd_q = hit[ok], q_idx[ok], s_q[ok], n[ok], nd_q[ok]
        denom = nd_i[hit]
        t_j = np.einsum("ij,ij->i", n, vj.points_mm[q_idx] - vi.centre_mm) / denom
        var_j = (s_q * nd_q / denom) ** 2
        agree = np.abs(t_j - t_i[hit]) <= gate * np.sqrt(s_i[hit] ** 2 + var_j)
        hit, q_idx, s_q, t_j, var_j = hit[agree], q_idx[agree], s_q[agree], t_j[agree], var_j[agree]
        w = 1.0 / var_j
        w_sum[hit] += w
        wt_sum[hit] += w * t_j
        n_views[hit] += 1
        better = (s_q < s_i[hit]) | ((s_q == s_i[hit]) & (j < i))
        duplicate[hit[better]] = True
    positive = w_sum > 0
    safe = np.where(positive, w_sum, 1.0)
    t_f = np.where(positive, wt_sum / safe, t_i)
    sigma = np.where(positive, 1.0 / np.sqrt(safe), np.nan)
    return _Merged(t_f, sigma, n_views, duplicate)


def _near_others(i: int, views: Sequence[ViewCloud], trees: Sequence[Any], radius: float) -> np.ndarray:
    """Points of view ``i`` with a point of another view within ``radius``: inside the views' overlap."""
    vi = views[i]
    out = np.zeros(vi.count, bool)
    for j, tree in enumerate(trees):
        if j == i or tree is None or vi.count == 0:
            continue
        dist, _ = tree.query(vi.points_mm, distance_upper_bound=radius)
        out |= np.isfinite(dist)
    return out


def _floating(i: int, views: Sequence[ViewCloud], sigma_mm: np.ndarray, radius: float, gate: float) -> np.ndarray:
    """Points of view ``i`` lying in front of the surface another camera saw there (that camera looked through them).

    In front means nearer to that camera than its own depth at the pixel the point projects
    to, by more than ``gate`` combined standard deviations plus ``radius`` (the depth change
    across the pixel on a slanted surface stays below the neighbourhood radius).
    """
    vi = views[i]
    out = np.zeros(vi.count, bool)
    s_i = np.where(np.isfinite(sigma_mm), sigma_mm, 0.0)
    for j, vj in enumerate(views):
        if j == i or vj.image is None or vi.count == 0:
            continue
        z_point, z_seen = vj.image.depth_at(vi.points_mm)
        s_j = np.nanmedian(vj.sigma_mm) if np.isfinite(vj.sigma_mm).any() else 0.0
        with np.errstate(invalid="ignore"):
            out |= z_point < z_seen - gate * np.sqrt(s_i**2 + s_j**2) - radius
    return out


def fuse_weighted(views: Sequence[ViewCloud], settings: FusionSettings | None = None) -> FusedCloud:
    """Merge overlapping views by inverse-variance weights along each point's ray (see the module docstring).

    Parameters
    ----------
    views : sequence of ViewCloud
        One per camera, world frame.
    settings : FusionSettings, optional

    Returns
    -------
    FusedCloud
        Every point of the views that is not a duplicate, moved to the weighted depth on its
        own ray, with its fused standard deviation.

    Raises
    ------
    InputError
        No views, or something that is not a ViewCloud.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> g = np.stack(np.meshgrid(np.arange(-10.0, 10.0), np.arange(-10.0, 10.0)), -1).reshape(-1, 2)
    >>> views = []
    >>> for cx in (-100.0, 100.0):
    ...     pts = np.column_stack([g, 500.0 + rng.normal(0, 0.1, len(g))])
    ...     views.append(ViewCloud(pts, np.full(len(g), 0.1), (cx, 0.0, 0.0)))
    >>> fused = fuse_weighted(views)
    >>> bool(fused.count < 1.2 * len(g)), round(float(np.median(fused.sigma_mm)), 3)  # 0.1 / sqrt(2)
    (True, 0.071)
    """
    from scipy.spatial import cKDTree

    settings = FusionSettings() if settings is None else settings
    views = list(views)
    if not views:
        raise InputError("views: expected at least one ViewCloud, got none")
    for k, v in enumerate(views):
        if not isinstance(v, ViewCloud):
            raise InputError(f"views[{k}]: expected a ViewCloud, got {type(v).__name__}")
    radius = settings.radius_mm
    if radius is None:
        spacing = max((_median_spacing(v.points_mm) for v in views), default=0.0)
        radius = 1.5 * spacing if spacing > 0 else 1.0
    cos_normal = float(np.cos(np.deg2rad(settings.max_normal_deg)))
    trees = [cKDTree(v.points_mm) if v.count else None for v in views]
    rays, ranges, normals = [], [], []
    for v in views:
        offset = v.points_mm - v.centre_mm
        r = np.linalg.norm(offset, axis=1)
        rays.append(offset / np.where(r > 0, r, 1.0)[:, None])
        ranges.append(r)
        normals.append(_normals_toward(v.points_mm, v.centre_mm, settings.neighbours))

    merged = [
        _merge_view(i, views, trees, rays, ranges, normals, radius, settings.gate, cos_normal)
        for i in range(len(views))
    ]
    confirmed = [m.n_views > 1 for m in merged]
    out_points, out_sigma, out_view, out_src, out_n, out_colors = [], [], [], [], [], []
    for i, (vi, m) in enumerate(zip(views, merged, strict=True)):
        if vi.count == 0:
            continue
        # a point no other view confirms is an outlier inside the overlap or floating off the surface
        outlier = _near_others(i, views, trees, 2.0 * radius)
        outlier |= _floating(i, views, m.sigma_mm, radius, settings.gate)
        keep = ~m.duplicate & ~(outlier & ~confirmed[i])
        d_i = rays[i]
        out_points.append(vi.centre_mm + m.t_mm[keep, None] * d_i[keep])
        out_sigma.append(m.sigma_mm[keep])
        out_view.append(np.full(int(keep.sum()), i, np.int64))
        out_src.append(np.flatnonzero(keep).astype(np.int64))
        out_n.append(m.n_views[keep])
        if vi.colors is not None:
            out_colors.append(vi.colors[keep])
    with_colours = all(v.colors is not None for v in views)
    if not out_points:
        empty = np.empty(0, np.int64)
        return FusedCloud(
            np.empty((0, 3)), np.empty(0), np.empty((0, 3), np.uint8) if with_colours else None,
            empty, empty, empty, float(radius), 0,
        )  # fmt: skip
    return FusedCloud(
        np.concatenate(out_points),
        np.concatenate(out_sigma),
        np.concatenate(out_colors) if with_colours else None,
        np.concatenate(out_view),
        np.concatenate(out_src),
        np.concatenate(out_n),
        float(radius),
        int(sum(v.count for v in views)),
    )
