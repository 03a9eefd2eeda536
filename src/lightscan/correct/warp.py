"""Pre-warped projector frames: an image (or a video frame) placed undistorted on every board.

Each board's content is fitted into its region (:attr:`BoardHomography.region_mm`) keeping
the content's aspect ratio (``fit="letterbox"``: centred, black bars on two sides) or
filling it (``fit="stretch"``); the rest of the projector frame is black. Each board may
get its own image or all the same one.

:class:`FrameWarper` is the fast path for video. For each board it computes once, on the
bounding box of the board's quadrilateral in the projector frame only, where every
projector pixel takes its colour in the source image (the homography projector px ->
board mm -> source px), as OpenCV fixed-point remap tables (``cv2.convertMaps``, 1/32 px),
cut into strips of :data:`STRIP_ROWS` rows each only as wide as the content in it.
Pixels that fall outside the content point far outside the source, so that
``cv2.remap(..., borderMode=BORDER_TRANSPARENT)`` leaves them untouched: a few remaps per
board, written straight into the output frame, with no masks and no full-frame passes. :func:`prewarp` is the one-image form.

================================ ==================================== ==========================
path                             what it does per frame                agreement
================================ ==================================== ==========================
:class:`FrameWarper` (remap)     one ``cv2.remap`` per board, on its  bilinear, 1/32 px map
                                 box                                   quantization
``cv2.warpPerspective`` per      one full-frame warp per board, then  same sampling
board (the plain way)            a masked copy into the frame          (``benchmarks/bench_warp.py``)
================================ ==================================== ==========================

:func:`board_view` re-renders a projector frame onto a board of the virtual rig (what light
lands where on the board, through the true projector model with its distortion) and
:func:`measure_corners` finds the corners of the bright content there, sub-pixel, so that
:func:`corner_misplacement_mm` can say how far each corner of the image landed from where
it was meant to be (board mm).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice, check_positive
from lightscan.correct.homography import BoardHomography, apply_homography, check_region
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = [
    "FITS",
    "INTERPOLATIONS",
    "STRIP_ROWS",
    "BoardBox",
    "FrameWarper",
    "Strip",
    "board_view",
    "content_region",
    "corner_misplacement_mm",
    "measure_corners",
    "prewarp",
]

FITS = ("letterbox", "stretch")
INTERPOLATIONS = ("linear", "nearest")
_CV_INTERPOLATION = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}
#: Map value given to projector pixels outside the content: far outside any source image,
#: so ``BORDER_TRANSPARENT`` leaves them alone (fixed-point maps hold +-32767).
_OUTSIDE = -30000.0
#: Rows of a strip of remap tables: each strip is only as wide as the content in it, so that the
#: pixels of a board's box outside its quadrilateral are mostly not visited.
STRIP_ROWS = 16


def content_region(
    region_mm: tuple[float, float, float, float], source_size: ImageSize, fit: Literal["letterbox", "stretch"]
) -> tuple[float, float, float, float]:
    """The rectangle of board mm the source image covers inside ``region_mm``.

    ``"letterbox"``: the largest rectangle of the source's aspect ratio, centred;
    ``"stretch"``: the whole region.

    Raises
    ------
    InputError
        Bad region, size or ``fit``.
    """
    x0, y0, x1, y1 = check_region(region_mm, "region_mm")
    check_choice(fit, FITS, "fit")
    if not isinstance(source_size, ImageSize):
        raise InputError(f"source_size: expected an ImageSize, got {type(source_size).__name__}")
    if fit == "stretch":
        return (x0, y0, x1, y1)
    w, h = x1 - x0, y1 - y0
    scale = min(w / source_size.width, h / source_size.height)
    cw, ch = source_size.width * scale, source_size.height * scale
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    return (cx - 0.5 * cw, cy - 0.5 * ch, cx + 0.5 * cw, cy + 0.5 * ch)


def _source_from_board(rect_mm: tuple[float, float, float, float], source_size: ImageSize) -> np.ndarray:
    """3x3 affine map of board mm onto source px: the rectangle's edges on the image's outer pixel edges."""
    x0, y0, x1, y1 = rect_mm
    sx = source_size.width / (x1 - x0)
    sy = source_size.height / (y1 - y0)
    return np.array([[sx, 0.0, -0.5 - sx * x0], [0.0, sy, -0.5 - sy * y0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class BoardBox:
    """One board's precomputed warp.

    Attributes
    ----------
    board_id : int
    box : (x, y, width, height)
        The box of projector px written for this board (inside the frame).
    source_size : ImageSize
        Size of the content it expects.
    source_from_proj : (3, 3) ndarray
        Homography projector px -> source px.
    content_mm : (x_min, y_min, x_max, y_max)
        Where on the board the content goes (mm).
    strips : tuple of Strip
        The remap tables, one per band of :data:`STRIP_ROWS` rows of the box, each only as
        wide as the content in that band.
    """

    board_id: int
    box: tuple[int, int, int, int]
    source_size: ImageSize
    source_from_proj: np.ndarray
    content_mm: tuple[float, float, float, float]
    strips: tuple[Strip, ...]


@dataclass(frozen=True, eq=False)
class Strip:
    """Remap tables of a rectangle ``(x, y, width, height)`` of the projector frame (fixed point)."""

    x: int
    y: int
    width: int
    height: int
    map1: np.ndarray
    map2: np.ndarray | None


class FrameWarper:
    """Warps content onto every board, frame after frame, with per-board remap tables.

    Parameters
    ----------
    homographies : sequence of BoardHomography
        The boards to project on (failed boards are simply not in it).
    projector_size : ImageSize
        Size of the frames made.
    source_size : ImageSize or sequence of ImageSize
        Size of the content: one for all boards, or one per board.
    fit : {"letterbox", "stretch"}
        Keep the content's aspect ratio (centred, black bars) or fill the board's region.
    interpolation : {"linear", "nearest"}
        Sampling of the source.

    Raises
    ------
    InputError
        No boards, bad sizes or choices, a board seen edge-on or behind the projector.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan.correct.homography import fit_homography
    >>> board = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]])
    >>> proj = np.array([[100.0, 80.0], [500.0, 90.0], [480.0, 400.0], [110.0, 380.0]])
    >>> h = fit_homography(board, proj, board_id=0)
    >>> warper = FrameWarper([h], ImageSize(640, 480), ImageSize(320, 240))
    >>> frame = warper.warp(np.full((240, 320, 3), 200, np.uint8))
    >>> frame.shape, int(frame[240, 300, 0]), int(frame[10, 10, 0])
    ((480, 640, 3), 200, 0)
    """

    def __init__(
        self,
        homographies: Sequence[BoardHomography],
        projector_size: ImageSize,
        source_size: ImageSize | Sequence[ImageSize],
        *,
        fit: Literal["letterbox", "stretch"] = "letterbox",
        interpolation: Literal["linear", "nearest"] = "linear",
    ) -> None:
        homs = tuple(homographies)
        if not homs:
            raise InputError("homographies: expected at least one board (every board failed or none was given)")
        for i, h in enumerate(homs):
            if not isinstance(h, BoardHomography):
                raise InputError(f"homographies[{i}]: expected a BoardHomography, got {type(h).__name__}")
        if not isinstance(projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(projector_size).__name__}")
        check_choice(fit, FITS, "fit")
        check_choice(interpolation, INTERPOLATIONS, "interpolation")
        sizes = (source_size,) * len(homs) if isinstance(source_size, ImageSize) else tuple(source_size)
        if len(sizes) != len(homs) or not all(isinstance(s, ImageSize) for s in sizes):
            raise InputError(f"source_size: expected an ImageSize or one per board ({len(homs)}), got {source_size!r}")
        self.projector_size = projector_size
        self.fit = fit
        self.interpolation = interpolation
        self._flag = _CV_INTERPOLATION[interpolation]
        self.boards = tuple(self._prepare(h, s) for h, s in zip(homs, sizes, strict=True))
        self._frame: np.ndarray | None = None

    @property
    def board_ids(self) -> tuple[int, ...]:
        return tuple(b.board_id for b in self.boards)

    def _prepare(self, hom: BoardHomography, source_size: ImageSize) -> BoardBox:
        content = content_region(hom.region_mm, source_size, self.fit)
        x0, y0, x1, y1 = content
        corners_mm = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        m = hom.proj_from_board
        w_h = corners_mm @ m[2, :2] + m[2, 2]
        if not (np.all(w_h > 0) or np.all(w_h < 0)):
            raise InputError(f"board {hom.board_id!r}: its region crosses the projector's horizon (edge-on board)")
        quad = apply_homography(m, corners_mm)
        wp, hp = self.projector_size.width, self.projector_size.height
        u0 = int(np.clip(np.floor(quad[:, 0].min()), 0, wp))
        u1 = int(np.clip(np.ceil(quad[:, 0].max()) + 1, 0, wp))
        v0 = int(np.clip(np.floor(quad[:, 1].min()), 0, hp))
        v1 = int(np.clip(np.ceil(quad[:, 1].max()) + 1, 0, hp))
        source_from_proj = _source_from_board(content, source_size) @ np.linalg.inv(m)
        box = (u0, v0, max(u1 - u0, 0), max(v1 - v0, 0))
        if box[2] == 0 or box[3] == 0:
            return BoardBox(hom.board_id, box, source_size, source_from_proj, content, ())
        vv, uu = np.mgrid[v0:v1, u0:u1].astype(np.float64)
        s = np.stack([uu.ravel(), vv.ravel()], axis=1) @ source_from_proj[:, :2].T + source_from_proj[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            su = (s[:, 0] / s[:, 2]).reshape(uu.shape)
            sv = (s[:, 1] / s[:, 2]).reshape(uu.shape)
        sw, sh = source_size.width, source_size.height
        inside = (s[:, 2].reshape(uu.shape) * w_h[0] > 0) & (su >= -0.5) & (su < sw - 0.5)
        inside &= (sv >= -0.5) & (sv < sh - 0.5)
        # inside the content: clamp to the outer pixel centres (the edge is at -0.5 exactly)
        map_u = np.where(inside, np.clip(su, 0.0, sw - 1.0), _OUTSIDE).astype(np.float32)
        map_v = np.where(inside, np.clip(sv, 0.0, sh - 1.0), _OUTSIDE).astype(np.float32)
        strips = []
        for r0 in range(0, box[3], STRIP_ROWS):
            r1 = min(r0 + STRIP_ROWS, box[3])
            cols = np.flatnonzero(inside[r0:r1].any(axis=0))
            if cols.size == 0:
                continue
            c0, c1 = int(cols[0]), int(cols[-1]) + 1
            mu = np.ascontiguousarray(map_u[r0:r1, c0:c1])
            mv = np.ascontiguousarray(map_v[r0:r1, c0:c1])
            map1, map2 = cv2.convertMaps(mu, mv, cv2.CV_16SC2, nninterpolation=self.interpolation == "nearest")
            strips.append(Strip(u0 + c0, v0 + r0, c1 - c0, r1 - r0, map1, map2))
        return BoardBox(hom.board_id, box, source_size, source_from_proj, content, tuple(strips))

    def _images(self, images: np.ndarray | Sequence[np.ndarray] | Mapping[int, np.ndarray]) -> list[np.ndarray]:
        if isinstance(images, np.ndarray):
            chosen = [images] * len(self.boards)
        elif isinstance(images, Mapping):
            missing = [b.board_id for b in self.boards if b.board_id not in images]
            if missing:
                raise InputError(f"images: expected an image for every board, missing {missing}")
            chosen = [np.asarray(images[b.board_id]) for b in self.boards]
        else:
            chosen = [np.asarray(x) for x in images]
            if len(chosen) != len(self.boards):
                raise InputError(f"images: expected one image or {len(self.boards)} (one per board), got {len(chosen)}")
        channels = None
        for b, img in zip(self.boards, chosen, strict=True):
            if img.dtype != np.uint8:
                raise InputError(f"images[{b.board_id!r}]: expected dtype uint8, got {img.dtype}")
            sh = b.source_size.shape
            if img.shape not in (sh, (*sh, 3)):
                raise ShapeError(
                    f"images[{b.board_id!r}]: expected shape {sh} or {(*sh, 3)} (the source size given), got {img.shape}"
                )
            c = 1 if img.ndim == 2 else 3
            if channels is not None and c != channels:
                raise ShapeError("images: expected all grey or all RGB, got a mix")
            channels = c
        return chosen

    def warp(
        self, images: np.ndarray | Sequence[np.ndarray] | Mapping[int, np.ndarray], *, out: np.ndarray | None = None
    ) -> np.ndarray:
        """One projector frame with the content on every board, black elsewhere.

        Parameters
        ----------
        images : (H, W) or (H, W, 3) uint8, or a sequence (one per board), or a mapping board id -> image
            The content; each of the size given for its board.
        out : ndarray, optional
            A frame of the projector's size and the images' channels to write into (the
            frame a previous call returned is reused when omitted).

        Returns
        -------
        (Hp, Wp) or (Hp, Wp, 3) uint8
            The frame. Without ``out`` it is the warper's own buffer, reused by the next
            call: copy it to keep it, and do not write into it.

        Raises
        ------
        InputError, ShapeError
            Wrong dtype, sizes, count of images, or a bad ``out``.
        """
        chosen = self._images(images)
        shape = self.projector_size.shape if chosen[0].ndim == 2 else (*self.projector_size.shape, 3)
        if out is None:
            if self._frame is None or self._frame.shape != shape:
                self._frame = np.zeros(shape, np.uint8)
            else:  # only the boards' strips were ever written into the warper's own frame
                for b in self.boards:
                    for st in b.strips:
                        self._frame[st.y : st.y + st.height, st.x : st.x + st.width] = 0
            frame = self._frame
        else:
            if out.shape != shape or out.dtype != np.uint8:
                raise ShapeError(f"out: expected a uint8 array of shape {shape}, got {out.dtype} {out.shape}")
            frame = out
            frame.fill(0)
        for b, img in zip(self.boards, chosen, strict=True):
            for st in b.strips:
                dst = frame[st.y : st.y + st.height, st.x : st.x + st.width]
                cv2.remap(img, st.map1, st.map2, self._flag, dst=dst, borderMode=cv2.BORDER_TRANSPARENT)
        return frame


def prewarp(
    images: np.ndarray | Sequence[np.ndarray] | Mapping[int, np.ndarray],
    homographies: Sequence[BoardHomography],
    projector_size: ImageSize,
    *,
    fit: Literal["letterbox", "stretch"] = "letterbox",
    interpolation: Literal["linear", "nearest"] = "linear",
) -> np.ndarray:
    """One pre-warped projector frame: ``images`` on every board (see :class:`FrameWarper`).

    Returns
    -------
    (Hp, Wp) or (Hp, Wp, 3) uint8
        A new frame.

    Raises
    ------
    InputError, ShapeError
        As for :class:`FrameWarper` and :meth:`FrameWarper.warp`.
    """
    homs = tuple(homographies)
    if isinstance(images, np.ndarray):
        sizes: ImageSize | list[ImageSize] = _size_of(images, 0)
    elif isinstance(images, Mapping):
        sizes = [_size_of(images.get(h.board_id), h.board_id) for h in homs]
    else:
        sizes = [_size_of(img, i) for i, img in enumerate(images)]
    warper = FrameWarper(homs, projector_size, sizes, fit=fit, interpolation=interpolation)
    return warper.warp(images).copy()


def _size_of(image: np.ndarray | None, name: int) -> ImageSize:
    if image is None:
        raise InputError(f"images: expected an image for board {name!r}, got none")
    a = np.asarray(image)
    if a.ndim not in (2, 3) or min(a.shape[:2], default=0) < 1:
        raise ShapeError(f"images[{name!r}]: expected (H, W) or (H, W, 3), got {a.shape}")
    return ImageSize(int(a.shape[1]), int(a.shape[0]))


# -- verification on the virtual rig -------------------------------------------------------------------------------------
def board_view(
    frame: np.ndarray,
    model: RigModel,
    world_from_board: Pose,
    region_mm: tuple[float, float, float, float],
    *,
    mm_per_px: float = 0.1,
    board_mm: tuple[float, float, float, float] | None = None,
) -> np.ndarray:
    """What ``frame`` puts on a board of the virtual rig, as an image in board coordinates.

    Each texel of the board region (texel ``(i, j)`` at board point
    ``(x_min + (j + 0.5) mm_per_px, y_min + (i + 0.5) mm_per_px)``) takes the projector's
    light where the projector ray through it leaves the projector: the board point is
    projected through the true projector model (pose, intrinsics and lens distortion) and
    the frame is sampled there bilinearly. Texels the projector does not reach are 0.

    Parameters
    ----------
    frame : (Hp, Wp) or (Hp, Wp, 3) uint8
        The projector frame.
    model : RigModel
        The virtual rig (its projector).
    world_from_board : Pose
        The board's pose: board point ``(x, y)`` mm is ``(x, y, 0)`` in the board frame.
    region_mm : (x_min, y_min, x_max, y_max)
        The part of the board to render (mm).
    mm_per_px : float
        Texel size (mm).
    board_mm : (x_min, y_min, x_max, y_max), optional
        The physical board: texels outside it get no light (by default the board's plane
        extends without end, so light meant for neighbouring boards shows too).

    Returns
    -------
    (H, W) float32 or (H, W, 3) float32
        Projector levels (0..255) landing on each texel.

    Raises
    ------
    InputError, ShapeError
        Bad frame, region or texel size.
    """
    f = np.asarray(frame)
    proj = model.projector
    if f.dtype != np.uint8 or f.shape[:2] != proj.size.shape:
        raise ShapeError(f"frame: expected uint8 of the projector's shape {proj.size.shape}, got {f.dtype} {f.shape}")
    x0, y0, x1, y1 = check_region(region_mm, "region_mm")
    step = check_positive(mm_per_px, "mm_per_px")
    nx = max(1, round((x1 - x0) / step))
    ny = max(1, round((y1 - y0) / step))
    ys, xs = np.mgrid[0:ny, 0:nx].astype(np.float64)
    pts = np.stack([x0 + (xs.ravel() + 0.5) * step, y0 + (ys.ravel() + 0.5) * step, np.zeros(xs.size)], axis=1)
    proj_from_board = model.proj_from_world @ world_from_board
    uv = proj.project(proj_from_board.apply(pts))
    ok = np.all(np.isfinite(uv), axis=1) & proj.contains(uv)
    if board_mm is not None:
        bx0, by0, bx1, by1 = check_region(board_mm, "board_mm")
        ok &= (pts[:, 0] >= bx0) & (pts[:, 0] <= bx1) & (pts[:, 1] >= by0) & (pts[:, 1] <= by1)
    map_u = np.where(ok, uv[:, 0], _OUTSIDE).reshape(ny, nx).astype(np.float32)
    map_v = np.where(ok, uv[:, 1], _OUTSIDE).reshape(ny, nx).astype(np.float32)
    src = f.astype(np.float32)
    return np.asarray(
        cv2.remap(src, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0), np.float32
    )


def measure_corners(view: np.ndarray, *, level: float | None = None, trim: float = 0.1) -> np.ndarray:
    """The four corners of the bright quadrilateral in ``view``, sub-pixel, in view px.

    The view is thresholded at ``level`` (default: half of its maximum), the outline of
    the largest bright region is reduced to four corners (``cv2.approxPolyDP``), a line is
    fitted (``cv2.fitLine``) to the outline points of each side away from the corners
    (``trim`` of the side's length at each end is left out) and neighbouring lines are
    intersected.

    Returns
    -------
    (4, 2) float64
        ``(u, v)`` of the corners (pixel centres at integers), ordered top-left,
        top-right, bottom-right, bottom-left.

    Raises
    ------
    InputError
        No bright region, or it is not a quadrilateral.
    """
    v = np.asarray(view, dtype=np.float32)
    grey = v if v.ndim == 2 else v.mean(axis=2)
    peak = float(grey.max()) if grey.size else 0.0
    if peak <= 0:
        raise InputError("view: expected a bright region, the view is black")
    thr = 0.5 * peak if level is None else float(level)
    mask = (grey > thr).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise InputError("view: expected a bright region above the threshold, found none")
    contour = max(contours, key=cv2.contourArea)
    perimeter = cv2.arcLength(contour, True)
    approx = cv2.approxPolyDP(contour, 0.02 * perimeter, True).reshape(-1, 2).astype(np.float64)
    if approx.shape[0] != 4:
        raise InputError(
            f"view: expected the bright region to be a quadrilateral, its outline has {approx.shape[0]} corners"
        )
    pts = contour.reshape(-1, 2).astype(np.float64)
    centre = approx.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = approx[k], approx[(k + 1) % 4]
        ab = b - a
        length = float(np.linalg.norm(ab))
        t = (pts - a) @ ab / (length**2)
        dist = np.abs((pts - a) @ np.array([-ab[1], ab[0]])) / length
        side = pts[(t > trim) & (t < 1 - trim) & (dist < 0.05 * length)]
        if side.shape[0] < 2:
            raise InputError("view: a side of the bright region is too short to fit a line")
        vx, vy, x, y = cv2.fitLine(side.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        p = np.array([x, y], np.float64)
        d = np.array([vx, vy], np.float64)
        normal = np.array([-d[1], d[0]])
        if (p - centre) @ normal < 0:
            normal = -normal
        # the outline runs through the outermost bright pixel centres; the edge (the threshold
        # crossing) lies on average half a pixel further out
        lines.append((p + 0.5 * normal, d))
    corners = []
    for k in range(4):
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        s = np.linalg.solve(np.array([d1, -d2]).T, p2 - p1)
        corners.append(p1 + s[0] * d1)
    c = np.array(corners)
    return _order_corners(c)


def _order_corners(c: np.ndarray) -> np.ndarray:
    """Top-left, top-right, bottom-right, bottom-left (image axes, v down)."""
    s = c.sum(axis=1)
    d = c[:, 0] - c[:, 1]
    return np.array([c[np.argmin(s)], c[np.argmax(d)], c[np.argmax(s)], c[np.argmin(d)]])


def corner_misplacement_mm(
    frame: np.ndarray,
    model: RigModel,
    world_from_board: Pose,
    intended_corners_mm: np.ndarray,
    *,
    mm_per_px: float = 0.1,
    margin_mm: float = 10.0,
    board_mm: tuple[float, float, float, float] | None = None,
) -> np.ndarray:
    """How far each corner of the projected content landed from where it was meant to be (board mm).

    The frame is re-rendered onto the board (:func:`board_view`, over the intended
    rectangle plus ``margin_mm``), the corners of the bright content are found there
    (:func:`measure_corners`) and compared with ``intended_corners_mm``.

    Parameters
    ----------
    intended_corners_mm : (4, 2)
        Top-left, top-right, bottom-right, bottom-left corners of the content as meant (mm).
    board_mm : (x_min, y_min, x_max, y_max), optional
        The physical board (see :func:`board_view`): with several boards, light meant for a
        neighbour then does not count. The content should lie inside it with some margin,
        or a corner spilling over the edge is not seen.

    Returns
    -------
    (4,) float64
        Distance of each corner (mm).

    Raises
    ------
    ShapeError
        ``intended_corners_mm`` not (4, 2).
    InputError
        As for :func:`board_view` and :func:`measure_corners`.
    """
    want = np.asarray(intended_corners_mm, dtype=np.float64)
    if want.shape != (4, 2):
        raise ShapeError(f"intended_corners_mm: expected shape (4, 2), got {want.shape}")
    lo = want.min(axis=0) - margin_mm
    hi = want.max(axis=0) + margin_mm
    step = check_positive(mm_per_px, "mm_per_px")
    view = board_view(frame, model, world_from_board, (lo[0], lo[1], hi[0], hi[1]), mm_per_px=step, board_mm=board_mm)
    found_px = measure_corners(view)
    found_mm = lo + (found_px + 0.5) * step
    return np.linalg.norm(found_mm - want, axis=1)
