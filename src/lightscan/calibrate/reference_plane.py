"""Reference-plane mode: heights without a calibrated rig.

A flat surface (a foam-core screen, say) is scanned once as the *reference*;
an object is then scanned with the same rig and codec, and the decoded projector
coordinates of the object are subtracted from those of the reference, pixel by pixel.
The code difference ``Δ = code_reference - code_object`` (projector px) grows with the
height above the reference; scanning objects of known height gives the scale from code
difference to millimetres.

Model. With the camera and projector at the same height ``L`` above the reference and a
baseline ``d``, a point at height ``h`` shifts the code by ``Δ ∝ d h / (L - h)``, so
``h = Δ / (a + b Δ)``. ``model="linear"`` keeps ``b = 0`` (``h = Δ / a``, fine for
``h << L``), ``model="rational"`` fits ``b`` too (needs at least two known heights). With a
real rig the scale varies over the image (the projector is toed in, its pitch on the
reference changes across the field), so ``a`` and ``b`` may vary with the camera pixel
``(u, v)``: ``scale_terms`` is ``"constant"``, ``"planar"`` (``1, u, v``), ``"quadratic"``
(``1, u, v, u², uv, v²``) or ``"per_pixel"`` (one ``a`` and ``b`` per pixel, from flat
calibration plates that cover the field; pixels no sample covered stay invalid). Every
model is linear in its unknowns, ``a(u, v) h + b(u, v) Δ h = Δ``, and is fitted by least
squares over the pixels of the known-height samples (``u, v`` normalized to [-1, 1]).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.validation import check_choice

__all__ = [
    "HeightMap",
    "HeightSample",
    "ReferencePlaneCalibration",
    "code_difference",
    "fit_reference_plane",
    "heights_from_reference",
]

AXES = ("u", "v")
MODELS = ("linear", "rational")
SCALE_TERMS = ("constant", "planar", "quadratic", "per_pixel")
#: Fewest pixels a known-height sample must contribute.
MIN_SAMPLE_PIXELS = 20


def _code(corr: Correspondence, axis: str, name: str) -> np.ndarray:
    if not isinstance(corr, Correspondence):
        raise InputError(f"{name}: expected a Correspondence, got {type(corr).__name__}")
    arr = corr.u_proj if axis == "u" else corr.v_proj
    if arr is None:
        raise InputError(f"{name}: the reference plane uses axis {axis!r}, but the correspondence has {corr.axes!r}")
    return np.where(corr.valid, arr, np.nan)


def code_difference(reference: Correspondence, scan: Correspondence, axis: Literal["u", "v"] = "u") -> np.ndarray:
    """``reference - scan`` of the decoded projector coordinate (projector px, ``(H, W)``, NaN where either is invalid).

    Raises
    ------
    ShapeError
        The two correspondences have different shapes.
    """
    check_choice(axis, AXES, "axis")
    if reference.shape != scan.shape:
        raise ShapeError(f"scan: expected the reference's shape {reference.shape}, got {scan.shape}")
    return _code(reference, axis, "reference") - _code(scan, axis, "scan")


@dataclass(frozen=True, eq=False)
class HeightSample:
    """A scan of an object of known height above the reference.

    Parameters
    ----------
    scan : Correspondence
    height_mm : float
        Height of the object's top above the reference plane (mm, > 0).
    mask : (H, W) bool array
        Pixels on the top surface at that height.
    """

    scan: Correspondence
    height_mm: float
    mask: np.ndarray

    def __post_init__(self) -> None:
        m = np.asarray(self.mask)
        if m.dtype != np.bool_ or m.shape != self.scan.shape:
            raise ShapeError(f"HeightSample.mask: expected a {self.scan.shape} bool array, got {m.shape} {m.dtype}")
        h = float(self.height_mm)
        if not (np.isfinite(h) and h != 0):
            raise InputError(f"HeightSample.height_mm: expected a finite non-zero height (mm), got {self.height_mm!r}")
        object.__setattr__(self, "height_mm", h)


@dataclass(frozen=True, eq=False)
class HeightMap:
    """Heights above the reference plane.

    Attributes
    ----------
    height_mm : (H, W) float64
        NaN where invalid.
    valid : (H, W) bool
    """

    height_mm: np.ndarray
    valid: np.ndarray


def _basis(u: np.ndarray, v: np.ndarray, terms: str, shape: tuple[int, int]) -> np.ndarray:
    """Basis functions ``(N, k)`` of the scale at pixels ``(u, v)``, normalized to [-1, 1]."""
    h, w = shape
    x = 2.0 * np.asarray(u, dtype=np.float64) / max(w - 1, 1) - 1.0
    y = 2.0 * np.asarray(v, dtype=np.float64) / max(h - 1, 1) - 1.0
    cols = [np.ones_like(x)]
    if terms in ("planar", "quadratic"):
        cols += [x, y]
    if terms == "quadratic":
        cols += [x * x, x * y, y * y]
    return np.stack(cols, axis=-1)


@dataclass(frozen=True, eq=False)
class ReferencePlaneCalibration:
    """The reference scan and the scale from code difference to height.

    Attributes
    ----------
    reference : Correspondence
    axis : {"u", "v"}
    model : {"linear", "rational"}
    scale_terms : {"constant", "planar", "quadratic", "per_pixel"}
    coefficients : ndarray
        Smooth models: ``(k,)`` for ``a`` then (rational) ``(k,)`` for ``b`` over the basis
        (see the module notes); ``"per_pixel"``: ``(2, H, W)`` maps of ``a`` and ``b``
        (projector px per mm, and per mm), NaN where no sample covered the pixel.
    fit_rms_mm : float
        RMS height error over the known-height pixels (mm).
    """

    reference: Correspondence
    axis: str
    model: str
    scale_terms: str
    coefficients: np.ndarray
    fit_rms_mm: float

    def _ab(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.coefficients
        if self.scale_terms == "per_pixel":
            ui = np.asarray(u).astype(np.intp)
            vi = np.asarray(v).astype(np.intp)
            return c[0][vi, ui], c[1][vi, ui]
        basis = _basis(u, v, self.scale_terms, self.reference.shape)
        k = basis.shape[-1]
        a = basis @ c[:k]
        b = basis @ c[k:] if self.model == "rational" else np.zeros_like(a)
        return a, b

    def height(self, delta: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Height (mm) of code differences ``delta`` at camera pixels ``(u, v)``."""
        a, b = self._ab(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            return delta / (a + b * delta)

    def to_dict(self) -> dict[str, Any]:
        """Parameters (the per-pixel maps are summarized by their size)."""
        coef: Any = (
            {"per_pixel_maps": list(self.coefficients.shape)}
            if self.scale_terms == "per_pixel"
            else self.coefficients.tolist()
        )
        return {
            "axis": self.axis,
            "model": self.model,
            "scale_terms": self.scale_terms,
            "coefficients": coef,
            "fit_rms_mm": self.fit_rms_mm,
        }


def fit_reference_plane(
    reference: Correspondence,
    samples: Sequence[HeightSample],
    *,
    axis: Literal["u", "v"] = "u",
    model: Literal["linear", "rational"] = "linear",
    scale_terms: Literal["constant", "planar", "quadratic", "per_pixel"] = "constant",
) -> ReferencePlaneCalibration:
    """Fit the scale from code difference to height with objects of known height.

    Parameters
    ----------
    reference : Correspondence
        The decoded scan of the flat reference.
    samples : sequence of HeightSample
        Scans of objects of known height with a mask of their top surface.
    axis : {"u", "v"}
        The decoded coordinate that shifts with height (the one across the baseline).
    model : {"linear", "rational"}
        See the module notes; ``"rational"`` needs two different heights.
    scale_terms : {"constant", "planar", "quadratic", "per_pixel"}
        How the scale varies over the image.

    Returns
    -------
    ReferencePlaneCalibration

    Raises
    ------
    CalibrationError
        Too few valid pixels, too few distinct heights for the model, or a degenerate fit.
    """
    check_choice(axis, AXES, "axis")
    check_choice(model, MODELS, "model")
    check_choice(scale_terms, SCALE_TERMS, "scale_terms")
    samples = list(samples)
    if not samples:
        raise CalibrationError("samples: expected at least one object of known height, got none")
    shape = reference.shape
    data = []
    for k, s in enumerate(samples):
        if not isinstance(s, HeightSample):
            raise InputError(f"samples[{k}]: expected a HeightSample, got {type(s).__name__}")
        delta = code_difference(reference, s.scan, axis)
        ok = s.mask & np.isfinite(delta)
        if ok.sum() < MIN_SAMPLE_PIXELS:
            raise CalibrationError(
                f"samples[{k}]: only {int(ok.sum())} valid pixels on the {s.height_mm:g} mm surface, "
                f"need {MIN_SAMPLE_PIXELS}"
            )
        data.append((delta, ok, s.height_mm))
    distinct = sorted({h for _, _, h in data})
    if model == "rational" and len(distinct) < 2:
        raise CalibrationError(f"model: 'rational' needs objects of at least two different heights, got {distinct} mm")
    if scale_terms == "per_pixel":
        coef = _fit_per_pixel(data, shape, model)
    else:
        rows_a, rhs = [], []
        for delta, ok, h in data:
            vv, uu = np.nonzero(ok)
            d = delta[ok]
            basis = _basis(uu, vv, scale_terms, shape)
            block = [h * basis]
            if model == "rational":
                block.append((h * d)[:, None] * basis)
            rows_a.append(np.hstack(block))
            rhs.append(d)
        a = np.concatenate(rows_a)
        y = np.concatenate(rhs)
        col_scale = np.abs(a).max(axis=0)
        col_scale[col_scale == 0] = 1.0
        coef, _, rank, _ = np.linalg.lstsq(a / col_scale, y, rcond=None)
        if rank < a.shape[1]:
            raise CalibrationError(
                f"scale_terms: the known-height pixels do not determine a {scale_terms!r} {model!r} model "
                "(they must spread over the image)"
            )
        coef = coef / col_scale
    calib = ReferencePlaneCalibration(reference, axis, model, scale_terms, coef, 0.0)
    errs = []
    for delta, ok, h in data:
        vv, uu = np.nonzero(ok)
        e = calib.height(delta[ok], uu.astype(float), vv.astype(float)) - h
        errs.append(e[np.isfinite(e)])
    rms = float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))
    return ReferencePlaneCalibration(reference, axis, model, scale_terms, coef, rms)


