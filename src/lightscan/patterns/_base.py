"""The codec contract: everything a caller may use of a structured-light codec.

Every codec derives from :class:`Codec` and implements its abstract members; the
shared members (the capture check, the frame count, ``to_dict``) are implemented here
once. Callers use only these members, never ``getattr`` probes:

=====================  ==========================  ===============================================
member                 kind                        meaning
=====================  ==========================  ===============================================
``name``               property, str               registry name (``"gray"``, ``"heterodyne"``, ...)
``params``             property                    the frozen parameters (``projector_size``,
                                                   ``to_dict()``)
``projector_size``     property, ImageSize         projector image size (px)
``n_frames``           property, int               frames per sequence
``frame_labels()``     method, tuple of str        one label per frame, in projection order
``white_index``        property, int or None       the all-white frame, ``None`` without one
``black_index``        property, int or None       the all-black frame, ``None`` without one
``frame_channels``     property, 1 or 3            channels of the frames ``generate()`` returns
``capture_channels``   property, 1 or 3            channels ``decode()`` needs of the captures
``generate()``         method                      the frames, ``(T, Hp, Wp)`` (or ``(..., 3)``)
                                                   uint8
``check_captures()``   method                      the validated (converted) capture stack
``check_sequence()``   method                      refuse frames that do not behave as the codec's
                                                   (:class:`~lightscan._core.errors.SequenceError`)
``decode()``           method                      captures -> :class:`Correspondence`
``to_dict()``          method                      JSON-ready parameters with ``"name"``
``from_dict()``        classmethod                 inverse of ``to_dict()``
=====================  ==========================  ===============================================

Captures of a codec with ``capture_channels == 1`` may be RGB stacks ``(T, H, W, 3)``:
:meth:`Codec.check_captures` converts them to grey with the one documented conversion,
:func:`lightscan._core.colour.rgb_to_grey` (Rec. 601 luma, dtype kept).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Protocol

import numpy as np

from lightscan._core.colour import rgb_to_grey
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.binarize import default_min_contrast
from lightscan.patterns._sanity import reference_problems, sample_pixels

#: Largest magnitude of a floating-point grey level a capture may hold (DN; a 32-bit camera gives < 4.3e9).
MAX_CAPTURE_DN = 1e10

__all__ = ["CONTRACT_MEMBERS", "Codec", "CodecParams"]

#: The public members of the codec contract (a test fails if one disappears).
CONTRACT_MEMBERS = (
    "name",
    "params",
    "projector_size",
    "n_frames",
    "frame_labels",
    "white_index",
    "black_index",
    "frame_channels",
    "capture_channels",
    "generate",
    "check_captures",
    "check_sequence",
    "decode",
    "to_dict",
    "from_dict",
)


def _missing_beyond_grey_levels(stack: np.ndarray) -> np.ndarray:
    """``stack`` with infinities and levels beyond :data:`MAX_CAPTURE_DN` set to NaN (the stack itself if none)."""
    limit = np.asarray(min(MAX_CAPTURE_DN, float(np.finfo(stack.dtype).max)), dtype=stack.dtype)
    beyond = np.abs(stack) > limit
    if not beyond.any():
        return stack
    return np.where(beyond, np.asarray(np.nan, dtype=stack.dtype), stack)


class CodecParams(Protocol):
    """What the contract uses of a codec's parameters object (a frozen dataclass)."""

    @property
    def projector_size(self) -> ImageSize: ...

    def to_dict(self) -> dict[str, Any]: ...


