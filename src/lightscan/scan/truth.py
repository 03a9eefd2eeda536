"""Scans against the virtual rig's ground truth: errors of one camera, of the fused cloud, and coverage gained."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_positive
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel

__all__ = [
    "COVERAGE_RADIUS_MM",
    "TrueSurface",
    "VISIBILITY_DEPTH_REL_TOL",
    "coverage_stats",
    "fused_truth_stats",
    "true_visible_surface",
    "truth_errors",
    "truth_stats",
]

#: A true surface point counts as seen by camera 0 when its depth there is within this fraction of
#: the depth camera 0's ray hits first (1 % = 5 mm at 500 mm: far above the depth change across one
#: pixel on all but grazing surfaces, far below the depth steps at occluding edges).
VISIBILITY_DEPTH_REL_TOL = 0.01
#: A true surface sample counts as measured when a cloud point lies this close (mm): about two
#: camera pixels of the quarter-scale virtual rig at 500 mm (0.8 mm each), so a cloud at its
#: camera's full density covers the surface it sees while a hole of a few pixels stays a hole.
COVERAGE_RADIUS_MM = 1.5


def truth_stats(pmap: PointMap, truth: Any) -> dict[str, Any]:
    """Compare a reconstruction with the virtual rig's ground truth."""
    both = pmap.valid & truth.lit
    stats: dict[str, Any] = {
        "truth_lit_pixels": int(truth.lit.sum()),
        "truth_shadow_pixels": int((truth.hit & truth.shadow).sum()),
        "reconstructed_in_shadow": int((pmap.valid & truth.shadow).sum()),
    }
    if both.any():
        err = np.linalg.norm(pmap.points_mm[both] - truth.points_mm[both], axis=-1)
        stats["truth_rms_error_mm"] = float(np.sqrt(np.mean(err**2)))
        stats["truth_median_error_mm"] = float(np.median(err))
        stats["truth_p99_error_mm"] = float(np.percentile(err, 99))
        stats["coverage_of_lit"] = float(both.sum() / max(int(truth.lit.sum()), 1))
    return stats


def truth_errors(pmap: PointMap, truth: Any) -> np.ndarray:
    both = pmap.valid & truth.lit
    return np.linalg.norm(pmap.points_mm[both] - truth.points_mm[both], axis=-1)


def fused_truth_stats(pmaps: Sequence[PointMap], truths: Sequence[Any]) -> dict[str, Any]:
    """Ground-truth error of the fused cloud: the errors of every camera's points together."""
    err = np.concatenate([truth_errors(p, t) for p, t in zip(pmaps, truths, strict=True)])
    if not err.size:
        return {}
    return {
        "truth_rms_error_mm": float(np.sqrt(np.mean(err**2))),
        "truth_median_error_mm": float(np.median(err)),
        "truth_p99_error_mm": float(np.percentile(err, 99)),
    }


def coverage_stats(model: RigModel, pmaps: Sequence[PointMap], truths: Sequence[Any]) -> dict[str, Any]:
    """What the cameras after the first add to camera 0's cloud, judged with the ground truth.

    A valid point of camera ``i >= 1`` is *new* when its true surface point is not among
    camera 0's reconstructed pixels: outside camera 0's image, hidden from camera 0 by a
    nearer surface, or seen by camera 0 but not decoded there.
    """
    cam0 = model.cameras[0]
    h0, w0 = cam0.size.shape
    depth0 = truths[0].depth_mm
    n_new = n_hidden = n_outside = 0
    for i in range(1, len(pmaps)):
        sel = pmaps[i].valid & truths[i].hit
        points_cam0 = model.cams_from_world[0].apply(truths[i].points_mm[sel])
        uv = cam0.project(points_cam0)
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(uv).all(axis=1)
            col = np.where(inside, np.rint(uv[:, 0]), -1).astype(np.int64)
            row = np.where(inside, np.rint(uv[:, 1]), -1).astype(np.int64)
            inside &= (col >= 0) & (col < w0) & (row >= 0) & (row < h0)
        col, row = np.where(inside, col, 0), np.where(inside, row, 0)
        first_hit = depth0[row, col]
        with np.errstate(invalid="ignore"):
            seen = inside & (points_cam0[:, 2] <= first_hit * (1 + VISIBILITY_DEPTH_REL_TOL))
        covered = seen & pmaps[0].valid[row, col]
        n_new += int((~covered).sum())
        n_hidden += int((inside & ~seen).sum())
        n_outside += int((~inside).sum())
    base = pmaps[0].count
    return {
        "points_new_vs_camera0": n_new,
        "points_hidden_from_camera0": n_hidden,
        "points_outside_camera0_view": n_outside,
        "coverage_gain": float(n_new / base) if base else None,
    }


