"""M-arrays of coloured dots: one colour frame, decoded at the dot centres on both axes (one shot).

The projector shows a grid of dots, one per ``dot_spacing_px`` cell, each in one of ``k``
colours (red, green, blue, then white, yellow, cyan, magenta). The colours form a
pseudo-random array in which every ``w x w`` window of dots differs from every other in
at least ``d`` dots (Morano et al.; :func:`~lightscan.decode.marray.generate_marray`), so
a window read with up to ``(d - 1) // 2`` wrong colours is still located. ``k = 2`` is a
binary array (red and green dots).

Decoding:

1. colour response: the captured RGB is mapped through the inverse of the calibrated
   camera colour response (``colour_response``);
2. dots: pixels whose strongest channel is above 30 % of the way from that channel's local
   black to its white (running minimum over ``blob_window_px``, maximum over three times
   that) form blobs; each blob's centroid is weighted by that normalized signal (sub-pixel), its colour is the palette colour
   nearest in chromaticity (cosine of the blob's mean colour-corrected RGB, divided by the
   white frame's if there is one: that removes the surface's colour);
3. windows: every dot's right and lower neighbours (the nearest dots within 30 degrees
   of the camera's row and column directions, at most 1.6 dot spacings away) chain into
   ``w x w`` windows; each is decoded to the nearest array window within the correction
   radius (:func:`~lightscan.decode.marray.decode_window`), and votes for the cells of its
   dots; a dot takes the cell with the most votes (ties: not decoded).

The camera must see the projector upright and unmirrored (camera rows along projector
rows, both increasing the same way), as in a side-by-side rig. ``u_proj`` and ``v_proj``
are valid at one pixel per decoded dot: the pixel nearest to its centroid, the dot's
projector centre carried there with the local Jacobian of (u, v) from its neighbours.

Examples
--------
>>> codec = MArrayCodec(MArrayParams(ImageSize(64, 48)))
>>> corr = codec.decode(codec.generate())
>>> int(corr.valid.sum()), bool(np.nanmax(np.abs(corr.u_proj - np.arange(64))) < 1e-9)
(48, True)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_int
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.marray import decode_window, generate_marray, window_table
from lightscan.patterns._base import Codec
from lightscan.patterns._params import (
    check_colour_response,
    check_flag,
    check_optional_level,
    params_from_dict,
    params_to_dict,
)

__all__ = ["DOT_PALETTE", "MArrayCodec", "MArrayParams", "Dots"]

#: Dot colours (bit 0 red, 1 green, 2 blue) in order of use: the primaries first (robust on coloured surfaces).
DOT_PALETTE = (1, 2, 4, 7, 3, 6, 5)
#: Blobs are the pixels whose normalized signal exceeds this level; centroid weights are the signal above it (on the
#: virtual rig's blurred dots, 0.3 gives the least centroid bias: 0.01 camera px RMS against 0.03 at 0.5).
BLOB_LEVEL = 0.3
#: Fraction of pixels in the sequence check that may look wrong before a frame is refused.
BAD_FRACTION = 0.1
#: Neighbour search: at most this many dot spacings (in the camera, from the median nearest-neighbour distance) away,
#: and within this angle of the row / column direction (tan of 30 degrees).
NEIGHBOUR_REACH = 1.6
NEIGHBOUR_TAN = float(np.tan(np.radians(30.0)))
#: The local white of a channel is its maximum over this many times ``blob_window_px`` (and WIDE_FACTOR times where
#: the channel has no dot inside that).
WHITE_FACTOR = 2
WIDE_FACTOR = 4


@dataclass(frozen=True)
class MArrayParams:
    """Parameters of the coloured-dot M-array.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels (at least ``window`` dots on each axis).
    n_colours : int
        Dot colours ``k`` (2..7, from :data:`DOT_PALETTE`).
    window : int
        Window side ``w`` (dots).
    min_distance : int
        Least number of dots in which any two windows differ (1: unique; 3: one wrong
        colour per window corrected).
    dot_spacing_px : int
        Dot pitch on both axes (projector px, >= 4).
    dot_radius_px : float
        Dot radius (projector px), below half the spacing.
    variant : int
        Which pseudo-random array (every integer gives another).
    white_frame : bool
        Also project an all-white frame and divide dot colours by it (two frames).
    colour_response : 3x3 tuple
        Camera channel (row) response to each projector primary (column), as calibrated.
    blob_window_px : int
        Camera pixels of the running minimum / maximum giving the local black and white
        (about two dot spacings in the camera).
    min_contrast : float or None
        Smallest local white - black (grey DN) of a dot; ``None``: 4 % of full scale.
    min_area_px : int
        Smallest blob (camera px).
    """

    projector_size: ImageSize
    n_colours: int = 3
    window: int = 4
    min_distance: int = 3
    dot_spacing_px: int = 8
    dot_radius_px: float = 2.0
    variant: int = 0
    white_frame: bool = False
    colour_response: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    blob_window_px: int = 21
    min_contrast: float | None = None
    min_area_px: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        check_int(self.n_colours, "n_colours", 2, len(DOT_PALETTE))
        w = check_int(self.window, "window", 2, 6)
        check_int(self.min_distance, "min_distance", 1, w * w)
        s = check_int(self.dot_spacing_px, "dot_spacing_px", 4)
        check_int(self.variant, "variant", 0)
        r = self.dot_radius_px
        if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) or not 0.5 <= r < s / 2:
            raise InputError(f"dot_radius_px: expected a number in [0.5, {s / 2}), got {r!r}")
        object.__setattr__(self, "dot_radius_px", float(r))
        rows, cols = self.projector_size.height // s, self.projector_size.width // s
        if rows < w or cols < w:
            raise InputError(
                f"dot_spacing_px: expected at least {w} dots per axis on {self.projector_size}, got {cols}x{rows} "
                f"at {s} px"
            )
        object.__setattr__(self, "white_frame", check_flag(self.white_frame, "white_frame"))
        object.__setattr__(self, "colour_response", check_colour_response(self.colour_response))
        check_int(self.blob_window_px, "blob_window_px", 3)
        check_int(self.min_area_px, "min_area_px", 1)
        check_optional_level(self.min_contrast, "min_contrast")

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Dots ``(rows, cols)``."""
        s = self.dot_spacing_px
        return self.projector_size.height // s, self.projector_size.width // s

    def to_dict(self) -> dict[str, Any]:
        data = params_to_dict(self)
        data["colour_response"] = [list(row) for row in self.colour_response]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MArrayParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        if isinstance(data, dict) and isinstance(data.get("colour_response"), list):
            data = {**data, "colour_response": tuple(tuple(row) for row in data["colour_response"])}
        return params_from_dict(cls, data)


