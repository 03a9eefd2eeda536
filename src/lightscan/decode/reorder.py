"""Re-ordering the frames of a free-running capture.

A projector that cycles its pattern sequence without a trigger gives a capture that
starts anywhere in the cycle. The all-black frame is the darkest of the sequence; rotating the stack so that it lands where
the codec expects it restores the projection order.
"""

from __future__ import annotations

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_range

__all__ = ["frame_brightness", "reorder_free_running"]

#: Fraction of the darkest and of the brightest pixels left out of each frame's mean.
TRIM_FRACTION = 0.01


def frame_brightness(captures: np.ndarray, trim: float = TRIM_FRACTION) -> np.ndarray:
    """Trimmed mean intensity of every frame, robust to hot pixels and specular spots.

    Parameters
    ----------
    captures : (T, H, W) or (T, H, W, C) array, any real dtype
        The capture stack (DN).
    trim : float, in [0, 0.5)
        Fraction of the pixels cut from each end of a frame's intensity distribution.

    Returns
    -------
    brightness : (T,) float64
        Mean of the remaining pixels of each frame (DN). NaN pixels are ignored.

    Raises
    ------
    ShapeError
        If ``captures`` is not a 3- or 4-dimensional stack.
    InputError
        If ``trim`` is outside [0, 0.5).
    """
    stack = np.asarray(captures)
    if stack.ndim not in (3, 4):
        raise ShapeError(f"captures: expected shape (T, H, W) or (T, H, W, C), got {stack.shape}")
    check_range(trim, 0.0, 0.5, "trim")
    if trim >= 0.5:
        raise InputError(f"trim: expected a number in [0, 0.5), got {trim!r}")
    out = np.empty(stack.shape[0], dtype=np.float64)
    for i, frame in enumerate(stack):
        values = frame.ravel()
        if np.issubdtype(values.dtype, np.floating):
            values = values[np.isfinite(values)]
        n = values.size
        if n == 0:
            out[i] = np.nan
            continue
        k = int(trim * n)
        if k > 0 and n - k - 1 > k:
            values = np.partition(values, (k, n - k - 1))[k : n - k]
        out[i] = float(np.mean(values, dtype=np.float64))
    return out


def reorder_free_running(
    captures: np.ndarray,
    black_index: int,
    *,
    min_separation: float = 0.1,
) -> tuple[np.ndarray, int]:
    """Rotate a free-running capture so that its all-black frame lands at ``black_index``.

    The captured sequence is assumed to be one full cycle of the pattern sequence,
    started at an unknown pattern: ``captures[i]`` shows pattern ``(shift + i) % T``.

    Parameters
    ----------
    captures : (T, H, W) or (T, H, W, C) array, any real dtype
        The frames in capture order.
    black_index : int
        Index of the all-black frame in the codec's order (e.g.
        ``GrayCodeCodec.black_index``).
    min_separation : float, in (0, 1]
        The darkest frame must be darker than the next darkest by at least this
        fraction of the brightness range (brightest - darkest) of the sequence.

    Returns
    -------
    reordered : array, same shape and dtype as ``captures``
        A new array with ``reordered[k] = captures[(k - shift) % T]``, i.e.
        ``numpy.roll(captures, shift, axis=0)``.
    shift : int
        In ``[0, T)``: the pattern index of the first captured frame.

    Raises
    ------
    ShapeError
        If ``captures`` is not a stack of at least 2 frames.
    InputError
        If ``black_index`` is out of range, or no frame is clearly darker than all
        the others ("could not find the all-black frame ...").

    Examples
    --------
    >>> import numpy as np
    >>> frames = np.array([[[200]], [[120]], [[0]], [[90]]], dtype=np.uint8)
    >>> ordered, shift = reorder_free_running(np.roll(frames, -1, axis=0), black_index=2)
    >>> shift, bool((ordered == frames).all())
    (1, True)
    """
    stack = np.asarray(captures)
    if stack.ndim not in (3, 4) or stack.shape[0] < 2:
        raise ShapeError(f"captures: expected shape (T, H, W) or (T, H, W, C) with T >= 2, got {stack.shape}")
    n = stack.shape[0]
    if isinstance(black_index, bool) or not isinstance(black_index, (int, np.integer)) or not 0 <= black_index < n:
        raise InputError(f"black_index: expected an integer in [0, {n - 1}], got {black_index!r}")
    check_range(min_separation, 0.0, 1.0, "min_separation")
    if min_separation <= 0:
        raise InputError(f"min_separation: expected a number in (0, 1], got {min_separation!r}")

    brightness = frame_brightness(stack)
    if not np.all(np.isfinite(brightness)):
        raise InputError("could not find the all-black frame: some frames have no finite pixels")
    order = np.argsort(brightness, kind="stable")
    darkest, second = brightness[order[0]], brightness[order[1]]
    spread = float(brightness.max() - darkest)
    gap = float(second - darkest)
    if spread <= 0 or gap < min_separation * spread:
        raise InputError(
            "could not find the all-black frame: the darkest frame (capture index "
            f"{int(order[0])}, mean {darkest:.4g} DN) is not clearly darker than the next darkest "
            f"(index {int(order[1])}, mean {second:.4g} DN); expected a gap of at least "
            f"{min_separation:g} of the brightness range {spread:.4g} DN, got {gap:.4g} DN"
        )
    shift = int((int(black_index) - int(order[0])) % n)
    return np.roll(stack, shift, axis=0), shift