@dataclass(frozen=True)
class TrueSurface:
    """The true surface the projector lights and at least one camera sees, one sample per projector pixel.

    Every surface point the projector lights lies on one projector ray, so the projector's
    pixels parameterise the lit surface evenly whatever the cameras' views: a sample is the
    true point (and normal) of the projector pixel nearest to where a camera's ray meets the
    surface, taken from the first camera that sees it.

    Attributes
    ----------
    points_mm : (S, 3) float64
        World-frame sample points (mm).
    normals : (S, 3) float64
        Unit surface normals at the samples.
    seen_by : (S, n_cameras) bool
        Which cameras see (and the projector lights) each sample.
    """

    points_mm: np.ndarray
    normals: np.ndarray
    seen_by: np.ndarray

    @property
    def count(self) -> int:
        return int(self.points_mm.shape[0])

    def covered(self, points_mm: np.ndarray, radius_mm: float = COVERAGE_RADIUS_MM) -> np.ndarray:
        """``(S,)`` bool: samples with a point of ``points_mm`` (N, 3) within ``radius_mm``."""
        from scipy.spatial import cKDTree

        pts = np.asarray(points_mm, np.float64).reshape(-1, 3)
        if not pts.shape[0] or not self.count:
            return np.zeros(self.count, bool)
        dist, _ = cKDTree(pts).query(self.points_mm, distance_upper_bound=check_positive(radius_mm, "radius_mm"))
        return np.isfinite(dist)

    def errors(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(nearest sample index (N,), distance to its tangent plane (N,) mm)`` of each point: its error to the surface."""
        from scipy.spatial import cKDTree

        pts = np.asarray(points_mm, np.float64).reshape(-1, 3)
        if not pts.shape[0]:
            return np.zeros(0, np.int64), np.zeros(0)
        _, idx = cKDTree(self.points_mm).query(pts)
        dist = np.abs(np.einsum("ij,ij->i", pts - self.points_mm[idx], self.normals[idx]))
        return idx.astype(np.int64), dist


def true_visible_surface(
    truths: Sequence[Any], projector_size: ImageSize, *, objects: Sequence[int] | None = None
) -> TrueSurface:
    """The :class:`TrueSurface` of a virtual scan from its cameras' ground truths.

    Parameters
    ----------
    truths : sequence of GroundTruth
        One per camera (:meth:`~lightscan.sim.default_rig.VirtualRig.truth`).
    projector_size : ImageSize
    objects : sequence of int, optional
        Indices of the scene objects that count (default: all), e.g. the part without the table.

    Raises
    ------
    InputError
        No truths.
    """
    if not truths:
        raise InputError("truths: expected one ground truth per camera, got none")
    w, h = projector_size.width, projector_size.height
    keys, points, normals, owner = [], [], [], []
    for i, tr in enumerate(truths):
        sel = tr.lit & np.isfinite(tr.u_proj) & np.isfinite(tr.v_proj)
        if objects is not None:
            sel &= np.isin(tr.object_index, np.asarray(list(objects), np.int64))
        col = np.rint(tr.u_proj[sel]).astype(np.int64)
        row = np.rint(tr.v_proj[sel]).astype(np.int64)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        keys.append((row * w + col)[inside])
        points.append(tr.points_mm[sel][inside])
        normals.append(tr.normals[sel][inside])
        owner.append(np.full(int(inside.sum()), i))
    all_keys = np.concatenate(keys)
    unique, first = np.unique(all_keys, return_index=True)
    seen_by = np.zeros((unique.size, len(truths)), bool)
    for i, k in enumerate(keys):
        seen_by[np.searchsorted(unique, np.unique(k)), i] = True
    return TrueSurface(np.concatenate(points)[first], np.concatenate(normals)[first], seen_by)
