"""Slope fields to height maps.

Two-colour lighting from the left and the right measures the slope along the rows,
``p = dz/du``, and nothing about ``dz/dv``. The height of each row is therefore known up
to a constant, which the reference level fixes: pixels known to lie on the reference
surface (the flat road at the frame's borders, "anchors") are constraints.

================================  ===================================================
function                          what it solves
================================  ===================================================
:func:`integrate_rows`            per row, least squares ``z' = p`` with the row's
                                  anchors at height 0: the cumulative sum of the
                                  slopes, minus the straight line (offset + drift)
                                  that best zeroes the anchors (compiled, one pass)
:func:`integrate_rows_numpy`      the same in NumPy (the reference for the kernel)
:func:`frankot_chellappa`         the 2-D least-squares surface of a full gradient
                                  field ``(p, q)`` in the Fourier domain (periodic
                                  boundary), for fields where both slopes are known
================================  ===================================================

Compared with summing from one flat start (the published eq. 3.9), the anchored
least squares spreads the accumulated slope error over the whole row instead of
leaving it all at the far end, which removes the streaks a one-sided sum leaves
behind noisy rows.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

__all__ = ["anchor_line", "border_anchors", "frankot_chellappa", "integrate_rows", "integrate_rows_numpy"]


def border_anchors(shape: tuple[int, int], border_px: int) -> np.ndarray:
    """Anchor mask of the ``border_px`` first and last columns of every row.

    Raises
    ------
    InputError
        If ``border_px`` is not in ``[1, width // 2]``.
    """
    h, w = shape
    if isinstance(border_px, bool) or not isinstance(border_px, (int, np.integer)) or not 1 <= border_px <= w // 2:
        raise InputError(f"border_px: expected an integer in [1, {w // 2}], got {border_px!r}")
    mask = np.zeros((h, w), dtype=bool)
    mask[:, :border_px] = True
    mask[:, w - border_px :] = True
    return mask


def _check(slope: np.ndarray, anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(slope)
    a = np.asarray(anchors)
    if p.ndim != 2:
        raise ShapeError(f"slope: expected shape (H, W), got {p.shape}")
    if a.shape != p.shape:
        raise ShapeError(f"anchors: expected shape {p.shape}, got {a.shape}")
    if a.dtype != np.bool_:
        raise InputError(f"anchors: expected a boolean mask, got dtype {a.dtype}")
    return np.ascontiguousarray(p, dtype=np.float32), np.ascontiguousarray(a)


@njit(cache=True, error_model="numpy")
def anchor_line(n: float, sx: float, sz: float, sxx: float, sxz: float, w: int) -> tuple[float, float]:
    """Least-squares line ``z = a + b x`` from the sums over ``n`` anchor points (``sx``, ``sz``, ``sxx``, ``sxz``).

    A constant (``b = 0``) when the anchors span too little of the ``w``-pixel row to fix a slope;
    ``(0, 0)`` without anchors.
    """
    a = 0.0
    b = 0.0
    if n > 0.0:
        den = n * sxx - sx * sx
        if den > 1e-9 * n * n * w * w:
            b = (n * sxz - sx * sz) / den
            a = (sz - b * sx) / n
        else:
            a = sz / n
    return a, b


@njit(cache=True, error_model="numpy")
def _integrate_rows_kernel(slope: np.ndarray, anchors: np.ndarray, pixel_mm: float, out: np.ndarray) -> None:
    h, w = slope.shape
    for i in range(h):
        # z_j = sum_{k<j} p_k * px (trapezoid-free left sum: the step between j-1 and j).
        acc = 0.0
        n = 0.0
        sx = 0.0
        sz = 0.0
        sxx = 0.0
        sxz = 0.0
        for j in range(w):
            out[i, j] = acc
            if anchors[i, j]:
                x = float(j)
                n += 1.0
                sx += x
                sz += acc
                sxx += x * x
                sxz += x * acc
            acc += slope[i, j] * pixel_mm
        a, b = anchor_line(n, sx, sz, sxx, sxz, w)
        for j in range(w):
            out[i, j] = out[i, j] - (a + b * j)


def integrate_rows(slope: np.ndarray, pixel_mm: float, anchors: np.ndarray) -> np.ndarray:
    """Heights from row slopes with the anchors held at the reference level.

    Parameters
    ----------
    slope : ndarray, (H, W)
        ``dz/du`` (mm per mm) between each pixel and the next along the row.
    pixel_mm : float
        Pixel footprint on the reference plane (mm/px).
    anchors : ndarray of bool, (H, W)
        Pixels on the reference surface. A row with anchors spread over it gets
        offset and drift removed; with anchors in one place only its offset; a row
        without anchors keeps its first pixel at 0.

    Returns
    -------
    ndarray, float32 (H, W)
        Height (mm) above the reference level.

    Raises
    ------
    ShapeError
        If the maps are not (H, W) of one shape.
    InputError
        If ``pixel_mm`` is not positive or ``anchors`` is not boolean.
    """
    px = check_positive(pixel_mm, "pixel_mm")
    p, a = _check(slope, anchors)
    out = np.empty(p.shape, dtype=np.float32)
    _integrate_rows_kernel(p, a, px, out)
    return out


def integrate_rows_numpy(slope: np.ndarray, pixel_mm: float, anchors: np.ndarray) -> np.ndarray:
    """NumPy reference of :func:`integrate_rows` (same result within float32 rounding)."""
    px = check_positive(pixel_mm, "pixel_mm")
    p, a = _check(slope, anchors)
    h, w = p.shape
    z = np.zeros((h, w), dtype=np.float64)
    z[:, 1:] = np.cumsum(p[:, :-1].astype(np.float64) * px, axis=1)
    x = np.arange(w, dtype=np.float64)
    for i in range(h):
        sel = a[i]
        n = int(sel.sum())
        if n == 0:
            continue
        xs, zs = x[sel], z[i, sel]
        if n >= 2 and np.ptp(xs) > 0:
            b, c = np.polyfit(xs, zs, 1)
            z[i] -= c + b * x
        else:
            z[i] -= zs.mean()
    return z.astype(np.float32)


def frankot_chellappa(p: np.ndarray, q: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Least-squares surface of a gradient field in the Fourier domain.

    Parameters
    ----------
    p, q : ndarray, (H, W)
        ``dz/du`` and ``dz/dv`` (mm per mm).
    pixel_mm : float
        Pixel footprint (mm/px).

    Returns
    -------
    ndarray, float64 (H, W)
        Height (mm) with zero mean (the constant is not determined by slopes).

    Raises
    ------
    ShapeError
        If ``p`` and ``q`` are not (H, W) of one shape.

    References
    ----------
    R. T. Frankot and R. Chellappa, "A method for enforcing integrability in shape
    from shading algorithms", IEEE PAMI 10(4), 1988.
    """
    px = check_positive(pixel_mm, "pixel_mm")
    pp = np.asarray(p, dtype=np.float64)
    qq = np.asarray(q, dtype=np.float64)
    if pp.ndim != 2 or pp.shape != qq.shape:
        raise ShapeError(f"p, q: expected two (H, W) maps of one shape, got {pp.shape} and {qq.shape}")
    h, w = pp.shape
    wu = 2 * np.pi * np.fft.fftfreq(w)[None, :]
    wv = 2 * np.pi * np.fft.fftfreq(h)[:, None]
    fp = np.fft.fft2(pp)
    fq = np.fft.fft2(qq)
    den = wu**2 + wv**2
    den[0, 0] = 1.0
    fz = (-1j * wu * fp - 1j * wv * fq) / den
    fz[0, 0] = 0.0
    return np.real(np.fft.ifft2(fz)) * px
