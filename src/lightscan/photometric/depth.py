"""The improved two-colour depth: calibrated slopes, masks, anchored least squares, one pass.

Differences from the published algorithm (:mod:`lightscan.photometric.thesis`):

===========================  ===============================================================
published                    here
===========================  ===============================================================
slope = ratio - row mean,    slope = the calibrated curve of ``q = (b - r) / (b + r)``
linear                       (:class:`~lightscan.photometric.calibrate.SlopeCurve`), exact
                             for the rig's geometry, cross-talk and ambient light
flat level estimated per     the reference level is where the surface is known to be: the
row from the ratio values    border columns of every row (anchors), not a statistic of the
                             row that a large object drags away
slopes under ``tau1``        every slope counts (no dead band: small slopes add up)
dropped
sum from the first slope,    least squares ``z' = p`` with the anchors at 0 (offset and
two directions averaged      drift removed, :func:`lightscan.photometric.integrate.integrate_rows`)
paint and glare integrated   masked (:mod:`lightscan.photometric.masks`): their slope is
as slopes                    taken as 0, the height carried across
===========================  ===============================================================

:func:`measure_height` runs it as one compiled pass per row after OpenCV's 5x5 Gaussian
on the frame; :func:`measure_height_numpy` is the NumPy reference it is tested against
(same heights within float32 rounding).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numba import njit

from lightscan._core.errors import InputError, ShapeError
from lightscan.photometric.calibrate import LedCalibration, brightness_excess
from lightscan.photometric.integrate import integrate_rows_numpy
from lightscan.photometric.masks import specular_mask

__all__ = ["DEFAULT_BORDER_PX", "HeightResult", "measure_height", "measure_height_numpy"]

#: Width (px) of the reference-level anchors at each end of a row.
DEFAULT_BORDER_PX = 8
#: Gaussian filter on the frame (px), as the published 5x5.
KERNEL_PX = 5
#: Samples of the slope look-up table over q in [-1, 1].
LUT_SIZE = 257
#: A pixel whose q is beyond this fraction of its band's calibrated extreme is in a cast
#: shadow of one array (the other array alone lights it).
SHADOW_FRACTION = 0.97
#: Growth (px, along the row) of the paint pixels: the filter blends a mark's edge.
PAINT_GROW_PX = 3
#: Dilation (px) of the saturated pixels.
SPECULAR_GROW_PX = 3
_MIN_DN = 1.0


@dataclass(frozen=True)
class HeightResult:
    """A measured height map.

    ==============  ======  ===============================================
    field           unit    meaning
    ==============  ======  ===============================================
    height_mm       mm      height above the reference level, float32
    paint           bool    pixels masked as paint (slope taken as 0)
    specular        bool    pixels masked as glare (slope taken as 0)
    ==============  ======  ===============================================
    """

    height_mm: np.ndarray
    paint: np.ndarray
    specular: np.ndarray

    def __post_init__(self) -> None:
        shape = np.asarray(self.height_mm).shape
        for name in ("paint", "specular"):
            if np.asarray(getattr(self, name)).shape != shape:
                raise ShapeError(
                    f"HeightResult.{name}: expected shape {shape}, got {np.asarray(getattr(self, name)).shape}"
                )

    @property
    def valid(self) -> np.ndarray:
        """Pixels whose height comes from their own slope (not masked)."""
        return ~(self.paint | self.specular)


def _check(frame: np.ndarray, calibration: LedCalibration) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"frame: expected an RGB frame of shape (H, W, 3), got {arr.shape}")
    if arr.shape[:2] != calibration.shape:
        raise ShapeError(f"frame: expected the calibration's size {calibration.shape}, got {arr.shape[:2]}")
    if arr.dtype != np.uint8:
        raise InputError(f"frame: expected 8-bit levels (uint8), got dtype {arr.dtype}")
    return arr


def _border(border_px: int, width: int) -> int:
    if isinstance(border_px, bool) or not isinstance(border_px, (int, np.integer)) or not 1 <= border_px <= width // 2:
        raise InputError(f"border_px: expected an integer in [1, {width // 2}], got {border_px!r}")
    return int(border_px)


class _Tables(NamedTuple):
    """What the kernel reads, built once per calibration (see :func:`_tables`)."""

    norm_red: np.ndarray  # (H, W) float32
    norm_blue: np.ndarray  # (H, W) float32
    lut: np.ndarray  # (n_bins, n_z, n_q) float32 slope table
    bright_lut: np.ndarray  # (n_bins, n_z, n_q) float32 brightness of the plates
    paint_factor: float  # brightness above expected * this is paint
    inv_level: float  # 1 / (2 * the empty surface's level)
    col_k0: np.ndarray  # (W,) int64 lower band of each column
    col_w: np.ndarray  # (W,) float32 weight of the next band
    q_lo: np.ndarray  # (W,) float32: q at or below is the blue array's shadow
    q_hi: np.ndarray  # (W,) float32: q at or above is the red array's shadow
    z0_mm: float  # height of the table's first layer
    dz_mm: float  # spacing of its layers
    pixel_mm: float
    blue_left: bool


@njit(cache=True, error_model="numpy")
def _lookup(t: _Tables, lut: np.ndarray, q: float, j: int, z: float) -> float:
    """Trilinear look-up of a (band, height, q) table at column ``j``."""
    n_b, n_z, n_q = lut.shape
    fq = (q + 1.0) * 0.5 * (n_q - 1)
    iq = min(max(int(fq), 0), n_q - 2)
    fq = min(max(fq - iq, 0.0), 1.0)
    fz = (z - t.z0_mm) / t.dz_mm
    iz = min(max(int(np.floor(fz)), 0), max(n_z - 2, 0))
    fz = min(max(fz - iz, 0.0), 1.0) if n_z > 1 else 0.0
    iz1 = min(iz + 1, n_z - 1)
    k0 = t.col_k0[j]
    k1 = min(k0 + 1, n_b - 1)
    wu = t.col_w[j]
    a0 = lut[k0, iz, iq] + fq * (lut[k0, iz, iq + 1] - lut[k0, iz, iq])
    c0 = lut[k0, iz1, iq] + fq * (lut[k0, iz1, iq + 1] - lut[k0, iz1, iq])
    a1 = lut[k1, iz, iq] + fq * (lut[k1, iz, iq + 1] - lut[k1, iz, iq])
    c1 = lut[k1, iz1, iq] + fq * (lut[k1, iz1, iq + 1] - lut[k1, iz1, iq])
    s0 = a0 + fz * (c0 - a0)
    s1 = a1 + fz * (c1 - a1)
    return s0 + wu * (s1 - s0)


@njit(cache=True, error_model="numpy")
def _place_run(steps: np.ndarray, start: int, end: int, at_start: bool, total: float) -> None:
    """Put a shadow run's height change at the edge that casts it (the run's end toward its array)."""
    if at_start:
        steps[max(start - 1, 0)] += total
    else:
        steps[end] += total


@njit(cache=True, error_model="numpy")
def _row_steps(
    blurred: np.ndarray,
    specular: np.ndarray,
    t: _Tables,
    i: int,
    grow_px: int,
    q_row: np.ndarray,
    steps: np.ndarray,
    masked_row: np.ndarray,
    paint_row: np.ndarray,
) -> None:
    """Height steps (mm) from pixel j to j + 1 of row ``i``, shadow runs moved to their edge.

    Pass 1: ``q`` and the paint test (brightness above what any slope of that ``q``
    gives), grown by ``grow_px`` along the row. Pass 2: the slopes, the shadow runs.
    """
    w = steps.shape[0]
    for j in range(w):
        r = max(float(blurred[i, j, 0]), 1.0) * t.norm_red[i, j]
        b = max(float(blurred[i, j, 2]), 1.0) * t.norm_blue[i, j]
        q = (b - r) / (b + r)
        q_row[j] = q
        expected = _lookup(t, t.bright_lut, q, j, 0.0)
        masked_row[j] = (r + b) * t.inv_level > expected * t.paint_factor
    for j in range(w):
        hit = False
        for k in range(max(j - grow_px, 0), min(j + grow_px + 1, w)):
            if masked_row[k]:
                hit = True
                break
        paint_row[j] = hit
    for j in range(w):
        masked_row[j] = paint_row[j] or specular[i, j]
    run_start = -1
    run_kind = 0  # -1: q at the red-only extreme (the blue array's shadow), +1: the blue-only one
    run_sum = 0.0
    z = 0.0  # running height from the row's start (the reference level), for the curve's height
    for j in range(w):
        step = 0.0
        kind = 0
        if not masked_row[j]:
            q = q_row[j]
            step = _lookup(t, t.lut, q, j, z) * t.pixel_mm
            if q <= t.q_lo[j]:
                kind = -1
            elif q >= t.q_hi[j]:
                kind = 1
        z += step
        if kind != run_kind:
            if run_kind != 0:
                _place_run(steps, run_start, j - 1, (run_kind < 0) == t.blue_left, run_sum)
            run_kind = kind
            run_start = j
            run_sum = 0.0
        if kind != 0:
            run_sum += step
            steps[j] = 0.0
        else:
            steps[j] = step
    if run_kind != 0:
        _place_run(steps, run_start, w - 1, (run_kind < 0) == t.blue_left, run_sum)


@njit(cache=True, error_model="numpy")
def _anchored_cumsum(steps: np.ndarray, masked: np.ndarray, border_px: int, out: np.ndarray) -> None:
    """``out[j] = sum_{k<j} steps[k]`` minus the line that best zeroes the unmasked border pixels."""
    w = steps.shape[0]
    acc = 0.0
    n = 0.0
    sx = 0.0
    sz = 0.0
    sxx = 0.0
    sxz = 0.0
    for j in range(w):
        out[j] = acc
        if not masked[j] and (j < border_px or j >= w - border_px):
            x = float(j)
            n += 1.0
            sx += x
            sz += acc
            sxx += x * x
            sxz += x * acc
        acc += steps[j]
    a = 0.0
    c = 0.0
    if n > 0.0:
        den = n * sxx - sx * sx
        if den > 1e-9 * n * n * w * w:
            c = (n * sxz - sx * sz) / den
            a = (sz - c * sx) / n
        else:
            a = sz / n
    for j in range(w):
        out[j] = out[j] - (a + c * j)


@njit(cache=True, error_model="numpy")
def _height_kernel(
    blurred: np.ndarray,
    specular: np.ndarray,
    t: _Tables,
    border_px: int,
    grow_px: int,
    height: np.ndarray,
    paint: np.ndarray,
) -> None:
    h, w = specular.shape
    steps = np.empty(w, dtype=np.float64)
    q_row = np.empty(w, dtype=np.float64)
    masked = np.empty(w, dtype=np.bool_)
    for i in range(h):
        _row_steps(blurred, specular, t, i, grow_px, q_row, steps, masked, paint[i])
        _anchored_cumsum(steps, masked, border_px, height[i])


def _uniform_heights(curve_heights: np.ndarray, lut: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Resample the table's height layers on a uniform grid (the kernel indexes it directly)."""
    z = np.asarray(curve_heights, dtype=np.float64)
    if z.size == 1:
        return lut, float(z[0]), 1.0
    dz = float(np.min(np.diff(z)))
    grid = np.arange(z[0], z[-1] + 0.5 * dz, dz)
    idx = np.interp(grid, z, np.arange(z.size))
    i0 = np.minimum(np.floor(idx).astype(int), z.size - 2)
    f = (idx - i0)[None, :, None].astype(np.float32)
    out = lut[:, i0] * (1 - f) + lut[:, i0 + 1] * f
    return np.ascontiguousarray(out, dtype=np.float32), float(z[0]), dz