def _fit_per_pixel(data: list[tuple[np.ndarray, np.ndarray, float]], shape: tuple[int, int], model: str) -> np.ndarray:
    """Per-pixel least squares of ``a h + b h Δ = Δ``: 1 or 2 unknowns per pixel."""
    s_hh = np.zeros(shape)
    s_hd = np.zeros(shape)
    s_hhd = np.zeros(shape)
    s_hhdd = np.zeros(shape)
    s_hdd = np.zeros(shape)
    count = np.zeros(shape)
    for delta, ok, h in data:
        d = np.where(ok, delta, 0.0)
        w = ok.astype(np.float64)
        s_hh += w * h * h
        s_hd += w * h * d
        s_hhd += w * h * h * d
        s_hhdd += w * h * h * d * d
        s_hdd += w * h * d * d
        count += w
    a_map = np.full(shape, np.nan)
    b_map = np.zeros(shape)
    covered = count > 0
    if model == "linear":
        a_map[covered] = s_hd[covered] / s_hh[covered]
    else:
        # normal equations [[Σh², Σh²Δ], [Σh²Δ, Σh²Δ²]] [a, b] = [ΣhΔ, ΣhΔ²]
        det = s_hh * s_hhdd - s_hhd**2
        ok = covered & (np.abs(det) > 1e-12 * np.maximum(s_hh * s_hhdd, 1e-300)) & (count >= 2)
        a_map[ok] = (s_hd[ok] * s_hhdd[ok] - s_hhd[ok] * s_hdd[ok]) / det[ok]
        b_map[ok] = (s_hh[ok] * s_hdd[ok] - s_hhd[ok] * s_hd[ok]) / det[ok]
        b_map[~ok] = np.nan
    if not np.any(np.isfinite(a_map)):
        raise CalibrationError("scale_terms: no pixel is covered by the known-height samples")
    return np.stack([a_map, b_map])


def heights_from_reference(calib: ReferencePlaneCalibration, scan: Correspondence) -> HeightMap:
    """Heights above the reference plane of every pixel of ``scan`` (mm)."""
    if not isinstance(calib, ReferencePlaneCalibration):
        raise InputError(f"calib: expected a ReferencePlaneCalibration, got {type(calib).__name__}")
    delta = code_difference(calib.reference, scan, calib.axis)  # type: ignore[arg-type]
    v, u = np.mgrid[0 : delta.shape[0], 0 : delta.shape[1]].astype(np.float64)
    h = calib.height(delta, u, v)
    valid = np.isfinite(h)
    return HeightMap(np.where(valid, h, np.nan), valid)
