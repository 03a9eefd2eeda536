"""The two-colour LED depth algorithm as published, step by step.

One RGB camera looks straight down; a blue LED array lights the surface from one side
and a red one from the other. A slope facing an array reflects more of its colour, so
the red/blue ratio of a pixel tells the slope along the image rows, and summing slopes
along each row gives the height. The steps and their equations:

====================  ==========================================================
step                  what it does
====================  ==========================================================
normalization         ``I1 = I_R * I_rn``, ``I2 = I_B * I_bn`` with the matrices
                      ``I_rn``, ``I_bn`` taken from a frame of the empty surface
                      (eq. 3.1-3.2): the flat surface gets ratio 1 everywhere
ratio maps            ``I2 / I1`` (blue/red) and ``I1 / I2`` (red/blue)
smoothing             a 5x5 Gaussian filter on each ratio map
flat level per row    mean of the row, then the mean of the values within
                      ``tau1 = 0.1`` of it, then the mean of the values within
                      ``l = 0.6`` of that (eq. 3.3-3.6)
spotted slopes        pixels whose ratio differs from the row's flat level by more
                      than ``tau1``; the others count as flat (slope 0)
integration           ``z_i = sum_{k=a}^{i-1} z_k`` with ``z_k = slope_k * pixel size``
                      from the first slope ``a`` of the row (eq. 3.9-3.10), once from
                      the blue side with the blue/red map and once from the red side
                      with the red/blue map
combination           the mean of the two directions
====================  ==========================================================

The slope of a pixel is its ratio's difference from the row's flat level times
``slope_gain`` (slope per unit of ratio: the "analogy of colour ratio and slope" that a
calibration supplies, see :func:`lightscan.photometric.calibrate.fit_slope_gain`). The
pixel size at the reference plane follows eq. 3.7-3.8 (:func:`pixel_size_mm`).

This module is the readable reference: one Python loop over the rows with NumPy inside,
as the algorithm is written. :mod:`lightscan.photometric.depth` is the fast, improved path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_choice, check_positive

__all__ = [
    "ROWWISE_L",
    "ROWWISE_TAU1",
    "Normalization",
    "RowwiseParams",
    "RowwiseResult",
    "flat_level",
    "integrate_row_from_start",
    "normalization_from_frame",
    "pixel_size_mm",
    "rowwise_height",
]

#: First threshold of the flat-level search (ratio units), eq. 3.3.
ROWWISE_TAU1 = 0.1
#: Second threshold of the flat-level search (ratio units), eq. 3.5.
ROWWISE_L = 0.6
#: Side length of the Gaussian filter on the ratio maps (px).
ROWWISE_KERNEL_PX = 5
#: Smallest channel value used as a divisor (DN): keeps black pixels finite.
_MIN_DN = 1.0

Side = Literal["left", "right"]


def pixel_size_mm(distance_mm: float, focal_mm: float, sensor_width_mm: float, image_width_px: int) -> float:
    """Size of one pixel on the reference plane (eq. 3.7-3.8).

    Parameters
    ----------
    distance_mm : float
        Distance from the camera to the reference plane (mm).
    focal_mm : float
        Focal length of the lens (mm).
    sensor_width_mm : float
        Width of the sensor's active area (mm).
    image_width_px : int
        Width of the image (px).

    Returns
    -------
    float
        Footprint of one pixel on the plane (mm/px): ``distance * sensor_width / (focal * width)``.

    Raises
    ------
    InputError
        If a value is not a positive number.
    """
    d = check_positive(distance_mm, "distance_mm")
    f = check_positive(focal_mm, "focal_mm")
    s = check_positive(sensor_width_mm, "sensor_width_mm")
    w = check_positive(image_width_px, "image_width_px")
    return d * s / (f * w)


@dataclass(frozen=True)
class RowwiseParams:
    """Parameters of the published algorithm.

    ==============  ========  =====================================================
    field           unit      meaning
    ==============  ========  =====================================================
    pixel_mm        mm/px     footprint of a pixel on the reference plane
    blue_side       --        image side of the blue array ("left" = column 0)
    tau1            ratio     flat-level band and slope threshold (0.1)
    l               ratio     second flat-level band (0.6)
    slope_gain      1/ratio   slope (dz/dx) per unit of ratio difference
    kernel_px       px        Gaussian filter size (5)
    ==============  ========  =====================================================
    """

    pixel_mm: float
    blue_side: Side = "left"
    tau1: float = ROWWISE_TAU1
    l: float = ROWWISE_L  # noqa: E741 (the published symbol)
    slope_gain: float = 1.0
    kernel_px: int = ROWWISE_KERNEL_PX

    def __post_init__(self) -> None:
        check_positive(self.pixel_mm, "pixel_mm")
        check_choice(self.blue_side, ("left", "right"), "blue_side")
        check_positive(self.tau1, "tau1")
        check_positive(self.l, "l")
        check_positive(self.slope_gain, "slope_gain")
        if isinstance(self.kernel_px, bool) or not isinstance(self.kernel_px, int) or self.kernel_px < 1:
            raise InputError(f"kernel_px: expected an odd positive integer, got {self.kernel_px!r}")
        if self.kernel_px % 2 == 0:
            raise InputError(f"kernel_px: expected an odd positive integer, got {self.kernel_px!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "pixel_mm": self.pixel_mm,
            "blue_side": self.blue_side,
            "tau1": self.tau1,
            "l": self.l,
            "slope_gain": self.slope_gain,
            "kernel_px": self.kernel_px,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RowwiseParams:
        try:
            return cls(
                pixel_mm=float(data["pixel_mm"]),
                blue_side=data.get("blue_side", "left"),
                tau1=float(data.get("tau1", ROWWISE_TAU1)),
                l=float(data.get("l", ROWWISE_L)),
                slope_gain=float(data.get("slope_gain", 1.0)),
                kernel_px=int(data.get("kernel_px", ROWWISE_KERNEL_PX)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"RowwiseParams: expected a mapping with at least 'pixel_mm', got {data!r}") from exc


@dataclass(frozen=True)
class Normalization:
    """Normalization matrices ``I_rn`` and ``I_bn`` (eq. 3.1-3.2), float32 (H, W).

    Multiplying a frame's red channel by ``red`` and its blue channel by ``blue`` makes
    the empty surface uniform and equal in both colours (ratio 1), at ``level_dn``.
    """

    red: np.ndarray
    blue: np.ndarray
    level_dn: float = 1.0

    def __post_init__(self) -> None:
        r = np.asarray(self.red)
        b = np.asarray(self.blue)
        if r.ndim != 2 or r.shape != b.shape:
            raise ShapeError(f"Normalization: expected two (H, W) maps of one shape, got {r.shape} and {b.shape}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(b))):
            raise InputError("Normalization: expected finite factors, got NaN or inf")

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.red.shape[0]), int(self.red.shape[1]))


def _check_frame(frame: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"{name}: expected an RGB frame of shape (H, W, 3), got {arr.shape}")
    return arr


def normalization_from_frame(empty_frame: np.ndarray, *, smooth_px: float = 0.0) -> Normalization:
    """Normalization matrices from a frame of the empty surface (eq. 3.1-3.2).

    Parameters
    ----------
    empty_frame : ndarray, (H, W, 3)
        RGB frame (any dtype, channel order R, G, B) of the empty reference surface
        with both arrays on.
    smooth_px : float
        Standard deviation (px) of a Gaussian applied to the frame first; 0 (the
        published form) keeps the empty surface's own texture in the matrices, a few
        mm keeps only the light's distribution.

    Returns
    -------
    Normalization
        ``I_rn = m / R0`` and ``I_bn = m / B0`` with ``m`` the mean of both channels.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3).
    InputError
        If the red or the blue channel is black everywhere.
    """
    raw = _check_frame(empty_frame, "empty_frame").astype(np.float32)
    sigma = check_positive(smooth_px, "smooth_px", allow_zero=True)
    arr = cv2.GaussianBlur(raw, (0, 0), sigma, borderType=cv2.BORDER_REFLECT) if sigma > 0 else raw
    r0 = np.maximum(arr[..., 0], _MIN_DN)
    b0 = np.maximum(arr[..., 2], _MIN_DN)
    if float(arr[..., 0].max()) <= 0 or float(arr[..., 2].max()) <= 0:
        raise InputError("empty_frame: expected light in both the red and the blue channel, got a black channel")
    m = 0.5 * (float(r0.mean()) + float(b0.mean()))
    return Normalization(red=(m / r0).astype(np.float32), blue=(m / b0).astype(np.float32), level_dn=m)


def flat_level(row: np.ndarray, tau1: float = ROWWISE_TAU1, l: float = ROWWISE_L) -> float:  # noqa: E741
    """The flat level of one row of a ratio map (eq. 3.3-3.6).

    Parameters
    ----------
    row : ndarray, (W,)
        Ratio values of one row.
    tau1, l : float
        The two bands (ratio units).

    Returns
    -------
    float
        ``FinalMean``; an empty band falls back to the previous mean.
    """
    lam = np.asarray(row, dtype=np.float64)
    mean = float(lam.mean())
    temp = lam[(lam > mean - tau1) & (lam < mean + tau1)]
    temp_mean = float(temp.mean()) if temp.size else mean
    final = lam[(lam > temp_mean - l) & (lam < temp_mean + l)]
    return float(final.mean()) if final.size else temp_mean


def integrate_row_from_start(slope_mm: np.ndarray) -> np.ndarray:
    """Eq. 3.9 on one row: ``z_i = sum_{k=a}^{i-1} z_k`` from the first non-zero step ``a``.

    Parameters
    ----------
    slope_mm : ndarray, (W,)
        Height steps ``z_k`` (mm) in the direction of integration; zero where flat.

    Returns
    -------
    ndarray, (W,)
        Height (mm); zero up to and including the first slope pixel.
    """
    steps = np.asarray(slope_mm, dtype=np.float64)
    z = np.zeros_like(steps)
    z[1:] = np.cumsum(steps[:-1])  # zero before a: the steps there are zero
    return z


@dataclass(frozen=True)
class RowwiseResult:
    """What the published algorithm produces for one frame (all (H, W)).

    ==============  ======  =====================================================
    field           unit    meaning
    ==============  ======  =====================================================
    height_mm       mm      combined height (mean of both directions)
    height_blue_mm  mm      integrated from the blue side with blue/red
    height_red_mm   mm      integrated from the red side with red/blue
    ratio_br        --      smoothed blue/red map
    ratio_rb        --      smoothed red/blue map
    slope_mask      bool    spotted slopes (either map off its row's flat level)
    ==============  ======  =====================================================
    """

    height_mm: np.ndarray
    height_blue_mm: np.ndarray
    height_red_mm: np.ndarray
    ratio_br: np.ndarray
    ratio_rb: np.ndarray
    slope_mask: np.ndarray

    def __post_init__(self) -> None:
        shape = np.asarray(self.height_mm).shape
        for name in ("height_blue_mm", "height_red_mm", "ratio_br", "ratio_rb", "slope_mask"):
            if np.asarray(getattr(self, name)).shape != shape:
                raise ShapeError(
                    f"RowwiseResult.{name}: expected shape {shape}, got {np.asarray(getattr(self, name)).shape}"
                )


def _ratio_maps(frame: np.ndarray, norm: Normalization, kernel_px: int) -> tuple[np.ndarray, np.ndarray]:
    arr = frame.astype(np.float32)
    i1 = np.maximum(arr[..., 0], _MIN_DN) * norm.red  # eq. 3.1
    i2 = np.maximum(arr[..., 2], _MIN_DN) * norm.blue  # eq. 3.2
    k = (kernel_px, kernel_px)
    ratio_br = cv2.GaussianBlur(i2 / i1, k, 0)
    ratio_rb = cv2.GaussianBlur(i1 / i2, k, 0)
    return ratio_br, ratio_rb


def _one_pass(ratio: np.ndarray, params: RowwiseParams, reverse: bool) -> tuple[np.ndarray, np.ndarray]:
    """Integrate every row of one ratio map; ``reverse`` runs right to left."""
    h, w = ratio.shape
    height = np.zeros((h, w), dtype=np.float64)
    spotted = np.zeros((h, w), dtype=bool)
    for i in range(h):
        row = ratio[i, ::-1] if reverse else ratio[i]
        final_mean = flat_level(row, params.tau1, params.l)
        diff = row.astype(np.float64) - final_mean
        is_slope = np.abs(diff) > params.tau1
        steps = np.where(is_slope, diff * params.slope_gain * params.pixel_mm, 0.0)  # eq. 3.10
        z = integrate_row_from_start(steps)  # eq. 3.9
        height[i] = z[::-1] if reverse else z
        spotted[i] = is_slope[::-1] if reverse else is_slope
    return height, spotted


def rowwise_height(frame: np.ndarray, normalization: Normalization, params: RowwiseParams) -> RowwiseResult:
    """Height map of one frame by the published algorithm (a Python loop over rows).

    Parameters
    ----------
    frame : ndarray, (H, W, 3)
        RGB frame (R, G, B) with both arrays on.
    normalization : Normalization
        From :func:`normalization_from_frame` on the empty surface.
    params : RowwiseParams
        Pixel size, side of the blue array, thresholds, slope gain.

    Returns
    -------
    RowwiseResult
        Combined and per-direction heights (mm, positive above the reference level),
        the ratio maps and the spotted slopes.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) or its size differs from the normalization's.
    """
    arr = _check_frame(frame, "frame")
    if arr.shape[:2] != normalization.shape:
        raise ShapeError(f"frame: expected the normalization's size {normalization.shape}, got {arr.shape[:2]}")
    ratio_br, ratio_rb = _ratio_maps(arr, normalization, params.kernel_px)
    # The pass from the blue side reads blue/red; the one from the red side red/blue.
    blue_left = params.blue_side == "left"
    h_blue, s_blue = _one_pass(ratio_br, params, reverse=not blue_left)
    h_red, s_red = _one_pass(ratio_rb, params, reverse=blue_left)
    combined = 0.5 * (h_blue + h_red)
    return RowwiseResult(
        height_mm=combined,
        height_blue_mm=h_blue,
        height_red_mm=h_red,
        ratio_br=ratio_br,
        ratio_rb=ratio_rb,
        slope_mask=s_blue | s_red,
    )
