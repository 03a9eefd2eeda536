"""Phase-shifting codecs: sinusoidal fringes decoded to sub-pixel projector coordinates.

Convention (every codec here): a fringe of pitch ``p`` px has the phase

    phi(u) = 2 pi (u - u0) / p                      (rad)

at projector column ``u`` (pixel centres at integers; ``u0`` = ``phase_origin_px``),
and frame ``k`` of an N-step sequence shows the normalized light

    s_k(u) = (1 + cos(phi(u) - delta_k)) / 2,       delta_k = start + direction * 2 pi k / N,

mapped to the projector levels ``255 * (lo + (hi - lo) * s) ** (1 / predistort_gamma)``
(``intensity_range = (lo, hi)``) and rounded to uint8. Rows (``v``) work the same with
the projector height. This is SLStudio's convention with ``u0 = 0``, ``start = 0``,
``direction = +1``, ``intensity_range = (0, 1)``, so captures made by it decode directly (:func:`~lightscan.patterns.registry.slstudio_calibration_params`).

Codecs (trade-offs: frames vs robustness vs precision):

=================== ========================================== ==================================================
codec               frames per axis                            unwrapping
=================== ========================================== ==================================================
``phase``           N                                          spatial (scikit-image): relative, one connected
                                                               region, period offset anchored at the projector
                                                               centre; fewest frames, fails at depth edges
``phase_cue``       N + N_cue                                  coarse-to-fine with one period over the field;
                                                               noise of the cue x pitch ratio limits the ratio
``heterodyne``      N x n_frequencies (e.g. 4 x 3 = 12)         beat hierarchy of close frequencies;
                                                               all frames sinusoidal, robust to blur
``gray_phase``      N + ceil(log2(2 W / p))                    Gray-code period order with a complementary
                                                               half-period bit; period edges masked
                                                               out by design, binary frames suffer from blur
=================== ========================================== ==================================================

Decoding gives per pixel the projector coordinate from the finest fringe, its
expected noise ``uncertainty_px = p / (2 pi) * sqrt(2/N) * sigma_I / B`` (``sigma_I`` from
the camera noise model of the parameters), ``contrast = 2 B`` (peak-to-peak fringe
amplitude, DN) and a mask: low modulation, saturation, spill light, disagreement
between unwrapping levels, coordinates outside the projector, jumps next to depth
edges. Masked pixels are NaN; a pixel is never silently off by a whole period unless
its coarse estimate is off by more than 0.75 periods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.filters import SPILL_WINDOW_PX, jump_mask, spill_mask
from lightscan.decode.phase import (
    PHASE_METHODS,
    TWO_PI,
    IntensityNoise,
    WrappedPhase,
    equal_shifts,
    wrapped_phase,
)
from lightscan.decode.phase_plan import (
    FringePlan,
    PhaseAxisPlan,
    PhaseDecodePlan,
    PhaseMaskPlan,
    PhaseNoisePlan,
    fringe_plan,
)
from lightscan.decode.unwrap import (
    beat_hierarchy,
    gray_phase_unwrap,
    heterodyne_pitches,
    heterodyne_unwrap,
    single_period_phase,
    spatial_unwrap,
    unwrap_with_reference,
)
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import fringe_problems
from lightscan.patterns.gray import gray_encode, n_code_bits

__all__ = [
    "DEFAULT_PITCH_PX",
    "FringeParams",
    "GrayPhaseCodec",
    "GrayPhaseParams",
    "HeterodyneCodec",
    "HeterodyneParams",
    "PhaseCueCodec",
    "PhaseCueParams",
    "PhaseShiftCodec",
    "PhaseShiftParams",
    "fringe_line",
]

AXES = ("u", "v", "uv")
#: Fine pitch when neither ``pitch_px`` nor ``n_periods`` is given (px).
DEFAULT_PITCH_PX = 16.0
#: Default lowest accepted modulation B, as a fraction of the capture dtype's full scale.
DEFAULT_MIN_MODULATION_FRACTION = 0.02
#: With the jump check on, a valid pixel needs this many valid 4-neighbours that agree with it:
#: an isolated pixel among masked ones has nobody to disagree with, so it is not trusted either.
MIN_SUPPORT = 2


def _support(coord: np.ndarray, valid: np.ndarray, limit: float) -> np.ndarray:
    """Number of valid 4-neighbours within ``limit`` of each pixel's coordinate."""
    count = np.zeros(valid.shape, dtype=np.int8)
    c = np.where(valid, coord, 0.0)
    with np.errstate(invalid="ignore"):
        agree_x = valid[:, 1:] & valid[:, :-1] & (np.abs(c[:, 1:] - c[:, :-1]) <= limit)
        agree_y = valid[1:, :] & valid[:-1, :] & (np.abs(c[1:, :] - c[:-1, :]) <= limit)
    count[:, 1:] += agree_x
    count[:, :-1] += agree_x
    count[1:, :] += agree_y
    count[:-1, :] += agree_y
    return count


def _is_number(x: Any) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating)) and math.isfinite(x)