class Codec(ABC):
    """A structured-light code: the frames to project and how to decode their captures.

    Subclasses implement the abstract members (``name``, ``params``, ``frame_labels``,
    ``white_index``, ``black_index``, ``generate``, ``decode``, ``from_dict``) and may
    override ``frame_channels`` / ``capture_channels`` (default 1: grey) and
    :meth:`_layout_summary` (the layout named in capture errors).
    """

    # --- identity and layout ----------------------------------------------------------------------------------

    @property
    @abstractmethod
    def name(self) -> str:
        """Registry name of the codec, e.g. ``"gray"``."""

    @property
    @abstractmethod
    def params(self) -> CodecParams:
        """The codec's parameters (a frozen dataclass with ``projector_size`` and ``to_dict()``)."""

    @property
    def projector_size(self) -> ImageSize:
        """Projector image size in pixels."""
        return self.params.projector_size

    @property
    def n_frames(self) -> int:
        """Number of frames of one sequence (``len(frame_labels())``)."""
        return len(self.frame_labels())

    @abstractmethod
    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame in projection order, e.g. ``"u bit 9"``, ``"u fine step 0"``, ``"white"``."""

    @property
    @abstractmethod
    def white_index(self) -> int | None:
        """Index of the all-white frame in projection order, ``None`` if the codec has none."""

    @property
    @abstractmethod
    def black_index(self) -> int | None:
        """Index of the all-black frame in projection order, ``None`` if the codec has none."""

    @property
    def frame_channels(self) -> int:
        """Channels of the frames :meth:`generate` returns: 1 (``(T, Hp, Wp)``) or 3 (``(T, Hp, Wp, 3)``, RGB)."""
        return 1

    @property
    def capture_channels(self) -> int:
        """Channels :meth:`decode` needs: 1 (grey; RGB captures are converted) or 3 (RGB captures)."""
        return 1

    # --- frames and captures ----------------------------------------------------------------------------------

    @abstractmethod
    def generate(self) -> np.ndarray:
        """The frames to project, ``(T, Hp, Wp)`` uint8 (``(T, Hp, Wp, 3)`` if ``frame_channels == 3``)."""

    def _layout_summary(self) -> str:
        """The frame layout in a few words, for capture errors (e.g. ``"gray code, axes u, inverse=True"``)."""
        return self.name

    def check_captures(self, captures: np.ndarray, *, image_size: ImageSize | None = None) -> np.ndarray:
        """Validate a capture stack for :meth:`decode` and return it in the form decode uses.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, C) array
            One frame per projected frame, in projection order (DN), integer or
            floating point. ``C`` is 1 or 3 (RGB).
        image_size : ImageSize, optional
            The camera size the frames must have.

        Returns
        -------
        array
            For ``capture_channels == 1``: ``(T, H, W)`` of the captures' dtype, RGB
            stacks converted by :func:`~lightscan._core.colour.rgb_to_grey` and
            single-channel stacks squeezed (no copy for a grey stack). For
            ``capture_channels == 3``: the ``(T, H, W, 3)`` stack.

        Raises
        ------
        ShapeError
            For a stack that is not ``(T, H, W)`` / ``(T, H, W, C)``, a channel count
            other than 1 or 3 (or not 3 when the codec needs colour), a frame count
            other than :attr:`n_frames`, or frames not of ``image_size``.
        InputError
            For a boolean or non-numeric dtype, or an ``image_size`` that is not an ImageSize.
            (NaN marks a missing pixel, decoded as invalid; infinite levels and levels beyond
            :data:`MAX_CAPTURE_DN` are returned as NaN.)

        Examples
        --------
        >>> from lightscan.patterns import codec_from_name
        >>> codec = codec_from_name("gray", ImageSize(64, 8))
        >>> codec.check_captures(np.zeros((14, 480, 640, 3), np.uint8)).shape
        (14, 480, 640)
        >>> codec.check_captures(np.zeros((13, 480, 640), np.uint8))
        Traceback (most recent call last):
        ...
        lightscan._core.errors.ShapeError: captures: expected 14 frames (gray code, axes u, inverse=True), got 13 (shape (13, 480, 640))
        """
        stack = np.asarray(captures)
        n = self.n_frames
        want = f"({n}, H, W) or ({n}, H, W, 3) (RGB)" if self.capture_channels == 1 else f"({n}, H, W, 3) (RGB)"
        if stack.ndim == 3:
            channels = 1
        elif stack.ndim == 4:
            channels = int(stack.shape[3])
        else:
            raise ShapeError(f"captures: expected shape {want}, got {stack.shape}")
        if channels not in (1, 3):
            raise ShapeError(
                f"captures: expected 1 (grey) or 3 (RGB) channels, got {channels} channels (shape {stack.shape})"
            )
        if self.capture_channels == 3 and channels != 3:
            raise ShapeError(
                f"captures: expected 3 channels (shape {want}) for {self._layout_summary()}, "
                f"got {channels} (shape {stack.shape})"
            )
        if stack.shape[0] != n:
            raise ShapeError(
                f"captures: expected {n} frames ({self._layout_summary()}), got {stack.shape[0]} (shape {stack.shape})"
            )
        if image_size is not None:
            if not isinstance(image_size, ImageSize):
                raise InputError(f"image_size: expected an ImageSize or None, got {type(image_size).__name__}")
            if stack.shape[1:3] != image_size.shape:
                raise ShapeError(
                    f"captures: expected frames of {image_size} px (camera size), got {stack.shape[2]}x{stack.shape[1]} "
                    f"(shape {stack.shape})"
                )
        if stack.dtype == np.bool_ or not (
            np.issubdtype(stack.dtype, np.integer) or np.issubdtype(stack.dtype, np.floating)
        ):
            raise InputError(f"captures: expected an integer or floating-point dtype, got {stack.dtype}")
        if np.issubdtype(stack.dtype, np.floating) and stack.size:
            # NaN marks a missing pixel; infinities and absurd levels are missing pixels too (a copy, made only then)
            stack = _missing_beyond_grey_levels(stack)
        if self.capture_channels == 1 and stack.ndim == 4:
            return rgb_to_grey(stack) if channels == 3 else stack[..., 0]
        return stack

    def check_sequence(self, captures: np.ndarray) -> None:
        """Refuse a capture stack whose frames do not behave as this codec's frames.

        Every ``decode`` runs this check first unless called with ``check=False``. It looks
        at a regular grid of at most 4096 pixels (cheap next to the decode) and applies
        the codec's rules (see :mod:`lightscan.patterns._sanity`): the white frame is
        brighter than the black one where they differ, bit frames are two-level and add
        up with their inverses to white + black, fringes are modulated.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, C) array
            As for :meth:`check_captures`.

        Raises
        ------
        SequenceError
            If frames look wrong; the message names them and says why.
        ShapeError, InputError
            As :meth:`check_captures`.

        Examples
        --------
        >>> from lightscan.patterns import codec_from_name
        >>> codec = codec_from_name("gray", ImageSize(64, 8), inverse=False)
        >>> frames = codec.generate()
        >>> codec.check_sequence(frames)  # the projector looking at itself: fine
        >>> codec.check_sequence(frames[[0, 1, 2, 3, 4, 5, 7, 6]])  # white and black swapped
        Traceback (most recent call last):
        ...
        lightscan._core.errors.SequenceError: captures: the frames do not fit gray code, axes u, inverse=False: frame 6 ('white') is darker than frame 7 ('black') at 100 % of the pixels where they differ (white and black differ one way; at most 10 % expected); pass check=False to decode anyway
        """
        self._check_stack(self.check_captures(captures))

    def _check_stack(self, stack: np.ndarray) -> None:
        """:meth:`check_sequence` of a stack :meth:`check_captures` has accepted."""
        grey = stack if stack.ndim == 3 else rgb_to_grey(stack)
        problems = self._sequence_problems(sample_pixels(grey), grey.dtype)
        if problems:
            raise SequenceError(
                f"captures: the frames do not fit {self._layout_summary()}: "
                + "; ".join(problems)
                + "; pass check=False to decode anyway"
            )

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        """The least white - black (DN) of a lit pixel for the sequence check (codecs with a parameter override)."""
        return default_min_contrast(dtype)

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """The codec's rules on ``(T, n)`` sampled pixels; the default checks the white/black pair, if any."""
        if self.white_index is None or self.black_index is None:
            return []
        problems, _ = reference_problems(
            sample, self.white_index, self.black_index, self.frame_labels(), self._sequence_min_contrast(dtype)
        )
        return problems

    @abstractmethod
    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode a capture stack (as accepted by :meth:`check_captures`) into projector coordinates.

        With ``check=True`` (the default) :meth:`check_sequence` refuses frames that do
        not behave as the codec's; ``check=False`` skips it.
        """

    # --- serialisation ----------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Parameters as JSON-ready data: ``{"name": ..., **params.to_dict()}`` (see ``codec_from_dict``)."""
        return {"name": self.name, **self.params.to_dict()}

    @classmethod
    @abstractmethod
    def from_dict(cls, data: dict[str, Any]) -> Codec:
        """Inverse of :meth:`to_dict`."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"
