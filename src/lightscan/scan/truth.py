"""Scans against the virtual rig's ground truth: errors of one camera, of the fused cloud, and coverage gained."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel

__all__ = ["VISIBILITY_DEPTH_REL_TOL", "coverage_stats", "fused_truth_stats", "truth_errors", "truth_stats"]

#: A true surface point counts as seen by camera 0 when its depth there is within this fraction of
#: the depth camera 0's ray hits first (1 % = 5 mm at 500 mm: far above the depth change across one
#: pixel on all but grazing surfaces, far below the depth steps at occluding edges).
VISIBILITY_DEPTH_REL_TOL = 0.01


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
