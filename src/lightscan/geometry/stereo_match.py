"""Camera-to-camera matching through decoded projector coordinates, and ray triangulation.

In stereo mode the projector only labels the surface: a camera-0 pixel and the place in
camera ``k`` that decoded the same projector coordinates ``(u_p, v_p)`` see the same surface
point, whatever the projector's pose and lens. :func:`match_projector_coordinates` finds
that place with sub-pixel accuracy for every camera-0 pixel:

1. a first guess: the centroid of the camera-``k`` pixels whose rounded coordinates equal the
   camera-0 pixel's (the projector-pixel cell);
2. a local affine model of camera ``k``'s decoded maps, ``u_p(x, y) ~ a_u + b_u . (x, y)`` and
   the same for ``v_p``, fitted by least squares over the valid pixels of a
   ``(2 window_px + 1)^2`` window around the guess;
3. the point where the model equals the camera-0 coordinates (a 2x2 solve), repeated with the
   window moved there until it stays (at most :data:`MATCH_ITERATIONS` times).

Matches whose window holds fewer than ``min_samples`` valid pixels, whose fit leaves an RMS
residual above ``max_fit_rms_px`` (a window across a depth edge), or whose solution leaves the
window are dropped. The fit also gives the matched position's sensitivity to the decoded
coordinates, ``d(x, y)/d(u_p, v_p)`` (the inverse of the 2x2 model), and the leverage of the
solution point (the variance of the fitted model there, per unit variance of one sample), which
:func:`triangulate_matches` uses to carry the decoders' ``uncertainty_px`` into millimetres.

Points are the least-squares intersection of the matched camera rays (the midpoint of the
common perpendicular for two cameras, :func:`~lightscan.geometry.triangulate.closest_point_rays`);
the residual is twice the RMS distance of the point from its rays (for two cameras: the
distance between the rays).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = [
    "DEFAULT_MAX_FIT_RMS_PX",
    "DEFAULT_MIN_SAMPLES",
    "DEFAULT_WINDOW_PX",
    "MATCH_ITERATIONS",
    "StereoMatch",
    "StereoPoints",
    "match_along_epipolar",
    "match_projector_coordinates",
    "triangulate_matches",
]

#: Half-size of the fit window (camera px): 7x7 pixels, about five projector pixels across on the default rig.
DEFAULT_WINDOW_PX = 3
#: Fewest valid window pixels for the affine fit (3 unknowns per coordinate, with margin).
DEFAULT_MIN_SAMPLES = 6
#: Largest RMS residual of the window's affine fit (projector px): a Gray code's staircase leaves
#: 1/sqrt(12) = 0.29 px; a window across a depth edge leaves far more.
DEFAULT_MAX_FIT_RMS_PX = 0.75
#: Window moves of the affine solve (it converges in one or two on smooth surfaces).
MATCH_ITERATIONS = 3
#: Rows of camera-0 queries solved at once (bounds the window arrays' memory).
_CHUNK = 65536
#: Half-step (camera px) of the finite differences of the triangulated point.
_STEP_PX = 0.5
_KEY_SCALE = 1 << 20


@dataclass(frozen=True)
class StereoMatch:
    """Where each camera-0 pixel's decoded projector coordinates lie in another camera.

    Attributes
    ----------
    uv : (H0, W0, 2) float64
        Sub-pixel ``(u, v)`` (column, row) in the other camera, NaN where not matched.
    valid : (H0, W0) bool
    jacobian : (H0, W0, 2, 2) float64
        ``d(u, v) / d(u_p, v_p)`` at the match (camera px per projector px), NaN where not matched.
    leverage : (H0, W0) float64
        Variance of the fitted projector coordinates at the match, per unit variance of one
        window sample (about ``1 / n`` for ``n`` samples), NaN where not matched.
    sample_sigma_px : (H0, W0) float64
        Mean decoder ``uncertainty_px`` of the window's samples in the other camera, NaN where
        not matched or not given.
    """

    uv: np.ndarray
    valid: np.ndarray
    jacobian: np.ndarray
    leverage: np.ndarray
    sample_sigma_px: np.ndarray

    @property
    def count(self) -> int:
        return int(self.valid.sum())


@dataclass(frozen=True)
class StereoPoints:
    """Triangulated stereo points per camera-0 pixel (world frame, mm).

    Attributes
    ----------
    points_mm : (H, W, 3) float64
        NaN where not valid.
    valid : (H, W) bool
    residual_mm : (H, W) float64
        Twice the RMS distance of the point from its camera rays (two cameras: the distance
        between the rays), NaN where not valid.
    sigma_mm : (H, W) float64 or None
        Predicted standard deviation of the point (root of the trace of its covariance, mm)
        from the decoders' ``uncertainty_px``; ``None`` when they give none.
    n_views : (H, W) int16
        Cameras whose rays meet at the point (0 where not valid).
    """

    points_mm: np.ndarray
    valid: np.ndarray
    residual_mm: np.ndarray
    sigma_mm: np.ndarray | None
    n_views: np.ndarray

    @property
    def count(self) -> int:
        return int(self.valid.sum())


def _coords(corr: Correspondence, name: str) -> tuple[np.ndarray, np.ndarray]:
    if corr.u_proj is None or corr.v_proj is None:
        raise InputError(
            f"{name}: stereo matching needs both projector coordinates (axes 'uv'), got axes {corr.axes!r}"
        )
    return np.asarray(corr.u_proj, np.float64), np.asarray(corr.v_proj, np.float64)


def _cell_keys(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.rint(u).astype(np.int64) * _KEY_SCALE + np.rint(v).astype(np.int64)


def _first_guess(
    u1: np.ndarray, v1: np.ndarray, valid1: np.ndarray, qu: np.ndarray, qv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid (x, y) of camera-1 pixels in each query's projector cell, and whether one exists."""
    rows, cols = np.nonzero(valid1)
    keys = _cell_keys(u1[rows, cols], v1[rows, cols])
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    cx = np.bincount(inverse, weights=cols, minlength=uniq.size) / counts
    cy = np.bincount(inverse, weights=rows, minlength=uniq.size) / counts
    qkeys = _cell_keys(qu, qv)
    pos = np.clip(np.searchsorted(uniq, qkeys), 0, max(uniq.size - 1, 0))
    found = uniq.size > 0
    hit = (uniq[pos] == qkeys) if found else np.zeros(qkeys.shape, bool)
    return np.where(hit, cx[pos] if found else 0.0, np.nan), np.where(hit, cy[pos] if found else 0.0, np.nan), hit