@dataclass(frozen=True)
class Dots:
    """Dots found in a capture: centroids ``xy`` (n, 2) camera px, ``colour`` (n,) palette index, ``rgb`` (n, 3)."""

    xy: np.ndarray
    colour: np.ndarray
    rgb: np.ndarray


class MArrayCodec(Codec):
    """Coloured-dot M-array, one shot, u and v (see the module docstring)."""

    NAME = "marray"
    PARAMS = MArrayParams

    def __init__(self, params: MArrayParams) -> None:
        if not isinstance(params, MArrayParams):
            raise InputError(f"params: expected MArrayParams, got {type(params).__name__}")
        self._params = params
        rows, cols = params.grid_shape
        self._grid = generate_marray(rows, cols, params.n_colours, params.window, params.min_distance, params.variant)
        self._table = window_table(self._grid, params.window)

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> MArrayParams:
        return self._params

    @property
    def frame_channels(self) -> int:
        return 3

    @property
    def capture_channels(self) -> int:
        return 3

    @property
    def grid(self) -> np.ndarray:
        """The array of dot colours (palette indices), ``(rows, cols)``."""
        return self._grid.copy()

    def dot_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Projector ``(u, v)`` of the dot centres (px), each ``(rows, cols)``."""
        s = self._params.dot_spacing_px
        rows, cols = self._params.grid_shape
        u = np.arange(cols) * s + (s - 1) / 2.0
        v = np.arange(rows) * s + (s - 1) / 2.0
        return np.broadcast_to(u, (rows, cols)).copy(), np.broadcast_to(v[:, None], (rows, cols)).copy()

    def frame_labels(self) -> tuple[str, ...]:
        return ("uv m-array", "white") if self._params.white_frame else ("uv m-array",)

    @property
    def white_index(self) -> int | None:
        return 1 if self._params.white_frame else None

    @property
    def black_index(self) -> None:
        return None

    def _layout_summary(self) -> str:
        p = self._params
        white = ", + white" if p.white_frame else ""
        return (
            f"M-array of {p.n_colours} dot colours, {p.window}x{p.window} windows {p.min_distance} apart, "
            f"{p.dot_spacing_px} px, uv{white}"
        )

    def _min_contrast(self, dtype: np.dtype) -> float:
        c = self._params.min_contrast
        return default_min_contrast(dtype) if c is None else float(c)

    def generate(self) -> np.ndarray:
        """``(T, Hp, Wp, 3)`` uint8 RGB: the dots (and the white frame if asked)."""
        p = self._params
        h, w = p.projector_size.shape
        s = p.dot_spacing_px
        rows, cols = p.grid_shape
        yy, xx = np.mgrid[0:s, 0:s]
        c = (s - 1) / 2.0
        disc = (xx - c) ** 2 + (yy - c) ** 2 <= p.dot_radius_px**2
        masks = np.asarray(DOT_PALETTE, dtype=np.int64)[self._grid]  # (rows, cols)
        rgb = ((masks[..., None] >> np.arange(3)) & 1).astype(np.uint8) * 255  # (rows, cols, 3)
        cells = np.where(disc[None, :, None, :, None], rgb[:, None, :, None, :], 0)  # (rows, s, cols, s, 3)
        frames = np.zeros((self.n_frames, h, w, 3), dtype=np.uint8)
        frames[0, : rows * s, : cols * s] = cells.reshape(rows * s, cols * s, 3)
        if p.white_frame:
            frames[1] = 255
        return frames

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """With the white frame: the dots are not brighter than white. Without it there is no reference: no rule."""
        if not self._params.white_frame:
            return []
        dots, white = sample[0].astype(np.float64), sample[1].astype(np.float64)
        floor = self._min_contrast(dtype)
        lit = white > floor
        if not lit.any():
            return []
        brighter = float(np.mean(dots[lit] > white[lit] + floor))
        if brighter > BAD_FRACTION:
            return [
                f"frame 0 ('uv m-array') is brighter than frame 1 ('white') at {100 * brighter:.0f} % of the lit "
                f"pixels (at most {100 * BAD_FRACTION:.0f} % expected)"
            ]
        return []

    def dot_signal(self, stack: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """The dot frame's colour-corrected signal, per-channel normalization (local black 0, white 1) and local
        white - black (each ``(H, W, 3)``), the colour-corrected white frame (or ``None``) and the finite pixels
        ``(H, W)``, of a stack as :meth:`check_captures` returns it."""
        p = self._params
        data = stack.astype(np.float64)
        finite = np.asarray(np.isfinite(data).all(axis=(0, 3)))
        inv = np.linalg.inv(np.asarray(p.colour_response))
        x = np.where(finite[..., None], data[0], 0.0) @ inv.T
        # per channel: local black (running minimum) and white (the white frame, or the running maximum over
        # WHITE_FACTOR times the window, so that it holds a dot of every colour; WIDE_FACTOR times where it does not)
        floor = self._min_contrast(stack.dtype)
        lo = ndimage.minimum_filter1d(ndimage.minimum_filter1d(x, p.blob_window_px, axis=0), p.blob_window_px, axis=1)
        white = None
        if p.white_frame:
            white = np.where(finite[..., None], data[1], 0.0) @ inv.T
            hi = white
        else:
            big = WHITE_FACTOR * p.blob_window_px
            hi = ndimage.maximum_filter1d(ndimage.maximum_filter1d(x, big, axis=0), big, axis=1)
            weak = hi - lo < floor
            if weak.any():
                wide = WIDE_FACTOR * p.blob_window_px
                hi = np.where(
                    weak, ndimage.maximum_filter1d(ndimage.maximum_filter1d(x, wide, axis=0), wide, axis=1), hi
                )
        span = hi - lo
        strong = span >= floor
        norm = np.where(strong, (x - lo) / np.where(strong, span, 1.0), 0.0)
        return x, norm, span, white, finite

    def find_dots(self, stack: np.ndarray) -> Dots:
        """Dot centroids and colours of a capture stack as :meth:`check_captures` returns it."""
        p = self._params
        x, norm, _, white, finite = self.dot_signal(stack)
        signal = norm.max(axis=-1)
        mask = finite & (signal > BLOB_LEVEL)
        labels, n = ndimage.label(mask)
        if n == 0:
            return Dots(np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
        index = np.arange(1, n + 1)
        area = ndimage.sum_labels(np.ones_like(signal), labels, index)
        weight = np.where(mask, signal - BLOB_LEVEL, 0.0)  # zero at the threshold: no jump as pixels enter the blob
        total = ndimage.sum_labels(weight, labels, index)
        yy, xx = np.indices(signal.shape)
        cx = ndimage.sum_labels(weight * xx, labels, index) / total
        cy = ndimage.sum_labels(weight * yy, labels, index) / total
        colour_sum = np.stack([ndimage.sum_labels(x[..., c], labels, index) for c in range(3)], axis=-1)
        if white is not None:
            white_sum = np.stack([ndimage.sum_labels(white[..., c], labels, index) for c in range(3)], axis=-1)
            colour_sum = colour_sum / np.where(white_sum > 0, white_sum, np.inf)
        # blobs cut by the image border have a shifted centroid
        x_lo, x_hi = ndimage.minimum(xx, labels, index), ndimage.maximum(xx, labels, index)
        y_lo, y_hi = ndimage.minimum(yy, labels, index), ndimage.maximum(yy, labels, index)
        h, w = signal.shape
        inside = (
            (np.asarray(x_lo) > 0) & (np.asarray(y_lo) > 0) & (np.asarray(x_hi) < w - 1) & (np.asarray(y_hi) < h - 1)
        )
        keep = (area >= p.min_area_px) & (total > 0) & inside
        palette = ((np.asarray(DOT_PALETTE[: p.n_colours])[:, None] >> np.arange(3)) & 1).astype(np.float64)
        palette /= np.linalg.norm(palette, axis=1, keepdims=True)
        length = np.linalg.norm(colour_sum, axis=1, keepdims=True)
        cosine = (colour_sum / np.where(length > 0, length, 1.0)) @ palette.T
        colour = np.argmax(cosine, axis=1)
        return Dots(np.stack([cx, cy], axis=-1)[keep], colour[keep].astype(np.int64), colour_sum[keep])

    def _assign_cells(self, dots: Dots) -> np.ndarray:
        """``(n, 2)`` array cell ``(row, col)`` of each dot, ``-1`` where undecided."""
        p = self._params
        n = len(dots.xy)
        cells = np.full((n, 2), -1, dtype=np.int64)
        w = p.window
        if n < w * w:
            return cells
        tree = cKDTree(dots.xy)
        k = min(9, n)
        dist, nearest = tree.query(dots.xy, k=k)
        spacing = float(np.median(dist[:, 1]))
        d = dots.xy[nearest[:, 1:]] - dots.xy[:, None, :]  # (n, k-1, 2)
        near = dist[:, 1:] <= NEIGHBOUR_REACH * spacing
        dx, dy = d[..., 0], d[..., 1]
        neighbours = []
        for cond in ((dx > 0) & (np.abs(dy) <= NEIGHBOUR_TAN * dx), (dy > 0) & (np.abs(dx) <= NEIGHBOUR_TAN * dy)):
            score = np.where(cond & near, dist[:, 1:], np.inf)
            pick = np.argmin(score, axis=1)
            found = np.isfinite(score[np.arange(n), pick])
            neighbours.append(np.append(np.where(found, nearest[np.arange(n), 1 + pick], -1), -1))  # [-1] -> -1
        right, down = neighbours
        # windows: members[t, a, b] = the dot a rows down and b columns right of dot t (-1: none)
        members = np.full((n, w, w), -1, dtype=np.int64)
        members[:, 0, 0] = np.arange(n)
        for a in range(w):
            if a > 0:
                members[:, a, 0] = down[members[:, a - 1, 0]]
            for b in range(1, w):
                members[:, a, b] = right[members[:, a, b - 1]]
        complete = (members >= 0).all(axis=(1, 2))
        # the grid must close: the lower neighbour of each dot is the dot below it in the window
        complete &= (down[members[:, :-1, :]] == members[:, 1:, :]).all(axis=(1, 2))
        radius = (p.min_distance - 1) // 2
        vote_dot, vote_r, vote_c = [], [], []
        offsets_r, offsets_c = np.divmod(np.arange(w * w), w)
        for t in np.flatnonzero(complete):
            flat = members[t].reshape(-1)
            hit = decode_window(dots.colour[flat], self._table, p.n_colours, radius)
            if hit is None:
                continue
            vote_dot.append(flat)
            vote_r.append(hit[0] + offsets_r)
            vote_c.append(hit[1] + offsets_c)
        if not vote_dot:
            return cells
        rows, cols = p.grid_shape
        key = np.concatenate(vote_dot) * (rows * cols) + np.concatenate(vote_r) * cols + np.concatenate(vote_c)
        keys, counts = np.unique(key, return_counts=True)
        dot_of = keys // (rows * cols)
        # per dot: the cell with the most votes, unless another cell has as many
        order = np.lexsort((-counts, dot_of))
        keys, counts, dot_of = keys[order], counts[order], dot_of[order]
        first = np.ones(len(keys), dtype=bool)
        first[1:] = dot_of[1:] != dot_of[:-1]
        second_same = np.zeros(len(keys), dtype=bool)
        second_same[:-1] = (dot_of[1:] == dot_of[:-1]) & (counts[1:] == counts[:-1])
        win = first & ~second_same
        cell = keys[win] % (rows * cols)
        cells[dot_of[win]] = np.stack([cell // cols, cell % cols], axis=-1)
        # a dot keeps its cell only if a camera neighbour (right or below, or it is one's) has the adjacent cell: an
        # isolated decode across a depth edge, where the neighbour chain links two surfaces, is dropped
        consistent = np.zeros(n, dtype=bool)
        has = cells[:, 0] >= 0
        for nb, step in ((right[:n], (0, 1)), (down[:n], (1, 0))):
            j = np.maximum(nb, 0)
            ok = (nb >= 0) & has & has[j] & (cells[j] == cells + np.asarray(step)).all(axis=1)
            consistent |= ok
            consistent[j[ok]] = True
        cells[~consistent] = -1
        # a cell claimed by two dots is ambiguous: neither keeps it
        flat_cell = np.where(cells[:, 0] >= 0, cells[:, 0] * cols + cells[:, 1], -1)
        claimed = np.bincount(flat_cell[flat_cell >= 0], minlength=rows * cols)
        cells[(flat_cell >= 0) & (claimed[np.maximum(flat_cell, 0)] > 1)] = -1
        return cells

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode one colour capture at the dot centres (u and v).

        Parameters
        ----------
        captures : (T, H, W, 3) array
            The dot frame (and the white frame with ``white_frame=True``), RGB, DN.
        check : bool
            Run :meth:`check_sequence` first.

        Returns
        -------
        Correspondence
            ``u_proj`` and ``v_proj`` (px) at one pixel per decoded dot, ``valid`` there.

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses (grey captures included).
        SequenceError
            With ``check=True`` and the white frame, when the dots are brighter than white.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        p = self._params
        h, w = stack.shape[1:3]
        dots = self.find_dots(stack)
        cells = self._assign_cells(dots)
        u_map = np.full((h, w), np.nan)
        v_map = np.full((h, w), np.nan)
        good = np.flatnonzero(cells[:, 0] >= 0)
        if len(good):
            uc, vc = self.dot_centres()
            rows, cols = p.grid_shape
            r, c = cells[good, 0], cells[good, 1]
            uv = np.stack([uc[r, c], vc[r, c]], axis=-1)
            xy = dots.xy[good]
            index = np.full((rows + 2, cols + 2), -1, dtype=np.int64)  # padded: neighbours off the array are -1
            index[r + 1, c + 1] = np.arange(len(good))
            # local Jacobian d(u, v)/d(x, y) from the decoded grid neighbours: least squares over the four
            ata = np.zeros((len(good), 2, 2))
            atb = np.zeros((len(good), 2, 2))
            count = np.zeros(len(good), dtype=np.int64)
            for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                other = index[r + 1 + dr, c + 1 + dc]
                has = other >= 0
                d_xy = np.where(has[:, None], xy[np.maximum(other, 0)] - xy, 0.0)
                d_uv = np.where(has[:, None], uv[np.maximum(other, 0)] - uv, 0.0)
                ata += d_xy[:, :, None] * d_xy[:, None, :]
                atb += d_xy[:, :, None] * d_uv[:, None, :]
                count += has
            det = np.linalg.det(ata)
            scale = np.einsum("nii->n", ata) ** 2
            ok = (count >= 2) & (np.abs(det) > 1e-6 * np.maximum(scale, 1e-300))
            jac = np.linalg.solve(np.where(ok[:, None, None], ata, np.eye(2)), atb)  # rows x, y; columns u, v
            col, row = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
            ok &= (col >= 0) & (col < w) & (row >= 0) & (row < h)
            shift = np.stack([col, row], axis=-1) - xy
            at = uv + np.einsum("ni,nij->nj", shift, jac)
            u_map[row[ok], col[ok]] = at[ok, 0]
            v_map[row[ok], col[ok]] = at[ok, 1]
        valid = np.isfinite(u_map) & np.isfinite(v_map)
        return Correspondence(u_proj=u_map, v_proj=v_map, valid=valid, projector_size=p.projector_size)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MArrayCodec:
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
        return cls(MArrayParams.from_dict(values))
