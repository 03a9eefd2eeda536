"""Direct codification: the projector column read straight from one pixel's intensity or colour.

Two codecs, both with references of their own and both sensitive to noise (every grey
level or hue is a code word, so there is no margin between code words):

- :class:`RampCodec` (``"ramp"``, Carrihill & Hummel's intensity ratio): a linear grey
  ramp across the columns, then white and black. The ratio
  ``r = (I - I_black) / (I_white - I_black)`` cancels the surface albedo, shading and
  ambient light, and ``u = r * (Wp - 1)``. The projector's response must be linear
  (gamma 1; otherwise calibrate it away first). Noise limit per pixel:
  ``sigma_u = (Wp - 1) * sqrt(sigma_I**2 + r**2 sigma_W**2 + (1 - r)**2 sigma_B**2) / (I_white - I_black)``,
  reported as ``uncertainty_px`` from the shot and read noise the caller states
  (``noise_dn``) or, by default, from the captures' own levels through a Poisson model
  (``electrons_per_dn``).
- :class:`RainbowCodec` (``"rainbow"``, colour): a fully saturated hue ramp from red
  (hue 0) to ``hue_max_deg`` across the columns, then white, black and the three pure
  primaries red, green and blue. The primary frames give every pixel its own 3x3 colour
  response (camera cross-talk times the surface's colour), so that
  ``p = M^-1 (I - I_black)`` recovers the projected drive of each primary, whatever the
  surface colour; the hue of ``p`` gives ``u = hue / hue_max_deg * (Wp - 1)``. In each 60
  degree sextant one primary ramps 0 -> 1 over ``60 / hue_max_deg`` of the width, so the
  noise limit is ``sigma_u = (Wp - 1) * 60 / hue_max_deg * sigma_p`` with ``sigma_p`` the
  noise of that primary's recovered drive (about ``sigma_I / (I_white - I_black)``,
  enlarged by the inverse cross-talk).

Only columns (u) are encoded.

Examples
--------
>>> codec = RampCodec(RampParams(ImageSize(64, 8)))
>>> corr = codec.decode(codec.generate())
>>> bool(abs(corr.u_proj[0, 10] - 10) < 0.13)
True
>>> codec = RainbowCodec(RainbowParams(ImageSize(64, 8)))
>>> codec.frame_labels()
('u rainbow', 'white', 'black', 'red', 'green', 'blue')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.colour import LUMA_WEIGHTS_RGB
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.decode.binarize import default_min_contrast
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import MAX_PAIR_SUM_DEPARTURE, _frames, _pct, reference_problems

__all__ = ["RainbowCodec", "RainbowParams", "RampCodec", "RampParams", "hue_deg", "rainbow_rgb"]

#: A coded frame lies between black and white (within this fraction of the contrast: noise) ...
BETWEEN_MARGIN = 0.1
#: ... at all but this fraction of the lit pixels.
MAX_OUTSIDE_FRACTION = 0.1
#: Largest hue span of the rainbow: beyond 360 degrees hues repeat (red at both ends at exactly 360).
MAX_HUE_DEG = 330.0


def _check_number(value: Any, name: str, *, lo: float | None = None, allow_none: bool = True) -> float | None:
    if value is None and allow_none:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not np.isfinite(value)
    ):
        raise InputError(f"{name}: expected a finite number{' or None' if allow_none else ''}, got {value!r}")
    if lo is not None and value <= lo:
        raise InputError(f"{name}: expected a number > {lo}, got {value!r}")
    return float(value)


def _check_size(size: Any) -> None:
    if not isinstance(size, ImageSize):
        raise InputError(f"projector_size: expected an ImageSize, got {type(size).__name__}")
    if size.width < 2:
        raise InputError(f"projector_size: expected at least 2 columns for a ramp, got {size}")


def _check_noise_model(params: Any) -> None:
    """Validate and normalize ``electrons_per_dn`` (> 0) and ``read_noise_dn`` (>= 0) of a params dataclass."""
    gain = _check_number(params.electrons_per_dn, "electrons_per_dn", lo=0, allow_none=False)
    object.__setattr__(params, "electrons_per_dn", gain)
    rn = _check_number(params.read_noise_dn, "read_noise_dn", allow_none=False)
    if rn is None or rn < 0:
        raise InputError(f"read_noise_dn: expected a number >= 0, got {params.read_noise_dn!r}")
    object.__setattr__(params, "read_noise_dn", rn)


def _adjugate_det3(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Adjugate ``(..., 3, 3)`` and determinant ``(...)`` of stacked 3x3 matrices (``inverse = adj / det``)."""
    a = m
    adj = np.empty_like(a)
    for i in range(3):
        for j in range(3):
            r0, r1 = (j + 1) % 3, (j + 2) % 3  # cofactor of (j, i), cyclic indices carry the sign
            c0, c1 = (i + 1) % 3, (i + 2) % 3
            adj[..., i, j] = a[..., r0, c0] * a[..., r1, c1] - a[..., r0, c1] * a[..., r1, c0]
    det = (a[..., 0, :] * adj[..., :, 0]).sum(axis=-1)
    return adj, det


