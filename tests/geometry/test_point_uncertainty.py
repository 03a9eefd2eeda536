"""Per-point uncertainty: point_sigma_mm against the scatter of repeated virtual scans.

Rig: ``scaled_rig_model(0.25)`` (320x256 camera, 320x200 projector, 150 mm baseline), the plane
scene at 500 mm, fringes of the codec's default pitch. The codec's camera noise model is set to
the renderer's (read noise, conversion gain, 1-DN quantization), so ``uncertainty_px`` is the
decoder's honest prediction and ``point_sigma_mm`` carries it through the triangulation.

Each repeat renders the same frames with a fresh noise seed; the per-pixel sample standard
deviation of the point's distance from the camera (the point moves along its ray) over
``N_REPEATS`` repeats is compared with ``point_sigma_mm``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from lightscan._core.correspondence import Correspondence
from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.uncertainty import point_sensitivity_mm_per_px, point_sigma_mm
from lightscan.patterns.registry import codec_from_name
from lightscan.scan.folder import ScanFolder
from lightscan.scan.workflow import scan_virtual
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import make_scene

N_REPEATS = 20
#: Two-sided probability of the per-pixel band.
BAND_ALPHA = 0.01
#: The per-pixel sample std over N_REPEATS repeats of Gaussian noise lies in the chi band
#: sqrt(chi2_{n-1}(alpha/2, 1-alpha/2) / (n-1)) * sigma with probability 1 - alpha; the fraction of
#: pixels inside it must be within this much of 1 - alpha (the binomial spread over ~8e4 pixels
#: is ~4e-4; the rest allows for the few pixels at the image border the decoder treats differently).
BAND_FRACTION_SLACK = 0.01
#: RMS measured / RMS predicted over all pixels: the sampling error of the mean variance over
#: ~8e4 independent pixels is < 0.2 %; the decoder's noise model is a Gaussian approximation
#: (shot noise, quantization as 1/12 DN^2), good to a few percent: allow 10 %.
RMS_FACTOR = 1.10
#: The central-difference sensitivity against the closed form at the axes' crossing (the four
#: pixels around the axis are within 0.5 px of it, a relative change of ~1e-4; the grid table's
#: interpolation error is below 1e-3 of the depth derivative).
SENSITIVITY_RTOL = 2e-3
#: The same scene's noise decorrelates between neighbouring pixels (the renderer adds the noise
#: after the blur): measured correlation of neighbouring pixels' errors below this.
MAX_NEIGHBOUR_CORRELATION = 0.05


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.25)


def _repeats(model, codec_name: str, axes: str):
    settings = RenderSettings()
    renderer = Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, settings)
    codec = codec_from_name(
        codec_name,
        model.projector.size,
        axes=axes,
        read_noise_dn=settings.read_noise_dn,
        electrons_per_dn=settings.electrons_per_dn,
    )
    frames = codec.generate()
    ranges, sigma = [], None
    for k in range(N_REPEATS):
        rng = np.random.default_rng(1000 + k)
        corr = codec.decode(np.array([renderer.render(f, rng=rng) for f in frames]))
        pm = triangulate_fast(corr, model)
        ranges.append(np.where(pm.valid, np.linalg.norm(pm.points_mm, axis=-1), np.nan))
        if sigma is None:
            sigma = point_sigma_mm(corr, model)
    return np.array(ranges), sigma


@pytest.mark.parametrize(("codec_name", "axes"), [("phase", "u"), ("heterodyne", "uv")])
def test_sigma_matches_the_scatter_of_repeated_scans(model, codec_name, axes):
    ranges, sigma = _repeats(model, codec_name, axes)
    ok = np.isfinite(ranges).all(axis=0) & np.isfinite(sigma)
    assert ok.mean() > 0.9
    measured = np.std(ranges, axis=0, ddof=1)[ok]
    predicted = sigma[ok].astype(np.float64)
    rms_ratio = float(np.sqrt(np.mean(measured**2) / np.mean(predicted**2)))
    print(f"{codec_name} {axes}: RMS measured / predicted sigma = {rms_ratio:.3f} over {ok.sum()} px")
    assert 1 / RMS_FACTOR < rms_ratio < RMS_FACTOR
    dof = N_REPEATS - 1
    lo, hi = np.sqrt(stats.chi2.ppf([BAND_ALPHA / 2, 1 - BAND_ALPHA / 2], dof) / dof)
    inside = float(np.mean((measured > lo * predicted) & (measured < hi * predicted)))
    print(f"{codec_name} {axes}: {inside:.4f} of the pixels in the {1 - BAND_ALPHA:.0%} band [{lo:.2f}, {hi:.2f}]")
    assert inside > 1 - BAND_ALPHA - BAND_FRACTION_SLACK
    # neighbouring pixels' errors are uncorrelated (what the fits' covariance assumes)
    dev = np.where(ok, ranges[0] - np.nanmean(ranges, axis=0), 0.0)
    for a, b, m in (
        (dev[:, 1:], dev[:, :-1], ok[:, 1:] & ok[:, :-1]),
        (dev[1:], dev[:-1], ok[1:] & ok[:-1]),
    ):
        rho = np.sum(a[m] * b[m]) / np.sqrt(np.sum(a[m] ** 2) * np.sum(b[m] ** 2))
        assert abs(rho) < MAX_NEIGHBOUR_CORRELATION


@pytest.fixture(scope="module")
def exact(model):
    """The exact projector coordinates of the plane at 500 mm (a consistent u, v pair per pixel)."""
    truth = Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, RenderSettings()).truth
    valid = np.isfinite(truth.u_proj) & np.isfinite(truth.v_proj)
    return truth.u_proj, truth.v_proj, valid


def test_sensitivity_matches_the_rectified_pair_formula(model, exact):
    """At the axes' crossing (z = 500 mm on camera 0's axis): |dp/du| = (z^2 + b^2) / (f_p b).

    The projector sits at x = b looking at (0, 0, z0); the ray to (0, 0, z) makes the angle
    atan(b / z) with the camera axis, so du/dz = f_p b / (z^2 + b^2) at the crossing (the
    rectified pair's z^2 / (f b) with the toe-in's (1 + b^2 / z^2)).
    """
    u, _, valid = exact
    h, w = valid.shape
    s = point_sensitivity_mm_per_px(Correspondence(u, None, valid, model.projector.size), model, 0, "u")
    # camera 0's axis is at ((w - 1) / 2, (h - 1) / 2): average the four pixels around it
    centre = float(np.mean(s[h // 2 - 1 : h // 2 + 1, w // 2 - 1 : w // 2 + 1]))
    z, b = 500.0, 150.0
    predicted = (z**2 + b**2) / (model.projector.matrix[0, 0] * b)
    print(f"|dp/du| at the axes' crossing: {centre:.4f} mm/px, predicted {predicted:.4f}")
    assert centre == pytest.approx(predicted, rel=SENSITIVITY_RTOL)


def test_no_uncertainty_gives_nan_and_uv_combines(model, exact):
    u, v, valid = exact
    size = model.projector.size
    assert np.isnan(point_sigma_mm(Correspondence(u, None, valid, size), model)).all()
    unc = np.full(valid.shape, 0.1, np.float32)
    su = point_sensitivity_mm_per_px(Correspondence(u, v, valid, size), model, 0, "u")
    sv = point_sensitivity_mm_per_px(Correspondence(u, v, valid, size), model, 0, "v")
    sigma = point_sigma_mm(Correspondence(u, v, valid, size, uncertainty_px=unc), model)
    assert sigma.dtype == np.float32
    ok = np.isfinite(sigma)
    assert ok.mean() > 0.9
    assert np.allclose(sigma[ok], 0.1 * np.hypot(su[ok], sv[ok]), rtol=1e-5)
    # the inverse-variance combination: each coordinate's share is w_a s_a with w_a ~ 1 / s_a^2,
    # so sigma is that of the inverse-variance mean, never above the column's own
    alone = point_sigma_mm(Correspondence(u, None, valid, size, uncertainty_px=unc), model)
    su_alone = point_sensitivity_mm_per_px(Correspondence(u, None, valid, size), model, 0, "u")
    both = ok & np.isfinite(alone)
    assert np.all(sigma[both] <= alone[both] * (1 + 1e-5))
    assert np.allclose(alone[both], 0.1 * su_alone[both], rtol=1e-5)
    invalid = valid.copy()
    invalid[0, 0] = False
    masked = point_sigma_mm(Correspondence(u, None, invalid, size, uncertainty_px=unc), model)
    assert np.isnan(masked[0, 0]) and np.isfinite(masked[valid & invalid]).mean() > 0.9


def test_scan_folder_gets_sigma_and_uncertainty(tmp_path):
    summary = scan_virtual(tmp_path / "scan", scene="plane", codec="phase", rig_scale=0.125, rng=0)
    folder = ScanFolder.open(summary.folder)
    decoded = folder.read_maps("cam0/decoded")
    pm = folder.read_maps("cam0/pointmap")
    assert "uncertainty_px" in decoded
    assert pm["sigma_mm"].shape == pm["valid"].shape and pm["sigma_mm"].dtype == np.float32
    assert np.isfinite(pm["sigma_mm"][pm["valid"]]).all()
    assert np.isnan(pm["sigma_mm"][~pm["valid"]]).all()
    assert 0 < float(np.median(pm["sigma_mm"][pm["valid"]])) < 1.0
