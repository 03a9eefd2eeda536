"""N-ary stripe codes (Horn & Kiryati): K frames of N grey levels encode N**K stripes.

Each projector column belongs to one of ``S = N**K`` stripes; stripe ``s`` shows digit
``k`` of its code word as grey level ``round(255 * d / (N - 1))`` in frame ``k``. The code
words follow the reflected N-ary Gray order: neighbouring stripes differ in one digit by
one level, so a camera pixel that straddles a stripe edge decodes to one of the two
stripes, never to a distant one.

The camera does not see the projected grey levels as they were sent (projector gamma,
camera response). The sequence therefore carries the all-white and all-black frames and
one flat frame per intermediate grey level; every pixel normalizes each digit frame by
its own black and white, ``n = (I - I_black) / (I_white - I_black)``, and takes the
nearest of its own calibrated levels ``(I_level - I_black) / (I_white - I_black)``.

Frame order: the K digit frames (most significant first), ``"white"``, ``"black"``, then
``"grey level 1"`` .. ``"grey level N-2"``. With the defaults (3 digits of 4 levels) that
is 3 + 2 + 2 = 7 frames for 64 stripes.

The decoded coordinate is the stripe centre (projector px); its quantization error is
uniform over the stripe: standard deviation ``stripe width / sqrt(12)``, reported as
``uncertainty_px``. Only columns (u) are encoded.

Examples
--------
>>> codec = NaryCodec(NaryParams(ImageSize(64, 8)))
>>> codec.n_frames, codec.n_stripes
(7, 64)
>>> corr = codec.decode(codec.generate())
>>> bool(corr.valid.all()), float(corr.u_proj[0, 5])
(True, 5.0)
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.filters import jump_mask
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import _frames, _pct, reference_problems

__all__ = ["NaryCodec", "NaryParams", "nary_gray_codes", "stripe_edges"]

#: A calibration grey frame must be brighter than the next darker one at this fraction of the lit pixels.
MIN_MONOTONIC_FRACTION = 0.9


def nary_gray_codes(n_levels: int, n_digits: int) -> np.ndarray:
    """The reflected N-ary Gray code: ``(N**K, K)`` int digits, most significant first.

    Row ``s`` is the code word of stripe ``s``; rows ``s`` and ``s + 1`` differ in one
    digit by one.

    Examples
    --------
    >>> nary_gray_codes(3, 2).tolist()
    [[0, 0], [0, 1], [0, 2], [1, 2], [1, 1], [1, 0], [2, 0], [2, 1], [2, 2]]
    """
    codes = np.zeros((1, 0), dtype=np.int64)
    for _ in range(n_digits):
        blocks = [
            np.column_stack([np.full(len(codes), a), codes if a % 2 == 0 else codes[::-1]]) for a in range(n_levels)
        ]
        codes = np.concatenate(blocks).astype(np.int64)
    return codes


def stripe_edges(width: int, n_stripes: int) -> np.ndarray:
    """``(S + 1,)`` first projector column of each stripe (and ``width`` at the end): ``ceil(s * width / S)``."""
    s = np.arange(n_stripes + 1, dtype=np.int64)
    return -((-s * width) // n_stripes)


def _check_int(value: Any, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise InputError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class NaryParams:
    """Parameters of an N-ary stripe code.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels.
    n_levels : int
        Grey levels per frame, N >= 2 (2 is the plain Gray code).
    n_digits : int
        Digit frames, K >= 1; ``N**K`` stripes, at most the projector width.
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN); ``None``: 4 % of the dtype's full scale.
    max_jump_stripes : float or None
        Pixels next to a jump of the decoded u larger than this many stripe widths (between
        4-neighbours) are masked: at depth edges the lens blur mixes two surfaces and a pixel
        may read digits of both (see :func:`lightscan.decode.filters.jump_mask`). Default 4;
        ``None`` disables.
    """

    projector_size: ImageSize
    n_levels: int = 4
    n_digits: int = 3
    min_contrast: float | None = None
    max_jump_stripes: float | None = 4.0

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        object.__setattr__(self, "n_levels", _check_int(self.n_levels, "n_levels", 2))
        object.__setattr__(self, "n_digits", _check_int(self.n_digits, "n_digits", 1))
        if self.n_levels > 255:
            raise InputError(f"n_levels: expected at most 255 distinct grey levels, got {self.n_levels}")
        stripes = self.n_levels**self.n_digits
        if stripes > self.projector_size.width:
            raise InputError(
                f"n_digits: {self.n_levels}**{self.n_digits} = {stripes} stripes exceed the projector width "
                f"{self.projector_size.width} px; expected at most one stripe per column"
            )
        if self.min_contrast is not None:
            c = self.min_contrast
            if isinstance(c, bool) or not isinstance(c, (int, float, np.integer, np.floating)) or not np.isfinite(c):
                raise InputError(f"min_contrast: expected a finite number (DN) or None, got {c!r}")
        j = self.max_jump_stripes
        if j is not None and (
            isinstance(j, bool) or not isinstance(j, (int, float, np.integer, np.floating)) or not 0 < j < np.inf
        ):
            raise InputError(f"max_jump_stripes: expected a number > 0 or None, got {j!r}")

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NaryParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


class NaryCodec(Codec):
    """N-ary Gray-ordered stripes with per-pixel grey-level calibration (see the module docstring)."""

    NAME = "nary"
    PARAMS = NaryParams

    def __init__(self, params: NaryParams) -> None:
        if not isinstance(params, NaryParams):
            raise InputError(f"params: expected NaryParams, got {type(params).__name__}")
        self._params = params
        self._codes = nary_gray_codes(params.n_levels, params.n_digits)
        weights = params.n_levels ** np.arange(params.n_digits - 1, -1, -1, dtype=np.int64)
        self._weights = weights
        self._stripe_of_value = np.empty(len(self._codes), dtype=np.int64)
        self._stripe_of_value[self._codes @ weights] = np.arange(len(self._codes))
        edges = stripe_edges(params.projector_size.width, len(self._codes))
        self._edges = edges
        self._centres = (edges[:-1] + edges[1:] - 1) / 2.0
        self._sigma = ((edges[1:] - edges[:-1]) / math.sqrt(12.0)).astype(np.float32)

    # --- layout -------------------------------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> NaryParams:
        return self._params

    @property
    def n_stripes(self) -> int:
        """Number of stripes, ``n_levels ** n_digits``."""
        return len(self._codes)

    @property
    def grey_levels(self) -> tuple[int, ...]:
        """The projected drive levels (0..255) of the N grey levels, darkest first."""
        n = self._params.n_levels
        return tuple(round(255 * j / (n - 1)) for j in range(n))

    def stripe_centres(self) -> np.ndarray:
        """``(S,)`` projector u of each stripe centre (px)."""
        return self._centres.copy()

    def frame_labels(self) -> tuple[str, ...]:
        k, n = self._params.n_digits, self._params.n_levels
        digits = tuple(f"u digit {d}" for d in range(k - 1, -1, -1))
        return (*digits, "white", "black", *tuple(f"grey level {j}" for j in range(1, n - 1)))

    @property
    def white_index(self) -> int:
        return self._params.n_digits

    @property
    def black_index(self) -> int:
        return self._params.n_digits + 1

    def _layout_summary(self) -> str:
        p = self._params
        return f"n-ary code, {p.n_digits} digits of {p.n_levels} levels ({self.n_stripes} stripes) + references"

    # --- frames -------------------------------------------------------------------------------------------------------

    def generate(self) -> np.ndarray:
        """``(T, Hp, Wp)`` uint8: digit frames, white, black, the intermediate grey levels."""
        p = self._params
        h, w = p.projector_size.shape
        levels = np.asarray(self.grey_levels, dtype=np.uint8)
        stripe = np.repeat(np.arange(self.n_stripes), np.diff(self._edges))
        frames = np.empty((self.n_frames, h, w), dtype=np.uint8)
        for k in range(p.n_digits):
            frames[k] = levels[self._codes[stripe, k]][None, :]
        frames[p.n_digits] = 255
        frames[p.n_digits + 1] = 0
        for j in range(1, p.n_levels - 1):
            frames[p.n_digits + 1 + j] = levels[j]
        return frames

    # --- checks and decode --------------------------------------------------------------------------------------------

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """References, then the calibration chain black < grey 1 < ... < white at the lit pixels."""
        labels = self.frame_labels()
        problems, lit = reference_problems(
            sample, self.white_index, self.black_index, labels, self._sequence_min_contrast(dtype)
        )
        if problems or not lit.any():
            return problems
        chain = [self.black_index, *range(self.black_index + 1, self.n_frames), self.white_index]
        for darker, brighter in itertools.pairwise(chain):
            ok = float((sample[brighter, lit] > sample[darker, lit]).mean())
            if ok < MIN_MONOTONIC_FRACTION:
                problems.append(
                    f"{_frames([brighter], labels)} is brighter than {_frames([darker], labels)} at only {_pct(ok)} "
                    f"of the lit pixels (the grey levels rise from black to white; at least "
                    f"{_pct(MIN_MONOTONIC_FRACTION)} expected)"
                )
        return problems

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode captures into the stripe centre of every lit pixel.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array
            The frames in :meth:`frame_labels` order (DN).
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` the stripe centre (px), ``valid`` where ``white - black`` reaches
            the minimum contrast and u does not jump by more than ``max_jump_stripes``,
            ``contrast`` (DN) and ``uncertainty_px`` the stripe's quantization ``width / sqrt(12)``.

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses.
        SequenceError
            With ``check=True``, for frames that do not behave as this code's.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        data = stack.astype(np.float32)
        white, black = data[self.white_index], data[self.black_index]
        contrast = white - black
        valid = np.isfinite(data).all(axis=0) & (contrast >= self._sequence_min_contrast(stack.dtype))
        safe = np.where(valid, contrast, np.float32(1.0))
        # calibrated levels per pixel: (N, H, W), 0 and 1 at the ends
        levels = [np.zeros_like(white)]
        levels += [(data[p.n_digits + 1 + j] - black) / safe for j in range(1, p.n_levels - 1)]
        levels.append(np.ones_like(white))
        calibrated = np.stack(levels)
        value = np.zeros(white.shape, dtype=np.int64)
        for k in range(p.n_digits):
            n = (data[k] - black) / safe
            digit = np.argmin(np.abs(n[None] - calibrated), axis=0)
            value += digit * self._weights[k]
        stripe = self._stripe_of_value[value]
        u = np.where(valid, self._centres[stripe], np.nan)
        if p.max_jump_stripes is not None:
            width = p.projector_size.width / self.n_stripes
            valid &= ~jump_mask(u, valid, p.max_jump_stripes * width)
            u = np.where(valid, u, np.nan)
        sigma = np.where(valid, self._sigma[stripe], np.float32(np.nan)).astype(np.float32)
        return Correspondence(
            u_proj=u,
            v_proj=None,
            valid=valid,
            projector_size=p.projector_size,
            contrast=contrast.astype(np.float32),
            uncertainty_px=sigma,
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NaryCodec:
        """Inverse of :meth:`to_dict` (the ``"name"`` key is optional).

        Raises
        ------
        InputError
            For another codec's name, unknown keys or invalid values.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        values = dict(data)
        name = values.pop("name", cls.NAME)
        if name != cls.NAME:
            raise InputError(f"name: expected {cls.NAME!r}, got {name!r}")
        return cls(NaryParams.from_dict(values))