def _check_number(value: Any, name: str, *, lo: float | None = None, lo_open: bool = False, hi: float | None = None):
    if not _is_number(value):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    v = float(value)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise InputError(f"{name}: expected a number {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise InputError(f"{name}: expected a number <= {hi}, got {value!r}")
    return v


def _check_optional(value: Any, name: str, **kw: Any) -> float | None:
    return None if value is None else _check_number(value, name, **kw)


def fringe_line(
    extent_px: int,
    pitch_px: float,
    shift_rad: float,
    *,
    origin_px: float = 0.0,
    intensity_range: tuple[float, float] = (0.0, 1.0),
    predistort_gamma: float = 1.0,
) -> np.ndarray:
    """One line of a fringe pattern: projector levels of ``extent_px`` columns (or rows).

    Parameters
    ----------
    extent_px : int
        Number of pixels.
    pitch_px : float
        Fringe period (px).
    shift_rad : float
        Phase shift ``delta`` of the frame (rad).
    origin_px : float
        ``u0``: where the phase is 0.
    intensity_range : (lo, hi)
        Normalized light at the fringe minimum and maximum, ``0 <= lo < hi <= 1``.
    predistort_gamma : float
        Projector gamma to pre-compensate (1 = none): levels are ``255 * light ** (1/gamma)``.

    Returns
    -------
    (extent_px,) uint8

    Examples
    --------
    >>> fringe_line(4, 4.0, 0.0).tolist()
    [255, 128, 0, 127]
    """
    u = np.arange(int(extent_px), dtype=np.float64)
    phi = TWO_PI * (u - origin_px) / pitch_px
    lo, hi = intensity_range
    light = lo + (hi - lo) * 0.5 * (1.0 + np.cos(phi - shift_rad))
    return _to_levels(light, predistort_gamma)


def _to_levels(light: np.ndarray, gamma: float) -> np.ndarray:
    light = np.clip(np.asarray(light, dtype=np.float64), 0.0, 1.0)
    if gamma != 1.0:
        light = light ** (1.0 / gamma)
    return np.clip(np.rint(255.0 * light), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class FringeParams:
    """Parameters shared by the phase-shifting codecs.

    ======================== ======= ====================================================================
    attribute                unit    meaning
    ======================== ======= ====================================================================
    projector_size           px      projector image size (ImageSize)
    axes                     --      ``"u"`` (vertical fringes, columns), ``"v"`` (rows) or ``"uv"``
    n_steps                  --      N >= 3 phase steps per fringe
    pitch_px                 px      finest fringe period; give it or ``n_periods`` (default 16 px)
    n_periods                --      periods of the finest fringe across each axis (pitch = size / n)
    start_phase_rad          rad     shift of the first step
    shift_direction          --      +1 or -1: sign of the shift increment ``2 pi / N``
    phase_origin_px          px      ``u0``, where the phase of every fringe is 0
    intensity_range          --      (lo, hi) normalized light of the fringe minimum and maximum
    predistort_gamma         --      projector gamma pre-compensated in ``generate()`` (1 = none)
    references               --      append an all-white and an all-black frame (texture, free-running)
    phase_method             --      ``"auto"``, ``"lsq"``, ``"three_step"``, ``"four_step"``
    phase_correction_gamma   --      if set, remove the phase ripple of this projector gamma after
                                     decoding (see :mod:`lightscan.decode.gamma`)
    min_modulation           DN      lowest accepted fringe amplitude B; ``None``: 2 % of full scale
    saturation_dn            DN      pixels reaching this level in any frame are masked; ``None``: the
                                     dtype maximum for integer captures, no check for float
    min_relative_modulation  --      mask pixels below this fraction of the largest B within 5 px
                                     (spill light at shadow edges); ``None`` disables
    max_error_periods        period  largest accepted disagreement between unwrapping levels, (0, 0.5]
    max_jump_periods         period  mask pixels next to a jump of the decoded coordinate larger than
                                     this many finest periods (depth edges), and pixels with fewer than
                                     2 valid 4-neighbours within that distance; ``None`` disables both
    read_noise_dn            DN      camera noise model for ``uncertainty_px``: read noise
    electrons_per_dn         e-/DN   conversion gain for shot noise; ``None``: no shot-noise term
    ======================== ======= ====================================================================
    """

    projector_size: ImageSize
    axes: Literal["u", "v", "uv"] = "u"
    n_steps: int = 4
    pitch_px: float | None = None
    n_periods: float | None = None
    start_phase_rad: float = 0.0
    shift_direction: int = 1
    phase_origin_px: float = 0.0
    intensity_range: tuple[float, float] = (0.0, 1.0)
    predistort_gamma: float = 1.0
    references: bool = False
    phase_method: Literal["auto", "lsq", "three_step", "four_step"] = "auto"
    phase_correction_gamma: float | None = None
    min_modulation: float | None = None
    saturation_dn: float | None = None
    min_relative_modulation: float | None = 0.25
    max_error_periods: float = 0.25
    max_jump_periods: float | None = 0.5
    read_noise_dn: float = 1.0
    electrons_per_dn: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(
                f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__} "
                f"{self.projector_size!r}"
            )
        check_choice(self.axes, AXES, "axes")
        if isinstance(self.n_steps, bool) or not isinstance(self.n_steps, (int, np.integer)) or self.n_steps < 3:
            raise InputError(f"n_steps: expected an integer >= 3, got {self.n_steps!r}")
        object.__setattr__(self, "n_steps", int(self.n_steps))
        self._resolve_pitch()
        object.__setattr__(self, "start_phase_rad", _check_number(self.start_phase_rad, "start_phase_rad"))
        if isinstance(self.shift_direction, bool) or self.shift_direction not in (1, -1):
            raise InputError(f"shift_direction: expected 1 or -1, got {self.shift_direction!r}")
        object.__setattr__(self, "shift_direction", int(self.shift_direction))
        object.__setattr__(self, "phase_origin_px", _check_number(self.phase_origin_px, "phase_origin_px"))
        rng = self.intensity_range
        if (
            not isinstance(rng, (tuple, list))
            or len(rng) != 2
            or not all(_is_number(x) for x in rng)
            or not 0.0 <= float(rng[0]) < float(rng[1]) <= 1.0
        ):
            raise InputError(f"intensity_range: expected (lo, hi) with 0 <= lo < hi <= 1, got {rng!r}")
        object.__setattr__(self, "intensity_range", (float(rng[0]), float(rng[1])))
        object.__setattr__(
            self, "predistort_gamma", _check_number(self.predistort_gamma, "predistort_gamma", lo=0.0, lo_open=True)
        )
        if not isinstance(self.references, (bool, np.bool_)):
            raise InputError(f"references: expected True or False, got {self.references!r}")
        object.__setattr__(self, "references", bool(self.references))
        check_choice(self.phase_method, PHASE_METHODS, "phase_method")
        if self.phase_method == "three_step" and self.n_steps != 3:
            raise InputError(f"phase_method: 'three_step' needs n_steps=3, got n_steps={self.n_steps}")
        if self.phase_method == "four_step" and self.n_steps != 4:
            raise InputError(f"phase_method: 'four_step' needs n_steps=4, got n_steps={self.n_steps}")
        object.__setattr__(
            self,
            "phase_correction_gamma",
            _check_optional(self.phase_correction_gamma, "phase_correction_gamma", lo=0.0, lo_open=True),
        )
        object.__setattr__(self, "min_modulation", _check_optional(self.min_modulation, "min_modulation", lo=0.0))
        object.__setattr__(
            self, "saturation_dn", _check_optional(self.saturation_dn, "saturation_dn", lo=0.0, lo_open=True)
        )
        r = self.min_relative_modulation
        if r is not None and (not _is_number(r) or not 0 < r < 1):
            raise InputError(f"min_relative_modulation: expected a number in (0, 1) or None, got {r!r}")
        e = self.max_error_periods
        if not _is_number(e) or not 0 < e <= 0.5:
            raise InputError(f"max_error_periods: expected a number in (0, 0.5], got {e!r}")
        object.__setattr__(self, "max_error_periods", float(e))
        object.__setattr__(
            self, "max_jump_periods", _check_optional(self.max_jump_periods, "max_jump_periods", lo=0.0, lo_open=True)
        )
        object.__setattr__(self, "read_noise_dn", _check_number(self.read_noise_dn, "read_noise_dn", lo=0.0))
        object.__setattr__(
            self,
            "electrons_per_dn",
            _check_optional(self.electrons_per_dn, "electrons_per_dn", lo=0.0, lo_open=True),
        )
        self._check_fit()

    # hooks ------------------------------------------------------------------------------------------------------------
    def _resolve_pitch(self) -> None:
        if self.pitch_px is not None and self.n_periods is not None:
            raise InputError(
                f"pitch_px, n_periods: expected one of them, got pitch_px={self.pitch_px!r} and "
                f"n_periods={self.n_periods!r}"
            )
        if self.n_periods is not None:
            object.__setattr__(self, "n_periods", _check_number(self.n_periods, "n_periods", lo=0.0, lo_open=True))
            return
        pitch = DEFAULT_PITCH_PX if self.pitch_px is None else self.pitch_px
        object.__setattr__(self, "pitch_px", _check_number(pitch, "pitch_px", lo=2.0))

    def _check_fit(self) -> None:
        for axis in self.axes:
            if self.pitch_for(axis) < 2.0:
                raise InputError(
                    f"n_periods: expected at most {self.extent(axis) / 2:g} periods on axis {axis!r} "
                    f"(pitch >= 2 px), got {self.n_periods!r}"
                )

    # derived ----------------------------------------------------------------------------------------------------------
    def extent(self, axis: str) -> int:
        """Projector pixels along ``axis`` ("u": width, "v": height)."""
        check_choice(axis, ("u", "v"), "axis")
        return self.projector_size.width if axis == "u" else self.projector_size.height

    def pitch_for(self, axis: str) -> float:
        """Finest fringe pitch on ``axis`` (px)."""
        if self.pitch_px is not None:
            return float(self.pitch_px)
        return self.extent(axis) / float(self.n_periods)  # type: ignore[arg-type]

    def shifts(self, n_steps: int | None = None) -> np.ndarray:
        """Phase shifts of the frames of one fringe (rad)."""
        n = self.n_steps if n_steps is None else n_steps
        return equal_shifts(n, start_rad=self.start_phase_rad, direction=self.shift_direction)

    def noise_model(self, dtype: np.dtype) -> IntensityNoise:
        """Camera noise model for captures of ``dtype`` (quantization step 1 for integers, 0 for floats)."""
        step = 1.0 if np.issubdtype(np.dtype(dtype), np.integer) else 0.0
        return IntensityNoise(self.read_noise_dn, self.electrons_per_dn, step)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``projector_size`` as a dict, tuples as lists)."""
        return params_to_dict(self)

    _TUPLE_FIELDS: ClassVar[tuple[str, ...]] = ("intensity_range",)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``projector_size`` is missing or a key is unknown (lists the valid keys).
        """
        return params_from_dict(cls, data, cls._TUPLE_FIELDS)


