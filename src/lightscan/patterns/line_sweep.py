"""A projected line swept across the projector: the light-stripe scanner as a codec.

Frame ``t`` (``t = 0 .. S - 1``) lights the columns within ``(line_width_px - 1) / 2`` of
``t + m S`` for ``m = 0 .. L - 1`` (``L = lines_per_frame`` lines, ``S = ceil(Wp / L)``
columns apart). With ``L = 1`` that is one line per frame and ``Wp`` frames: the classic
swept laser line (every frame is one light plane, see
:func:`~lightscan.geometry.light_plane.projector_column_plane`). More lines per frame cut
the frame count to ``S``; the line a pixel saw is then told by the reflected Gray code of
``floor(2 u / S)`` (``ceil(log2 L) + 1`` bits, the last one the complementary half-spacing
bit, read against the white/black mean) as the Gray-code + phase codec does, so that
neither the code edges nor the wrap of the sweep matter. A white and a black frame follow
the sweep (the black one is the per-pixel background, both give the contrast mask).

Decoding, per camera pixel: the frame of peak intensity above black, refined to a
sub-frame position by

- ``"gaussian"``: the vertex of a parabola through the logarithms of the three samples
  around the peak (exact for a Gaussian temporal profile), or
- ``"centroid"``: the centre of mass of the ``2 r + 1`` samples around the peak
  (``r = centroid_radius``) above black;

with ``L > 1`` the samples wrap around the sweep. Of a run of equal maxima (a flat-topped
line seen without blur) the middle is taken. ``u`` is the refined position plus
``S`` times the line index. A pixel is valid where white - black reaches ``min_contrast``
and the peak reaches ``min_peak_fraction`` of it.

Examples
--------
>>> codec = LineSweepCodec(LineSweepParams(ImageSize(64, 8), lines_per_frame=4))
>>> codec.n_frames, codec.frame_labels()[:2], codec.frame_labels()[-3:]
(21, ('u line 0', 'u line 1'), ('u line gray bit 0 complementary', 'white', 'black'))
>>> corr = codec.decode(codec.generate())
>>> bool(abs(corr.u_proj[3, 37] - 37) < 1e-9)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice, check_int
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.unwrap import gray_phase_unwrap
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import _frames, _pct, reference_problems
from lightscan.patterns.gray import gray_decode, gray_encode

__all__ = ["PEAK_METHODS", "LineSweepCodec", "LineSweepParams", "peak_position", "peak_sigma"]

PEAK_METHODS = ("gaussian", "centroid")
#: Floor of the log in the Gaussian fit (DN above black): samples at or below black carry no peak shape.
_LOG_FLOOR_DN = 1e-6
#: Sequence check: the peak of a lit pixel's sweep rises above its black level by this fraction of white - black ...
MIN_SWEEP_PEAK_FRACTION = 0.1
#: ... at all but this fraction of the lit pixels.
MAX_FLAT_FRACTION = 0.5


def _fraction(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not 0 < value < 1:
        raise InputError(f"{name}: expected a number in (0, 1), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class LineSweepParams:
    """Parameters of the swept line.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size (px).
    lines_per_frame : int
        ``L >= 1`` lines per frame, ``S = ceil(Wp / L)`` px apart (at least 4 px); ``L > 1`` adds
        ``ceil(log2 L) + 1`` Gray-code frames.
    line_width_px : int
        Odd number of lit columns per line (1 = a one-pixel line).
    peak_method : str
        ``"gaussian"`` (three-sample log-parabola) or ``"centroid"``.
    centroid_radius : int
        Samples each side of the peak for ``"centroid"``.
    min_contrast : float or None
        Least white - black (DN) of a valid pixel; ``None``: the dtype's default (4 % of full scale).
    min_peak_fraction : float
        Least peak - black of a valid pixel as a fraction of white - black, in (0, 1).
    electrons_per_dn : float
        Camera conversion gain for the shot noise of ``uncertainty_px`` (e-/DN).
    read_noise_dn : float
        Camera read noise for ``uncertainty_px`` (DN; integer captures also get 1/12 DN^2 of rounding).
    """

    projector_size: ImageSize
    lines_per_frame: int = 1
    line_width_px: int = 1
    peak_method: Literal["gaussian", "centroid"] = "gaussian"
    centroid_radius: int = 2
    min_contrast: float | None = None
    min_peak_fraction: float = 0.1
    electrons_per_dn: float = 10_000.0 / 255.0
    read_noise_dn: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        lines = check_int(self.lines_per_frame, "lines_per_frame", 1)
        width = check_int(self.line_width_px, "line_width_px", 1)
        if width % 2 == 0:
            raise InputError(f"line_width_px: expected an odd integer, got {width}")
        spacing = math.ceil(self.projector_size.width / lines)
        if lines > 1 and spacing < max(4, 2 * width):
            raise InputError(
                f"lines_per_frame: expected lines at least max(4, 2 line widths) px apart, got {lines} lines "
                f"{spacing} px apart on {self.projector_size.width} columns"
            )
        object.__setattr__(self, "lines_per_frame", lines)
        object.__setattr__(self, "line_width_px", width)
        check_choice(self.peak_method, PEAK_METHODS, "peak_method")
        object.__setattr__(self, "centroid_radius", check_int(self.centroid_radius, "centroid_radius", 1))
        c = self.min_contrast
        if c is not None and (
            isinstance(c, bool) or not isinstance(c, (int, float, np.integer, np.floating)) or not c >= 0
        ):
            raise InputError(f"min_contrast: expected a number >= 0 or None, got {c!r}")
        object.__setattr__(self, "min_contrast", None if c is None else float(c))
        object.__setattr__(self, "min_peak_fraction", _fraction(self.min_peak_fraction, "min_peak_fraction"))
        for name in ("electrons_per_dn", "read_noise_dn"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.integer, np.floating))
                or not np.isfinite(value)
                or value < 0
                or (name == "electrons_per_dn" and value == 0)
            ):
                raise InputError(
                    f"{name}: expected a finite number {'> 0' if name == 'electrons_per_dn' else '>= 0'}, got {value!r}"
                )
            object.__setattr__(self, name, float(value))

    @property
    def spacing_px(self) -> int:
        """``S``: columns between the lines of one frame, and the number of sweep frames."""
        return math.ceil(self.projector_size.width / self.lines_per_frame)

    @property
    def n_gray_bits(self) -> int:
        """Gray-code frames telling the line apart (0 for one line per frame)."""
        return 0 if self.lines_per_frame == 1 else math.ceil(math.log2(self.lines_per_frame)) + 1

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LineSweepParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


def _peak_index(x: np.ndarray, cyclic: bool) -> np.ndarray:
    """Index of the largest sample along axis 0; of a run of equal maxima its middle.

    Cyclic samples are first turned so that the first maximum sits mid-sequence (a run
    across the wrap stays one run).
    """
    t = x.shape[0]
    first = np.argmax(x, axis=0)
    turn = first - t // 2 if cyclic else np.zeros_like(first)
    order = (np.arange(t).reshape((-1,) + (1,) * first.ndim) + turn[None]) % t
    turned = np.take_along_axis(x, order, axis=0)
    return ((np.argmax(turned, axis=0) + (t - 1 - np.argmax(turned[::-1], axis=0))) // 2 + turn) % t


def peak_sigma(
    samples: np.ndarray,
    variances: np.ndarray,
    method: str = "gaussian",
    *,
    radius: int = 2,
    cyclic: bool = False,
    background_variance: np.ndarray | float = 0.0,
) -> np.ndarray:
    """First-order standard deviation (samples) of :func:`peak_position` from each sample's noise variance.

    Gaussian fit: ``delta = (l_- - l_+) / (2 (l_- - 2 l_0 + l_+))`` of the logs ``l = log I``, whose
    noise is ``sigma_I / I``; centroid: ``d delta / d w_j = (o_j - delta) / sum w``.

    Parameters
    ----------
    samples : (T, ...) array
        As for :func:`peak_position` (DN above black).
    variances : (T, ...) array
        Noise variance of each sample (DN^2).
    background_variance : (...) array or float
        Noise variance of the background subtracted from every sample (DN^2; one value per
        pixel, common to its samples).

    Returns
    -------
    (...) float64
        NaN where the fit has no curvature (Gaussian) or no weight (centroid).

    Raises
    ------
    InputError
        For an unknown method.
    ShapeError
        If the shapes differ.
    """
    check_choice(method, PEAK_METHODS, "method")
    x = np.asarray(samples, dtype=np.float64)
    var = np.asarray(variances, dtype=np.float64)
    if var.shape != x.shape:
        raise ShapeError(f"variances: expected the samples' shape {x.shape}, got {var.shape}")
    t = x.shape[0]
    k = _peak_index(x, cyclic)

    def at(a: np.ndarray, offset: int) -> np.ndarray:
        idx = k + offset
        idx = idx % t if cyclic else np.clip(idx, 0, t - 1)
        return np.take_along_axis(a, idx[None], axis=0)[0]

    with np.errstate(divide="ignore", invalid="ignore"):
        if method == "gaussian":
            i = [np.maximum(at(x, o), _LOG_FLOOR_DN) for o in (-1, 0, 1)]
            v = [at(var, o) for o in (-1, 0, 1)]
            lm, l0, lp = (np.log(a) for a in i)
            d = lm - 2.0 * l0 + lp
            n = lm - lp
            grads = ((d - n) / (2 * d**2), n / d**2, (-d - n) / (2 * d**2))
            total = sum(g**2 * vv / ii**2 for g, vv, ii in zip(grads, v, i, strict=True))
            return np.where(d < 0, np.sqrt(total), np.nan)
        offsets = range(-radius, radius + 1)
        w = [np.maximum(at(x, o), 0.0) for o in offsets]
        if not cyclic:
            w = [np.where((k + o >= 0) & (k + o <= t - 1), wi, 0.0) for o, wi in zip(offsets, w, strict=True)]
        total_w = sum(w)
        delta = sum(o * wi for o, wi in zip(offsets, w, strict=True)) / total_w
        total = sum((o - delta) ** 2 * at(var, o) * (wi > 0) for o, wi in zip(offsets, w, strict=True)) / total_w**2
        common = sum((o - delta) * (wi > 0) for o, wi in zip(offsets, w, strict=True)) / total_w
        total = total + common**2 * np.asarray(background_variance, dtype=np.float64)
        return np.where(total_w > 0, np.sqrt(total), np.nan)


def peak_position(
    samples: np.ndarray, method: str = "gaussian", *, radius: int = 2, cyclic: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-sample position of the peak along axis 0.

    Parameters
    ----------
    samples : (T, ...) array
        Background-free samples (DN above black).
    method : str
        ``"gaussian"`` or ``"centroid"`` (see the module docstring).
    radius : int
        Half window of ``"centroid"``.
    cyclic : bool
        Whether sample ``T - 1`` neighbours sample 0.

    Returns
    -------
    position : (...) float64
        Peak position in samples (in ``[-0.5, T - 0.5)`` when cyclic, else clipped to ``[0, T - 1]``).
    peak : (...) float64
        The largest sample.

    Raises
    ------
    InputError
        For an unknown method.
    """
    check_choice(method, PEAK_METHODS, "method")
    x = np.asarray(samples, dtype=np.float64)
    t = x.shape[0]
    k = _peak_index(x, cyclic)
    peak = np.take_along_axis(x, k[None], axis=0)[0]

    def at(offset: int) -> np.ndarray:
        idx = k + offset
        idx = idx % t if cyclic else np.clip(idx, 0, t - 1)
        return np.take_along_axis(x, idx[None], axis=0)[0]

    if method == "gaussian":
        lm, l0, lp = (np.log(np.maximum(at(o), _LOG_FLOOR_DN)) for o in (-1, 0, 1))
        denom = lm - 2.0 * l0 + lp
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = np.where(denom < 0, 0.5 * (lm - lp) / denom, 0.0)
        if not cyclic:
            delta = np.where((k == 0) | (k == t - 1), 0.0, delta)
        delta = np.clip(delta, -0.5, 0.5)
    else:
        weights = np.stack([np.maximum(at(o), 0.0) for o in range(-radius, radius + 1)])
        offsets = np.arange(-radius, radius + 1, dtype=np.float64).reshape((-1,) + (1,) * k.ndim)
        if not cyclic:  # samples beyond the ends do not exist
            pos = k[None] + offsets
            weights = np.where((pos >= 0) & (pos <= t - 1), weights, 0.0)
        total = weights.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            delta = np.where(total > 0, (weights * offsets).sum(axis=0) / total, 0.0)
    position = k + delta
    if cyclic:
        position = np.where(position >= t - 0.5, position - t, position)
    else:
        position = np.clip(position, 0.0, t - 1.0)
    return position, peak


