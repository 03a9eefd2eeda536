"""Pixel classification for binary patterns: is a camera pixel lit (1) or dark (0)?

The four approaches summarised by Xu et al. for Gray-code systems with white and
black reference frames:

============  ======================================================  =====================
method        rule for bit = 1                                        needs
============  ======================================================  =====================
"global"      ``frame > threshold`` (one threshold for the image)     ``threshold`` (DN)
"per_pixel"   ``frame > (white + black) / 2`` (adaptive threshold)    ``white``, ``black``
"inverse"     ``frame > inverse`` (pattern against its inverse)       ``inverse``
"bounds"      above an upper bound; below a lower bound is 0;          ``white``, ``black``
              in between the pixel is *uncertain*                     (``inverse`` optional)
============  ======================================================  =====================

All intensities are in the capture's own units (DN); any real dtype is accepted,
integer comparisons stay in the native dtype and arithmetic is done in float32.
NaN pixels classify as 0 (hard methods) or as uncertain ("bounds") and get a
``False`` contrast mask.

The dispatcher :func:`classify` looks methods up in one registry,
:data:`CLASSIFY_METHODS`, so a new rule is one entry.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_range

__all__ = [
    "CLASSIFY_METHODS",
    "classify",
    "classify_bounds",
    "classify_global",
    "classify_inverse",
    "classify_per_pixel",
    "contrast_mask",
    "default_min_contrast",
]

#: Fraction of the dtype's full scale used as the default minimum contrast.
DEFAULT_MIN_CONTRAST_FRACTION = 0.04


def _f32(a: np.ndarray) -> np.ndarray:
    """``a`` as float32 (no copy when it already is)."""
    return np.asarray(a, dtype=np.float32)


def _check_real(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"{name}: expected an integer or floating-point image, got dtype {arr.dtype}")
    return arr


def _check_same_shape(ref: np.ndarray, ref_name: str, **others: np.ndarray | None) -> None:
    for name, arr in others.items():
        if arr is not None and np.shape(arr) != ref.shape:
            raise ShapeError(f"{name}: expected the shape of {ref_name} {ref.shape}, got {np.shape(arr)}")


def default_min_contrast(dtype: np.dtype | type) -> float:
    """Default minimum contrast (white - black) for captures of ``dtype``, in DN.

    4 % of the full scale: the dtype's maximum for integers (10.2 for uint8,
    2621.4 for uint16) and 1.0 for floating point (0.04).

    Raises
    ------
    InputError
        If ``dtype`` is neither an integer nor a floating-point type.
    """
    dt = np.dtype(dtype)
    if dt != np.bool_ and np.issubdtype(dt, np.integer):
        full_scale = float(np.iinfo(dt).max)
    elif np.issubdtype(dt, np.floating):
        full_scale = 1.0
    else:
        raise InputError(f"dtype: expected an integer or floating-point dtype, got {dt}")
    return DEFAULT_MIN_CONTRAST_FRACTION * full_scale


def classify_global(frame: np.ndarray, threshold: float) -> np.ndarray:
    """Bit = 1 where ``frame > threshold`` (one global threshold).

    Parameters
    ----------
    frame : (H, W) array, any real dtype
        A captured pattern frame (DN).
    threshold : float
        The threshold in DN.

    Returns
    -------
    bits : (H, W) bool

    Raises
    ------
    InputError
        If ``threshold`` is not a finite number or ``frame`` is not real-valued.
    """
    frame = _check_real(frame, "frame")
    try:
        t = float(threshold)
    except (TypeError, ValueError):
        raise InputError(f"threshold: expected a finite number (DN), got {threshold!r}") from None
    if not np.isfinite(t):
        raise InputError(f"threshold: expected a finite number (DN), got {threshold!r}")
    return frame > t


def classify_per_pixel(frame: np.ndarray, white: np.ndarray, black: np.ndarray) -> np.ndarray:
    """Bit = 1 where ``frame > (white + black) / 2`` (an adaptive threshold per pixel).

    Parameters
    ----------
    frame, white, black : (H, W) arrays, any real dtype, same shape
        The pattern frame and the all-white and all-black reference frames (DN).

    Returns
    -------
    bits : (H, W) bool

    Raises
    ------
    ShapeError
        If the shapes differ.
    """
    frame = _check_real(frame, "frame")
    _check_same_shape(frame, "frame", white=white, black=black)
    threshold = _f32(white) + _f32(black)
    threshold *= 0.5
    return frame > threshold


def classify_inverse(frame: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """Bit = 1 where ``frame > inverse`` (the pattern against its inverse; ties are 0).

    Parameters
    ----------
    frame, inverse : (H, W) arrays, any real dtype, same shape
        A pattern frame and the frame of its inverse pattern (DN).

    Returns
    -------
    bits : (H, W) bool

    Raises
    ------
    ShapeError
        If the shapes differ.
    """
    frame = _check_real(frame, "frame")
    inverse = _check_real(inverse, "inverse")
    _check_same_shape(frame, "frame", inverse=inverse)
    return frame > inverse


def classify_bounds(
    frame: np.ndarray,
    white: np.ndarray,
    black: np.ndarray,
    margin: float = 0.1,
    inverse: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower bound intervals: a bit is 1, 0 or uncertain.

    With contrast ``C = white - black``:

    - without ``inverse``: 1 where ``frame > black + (0.5 + margin)·C``, 0 where
      ``frame < black + (0.5 - margin)·C``, uncertain in between;
    - with ``inverse``: 1 where ``frame - inverse > margin·C``, 0 where
      ``frame - inverse < -margin·C``, uncertain in between.

    Pixels with ``C <= 0`` (or NaN anywhere) are uncertain. With ``margin = 0``
    only exact ties are uncertain.

    Parameters
    ----------
    frame, white, black : (H, W) arrays, any real dtype, same shape
        The pattern frame and the reference frames (DN).
    margin : float, in [0, 0.5)
        Half-width of the uncertain band as a fraction of the contrast.
    inverse : (H, W) array or None
        The frame of the inverse pattern, when it was projected.

    Returns
    -------
    bits : (H, W) bool
        1 where certainly lit (``False`` where uncertain).
    uncertain : (H, W) bool
        Pixels that fall inside the uncertain band.

    Raises
    ------
    InputError
        If ``margin`` is outside [0, 0.5).
    ShapeError
        If the shapes differ.
    """
    frame = _check_real(frame, "frame")
    _check_same_shape(frame, "frame", white=white, black=black, inverse=inverse)
    m = check_range(margin, 0.0, 0.5, "margin")
    if m >= 0.5:
        raise InputError(f"margin: expected a number in [0, 0.5), got {margin!r}")
    black32 = _f32(black)
    contrast = _f32(white) - black32
    if inverse is None:
        value = _f32(frame)
        hi = black32 + np.float32(0.5 + m) * contrast
        lo = black32 + np.float32(0.5 - m) * contrast
    else:
        value = _f32(frame) - _f32(_check_real(inverse, "inverse"))
        hi = np.float32(m) * contrast
        lo = -hi
    one = value > hi
    zero = value < lo
    uncertain = one == zero  # neither, or both when the bounds cross
    uncertain |= ~(contrast > 0)
    one &= ~uncertain
    return one, uncertain