def _inverse3(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses (adjugate / determinant) and determinants of ``(N, 3, 3)`` matrices; NaN where singular."""
    c00 = m[:, 1, 1] * m[:, 2, 2] - m[:, 1, 2] * m[:, 2, 1]
    c01 = m[:, 1, 2] * m[:, 2, 0] - m[:, 1, 0] * m[:, 2, 2]
    c02 = m[:, 1, 0] * m[:, 2, 1] - m[:, 1, 1] * m[:, 2, 0]
    det = m[:, 0, 0] * c00 + m[:, 0, 1] * c01 + m[:, 0, 2] * c02
    adj = np.empty_like(m)
    adj[:, 0, 0] = c00
    adj[:, 1, 0] = c01
    adj[:, 2, 0] = c02
    adj[:, 0, 1] = m[:, 0, 2] * m[:, 2, 1] - m[:, 0, 1] * m[:, 2, 2]
    adj[:, 1, 1] = m[:, 0, 0] * m[:, 2, 2] - m[:, 0, 2] * m[:, 2, 0]
    adj[:, 2, 1] = m[:, 0, 1] * m[:, 2, 0] - m[:, 0, 0] * m[:, 2, 1]
    adj[:, 0, 2] = m[:, 0, 1] * m[:, 1, 2] - m[:, 0, 2] * m[:, 1, 1]
    adj[:, 1, 2] = m[:, 0, 2] * m[:, 1, 0] - m[:, 0, 0] * m[:, 1, 2]
    adj[:, 2, 2] = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return adj / det[:, None, None], det


def _affine_solve(
    maps: tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None],
    qu: np.ndarray,
    qv: np.ndarray | None,
    x: np.ndarray,
    y: np.ndarray,
    r: int,
    min_samples: int,
    max_fit_rms_px: float,
    line: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One affine step for queries at (x, y): new (x, y), ok, jacobian, leverage, sample sigma.

    With ``maps[1]`` (the second coordinate) ``None`` the second equation is the pixel-frame
    line ``line[:, 0] x + line[:, 1] y + line[:, 2] = 0`` (the epipolar line, linearized), and
    the jacobian's second column is zero.
    """
    u1, v1_map, valid1, sig1 = maps
    one_axis = v1_map is None or qv is None
    v1 = u1 if v1_map is None else v1_map
    h, w = valid1.shape
    cx = np.rint(x).astype(np.int64)
    cy = np.rint(y).astype(np.int64)
    d = np.arange(-r, r + 1)
    grid_y, grid_x = np.meshgrid(d, d, indexing="ij")
    xs = cx[:, None] + grid_x.ravel()[None, :]
    ys = cy[:, None] + grid_y.ravel()[None, :]
    dx, dy = grid_x.ravel().astype(np.float64), grid_y.ravel().astype(np.float64)
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    flat = np.clip(ys, 0, h - 1) * w + np.clip(xs, 0, w - 1)
    use = inside & valid1.ravel()[flat]
    wgt = use.astype(np.float64)
    su = np.where(use, u1.ravel()[flat], 0.0)
    sv = np.where(use, v1.ravel()[flat], 0.0)
    n = wgt.sum(axis=1)
    # Normal equations of [1, dx, dy] per query.
    a = np.stack([np.ones_like(dx), dx, dy], axis=-1)  # (S, 3)
    m = (wgt @ (a[:, :, None] * a[:, None, :]).reshape(-1, 9)).reshape(-1, 3, 3)
    bu = (wgt * su) @ a
    bv = (wgt * sv) @ a
    ok = n >= min_samples
    inv_m, det = _inverse3(m)
    ok &= np.abs(det) > 1e-9
    inv_m[~ok] = np.eye(3)
    cu = np.einsum("qij,qj->qi", inv_m, bu)
    cv = np.einsum("qij,qj->qi", inv_m, bv)
    res_u = su - cu @ a.T
    res_v = sv - cv @ a.T
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = res_u**2 if one_axis else res_u**2 + res_v**2
        rms = np.sqrt((wgt * sq).sum(axis=1) / np.maximum((1 if one_axis else 2) * n, 1))
    ok &= rms <= max_fit_rms_px
    if one_axis:
        assert line is not None
        second = line[:, :2]
        rhs2 = -(line[:, 0] * cx + line[:, 1] * cy + line[:, 2])
    else:
        assert qv is not None
        second = np.stack([cv[:, 1], cv[:, 2]], -1)
        rhs2 = qv - cv[:, 0]
    c = np.stack([np.stack([cu[:, 1], cu[:, 2]], -1), second], axis=-2)  # (Q, 2, 2)
    cdet = np.linalg.det(c)
    ok &= np.abs(cdet) > 1e-6
    c_safe = np.where(ok[:, None, None], c, np.eye(2))
    inv_c = np.linalg.inv(c_safe)
    rhs = np.stack([qu - cu[:, 0], rhs2], axis=-1)
    e = np.einsum("qij,qj->qi", inv_c, rhs)
    jac = inv_c.copy()
    if one_axis:
        jac[:, :, 1] = 0.0  # no second projector coordinate: the line is exact
    ok &= np.all(np.abs(e) <= r, axis=-1)
    av = np.stack([np.ones_like(e[:, 0]), e[:, 0], e[:, 1]], axis=-1)
    leverage = np.einsum("qi,qij,qj->q", av, inv_m, av)
    if sig1 is not None:
        ss = np.where(use, sig1.ravel()[flat], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            sample_sigma = (wgt * ss).sum(axis=1) / n
    else:
        sample_sigma = np.full(n.shape, np.nan)
    return cx + e[:, 0], cy + e[:, 1], ok, jac, leverage, sample_sigma


def match_projector_coordinates(
    reference: Correspondence,
    other: Correspondence,
    *,
    window_px: int = DEFAULT_WINDOW_PX,
    min_samples: int = DEFAULT_MIN_SAMPLES,
    max_fit_rms_px: float = DEFAULT_MAX_FIT_RMS_PX,
) -> StereoMatch:
    """For every valid reference pixel, the sub-pixel place in ``other`` with the same projector coordinates.

    Parameters
    ----------
    reference, other : Correspondence
        Decoded coordinates (both axes) of camera 0 and of another camera, for the same
        projector; their image sizes may differ.
    window_px : int
        Half-size of the affine fit window (camera px, >= 1).
    min_samples : int
        Fewest valid pixels in the window (>= 3).
    max_fit_rms_px : float
        Largest RMS residual of the affine fit (projector px, > 0).

    Returns
    -------
    StereoMatch
        In the reference camera's pixel grid.

    Raises
    ------
    InputError
        A correspondence without both axes, different projector sizes, bad parameters.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan._core.types import ImageSize
    >>> v, u = np.mgrid[0:20, 0:30].astype(float)
    >>> ref = Correspondence(u, v, np.ones((20, 30), bool), ImageSize(64, 64))
    >>> shifted = Correspondence(u + 2.0, v, np.ones((20, 30), bool), ImageSize(64, 64))
    >>> m = match_projector_coordinates(ref, shifted)
    >>> m.uv[10, 10].round(6).tolist()  # projector column 10 is at column 8 in the other camera
    [8.0, 10.0]
    """
    u0, v0 = _coords(reference, "reference")
    u1, v1 = _coords(other, "other")
    if reference.projector_size != other.projector_size:
        raise InputError(
            f"other: expected the projector size of the reference ({reference.projector_size}), "
            f"got {other.projector_size}"
        )
    _check_match_params(window_px, min_samples, max_fit_rms_px)
    valid0 = reference.valid & np.isfinite(u0) & np.isfinite(v0)
    valid1 = other.valid & np.isfinite(u1) & np.isfinite(v1)
    sig1 = None if other.uncertainty_px is None else np.asarray(other.uncertainty_px, np.float64)
    maps = (u1, v1, valid1, sig1)
    shape = reference.shape
    out_uv = np.full((*shape, 2), np.nan)
    out_valid = np.zeros(shape, bool)
    out_jac = np.full((*shape, 2, 2), np.nan)
    out_lev = np.full(shape, np.nan)
    out_sig = np.full(shape, np.nan)
    rows, cols = np.nonzero(valid0)
    if rows.size == 0 or not valid1.any():
        return StereoMatch(out_uv, out_valid, out_jac, out_lev, out_sig)
    pairs = np.stack([u0[rows, cols], v0[rows, cols]], axis=-1)
    uniq, inverse = np.unique(pairs, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    q_uv = np.full((uniq.shape[0], 2), np.nan)
    q_ok = np.zeros(uniq.shape[0], bool)
    q_jac = np.full((uniq.shape[0], 2, 2), np.nan)
    q_lev = np.full(uniq.shape[0], np.nan)
    q_sig = np.full(uniq.shape[0], np.nan)
    for start in range(0, uniq.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        qu, qv = uniq[sl, 0], uniq[sl, 1]
        x, y, alive = _first_guess(u1, v1, valid1, qu, qv)
        idx = np.nonzero(alive)[0]
        x, y = x[idx], y[idx]
        ok = np.zeros(idx.size, bool)
        jac = np.full((idx.size, 2, 2), np.nan)
        lev = np.full(idx.size, np.nan)
        sig = np.full(idx.size, np.nan)
        for _ in range(MATCH_ITERATIONS):
            nx, ny, ok, jac, lev, sig = _affine_solve(
                maps, qu[idx], qv[idx], x, y, int(window_px), int(min_samples), float(max_fit_rms_px)
            )
            settled = (np.rint(nx) == np.rint(x)) & (np.rint(ny) == np.rint(y))
            x, y = np.where(ok, nx, x), np.where(ok, ny, y)
            if np.all(settled | ~ok):
                break
        h1, w1 = other.shape
        ok &= (x >= -0.5) & (x <= w1 - 0.5) & (y >= -0.5) & (y <= h1 - 0.5)
        full = np.arange(start, min(start + _CHUNK, uniq.shape[0]))[idx]
        q_uv[full] = np.stack([x, y], axis=-1)
        q_ok[full] = ok
        q_jac[full] = jac
        q_lev[full] = lev
        q_sig[full] = sig
    good = q_ok[inverse]
    r, c = rows[good], cols[good]
    g = inverse[good]
    out_uv[r, c] = q_uv[g]
    out_valid[r, c] = True
    out_jac[r, c] = q_jac[g]
    out_lev[r, c] = q_lev[g]
    out_sig[r, c] = q_sig[g]
    return StereoMatch(out_uv, out_valid, out_jac, out_lev, out_sig)


def _coordinate(corr: Correspondence, axis: str | None, name: str) -> tuple[str, np.ndarray]:
    if axis is None:
        axis = "u" if corr.u_proj is not None else "v"
    if axis not in ("u", "v"):
        raise InputError(f"axis: expected 'u' or 'v', got {axis!r}")
    values = corr.u_proj if axis == "u" else corr.v_proj
    if values is None:
        raise InputError(f"{name}: expected the projector coordinate {axis!r} decoded, got axes {corr.axes!r}")
    return axis, np.asarray(values, np.float64)


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def _pixel_lines(camera: CameraModel, lines_n: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The normalized-plane lines ``(N, 3)`` as pixel-frame lines, linearized at the points ``uv`` ``(N, 2)``."""
    normal = lines_n[:, :2]
    nn2 = np.sum(normal**2, axis=-1)
    q = camera.pixel_to_normalized(uv)
    off = (np.sum(normal * q, axis=-1) + lines_n[:, 2]) / nn2
    foot = q - off[:, None] * normal
    direction = np.stack([-normal[:, 1], normal[:, 0]], axis=-1) / np.sqrt(nn2)[:, None]
    p1 = camera.normalized_to_pixel(foot)
    p2 = camera.normalized_to_pixel(foot + 1e-4 * direction)
    d = p2 - p1
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    n_pix = np.stack([-d[:, 1], d[:, 0]], axis=-1)
    return np.concatenate([n_pix, -np.sum(n_pix * p1, axis=-1, keepdims=True)], axis=-1)


def _plane_angle_px(rays: np.ndarray, baseline: np.ndarray, scale_px: float) -> np.ndarray:
    """The epipolar plane of each ray ``(N, 3)`` (reference frame) as an angle about the baseline, in px units."""
    b = baseline / np.linalg.norm(baseline)
    e1 = np.cross(b, [0.0, 0.0, 1.0] if abs(b[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(b, e1)
    n = np.cross(b, rays)
    return np.arctan2(n @ e2, n @ e1) * scale_px


@dataclass(frozen=True)
class _BandTable:
    """Centroids of the other camera's pixels per (epipolar band, rounded coordinate) key."""

    keys: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    baseline: np.ndarray
    scale_px: float


def _band_table(
    cameras: tuple[CameraModel, CameraModel], other_from_reference: Pose, c1: np.ndarray, valid1: np.ndarray
) -> _BandTable:
    cam0, cam1 = cameras
    reference_from_other = other_from_reference.inverse()
    baseline = reference_from_other.translation_mm  # the other camera's centre, reference frame
    scale = max(cam0.fx, cam0.fy)
    rows1, cols1 = np.nonzero(valid1)
    rays1 = cam1.pixel_rays(np.stack([cols1, rows1], axis=-1).astype(np.float64)) @ reference_from_other.rotation.T
    band1 = np.rint(_plane_angle_px(rays1, baseline, scale)).astype(np.int64)
    keys = band1 * _KEY_SCALE + np.rint(c1[rows1, cols1]).astype(np.int64)
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    cx = np.bincount(inverse, weights=cols1, minlength=uniq.size) / counts
    cy = np.bincount(inverse, weights=rows1, minlength=uniq.size) / counts
    return _BandTable(uniq, cx, cy, baseline, scale)


def _epipolar_guess(
    camera0: CameraModel, table: _BandTable, uv0: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A first guess per reference pixel: the centroid of the other camera's pixels in the same epipolar band
    (one pixel wide) whose rounded coordinate equals the query's (the neighbouring bands when it has none)."""
    uniq, cx, cy = table.keys, table.cx, table.cy
    band0 = _plane_angle_px(camera0.pixel_rays(uv0), table.baseline, table.scale_px)
    x = np.full(q.shape, np.nan)
    y = np.full(q.shape, np.nan)
    found = np.zeros(q.shape, bool)
    code = np.rint(q).astype(np.int64)
    nearest = np.rint(band0).astype(np.int64)
    side = np.where(band0 >= nearest, 1, -1)
    for offset in (0, side, -side):
        qkeys = (nearest + offset) * _KEY_SCALE + code
        pos = np.clip(np.searchsorted(uniq, qkeys), 0, uniq.size - 1)
        hit = ~found & (uniq[pos] == qkeys)
        x[hit], y[hit] = cx[pos[hit]], cy[pos[hit]]
        found |= hit
    return x, y, found


def match_along_epipolar(
    reference: Correspondence,
    other: Correspondence,
    cameras: tuple[CameraModel, CameraModel],
    other_from_reference: Pose,
    *,
    axis: str | None = None,
    window_px: int = DEFAULT_WINDOW_PX,
    min_samples: int = DEFAULT_MIN_SAMPLES,
    max_fit_rms_px: float = DEFAULT_MAX_FIT_RMS_PX,
) -> StereoMatch:
    """One decoded projector coordinate plus the epipolar line: the match for every valid reference pixel.

    The place in ``other`` lies on the epipolar line of the reference pixel (from the two
    cameras' calibration) where ``other``'s decoded coordinate equals the reference's: a first
    guess from the other camera's pixels in the same one-pixel epipolar band with the same rounded
    coordinate, then the window's affine model of the
    coordinate intersected with the line (linearized through the lens distortion), repeated
    with the window moved. The match lies on the line, so the two rays meet: the residual of
    the triangulated points says nothing in this mode.

    Parameters
    ----------
    reference, other : Correspondence
        Camera 0's and the other camera's decoded coordinates (at least ``axis``).
    cameras : (CameraModel, CameraModel)
        The reference and the other camera.
    other_from_reference : Pose
        ``X_other = R @ X_reference + t`` (mm).
    axis : {"u", "v"}, optional
        The projector coordinate to match (default ``"u"`` when decoded, else ``"v"``); the
        epipolar lines should cross its stripes (``"u"`` for cameras side by side).
    window_px, min_samples, max_fit_rms_px
        As for :func:`match_projector_coordinates` (the RMS is of the one coordinate).

    Returns
    -------
    StereoMatch
        ``jacobian[..., :, 1]`` is zero (no second coordinate).

    Raises
    ------
    InputError
        A correspondence without ``axis``, different projector sizes, bad parameters, or
        cameras whose centres coincide.
    """
    axis, c0 = _coordinate(reference, axis, "reference")
    _, c1 = _coordinate(other, axis, "other")
    if reference.projector_size != other.projector_size:
        raise InputError(
            f"other: expected the projector size of the reference ({reference.projector_size}), "
            f"got {other.projector_size}"
        )
    _check_match_params(window_px, min_samples, max_fit_rms_px)
    cam0, cam1 = cameras
    t = other_from_reference.translation_mm
    if not np.linalg.norm(t) > 0:
        raise InputError("other_from_reference: the two camera centres coincide; there is no epipolar geometry")
    essential = _skew(t) @ other_from_reference.rotation
    valid0 = reference.valid & np.isfinite(c0)
    valid1 = other.valid & np.isfinite(c1)
    sig1 = None if other.uncertainty_px is None else np.asarray(other.uncertainty_px, np.float64)
    shape = reference.shape
    out = StereoMatch(
        np.full((*shape, 2), np.nan),
        np.zeros(shape, bool),
        np.full((*shape, 2, 2), np.nan),
        np.full(shape, np.nan),
        np.full(shape, np.nan),
    )
    rows, cols = np.nonzero(valid0)
    if rows.size == 0 or not valid1.any():
        return out
    h1, w1 = other.shape
    table = _band_table(cameras, other_from_reference, c1, valid1)
    for start in range(0, rows.size, _CHUNK):
        r, c = rows[start : start + _CHUNK], cols[start : start + _CHUNK]
        q = c0[r, c]
        uv0 = np.stack([c, r], axis=-1).astype(np.float64)
        xn = cam0.pixel_to_normalized(uv0)
        lines_n = np.concatenate([xn, np.ones((xn.shape[0], 1))], axis=-1) @ essential.T
        x, y, found = _epipolar_guess(cam0, table, uv0, q)
        idx = np.nonzero(found)[0]
        x, y, q, lines_n = x[idx], y[idx], q[idx], lines_n[idx]
        ok = np.zeros(idx.size, bool)
        jac = np.full((idx.size, 2, 2), np.nan)
        lev = np.full(idx.size, np.nan)
        sig = np.full(idx.size, np.nan)
        for _ in range(MATCH_ITERATIONS):
            line = _pixel_lines(cam1, lines_n, np.stack([x, y], axis=-1))
            nx, ny, ok, jac, lev, sig = _affine_solve(
                (c1, None, valid1, sig1),
                q,
                None,
                x,
                y,
                int(window_px),
                int(min_samples),
                float(max_fit_rms_px),
                line=line,
            )
            settled = (np.rint(nx) == np.rint(x)) & (np.rint(ny) == np.rint(y))
            x, y = np.where(ok, nx, x), np.where(ok, ny, y)
            if np.all(settled | ~ok):
                break
        ok &= (x >= -0.5) & (x <= w1 - 0.5) & (y >= -0.5) & (y <= h1 - 0.5)
        rr, cc = r[idx][ok], c[idx][ok]
        out.uv[rr, cc] = np.stack([x, y], axis=-1)[ok]
        out.valid[rr, cc] = True
        out.jacobian[rr, cc] = jac[ok]
        out.leverage[rr, cc] = lev[ok]
        out.sample_sigma_px[rr, cc] = sig[ok]
    return out


def _check_match_params(window_px: object, min_samples: object, max_fit_rms_px: object) -> None:
    if isinstance(window_px, bool) or not isinstance(window_px, (int, np.integer)) or window_px < 1:
        raise InputError(f"window_px: expected an integer >= 1 (camera px), got {window_px!r}")
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) or min_samples < 3:
        raise InputError(f"min_samples: expected an integer >= 3, got {min_samples!r}")
    if not (isinstance(max_fit_rms_px, (int, float, np.floating)) and max_fit_rms_px > 0):
        raise InputError(f"max_fit_rms_px: expected a number > 0 (projector px), got {max_fit_rms_px!r}")


def _world_rays(camera: CameraModel, cam_from_world: Pose, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unit directions (world frame) of the rays through pixels ``uv`` ``(N, 2)``."""
    world_from_cam = cam_from_world.inverse()
    dirs = camera.pixel_rays(uv) @ world_from_cam.rotation.T
    origins = np.broadcast_to(world_from_cam.translation_mm, dirs.shape)
    return origins, dirs


def _intersect(
    origins: Sequence[np.ndarray], dirs: Sequence[np.ndarray], weights: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intersection of K rays per point (K arrays of ``(N, 3)``, weights 0 or 1 ``(N,)``).

    Returns the points and twice the RMS distance of each point from its rays of weight 1.
    """
    a = np.zeros((origins[0].shape[0], 3, 3))
    b = np.zeros((origins[0].shape[0], 3))
    eye = np.eye(3)
    for o, d, w in zip(origins, dirs, weights, strict=True):
        # (I - d d^T) w, and its product with the origin without forming it twice.
        a += (eye - d[:, :, None] * d[:, None, :]) * w[:, None, None]
        b += (o - np.sum(d * o, axis=-1, keepdims=True) * d) * w[:, None]
    inv_a, det = _inverse3(a)
    x = np.einsum("nij,nj->ni", inv_a, b)
    x[~(np.abs(det) > 1e-12)] = np.nan
    dist2 = np.zeros(b.shape[0])
    n = np.zeros(b.shape[0])
    for o, d, w in zip(origins, dirs, weights, strict=True):
        rel = x - o
        perp = rel - np.sum(rel * d, axis=-1, keepdims=True) * d
        dist2 += w * np.sum(perp**2, axis=-1)
        n += w
    return x, 2.0 * np.sqrt(dist2 / np.maximum(n, 1))


def triangulate_matches(
    reference: Correspondence,
    matches: Sequence[StereoMatch],
    cameras: Sequence[CameraModel],
    cams_from_world: Sequence[Pose],
) -> StereoPoints:
    """Intersect camera 0's pixel rays with the matched rays of the other cameras.

    Parameters
    ----------
    reference : Correspondence
        Camera 0's decoded coordinates (its ``uncertainty_px`` feeds ``sigma_mm``).
    matches : sequence of StereoMatch
        One per other camera (``matches[k - 1]`` is camera ``k``), from
        :func:`match_projector_coordinates`.
    cameras, cams_from_world : sequences
        All cameras (camera 0 first) and their ``cam_from_world`` poses.

    Returns
    -------
    StereoPoints
        A point wherever camera 0 and at least one other camera matched.

    Notes
    -----
    ``sigma_mm`` is first-order propagation: camera 0's decoded coordinates carry
    ``uncertainty_px`` per axis (independent), which moves every match by its ``jacobian``;
    each match's own window fit adds ``leverage * sample_sigma_px**2`` per axis. The point's
    sensitivity to each match position is found by central differences of the intersection
    (half-step 0.5 px); camera 0's pixel centre is exact.

    Raises
    ------
    InputError, ShapeError
        Mismatched counts or shapes.
    """
    n_other = len(matches)
    if n_other < 1 or len(cameras) != n_other + 1 or len(cams_from_world) != n_other + 1:
        raise InputError(
            f"matches: expected one match per camera after camera 0 ({len(cameras) - 1} cameras, "
            f"{len(cams_from_world)} poses), got {n_other}"
        )
    shape = reference.shape
    if (cameras[0].size.height, cameras[0].size.width) != shape:
        raise ShapeError(f"reference: expected camera 0's image shape {cameras[0].size.shape}, got {shape}")
    for k, m in enumerate(matches, start=1):
        if m.valid.shape != shape:
            raise ShapeError(f"matches[{k - 1}]: expected shape {shape}, got {m.valid.shape}")
    n_views = 1 + np.sum([m.valid for m in matches], axis=0).astype(np.int16)
    valid = n_views >= 2
    rows, cols = np.nonzero(valid)
    uv0 = np.stack([cols, rows], axis=-1).astype(np.float64)
    o0, d0 = _world_rays(cameras[0], cams_from_world[0], uv0)
    used = [m.valid[rows, cols] for m in matches]
    uvk = [np.where(u[:, None], m.uv[rows, cols], uv0) for m, u in zip(matches, used, strict=True)]

    def solve(uv_list: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        origins, dirs, weights = [o0], [d0], [np.ones(rows.size)]
        for k, (uv, u) in enumerate(zip(uv_list, used, strict=True), start=1):
            o, d = _world_rays(cameras[k], cams_from_world[k], uv)
            origins.append(o)
            dirs.append(d)
            weights.append(u.astype(np.float64))  # a camera without a match for a point has no ray
        return _intersect(origins, dirs, weights)

    pts, res = solve(uvk)
    sigma = None
    sig0 = reference.uncertainty_px
    if sig0 is not None:
        s0 = np.asarray(sig0, np.float64)[rows, cols]
        total = np.zeros((rows.size, 3, 2))  # dX / d(u_p, v_p) of camera 0's coordinates
        own = np.zeros(rows.size)  # variance (mm^2) from the other cameras' window fits
        for k, m in enumerate(matches):
            sens = np.zeros((rows.size, 3, 2))  # dX / d(x_k, y_k)
            for axis in (0, 1):
                step = np.zeros(2)
                step[axis] = _STEP_PX
                plus = [uv + step if j == k else uv for j, uv in enumerate(uvk)]
                minus = [uv - step if j == k else uv for j, uv in enumerate(uvk)]
                sens[:, :, axis] = (solve(plus)[0] - solve(minus)[0]) / (2 * _STEP_PX)
            jac = np.nan_to_num(m.jacobian[rows, cols])
            g = np.einsum("nij,njk->nik", sens, jac)
            g = np.where(used[k][:, None, None], g, 0.0)
            total += g
            own_k = np.nan_to_num(m.leverage[rows, cols] * m.sample_sigma_px[rows, cols] ** 2)
            own += np.where(used[k], own_k * np.sum(g**2, axis=(1, 2)), 0.0)
        var = s0**2 * np.sum(total**2, axis=(1, 2)) + own
        sigma = np.full(shape, np.nan)
        sigma[rows, cols] = np.sqrt(var)
    points = np.full((*shape, 3), np.nan)
    points[rows, cols] = pts
    residual = np.full(shape, np.nan)
    residual[rows, cols] = res
    finite = np.all(np.isfinite(pts), axis=-1)
    valid[rows[~finite], cols[~finite]] = False
    n_views = np.where(valid, n_views, 0).astype(np.int16)
    return StereoPoints(points, valid, residual, sigma, n_views)
