"""SLStudio's further phase codecs, in SLStudio's frame layouts.

Captures made with SLStudio's codecs decode here when the codec is built with the
same projector size. Every fringe follows SLStudio's convention (the one of
:mod:`lightscan.patterns.phase_shift`): a fringe of pitch ``p`` px with shift ``delta``
shows the normalized light ``(1 + cos(2 pi x / p - delta)) / 2`` at the 0-based pixel
index ``x``, times 255, rounded to uint8 (SLStudio truncates; the difference is below
one level and does not move the phase by more than the 8-bit rounding does). All codecs
here encode the projector column ``u`` only.

=========================== ====== ============================================================================
codec (registry name)       frames layout (``layout="slstudio"``)
=========================== ====== ============================================================================
``slstudio_2p1``            3      Zhang's 2+1: ``u fringe 0`` (one period across the width, shift 0),
                                   ``u fringe 90`` (shift pi/2), ``flat`` (uniform level 128)
``slstudio_fast_ratio``     3      intensity ratio: ``half`` (uniform 128), ``white`` (uniform 255),
                                   ``u ramp`` (level ``255 u / (W - 1)``)
``slstudio_micro``          12     micro phase shifting (Gupta & Nayar): ``u f0 step 0..2`` (3 steps at
                                   75.02 px, shifts ``-2 pi k / 3``), then ``u f1`` .. ``u f9``: one frame
                                   each at 70.00, 71.32, 72.47, 73.72, 76.23, 77.35, 78.40, 79.22,
                                   80.00 px, shift pi for odd ``j`` and 0 for even ``j``
``slstudio_modulated``      12     modulated phase shifting (Chen et al.): ``u step x carrier y`` for
                                   ``x, y = 0..2``: fringe of ``W / 8`` px (shift ``2 pi x / 3``) times a
                                   perpendicular carrier ``(1 + cos(2 pi v / (H / 16) - 2 pi y / 3)) / 2``,
                                   then ``u cue step 0..2`` (one period across the width)
``slstudio_descatter``      6      high-frequency modulated fringes: ``u step 0..2``:
                                   ``1/2 + 1/2 cos(2 pi u / (W / 16) - delta) cos(2 pi v / 200 - delta)``,
                                   ``delta = 2 pi k / 3``, then ``u cue step 0..2``
=========================== ====== ============================================================================

Decoding gives ``u_proj`` (projector px), ``valid``, ``contrast`` (the codec's
peak-to-peak modulation, DN) and ``uncertainty_px`` (expected standard deviation of
``u_proj`` from the camera noise model ``read_noise_dn`` / ``electrons_per_dn``, derived per
codec in its docstring). Masked pixels are NaN: low modulation, saturation, a cue that
disagrees with the fine phase, coordinates outside the projector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.phase import TWO_PI, IntensityNoise, wrap_phase, wrapped_phase
from lightscan.decode.unwrap import single_period_phase, unwrap_with_reference
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import MIN_FRINGE_MODULATION, fringe_problems, reference_problems

__all__ = [
    "MICRO_PITCHES_PX",
    "SLSTUDIO_CODECS",
    "SLStudio2p1Codec",
    "SLStudio2p1Params",
    "SLStudioDescatterCodec",
    "SLStudioDescatterParams",
    "SLStudioFastRatioCodec",
    "SLStudioFastRatioParams",
    "SLStudioMicroCodec",
    "SLStudioMicroParams",
    "SLStudioModulatedCodec",
    "SLStudioModulatedParams",
    "build_slstudio_codec",
]

#: SLStudio's micro phase shifting pitches (px): the 3-step fringe first, then the nine single frames.
MICRO_PITCHES_PX = (75.02, 70.00, 71.32, 72.47, 73.72, 76.23, 77.35, 78.40, 79.22, 80.00)
#: Default lowest accepted modulation, as a fraction of the capture dtype's full scale.
DEFAULT_MIN_MODULATION_FRACTION = 0.02
_THREE = (0.0, TWO_PI / 3.0, 2.0 * TWO_PI / 3.0)
#: Light of SLStudio's uniform "half" level (128 of 255).
_HALF_LIGHT = 128.0 / 255.0


def _number(value: Any, name: str, *, lo: float | None = None, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)):
        bound = "" if lo is None else f" {'>' if lo_open else '>='} {lo:g}"
        raise InputError(f"{name}: expected a finite number{bound}, got {value!r}")
    return v


def _optional(value: Any, name: str, **kw: Any) -> float | None:
    return None if value is None else _number(value, name, **kw)


def _levels(light: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(255.0 * np.asarray(light, dtype=np.float64)), 0, 255).astype(np.uint8)


def _cosine(x: np.ndarray, pitch: float, shift: float) -> np.ndarray:
    """``(1 + cos(2 pi x / pitch - shift)) / 2``."""
    return 0.5 * (1.0 + np.cos(TWO_PI * x / pitch - shift))


@dataclass(frozen=True)
class _SLStudioParams:
    """Fields shared by SLStudio's codecs.

    ======================== ======= ====================================================================
    attribute                unit    meaning
    ======================== ======= ====================================================================
    projector_size           px      projector image size (ImageSize)
    layout                   --      frame layout; ``"slstudio"``: SLStudio's frames and order
    min_modulation           DN      lowest accepted modulation; ``None``: 2 % of the dtype's full scale
    saturation_dn            DN      pixels reaching this level in any frame are masked; ``None``: the
                                     dtype maximum for integer captures, no check for float
    max_error_periods        period  largest accepted disagreement between a cue and the fine phase
    read_noise_dn            DN      camera noise model for ``uncertainty_px``: read noise
    electrons_per_dn         e-/DN   conversion gain for shot noise; ``None``: no shot-noise term
    ======================== ======= ====================================================================
    """

    projector_size: ImageSize
    layout: str = "slstudio"
    min_modulation: float | None = None
    saturation_dn: float | None = None
    max_error_periods: float = 0.25
    read_noise_dn: float = 1.0
    electrons_per_dn: float | None = None

    LAYOUTS: ClassVar[tuple[str, ...]] = ("slstudio",)

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(
                f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__} "
                f"{self.projector_size!r}"
            )
        if self.projector_size.width < 4 or self.projector_size.height < 2:
            raise InputError(f"projector_size: expected at least 4x2 px, got {self.projector_size}")
        check_choice(self.layout, self.LAYOUTS, "layout")
        object.__setattr__(self, "min_modulation", _optional(self.min_modulation, "min_modulation", lo=0.0))
        object.__setattr__(self, "saturation_dn", _optional(self.saturation_dn, "saturation_dn", lo=0.0, lo_open=True))
        e = _number(self.max_error_periods, "max_error_periods", lo=0.0, lo_open=True)
        if e > 0.5:
            raise InputError(f"max_error_periods: expected a number in (0, 0.5], got {self.max_error_periods!r}")
        object.__setattr__(self, "max_error_periods", e)
        object.__setattr__(self, "read_noise_dn", _number(self.read_noise_dn, "read_noise_dn", lo=0.0))
        object.__setattr__(
            self, "electrons_per_dn", _optional(self.electrons_per_dn, "electrons_per_dn", lo=0.0, lo_open=True)
        )

    def noise_model(self, dtype: Any) -> IntensityNoise:
        """Camera noise model for captures of ``dtype`` (quantization step 1 for integers, 0 for floats)."""
        step = 1.0 if np.issubdtype(np.dtype(dtype), np.integer) else 0.0
        return IntensityNoise(self.read_noise_dn, self.electrons_per_dn, step)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``projector_size`` as a dict, tuples as lists)."""
        return params_to_dict(self)

    _TUPLE_FIELDS: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``projector_size`` is missing or a key is unknown.
        """
        return params_from_dict(cls, data, cls._TUPLE_FIELDS)


@dataclass(frozen=True)
class SLStudio2p1Params(_SLStudioParams):
    """2+1 phase shifting (see :class:`SLStudio2p1Codec`); the fields of :class:`_SLStudioParams`."""


@dataclass(frozen=True)
class SLStudioFastRatioParams(_SLStudioParams):
    """Fast ratio (see :class:`SLStudioFastRatioCodec`); the fields of :class:`_SLStudioParams`."""


@dataclass(frozen=True)
class SLStudioMicroParams(_SLStudioParams):
    """Micro phase shifting (see :class:`SLStudioMicroCodec`).

    ``pitches_px``: the 3-step pitch first, then one pitch per single frame (SLStudio's
    :data:`MICRO_PITCHES_PX`, all within 70..80 px). ``max_match_distance``: largest accepted
    distance between a pixel's normalized cosine vector and the best projector column's
    (dimensionless; vectors have ``len(pitches_px) + 1`` entries in [-1, 1]).
    ``min_match_margin``: the best column farther than half a fine period from the best
    match must be at least this much farther (same units): columns one fine period apart
    have similar vectors where every phase is near 0 or pi (the single frames carry cosines
    only), and there noise could pick the wrong period.
    """

    pitches_px: tuple[float, ...] = MICRO_PITCHES_PX
    max_match_distance: float = 0.6
    min_match_margin: float = 0.05

    _TUPLE_FIELDS: ClassVar[tuple[str, ...]] = ("pitches_px",)

    def __post_init__(self) -> None:
        super().__post_init__()
        p = self.pitches_px
        if (
            not isinstance(p, (tuple, list))
            or len(p) < 3
            or not all(not isinstance(x, bool) and isinstance(x, (int, float)) and x >= 2 for x in p)
        ):
            raise InputError(f"pitches_px: expected at least 3 pitches >= 2 px, got {p!r}")
        object.__setattr__(self, "pitches_px", tuple(float(x) for x in p))
        object.__setattr__(
            self, "max_match_distance", _number(self.max_match_distance, "max_match_distance", lo=0.0, lo_open=True)
        )
        object.__setattr__(self, "min_match_margin", _number(self.min_match_margin, "min_match_margin", lo=0.0))


@dataclass(frozen=True)
class SLStudioModulatedParams(_SLStudioParams):
    """Modulated phase shifting (see :class:`SLStudioModulatedCodec`).

    ``n_periods``: fringe periods across the width (SLStudio: 8); ``carrier_periods``:
    carrier periods across the height (SLStudio: 16; the carrier pitch must be >= 2 px).
    """

    n_periods: int = 8
    carrier_periods: int = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("n_periods", "carrier_periods"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(f"{name}: expected an integer >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.projector_size.width / self.n_periods < 2:
            raise InputError(f"n_periods: expected at most {self.projector_size.width // 2}, got {self.n_periods}")
        if self.projector_size.height / self.carrier_periods < 2:
            raise InputError(
                f"carrier_periods: expected at most {self.projector_size.height // 2}, got {self.carrier_periods}"
            )


@dataclass(frozen=True)
class SLStudioDescatterParams(_SLStudioParams):
    """Descattering phase shift (see :class:`SLStudioDescatterCodec`).

    ``n_periods``: fringe periods across the width (SLStudio: 16); ``carrier_pitch_px``:
    the row carrier's pitch (SLStudio: 200 px). ``layout``: ``"slstudio"`` (the carrier
    steps with the fringe, SLStudio's frames) or ``"static_carrier"`` (the carrier is the
    same in the three frames).
    """

    n_periods: int = 16
    carrier_pitch_px: float = 200.0

    LAYOUTS: ClassVar[tuple[str, ...]] = ("slstudio", "static_carrier")

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.n_periods
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"n_periods: expected an integer >= 1, got {n!r}")
        object.__setattr__(self, "n_periods", int(n))
        if self.projector_size.width / self.n_periods < 2:
            raise InputError(f"n_periods: expected at most {self.projector_size.width // 2}, got {n}")
        object.__setattr__(self, "carrier_pitch_px", _number(self.carrier_pitch_px, "carrier_pitch_px", lo=2.0))


# --- codecs ----------------------------------------------------------------------------------------------------------


class _SLStudioCodec(Codec):
    """Shared members of SLStudio's codecs: parameters, labels, masks, serialisation."""

    NAME: ClassVar[str] = ""
    DESCRIPTION: ClassVar[str] = ""
    PARAMS: ClassVar[type[_SLStudioParams]] = _SLStudioParams
    LABELS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params: _SLStudioParams) -> None:
        if not isinstance(params, self.PARAMS):
            raise InputError(f"params: expected {self.PARAMS.__name__}, got {type(params).__name__}")
        self._params: Any = params

    @property
    def name(self) -> str:
        """The registry name."""
        return self.NAME

    @property
    def params(self) -> Any:
        """The codec's frozen parameters."""
        return self._params

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame in projection order."""
        return self.LABELS

    @property
    def white_index(self) -> int | None:
        """``None``: no all-white frame (except for the fast ratio codec)."""
        return None

    @property
    def black_index(self) -> int | None:
        """``None``: no all-black frame."""
        return None

    def _layout_summary(self) -> str:
        return f"{self.name}, layout {self._params.layout}"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Codec:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``data`` names another codec or its parameters are invalid.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        values = dict(data)
        name = values.pop("name", cls.NAME)
        if name != cls.NAME:
            raise InputError(f"name: expected {cls.NAME!r}, got {name!r}")
        return cls(cls.PARAMS.from_dict(values))

    # helpers ----------------------------------------------------------------------------------------------------------
    def _columns(self) -> np.ndarray:
        return np.arange(self.projector_size.width, dtype=np.float64)

    def _rows(self) -> np.ndarray:
        return np.arange(self.projector_size.height, dtype=np.float64)

    def _broadcast_u(self, line: np.ndarray) -> np.ndarray:
        return np.broadcast_to(_levels(line)[None, :], self.projector_size.shape)

    def _min_modulation(self, dtype: np.dtype) -> float:
        if self._params.min_modulation is not None:
            return float(self._params.min_modulation)
        full = float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else 1.0
        return DEFAULT_MIN_MODULATION_FRACTION * full

    def _unsaturated(self, stack: np.ndarray) -> np.ndarray:
        sat = self._params.saturation_dn
        if sat is None and np.issubdtype(stack.dtype, np.integer):
            sat = float(np.iinfo(stack.dtype).max)
        ok = np.all(np.isfinite(stack), axis=0) if np.issubdtype(stack.dtype, np.floating) else True
        if sat is not None:
            ok = ok & ~np.any(stack >= sat, axis=0)
        return np.broadcast_to(ok, stack.shape[1:]).copy()

    def _result(self, u: np.ndarray, ok: np.ndarray, contrast: np.ndarray, sigma_u: np.ndarray) -> Correspondence:
        width = self.projector_size.width
        with np.errstate(invalid="ignore"):
            ok = ok & np.isfinite(u) & (u >= -0.5) & (u <= width - 0.5) & np.isfinite(sigma_u)
        return Correspondence(
            np.where(ok, u, np.nan),
            None,
            ok,
            self.projector_size,
            contrast=np.asarray(contrast, dtype=np.float32),
            uncertainty_px=np.where(ok, sigma_u, np.nan).astype(np.float32),
        )

    def _prepare(self, captures: np.ndarray, check: bool) -> np.ndarray:
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        return stack

    def _fine_and_cue(
        self, fine: Any, cue_frames: np.ndarray, ratio: float, stack: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unwrap the fine phase ``fine`` (rad) with a 3-step one-period cue; ``ratio`` = cue pitch / fine pitch."""
        cue = wrapped_phase(cue_frames, np.asarray(_THREE))
        start = -math.pi / self.projector_size.width  # the cue's seam half a projector pixel before column 0
        reference = single_period_phase(cue.phase, start_rad=start) * ratio
        absolute, ok = unwrap_with_reference(fine, reference, max_error_periods=self._params.max_error_periods)
        ok &= cue.modulation >= self._min_modulation(stack.dtype)
        return absolute, ok

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode a capture stack (see the codec's docstring for the frames and the noise model).

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array
            The frames in the order of :meth:`frame_labels` (DN, integer or float).
        check : bool
            Refuse frames that do not behave as this codec's (:meth:`check_sequence`).

        Returns
        -------
        Correspondence
            ``u_proj`` (projector px, NaN where invalid), ``valid``, ``contrast`` (DN),
            ``uncertainty_px`` (px).

        Raises
        ------
        ShapeError, InputError
            As :meth:`check_captures`.
        SequenceError
            With ``check=True``, for frames that do not fit the codec.
        """
        stack = self._prepare(captures, check)
        return self._decode(stack.astype(np.float64, copy=False), stack.dtype, self._unsaturated(stack))

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:  # pragma: no cover
        raise NotImplementedError


class SLStudio2p1Codec(_SLStudioCodec):
    """Zhang's 2+1 phase shifting in SLStudio's layout: two fringe frames and one flat frame.

    Frames (``W`` = projector width, one period across it):

    ===== =============== ======================================================
    index label           light
    ===== =============== ======================================================
    0     ``u fringe 0``  ``(1 + cos(2 pi u / W)) / 2``
    1     ``u fringe 90`` ``(1 + cos(2 pi u / W - pi / 2)) / 2``
    2     ``flat``        ``1 / 2`` (level 128)
    ===== =============== ======================================================

    Decoding: ``phi = atan2(I1 - I2, I0 - I2)``, ``u = W phi / (2 pi)`` in ``[-0.5, W - 0.5)``.
    With ``B`` the fringe amplitude (``contrast = 2 B``) and independent noise ``sigma_k`` per
    frame, ``sigma_phi**2 = (sigma_0**2 sin**2 phi + sigma_1**2 cos**2 phi + sigma_2**2
    (cos phi - sin phi)**2) / B**2`` (on average ``2 sigma**2 / B**2``), and
    ``uncertainty_px = W / (2 pi) sigma_phi``. SLStudio also smooths ``u`` and compensates
    motion between frames; neither is done here.

    Examples
    --------
    >>> codec = SLStudio2p1Codec(SLStudio2p1Params(ImageSize(64, 4), saturation_dn=256))
    >>> codec.frame_labels()
    ('u fringe 0', 'u fringe 90', 'flat')
    >>> bool(np.abs(codec.decode(codec.generate()).u_proj[0] - np.arange(64)).max() < 0.1)
    True
    """

    DESCRIPTION = "SLStudio's 2+1 phase shift: two one-period fringes and a flat frame"
    NAME = "slstudio_2p1"
    PARAMS = SLStudio2p1Params
    LABELS = ("u fringe 0", "u fringe 90", "flat")

    def generate(self) -> np.ndarray:
        """The 3 frames, ``(3, Hp, Wp)`` uint8."""
        w = self.projector_size.width
        u = self._columns()
        frames = np.empty((3, *self.projector_size.shape), dtype=np.uint8)
        frames[0] = self._broadcast_u(_cosine(u, w, 0.0))
        frames[1] = self._broadcast_u(_cosine(u, w, math.pi / 2))
        frames[2] = round(255 * _HALF_LIGHT)
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        flat = sample[2]
        lit = flat >= default_min_contrast(dtype)
        if not lit.any():
            return []
        modulation = np.hypot(sample[0, lit] - flat[lit], sample[1, lit] - flat[lit])
        ratio = float(np.median(modulation / flat[lit]))
        if ratio < MIN_FRINGE_MODULATION:
            return [
                f"frames 0, 1 ('u fringe 0', 'u fringe 90') do not differ from frame 2 ('flat'): median "
                f"modulation {ratio * 100:.1f} % of the flat level (at least {MIN_FRINGE_MODULATION * 100:.0f} % expected)"
            ]
        return []

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:
        w = self.projector_size.width
        # the flat frame shows level 128, the fringes' mean light is 127.5 / 255: I2 = A + B (1 + eps) with
        # eps = 2 * 128 / 255 - 1, so the fringe terms are I0 - I2 + eps B and I1 - I2 + eps B (B from 3 iterations)
        eps = 2.0 * _HALF_LIGHT - 1.0
        c0, s0 = f[0] - f[2], f[1] - f[2]
        c, s = c0, s0
        for _ in range(3):
            b = np.hypot(c, s)
            c, s = c0 + eps * b, s0 + eps * b
        b = np.hypot(c, s)
        phi = single_period_phase(np.arctan2(s, c), start_rad=-math.pi / w)
        noise = self._params.noise_model(dtype)
        var = noise.variance(f)
        with np.errstate(divide="ignore", invalid="ignore"):
            sin, cos = s / b, c / b
            var_phi = (var[0] * sin**2 + var[1] * cos**2 + var[2] * (cos - sin) ** 2) / b**2
        ok &= b >= self._min_modulation(dtype)
        return self._result(w * phi / TWO_PI, ok, 2.0 * b, w / TWO_PI * np.sqrt(var_phi))


class SLStudioFastRatioCodec(_SLStudioCodec):
    """The intensity-ratio ("fast ratio") codec in SLStudio's layout: two flat frames and a ramp.

    ===== =========== ==========================================
    index label       light
    ===== =========== ==========================================
    0     ``half``    ``1 / 2`` (level 128)
    1     ``white``   1 (level 255)
    2     ``u ramp``  ``u / (W - 1)`` (level ``255 u / (W - 1)``)
    ===== =========== ==========================================

    Decoding: ``r = (I2 - I0) / (I1 - I0)`` and, with ``h = 128 / 255`` the light of the
    half frame, ``u = (W - 1) (h + r (1 - h))``. (SLStudio takes ``h = 1/2`` and scales by
    ``W``: its coordinate is off by about ``-W / 254`` px at column 0 to +1 px at the last
    column, -7.2 to +1 px for a 1824 px wide projector.) The ratio cancels albedo, shading and ambient light. With
    ``G = (I1 - I0) / (1 - h)`` (``contrast``: white minus black) and noise ``sigma_k`` per frame,
    ``uncertainty_px = (W - 1) / G * sqrt(sigma_2**2 + r**2 sigma_1**2 + (1 - r)**2 sigma_0**2)``.
    The ramp's own 8-bit levels limit it further to ``(W - 1) / 255 / sqrt(12)`` px RMS.

    Examples
    --------
    >>> codec = SLStudioFastRatioCodec(SLStudioFastRatioParams(ImageSize(64, 4), saturation_dn=256))
    >>> codec.white_index, codec.frame_labels()
    (1, ('half', 'white', 'u ramp'))
    >>> bool(np.abs(codec.decode(codec.generate()).u_proj[0] - np.arange(64)).max() <= 0.5 * 63 / 255)
    True
    """

    DESCRIPTION = "SLStudio's intensity ratio: half, white and a column ramp"
    NAME = "slstudio_fast_ratio"
    PARAMS = SLStudioFastRatioParams
    LABELS = ("half", "white", "u ramp")

    @property
    def white_index(self) -> int | None:
        """Frame 1 is all white."""
        return 1

    def generate(self) -> np.ndarray:
        """The 3 frames, ``(3, Hp, Wp)`` uint8."""
        w = self.projector_size.width
        frames = np.empty((3, *self.projector_size.shape), dtype=np.uint8)
        frames[0] = round(255 * _HALF_LIGHT)
        frames[1] = 255
        frames[2] = self._broadcast_u(self._columns() / (w - 1))
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        problems, _ = reference_problems(sample, 1, 0, self.LABELS, default_min_contrast(dtype))
        return problems

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:
        w = self.projector_size.width
        h = _HALF_LIGHT
        d = f[1] - f[0]  # G (1 - h)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (f[2] - f[0]) / d
        var = self._params.noise_model(dtype).variance(f)
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = (w - 1) * (1.0 - h) / d * np.sqrt(var[2] + r**2 * var[1] + (1.0 - r) ** 2 * var[0])
        gain = d / (1.0 - h)
        ok &= gain >= self._min_modulation(dtype)
        return self._result((w - 1) * (h + r * (1.0 - h)), ok, gain, sigma)


class SLStudioMicroCodec(_SLStudioCodec):
    """Micro phase shifting (Gupta & Nayar) in SLStudio's layout: all fringes within a narrow band of pitches.

    Frames (pitches ``p_0 .. p_F-1`` of :attr:`SLStudioMicroParams.pitches_px`, SLStudio:
    75.02, 70.00, 71.32, 72.47, 73.72, 76.23, 77.35, 78.40, 79.22, 80.00 px):

    ============ ================ ===================================================
    index        label            light
    ============ ================ ===================================================
    0, 1, 2      ``u f0 step k``  ``(1 + cos(2 pi u / p_0 + 2 pi k / 3)) / 2``
    2 + j        ``u f{j}``       ``(1 + cos(2 pi u / p_j - s_j)) / 2``, ``s_j = pi`` for odd ``j``,
                                  0 for even ``j`` (``j = 1 .. F - 1``)
    ============ ================ ===================================================

    Decoding: per pixel the ``F + 2`` unknowns ``A, B cos phi_0, B sin phi_0, B cos phi_j``
    solve the ``F + 2`` frames exactly; divided by ``B`` they form a vector that is matched
    to the nearest projector column (the beat of the close pitches makes it unique across
    the projector); that column unwraps the 3-step phase ``phi_0``. ``A`` and ``phi_0`` come
    from the 3-step frames only, so ``uncertainty_px = p_0 / (2 pi) sqrt(2 / 3) sigma_I / B``.
    Pixels whose best match is farther than ``max_match_distance``, whose runner-up a period
    away is within ``min_match_margin`` of it, or whose match and phase disagree by more
    than ``max_error_periods`` are masked.

    Examples
    --------
    >>> codec = SLStudioMicroCodec(SLStudioMicroParams(ImageSize(64, 4), saturation_dn=256))
    >>> codec.n_frames, codec.frame_labels()[3], codec.frame_labels()[-1]
    (12, 'u f1', 'u f9')
    >>> bool(np.abs(codec.decode(codec.generate()).u_proj[0] - np.arange(64)).max() < 0.1)
    True
    """

    DESCRIPTION = "SLStudio's micro phase shifting: 10 close pitches, unwrapped by their beat"
    NAME = "slstudio_micro"
    PARAMS = SLStudioMicroParams
    _CHUNK = 8192

    def frame_labels(self) -> tuple[str, ...]:
        """``u f0 step 0..2`` then ``u f1`` .. ``u f{F-1}``."""
        n = len(self._params.pitches_px)
        return tuple(f"u f0 step {k}" for k in range(3)) + tuple(f"u f{j}" for j in range(1, n))

    def _shifts(self) -> np.ndarray:
        """Shift ``delta`` of the 3-step frames (model ``cos(phi - delta)``)."""
        return -np.asarray(_THREE)

    def generate(self) -> np.ndarray:
        """The ``F + 2`` frames, ``(F + 2, Hp, Wp)`` uint8."""
        pitches = self._params.pitches_px
        u = self._columns()
        frames = np.empty((self.n_frames, *self.projector_size.shape), dtype=np.uint8)
        for k, delta in enumerate(self._shifts()):
            frames[k] = self._broadcast_u(_cosine(u, pitches[0], delta))
        for j in range(1, len(pitches)):
            frames[2 + j] = self._broadcast_u(_cosine(u, pitches[j], math.pi if j % 2 else 0.0))
        return frames

    def _system(self) -> np.ndarray:
        n = len(self._params.pitches_px) + 2
        m = np.zeros((n, n))
        m[:, 0] = 1.0
        for k, delta in enumerate(self._shifts()):
            m[k, 1], m[k, 2] = math.cos(delta), math.sin(delta)
        for j in range(1, n - 2):
            m[2 + j, 2 + j] = -1.0 if j % 2 else 1.0
        return m

    def _reference(self) -> np.ndarray:
        """``(F + 1, W)`` normalized cosine vector of every projector column."""
        pitches = self._params.pitches_px
        u = self._columns()
        rows = [np.cos(TWO_PI * u / pitches[0]), np.sin(TWO_PI * u / pitches[0])]
        rows += [np.cos(TWO_PI * u / p) for p in pitches[1:]]
        return np.array(rows)

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        return fringe_problems(
            sample, [((0, 1, 2), tuple(self._shifts()))], self.frame_labels(), default_min_contrast(dtype)
        )

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:
        p0 = self._params.pitches_px[0]
        h, w = f.shape[1:]
        solved = np.tensordot(np.linalg.inv(self._system()), f, axes=(1, 0))  # (F + 2, H, W)
        b = np.hypot(solved[1], solved[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            vec = (solved[1:] / b).reshape(len(solved) - 1, -1).T.astype(np.float32)  # (n, F + 1)
        ref = self._reference().astype(np.float32)  # (F + 1, W)
        ref_sq = (ref**2).sum(axis=0)
        match = np.zeros(vec.shape[0], dtype=np.float64)
        dist = np.full(vec.shape[0], np.inf)
        margin = np.zeros(vec.shape[0])
        finite = np.all(np.isfinite(vec), axis=1)
        vec = np.where(finite[:, None], vec, 0.0)
        cols = np.arange(ref.shape[1])
        for start in range(0, vec.shape[0], self._CHUNK):
            block = vec[start : start + self._CHUNK]
            norm = (block**2).sum(axis=1)
            d = ref_sq[None, :] - 2.0 * (block @ ref)
            best = np.argmin(d, axis=1)
            rows = np.arange(len(best))
            first = np.sqrt(np.maximum(d[rows, best] + norm, 0.0))
            # the best column more than half a fine period away: a period error if it comes close
            d[np.abs(cols[None, :] - best[:, None]) < p0 / 2] = np.inf
            second = np.sqrt(np.maximum(d.min(axis=1) + norm, 0.0))
            match[start : start + self._CHUNK] = best
            dist[start : start + self._CHUNK] = first
            margin[start : start + self._CHUNK] = second - first
        dist = np.where(finite, dist, np.inf).reshape(h, w)
        margin = margin.reshape(h, w)
        phi0 = wrap_phase(np.arctan2(solved[2], solved[1]))
        absolute, agree = unwrap_with_reference(
            phi0, TWO_PI * match.reshape(h, w) / p0, max_error_periods=self._params.max_error_periods
        )
        wp = wrapped_phase(f[:3], self._shifts())
        sigma = p0 / TWO_PI * wp.phase_std(self._params.noise_model(dtype).std(wp.background))
        ok &= agree & (b >= self._min_modulation(dtype)) & (dist <= self._params.max_match_distance)
        ok &= margin >= self._params.min_match_margin
        return self._result(p0 * absolute / TWO_PI, ok, 2.0 * b, sigma)


class SLStudioModulatedCodec(_SLStudioCodec):
    """Modulated phase shifting (Chen et al.) in SLStudio's layout: fringes times a perpendicular carrier.

    Light that reaches the camera directly keeps the carrier; light scattered or
    reflected within the scene averages it away. Frames (fringe pitch ``p = W / 8``,
    carrier pitch ``q = H / 16``, ``delta_k = 2 pi k / 3``):

    ============ ========================= =================================================
    index        label                     light
    ============ ========================= =================================================
    3 x + y      ``u step x carrier y``    ``(1 + cos(2 pi u / p - delta_x)) / 2 *
                                           (1 + cos(2 pi v / q - delta_y)) / 2``
    9, 10, 11    ``u cue step k``          ``(1 + cos(2 pi u / W - delta_k)) / 2``
    ============ ========================= =================================================

    Decoding: for each ``x`` the carrier amplitude ``M_x`` of its three frames (the
    3-step modulation over ``y``) is the direct light of the fringe frame ``x``,
    ``M_x = D (1 + cos(phi - delta_x)) / 4``; the 3-step phase of ``M_0, M_1, M_2`` is the
    fringe phase, unwrapped with the cue. Noise: each ``M_x`` has the amplitude noise of a
    3-step fit, ``sigma_M = sqrt(2 / 3) sigma_I``, so ``sigma_phi = sqrt(2 / 3) sigma_M / B_M``
    with ``B_M`` the modulation of the ``M_x`` (``contrast = 2 B_M``) and
    ``uncertainty_px = p / (2 pi) sigma_phi``.

    Examples
    --------
    >>> codec = SLStudioModulatedCodec(SLStudioModulatedParams(ImageSize(64, 48), saturation_dn=256))
    >>> codec.n_frames, codec.frame_labels()[4]
    (12, 'u step 1 carrier 1')
    >>> bool(np.abs(codec.decode(codec.generate()).u_proj - np.arange(64)).max() < 0.1)
    True
    """

    DESCRIPTION = "SLStudio's modulated phase shift: fringes times a row carrier (direct light), cue"
    NAME = "slstudio_modulated"
    PARAMS = SLStudioModulatedParams
    LABELS = tuple(f"u step {x} carrier {y}" for x in range(3) for y in range(3)) + tuple(
        f"u cue step {k}" for k in range(3)
    )

    def generate(self) -> np.ndarray:
        """The 12 frames, ``(12, Hp, Wp)`` uint8."""
        p: SLStudioModulatedParams = self._params  # type: ignore[assignment]
        hp, wp = self.projector_size.shape
        u, v = self._columns(), self._rows()
        frames = np.empty((12, hp, wp), dtype=np.uint8)
        for x, dx in enumerate(_THREE):
            fringe = _cosine(u, wp / p.n_periods, dx)
            for y, dy in enumerate(_THREE):
                carrier = _cosine(v, hp / p.carrier_periods, dy)
                frames[3 * x + y] = _levels(carrier[:, None] * fringe[None, :])
        for k, d in enumerate(_THREE):
            frames[9 + k] = self._broadcast_u(_cosine(u, wp, d))
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        groups = [((3 * x, 3 * x + 1, 3 * x + 2), _THREE) for x in range(3)] + [((9, 10, 11), _THREE)]
        # the first carrier group (modulated wherever its fringe is not dark: the median sees it) and the cue
        return fringe_problems(sample, groups[:1] + groups[3:], self.LABELS, default_min_contrast(dtype))

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:
        p: SLStudioModulatedParams = self._params  # type: ignore[assignment]
        wp = self.projector_size.width
        shifts = np.asarray(_THREE)
        carriers = [wrapped_phase(f[3 * x : 3 * x + 3], shifts) for x in range(3)]
        amplitude = np.stack([c.modulation for c in carriers])  # M_x
        fringe = wrapped_phase(amplitude, shifts)
        absolute, agree = self._fine_and_cue(fringe.phase, f[9:12], float(p.n_periods), f)
        noise = p.noise_model(dtype)
        sigma_m = math.sqrt(2.0 / 3.0) * noise.std(f[:9].mean(axis=0))
        pitch = wp / p.n_periods
        sigma = pitch / TWO_PI * fringe.phase_std(sigma_m)
        ok &= agree & (fringe.modulation >= self._min_modulation(dtype) / 4.0)
        return self._result(pitch * absolute / TWO_PI, ok, 2.0 * fringe.modulation, sigma)


class SLStudioDescatterCodec(_SLStudioCodec):
    """The descattering phase shift in SLStudio's layout: fringes times a high-frequency row carrier.

    Frames (``p = W / 16``, carrier pitch ``R = 200`` px, ``delta_k = 2 pi k / 3``):

    ============ ================== ==========================================================
    index        label              light
    ============ ================== ==========================================================
    0, 1, 2      ``u step k``       ``1/2 + 1/2 cos(2 pi u / p - delta_k) cos(2 pi v / R - c_k)``
    3, 4, 5      ``u cue step k``   ``(1 + cos(2 pi u / W - delta_k)) / 2``
    ============ ================== ==========================================================

    ``layout="slstudio"``: ``c_k = delta_k`` (SLStudio's frames). The product is then
    ``cos(a - b) / 4 + cos(a + b - 2 delta_k) / 4`` (``a``, ``b`` the column and row phases) and
    the frames are a 3-step fringe of phase ``a + b`` with the shifts ``2 delta_k`` (0, 4 pi/3,
    2 pi/3: the reverse order; read with the shifts ``delta_k`` the frames give ``-(a + b)``).
    The decoded coordinate is ``u + p v / R``, sheared along the projector rows by up to
    ``p H / R`` px: it decodes SLStudio's captures, but only ``v = 0`` is a true column;
    measure with the other layout. ``layout="static_carrier"``: ``c_k = 0``: the
    3-step phase is ``a`` or ``a + pi`` where the carrier is negative, with modulation
    ``B = |cos b| / 2`` of the light; twice the phase is unambiguous and is unwrapped with
    the cue (ratio 32), then halved. Rows near the carrier's zeros have little modulation and
    are masked. Noise: ``uncertainty_px = p / (2 pi) sqrt(2 / 3) sigma_I / B``.

    Examples
    --------
    >>> params = SLStudioDescatterParams(ImageSize(64, 48), layout="static_carrier", saturation_dn=256)
    >>> codec = SLStudioDescatterCodec(params)
    >>> corr = codec.decode(codec.generate())
    >>> bool(np.nanmax(np.abs(corr.u_proj - np.arange(64))) < 0.1), bool(corr.valid.mean() > 0.7)
    (True, True)
    """

    DESCRIPTION = "SLStudio's descattering phase shift: fringes times a high-frequency carrier, cue"
    NAME = "slstudio_descatter"
    PARAMS = SLStudioDescatterParams
    LABELS = tuple(f"u step {k}" for k in range(3)) + tuple(f"u cue step {k}" for k in range(3))

    def generate(self) -> np.ndarray:
        """The 6 frames, ``(6, Hp, Wp)`` uint8."""
        p: SLStudioDescatterParams = self._params  # type: ignore[assignment]
        hp, wp = self.projector_size.shape
        u, v = self._columns(), self._rows()
        frames = np.empty((6, hp, wp), dtype=np.uint8)
        stepped = p.layout == "slstudio"
        for k, d in enumerate(_THREE):
            carrier = np.cos(TWO_PI * v / p.carrier_pitch_px - (d if stepped else 0.0))
            fringe = np.cos(TWO_PI * u / (wp / p.n_periods) - d)
            frames[k] = _levels(0.5 + 0.5 * carrier[:, None] * fringe[None, :])
            frames[3 + k] = self._broadcast_u(_cosine(u, wp, d))
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: Any) -> list[str]:
        return fringe_problems(sample, [((3, 4, 5), _THREE)], self.LABELS, default_min_contrast(dtype))

    def _decode(self, f: np.ndarray, dtype: np.dtype, ok: np.ndarray) -> Correspondence:
        p: SLStudioDescatterParams = self._params  # type: ignore[assignment]
        pitch = self.projector_size.width / p.n_periods
        stepped = p.layout == "slstudio"
        # stepped carrier: the fringe term is cos(a + b - 2 delta_k), i.e. shifts 2 delta_k = 0, 4 pi/3, 2 pi/3
        fine = wrapped_phase(f[:3], 2.0 * np.asarray(_THREE) if stepped else np.asarray(_THREE))
        if stepped:
            absolute, agree = self._fine_and_cue(fine.phase, f[3:6], float(p.n_periods), f)
        else:
            doubled, agree = self._fine_and_cue(2.0 * fine.phase, f[3:6], 2.0 * p.n_periods, f)
            absolute = doubled / 2.0
        sigma = pitch / TWO_PI * fine.phase_std(p.noise_model(dtype).std(fine.background))
        ok &= agree & (fine.modulation >= self._min_modulation(dtype))
        return self._result(pitch * absolute / TWO_PI, ok, 2.0 * fine.modulation, sigma)


#: The codec classes by registry name.
SLSTUDIO_CODECS: dict[str, type[_SLStudioCodec]] = {
    cls.NAME: cls
    for cls in (
        SLStudio2p1Codec,
        SLStudioFastRatioCodec,
        SLStudioMicroCodec,
        SLStudioModulatedCodec,
        SLStudioDescatterCodec,
    )
}


def build_slstudio_codec(name: str, projector_size: ImageSize, **params: Any) -> Codec:
    """Build SLStudio codec ``name`` (a key of :data:`SLSTUDIO_CODECS`) with keyword parameters.

    Raises
    ------
    InputError
        For an unknown name or parameter (the message lists the valid ones).
    """
    if name not in SLSTUDIO_CODECS:
        raise InputError(f"name: expected one of {sorted(SLSTUDIO_CODECS)}, got {name!r}")
    cls = SLSTUDIO_CODECS[name]
    allowed = [f.name for f in fields(cls.PARAMS) if f.name != "projector_size"]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(f"{name} codec: unknown parameters {unknown}; expected some of {allowed}")
    if isinstance(params.get("pitches_px"), list):
        params["pitches_px"] = tuple(params["pitches_px"])
    return cls(cls.PARAMS(projector_size=projector_size, **params))