def _tables(calibration: LedCalibration) -> _Tables:
    """The kernel's look-up tables for a calibration, built once and cached in its ``meta``."""
    cached = calibration.meta.get("_tables")
    if isinstance(cached, _Tables):
        return cached
    curve = calibration.curve
    w = calibration.shape[1]
    k0, wt = curve.column_weights(w)
    lut, z0, dz = _uniform_heights(np.asarray(curve.heights_mm), curve.table(LUT_SIZE))
    bright, _, _ = _uniform_heights(np.asarray(curve.heights_mm), curve.table(LUT_SIZE, of="brightness"))
    lo, hi = curve.limits()
    ref = int(np.argmin(np.abs(np.asarray(curve.heights_mm))))
    lo, hi = lo[:, ref], hi[:, ref]
    k1 = np.minimum(k0 + 1, curve.n_bins - 1)
    q_lo = ((1 - wt) * lo[k0] + wt * lo[k1]) * SHADOW_FRACTION
    q_hi = ((1 - wt) * hi[k0] + wt * hi[k1]) * SHADOW_FRACTION
    tables = _Tables(
        norm_red=np.ascontiguousarray(calibration.normalization.red, dtype=np.float32),
        norm_blue=np.ascontiguousarray(calibration.normalization.blue, dtype=np.float32),
        lut=lut,
        bright_lut=bright,
        paint_factor=float(np.exp(calibration.paint_log_tolerance)),
        inv_level=1.0 / (2.0 * float(calibration.normalization.level_dn)),
        col_k0=np.ascontiguousarray(k0),
        col_w=np.ascontiguousarray(wt),
        q_lo=np.ascontiguousarray(q_lo, dtype=np.float32),
        q_hi=np.ascontiguousarray(q_hi, dtype=np.float32),
        z0_mm=z0,
        dz_mm=dz,
        pixel_mm=float(calibration.pixel_mm),
        blue_left=calibration.blue_side == "left",
    )
    calibration.meta["_tables"] = tables
    return tables


