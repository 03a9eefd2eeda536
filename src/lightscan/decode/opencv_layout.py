"""OpenCV structured_light's Gray-code capture layout, mapped onto a codec's frame order.

``cv2.structured_light.GrayCodePattern`` (``create(width, height)``) generates, for a
``width x height`` projector, ``ceil(log2(width))`` column bits then ``ceil(log2(height))``
row bits, each as the pattern followed by its inverse, most significant bit first, in the
reflected Gray code ``c ^ (c >> 1)``; ``getImagesForShadowMasks`` adds an all-white and an
all-black frame, which OpenCV's capture sample (and the usual capture folders) put last::

    u bit n-1, u bit n-1 inverse, ..., u bit 0, u bit 0 inverse,
    v bit m-1, v bit m-1 inverse, ..., v bit 0, v bit 0 inverse, white, black

:func:`opencv_gray_labels` names those frames with lightscan's frame labels
(``"u bit 10"``, ``"u bit 10 inverse"``, ``"white"``, ``"black"``), and
:func:`opencv_frame_order` maps them onto any codec's labels, so a capture in OpenCV's
order decodes with lightscan's Gray-code decoder (``axes="uv"``, ``inverse=True``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize

__all__ = ["opencv_gray_frame_count", "opencv_gray_labels", "opencv_frame_order", "reorder_opencv_stack"]


def _bits(extent: int) -> int:
    """OpenCV's bit count ``ceil(log2(extent))`` (exact for integers)."""
    return (int(extent) - 1).bit_length()


def _check_size(projector_size: ImageSize) -> None:
    if not isinstance(projector_size, ImageSize):
        raise InputError(f"projector_size: expected an ImageSize, got {type(projector_size).__name__}")
    if projector_size.width < 2 or projector_size.height < 2:
        raise InputError(f"projector_size: expected at least 2x2 px for a Gray code, got {projector_size}")


def opencv_gray_labels(projector_size: ImageSize) -> tuple[str, ...]:
    """The label of each frame of an OpenCV Gray-code capture, in capture order.

    Parameters
    ----------
    projector_size : ImageSize
        The ``width x height`` given to ``GrayCodePattern.create`` (projector px).

    Returns
    -------
    tuple of str
        ``2 * (ceil(log2(width)) + ceil(log2(height))) + 2`` labels.

    Raises
    ------
    InputError
        For a size that is not an ImageSize or is below 2x2.

    Examples
    --------
    >>> opencv_gray_labels(ImageSize(4, 2))
    ('u bit 1', 'u bit 1 inverse', 'u bit 0', 'u bit 0 inverse', 'v bit 0', 'v bit 0 inverse', 'white', 'black')
    """
    _check_size(projector_size)
    labels: list[str] = []
    for axis, extent in (("u", projector_size.width), ("v", projector_size.height)):
        for bit in range(_bits(extent) - 1, -1, -1):
            labels += [f"{axis} bit {bit}", f"{axis} bit {bit} inverse"]
    return (*labels, "white", "black")


def opencv_gray_frame_count(projector_size: ImageSize) -> int:
    """Frames of an OpenCV Gray-code capture: pattern and inverse per bit of both axes, white, black."""
    return len(opencv_gray_labels(projector_size))


def opencv_frame_order(projector_size: ImageSize, codec_labels: Sequence[str]) -> np.ndarray:
    """Index of the OpenCV capture frame that each codec frame is.

    Parameters
    ----------
    projector_size : ImageSize
        The projector size of the capture.
    codec_labels : sequence of str
        The codec's frame labels in its projection order (``codec.frame_labels()``).

    Returns
    -------
    (T,) int64
        ``stack_opencv[order]`` is the capture in the codec's order.

    Raises
    ------
    InputError
        When a codec frame has no OpenCV frame (the codec projects something OpenCV does
        not, e.g. dropped bits, no inverses, or another projector size); the labels missing
        are named.
    """
    labels = opencv_gray_labels(projector_size)
    where = {label: i for i, label in enumerate(labels)}
    missing = [label for label in codec_labels if label not in where]
    if missing or len(codec_labels) != len(labels):
        raise InputError(
            f"codec_labels: expected the {len(labels)} frames of OpenCV's Gray-code layout for a "
            f"{projector_size.width}x{projector_size.height} projector, got {len(codec_labels)} frames"
            + (f" of which {missing[:4]} are not in it" if missing else "")
        )
    return np.array([where[label] for label in codec_labels], dtype=np.int64)


def reorder_opencv_stack(stack: np.ndarray, projector_size: ImageSize, codec_labels: Sequence[str]) -> np.ndarray:
    """A capture stack in OpenCV's Gray-code order, re-ordered into the codec's order.

    Raises
    ------
    ShapeError
        When the stack does not have OpenCV's frame count for this projector size (the
        message gives the count expected and how it is made up).
    InputError
        See :func:`opencv_frame_order`.
    """
    order = opencv_frame_order(projector_size, codec_labels)
    arr = np.asarray(stack)
    if arr.ndim < 3 or arr.shape[0] != order.size:
        nu, nv = _bits(projector_size.width), _bits(projector_size.height)
        raise ShapeError(
            f"stack: OpenCV's Gray-code layout for a {projector_size.width}x{projector_size.height} projector has "
            f"{order.size} frames (2 x {nu} column bits + 2 x {nv} row bits + white + black), "
            f"got {arr.shape[0] if arr.ndim >= 3 else 'no'} frames (shape {arr.shape})"
        )
    return arr[order]