def _between_problems(
    sample: np.ndarray, frame: int, white: int, black: int, lit: np.ndarray, labels: tuple[str, ...]
) -> list[str]:
    """A coded frame of a direct code must lie between its black and white references."""
    if not lit.any():
        return []
    w, b, x = sample[white, lit], sample[black, lit], sample[frame, lit]
    margin = BETWEEN_MARGIN * (w - b)
    outside = float(((x < b - margin) | (x > w + margin)).mean())
    if outside <= MAX_OUTSIDE_FRACTION:
        return []
    return [
        f"{_frames([frame], labels)} lies outside the black..white range at {_pct(outside)} of the lit pixels "
        f"(a coded frame of a direct code lies between them; at most {_pct(MAX_OUTSIDE_FRACTION)} expected)"
    ]


def _from_dict(cls: Any, data: Any) -> Any:
    if not isinstance(data, dict):
        raise InputError(f"data: expected a mapping, got {type(data).__name__}")
    values = dict(data)
    name = values.pop("name", cls.NAME)
    if name != cls.NAME:
        raise InputError(f"name: expected {cls.NAME!r}, got {name!r}")
    return cls(cls.PARAMS.from_dict(values))


@dataclass(frozen=True)
class RampParams:
    """Parameters of the intensity-ratio ramp.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels (at least 2 columns).
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN); ``None``: 4 % of the dtype's full scale.
    electrons_per_dn : float
        Camera conversion gain for the shot-noise part of ``uncertainty_px`` (e-/DN).
    read_noise_dn : float
        Camera read noise for ``uncertainty_px`` (DN).
    """

    projector_size: ImageSize
    min_contrast: float | None = None
    electrons_per_dn: float = 10_000.0 / 255.0
    read_noise_dn: float = 0.5

    def __post_init__(self) -> None:
        _check_size(self.projector_size)
        _check_number(self.min_contrast, "min_contrast")
        _check_noise_model(self)

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RampParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


def _noise_var(level: np.ndarray, electrons_per_dn: float, read_noise_dn: float) -> np.ndarray:
    """Variance (DN^2) of a pixel at ``level`` DN: shot noise plus read noise plus DN rounding."""
    return np.maximum(level, 0.0) / electrons_per_dn + read_noise_dn**2 + 1.0 / 12.0