def measure_height(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """Height map of one frame (the fast path: OpenCV filter + one compiled pass).

    Parameters
    ----------
    frame : ndarray, uint8 (H, W, 3)
        RGB frame (R, G, B) with both arrays on, the calibration's size.
    calibration : LedCalibration
        From :meth:`LedCalibration.from_frames` or :func:`load_calibration`.
    border_px : int
        Width (px) of the reference-level anchors at both ends of every row: the
        frame must show the reference surface there (the road beside an object).

    Returns
    -------
    HeightResult

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) of the calibration's size.
    InputError
        If the frame is not uint8 or ``border_px`` is out of range.

    Examples
    --------
    >>> from lightscan.photometric.virtual import virtual_calibration, virtual_frame
    >>> from lightscan.sim.led_rig import LedRig
    >>> rig = LedRig.preset("800x600")
    >>> cal = virtual_calibration(rig)
    >>> res = measure_height(virtual_frame(rig, "flat"), cal)
    >>> bool(abs(float(res.height_mm.mean())) < 1.0)
    True
    """
    arr = _check(frame, calibration)
    bpx = _border(border_px, arr.shape[1])
    blurred = cv2.GaussianBlur(arr, (KERNEL_PX, KERNEL_PX), 0)
    spec = specular_mask(arr, calibration.saturation_dn, SPECULAR_GROW_PX)
    height = np.empty(arr.shape[:2], dtype=np.float32)
    paint = np.empty(arr.shape[:2], dtype=np.bool_)
    _height_kernel(blurred, spec, _tables(calibration), bpx, PAINT_GROW_PX, height, paint)
    return HeightResult(height_mm=height, paint=paint, specular=spec)


def measure_height_numpy(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """NumPy reference of :func:`measure_height`: the same steps, column by column over all rows.

    The slope of a pixel depends on the height reached so far along its row (the curve's
    height dependence), so the walk along the row is sequential; here it runs over the
    columns with each step vectorised over the rows.
    """
    arr = _check(frame, calibration)
    bpx = _border(border_px, arr.shape[1])
    h, w = arr.shape[:2]
    blurred = cv2.GaussianBlur(arr, (KERNEL_PX, KERNEL_PX), 0).astype(np.float64)
    spec = specular_mask(arr, calibration.saturation_dn, SPECULAR_GROW_PX)
    excess = brightness_excess(np.maximum(blurred, _MIN_DN), calibration.normalization, calibration.curve)
    paint = cv2.dilate(
        (excess > calibration.paint_log_tolerance).astype(np.uint8), np.ones((1, 2 * PAINT_GROW_PX + 1), np.uint8)
    ).astype(bool)
    masked = paint | spec
    r = np.maximum(blurred[..., 0], _MIN_DN) * calibration.normalization.red
    b = np.maximum(blurred[..., 2], _MIN_DN) * calibration.normalization.blue
    q = (b - r) / (b + r)
    t = _tables(calibration)
    lo, hi = t.q_lo.astype(np.float64), t.q_hi.astype(np.float64)
    steps = np.zeros((h, w))
    kind = np.zeros((h, w), dtype=np.int8)
    z = np.zeros(h)
    for j in range(w):
        s_j = calibration.curve(q[:, j], np.full(h, j), z, w) * calibration.pixel_mm
        s_j[masked[:, j]] = 0.0
        steps[:, j] = s_j
        z += s_j
        kind[:, j] = np.where(masked[:, j], 0, np.where(q[:, j] <= lo[j], -1, np.where(q[:, j] >= hi[j], 1, 0)))
    blue_left = calibration.blue_side == "left"
    for i in range(h):
        k = kind[i]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], k, [0]])) != 0)
        row = steps[i]
        for start, stop in itertools.pairwise(edges):
            if k[start] == 0:
                continue
            total = row[start:stop].sum()
            row[start:stop] = 0.0
            if (k[start] < 0) == blue_left:
                row[max(start - 1, 0)] += total
            else:
                row[stop - 1] += total
    anchors = np.zeros((h, w), dtype=bool)
    anchors[:, :bpx] = True
    anchors[:, w - bpx :] = True
    anchors &= ~masked
    height = integrate_rows_numpy((steps / calibration.pixel_mm).astype(np.float32), calibration.pixel_mm, anchors)
    return HeightResult(height_mm=height, paint=paint, specular=spec)
