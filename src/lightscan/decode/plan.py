"""The decoding plan of a binary / Gray-code sequence: what the fast kernels are told about the frames.

A codec (``GrayCodeCodec.kernel_plan()``) describes its frames as a :class:`GrayPlan`:
for each decoded axis the frame index of every projected bit (most significant first)
and of its inverse, the size of the code space and the dropped least significant bits,
the projector extent; the indices of the all-white and all-black frames; Gray or plain
binary code; and the settings of the decoding (:class:`GrayDecodeSettings`). The kernels
of :mod:`lightscan.decode.kernels` decode from the plan alone, so they never parse frame
labels and never depend on the codec classes.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize

__all__ = [
    "GRAY_METHODS",
    "UNIFORM_STD_PER_PX",
    "GrayAxisPlan",
    "GrayDecodeSettings",
    "GrayPlan",
    "GrayPlanSource",
]

#: Pixel classifications the Gray kernels implement (see :mod:`lightscan.decode.binarize`).
GRAY_METHODS = ("inverse", "per_pixel", "global", "bounds")
#: Standard deviation of a uniform distribution over a stripe one pixel wide (px).
UNIFORM_STD_PER_PX = 1.0 / math.sqrt(12.0)


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value: object) -> bool:
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
    )


@dataclass(frozen=True)
class GrayAxisPlan:
    """The frames of one decoded axis.

    ================ ======= ==================================================================
    attribute        unit    meaning
    ================ ======= ==================================================================
    axis             --      ``"u"`` (projector columns) or ``"v"`` (rows)
    bit_frames       --      frame index of each projected bit, most significant first
    inverse_frames   --      frame index of each bit's inverse (same order), or ``None``
    code_bits        bit     bits of the code space (``ceil(log2(extent_px))``), projected or not
    drop_lsb         bit     least significant bits not projected (``code_bits - len(bit_frames)``)
    extent_px        px      projector width (``u``) or height (``v``)
    ================ ======= ==================================================================
    """

    axis: Literal["u", "v"]
    bit_frames: tuple[int, ...]
    inverse_frames: tuple[int, ...] | None
    code_bits: int
    drop_lsb: int
    extent_px: int

    def __post_init__(self) -> None:
        if self.axis not in ("u", "v"):
            raise InputError(f"GrayAxisPlan.axis: expected 'u' or 'v', got {self.axis!r}")
        if not _is_int(self.code_bits) or not 1 <= self.code_bits <= 30:
            raise InputError(f"GrayAxisPlan.code_bits: expected an integer in [1, 30], got {self.code_bits!r}")
        if not _is_int(self.drop_lsb) or not 0 <= self.drop_lsb < self.code_bits:
            raise InputError(
                f"GrayAxisPlan.drop_lsb: expected an integer in [0, {self.code_bits - 1}], got {self.drop_lsb!r}"
            )
        if not _is_int(self.extent_px) or not 1 <= self.extent_px <= 1 << self.code_bits:
            raise InputError(
                f"GrayAxisPlan.extent_px: expected an integer in [1, {1 << self.code_bits}] "
                f"({self.code_bits} code bits), got {self.extent_px!r}"
            )
        n = self.code_bits - self.drop_lsb
        for name in ("bit_frames", "inverse_frames"):
            value = getattr(self, name)
            if value is None and name == "inverse_frames":
                continue
            if not isinstance(value, tuple) or len(value) != n or not all(_is_int(i) and i >= 0 for i in value):
                raise InputError(
                    f"GrayAxisPlan.{name}: expected a tuple of {n} frame indices >= 0 "
                    f"({self.code_bits} code bits - {self.drop_lsb} dropped), got {value!r}"
                )

    @property
    def n_bits(self) -> int:
        """Projected bits (``code_bits - drop_lsb``)."""
        return self.code_bits - self.drop_lsb

    @property
    def stripe_px(self) -> int:
        """Width of the stripe one decoded code names (``2 ** drop_lsb`` projector px)."""
        return 1 << self.drop_lsb


@dataclass(frozen=True)
class GrayDecodeSettings:
    """How the bits are classified and which pixels are masked.

    ===================== ====== ============================================================
    attribute             unit   meaning
    ===================== ====== ============================================================
    method                --     ``"inverse"``, ``"per_pixel"``, ``"global"`` or ``"bounds"``
                                 (:mod:`lightscan.decode.binarize`; no ``"auto"`` here)
    global_threshold      DN     threshold of ``"global"``; ``None``: the mean of
                                 ``(white + black) / 2`` over the pixels that pass the
                                 contrast and spill masks
    min_contrast          DN     smallest accepted ``white - black``; ``None``: 4 % of the
                                 capture dtype's full scale
    bounds_margin         --     ``"bounds"``: half-width of the uncertain band as a fraction
                                 of the contrast, in [0, 0.5)
    min_relative_contrast --     spill mask: smallest accepted fraction of the largest
                                 contrast within the spill window; ``None`` disables
    max_jump_px           px     jump mask: largest change of the decoded coordinate between
                                 4-neighbours; ``None`` disables
    uncertainty_per_px    --     standard deviation of the coordinate per px of stripe width
                                 (``1 / sqrt(12)``: uniform over the stripe)
    ===================== ====== ============================================================
    """

    method: Literal["inverse", "per_pixel", "global", "bounds"]
    global_threshold: float | None = None
    min_contrast: float | None = None
    bounds_margin: float = 0.1
    min_relative_contrast: float | None = 0.25
    max_jump_px: float | None = 4.0
    uncertainty_per_px: float = UNIFORM_STD_PER_PX

    def __post_init__(self) -> None:
        if self.method not in GRAY_METHODS:
            listed = ", ".join(repr(m) for m in GRAY_METHODS)
            raise InputError(f"GrayDecodeSettings.method: expected one of {listed}, got {self.method!r}")
        for name in ("global_threshold", "min_contrast"):
            value = getattr(self, name)
            if value is not None and not _is_number(value):
                raise InputError(f"GrayDecodeSettings.{name}: expected a finite number (DN) or None, got {value!r}")
        if not _is_number(self.bounds_margin) or not 0 <= self.bounds_margin < 0.5:
            raise InputError(
                f"GrayDecodeSettings.bounds_margin: expected a number in [0, 0.5), got {self.bounds_margin!r}"
            )
        r = self.min_relative_contrast
        if r is not None and (not _is_number(r) or not 0 < r < 1):
            raise InputError(
                f"GrayDecodeSettings.min_relative_contrast: expected a number in (0, 1) or None, got {r!r}"
            )
        j = self.max_jump_px
        if j is not None and (not _is_number(j) or not j > 0):
            raise InputError(f"GrayDecodeSettings.max_jump_px: expected a number > 0 (px) or None, got {j!r}")
        if not _is_number(self.uncertainty_per_px) or not self.uncertainty_per_px > 0:
            raise InputError(
                f"GrayDecodeSettings.uncertainty_per_px: expected a number > 0, got {self.uncertainty_per_px!r}"
            )


@dataclass(frozen=True)
class GrayPlan:
    """Everything the Gray kernels need to decode a capture stack.

    ================ ======= ==================================================================
    attribute        unit    meaning
    ================ ======= ==================================================================
    n_frames         --      frames of the sequence
    white_index      --      index of the all-white frame
    black_index      --      index of the all-black frame
    code             --      ``"gray"`` (reflected Gray code) or ``"binary"``
    axes             --      one :class:`GrayAxisPlan` per decoded axis (1 or 2, distinct), in
                             the order of the outputs
    projector_size   px      the projector (its width / height are the axes' extents)
    settings         --      :class:`GrayDecodeSettings`
    ================ ======= ==================================================================

    Examples
    --------
    Four bits of the columns of a 16 x 4 projector, each followed by its inverse, then
    white and black:

    >>> axis = GrayAxisPlan("u", (0, 2, 4, 6), (1, 3, 5, 7), code_bits=4, drop_lsb=0, extent_px=16)
    >>> plan = GrayPlan(10, 8, 9, "gray", (axis,), ImageSize(16, 4), GrayDecodeSettings("inverse"))
    >>> plan.axis_names, plan.describe()
    ('u', 'gray code, axes u, inverse=True')
    """

    n_frames: int
    white_index: int
    black_index: int
    code: Literal["gray", "binary"]
    axes: tuple[GrayAxisPlan, ...]
    projector_size: ImageSize
    settings: GrayDecodeSettings

    def __post_init__(self) -> None:
        if not _is_int(self.n_frames) or self.n_frames < 3:
            raise InputError(f"GrayPlan.n_frames: expected an integer >= 3, got {self.n_frames!r}")
        for name in ("white_index", "black_index"):
            value = getattr(self, name)
            if not _is_int(value) or not 0 <= value < self.n_frames:
                raise InputError(f"GrayPlan.{name}: expected an integer in [0, {self.n_frames - 1}], got {value!r}")
        if self.code not in ("gray", "binary"):
            raise InputError(f"GrayPlan.code: expected 'gray' or 'binary', got {self.code!r}")
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(
                f"GrayPlan.projector_size: expected an ImageSize, got {type(self.projector_size).__name__}"
            )
        if not isinstance(self.settings, GrayDecodeSettings):
            raise InputError(f"GrayPlan.settings: expected GrayDecodeSettings, got {type(self.settings).__name__}")
        names = "".join(a.axis for a in self.axes) if isinstance(self.axes, tuple) else ""
        if (
            not isinstance(self.axes, tuple)
            or not all(isinstance(a, GrayAxisPlan) for a in self.axes)
            or names not in ("u", "v", "uv", "vu")
        ):
            raise InputError(f"GrayPlan.axes: expected 1 or 2 GrayAxisPlan of distinct axes, got {self.axes!r}")
        for a in self.axes:
            extent = self.projector_size.width if a.axis == "u" else self.projector_size.height
            if a.extent_px != extent:
                raise InputError(
                    f"GrayPlan.axes: axis {a.axis!r} expected extent_px {extent} (projector {self.projector_size}), "
                    f"got {a.extent_px}"
                )
            if self.settings.method == "inverse" and a.inverse_frames is None:
                raise InputError(f"GrayPlan.settings: method 'inverse' needs inverse frames, axis {a.axis!r} has none")
        used = [self.white_index, self.black_index]
        for a in self.axes:
            used += list(a.bit_frames) + list(a.inverse_frames or ())
        if len(set(used)) != len(used) or max(used) >= self.n_frames:
            raise InputError(
                f"GrayPlan: expected distinct frame indices in [0, {self.n_frames - 1}], got {sorted(used)}"
            )

    @property
    def axis_names(self) -> str:
        """The decoded axes in output order, e.g. ``"uv"``."""
        return "".join(a.axis for a in self.axes)

    @property
    def has_inverse(self) -> bool:
        """Whether every bit frame has an inverse frame."""
        return all(a.inverse_frames is not None for a in self.axes)

    def describe(self) -> str:
        """A short summary for messages, e.g. ``"gray code, axes u, inverse=True"``."""
        return f"{self.code} code, axes {self.axis_names}, inverse={self.has_inverse}"


class GrayPlanSource(ABC):
    """A Gray/binary codec as the kernels of :mod:`lightscan.decode.kernels` see it.

    The kernels take a :class:`GrayPlan` or an instance of this class (``GrayCodeCodec``):
    they validate the captures with its :meth:`check_captures`, decode with its
    :meth:`kernel_plan`, and hand dtypes they are not compiled for to its NumPy reference
    ``decode(..., backend="numpy")``.
    """

    @abstractmethod
    def kernel_plan(self) -> GrayPlan:
        """The plan of this codec's frames."""

    @abstractmethod
    def check_captures(self, captures: np.ndarray, *, image_size: ImageSize | None = None) -> np.ndarray:
        """The validated (grey) capture stack ``(T, H, W)``."""

    @abstractmethod
    def decode(self, captures: np.ndarray, *, backend: Literal["numba", "numpy"] = "numba") -> Correspondence:
        """Decode a capture stack; ``backend="numpy"`` is the reference implementation."""
