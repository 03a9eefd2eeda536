"""Hall-Holt-Rusinkiewicz stripe-boundary codes: 4 binary frames, 111 stripes, decoded at the boundaries.

Each stripe shows a 4-bit code (bit ``t`` = on in frame ``t``); what is decoded is the
*boundary* between two stripes: its code is the pair (left stripe code, right stripe
code), 8 bits over the 4 frames. The codes come from the boundary graph: the 16 stripe
codes are its vertices and a directed edge ``a -> b`` is a usable boundary when
``a XOR b`` has no two cyclically consecutive zero bits, i.e. the boundary is visible (the
two stripes differ) in at least one of every two consecutive frames, also across the wrap
from frame 3 to frame 0 of a repeating sequence: a boundary never vanishes long enough to
be lost when it is tracked over a continuous stream of frames. The graph has 112 edges;
an Euler trail through it visits every boundary code once, and its first ``n_stripes - 1``
edges (110 for the default 111 stripes) give the stripe sequence.

Detection (see :mod:`lightscan.decode.stripe_boundary`): each frame is normalized by the
white and black references, binarized at 0.5, and every camera row is scanned for
transitions between runs of constant code; the sub-pixel column of a transition is where
the frames that change across it cross 0.5. The (left, right) code pair names the boundary,
whose projector column is the left edge of its right stripe (``first column - 0.5``). Code
pairs that are not boundaries of the sequence (shadow edges, misread bits) are dropped.

Correspondences are sparse: only the pixel nearest each detected boundary is valid, with
``u_proj`` carried from the boundary's sub-pixel position to the pixel centre by the local
slope ``du/dx`` of the neighbouring boundaries in the same row. About one camera pixel per
stripe width is valid (a third of the pixels at 3 camera px per stripe).

:class:`BoundaryTracker` decodes a continuous stream of code frames of a moving object:
each boundary's code comes from its last 4 frames, with boundaries matched between
frames by position.

Examples
--------
>>> codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(222, 8)))
>>> codec.n_frames, codec.n_stripes, len(boundary_graph_edges())
(6, 111, 112)
>>> corr = codec.decode(codec.generate())
>>> round(float(corr.valid.mean()), 2)
0.5
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.stripe_boundary import boundary_sigma_px, find_row_boundaries
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import _are, _frames, _pct, reference_problems
from lightscan.patterns.nary import stripe_edges

__all__ = [
    "BoundaryTracker",
    "MAX_STRIPES",
    "N_CODE_FRAMES",
    "StripeBoundaryCodec",
    "StripeBoundaryParams",
    "boundary_graph_edges",
    "boundary_stripe_codes",
    "edge_slope_per_px",
]

#: Every code frame is on over about half of the width (49.5 % for 111 stripes); a frame whose lit pixels are (nearly) all on or all off
#: is not one of them (outside this band of on pixels).
ON_FRACTION_BAND = (0.1, 0.9)
#: Code frames of the sequence.
N_CODE_FRAMES = 4
_N_CODES = 1 << N_CODE_FRAMES


def _visible_often(diff: int) -> bool:
    """No two cyclically consecutive frames where the two stripes agree."""
    for t in range(N_CODE_FRAMES):
        if not (diff >> t) & 1 and not (diff >> ((t + 1) % N_CODE_FRAMES)) & 1:
            return False
    return diff != 0


def boundary_graph_edges() -> list[tuple[int, int]]:
    """The usable boundaries ``(left code, right code)`` of the 4-frame boundary graph (112 of them)."""
    return [(a, b) for a in range(_N_CODES) for b in range(_N_CODES) if _visible_often(a ^ b)]


def _euler_trail() -> list[int]:
    """Stripe codes along an Euler circuit of the boundary graph from code 0 (Hierholzer, smallest edge first)."""
    out: dict[int, list[int]] = {a: [] for a in range(_N_CODES)}
    for a, b in boundary_graph_edges():
        out[a].append(b)
    for a in out:
        out[a].sort(reverse=True)  # pop() takes the smallest
    stack, trail = [0], []
    while stack:
        v = stack[-1]
        if out[v]:
            stack.append(out[v].pop())
        else:
            trail.append(stack.pop())
    return trail[::-1]


_TRAIL = _euler_trail()
#: Most stripes the graph allows (every boundary code used once).
MAX_STRIPES = len(_TRAIL)


def boundary_stripe_codes(n_stripes: int = 111) -> np.ndarray:
    """``(n_stripes,)`` int stripe codes, left to right (bit ``t`` = on in frame ``t``)."""
    if isinstance(n_stripes, bool) or not isinstance(n_stripes, (int, np.integer)) or not 2 <= n_stripes <= MAX_STRIPES:
        raise InputError(f"n_stripes: expected an integer in [2, {MAX_STRIPES}], got {n_stripes!r}")
    return np.asarray(_TRAIL[:n_stripes], dtype=np.int64)


@dataclass(frozen=True)
class StripeBoundaryParams:
    """Parameters of the stripe-boundary code.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels (at least ``2 * n_stripes`` columns).
    n_stripes : int
        Stripes across the projector width, 2..113 (default 111).
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN); ``None``: 4 % of the dtype's full scale.
    min_run_px : int
        Shortest run of constant code (camera px) on each side of a boundary.
    max_neighbour_stripes : int
        The slope ``du/dx`` at a boundary comes from detected boundaries at most this many
        stripes away in the same row; boundaries without such a neighbour are dropped.
    electrons_per_dn : float
        Camera conversion gain for ``uncertainty_px`` (e-/DN).
    read_noise_dn : float
        Camera read noise for ``uncertainty_px`` (DN).
    """

    projector_size: ImageSize
    n_stripes: int = 111
    min_contrast: float | None = None
    min_run_px: int = 2
    max_neighbour_stripes: int = 2
    electrons_per_dn: float = 10_000.0 / 255.0
    read_noise_dn: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        boundary_stripe_codes(self.n_stripes)
        object.__setattr__(self, "n_stripes", int(self.n_stripes))
        if self.projector_size.width < 2 * self.n_stripes:
            raise InputError(
                f"projector_size: expected at least {2 * self.n_stripes} columns (2 per stripe) for "
                f"{self.n_stripes} stripes, got {self.projector_size}"
            )
        c = self.min_contrast
        if c is not None and (
            isinstance(c, bool) or not isinstance(c, (int, float, np.integer, np.floating)) or not np.isfinite(c)
        ):
            raise InputError(f"min_contrast: expected a finite number (DN) or None, got {c!r}")
        for name in ("min_run_px", "max_neighbour_stripes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name}: expected an integer >= 1, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name, positive in (("electrons_per_dn", True), ("read_noise_dn", False)):
            v = getattr(self, name)
            number = not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating))
            if not number or not np.isfinite(v) or v < 0 or (positive and v == 0):
                raise InputError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {v!r}")
            object.__setattr__(self, name, float(v))

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StripeBoundaryParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


class StripeBoundaryCodec(Codec):
    """The 4-frame stripe-boundary code with white and black references (see the module docstring)."""

    NAME = "stripe_boundary"
    PARAMS = StripeBoundaryParams

    def __init__(self, params: StripeBoundaryParams) -> None:
        if not isinstance(params, StripeBoundaryParams):
            raise InputError(f"params: expected StripeBoundaryParams, got {type(params).__name__}")
        self._params = params
        self._codes = boundary_stripe_codes(params.n_stripes)
        self._edges = stripe_edges(params.projector_size.width, params.n_stripes)
        # boundary index of each (left, right) code pair, -1 where none
        self._index = np.full((_N_CODES, _N_CODES), -1, dtype=np.int64)
        self._index[self._codes[:-1], self._codes[1:]] = np.arange(params.n_stripes - 1)
        self._boundary_u = self._edges[1:-1] - 0.5

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> StripeBoundaryParams:
        return self._params

    @property
    def n_stripes(self) -> int:
        return self._params.n_stripes

    def stripe_codes(self) -> np.ndarray:
        """``(n_stripes,)`` stripe codes, left to right."""
        return self._codes.copy()

    def boundary_u(self) -> np.ndarray:
        """``(n_stripes - 1,)`` projector column of each boundary (px, pixel-centre convention)."""
        return self._boundary_u.copy()

    def boundary_index(self, left_code: np.ndarray, right_code: np.ndarray) -> np.ndarray:
        """Boundary index of ``(left, right)`` stripe code pairs, -1 where they are no boundary of the sequence."""
        return self._index[np.asarray(left_code, dtype=np.int64), np.asarray(right_code, dtype=np.int64)]

    def frame_labels(self) -> tuple[str, ...]:
        return (*tuple(f"u boundary code {t}" for t in range(N_CODE_FRAMES)), "white", "black")

    @property
    def white_index(self) -> int:
        return N_CODE_FRAMES

    @property
    def black_index(self) -> int:
        return N_CODE_FRAMES + 1

    def _layout_summary(self) -> str:
        return f"stripe-boundary code, 4 frames, {self.n_stripes} stripes, + white and black"

    def _sequence_min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """White brighter than black; every code frame shows both on and off stripes at the lit pixels."""
        labels = self.frame_labels()
        problems, lit = reference_problems(
            sample, self.white_index, self.black_index, labels, self._sequence_min_contrast(dtype)
        )
        if problems or not lit.any():
            return problems
        w, b = sample[self.white_index, lit], sample[self.black_index, lit]
        on = ((sample[:N_CODE_FRAMES, lit] - b) > 0.5 * (w - b)).mean(axis=1)
        lo, hi = ON_FRACTION_BAND
        bad = [t for t in range(N_CODE_FRAMES) if not lo <= on[t] <= hi]
        if bad:
            problems.append(
                f"{_frames(bad, labels)} {_are(bad)} nearly uniform: on at "
                + ", ".join(_pct(float(on[t])) for t in bad)
                + f" of the lit pixels (a code frame is on at {_pct(lo)}..{_pct(hi)})"
            )
        return problems

    def code_frames(self) -> np.ndarray:
        """``(4, Hp, Wp)`` uint8: the code frames only (what a continuous stream repeats)."""
        h, w = self._params.projector_size.shape
        stripe = np.repeat(np.arange(self.n_stripes), np.diff(self._edges))
        bits = (self._codes[stripe][None, :] >> np.arange(N_CODE_FRAMES)[:, None]) & 1
        return np.broadcast_to((bits * 255).astype(np.uint8)[:, None, :], (N_CODE_FRAMES, h, w)).copy()

    def generate(self) -> np.ndarray:
        """``(6, Hp, Wp)`` uint8: the 4 code frames, white, black."""
        h, w = self._params.projector_size.shape
        frames = np.zeros((self.n_frames, h, w), dtype=np.uint8)
        frames[:N_CODE_FRAMES] = self.code_frames()
        frames[N_CODE_FRAMES] = 255
        return frames

    def _boundaries_to_correspondence(
        self,
        found: np.ndarray,
        index: np.ndarray,
        shape: tuple[int, int],
        contrast: np.ndarray | None,
        sigma_x: np.ndarray | None = None,
    ) -> Correspondence:
        """Sparse correspondence from detected boundaries (rows, sub-pixel columns, boundary indices)."""
        _h, w = shape
        u_map = np.full(shape, np.nan)
        keep = index >= 0
        rows, xs, idx = found[keep, 0].astype(np.int64), found[keep, 1], index[keep]
        sx = np.full(len(xs), np.nan) if sigma_x is None else sigma_x[keep]
        ub = self._boundary_u[idx]
        order = np.lexsort((xs, rows))
        rows, xs, idx, ub, sx = rows[order], xs[order], idx[order], ub[order], sx[order]
        slope = np.full(len(xs), np.nan)
        max_gap = self._params.max_neighbour_stripes
        same_prev = np.zeros(len(xs), dtype=bool)
        same_prev[1:] = (rows[1:] == rows[:-1]) & (idx[1:] > idx[:-1]) & (idx[1:] - idx[:-1] <= max_gap)
        # slope from both neighbours where possible, else the one there is
        d_prev = np.full(len(xs), np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):  # two boundaries at one column: no slope there
            d_prev[1:] = np.where(same_prev[1:], (ub[1:] - ub[:-1]) / (xs[1:] - xs[:-1]), np.nan)
        d_next = np.full(len(xs), np.nan)
        d_next[:-1] = d_prev[1:]
        both = np.isfinite(d_prev) & np.isfinite(d_next)
        slope = np.where(both, 0.5 * (d_prev + d_next), np.where(np.isfinite(d_prev), d_prev, d_next))
        ok = np.isfinite(slope) & (slope > 0)
        cols = np.rint(xs).astype(np.int64)
        ok &= (cols >= 0) & (cols < w)
        u = ub + (cols - xs) * slope
        u_map[rows[ok], cols[ok]] = u[ok]
        valid = np.isfinite(u_map)
        uncertainty = None
        if sigma_x is not None:
            uncertainty = np.full(shape, np.nan, dtype=np.float32)
            uncertainty[rows[ok], cols[ok]] = (slope[ok] * sx[ok]).astype(np.float32)
        return Correspondence(
            u_proj=u_map,
            v_proj=None,
            valid=valid,
            projector_size=self._params.projector_size,
            contrast=contrast,
            uncertainty_px=uncertainty,
        )

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode captures at the stripe boundaries.

        Parameters
        ----------
        captures : (6, H, W) or (6, H, W, 3) array
            The 4 code frames, white, black (DN).
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            Sparse: ``valid`` only at the pixel nearest each decoded boundary, ``u_proj``
            there (px) and ``uncertainty_px`` (first-order edge noise of the parameters' camera
            model, see :func:`~lightscan.decode.stripe_boundary.boundary_sigma_px`);
            ``contrast`` (DN) everywhere.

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
        data = stack.astype(np.float32)
        white, black = data[self.white_index], data[self.black_index]
        contrast = white - black
        lit = np.isfinite(data).all(axis=0) & (contrast >= self._sequence_min_contrast(stack.dtype))
        safe = np.where(lit, contrast, np.float32(1.0))
        norm = (data[:N_CODE_FRAMES] - black) / safe
        norm = np.where(lit, norm, np.float32(0.0))
        found = find_row_boundaries(norm, lit, self._params.min_run_px)
        index = self.boundary_index(found[:, 2], found[:, 3]) if len(found) else np.zeros(0, dtype=np.int64)
        p = self._params
        read = p.read_noise_dn if np.issubdtype(stack.dtype, np.integer) else 0.0
        sigma_x = boundary_sigma_px(data[:N_CODE_FRAMES], white, black, found, p.electrons_per_dn, read)
        return self._boundaries_to_correspondence(found, index, contrast.shape, contrast.astype(np.float32), sigma_x)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StripeBoundaryCodec:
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
        return cls(StripeBoundaryParams.from_dict(values))


def _rows_edges(norm: np.ndarray, lit: np.ndarray, min_run: int) -> np.ndarray:
    """Single-frame transitions: ``(n, 5)`` as :func:`find_row_boundaries` of one frame."""
    return find_row_boundaries(norm[None], lit, min_run)


class BoundaryTracker:
    """Decode stripe boundaries from a continuous stream of code frames of a moving object.

    The projector repeats the 4 code frames (frame ``k`` of the stream shows code frame
    ``k mod 4``). White and black references, captured once, set the per-pixel threshold.
    Each new frame's visible boundaries (transitions of its binarized image along the
    rows) are matched to the tracked boundaries of the same row by position (nearest
    within ``max_shift_px``); a tracked boundary not visible in a frame (both stripes
    equal there) moves by the mean shift of the matched boundaries of its row and records
    the value of the stripes at its new position. The code
    of a boundary is read from its last 4 frames; tracks invisible for 2 frames in a row
    are dropped (a real boundary never is, by the code's design).

    Parameters
    ----------
    codec : StripeBoundaryCodec
    white, black : (H, W) array
        Reference frames (DN).
    max_shift_px : float
        Largest motion of a boundary between two frames (camera px); keep it below half the
        boundary spacing in the camera (a stripe width) so that a boundary unseen in one
        frame is not taken for its neighbour.

    Examples
    --------
    >>> codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(222, 4)))
    >>> frames = codec.generate()
    >>> tracker = BoundaryTracker(codec, frames[4], frames[5])
    >>> for k in range(4):
    ...     corr = tracker.push(frames[k])
    >>> int(corr.valid.sum()) > 0
    True
    """

    def __init__(self, codec: StripeBoundaryCodec, white: np.ndarray, black: np.ndarray, *, max_shift_px: float = 1.0):
        if not isinstance(codec, StripeBoundaryCodec):
            raise InputError(f"codec: expected a StripeBoundaryCodec, got {type(codec).__name__}")
        w = np.asarray(white, dtype=np.float32)
        b = np.asarray(black, dtype=np.float32)
        if w.ndim != 2 or w.shape != b.shape:
            raise ShapeError(f"white, black: expected two (H, W) frames of one shape, got {w.shape} and {b.shape}")
        if not max_shift_px > 0:
            raise InputError(f"max_shift_px: expected a number > 0, got {max_shift_px!r}")
        self._codec = codec
        self._black = b
        contrast = w - b
        self._lit = contrast >= codec._sequence_min_contrast(np.asarray(white).dtype)
        self._safe = np.where(self._lit, contrast, np.float32(1.0))
        self._max_shift = float(max_shift_px)
        self._frame = 0
        # tracks: row, x, history (frames x 2 bits, -1 unknown), last seen frame
        self._rows = np.zeros(0, dtype=np.int64)
        self._xs = np.zeros(0)
        self._left = np.zeros((0, N_CODE_FRAMES), dtype=np.int64)
        self._right = np.zeros((0, N_CODE_FRAMES), dtype=np.int64)
        self._seen = np.zeros(0, dtype=np.int64)

    @property
    def frame_count(self) -> int:
        """Frames pushed so far."""
        return self._frame

    def push(self, frame: np.ndarray) -> Correspondence:
        """Add the next frame of the stream and decode the boundaries known over the last 4 frames.

        Parameters
        ----------
        frame : (H, W) array
            The capture of code frame ``frame_count mod 4`` (DN).

        Returns
        -------
        Correspondence
            Sparse ``u_proj`` at the boundaries with a full 4-frame code (none before the
            4th frame).

        Raises
        ------
        ShapeError
            For a frame of another shape than the references.
        """
        img = np.asarray(frame, dtype=np.float32)
        if img.shape != self._black.shape:
            raise ShapeError(f"frame: expected shape {self._black.shape}, got {img.shape}")
        t = self._frame % N_CODE_FRAMES
        norm = np.where(self._lit, (img - self._black) / self._safe, np.float32(0.0))
        on = norm > 0.5
        edges = _rows_edges(norm, self._lit, self._codec.params.min_run_px)
        e_rows = edges[:, 0].astype(np.int64)
        e_xs = edges[:, 1]
        e_left = edges[:, 2].astype(np.int64)
        e_right = edges[:, 3].astype(np.int64)
        matched = np.full(len(self._xs), -1, dtype=np.int64)
        used = np.zeros(len(e_xs), dtype=bool)
        # nearest match per row, greedy by distance
        if len(self._xs) and len(e_xs):
            order = np.lexsort((e_xs, e_rows))
            keys = e_rows[order] * 1e6 + e_xs[order]
            tk = self._rows * 1e6 + self._xs
            pos = np.searchsorted(keys, tk)
            for cand in (pos - 1, pos):
                c = np.clip(cand, 0, len(keys) - 1)
                j = order[c]
                close = (e_rows[j] == self._rows) & (np.abs(e_xs[j] - self._xs) <= self._max_shift)
                better = close & (
                    (matched < 0) | (np.abs(e_xs[j] - self._xs) < np.abs(e_xs[np.maximum(matched, 0)] - self._xs))
                )
                matched = np.where(better, j, matched)
            # one edge for one track: keep the nearest
            has = matched >= 0
            dist = np.where(has, np.abs(e_xs[np.maximum(matched, 0)] - self._xs), np.inf)
            by = np.lexsort((dist, matched))
            first = np.ones(len(by), dtype=bool)
            first[1:] = matched[by][1:] != matched[by][:-1]
            dup = np.zeros(len(matched), dtype=bool)
            dup[by[~first]] = True
            matched[dup] = -1
            used[matched[matched >= 0]] = True
        # update tracks
        left_bit = np.full(len(self._xs), -1, dtype=np.int64)
        right_bit = np.full(len(self._xs), -1, dtype=np.int64)
        hit = matched >= 0
        left_bit[hit] = e_left[matched[hit]] & 1
        right_bit[hit] = e_right[matched[hit]] & 1
        miss = ~hit
        if hit.any() and miss.any():  # unseen boundaries move with the seen ones of their row
            h = self._black.shape[0]
            shift = e_xs[matched[hit]] - self._xs[hit]
            total = np.bincount(self._rows[hit], weights=shift, minlength=h)
            count = np.bincount(self._rows[hit], minlength=h)
            row_shift = np.where(count > 0, total / np.maximum(count, 1), 0.0)
            self._xs = np.where(miss, self._xs + row_shift[self._rows], self._xs)
        self._xs = np.where(hit, e_xs[np.maximum(matched, 0)], self._xs)
        if miss.any():
            cols = np.clip(np.rint(self._xs[miss]).astype(np.int64), 0, on.shape[1] - 1)
            value = on[self._rows[miss], cols].astype(np.int64)
            left_bit[miss] = value
            right_bit[miss] = value
        self._left[:, t] = left_bit
        self._right[:, t] = right_bit
        self._seen = np.where(hit, self._frame, self._seen)
        alive = self._frame - self._seen < 2
        # new tracks from unmatched edges
        new = ~used
        n_new = int(new.sum())
        self._rows = np.concatenate([self._rows[alive], e_rows[new]])
        self._xs = np.concatenate([self._xs[alive], e_xs[new]])
        fresh = np.full((n_new, N_CODE_FRAMES), -1, dtype=np.int64)
        fl, fr = fresh.copy(), fresh.copy()
        fl[:, t] = e_left[new] & 1
        fr[:, t] = e_right[new] & 1
        self._left = np.concatenate([self._left[alive], fl])
        self._right = np.concatenate([self._right[alive], fr])
        self._seen = np.concatenate([self._seen[alive], np.full(n_new, self._frame)])
        self._frame += 1
        return self._decode_tracks()

    def _decode_tracks(self) -> Correspondence:
        known = (self._left >= 0).all(axis=1) & (self._right >= 0).all(axis=1)
        weights = 1 << np.arange(N_CODE_FRAMES)
        left = (np.maximum(self._left, 0) * weights).sum(axis=1)
        right = (np.maximum(self._right, 0) * weights).sum(axis=1)
        index = np.where(known, self._codec.boundary_index(left, right), -1)
        found = np.column_stack([self._rows.astype(np.float64), self._xs, left, right, np.zeros(len(left))])
        return self._codec._boundaries_to_correspondence(found, index, self._black.shape, None)


def edge_slope_per_px(blur_sigma_px: float) -> float:
    """Slope (per px) at the centre of a 1 px linear ramp step blurred by a Gaussian of ``blur_sigma_px``."""
    if blur_sigma_px <= 0:
        return 1.0
    return math.erf(0.5 / (blur_sigma_px * math.sqrt(2.0)))
