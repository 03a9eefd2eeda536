"""Per-point uncertainty of triangulated points: the decoder's noise carried into millimetres.

A decoder states, per camera pixel, the standard deviation of its decoded projector coordinate
(``Correspondence.uncertainty_px``, projector px). The product path
(:func:`~lightscan.geometry.grid_triangulate.triangulate_fast`) keeps every point on its camera
ray, so the noise of the point is a displacement *along the ray*; its standard deviation is

    sigma_mm = uncertainty_px * sqrt(|dp/du_proj|**2 + |dp/dv_proj|**2)

with ``dp/da`` (mm per projector px) the sensitivity of the triangulated point to the
coordinate ``a`` (only the decoded ones count), found by central differences of
``triangulate_fast`` itself (``method="auto"``) with a step of :data:`SENSITIVITY_STEP_PX`.
For a one-coordinate correspondence this is the familiar ``sigma_z = z**2 / (f b) * sigma_d``
of a rectified pair, with the rig's real geometry and distortion. For ``u`` and ``v`` together
the product path combines the two depths by inverse-variance weights ``w_a ~ 1 / s_a**2``
(``s_a`` the single-coordinate sensitivity); differentiating the combined point gives
``dp/da = w_a s_a`` and so ``sigma = uncertainty_px * s_u s_v / sqrt(s_u**2 + s_v**2)``, the
variance of the inverse-variance mean. The two coordinates are taken as independent with the
same standard deviation (one ``uncertainty_px`` per pixel), as ``triangulate_fast`` does.

The camera pixel itself is taken as exact (the correspondence is measured at pixel centres).
What this does not contain: calibration error (common to all points, a bias), systematic
decoding errors (gamma ripple, blur across a depth edge) and any correlation between the
noise of neighbouring pixels.
"""

from __future__ import annotations

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.rig_model import RigModel

__all__ = ["SENSITIVITY_STEP_PX", "point_sigma_mm", "point_sensitivity_mm_per_px"]

#: Half-step of the central differences (projector px): small against the fringe pitch and the
#: grid tables' cell size, large against their rounding.
SENSITIVITY_STEP_PX = 0.25


def _shifted(corr: Correspondence, axis: str, delta: float) -> Correspondence:
    u = corr.u_proj if (axis != "u" or corr.u_proj is None) else np.asarray(corr.u_proj, np.float64) + delta
    v = corr.v_proj if (axis != "v" or corr.v_proj is None) else np.asarray(corr.v_proj, np.float64) + delta
    return Correspondence(u, v, corr.valid, corr.projector_size)


def point_sensitivity_mm_per_px(
    corr: Correspondence, rig: RigModel, camera_index: int = 0, axis: str = "u"
) -> np.ndarray:
    """``|dp / d a|`` (mm per projector px) of each triangulated point for the projector coordinate ``a``.

    Central differences of :func:`~lightscan.geometry.grid_triangulate.triangulate_fast`
    (``method="auto"``, the product path) with ``a`` moved by ``+-SENSITIVITY_STEP_PX``; where
    one side leaves the valid region the one-sided difference against the unshifted point is used.

    Parameters
    ----------
    corr : Correspondence
        The decoded coordinates of camera ``camera_index``.
    rig : RigModel
    camera_index : int
    axis : {"u", "v"}
        The coordinate to differentiate; it must be decoded.

    Returns
    -------
    (H, W) float64
        mm per projector px, NaN where the point is invalid or no difference exists.

    Raises
    ------
    InputError
        For an axis the correspondence does not decode, or a bad camera index.
    CalibrationError
        When ``corr`` does not fit the rig.
    """
    if axis not in corr.axes or axis not in ("u", "v"):
        raise InputError(f"axis: expected one of the decoded axes {list(corr.axes)}, got {axis!r}")
    h = SENSITIVITY_STEP_PX
    base = triangulate_fast(corr, rig, camera_index)
    plus = triangulate_fast(_shifted(corr, axis, +h), rig, camera_index)
    minus = triangulate_fast(_shifted(corr, axis, -h), rig, camera_index)
    both = plus.valid & minus.valid & base.valid
    out = np.full(corr.shape, np.nan)
    d = np.linalg.norm(plus.points_mm - minus.points_mm, axis=-1) / (2 * h)
    out[both] = d[both]
    for side in (plus, minus):
        one = side.valid & base.valid & ~both & np.isnan(out)
        d1 = np.linalg.norm(side.points_mm - base.points_mm, axis=-1) / h
        out[one] = d1[one]
    return out


def point_sigma_mm(corr: Correspondence, rig: RigModel, camera_index: int = 0) -> np.ndarray:
    """Standard deviation (mm) of each triangulated point along its camera ray.

    Parameters
    ----------
    corr : Correspondence
        Decoded coordinates of camera ``camera_index`` with ``uncertainty_px`` (projector px).
    rig : RigModel
        The calibration the points are triangulated with.
    camera_index : int

    Returns
    -------
    (H, W) float32
        ``uncertainty_px`` times the point's sensitivity (see the module docstring), mm; NaN
        where the point is invalid, where ``uncertainty_px`` is NaN, and everywhere when the
        correspondence has no ``uncertainty_px``.

    Raises
    ------
    InputError
        For a bad camera index or a non-Correspondence.
    CalibrationError
        When ``corr`` does not fit the rig.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan.sim.default_rig import scaled_rig_model
    >>> rig = scaled_rig_model(0.125)
    >>> h, w = rig.cameras[0].size.shape
    >>> u = np.full((h, w), rig.projector.size.width / 2)
    >>> corr = Correspondence(u, None, np.ones((h, w), bool), rig.projector.size,
    ...                       uncertainty_px=np.full((h, w), 0.05, np.float32))
    >>> sigma = point_sigma_mm(corr, rig)
    >>> bool(np.nanmedian(sigma) > 0), sigma.dtype
    (True, dtype('float32'))
    """
    if not isinstance(corr, Correspondence):
        raise InputError(f"corr: expected a Correspondence, got {type(corr).__name__}")
    if corr.uncertainty_px is None:
        return np.full(corr.shape, np.nan, np.float32)
    s2 = np.zeros(corr.shape)
    for axis in corr.axes:
        s = point_sensitivity_mm_per_px(corr, rig, camera_index, axis)
        s2 += s * s
    sigma = np.asarray(corr.uncertainty_px, np.float64) * np.sqrt(s2)
    return sigma.astype(np.float32)
