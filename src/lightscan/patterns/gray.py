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
from lightscan.patterns._sanity import binary_problems, reference_problems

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

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return float(c) if c is not None else default_min_contrast(dtype)

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        labels = self.frame_labels()
        problems, lit = reference_problems(
            sample, self._white_index, self._black_index, labels, self._sequence_min_contrast(dtype)
        )
        if problems:
            return problems
        return binary_problems(sample, self._white_index, self._black_index, lit, self.bit_frame_pairs(), labels)

    def bit_frame_pairs(self) -> tuple[tuple[int, int | None, int], ...]:
        """Each projected bit as (frame, inverse frame or ``None``, narrowest stripe in projector px).

        Bit ``k`` of the Gray code has stripes of ``2**(k + 1)`` px, of the binary code ``2**k`` px.
        """
        gray = self._params.code == "gray"
        return tuple((bf.index, bf.inverse_index, 1 << (bf.bit + 1 if gray else bf.bit)) for bf in self._bit_frames)

    def decode(
        self, captures: np.ndarray, *, backend: Literal["numba", "numpy"] = "numba", check: bool = True
    ) -> Correspondence:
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
        check : bool
            Refuse frames that do not behave as this codec's (:meth:`check_sequence`:
            white brighter than black, bit frames two-level, inverse pairs adding up);
            ``False`` skips the check.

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
        SequenceError
            With ``check=True``, for frames that do not fit the codec (names them).
        InputError
            For a boolean or non-numeric dtype.
        """
        check_choice(backend, ("numba", "numpy"), "backend")
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        if backend == "numba":
            from lightscan.decode.kernels import decode_gray_fast

            return decode_gray_fast(self, stack)
        p = self._params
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


# --- codes robust to global illumination (Gupta et al.) ---------------------------------------------------------------

#: The code families of :class:`RobustGrayCodec` (registry names).
ROBUST_CODES = ("xor02", "xor04", "maxminsw")
ROBUST_CLASSIFY = ("auto", "per_pixel", "inverse", "direct_global")

#: Bits of the stored max-min stripe-width code; longer axes use its reflection (same minimum width).
MAXMINSW_BITS = 10

#: Transition sequence of the stored 10-bit wide-stripe Gray code: the bit that changes between
#: column ``c`` and ``c + 1`` (digit ``k`` = bit of weight ``2**k``); column 0 has code 0. Built as a
#: staircase walk on the torus of two 5-bit cyclic Gray codes whose bits change at most every 4th
#: step (high 5 bits, low 5 bits, changing in turn): every stripe between two edges of a bit plane
#: is at least 6 px wide (see :func:`min_stripe_width`; the published optimum for 10 bits is 8 px).
_MAXMINSW_TRANSITIONS = (
    "8164527381609273516482705163927081645273816092735164827051639278605174826391705263817452609173826051"
    "7482639170526381745260917386527081649273516082735164927081635270816492735160827351649270816573826091"
    "7452638170526391748260517382609174526381705263917482605781639270516482735160927381645270816392705164"
    "8273516092738164527860917352608174526391708263517482609173526081745263917082635174869270516382705164"
    "9273816052738164927051638270516492738160527381697452608173526091748263517082639174526081735260917482"
    "6351708263975164827051639270816452738160927351648270516392708164527381609275638174526091738260517482"
    "6391705263817452609173826051748263917056827351649270816352708164927351608273516492708163527081649273"
    "5168705263917482605173826091745263817052639174826051738260917452638751609273816452708163927051648273"
    "5160927381645270816392705164827563917082635174826091735260817452639170826351748260917352608174569273"
    "8160527381649270516382705164927381605273816492705163827051697482635170826391745260817352609174826351"
    "70826391745260817352609"
)


#: Bit permutation that extends the 10-bit wide-stripe code to more bits: the second half of an
#: ``n + 1``-bit code is the ``n``-bit code with its bits permuted (higher bits kept), translated to
#: start where the first half ends, plus bit ``n``. With this permutation no stripe narrower than
#: 6 px appears where the halves meet up to 12 bits (4096 px; 5 px at 13 bits).
_MAXMINSW_EXTEND_PERMUTATION = (9, 4, 8, 6, 0, 1, 7, 2, 3, 5)


def _permute_bits(codes: np.ndarray, permutation: tuple[int, ...]) -> np.ndarray:
    out = np.zeros_like(codes)
    for bit, target in enumerate(permutation):
        out |= ((codes >> bit) & 1) << target
    return out


def _maxminsw_codes(n_bits: int) -> np.ndarray:
    """Codewords ``(2**n_bits,)`` of the wide-stripe Gray code (``n_bits >= 10``)."""
    flips = np.frombuffer(_MAXMINSW_TRANSITIONS.encode(), dtype=np.uint8) - ord("0")
    codes = np.zeros(1 << MAXMINSW_BITS, dtype=np.int64)
    codes[1:] = np.bitwise_xor.accumulate(np.left_shift(1, flips.astype(np.int64)))
    bits = MAXMINSW_BITS
    while bits < n_bits:
        permutation = _MAXMINSW_EXTEND_PERMUTATION + tuple(range(MAXMINSW_BITS, bits))
        second = (_permute_bits(codes, permutation) ^ codes[-1]) | (1 << bits)
        codes = np.concatenate([codes, second])
        bits += 1
    return codes


def robust_code_table(code: str, n_bits: int) -> np.ndarray:
    """The codeword of every column (or row) of a code robust to global illumination.

    ================  =====================================================================
    code              codeword of column ``c`` (``g = gray_encode(c)``, bits by weight)
    ================  =====================================================================
    ``"xor02"``       bit 0 of ``g`` as is; every other bit XOR bit 0 (all frames have
                      stripes of 2 px: short-range global light is the same in a frame
                      and in its inverse)
    ``"xor04"``       bits 0 and 1 of ``g`` as is; every higher bit XOR bit 1 (stripes of
                      2-4 px)
    ``"maxminsw"``    a Gray code with wide stripes only (none narrower than 6 px between
                      two edges; a plain Gray code has 2 px): robust to defocus and
                      subsurface scattering, which wash out narrow stripes
    ================  =====================================================================

    Neighbouring columns of ``"maxminsw"`` differ in one bit (a Gray code); the XOR codes
    are decoded by undoing the XOR, then as a Gray code.

    Parameters
    ----------
    code : {"xor02", "xor04", "maxminsw"}
    n_bits : int
        Bits of the code space (``2**n_bits`` columns), 2..30; ``"maxminsw"`` has at least
        10 (:data:`MAXMINSW_BITS`).

    Returns
    -------
    (2**n_bits,) int64
        Distinct codewords, index = column.

    Raises
    ------
    InputError
        For an unknown code or a bit count out of range.

    Examples
    --------
    >>> robust_code_table("xor02", 3).tolist()
    [0, 7, 5, 2, 6, 1, 3, 4]
    """
    check_choice(code, ROBUST_CODES, "code")
    if isinstance(n_bits, bool) or not isinstance(n_bits, (int, np.integer)) or not 2 <= n_bits <= 30:
        raise InputError(f"n_bits: expected an integer in [2, 30], got {n_bits!r}")
    n = int(n_bits)
    if code == "maxminsw":
        return _maxminsw_codes(max(n, MAXMINSW_BITS))
    g = gray_encode(np.arange(1 << n, dtype=np.int64))
    base_bit = 0 if code == "xor02" else 1
    base = (g >> base_bit) & 1
    high = ((1 << n) - 1) & ~((1 << (base_bit + 1)) - 1)
    return g ^ (base * high)


def min_stripe_width(codes: np.ndarray) -> int:
    """The narrowest stripe of any bit plane of ``codes`` (columns in order), in px.

    A stripe is a run of equal bit values between two changes of the plane; the first and the
    last run of each plane are cut by the projector's edge and are not counted. Planes that
    change at most once have no such stripe; if none has one the result is ``len(codes)``.

    Examples
    --------
    >>> min_stripe_width(gray_encode(np.arange(16)))
    2
    """
    c = np.asarray(codes, dtype=np.int64)
    n_bits = max(1, int(c.max()).bit_length())
    narrowest = len(c)
    for bit in range(n_bits):
        plane = (c >> bit) & 1
        edges = np.flatnonzero(np.diff(plane)) + 1
        if edges.size >= 2:
            narrowest = min(narrowest, int(np.diff(edges).min()))
    return narrowest


@dataclass(frozen=True)
class RobustGrayParams:
    """Parameters of a stripe code robust to global illumination (XOR-02, XOR-04, max-min-SW).

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels.
    code : {"xor02", "xor04", "maxminsw"}
        The code (see :func:`robust_code_table`).
    axes : {"u", "v", "uv"}
        Encode projector columns, rows, or both (columns first).
    inverse : bool
        Project the inverse of each bit frame right after it (default True; the XOR
        codes are meant to be decoded against their inverses).
    classify : {"auto", "per_pixel", "inverse", "direct_global"}
        Pixel classification: "auto" is "inverse" with inverse frames, else
        "per_pixel"; "direct_global" (inverse frames needed) separates direct and global
        light from the finest bit planes and applies the rules of
        :func:`lightscan.decode.separation.classify_direct_global` (uncertain bits mask
        the pixel).
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN); ``None`` is 4 % of the dtype's full scale.
        For "direct_global" it is also the least direct light a bit needs.
    max_jump_stripes : float or None
        Pixels next to a jump of the decoded coordinate larger than this many projector
        px are masked (as for the Gray code); ``None`` disables.

    Frame order for each axis: every projected bit plane from the highest weight down, each
    followed by its inverse; then white and black. Bit planes that are constant across the
    projector (``"maxminsw"`` on a projector narrower than 1024 px) are not projected.
    """

    projector_size: ImageSize
    code: Literal["xor02", "xor04", "maxminsw"] = "xor04"
    axes: Literal["u", "v", "uv"] = "u"
    inverse: bool = True
    classify: Literal["auto", "per_pixel", "inverse", "direct_global"] = "auto"
    min_contrast: float | None = None
    max_jump_stripes: float | None = 4.0

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        check_choice(self.code, ROBUST_CODES, "code")
        check_choice(self.axes, AXES, "axes")
        if not isinstance(self.inverse, (bool, np.bool_)):
            raise InputError(f"inverse: expected True or False, got {self.inverse!r}")
        check_choice(self.classify, ROBUST_CLASSIFY, "classify")
        if self.classify in ("inverse", "direct_global") and not self.inverse:
            raise InputError(f"classify: {self.classify!r} needs inverse frames (inverse=True), got inverse=False")
        for axis in self.axes:
            size = self.projector_size.width if axis == "u" else self.projector_size.height
            if size < 4:
                raise InputError(f"projector_size: expected at least 4 px along {axis}, got {size}")
        c = self.min_contrast
        if c is not None and (
            isinstance(c, bool) or not isinstance(c, (int, float, np.integer, np.floating)) or not np.isfinite(c)
        ):
            raise InputError(f"min_contrast: expected a finite number (DN) or None, got {c!r}")
        j = self.max_jump_stripes
        if j is not None and (
            isinstance(j, bool) or not isinstance(j, (int, float, np.integer, np.floating)) or not j > 0
        ):
            raise InputError(f"max_jump_stripes: expected a number > 0 (projector px) or None, got {j!r}")

    @property
    def method(self) -> str:
        """The classification actually used ("auto" resolved)."""
        if self.classify == "auto":
            return "inverse" if self.inverse else "per_pixel"
        return self.classify

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``projector_size`` as a dict)."""
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobustGrayParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``projector_size`` is missing or a key is unknown (lists the valid keys).
        """
        return params_from_dict(cls, data)


@dataclass(frozen=True)
class _RobustAxis:
    axis: str
    codes: np.ndarray  # (size,) codeword per column / row
    lookup: np.ndarray  # (2**n_bits,) column of each codeword, -1 where none
    bits: tuple[int, ...]  # projected bit weights, highest first
    frames: tuple[int, ...]  # frame index of each projected bit
    inverse_frames: tuple[int, ...] | None
    fine: tuple[int, ...]  # positions (into ``bits``) of the two finest bit planes
    stripes_px: tuple[int, ...]  # narrowest stripe of each projected bit plane (projector px)


class RobustGrayCodec(Codec):
    """Stripe codes robust to global illumination: XOR-02, XOR-04 and max-min stripe width.

    Gupta et al. showed that long-range global light (interreflections) spoils the wide
    stripes of a Gray code and short-range global light (subsurface scattering, defocus)
    its narrow ones; the XOR codes have only narrow stripes, the max-min-SW code only wide
    ones (6 px here; the optimum Gupta et al. used, from Goddyn and Gvozdjak, is 8 px for
    10 bits). Decoded with :meth:`decode` (NumPy); combine them with
    :class:`~lightscan.patterns.ensemble.EnsembleCodec`.

    Parameters
    ----------
    params : RobustGrayParams

    References
    ----------
    M. Gupta, A. Agrawal, A. Veeraraghavan, S. G. Narasimhan, "Structured light 3D
    scanning in the presence of global illumination", CVPR 2011.

    Examples
    --------
    >>> codec = RobustGrayCodec(RobustGrayParams(ImageSize(64, 8), code="xor02"))
    >>> codec.n_frames, codec.frame_labels()[:3]
    (14, ('u bit 5', 'u bit 5 inverse', 'u bit 4'))
    >>> bool((codec.decode(codec.generate()).u_proj[0] == np.arange(64)).all())
    True
    """

    def __init__(self, params: RobustGrayParams) -> None:
        if not isinstance(params, RobustGrayParams):
            raise InputError(f"params: expected RobustGrayParams, got {type(params).__name__}")
        self._params = params
        labels: list[str] = []
        axes: list[_RobustAxis] = []
        for axis in params.axes:
            size = params.projector_size.width if axis == "u" else params.projector_size.height
            table = robust_code_table(params.code, n_code_bits(size))
            codes = table[:size]
            n_bits = int(table.max()).bit_length()
            bits = tuple(b for b in range(n_bits - 1, -1, -1) if np.ptp((codes >> b) & 1) > 0)
            frames: list[int] = []
            inverse_frames: list[int] = []
            for b in bits:
                frames.append(len(labels))
                labels.append(f"{axis} bit {b}")
                if params.inverse:
                    inverse_frames.append(len(labels))
                    labels.append(f"{axis} bit {b} inverse")
            lookup = np.full(1 << n_bits, -1, dtype=np.int64)
            lookup[codes] = np.arange(size)
            changes = [int(np.count_nonzero(np.diff((codes >> b) & 1))) for b in bits]
            fine = tuple(sorted(np.argsort(changes, kind="stable")[::-1][:2].tolist()))
            stripes = tuple(min_stripe_width(((codes >> b) & 1) << b) for b in bits)
            axes.append(
                _RobustAxis(
                    axis,
                    codes,
                    lookup,
                    bits,
                    tuple(frames),
                    tuple(inverse_frames) if params.inverse else None,
                    fine,
                    stripes,
                )
            )
        labels.extend(["white", "black"])
        self._labels = tuple(labels)
        self._axes = tuple(axes)

    # --- the Codec contract -----------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """``"xor02"``, ``"xor04"`` or ``"maxminsw"``."""
        return self._params.code

    @property
    def params(self) -> RobustGrayParams:
        """The :class:`RobustGrayParams`."""
        return self._params

    @property
    def white_index(self) -> int:
        """Index of the all-white frame (second to last)."""
        return len(self._labels) - 2

    @property
    def black_index(self) -> int:
        """Index of the all-black frame (last)."""
        return len(self._labels) - 1

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame, e.g. ``"u bit 9"``, ``"u bit 9 inverse"``, ``"white"``, ``"black"``."""
        return self._labels

    def _layout_summary(self) -> str:
        return f"{self._params.code} code, axes {self._params.axes}, inverse={self._params.inverse}"

    def codewords(self, axis: Literal["u", "v"] = "u") -> np.ndarray:
        """The codeword of every projector column (``"u"``) or row (``"v"``), ``(size,)`` int64.

        Raises
        ------
        InputError
            If the codec does not decode ``axis``.
        """
        for a in self._axes:
            if a.axis == axis:
                return a.codes.copy()
        raise InputError(f"axis: expected one of {list(self._params.axes)}, got {axis!r}")

    def bit_frame_pairs(self) -> tuple[tuple[int, int | None, int], ...]:
        """Each projected bit plane as (frame, inverse frame or ``None``, narrowest stripe in projector px)."""
        out = []
        for a in self._axes:
            for k, index in enumerate(a.frames):
                inverse = a.inverse_frames[k] if a.inverse_frames is not None else None
                out.append((index, inverse, a.stripes_px[k]))
        return tuple(out)

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return float(c) if c is not None else default_min_contrast(dtype)

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        labels = self.frame_labels()
        problems, lit = reference_problems(
            sample, self.white_index, self.black_index, labels, self._sequence_min_contrast(dtype)
        )
        if problems:
            return problems
        return binary_problems(sample, self.white_index, self.black_index, lit, self.bit_frame_pairs(), labels)

    def generate(self) -> np.ndarray:
        """The frames to project, ``(T, Hp, Wp)`` uint8 (0 or 255), in the order of :meth:`frame_labels`."""
        height, width = self.projector_size.shape
        frames = np.zeros((self.n_frames, height, width), dtype=np.uint8)
        frames[self.white_index] = 255
        for a in self._axes:
            for k, (b, index) in enumerate(zip(a.bits, a.frames, strict=True)):
                line = (((a.codes >> b) & 1) * 255).astype(np.uint8)
                pattern = line[np.newaxis, :] if a.axis == "u" else line[:, np.newaxis]
                frames[index] = pattern
                if a.inverse_frames is not None:
                    frames[a.inverse_frames[k]] = 255 - pattern
        return frames

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode a capture stack into projector coordinates.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array, any integer or float dtype (DN)
            The frames in the order of :meth:`frame_labels`.
        check : bool
            Refuse frames that do not behave as this codec's (:meth:`check_sequence`);
            ``False`` skips the check.

        Returns
        -------
        Correspondence
            ``u_proj`` / ``v_proj`` (float64, projector px, NaN where invalid), ``valid``,
            ``contrast`` (float32 white - black, DN) and ``uncertainty_px`` (1 / sqrt(12)
            px where valid). A pixel is invalid where the contrast is below
            ``min_contrast``, where a bit is uncertain ("direct_global"), where the
            codeword names no projector column, or next to a jump (``max_jump_stripes``).

        Raises
        ------
        SequenceError
            With ``check=True``, for frames that do not fit the codec (names them).
        ShapeError, InputError
            As :meth:`check_captures`.
        """
        from lightscan.decode.separation import classify_direct_global, separate_direct_global

        p = self._params
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        white, black = stack[self.white_index], stack[self.black_index]
        min_contrast = p.min_contrast if p.min_contrast is not None else default_min_contrast(stack.dtype)
        contrast, valid = contrast_mask(white, black, min_contrast)
        if np.issubdtype(stack.dtype, np.floating):
            valid &= np.isfinite(stack).all(axis=0)
        method = p.method
        white32 = white.astype(np.float32, copy=False)
        black32 = black.astype(np.float32, copy=False)
        coords: dict[str, np.ndarray] = {}
        for a in self._axes:
            word = np.zeros(white.shape, dtype=np.int64)
            separation = None
            if method == "direct_global":
                assert a.inverse_frames is not None
                fine = [a.frames[k] for k in a.fine] + [a.inverse_frames[k] for k in a.fine]
                separation = separate_direct_global(stack[fine])
            for k, b in enumerate(a.bits):
                frame = stack[a.frames[k]]
                inverse = stack[a.inverse_frames[k]] if a.inverse_frames is not None else None
                if separation is not None:
                    assert inverse is not None
                    bits, uncertain = classify_direct_global(frame, inverse, separation, float(min_contrast))
                    valid &= ~uncertain
                else:
                    bits, _ = classify(method, frame, white=white32, black=black32, inverse=inverse)
                word |= bits.astype(np.int64) << b
            column = a.lookup[word]
            valid &= column >= 0
            coords[a.axis] = column.astype(np.float64)
        if p.max_jump_stripes is not None:
            for values in coords.values():
                valid &= ~jump_mask(values, valid, float(p.max_jump_stripes))
        for values in coords.values():
            values[~valid] = np.nan
        uncertainty = np.where(valid, np.float32(UNIFORM_STD_PER_PX), np.float32(np.nan)).astype(np.float32)
        return Correspondence(
            u_proj=coords.get("u"),
            v_proj=coords.get("v"),
            valid=valid,
            projector_size=self.projector_size,
            contrast=contrast,
            uncertainty_px=uncertainty,
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobustGrayCodec:
        """Inverse of :meth:`to_dict`; a ``"name"`` must agree with ``"code"``.

        Raises
        ------
        InputError
            If the name is not a robust code or disagrees with ``code``, or a key is unknown.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        kwargs = dict(data)
        name = kwargs.pop("name", None)
        if name is not None:
            check_choice(name, ROBUST_CODES, "name")
            code = kwargs.setdefault("code", name)
            if code != name:
                raise InputError(f"code: expected {name!r} to match name {name!r}, got {code!r}")
        return cls(RobustGrayParams.from_dict(kwargs))
