"""The frames of a correction run and the decoding of one sensor's samples under them.

Frame order (``T = n_frames``):

================================ ==========================================================
frames                           meaning
================================ ==========================================================
0: ``white``, 1: ``black``       illumination detection: each sensor's own threshold is the
                                 mean of its two readings, its contrast their difference
``u bit n-1`` ... ``u bit d``    X Gray code, most significant bit first (``bits`` frames)
``v bit n-1`` ... ``v bit d``    Y Gray code (``bits`` frames)
``u phase 0`` ... (optional)     ``phase_steps`` shifted fringes per axis for sub-pixel
``v phase 0`` ...                refinement
================================ ==========================================================

The Gray-code frames are those of :class:`~lightscan.patterns.GrayCodeCodec` (one codec per
axis, no inverse frames, ``drop_lsb = ceil(log2(extent)) - bits``), and their decoding is
that codec's per-pixel classification against the mean of white and black, applied to the
sensors' readings as if each sensor were one camera pixel. With ``bits`` bits on an axis of
``2**n`` px each code names a stripe of ``w = 2**(n - bits)`` px (4 px for 8 bits on 1024 px)
and the coordinate reported is the stripe's centre: within ``w / 2`` of the truth for a
sensor classified right, within ``w`` for one sitting on a stripe edge under blur (Gray
code: only one bit is in doubt there). The fringes are those of
:func:`~lightscan.patterns.phase_shift.fringe_line` (pitch ``phase_pitch_px``, default
``4 w``); their wrapped phase (:func:`~lightscan.decode.phase.wrapped_phase`) is unwrapped
with the Gray-code coordinate, which must be within a quarter pitch of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.phase import TWO_PI, equal_shifts, wrapped_phase
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams, n_code_bits
from lightscan.patterns.phase_shift import fringe_line

__all__ = [
    "DEFAULT_BITS",
    "DEFAULT_PHASE_STEPS",
    "CorrectionPatterns",
    "PatternParams",
    "SensorDecode",
]

#: Gray-code frames per axis by default (±4 px of a 1024 px axis: 4 px stripes).
DEFAULT_BITS = 8
#: Phase-shift steps per axis when refining: phase noise sqrt(2/N) sigma_I / B = 0.5 sigma_I / B rad for N = 8.
DEFAULT_PHASE_STEPS = 8
#: Default fringe pitch in stripes of the Gray code: a sensor one stripe off still unwraps right.
PITCH_IN_STRIPES = 4
AXES = ("u", "v")


@dataclass(frozen=True)
class PatternParams:
    """Parameters of the frames of a correction run.

    ================ ======= ===================================================================
    attribute        unit    meaning
    ================ ======= ===================================================================
    projector_size   px      the projector image size
    bits             --      Gray-code frames per axis, 1 .. ``ceil(log2(extent))`` of the
                             smaller axis' code (default 8)
    refine           --      add phase-shift frames for sub-pixel coordinates
    phase_steps      --      phase steps per axis when refining (>= 3)
    phase_pitch_px   px      fringe pitch; ``None``: 4 stripes of the axis' Gray code
    ================ ======= ===================================================================

    Raises
    ------
    InputError
        Bits outside the range of either axis, fewer than 3 steps, a pitch that the Gray code
        cannot unwrap (below 2 stripes) or a non-positive pitch.
    """

    projector_size: ImageSize
    bits: int = DEFAULT_BITS
    refine: bool = False
    phase_steps: int = DEFAULT_PHASE_STEPS
    phase_pitch_px: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        top = min(n_code_bits(self.projector_size.width), n_code_bits(self.projector_size.height))
        b = self.bits
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 1 <= b <= top:
            raise InputError(f"bits: expected an integer in 1..{top} for a {self.projector_size} projector, got {b!r}")
        object.__setattr__(self, "bits", int(b))
        object.__setattr__(self, "refine", bool(self.refine))
        n = self.phase_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
            raise InputError(f"phase_steps: expected an integer >= 3, got {n!r}")
        object.__setattr__(self, "phase_steps", int(n))
        if self.phase_pitch_px is not None:
            p = float(self.phase_pitch_px)
            widest = max(self.stripe_px(a) for a in AXES)
            if not (np.isfinite(p) and p >= 2 * widest):
                raise InputError(
                    f"phase_pitch_px: expected at least 2 Gray-code stripes ({2 * widest} px) so that the code "
                    f"unwraps the phase, got {self.phase_pitch_px!r}"
                )
            object.__setattr__(self, "phase_pitch_px", p)

    def extent_px(self, axis: str) -> int:
        """Projector columns (``"u"``) or rows (``"v"``)."""
        return self.projector_size.width if axis == "u" else self.projector_size.height

    def drop_lsb(self, axis: str) -> int:
        """Gray-code bits of ``axis`` not projected."""
        return n_code_bits(self.extent_px(axis)) - self.bits

    def stripe_px(self, axis: str) -> int:
        """Width of the finest projected stripe of ``axis`` (px): ``2 ** drop_lsb``."""
        return 1 << self.drop_lsb(axis)

    def pitch_px(self, axis: str) -> float:
        """Fringe pitch of ``axis`` (px)."""
        if self.phase_pitch_px is not None:
            return self.phase_pitch_px
        return float(PITCH_IN_STRIPES * self.stripe_px(axis))

    def to_dict(self) -> dict[str, Any]:
        return {
            "projector_size": self.projector_size.to_dict(),
            "bits": self.bits,
            "refine": self.refine,
            "phase_steps": self.phase_steps,
            "phase_pitch_px": self.phase_pitch_px,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PatternParams:
        if not isinstance(data, dict) or "projector_size" not in data:
            raise InputError(f"PatternParams: expected a mapping with 'projector_size', got {data!r}")
        kwargs = dict(data)
        kwargs["projector_size"] = ImageSize.from_dict(kwargs["projector_size"])
        return cls(**kwargs)


@dataclass(frozen=True)
class SensorDecode:
    """Decoded readings of K sensors.

    Attributes
    ----------
    proj_px : (K, 2) float64
        Projector coordinates ``(u, v)`` (px), NaN where not ok.
    ok : (K,) bool
    reasons : tuple of (str or None)
        Why each sensor failed (``None`` where ok).
    white, black, contrast : (K,) float64
        Readings under white and black and their difference (sensor counts).
    """

    proj_px: np.ndarray
    ok: np.ndarray
    reasons: tuple[str | None, ...]
    white: np.ndarray
    black: np.ndarray
    contrast: np.ndarray


class CorrectionPatterns:
    """The frames of a correction run (see the module table) and the decoding of sensor readings.

    Parameters
    ----------
    params : PatternParams

    Examples
    --------
    >>> pats = CorrectionPatterns(PatternParams(ImageSize(1024, 768)))
    >>> pats.n_frames, pats.frame_labels()[:3], pats.stripe_px("u")
    (18, ('white', 'black', 'u bit 9'), 4)
    >>> frames = pats.generate()
    >>> samples = frames[:, [100, 500], [30, 900]].T.astype(float)  # two "sensors" at (30, 100), (900, 500)
    >>> pats.decode(samples, min_contrast=10.0).proj_px.tolist()
    [[29.5, 101.5], [901.5, 501.5]]
    """

    def __init__(self, params: PatternParams) -> None:
        if not isinstance(params, PatternParams):
            raise InputError(f"params: expected PatternParams, got {type(params).__name__}")
        self._params = params
        self._codecs = {axis: self._codec(axis, 1.0) for axis in AXES}
        labels = ["white", "black"]
        self._bit_slices: dict[str, slice] = {}
        for axis in AXES:
            codec_labels = [x for x in self._codecs[axis].frame_labels() if x not in ("white", "black")]
            self._bit_slices[axis] = slice(len(labels), len(labels) + len(codec_labels))
            labels.extend(codec_labels)
        self._phase_slices: dict[str, slice] = {}
        if params.refine:
            for axis in AXES:
                start = len(labels)
                labels.extend(f"{axis} phase {k}" for k in range(params.phase_steps))
                self._phase_slices[axis] = slice(start, len(labels))
        self._labels = tuple(labels)
        self._shifts = equal_shifts(params.phase_steps)

    def _codec(self, axis: str, min_contrast: float) -> GrayCodeCodec:
        p = self._params
        return GrayCodeCodec(
            GrayCodeParams(
                p.projector_size,
                axes=axis,  # type: ignore[arg-type]
                code="gray",
                inverse=False,
                references="last",
                drop_lsb=p.drop_lsb(axis),
                classify="per_pixel",
                min_contrast=min_contrast,
                max_jump_stripes=None,
                min_relative_contrast=None,
            )
        )

    @property
    def params(self) -> PatternParams:
        return self._params

    @property
    def projector_size(self) -> ImageSize:
        return self._params.projector_size

    @property
    def n_frames(self) -> int:
        return len(self._labels)

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame in projection order (``"white"``, ``"u bit 9"``, ``"v phase 2"``, ...)."""
        return self._labels

    @property
    def white_index(self) -> int:
        return 0

    @property
    def black_index(self) -> int:
        return 1

    @property
    def code_indices(self) -> tuple[int, ...]:
        """Indices of the coordinate-detection frames (Gray code, then phase)."""
        return tuple(range(2, self.n_frames))

    def stripe_px(self, axis: str) -> int:
        """Finest Gray-code stripe of ``axis`` (px)."""
        return self._params.stripe_px(axis)

    def generate(self) -> np.ndarray:
        """The frames, ``(T, Hp, Wp)`` uint8, in the order of :meth:`frame_labels`."""
        p = self._params
        h, w = p.projector_size.shape
        frames = np.empty((self.n_frames, h, w), dtype=np.uint8)
        frames[0] = 255
        frames[1] = 0
        for axis in AXES:
            codec = self._codecs[axis]
            sl = self._bit_slices[axis]
            gen = codec.generate()
            keep = [i for i in range(codec.n_frames) if i not in (codec.white_index, codec.black_index)]
            frames[sl] = gen[keep]
        for axis, sl in self._phase_slices.items():
            for k, index in enumerate(range(sl.start, sl.stop)):
                line = fringe_line(p.extent_px(axis), p.pitch_px(axis), float(self._shifts[k]))
                frames[index] = line[np.newaxis, :] if axis == "u" else line[:, np.newaxis]
        return frames

    def decode(
        self, samples: np.ndarray, *, min_contrast: float, shadow_contrast: float = 0.0, dark_level: float = 0.0
    ) -> SensorDecode:
        """Projector coordinates of K sensors from their readings under every frame.

        Parameters
        ----------
        samples : (K, T) array
            Reading of each sensor under each frame (sensor counts), frames in the order of
            :meth:`frame_labels`.
        min_contrast : float
            Smallest accepted ``white - black`` (counts); below it the sensor fails with
            "contrast too low".
        shadow_contrast : float
            Below this ``white - black`` (counts) the sensor gets no projector light at all:
            "shadowed or outside the image" (must not exceed ``min_contrast``).
        dark_level : float
            A white reading below this (counts) means the sensor sees no light at all, not even
            the room's: "dark" (covered or not connected).

        Returns
        -------
        SensorDecode

        Raises
        ------
        ShapeError
            ``samples`` not ``(K, T)``.
        InputError
            Non-finite samples or contrast limits.
        """
        s = np.asarray(samples, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != self.n_frames:
            raise ShapeError(f"samples: expected shape (K, {self.n_frames}), got {s.shape}")
        if not np.isfinite(s).all():
            raise InputError("samples: expected finite readings, got NaN or inf")
        if not np.isfinite(dark_level) or dark_level < 0:
            raise InputError(f"dark_level: expected a finite number >= 0 (counts), got {dark_level!r}")
        if not (np.isfinite(min_contrast) and 0 < min_contrast and 0 <= shadow_contrast <= min_contrast):
            raise InputError(
                f"min_contrast, shadow_contrast: expected 0 <= shadow_contrast <= min_contrast, min_contrast > 0, "
                f"got {shadow_contrast!r}, {min_contrast!r}"
            )
        k = s.shape[0]
        white, black = s[:, 0], s[:, 1]
        contrast = white - black
        ok = np.ones(k, dtype=bool)
        reasons: list[str | None] = [None] * k
        proj = np.full((k, 2), np.nan)
        for i in range(k):
            if white[i] < dark_level:
                reasons[i] = f"sensor {i}: dark (white reads {white[i]:.0f} counts: covered or not connected)"
            elif contrast[i] < shadow_contrast:
                reasons[i] = (
                    f"sensor {i}: shadowed or outside the image (white - black = {contrast[i]:.1f} counts, "
                    f"no projector light)"
                )
            elif contrast[i] < min_contrast:
                reasons[i] = f"sensor {i}: contrast too low ({contrast[i]:.1f} < {min_contrast:g} counts)"
        for col, axis in enumerate(AXES):
            codec = self._codec(axis, float(min_contrast))
            stack = np.concatenate([s[:, self._bit_slices[axis]].T, white[None], black[None]], axis=0)
            corr = codec.decode(stack[:, None, :], backend="numpy")
            coord = corr.u_proj if axis == "u" else corr.v_proj
            assert coord is not None
            proj[:, col] = coord[0]
            if axis in self._phase_slices:
                proj[:, col] = self._refine(s[:, self._phase_slices[axis]], proj[:, col], axis, reasons)
        for i in range(k):
            if reasons[i] is None and not np.isfinite(proj[i]).all():
                reasons[i] = f"sensor {i}: decoded outside the projector image"
            if reasons[i] is not None:
                ok[i] = False
        proj[~ok] = np.nan
        return SensorDecode(proj, ok, tuple(reasons), white, black, contrast)

    def _refine(self, steps: np.ndarray, coarse: np.ndarray, axis: str, reasons: list[str | None]) -> np.ndarray:
        """Sub-pixel coordinates from the phase steps ``(K, N)``, unwrapped with the Gray-code ``coarse`` (px)."""
        pitch = self._params.pitch_px(axis)
        wp = wrapped_phase(steps.T[:, None, :], self._shifts)
        frac = wp.phase[0] * pitch / TWO_PI  # position within the period, [0, pitch)
        with np.errstate(invalid="ignore"):
            period = np.round((coarse - frac) / pitch)
            fine = frac + period * pitch
            off = np.abs(fine - coarse)
        limit = pitch / 4 + self._params.stripe_px(axis) / 2
        for i in np.flatnonzero(np.isfinite(coarse) & (off > limit)):
            if reasons[i] is None:
                reasons[i] = (
                    f"sensor {i}: the {axis} phase disagrees with the Gray code by {off[i]:.1f} px (> {limit:g} px)"
                )
        return fine