@dataclass(frozen=True)
class PhaseShiftParams(FringeParams):
    """N-step phase shift at one frequency, spatially unwrapped (see :class:`FringeParams`).

    A single frequency has no absolute period order. If the pitch covers the whole
    axis (``pitch_px >= size``) the phase is absolute; otherwise it is unwrapped
    spatially over the largest connected valid region, and the unknown whole-period
    offset is chosen so that the median decoded coordinate is nearest ``anchor_px``
    (``None``: the projector centre) -- right only when the scene's median really
    lies within half a period of it. Prefer a temporal codec for measurements.
    """

    anchor_px: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "anchor_px", _check_optional(self.anchor_px, "anchor_px"))


@dataclass(frozen=True)
class PhaseCueParams(FringeParams):
    """Coarse-to-fine: the fine fringe plus a cue fringe with one period over the axis.

    ``cue_pitch_px`` (``None``: the axis size, different for u and v) must cover the
    axis; ``cue_n_steps`` (``None``: ``n_steps``) steps. The fine period order is
    ``round((cue phase * cue_pitch / pitch - fine phase) / 2 pi)``: the cue's phase noise
    times the pitch ratio must stay well below half a period (SLStudio: ratio 16 with
    3 + 3 steps).
    """

    cue_pitch_px: float | None = None
    cue_n_steps: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.cue_n_steps
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3):
            raise InputError(f"cue_n_steps: expected an integer >= 3 or None, got {n!r}")
        if n is not None:
            object.__setattr__(self, "cue_n_steps", int(n))
        object.__setattr__(
            self, "cue_pitch_px", _check_optional(self.cue_pitch_px, "cue_pitch_px", lo=0.0, lo_open=True)
        )
        for axis in self.axes:
            cue = self.cue_pitch_for(axis)
            if cue < self.extent(axis):
                raise InputError(
                    f"cue_pitch_px: expected at least the axis size ({self.extent(axis)} px on {axis!r}) "
                    f"so that the cue is unambiguous, got {self.cue_pitch_px!r}"
                )
            if cue < self.pitch_for(axis):
                raise InputError(
                    f"cue_pitch_px: expected a pitch >= the fine pitch {self.pitch_for(axis):g}, got {cue!r}"
                )

    def cue_pitch_for(self, axis: str) -> float:
        """Pitch of the cue fringe on ``axis`` (px)."""
        return float(self.extent(axis)) if self.cue_pitch_px is None else float(self.cue_pitch_px)

    @property
    def cue_steps(self) -> int:
        return self.n_steps if self.cue_n_steps is None else self.cue_n_steps