class LineSweepCodec(Codec):
    """A line swept across the projector columns, decoded per pixel by the frame of peak light (see the module)."""

    NAME = "line_sweep"
    PARAMS = LineSweepParams

    def __init__(self, params: LineSweepParams) -> None:
        if not isinstance(params, LineSweepParams):
            raise InputError(f"params: expected LineSweepParams, got {type(params).__name__}")
        self._params = params

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> LineSweepParams:
        return self._params

    def frame_labels(self) -> tuple[str, ...]:
        p = self._params
        sweep = tuple(f"u line {t}" for t in range(p.spacing_px))
        bits = tuple(
            f"u line gray bit {b}" + (" complementary" if b == 0 else "") for b in reversed(range(p.n_gray_bits))
        )
        return (*sweep, *bits, "white", "black")

    @property
    def white_index(self) -> int:
        return self.n_frames - 2

    @property
    def black_index(self) -> int:
        return self.n_frames - 1

    def _layout_summary(self) -> str:
        p = self._params
        return (
            f"line sweep, u, {p.lines_per_frame} line(s) per frame {p.spacing_px} px apart, "
            f"{p.line_width_px} px wide, + white and black"
        )

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else c

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """White brighter than black; a lit pixel's sweep has a peak (the line passed it)."""
        labels = self.frame_labels()
        problems, lit = reference_problems(
            sample, self.white_index, self.black_index, labels, self._sequence_min_contrast(dtype)
        )
        if problems or not lit.any():
            return problems
        s = self._params.spacing_px
        sweep = sample[:s, lit]
        black, white = sample[self.black_index, lit], sample[self.white_index, lit]
        flat = float((sweep.max(axis=0) - black < MIN_SWEEP_PEAK_FRACTION * (white - black)).mean())
        if flat > MAX_FLAT_FRACTION:
            problems.append(
                f"{_frames(list(range(s)), labels)} show no line peak at {_pct(flat)} of the lit pixels "
                f"(the swept line lights every lit pixel in some frame; at most {_pct(MAX_FLAT_FRACTION)} expected)"
            )
        return problems

    def generate(self) -> np.ndarray:
        """``(T, Hp, Wp)`` uint8: the ``S`` sweep frames, the Gray-code frames (if ``L > 1``), white, black."""
        p = self._params
        h, w = p.projector_size.shape
        s, half = p.spacing_px, (p.line_width_px - 1) // 2
        cols = np.arange(w)
        frames = np.zeros((self.n_frames, h, w), dtype=np.uint8)
        for t in range(s):
            centres = t + s * np.arange(p.lines_per_frame)
            lit = (np.abs(cols[:, None] - centres[None, :]) <= half).any(axis=1)
            frames[t, :, lit] = 255
        if p.n_gray_bits:
            code = gray_encode((2 * cols) // s)
            for i, b in enumerate(reversed(range(p.n_gray_bits))):
                frames[s + i, :, ((code >> b) & 1).astype(bool)] = 255
        frames[self.white_index] = 255
        return frames

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode by the frame of peak light, refined to sub-frame precision.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array
            The frames in projection order (DN).
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` (px), ``valid``, ``contrast`` (white - black, DN) and, for
            ``peak_method="centroid"``, ``uncertainty_px``: the camera noise model of the
            parameters propagated through the centroid (first order: a lower bound, it leaves
            out jumps of the peak frame on a flat-topped line and the interpolation's own bias
            for the line profile). The Gaussian fit reports none: its
            logarithm is far from linear near black, where a first-order value misleads.

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses.
        SequenceError
            With ``check=True``, for frames that do not behave as this codec's.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        s = p.spacing_px
        data = stack.astype(np.float64)
        finite = np.all(np.isfinite(data), axis=0)  # NaN / inf pixels are invalid, like the other decoders'
        if not finite.all():
            data[:, ~finite] = 0.0
        white, black = data[self.white_index], data[self.black_index]
        contrast = white - black
        cyclic = p.lines_per_frame > 1
        position, peak = peak_position(data[:s] - black, p.peak_method, radius=p.centroid_radius, cyclic=cyclic)
        valid = (
            finite & (contrast >= self._sequence_min_contrast(stack.dtype)) & (peak >= p.min_peak_fraction * contrast)
        )
        rounding = 1.0 / 12.0 if np.issubdtype(stack.dtype, np.integer) else 0.0
        noise_var = np.maximum(data[:s], 0.0) / p.electrons_per_dn + p.read_noise_dn**2 + rounding
        # the Gaussian fit's logarithm is far from linear where a neighbour of the peak is near black (a line of
        # about one camera pixel), so a first-order sigma would overstate its noise many times: centroid only
        sigma = (
            peak_sigma(
                data[:s] - black,
                noise_var,
                "centroid",
                radius=p.centroid_radius,
                cyclic=cyclic,
                background_variance=np.maximum(black, 0.0) / p.electrons_per_dn + p.read_noise_dn**2 + rounding,
            )
            if p.peak_method == "centroid"
            else None
        )
        if cyclic:
            bits = data[s : s + p.n_gray_bits] > 0.5 * (white + black)
            code = np.zeros(contrast.shape, dtype=np.int64)
            for i in range(p.n_gray_bits):
                code = (code << 1) | bits[i]
            half_index = gray_decode(code)
            wrapped = 2.0 * np.pi * position / s
            absolute, ok = gray_phase_unwrap(wrapped, half_index // 2, (half_index + 1) // 2)
            u = absolute * s / (2.0 * np.pi)
            valid &= ok
        else:
            u = position
        valid &= np.isfinite(u) & (u >= -0.5) & (u <= p.projector_size.width - 0.5)
        return Correspondence(
            u_proj=np.where(valid, u, np.nan),
            v_proj=None,
            valid=valid,
            projector_size=p.projector_size,
            contrast=contrast.astype(np.float32),
            uncertainty_px=None if sigma is None else np.where(valid, sigma, np.nan).astype(np.float32),
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LineSweepCodec:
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
        return cls(LineSweepParams.from_dict(values))
