"""Row integration with anchors, its NumPy reference, and Frankot-Chellappa."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.photometric.integrate import border_anchors, frankot_chellappa, integrate_rows, integrate_rows_numpy

#: float32 accumulation over a few hundred pixels of mm-sized steps.
FLOAT32_MM = 1e-3


def _trapezoid(w: int, pixel_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A 10 mm high trapezoid profile and its forward-difference slopes (step j -> j + 1)."""
    x = np.arange(w) * pixel_mm
    z = np.clip(np.minimum(x - 40, 160 - x) * 0.5, 0, 10)
    p = np.zeros(w)
    p[:-1] = np.diff(z) / pixel_mm
    return z, p


def test_exact_slopes_give_the_profile_back() -> None:
    w, px = 200, 1.0
    z, p = _trapezoid(w, px)
    slope = np.tile(p, (5, 1))
    out = integrate_rows(slope, px, border_anchors(slope.shape, 10))
    np.testing.assert_allclose(out, np.tile(z, (5, 1)), atol=FLOAT32_MM)


def test_constant_slope_bias_is_removed_by_two_sided_anchors() -> None:
    """A bias b in every slope tilts a one-sided sum by b * W; the anchored fit removes it."""
    w, px, bias = 400, 0.5, 0.01
    z, p = _trapezoid(w, px)
    slope = np.tile(p + bias, (3, 1))
    out = integrate_rows(slope, px, border_anchors(slope.shape, 20))
    one_sided = np.concatenate([[0.0], np.cumsum((p + bias)[:-1] * px)])
    assert abs(one_sided[-1] - z[-1]) == pytest.approx(bias * px * (w - 1), rel=1e-6)
    # the bias's line is removed exactly; only the profile's own asymmetry about the anchors is left
    np.testing.assert_allclose(out[0], z, atol=FLOAT32_MM)


def test_kernel_matches_numpy_reference() -> None:
    rng = np.random.default_rng(3)
    slope = rng.normal(0, 0.05, (40, 120)).astype(np.float32)
    anchors = border_anchors(slope.shape, 6)
    anchors[5, :6] = False  # one row anchored on one side only (offset only)
    anchors[7] = False  # one row without anchors (first pixel at 0)
    fast = integrate_rows(slope, 0.3, anchors)
    ref = integrate_rows_numpy(slope, 0.3, anchors)
    np.testing.assert_allclose(fast, ref, atol=FLOAT32_MM)
    assert fast[7, 0] == 0.0


def test_frankot_chellappa_recovers_a_periodic_surface() -> None:
    h, w, px = 64, 96, 0.5
    v, u = np.mgrid[0:h, 0:w]
    z = 3.0 * np.sin(2 * np.pi * u / w) * np.cos(2 * np.pi * 2 * v / h)
    p = np.gradient(z, px, axis=1)
    q = np.gradient(z, px, axis=0)
    out = frankot_chellappa(p, q, px)
    # central differences attenuate a sine of k cycles over n px by sinc: 1 - (2 pi k / n)^2 / 6
    attenuation = (2 * np.pi * 2 / h) ** 2 / 6
    assert np.abs(out - (z - z.mean())).max() < 3.0 * attenuation * 2


def test_errors() -> None:
    with pytest.raises(ShapeError, match="anchors"):
        integrate_rows(np.zeros((3, 4)), 1.0, np.zeros((3, 5), bool))
    with pytest.raises(InputError, match="anchors"):
        integrate_rows(np.zeros((3, 4)), 1.0, np.zeros((3, 4), np.uint8))
    with pytest.raises(InputError, match="pixel_mm"):
        integrate_rows(np.zeros((3, 4)), 0.0, np.zeros((3, 4), bool))
    with pytest.raises(InputError, match="border_px"):
        border_anchors((3, 4), 3)
    with pytest.raises(ShapeError):
        frankot_chellappa(np.zeros((3, 4)), np.zeros((4, 3)), 1.0)