@dataclass(frozen=True)
class HeterodyneParams(FringeParams):
    """Multi-frequency heterodyne: ``n_frequencies`` fringes of close pitches.

    ``pitches_px`` (finest first) may be given explicitly; otherwise they follow from
    the finest pitch (``pitch_px`` or ``n_periods``) and each axis size by
    :func:`~lightscan.decode.unwrap.heterodyne_pitches` (top beat = ``beat_margin`` x
    the axis size). The top beat must cover the axis.
    """

    n_frequencies: int = 3
    pitches_px: tuple[float, ...] | None = None
    beat_margin: float = 1.1

    _TUPLE_FIELDS: ClassVar[tuple[str, ...]] = ("intensity_range", "pitches_px")

    def _resolve_pitch(self) -> None:
        if self.pitches_px is None:
            super()._resolve_pitch()
            return
        if self.pitch_px is not None or self.n_periods is not None:
            raise InputError(
                f"pitches_px: expected either pitches_px or pitch_px/n_periods, got pitches_px={self.pitches_px!r}, "
                f"pitch_px={self.pitch_px!r}, n_periods={self.n_periods!r}"
            )
        p = self.pitches_px
        if not isinstance(p, (tuple, list)) or len(p) < 2 or not all(_is_number(x) and x >= 2 for x in p):
            raise InputError(f"pitches_px: expected at least 2 pitches >= 2 px, got {p!r}")
        object.__setattr__(self, "pitches_px", tuple(float(x) for x in p))

    def __post_init__(self) -> None:
        n = self.n_frequencies
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise InputError(f"n_frequencies: expected an integer >= 2, got {n!r}")
        object.__setattr__(self, "n_frequencies", int(n))
        object.__setattr__(self, "beat_margin", _check_number(self.beat_margin, "beat_margin", lo=1.0))
        super().__post_init__()
        if self.pitches_px is not None and len(self.pitches_px) != self.n_frequencies:
            raise InputError(
                f"pitches_px: expected {self.n_frequencies} pitches (n_frequencies), got {len(self.pitches_px)}"
            )
        for axis in self.axes:
            pitches = self.pitches_for(axis)
            top = abs(beat_hierarchy(pitches)[-1].pitches_px[0])
            if top < self.extent(axis):
                raise InputError(
                    f"pitches_px: the top beat ({top:.1f} px) must cover axis {axis!r} ({self.extent(axis)} px), "
                    f"got pitches {pitches}"
                )

    def pitch_for(self, axis: str) -> float:
        if self.pitches_px is not None:
            return self.pitches_px[0]
        return super().pitch_for(axis)

    def pitches_for(self, axis: str) -> tuple[float, ...]:
        """The fringe pitches of ``axis`` (px), finest first."""
        if self.pitches_px is not None:
            return self.pitches_px
        return heterodyne_pitches(self.pitch_for(axis), self.extent(axis), self.n_frequencies, margin=self.beat_margin)


