"""Binary and Gray-code stripe patterns: projector columns and rows coded by bit planes.

The code space is aligned with the projector: projector column ``c`` carries the
code ``c`` (plain binary) or ``c ^ (c >> 1)`` (reflected Gray code), written over
``n_bits = ceil(log2(width))`` bits, most significant bit first. Rows work the same
with the projector height. The ``drop_lsb`` least significant bits may be left
out; the decoded code then names a stripe of ``2**drop_lsb`` columns and the
decoded coordinate is the centre of that stripe.

Frame order (``T = n_frames``), for each decoded axis ``u`` then ``v``:

- ``references="last"`` (the default): ``bit n-1, [bit n-1 inverse], ..., bit d,
  [bit d inverse], white, black``;
- ``references="first"`` (SLStudio's layout): ``white, black, bit n-1, [inverse], ...``.

Bits are labelled by their weight: ``"u bit 10"`` is the bit of weight ``2**10``
of the column code. The labels are for people; the fast kernels get the same layout as
a :class:`~lightscan.decode.plan.GrayPlan` (:meth:`GrayCodeCodec.kernel_plan`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.decode.binarize import classify, contrast_mask, default_min_contrast
from lightscan.decode.filters import SPILL_WINDOW_PX, jump_mask, spill_mask
from lightscan.decode.plan import UNIFORM_STD_PER_PX, GrayAxisPlan, GrayDecodeSettings, GrayPlan, GrayPlanSource
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict

__all__ = [
    "GrayCodeCodec",
    "GrayCodeParams",
    "gray_decode",
    "gray_encode",
    "n_code_bits",
]

AXES = ("u", "v", "uv")
CODES = ("gray", "binary")
REFERENCES = ("first", "last")
CLASSIFY_CHOICES = ("auto", "global", "per_pixel", "inverse", "bounds")


def gray_encode(values: np.ndarray | int) -> np.ndarray:
    """Reflected binary Gray code of non-negative integers: ``n ^ (n >> 1)``."""
    n = np.asarray(values, dtype=np.int64)
    return n ^ (n >> 1)


def gray_decode(codes: np.ndarray | int) -> np.ndarray:
    """Inverse of :func:`gray_encode` for non-negative integers below ``2**63``."""
    n = np.array(codes, dtype=np.int64)
    shift = 1
    while shift < 64:
        n ^= n >> shift
        shift <<= 1
    return n


def n_code_bits(size: int) -> int:
    """Bits needed to give each of ``size`` columns (or rows) its own code: ``ceil(log2(size))``, at least 1."""
    return max(1, (int(size) - 1).bit_length())


@dataclass(frozen=True)
class GrayCodeParams:
    """Parameters of a binary or Gray-code stripe sequence.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels.
    axes : {"u", "v", "uv"}
        Encode projector columns (vertical stripes), rows, or both (columns first).
    code : {"gray", "binary"}
        Reflected Gray code or plain binary code.
    inverse : bool
        Project the inverse of each bit frame right after it.
    references : {"first", "last"}
        Where the all-white then all-black frames go: after the bit frames
        (the default) or before them (SLStudio's layout).
    drop_lsb : int
        Number of least significant bits not projected (>= 0, less than the bit
        count of every decoded axis).
    classify : {"auto", "global", "per_pixel", "inverse", "bounds"}
        Pixel classification (see :mod:`lightscan.decode.binarize`); "auto" is
        "inverse" when inverse frames exist, else "per_pixel".
    global_threshold : float or None
        Threshold in DN for "global"; ``None`` estimates it as the mean of
        ``(white + black) / 2`` over the pixels that pass the contrast mask.
    min_contrast : float or None
        Smallest accepted ``white - black`` in DN; ``None`` is 4 % of the capture
        dtype's full scale (255 for uint8, 65535 for uint16, 1.0 for float).
    bounds_margin : float
        For "bounds": half-width of the uncertain band as a fraction of the
        contrast, in [0, 0.5).
    max_jump_stripes : float or None
        Pixels next to a jump of the decoded coordinate larger than this many
        stripes (a stripe is ``2**drop_lsb`` projector px; between 4-neighbours)
        are masked: at depth edges the lens blur mixes two surfaces and the pixel
        takes the brighter one's code (see :func:`lightscan.decode.filters.jump_mask`).
        Default 4; ``None`` disables.
    min_relative_contrast : float or None
        Pixels whose contrast is below this fraction of the largest contrast within
        the spill window (:data:`~lightscan.decode.filters.SPILL_WINDOW_PX`, 5 px) are
        masked: they are lit by blur spill or inter-reflection from a neighbour, not
        by the projector (shadow edges). Default 0.25; ``None`` disables. Dark texture
        right next to 4x brighter texture is masked too.
    """

    projector_size: ImageSize
    axes: Literal["u", "v", "uv"] = "u"
    code: Literal["gray", "binary"] = "gray"
    inverse: bool = True
    references: Literal["first", "last"] = "last"
    drop_lsb: int = 0
    classify: Literal["auto", "global", "per_pixel", "inverse", "bounds"] = "auto"
    global_threshold: float | None = None
    min_contrast: float | None = None
    bounds_margin: float = 0.1
    max_jump_stripes: float | None = 4.0
    min_relative_contrast: float | None = 0.25

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(
                f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__} "
                f"{self.projector_size!r}"
            )
        check_choice(self.axes, AXES, "axes")
        check_choice(self.code, CODES, "code")
        if not isinstance(self.inverse, (bool, np.bool_)):
            raise InputError(f"inverse: expected True or False, got {self.inverse!r}")
        check_choice(self.references, REFERENCES, "references")
        check_choice(self.classify, CLASSIFY_CHOICES, "classify")
        if isinstance(self.drop_lsb, bool) or not isinstance(self.drop_lsb, (int, np.integer)) or self.drop_lsb < 0:
            raise InputError(f"drop_lsb: expected an integer >= 0, got {self.drop_lsb!r}")
        for axis in self.axes:
            size = self.projector_size.width if axis == "u" else self.projector_size.height
            bits = n_code_bits(size)
            if self.drop_lsb >= bits:
                raise InputError(
                    f"drop_lsb: expected an integer in [0, {bits - 1}] (axis {axis!r} has {bits} bits "
                    f"for {size} px), got {self.drop_lsb!r}"
                )
        if self.classify == "inverse" and not self.inverse:
            raise InputError("classify: 'inverse' needs inverse frames (inverse=True); got inverse=False")
        for name in ("global_threshold", "min_contrast"):
            value = getattr(self, name)
            if value is not None:
                if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                    raise InputError(f"{name}: expected a finite number (DN) or None, got {value!r}")
                if not np.isfinite(value):
                    raise InputError(f"{name}: expected a finite number (DN) or None, got {value!r}")
        m = self.bounds_margin
        if isinstance(m, bool) or not isinstance(m, (int, float, np.integer, np.floating)) or not 0 <= m < 0.5:
            raise InputError(f"bounds_margin: expected a number in [0, 0.5), got {m!r}")
        j = self.max_jump_stripes
        if j is not None and (
            isinstance(j, bool) or not isinstance(j, (int, float, np.integer, np.floating)) or not j > 0
        ):
            raise InputError(f"max_jump_stripes: expected a number > 0 (stripes) or None, got {j!r}")
        r = self.min_relative_contrast
        if r is not None and (
            isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) or not 0 < r < 1
        ):
            raise InputError(f"min_relative_contrast: expected a number in (0, 1) or None, got {r!r}")

    @property
    def method(self) -> str:
        """The classification method actually used ("auto" resolved)."""
        if self.classify == "auto":
            return "inverse" if self.inverse else "per_pixel"
        return self.classify

    def n_bits(self, axis: str) -> int:
        """Bits of the code space of ``axis`` ("u" or "v"), projected or not."""
        check_choice(axis, ("u", "v"), "axis")
        return n_code_bits(self.projector_size.width if axis == "u" else self.projector_size.height)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``projector_size`` as a dict)."""
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GrayCodeParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``projector_size`` is missing or a key is unknown (lists the valid keys).
        """
        return params_from_dict(cls, data)


@dataclass(frozen=True)
class _BitFrame:
    axis: str
    bit: int  # weight exponent in the code
    index: int
    inverse_index: int | None


class GrayCodeCodec(Codec, GrayPlanSource):
    """Binary or Gray-code stripes: ``generate()`` the frames, ``decode()`` their captures.

    Implements the :class:`~lightscan.patterns.Codec` contract, and gives the fast kernels
    its layout as a :class:`~lightscan.decode.plan.GrayPlan` (:meth:`kernel_plan`).

    Parameters
    ----------
    params : GrayCodeParams

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
    >>> frames = codec.generate()
    >>> frames.shape, codec.n_frames, codec.black_index
    ((14, 8, 64), 14, 13)
    >>> corr = codec.decode(frames)  # the projector looking at itself
    >>> bool((corr.u_proj[0] == np.arange(64)).all())
    True
    """

    def __init__(self, params: GrayCodeParams) -> None:
        if not isinstance(params, GrayCodeParams):
            raise InputError(f"params: expected GrayCodeParams, got {type(params).__name__}")
        self._params = params
        labels: list[str] = []
        bit_frames: list[_BitFrame] = []

        def add_references() -> None:
            labels.extend(["white", "black"])

        if params.references == "first":
            add_references()
        for axis in params.axes:
            for bit in range(params.n_bits(axis) - 1, params.drop_lsb - 1, -1):
                index = len(labels)
                labels.append(f"{axis} bit {bit}")
                inverse_index = None
                if params.inverse:
                    inverse_index = len(labels)
                    labels.append(f"{axis} bit {bit} inverse")
                bit_frames.append(_BitFrame(axis, bit, index, inverse_index))
        if params.references == "last":
            add_references()
        self._labels = tuple(labels)
        self._bit_frames = tuple(bit_frames)
        self._white_index = labels.index("white")
        self._black_index = labels.index("black")
        self._plan = self._make_plan()

    def _make_plan(self) -> GrayPlan:
        p = self._params
        axes = []
        for axis in p.axes:
            frames = [bf for bf in self._bit_frames if bf.axis == axis]  # MSB first
            inverse = tuple(bf.inverse_index for bf in frames if bf.inverse_index is not None)
            axes.append(
                GrayAxisPlan(
                    axis,  # type: ignore[arg-type]
                    bit_frames=tuple(bf.index for bf in frames),
                    inverse_frames=inverse if p.inverse else None,
                    code_bits=p.n_bits(axis),
                    drop_lsb=int(p.drop_lsb),
                    extent_px=p.projector_size.width if axis == "u" else p.projector_size.height,
                )
            )
        settings = GrayDecodeSettings(
            method=p.method,  # type: ignore[arg-type]
            global_threshold=p.global_threshold,
            min_contrast=p.min_contrast,
            bounds_margin=float(p.bounds_margin),
            min_relative_contrast=p.min_relative_contrast,
            max_jump_px=float(p.max_jump_stripes * (1 << p.drop_lsb)) if p.max_jump_stripes is not None else None,
            uncertainty_per_px=UNIFORM_STD_PER_PX,
        )
        return GrayPlan(
            n_frames=len(self._labels),
            white_index=self._white_index,
            black_index=self._black_index,
            code=p.code,
            axes=tuple(axes),
            projector_size=p.projector_size,
            settings=settings,
        )

    # --- the Codec contract -----------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """``"gray"`` or ``"binary"``."""
        return self._params.code

    @property
    def params(self) -> GrayCodeParams:
        """The :class:`GrayCodeParams`."""
        return self._params

    @property
    def white_index(self) -> int:
        """Index of the all-white frame in projection order."""
        return self._white_index

    @property
    def black_index(self) -> int:
        """Index of the all-black frame in projection order (see :func:`~lightscan.decode.reorder_free_running`)."""
        return self._black_index

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame in projection order, e.g. ``"u bit 10"``, ``"u bit 10 inverse"``, ``"white"``."""
        return self._labels

    def _layout_summary(self) -> str:
        return f"{self._params.code} code, axes {self._params.axes}, inverse={self._params.inverse}"

    def kernel_plan(self) -> GrayPlan:
        """The frame layout and decode settings as the fast kernels take them.

        Returns
        -------
        GrayPlan
            Per axis the frame index of each projected bit (most significant first) and
            of its inverse, the code-space bits, the dropped bits and the projector
            extent; the white and black frames; the code; the resolved classification
            ("auto" decided), thresholds and masks (the jump limit in projector px).

        Examples
        --------
        >>> codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
        >>> axis = codec.kernel_plan().axes[0]
        >>> axis.bit_frames, axis.inverse_frames
        ((0, 2, 4, 6, 8, 10), (1, 3, 5, 7, 9, 11))
        """
        return self._plan

    def _codes(self, axis: str) -> np.ndarray:
        size = self.projector_size.width if axis == "u" else self.projector_size.height
        index = np.arange(size, dtype=np.int64)
        return gray_encode(index) if self._params.code == "gray" else index

    def generate(self) -> np.ndarray:
        """The frames to project.

        Returns
        -------
        frames : (T, Hp, Wp) uint8
            0 or 255, in the order of :meth:`frame_labels` (one channel: ``frame_channels == 1``).
        """
        height, width = self.projector_size.shape
        frames = np.zeros((self.n_frames, height, width), dtype=np.uint8)
        frames[self._white_index] = 255
        codes = {axis: self._codes(axis) for axis in self._params.axes}
        for bf in self._bit_frames:
            line = (((codes[bf.axis] >> bf.bit) & 1) * 255).astype(np.uint8)
            pattern = line[np.newaxis, :] if bf.axis == "u" else line[:, np.newaxis]
            frames[bf.index] = pattern
            if bf.inverse_index is not None:
                frames[bf.inverse_index] = 255 - pattern
        return frames

    def decode(self, captures: np.ndarray, *, backend: Literal["numba", "numpy"] = "numba") -> Correspondence:
        """Decode a capture stack into projector coordinates.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array, any integer or float dtype
            The frames in the order of :meth:`frame_labels` (DN, unchanged dtype). RGB
            stacks are converted to grey by :func:`~lightscan._core.colour.rgb_to_grey`
            (see :meth:`check_captures`).
        backend : {"numba", "numpy"}
            "numba" (default): the fused compiled kernel of
            :mod:`lightscan.decode.kernels`, identical results; "numpy": this readable
            reference implementation.

        Returns
        -------
        Correspondence
            ``u_proj`` / ``v_proj`` (float64, projector px, centre of the decoded
            stripe, NaN where invalid), ``valid``, ``contrast`` (float32 white -
            black, DN, everywhere) and ``uncertainty_px`` (float32, stripe width /
            sqrt(12), NaN where invalid). A pixel is invalid where the contrast is
            below ``min_contrast``, where any bit is uncertain ("bounds"), where a
            float frame is not finite, or where the decoded code lies beyond the
            projector (code space larger than the projector).

        Raises
        ------
        ShapeError
            If ``captures`` does not hold ``n_frames`` frames of shape (H, W) (grey) or
            (H, W, 3) (RGB).
        InputError
            For a boolean or non-numeric dtype.
        """
        check_choice(backend, ("numba", "numpy"), "backend")
        if backend == "numba":
            from lightscan.decode.kernels import decode_gray_fast

            return decode_gray_fast(self, captures)
        p = self._params
        stack = self.check_captures(captures)
        is_float = np.issubdtype(stack.dtype, np.floating)
        white = stack[self._white_index]
        black = stack[self._black_index]
        min_contrast = p.min_contrast if p.min_contrast is not None else default_min_contrast(stack.dtype)
        contrast, valid = contrast_mask(white, black, min_contrast)
        if p.min_relative_contrast is not None:
            valid &= ~spill_mask(contrast, valid, p.min_relative_contrast, SPILL_WINDOW_PX)

        method = p.method
        threshold = None
        white32 = black32 = None
        if method == "global":
            threshold = p.global_threshold
            if threshold is None:
                mid = (white.astype(np.float32) + black.astype(np.float32)) * np.float32(0.5)
                threshold = float(mid[valid].mean(dtype=np.float64)) if valid.any() else 0.0
        if method in ("per_pixel", "bounds"):
            white32 = white.astype(np.float32, copy=False)
            black32 = black.astype(np.float32, copy=False)

        stripe = 1 << p.drop_lsb
        centres: dict[str, np.ndarray] = {}
        widths: np.ndarray | None = None
        for axis in p.axes:
            size = self.projector_size.width if axis == "u" else self.projector_size.height
            code = np.zeros(white.shape, dtype=np.int32)
            binary_bit = np.zeros(white.shape, dtype=bool)
            for bf in (b for b in self._bit_frames if b.axis == axis):
                frame = stack[bf.index]
                inverse = stack[bf.inverse_index] if bf.inverse_index is not None else None
                bits, uncertain = classify(
                    method,
                    frame,
                    white=white32,
                    black=black32,
                    inverse=inverse,
                    threshold=threshold,
                    margin=p.bounds_margin,
                )
                if uncertain is not None:
                    valid &= ~uncertain
                if is_float:
                    valid &= np.isfinite(frame)
                    if inverse is not None:
                        valid &= np.isfinite(inverse)
                if p.code == "gray":
                    binary_bit ^= bits
                    bits = binary_bit
                code <<= 1
                code |= bits
            start = code << p.drop_lsb
            valid &= start < size
            end = np.minimum(start + (stripe - 1), size - 1)
            centres[axis] = (start + end) * 0.5
            width_px = end - start + 1
            widths = width_px if widths is None else np.maximum(widths, width_px)

        if p.max_jump_stripes is not None:
            for values in centres.values():
                valid &= ~jump_mask(values, valid, p.max_jump_stripes * stripe)
        invalid = ~valid
        u_proj = v_proj = None
        if "u" in centres:
            u_proj = centres["u"]
            u_proj[invalid] = np.nan
        if "v" in centres:
            v_proj = centres["v"]
            v_proj[invalid] = np.nan
        assert widths is not None
        uncertainty = widths.astype(np.float32) * np.float32(UNIFORM_STD_PER_PX)
        uncertainty[invalid] = np.nan
        return Correspondence(
            u_proj=u_proj,
            v_proj=v_proj,
            valid=valid,
            projector_size=self.projector_size,
            contrast=contrast,
            uncertainty_px=uncertainty,
        )

    # --- serialisation (``to_dict`` is the contract's: ``{"name": "gray" | "binary", **params.to_dict()}``) ------

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GrayCodeCodec:
        """Inverse of :meth:`to_dict`; a ``"name"`` must agree with ``"code"``.

        Raises
        ------
        InputError
            If the name is not "gray"/"binary" or disagrees with ``code``, or a key is unknown.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        kwargs = dict(data)
        name = kwargs.pop("name", None)
        if name is not None:
            check_choice(name, CODES, "name")
            code = kwargs.setdefault("code", name)
            if code != name:
                raise InputError(f"code: expected {name!r} to match name {name!r}, got {code!r}")
        return cls(GrayCodeParams.from_dict(kwargs))