def contrast_mask(white: np.ndarray, black: np.ndarray, min_contrast: float) -> tuple[np.ndarray, np.ndarray]:
    """Contrast ``white - black`` and the mask of pixels with enough of it.

    Parameters
    ----------
    white, black : (H, W) arrays, any real dtype, same shape
        All-white and all-black reference frames (DN).
    min_contrast : float
        Smallest accepted contrast in DN (see :func:`default_min_contrast`).

    Returns
    -------
    contrast : (H, W) float32
        ``white - black`` in DN (may be negative; NaN propagates).
    mask : (H, W) bool
        ``contrast >= min_contrast`` (``False`` at NaN).

    Raises
    ------
    InputError
        If ``min_contrast`` is not a finite number.
    ShapeError
        If the shapes differ.
    """
    white = _check_real(white, "white")
    _check_same_shape(white, "white", black=_check_real(black, "black"))
    try:
        mc = float(min_contrast)
    except (TypeError, ValueError):
        raise InputError(f"min_contrast: expected a finite number (DN), got {min_contrast!r}") from None
    if not np.isfinite(mc):
        raise InputError(f"min_contrast: expected a finite number (DN), got {min_contrast!r}")
    contrast = _f32(white) - _f32(black)
    return contrast, contrast >= mc


# --- dispatcher ---------------------------------------------------------------------------------------------------

ClassifyResult = tuple[np.ndarray, np.ndarray | None]


def _need(value: object, name: str, method: str) -> None:
    if value is None:
        raise InputError(f"{name}: method {method!r} needs {name}, got None")


def _run_global(frame, *, white, black, inverse, threshold, margin) -> ClassifyResult:
    _need(threshold, "threshold", "global")
    return classify_global(frame, threshold), None


def _run_per_pixel(frame, *, white, black, inverse, threshold, margin) -> ClassifyResult:
    _need(white, "white", "per_pixel")
    _need(black, "black", "per_pixel")
    return classify_per_pixel(frame, white, black), None


def _run_inverse(frame, *, white, black, inverse, threshold, margin) -> ClassifyResult:
    _need(inverse, "inverse", "inverse")
    return classify_inverse(frame, inverse), None


def _run_bounds(frame, *, white, black, inverse, threshold, margin) -> ClassifyResult:
    _need(white, "white", "bounds")
    _need(black, "black", "bounds")
    return classify_bounds(frame, white, black, margin, inverse=inverse)


#: The classification methods by name; each entry takes ``frame`` and the keywords of :func:`classify`.
CLASSIFY_METHODS: dict[str, Callable[..., ClassifyResult]] = {
    "global": _run_global,
    "per_pixel": _run_per_pixel,
    "inverse": _run_inverse,
    "bounds": _run_bounds,
}


def classify(
    method: str,
    frame: np.ndarray,
    *,
    white: np.ndarray | None = None,
    black: np.ndarray | None = None,
    inverse: np.ndarray | None = None,
    threshold: float | None = None,
    margin: float = 0.1,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Classify the pixels of one pattern frame with the named method.

    Parameters
    ----------
    method : {"global", "per_pixel", "inverse", "bounds"}
        A key of :data:`CLASSIFY_METHODS`.
    frame : (H, W) array, any real dtype
        The captured pattern frame (DN).
    white, black, inverse : (H, W) arrays or None
        Reference frames and the inverse frame, as the method needs them.
    threshold : float or None
        Global threshold in DN (method "global").
    margin : float
        Uncertain band as a fraction of the contrast (method "bounds").

    Returns
    -------
    bits : (H, W) bool
    uncertain : (H, W) bool or None
        Pixels the method could not decide; ``None`` for the hard-decision
        methods ("global", "per_pixel", "inverse"), which always decide.

    Raises
    ------
    InputError
        If ``method`` is unknown (the message lists the valid ones) or an input
        the method needs is missing.
    """
    try:
        run = CLASSIFY_METHODS[method]
    except (KeyError, TypeError):
        listed = ", ".join(repr(m) for m in CLASSIFY_METHODS)
        raise InputError(f"method: expected one of {listed}, got {method!r}") from None
    return run(frame, white=white, black=black, inverse=inverse, threshold=threshold, margin=margin)