@dataclass(frozen=True)
class GrayPhaseParams(FringeParams):
    """Gray-code period order + N-step phase, with a complementary half-period bit.

    The Gray code encodes ``K2 = floor(2 (u - u0) / pitch)`` (half periods) over
    ``ceil(log2(K2_max + 1))`` bits, most significant first; all but its least
    significant bit give the period ``k = K2 >> 1``, and ``k2 = (K2 + 1) >> 1`` is the
    complementary order (see :func:`~lightscan.decode.unwrap.gray_phase_unwrap`). Bits are
    classified against the fringe background ``A`` of each pixel. ``phase_origin_px``
    must be <= 0.
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.phase_origin_px > 0:
            raise InputError(f"phase_origin_px: expected a value <= 0 for gray_phase, got {self.phase_origin_px!r}")

    def half_period_codes(self, axis: str) -> np.ndarray:
        """``K2`` of every projector column (row) of ``axis``, int64."""
        u = np.arange(self.extent(axis), dtype=np.float64)
        return np.floor(2.0 * (u - self.phase_origin_px) / self.pitch_for(axis)).astype(np.int64)

    def n_gray_bits(self, axis: str) -> int:
        """Gray-code frames of ``axis``."""
        return n_code_bits(int(self.half_period_codes(axis).max()) + 1)


# --- codecs ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Fringe:
    """One N-step fringe of one axis: frame indices and pitch."""

    axis: str
    pitch_px: float
    indices: tuple[int, ...]
    shifts: tuple[float, ...]


class _FringeCodec(Codec):
    """Shared machinery of the phase codecs (the :class:`~lightscan.patterns.Codec` contract): frame layout,
    generation of fringes, decoding of one fringe, masks."""

    NAME: ClassVar[str] = ""
    PARAMS: ClassVar[type[FringeParams]] = FringeParams

    def __init__(self, params: FringeParams) -> None:
        if not isinstance(params, self.PARAMS):
            raise InputError(f"params: expected {self.PARAMS.__name__}, got {type(params).__name__}")
        self._params = params
        self._labels: list[str] = []
        self._fringes: dict[tuple[str, str], _Fringe] = {}
        self._binary: dict[str, list[tuple[int, int]]] = {}
        for axis in params.axes:
            self._layout_axis(axis)
        self._white_index: int | None = None
        self._black_index: int | None = None
        if params.references:
            self._white_index = self._add_label("white")
            self._black_index = self._add_label("black")
        self._labels_t = tuple(self._labels)
        self._plans: dict[np.dtype, PhaseDecodePlan] = {}

    # layout -----------------------------------------------------------------------------------------------------------
    def _add_label(self, label: str) -> int:
        self._labels.append(label)
        return len(self._labels) - 1

    def _add_fringe(self, key: str, axis: str, pitch: float, n_steps: int, label: str) -> None:
        shifts = self._params.shifts(n_steps)
        idx = tuple(self._add_label(f"{label} step {k}") for k in range(n_steps))
        self._fringes[(axis, key)] = _Fringe(axis, float(pitch), idx, tuple(float(s) for s in shifts))

    def _layout_axis(self, axis: str) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # the Codec contract -----------------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The registry name (``"phase"``, ``"phase_cue"``, ``"heterodyne"``, ``"gray_phase"``)."""
        return self.NAME

    @property
    def params(self) -> Any:
        """The codec's :class:`FringeParams` subclass."""
        return self._params

    def _layout_summary(self) -> str:
        return f"{self.name}, axes {self._params.axes}"

    @property
    def white_index(self) -> int | None:
        """Index of the all-white frame, ``None`` without ``references``."""
        return self._white_index

    @property
    def black_index(self) -> int | None:
        """Index of the all-black frame, ``None`` without ``references``."""
        return self._black_index

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame in projection order, e.g. ``"u fine step 0"``, ``"white"``."""
        return self._labels_t

    def fringe_pitches(self, axis: str) -> dict[str, float]:
        """Pitch (px) of each fringe of ``axis`` by its key (e.g. ``{"fine": 114.0, "cue": 1824.0}``)."""
        return {key: f.pitch_px for (a, key), f in self._fringes.items() if a == axis}

    def generate(self) -> np.ndarray:
        """The frames to project.

        Returns
        -------
        frames : (T, Hp, Wp) uint8
            In the order of :meth:`frame_labels`.
        """
        p = self._params
        height, width = self.projector_size.shape
        frames = np.empty((self.n_frames, height, width), dtype=np.uint8)
        for fringe in self._fringes.values():
            extent = p.extent(fringe.axis)
            for index, shift in zip(fringe.indices, fringe.shifts, strict=True):
                line = fringe_line(
                    extent,
                    fringe.pitch_px,
                    shift,
                    origin_px=p.phase_origin_px,
                    intensity_range=p.intensity_range,
                    predistort_gamma=p.predistort_gamma,
                )
                frames[index] = line[np.newaxis, :] if fringe.axis == "u" else line[:, np.newaxis]
        lo, hi = (_to_levels(np.array([x]), p.predistort_gamma)[0] for x in p.intensity_range)
        for axis, bits in self._binary.items():
            pattern_bits = self._binary_bits(axis)
            for (index, bit), line_bits in zip(bits, pattern_bits, strict=True):
                line = np.where(line_bits, hi, lo).astype(np.uint8)
                frames[index] = line[np.newaxis, :] if axis == "u" else line[:, np.newaxis]
                del bit
        if self._white_index is not None:
            frames[self._white_index] = hi
            frames[self._black_index] = lo
        return frames

    def _binary_bits(self, axis: str) -> list[np.ndarray]:  # pragma: no cover - only gray_phase has binary frames
        return []

    # decoding ---------------------------------------------------------------------------------------------------------
    def _decode_fringe(self, stack: np.ndarray, fringe: _Fringe) -> tuple[WrappedPhase, np.ndarray]:
        """Wrapped phase of one fringe and its pixel mask (modulation, saturation, finite)."""
        p = self._params
        frames = stack[list(fringe.indices)]
        wp = wrapped_phase(frames, np.asarray(fringe.shifts), method=p.phase_method)
        if p.phase_correction_gamma is not None:
            from lightscan.decode.gamma import correct_gamma_phase

            corrected = correct_gamma_phase(
                wp.phase,
                p.phase_correction_gamma,
                np.asarray(fringe.shifts),
                intensity_range=p.intensity_range,
                pitch_px=fringe.pitch_px,
                origin_px=p.phase_origin_px,
            )
            wp = WrappedPhase(corrected, wp.background, wp.modulation, wp.residual_rms, wp.shifts)
        ok = np.isfinite(wp.phase) & (wp.modulation >= self._min_modulation(stack.dtype))
        sat = self._saturation(stack.dtype)
        if sat is not None:
            ok &= ~np.any(frames >= sat, axis=0)
        return wp, ok

    def _min_modulation(self, dtype: np.dtype) -> float:
        if self._params.min_modulation is not None:
            return float(self._params.min_modulation)
        full = float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else 1.0
        return DEFAULT_MIN_MODULATION_FRACTION * full

    def _saturation(self, dtype: np.dtype) -> float | None:
        if self._params.saturation_dn is not None:
            return float(self._params.saturation_dn)
        return float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else None

    def _absolute(self, stack: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, WrappedPhase]:
        """Absolute phase of the finest fringe of ``axis`` (rad), its mask and its WrappedPhase."""
        raise NotImplementedError  # pragma: no cover

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        problems = super()._sequence_problems(sample, dtype)
        fringes = [(f.indices, f.shifts) for f in self._fringes.values()]
        return problems + fringe_problems(sample, fringes, self._labels_t, default_min_contrast(dtype))

    def decode(
        self, captures: np.ndarray, *, backend: Literal["numba", "numpy"] = "numba", check: bool = True
    ) -> Correspondence:
        """Decode a capture stack into sub-pixel projector coordinates.

        Parameters
        ----------
        captures : (T, H, W) array, any integer or float dtype
            The frames in the order of :meth:`frame_labels` (DN, unchanged dtype).
        backend : {"numba", "numpy"}
            ``"numba"`` (default): the compiled kernels of :func:`lightscan.decode.kernels.decode_phase_plan`
            fed with :meth:`decode_plan`; ``"numpy"``: the readable reference (the test oracle). They give
            the same mask but at threshold ties and coordinates within
            :data:`~lightscan.decode.kernels.PHASE_COORD_TOLERANCE_PER_PITCH` x the pitch. Dtypes other
            than uint8, uint16, float32, float64 and ``phase_correction_gamma`` use the reference.
        check : bool
            Refuse frames that do not behave as this codec's (:meth:`check_sequence`: white
            brighter than black, fringes modulated); ``False`` skips the check.

        Returns
        -------
        Correspondence
            ``u_proj`` / ``v_proj`` (float64 projector px, NaN where invalid),
            ``valid``, ``contrast`` (float32 ``2 B`` of the finest fringe of the first
            axis, DN) and ``uncertainty_px`` (float32 expected standard deviation of the
            coordinate from the noise model, the larger of u and v; NaN where invalid).

        Raises
        ------
        ShapeError
            If ``captures`` does not hold ``n_frames`` frames of shape (H, W) or (H, W, 3)
            (RGB, converted by :meth:`check_captures`).
        SequenceError
            With ``check=True``, for frames that do not fit the codec (names them).
        InputError
            For a non-numeric dtype or an unknown backend.
        """
        check_choice(backend, ("numba", "numpy"), "backend")
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        if backend == "numba" and self._params.phase_correction_gamma is None:
            from lightscan.decode.kernels import SUPPORTED_DTYPES, decode_phase_plan

            if stack.dtype in SUPPORTED_DTYPES:
                return decode_phase_plan(self.decode_plan(stack.dtype), stack)
        return self._decode_numpy(stack)

    def decode_plan(self, dtype: Any) -> PhaseDecodePlan:
        """The structured plan the kernels decode captures of ``dtype`` with (cached per dtype).

        Frame indices, shifts and pitch of every fringe per axis, the unwrapping method and its
        constants, and the mask thresholds resolved for ``dtype`` (default modulation floor and
        saturation level).
        """
        dt = np.dtype(dtype)
        plan = self._plans.get(dt)
        if plan is None:
            p = self._params
            masks = PhaseMaskPlan(
                min_modulation_dn=self._min_modulation(dt),
                saturation_dn=self._saturation(dt),
                max_error_periods=p.max_error_periods,
                min_relative_modulation=p.min_relative_modulation,
                spill_window_px=SPILL_WINDOW_PX,
                max_jump_periods=p.max_jump_periods,
                min_support=MIN_SUPPORT,
                origin_px=p.phase_origin_px,
            )
            noise = p.noise_model(dt)
            plan = PhaseDecodePlan(
                n_frames=self.n_frames,
                projector_size=self.projector_size,
                axes=tuple(self._axis_plan(axis) for axis in p.axes),
                masks=masks,
                noise=PhaseNoisePlan(noise.read_noise_dn, noise.quantization_step_dn, noise.electrons_per_dn),
            )
            self._plans[dt] = plan
        return plan

    def _fringe_plan(self, key: str, axis: str) -> FringePlan:
        f = self._fringes[(axis, key)]
        return fringe_plan(f.indices, f.shifts, f.pitch_px, self._params.phase_method)

    def _axis_plan(self, axis: str) -> PhaseAxisPlan:  # pragma: no cover - abstract
        raise NotImplementedError

    def _decode_numpy(self, stack: np.ndarray) -> Correspondence:
        """The NumPy reference decode of a checked stack."""
        p = self._params
        noise = p.noise_model(stack.dtype)
        coords: dict[str, np.ndarray] = {}
        valid: np.ndarray | None = None
        sigma: np.ndarray | None = None
        contrast: np.ndarray | None = None
        for axis in p.axes:
            absolute, ok, wp = self._absolute(stack, axis)
            pitch = self._fringes[(axis, self._FINE)].pitch_px
            coord = p.phase_origin_px + pitch * absolute / TWO_PI
            with np.errstate(invalid="ignore"):
                ok &= (coord >= -0.5) & (coord <= p.extent(axis) - 0.5)
            modulation = wp.modulation
            if contrast is None:
                contrast = (2.0 * modulation).astype(np.float32)
            # jumps first, among all decodable pixels: a pixel at a depth edge that took the brighter
            # surface's coordinate through the blur still disagrees with its dimmer neighbours here
            if p.max_jump_periods is not None:
                limit = p.max_jump_periods * pitch
                ok &= ~jump_mask(np.where(ok, coord, 0.0), ok, limit)
            if p.min_relative_modulation is not None:
                ok &= ~spill_mask(modulation, ok, p.min_relative_modulation, SPILL_WINDOW_PX)
            if p.max_jump_periods is not None:
                ok &= _support(coord, ok, limit) >= MIN_SUPPORT
            axis_sigma = pitch / TWO_PI * wp.phase_std(noise.std(wp.background))
            sigma = axis_sigma if sigma is None else np.maximum(sigma, axis_sigma)
            coords[axis] = coord
            valid = ok if valid is None else valid & ok
        assert valid is not None and sigma is not None
        invalid = ~valid
        for coord in coords.values():
            coord[invalid] = np.nan
        uncertainty = sigma.astype(np.float32)
        uncertainty[invalid] = np.nan
        return Correspondence(
            u_proj=coords.get("u"),
            v_proj=coords.get("v"),
            valid=valid,
            projector_size=self.projector_size,
            contrast=contrast,
            uncertainty_px=uncertainty,
        )

    _FINE: ClassVar[str] = "fine"

    def wrapped(self, captures: np.ndarray, axis: str, key: str | None = None) -> WrappedPhase:
        """The :class:`~lightscan.decode.phase.WrappedPhase` of one fringe (default: the finest) of ``axis``."""
        stack = self.check_captures(captures)
        check_choice(axis, tuple(self._params.axes), "axis")
        keys = [k for (a, k) in self._fringes if a == axis]
        key = self._FINE if key is None else key
        check_choice(key, keys, "key")
        return self._decode_fringe(stack, self._fringes[(axis, key)])[0]

    # serialisation (``to_dict`` is the contract's: ``{"name": ..., **params.to_dict()}``) ------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``"name"`` is not this codec's or a key is unknown.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        kwargs = dict(data)
        name = kwargs.pop("name", cls.NAME)
        if name != cls.NAME:
            raise InputError(f"name: expected {cls.NAME!r}, got {name!r}")
        return cls(cls.PARAMS.from_dict(kwargs))


def _single_period_start(params: FringeParams, axis: str, pitch: float) -> float:
    """Start of the absolute interval of a one-period fringe: its seam centred in the unused part of the period."""
    centre = (params.extent(axis) - 1) / 2.0
    return TWO_PI * (centre - pitch / 2.0 - params.phase_origin_px) / pitch


class PhaseShiftCodec(_FringeCodec):
    """N-step phase shift at one pitch, unwrapped spatially (fewest frames: N per axis).

    Examples
    --------
    >>> codec = PhaseShiftCodec(PhaseShiftParams(ImageSize(64, 8), n_steps=3, pitch_px=16, saturation_dn=256))
    >>> corr = codec.decode(codec.generate())
    >>> bool(np.abs(corr.u_proj[0] - np.arange(64)).max() < 0.01)
    True
    """

    NAME = "phase"
    PARAMS = PhaseShiftParams

    def _layout_axis(self, axis: str) -> None:
        self._add_fringe(self._FINE, axis, self._params.pitch_for(axis), self._params.n_steps, f"{axis}")

    def _axis_plan(self, axis: str) -> PhaseAxisPlan:
        p: PhaseShiftParams = self._params  # type: ignore[assignment]
        fine = self._fringe_plan(self._FINE, axis)
        if fine.pitch_px >= p.extent(axis):
            start = _single_period_start(p, axis, fine.pitch_px)
            return PhaseAxisPlan(axis, p.extent(axis), (fine,), "single_period", start_rad=start)  # type: ignore[arg-type]
        anchor = (p.extent(axis) - 1) / 2.0 if p.anchor_px is None else p.anchor_px
        return PhaseAxisPlan(axis, p.extent(axis), (fine,), "spatial", anchor_px=float(anchor))  # type: ignore[arg-type]

    def _absolute(self, stack: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, WrappedPhase]:
        p: PhaseShiftParams = self._params  # type: ignore[assignment]
        fringe = self._fringes[(axis, self._FINE)]
        wp, ok = self._decode_fringe(stack, fringe)
        pitch = fringe.pitch_px
        if pitch >= p.extent(axis):
            absolute = single_period_phase(wp.phase, _single_period_start(p, axis, pitch))
            return np.where(ok, absolute, np.nan), ok, wp
        absolute, ok = spatial_unwrap(wp.phase, ok)
        if ok.any():
            anchor = (p.extent(axis) - 1) / 2.0 if p.anchor_px is None else p.anchor_px
            coord = p.phase_origin_px + pitch * absolute[ok] / TWO_PI
            shift = np.rint((anchor - np.median(coord)) / pitch)
            absolute = absolute + TWO_PI * shift
        return absolute, ok, wp


class PhaseCueCodec(_FringeCodec):
    """Fine N-step fringe + one-period cue fringe per axis (coarse to fine; SLStudio's calibration codec).

    Frame order per axis: the fine steps, then the cue steps (``"u fine step 0"`` ...
    ``"u cue step 2"``), axes ``u`` then ``v``.

    Examples
    --------
    >>> codec = PhaseCueCodec(PhaseCueParams(ImageSize(64, 48), axes="uv", n_steps=3, n_periods=4, saturation_dn=256))
    >>> codec.n_frames, codec.frame_labels()[3]
    (12, 'u cue step 0')
    >>> corr = codec.decode(codec.generate())
    >>> bool(np.abs(corr.v_proj[:, 0] - np.arange(48)).max() < 0.01)
    True
    """

    NAME = "phase_cue"
    PARAMS = PhaseCueParams

    def _layout_axis(self, axis: str) -> None:
        p: PhaseCueParams = self._params  # type: ignore[assignment]
        self._add_fringe(self._FINE, axis, p.pitch_for(axis), p.n_steps, f"{axis} fine")
        self._add_fringe("cue", axis, p.cue_pitch_for(axis), p.cue_steps, f"{axis} cue")

    def _axis_plan(self, axis: str) -> PhaseAxisPlan:
        p: PhaseCueParams = self._params  # type: ignore[assignment]
        fine, cue = self._fringe_plan(self._FINE, axis), self._fringe_plan("cue", axis)
        start = _single_period_start(p, axis, cue.pitch_px)
        return PhaseAxisPlan(axis, p.extent(axis), (fine, cue), "cue", start_rad=start)  # type: ignore[arg-type]

    def _absolute(self, stack: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, WrappedPhase]:
        p: PhaseCueParams = self._params  # type: ignore[assignment]
        fine = self._fringes[(axis, self._FINE)]
        cue = self._fringes[(axis, "cue")]
        wp, ok = self._decode_fringe(stack, fine)
        wc, ok_cue = self._decode_fringe(stack, cue)
        cue_abs = single_period_phase(wc.phase, _single_period_start(p, axis, cue.pitch_px))
        reference = cue_abs * (cue.pitch_px / fine.pitch_px)
        absolute, agree = unwrap_with_reference(wp.phase, reference, max_error_periods=p.max_error_periods)
        ok = ok & ok_cue & agree
        return absolute, ok, wp


class HeterodyneCodec(_FringeCodec):
    """Multi-frequency heterodyne: N steps at each of ``n_frequencies`` close pitches.

    Examples
    --------
    >>> codec = HeterodyneCodec(HeterodyneParams(ImageSize(128, 8), n_steps=4, pitch_px=8, saturation_dn=256))
    >>> codec.n_frames, [round(x, 2) for x in codec.params.pitches_for("u")]
    (12, [8.0, 10.5, 13.79])
    >>> corr = codec.decode(codec.generate())
    >>> bool(np.abs(corr.u_proj[0] - np.arange(128)).max() < 0.01)
    True
    """

    NAME = "heterodyne"
    PARAMS = HeterodyneParams

    def _layout_axis(self, axis: str) -> None:
        p: HeterodyneParams = self._params  # type: ignore[assignment]
        for i, pitch in enumerate(p.pitches_for(axis)):
            key = self._FINE if i == 0 else f"f{i}"
            self._add_fringe(key, axis, pitch, p.n_steps, f"{axis} f{i}")

    def _axis_plan(self, axis: str) -> PhaseAxisPlan:
        p: HeterodyneParams = self._params  # type: ignore[assignment]
        pitches = p.pitches_for(axis)
        keys = [self._FINE] + [f"f{i}" for i in range(1, len(pitches))]
        levels = beat_hierarchy(pitches)
        top = abs(levels[-1].pitches_px[0])
        return PhaseAxisPlan(
            axis,  # type: ignore[arg-type]
            p.extent(axis),
            tuple(self._fringe_plan(k, axis) for k in keys),
            "heterodyne",
            start_rad=_single_period_start(p, axis, top),
            beat_pitches_px=tuple(lv.pitches_px[0] for lv in levels),
        )

    def _absolute(self, stack: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, WrappedPhase]:
        p: HeterodyneParams = self._params  # type: ignore[assignment]
        pitches = p.pitches_for(axis)
        keys = [self._FINE] + [f"f{i}" for i in range(1, len(pitches))]
        phases = []
        ok = None
        fine_wp = None
        for key in keys:
            wp, level_ok = self._decode_fringe(stack, self._fringes[(axis, key)])
            fine_wp = wp if fine_wp is None else fine_wp
            phases.append(wp.phase)
            ok = level_ok if ok is None else ok & level_ok
        top = abs(beat_hierarchy(pitches)[-1].pitches_px[0])
        absolute, agree = heterodyne_unwrap(
            phases,
            pitches,
            max_error_periods=p.max_error_periods,
            top_start_rad=_single_period_start(p, axis, top),
        )
        assert ok is not None and fine_wp is not None
        return absolute, ok & agree, fine_wp


class GrayPhaseCodec(_FringeCodec):
    """Gray-code period order + N-step phase shift, with a complementary Gray bit.

    Frame order per axis: the N phase steps, then the Gray bits of the half-period code,
    most significant first (``"u gray bit 5"`` ... ``"u gray bit 0 complementary"``).

    Examples
    --------
    >>> codec = GrayPhaseCodec(GrayPhaseParams(ImageSize(128, 8), n_steps=4, pitch_px=16, saturation_dn=256))
    >>> codec.n_frames, codec.frame_labels()[-1]
    (8, 'u gray bit 0 complementary')
    >>> corr = codec.decode(codec.generate())
    >>> bool(np.abs(corr.u_proj[0] - np.arange(128)).max() < 0.01)
    True
    """

    NAME = "gray_phase"
    PARAMS = GrayPhaseParams

    def _layout_axis(self, axis: str) -> None:
        p: GrayPhaseParams = self._params  # type: ignore[assignment]
        self._add_fringe(self._FINE, axis, p.pitch_for(axis), p.n_steps, f"{axis}")
        bits = []
        n = p.n_gray_bits(axis)
        for bit in range(n - 1, -1, -1):
            label = f"{axis} gray bit {bit}" + (" complementary" if bit == 0 else "")
            bits.append((self._add_label(label), bit))
        self._binary[axis] = bits

    def _binary_bits(self, axis: str) -> list[np.ndarray]:
        p: GrayPhaseParams = self._params  # type: ignore[assignment]
        codes = gray_encode(p.half_period_codes(axis))
        return [((codes >> bit) & 1).astype(bool) for _, bit in self._binary[axis]]

    def _axis_plan(self, axis: str) -> PhaseAxisPlan:
        p: GrayPhaseParams = self._params  # type: ignore[assignment]
        return PhaseAxisPlan(
            axis,  # type: ignore[arg-type]
            p.extent(axis),
            (self._fringe_plan(self._FINE, axis),),
            "gray",
            gray_indices=tuple(index for index, _ in self._binary[axis]),
            gray_max_code=int(p.half_period_codes(axis).max()),
        )

    def _absolute(self, stack: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, WrappedPhase]:
        p: GrayPhaseParams = self._params  # type: ignore[assignment]
        wp, ok = self._decode_fringe(stack, self._fringes[(axis, self._FINE)])
        threshold = wp.background
        code = np.zeros(threshold.shape, dtype=np.int64)
        binary_bit = np.zeros(threshold.shape, dtype=bool)
        for index, _bit in self._binary[axis]:
            frame = stack[index]
            with np.errstate(invalid="ignore"):
                bits = frame > threshold
            if np.issubdtype(frame.dtype, np.floating):
                ok &= np.isfinite(frame)
            binary_bit ^= bits
            code = (code << 1) | binary_bit
        ok &= code <= int(p.half_period_codes(axis).max())
        k = code >> 1
        k2 = (code + 1) >> 1
        absolute, agree = gray_phase_unwrap(wp.phase, k, k2)
        return absolute, ok & agree, wp