class RampCodec(Codec):
    """Grey ramp + white + black, decoded by intensity ratio (see the module docstring)."""

    NAME = "ramp"
    PARAMS = RampParams

    def __init__(self, params: RampParams) -> None:
        if not isinstance(params, RampParams):
            raise InputError(f"params: expected RampParams, got {type(params).__name__}")
        self._params = params

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> RampParams:
        return self._params

    def frame_labels(self) -> tuple[str, ...]:
        return ("u ramp", "white", "black")

    @property
    def white_index(self) -> int:
        return 1

    @property
    def black_index(self) -> int:
        return 2

    def _layout_summary(self) -> str:
        return "intensity-ratio ramp, u, + white and black"

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """White brighter than black; the ramp frame between them."""
        labels = self.frame_labels()
        problems, lit = reference_problems(sample, 1, 2, labels, self._sequence_min_contrast(dtype))
        return problems or _between_problems(sample, 0, 1, 2, lit, labels)

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def generate(self) -> np.ndarray:
        """``(3, Hp, Wp)`` uint8: the ramp ``round(255 * u / (Wp - 1))``, white, black."""
        h, w = self._params.projector_size.shape
        frames = np.zeros((3, h, w), dtype=np.uint8)
        frames[0] = np.rint(255.0 * np.arange(w) / (w - 1)).astype(np.uint8)[None, :]
        frames[1] = 255
        return frames

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode captures by the intensity ratio.

        Parameters
        ----------
        captures : (3, H, W) or (3, H, W, 3) array
            Ramp, white, black (DN).
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` (px, clipped to the projector), ``valid`` where ``white - black``
            reaches the minimum contrast, ``contrast`` (DN), ``uncertainty_px`` from the
            noise model of the parameters.

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses.
        SequenceError
            With ``check=True``, when white is darker than black.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        data = stack.astype(np.float64)
        ramp, white, black = data
        contrast = white - black
        valid = np.isfinite(data).all(axis=0) & (contrast >= self._sequence_min_contrast(stack.dtype))
        safe = np.where(valid, contrast, 1.0)
        ratio = np.clip((ramp - black) / safe, 0.0, 1.0)
        span = p.projector_size.width - 1
        u = np.where(valid, ratio * span, np.nan)
        scale = 1.0 if np.issubdtype(stack.dtype, np.integer) else 0.0
        var = (
            _noise_var(ramp, p.electrons_per_dn, p.read_noise_dn * scale)
            + ratio**2 * _noise_var(white, p.electrons_per_dn, p.read_noise_dn * scale)
            + (1.0 - ratio) ** 2 * _noise_var(black, p.electrons_per_dn, p.read_noise_dn * scale)
        )
        sigma = np.where(valid, span * np.sqrt(var) / safe, np.nan).astype(np.float32)
        return Correspondence(
            u_proj=u,
            v_proj=None,
            valid=valid,
            projector_size=p.projector_size,
            contrast=contrast.astype(np.float32),
            uncertainty_px=sigma,
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RampCodec:
        """Inverse of :meth:`to_dict` (the ``"name"`` key is optional).

        Raises
        ------
        InputError
            For another codec's name, unknown keys or invalid values.
        """
        return _from_dict(cls, data)


# --- rainbow ------------------------------------------------------------------------------------------------------------


def rainbow_rgb(hue: np.ndarray) -> np.ndarray:
    """``(..., 3)`` float RGB in [0, 1] of fully saturated, full-value hues (degrees, 0 = red, 120 = green)."""
    h = np.asarray(hue, dtype=np.float64) / 60.0
    out = np.empty((*h.shape, 3), dtype=np.float64)
    for channel, centre in enumerate((0.0, 2.0, 4.0)):
        d = np.abs(((h - centre + 3.0) % 6.0) - 3.0)  # sextants from the channel's own hue
        out[..., channel] = np.clip(2.0 - d, 0.0, 1.0)
    return out


def hue_deg(rgb: np.ndarray) -> np.ndarray:
    """Hue in degrees [0, 360) of ``(..., 3)`` RGB (NaN where the three are equal)."""
    x = np.asarray(rgb, dtype=np.float64)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    hi = x.max(axis=-1)
    lo = x.min(axis=-1)
    span = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(
            hi == r,
            ((g - b) / span) % 6.0,
            np.where(hi == g, (b - r) / span + 2.0, (r - g) / span + 4.0),
        )
    return np.where(span > 0, 60.0 * h, np.nan)


@dataclass(frozen=True)
class RainbowParams:
    """Parameters of the rainbow (hue ramp) codec.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels (at least 2 columns).
    hue_max_deg : float
        Hue of the last column, in (0, 330] degrees (the first is red, 0).
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN, on the grey level of the RGB frames);
        ``None``: 4 % of the dtype's full scale.
    min_saturation : float
        Pixels whose recovered drive has ``max - min`` below this fraction of the full
        drive are masked (no usable hue).
    electrons_per_dn : float
        Camera conversion gain for the shot-noise part of ``uncertainty_px`` (e-/DN).
    read_noise_dn : float
        Camera read noise for ``uncertainty_px`` (DN).
    """

    projector_size: ImageSize
    hue_max_deg: float = 300.0
    min_contrast: float | None = None
    min_saturation: float = 0.5
    electrons_per_dn: float = 10_000.0 / 255.0
    read_noise_dn: float = 0.5

    def __post_init__(self) -> None:
        _check_size(self.projector_size)
        _check_noise_model(self)
        hue = _check_number(self.hue_max_deg, "hue_max_deg", lo=0, allow_none=False)
        if hue is None or hue > MAX_HUE_DEG:
            raise InputError(f"hue_max_deg: expected a number in (0, {MAX_HUE_DEG}], got {self.hue_max_deg!r}")
        object.__setattr__(self, "hue_max_deg", hue)
        _check_number(self.min_contrast, "min_contrast")
        s = _check_number(self.min_saturation, "min_saturation", allow_none=False)
        if s is None or not 0 <= s < 1:
            raise InputError(f"min_saturation: expected a number in [0, 1), got {self.min_saturation!r}")
        object.__setattr__(self, "min_saturation", s)

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RainbowParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


class RainbowCodec(Codec):
    """A hue ramp with white, black and primary references, decoded by hue (colour; see the module docstring)."""

    NAME = "rainbow"
    PARAMS = RainbowParams

    def __init__(self, params: RainbowParams) -> None:
        if not isinstance(params, RainbowParams):
            raise InputError(f"params: expected RainbowParams, got {type(params).__name__}")
        self._params = params

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> RainbowParams:
        return self._params

    @property
    def frame_channels(self) -> int:
        return 3

    @property
    def capture_channels(self) -> int:
        return 3

    def frame_labels(self) -> tuple[str, ...]:
        return ("u rainbow", "white", "black", "red", "green", "blue")

    @property
    def white_index(self) -> int:
        return 1

    @property
    def black_index(self) -> int:
        return 2

    def _layout_summary(self) -> str:
        return f"rainbow hue ramp 0..{self._params.hue_max_deg:g} deg, u, + white, black, red, green, blue"

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """On the grey levels: white brighter than black, the rainbow between them, red + green + blue = white + 2 black."""
        labels = self.frame_labels()
        problems, lit = reference_problems(sample, 1, 2, labels, self._sequence_min_contrast(dtype))
        if problems or not lit.any():
            return problems
        problems = _between_problems(sample, 0, 1, 2, lit, labels)
        w, b = sample[1, lit], sample[2, lit]
        total = sample[3, lit] + sample[4, lit] + sample[5, lit]
        departure = float((np.abs(total - (w + 2 * b)) / (w - b)).mean())
        if departure > MAX_PAIR_SUM_DEPARTURE:
            problems.append(
                f"{_frames([3, 4, 5], labels)} do not add up to white + 2 black (light of the three primaries adds "
                f"up to white; {_pct(departure)} of the contrast on average, at most "
                f"{_pct(MAX_PAIR_SUM_DEPARTURE)} expected)"
            )
        return problems

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def generate(self) -> np.ndarray:
        """``(6, Hp, Wp, 3)`` uint8 RGB: the hue ramp, white, black, red, green, blue."""
        h, w = self._params.projector_size.shape
        frames = np.zeros((6, h, w, 3), dtype=np.uint8)
        hue = self._params.hue_max_deg * np.arange(w) / (w - 1)
        frames[0] = np.rint(255.0 * rainbow_rgb(hue)).astype(np.uint8)[None, :, :]
        frames[1] = 255
        for k in range(3):
            frames[3 + k, ..., k] = 255
        return frames

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode RGB captures by the hue of the recovered projector drive.

        Parameters
        ----------
        captures : (6, H, W, 3) array
            Rainbow, white, black, red, green, blue (RGB, DN).
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` (px), ``valid`` where the grey ``white - black`` reaches the
            minimum contrast, the pixel's colour response is invertible and the hue is
            saturated enough; ``contrast`` (grey DN).

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses (grey captures included).
        SequenceError
            With ``check=True``, when white is darker than black.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        data = stack.astype(np.float64)
        black = data[2]
        contrast = (data[1] - black) @ np.asarray(LUMA_WEIGHTS_RGB, dtype=np.float64)
        finite: np.ndarray = np.asarray(np.isfinite(data).all(axis=(0, 3)))
        valid = finite & (contrast >= self._sequence_min_contrast(stack.dtype))
        # per-pixel response: column k = camera RGB of primary k minus black
        response = np.stack([data[3 + k] - black for k in range(3)], axis=-1)  # (H, W, 3 channels, 3 primaries)
        response = np.where(finite[..., None, None], response, 0.0)
        adjugate, det = _adjugate_det3(response)
        scale = np.maximum(contrast, 1e-12) ** 3
        invertible = np.abs(det) > 1e-3 * scale
        valid &= invertible
        inverse = adjugate / np.where(invertible, det, 1.0)[..., None, None]
        signal = np.where(finite[..., None], data[0] - black, 0.0)
        drive = np.einsum("...ij,...j->...i", inverse, signal)
        saturation = drive.max(axis=-1) - drive.min(axis=-1)
        valid &= saturation >= p.min_saturation
        hue = hue_deg(drive)
        # hues past the ramp's end (noise beyond the last column) wrap to just below 360: fold them back
        beyond = hue > 0.5 * (p.hue_max_deg + 360.0)
        hue = np.where(beyond, hue - 360.0, hue)
        span = p.projector_size.width - 1
        u = np.clip(hue / p.hue_max_deg, 0.0, 1.0) * span
        valid &= np.isfinite(u)
        read = p.read_noise_dn if np.issubdtype(stack.dtype, np.integer) else 0.0
        sigma = self._sigma_u(data, inverse, drive, read)
        return Correspondence(
            u_proj=np.where(valid, u, np.nan),
            v_proj=None,
            valid=valid,
            projector_size=p.projector_size,
            contrast=contrast.astype(np.float32),
            uncertainty_px=np.where(valid, sigma, np.nan).astype(np.float32),
        )

    def _sigma_u(self, data: np.ndarray, inverse: np.ndarray, drive: np.ndarray, read_noise_dn: float) -> np.ndarray:
        """First-order sigma of u (px) from the camera noise of every frame used (see the class docstring).

        ``p = M^-1 (I - B)`` with ``M``'s columns ``P_k - B``: ``dp = M^-1 e``, ``e = dI - sum_k p_k dP_k
        + (sum_k p_k - 1) dB``, independent per channel; the hue's gradient ``g`` in the sextant of ``p``
        (``hue = 60 (k +- (mid - min) / (max - min))``) gives ``var(hue) = sum_c (M^-T g)_c**2 var(e_c)``.
        """
        p = self._params

        def var(level: np.ndarray) -> np.ndarray:
            return _noise_var(level, p.electrons_per_dn, read_noise_dn)

        order = np.argsort(drive, axis=-1)
        lo, mid, hi = (np.take_along_axis(drive, order[..., i : i + 1], axis=-1)[..., 0] for i in range(3))
        span = np.maximum(hi - lo, 1e-12)
        # the hue grows with the middle channel when it is the one after the top one (R -> G -> B -> R)
        sign = np.where((order[..., 1] - order[..., 2]) % 3 == 1, 1.0, -1.0)
        g = np.zeros_like(drive)
        n = mid - lo
        for slot, grad in ((2, -n / span**2), (1, 1.0 / span), (0, (n - span) / span**2)):
            np.put_along_axis(g, order[..., slot : slot + 1], (60.0 * sign * grad)[..., None], axis=-1)
        q = np.einsum("...ji,...j->...i", inverse, g)  # M^-T g
        var_e = var(data[0]) + (drive.sum(axis=-1) - 1.0)[..., None] ** 2 * var(data[2])
        for k in range(3):
            var_e = var_e + drive[..., k : k + 1] ** 2 * var(data[3 + k])
        sigma_hue = np.sqrt((q**2 * var_e).sum(axis=-1))
        return (p.projector_size.width - 1) / p.hue_max_deg * sigma_hue

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RainbowCodec:
        """Inverse of :meth:`to_dict` (the ``"name"`` key is optional).

        Raises
        ------
        InputError
            For another codec's name, unknown keys or invalid values.
        """
        return _from_dict(cls, data)
