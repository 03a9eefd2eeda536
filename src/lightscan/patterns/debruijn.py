"""De Bruijn colour stripes: one colour frame, decoded at the stripe edges (one shot, u only).

The projector shows vertical stripes in the eight binary RGB colours. Stripe ``j`` has the
colour ``c_j = c_{j-1} XOR m(s_j)`` where ``s`` is the De Bruijn sequence B(k, n) (k
transition symbols, window n) and ``m`` maps the symbols to non-zero RGB masks, so
neighbouring stripes always differ and every run of ``n`` consecutive edges is unique:
``k**n`` stripes (5 symbols, window 3: 125 stripes, as Zhang, Curless and Seitz).

Decoding, per camera row:

1. colour response: the captured RGB is mapped through the inverse of the calibrated
   camera colour response (``colour_response``, camera channel x projector primary; the
   cross-talk of the colour filters);
2. surface colour: each channel is normalized between a local black and a local white,
   the running minimum and maximum of that channel along the row over
   ``normalize_window_px`` pixels (or, with ``white_frame=True``, the captured all-white
   frame as the white), which cancels the surface's own colour and shading; a pixel's
   stripe colour is its normalized chromaticity thresholded at one half per channel;
3. stripe edges: runs of constant colour at least ``min_run_px`` long and the sub-pixel
   column where the channels that change cross one half (linear interpolation, averaged
   over those channels);
4. window matching: the row's edges (colours left and right of each) are aligned to the
   projected edge sequence by dynamic programming with substitution, insertion and
   deletion costs (:func:`~lightscan.decode.debruijn.align_edges`), so that a misread or
   missing stripe breaks one window only.

``u_proj`` is valid at one pixel per matched edge (the pixel nearest to it, the edge's
projector column carried there with the local slope of u).

Examples
--------
>>> codec = DeBruijnCodec(DeBruijnParams(ImageSize(64, 4), stripe_width_px=4))
>>> corr = codec.decode(codec.generate())
>>> int(corr.valid.sum()), bool(np.nanmax(np.abs(corr.u_proj - np.arange(64))) < 1e-9)
(60, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from lightscan._core.colour import LUMA_WEIGHTS_RGB
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_int
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.debruijn import align_edges, de_bruijn
from lightscan.decode.stripe_boundary import find_row_boundaries
from lightscan.patterns._base import Codec
from lightscan.patterns._params import (
    check_colour_response,
    check_flag,
    check_optional_level,
    params_from_dict,
    params_to_dict,
)

__all__ = ["TRANSITION_MASKS", "DeBruijnCodec", "DeBruijnParams", "debruijn_stripe_colours", "place_edges"]

#: RGB masks (bit 0 red, 1 green, 2 blue) of the transition symbols, in order of use: single channels first.
TRANSITION_MASKS = (1, 2, 4, 3, 6, 5, 7)
#: Fraction of pixels in the sequence check that may look wrong before a frame is refused.
BAD_FRACTION = 0.1
#: Where a channel does not change inside the normalization window, a window this many times wider is used.
WIDE_FACTOR = 4


def debruijn_stripe_colours(n_symbols: int, window: int) -> np.ndarray:
    """``(k**n,)`` stripe colour codes (bit 0 red, 1 green, 2 blue) of the XOR De Bruijn stripes; stripe 0 is white.

    Raises
    ------
    InputError
        For ``n_symbols`` outside 1..7 or an invalid window.
    """
    k = check_int(n_symbols, "n_colours", 1, len(TRANSITION_MASKS))
    seq = de_bruijn(k, window)
    masks = np.asarray(TRANSITION_MASKS[:k], dtype=np.int64)[seq[:-1]]  # k**n - 1 edges: every window unique
    colours = np.empty(len(seq), dtype=np.int64)
    colours[0] = 7
    colours[1:] = 7 ^ np.bitwise_xor.accumulate(masks)
    return colours


@dataclass(frozen=True)
class DeBruijnParams:
    """Parameters of the De Bruijn colour stripes.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels.
    n_colours : int
        Transition symbols ``k`` (1..7): RGB masks XOR-ed from one stripe to the next.
    window : int
        De Bruijn window ``n``: every ``n`` consecutive edges are unique; ``k**n`` stripes.
    stripe_width_px : int or None
        Stripe width (projector px); ``None``: the narrowest whose ``k**n`` stripes cover
        the projector's width.
    white_frame : bool
        Also project an all-white frame and use it as the per-pixel white (two frames).
    colour_response : 3x3 tuple
        Camera channel (row, R G B) response to each projector primary (column), as
        calibrated (e.g. by imaging the red, green and blue frames on a white target);
        the identity for an ideal camera.
    normalize_window_px : int
        Camera pixels of the running minimum / maximum that estimate each channel's local
        black and white along a row (cover several stripes: every channel must be on and
        off inside it).
    min_contrast : float or None
        Smallest local ``white - black`` of a channel (DN); ``None``: 4 % of the dtype's
        full scale. Pixels with a weaker channel are not decoded.
    min_run_px : int
        Shortest run of constant colour (camera px) on either side of an edge.
    """

    projector_size: ImageSize
    n_colours: int = 5
    window: int = 3
    stripe_width_px: int | None = None
    white_frame: bool = False
    colour_response: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    normalize_window_px: int = 41
    min_contrast: float | None = None
    min_run_px: int = 2

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        k = check_int(self.n_colours, "n_colours", 1, len(TRANSITION_MASKS))
        n = check_int(self.window, "window", 1)
        if k**n > 2**16:
            raise InputError(f"window: expected n_colours**window <= 65536 stripes, got {k}**{n}")
        n_stripes = k**n
        if self.stripe_width_px is not None:
            sw = check_int(self.stripe_width_px, "stripe_width_px", 1)
            if sw * n_stripes < self.projector_size.width:
                raise InputError(
                    f"stripe_width_px: expected {n_stripes} stripes of it to cover the projector's "
                    f"{self.projector_size.width} columns (>= {math.ceil(self.projector_size.width / n_stripes)}), got {sw}"
                )
            object.__setattr__(self, "stripe_width_px", sw)
        object.__setattr__(self, "white_frame", check_flag(self.white_frame, "white_frame"))
        object.__setattr__(self, "colour_response", check_colour_response(self.colour_response))
        check_int(self.normalize_window_px, "normalize_window_px", 3)
        check_int(self.min_run_px, "min_run_px", 1)
        check_optional_level(self.min_contrast, "min_contrast")

    @property
    def n_stripes(self) -> int:
        """Stripes of the sequence, ``n_colours ** window``."""
        return int(self.n_colours**self.window)

    @property
    def stripe_px(self) -> int:
        """The stripe width in use (projector px)."""
        if self.stripe_width_px is not None:
            return int(self.stripe_width_px)
        return max(1, math.ceil(self.projector_size.width / self.n_stripes))

    def to_dict(self) -> dict[str, Any]:
        data = params_to_dict(self)
        data["colour_response"] = [list(row) for row in self.colour_response]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DeBruijnParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        if isinstance(data, dict) and isinstance(data.get("colour_response"), list):
            data = {**data, "colour_response": tuple(tuple(row) for row in data["colour_response"])}
        return params_from_dict(cls, data)


def place_edges(
    rows: np.ndarray, xs: np.ndarray, u_edge: np.ndarray, shape: tuple[int, int], max_step_px: float
) -> np.ndarray:
    """``(H, W)`` map of u at the pixel nearest to each edge, NaN elsewhere.

    The edge's projector coordinate ``u_edge`` at camera column ``xs`` is carried to the
    pixel centre ``rint(xs)`` with the local slope ``du/dx`` from the neighbouring edges of
    the same row (both where there are two), used only when they are at most
    ``max_step_px`` projector px away and u increases along the row.
    """
    u_map = np.full(shape, np.nan)
    if len(xs) == 0:
        return u_map
    order = np.lexsort((xs, rows))
    rows, xs, ub = rows[order], xs[order], u_edge[order]
    d_prev = np.full(len(xs), np.nan)
    same = (rows[1:] == rows[:-1]) & (ub[1:] > ub[:-1]) & (ub[1:] - ub[:-1] <= max_step_px) & (xs[1:] > xs[:-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        d_prev[1:] = np.where(same, (ub[1:] - ub[:-1]) / (xs[1:] - xs[:-1]), np.nan)
    d_next = np.full(len(xs), np.nan)
    d_next[:-1] = d_prev[1:]
    slope = np.where(
        np.isfinite(d_prev) & np.isfinite(d_next),
        0.5 * (d_prev + d_next),
        np.where(np.isfinite(d_prev), d_prev, d_next),
    )
    cols = np.rint(xs).astype(np.int64)
    ok = np.isfinite(slope) & (slope > 0) & (cols >= 0) & (cols < shape[1])
    u_map[rows[ok], cols[ok]] = ub[ok] + (cols[ok] - xs[ok]) * slope[ok]
    return u_map


class DeBruijnCodec(Codec):
    """De Bruijn colour stripes, one shot (see the module docstring)."""

    NAME = "debruijn"
    PARAMS = DeBruijnParams

    def __init__(self, params: DeBruijnParams) -> None:
        if not isinstance(params, DeBruijnParams):
            raise InputError(f"params: expected DeBruijnParams, got {type(params).__name__}")
        self._params = params
        colours = debruijn_stripe_colours(params.n_colours, params.window)
        self._colours = colours
        self._edge_left = colours[:-1]
        self._edge_right = colours[1:]
        self._edge_u = np.arange(1, len(colours)) * params.stripe_px - 0.5  # boundary between columns

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> DeBruijnParams:
        return self._params

    @property
    def frame_channels(self) -> int:
        return 3

    @property
    def capture_channels(self) -> int:
        return 3

    def frame_labels(self) -> tuple[str, ...]:
        return ("u de bruijn", "white") if self._params.white_frame else ("u de bruijn",)

    @property
    def white_index(self) -> int | None:
        return 1 if self._params.white_frame else None

    @property
    def black_index(self) -> None:
        return None

    @property
    def stripe_colours(self) -> np.ndarray:
        """Colour code of each stripe (bit 0 red, 1 green, 2 blue)."""
        return self._colours.copy()

    def _layout_summary(self) -> str:
        p = self._params
        white = ", + white" if p.white_frame else ""
        return f"De Bruijn colour stripes B({p.n_colours}, {p.window}), {p.stripe_px} px, u{white}"

    def _min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def generate(self) -> np.ndarray:
        """``(T, Hp, Wp, 3)`` uint8 RGB: the stripes (and the white frame if asked)."""
        p = self._params
        h, w = p.projector_size.shape
        stripe = self._colours[np.arange(w) // p.stripe_px]
        rgb = ((stripe[:, None] >> np.arange(3)) & 1).astype(np.uint8) * 255
        frames = np.zeros((self.n_frames, h, w, 3), dtype=np.uint8)
        frames[0] = rgb[None]
        if p.white_frame:
            frames[1] = 255
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """With the white frame: the stripes are not brighter than white. Without it there is no reference: no rule."""
        if not self._params.white_frame:
            return []
        stripes, white = sample[0].astype(np.float64), sample[1].astype(np.float64)
        floor = self._min_contrast(dtype)
        lit = white > floor
        if not lit.any():
            return []
        brighter = float(np.mean(stripes[lit] > white[lit] + floor))
        if brighter > BAD_FRACTION:
            return [
                f"frame 0 ('u de bruijn') is brighter than frame 1 ('white') at {100 * brighter:.0f} % of the lit "
                f"pixels (at most {100 * BAD_FRACTION:.0f} % expected)"
            ]
        return []

    def normalized(self, stack: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-channel normalized stripe frame ``(3, H, W)`` float32 in ~[0, 1], the decodable pixels ``(H, W)``
        and the grey local white - black ``(H, W)`` float32 (DN).

        Parameters
        ----------
        stack : (T, H, W, 3) array
            Captures as :meth:`check_captures` returns them.
        """
        p = self._params
        data = stack.astype(np.float64)
        inv = np.linalg.inv(np.asarray(p.colour_response))
        finite: np.ndarray = np.asarray(np.isfinite(data).all(axis=(0, 3)))
        x = np.where(finite[..., None], data[0], 0.0) @ inv.T
        floor = self._min_contrast(stack.dtype)
        lo = minimum_filter1d(x, p.normalize_window_px, axis=1, mode="nearest")
        if p.white_frame:
            hi = np.where(finite[..., None], data[1], 0.0) @ inv.T
        else:
            hi = maximum_filter1d(x, p.normalize_window_px, axis=1, mode="nearest")
        span = hi - lo
        # a channel on (or off) throughout the window: its black (white) from a window WIDE_FACTOR times wider
        weak = span < floor
        if weak.any():
            wide = WIDE_FACTOR * p.normalize_window_px
            lo = np.where(weak, minimum_filter1d(x, wide, axis=1, mode="nearest"), lo)
            if not p.white_frame:
                hi = np.where(weak, maximum_filter1d(x, wide, axis=1, mode="nearest"), hi)
            span = hi - lo
        ok = finite & (span >= floor).all(axis=-1)
        norm = np.where(ok[..., None], (x - lo) / np.where(span > 0, span, 1.0), 0.0)
        contrast = (span @ np.asarray(LUMA_WEIGHTS_RGB, dtype=np.float64)).astype(np.float32)
        return np.moveaxis(norm, -1, 0).astype(np.float32), ok, contrast

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode one colour capture at the stripe edges.

        Parameters
        ----------
        captures : (T, H, W, 3) array
            The stripe frame (and the white frame with ``white_frame=True``), RGB, DN.
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` (px) at one pixel per matched edge and row, ``valid`` there,
            ``contrast`` the grey local white - black (DN).

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses (grey captures included).
        SequenceError
            With ``check=True`` and the white frame, when the stripes are brighter than white.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        norm, ok, contrast = self.normalized(stack)
        found = find_row_boundaries(norm, ok, p.min_run_px)
        h, w = ok.shape
        rows_all = found[:, 0].astype(np.int64)
        left, right = found[:, 2].astype(np.int64), found[:, 3].astype(np.int64)
        index = np.full(len(found), -1, dtype=np.int64)
        # runs of edges: consecutive in a row, the right colour of one the left colour of the next
        breaks = np.ones(len(found), dtype=bool)
        if len(found) > 1:
            breaks[1:] = (rows_all[1:] != rows_all[:-1]) | (left[1:] != right[:-1])
        starts = np.flatnonzero(breaks)
        ends = np.append(starts[1:], len(found)) if len(starts) else starts
        for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
            index[s:e] = align_edges(left[s:e], right[s:e], self._edge_left, self._edge_right, p.window)
        keep = index >= 0
        u_map = place_edges(rows_all[keep], found[keep, 1], self._edge_u[index[keep]], (h, w), 2.5 * p.stripe_px)
        valid = np.isfinite(u_map)
        return Correspondence(
            u_proj=u_map, v_proj=None, valid=valid, projector_size=p.projector_size, contrast=contrast
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DeBruijnCodec:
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
        return cls(DeBruijnParams.from_dict(values))
