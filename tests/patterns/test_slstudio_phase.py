"""SLStudio's further phase codecs: layouts, decoding, and the plane at the noise limit on the virtual rig.

Rig: ``scaled_rig_model(0.5)`` (640x512 camera, 640x400 projector, plane at 500 mm), read
noise 1 DN, full well 10 000 e- (shot noise), camera blur 0.5 px.

Noise limit per codec (derived in each codec's docstring, evaluated per pixel by the
decoder as ``uncertainty_px`` from the noise model ``sigma_I**2 = read**2 + I / gain + 1/12``):

- 2+1: ``sigma_phi**2 = (sigma_0**2 sin**2 + sigma_1**2 cos**2 + sigma_2**2 (cos - sin)**2) / B**2``
  (on average ``2 sigma**2 / B**2``), ``sigma_u = W / (2 pi) sigma_phi``;
- fast ratio: ``sigma_u = (W - 1) / G sqrt(sigma_2**2 + r**2 sigma_1**2 + (1 - r)**2 sigma_0**2)``,
  plus the ramp's 8-bit levels, ``(W - 1) / 255 / sqrt(12)`` px RMS, in quadrature;
- micro: ``sigma_u = p_0 / (2 pi) sqrt(2/3) sigma_I / B`` (the 3-step frames carry the phase);
- modulated: ``sigma_u = p / (2 pi) sqrt(2/3) sigma_M / B_M``, ``sigma_M = sqrt(2/3) sigma_I``;
- descatter (static carrier): ``sigma_u = p / (2 pi) sqrt(2/3) sigma_I / B``.

The depth error is ``|dz/du| sigma_u`` with ``dz/du`` from triangulating the true
coordinate +- 0.5 px; the plane faces the camera, so the residual of a fitted plane is
that depth error. The plane RMS must lie within 1.5x of that limit (and above half of it:
the derivation must describe what is measured, not only bound it).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError
from lightscan._core.types import ImageSize
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns import codec_from_dict, codec_from_name
from lightscan.patterns.slstudio_phase import (
    MICRO_PITCHES_PX,
    SLSTUDIO_CODECS,
    SLStudioDescatterParams,
    SLStudioMicroParams,
    SLStudioModulatedParams,
)
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import make_scene

#: The issue's bound: plane RMS within 1.5x of the codec's own noise limit.
NOISE_FACTOR = 1.5
#: ... and the limit must describe the measurement: at least half of it.
LOWER_FACTOR = 0.5
#: Outliers removed before the plane residuals (a few pixels at the view's edges).
OUTLIER_FRACTION = 0.003
#: Lit pixels a codec must keep valid on the plane.
MIN_COVERAGE = 0.95
#: The static carrier's zeros: rows where |cos(2 pi v / 200)| B falls below the modulation floor are masked
#: (measured 0.949 of the lit pixels).
MIN_COVERAGE_STATIC_CARRIER = 0.9
SETTINGS = RenderSettings(read_noise_dn=1.0, full_well_electrons=10_000.0, blur_sigma_px=0.5, bit_depth=8)
#: SLStudio's default projector (the frames' formulas below are checked at this size).
SLSTUDIO_SIZE = ImageSize(1824, 1140)
SMALL = ImageSize(160, 96)


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.5)


@pytest.fixture(scope="module")
def renderer(model) -> Renderer:
    return Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, SETTINGS)


def _noise_params() -> dict:
    return {"read_noise_dn": SETTINGS.read_noise_dn, "electrons_per_dn": SETTINGS.electrons_per_dn}


def _levels(light: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(255.0 * light), 0, 255)


# --- layouts ----------------------------------------------------------------------------------------------------------


def test_frame_layouts_follow_slstudio() -> None:
    w, h = SLSTUDIO_SIZE.width, SLSTUDIO_SIZE.height
    u = np.arange(w, dtype=float)
    v = np.arange(h, dtype=float)

    def cos_line(x, pitch, shift):
        return 0.5 * (1 + np.cos(2 * np.pi * x / pitch - shift))

    f = codec_from_name("slstudio_2p1", SLSTUDIO_SIZE).generate()
    assert f.shape == (3, h, w)
    np.testing.assert_array_equal(f[0, 7], _levels(cos_line(u, w, 0.0)))
    np.testing.assert_array_equal(f[1, 7], _levels(cos_line(u, w, np.pi / 2)))
    assert (f[2] == 128).all()

    f = codec_from_name("slstudio_fast_ratio", SLSTUDIO_SIZE).generate()
    assert (f[0] == 128).all() and (f[1] == 255).all()
    np.testing.assert_array_equal(f[2, 3], _levels(u / (w - 1)))

    codec = codec_from_name("slstudio_micro", SLSTUDIO_SIZE)
    f = codec.generate()
    assert f.shape[0] == 12 and codec.params.pitches_px == MICRO_PITCHES_PX
    for k in range(3):
        np.testing.assert_array_equal(f[k, 0], _levels(cos_line(u, 75.02, -2 * np.pi * k / 3)))
    for j in range(1, 10):
        np.testing.assert_array_equal(f[2 + j, 0], _levels(cos_line(u, MICRO_PITCHES_PX[j], np.pi * (j % 2))))

    f = codec_from_name("slstudio_modulated", SLSTUDIO_SIZE).generate()
    for x in range(3):
        for y in range(3):
            ideal = cos_line(v, h / 16, 2 * np.pi * y / 3)[:, None] * cos_line(u, w / 8, 2 * np.pi * x / 3)[None, :]
            np.testing.assert_array_equal(f[3 * x + y, ::50], _levels(ideal)[::50])
    for k in range(3):
        np.testing.assert_array_equal(f[9 + k, 0], _levels(cos_line(u, w, 2 * np.pi * k / 3)))

    f = codec_from_name("slstudio_descatter", SLSTUDIO_SIZE).generate()
    for k in range(3):
        d = 2 * np.pi * k / 3
        ideal = 0.5 + 0.5 * np.cos(2 * np.pi * u / (w / 16) - d)[None, :] * np.cos(2 * np.pi * v / 200 - d)[:, None]
        np.testing.assert_array_equal(f[k, ::50], _levels(ideal)[::50])
        np.testing.assert_array_equal(f[3 + k, 0], _levels(cos_line(u, w, d)))


def test_labels() -> None:
    labels = {name: codec_from_name(name, SMALL).frame_labels() for name in SLSTUDIO_CODECS}
    assert labels["slstudio_2p1"] == ("u fringe 0", "u fringe 90", "flat")
    assert labels["slstudio_fast_ratio"] == ("half", "white", "u ramp")
    assert labels["slstudio_micro"][:4] == ("u f0 step 0", "u f0 step 1", "u f0 step 2", "u f1")
    assert labels["slstudio_modulated"][3] == "u step 1 carrier 0" and labels["slstudio_modulated"][9] == "u cue step 0"
    assert labels["slstudio_descatter"] == tuple(f"u step {k}" for k in range(3)) + tuple(
        f"u cue step {k}" for k in range(3)
    )
    assert codec_from_name("slstudio_fast_ratio", SMALL).white_index == 1


def test_slstudio_descatter_layout_decodes_the_sheared_coordinate() -> None:
    """SLStudio's stepped carrier puts the row phase into the fringe phase: u + p v / R, as SLStudio reports it."""
    codec = codec_from_name("slstudio_descatter", SMALL, saturation_dn=256)
    corr = codec.decode(codec.generate())
    pitch = SMALL.width / 16
    sheared = np.arange(SMALL.width)[None, :] + pitch * np.arange(SMALL.height)[:, None] / 200.0
    on = corr.valid
    assert on.mean() > 0.4  # the shear pushes the rest past the last column
    assert np.abs(corr.u_proj[on] - sheared[on]).max() < pitch / (2 * np.pi) / 127.5 * 4


def test_sequence_checks_refuse_wrong_frames() -> None:
    for name in SLSTUDIO_CODECS:
        codec = codec_from_name(name, SMALL, saturation_dn=256)
        frames = codec.generate()
        codec.check_sequence(frames)
        flat = np.full_like(frames, 100)
        if name == "slstudio_fast_ratio":  # white = half everywhere: nothing lit, every pixel masked
            assert not codec.decode(flat).valid.any()
            continue
        with pytest.raises(SequenceError, match="pass check=False"):
            codec.decode(flat)
    ratio = codec_from_name("slstudio_fast_ratio", SMALL)
    with pytest.raises(SequenceError, match="'white'"):
        ratio.decode(ratio.generate()[[1, 0, 2]])


def test_parameters_round_trip_and_are_checked() -> None:
    codec = codec_from_name("slstudio_micro", SMALL, pitches_px=[20.0, 18.0, 19.0, 21.0], max_match_distance=0.4)
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params and again.n_frames == 6
    with pytest.raises(InputError, match="unknown parameters"):
        codec_from_name("slstudio_2p1", SMALL, pitch_px=8)
    with pytest.raises(InputError, match="layout"):
        codec_from_name("slstudio_modulated", SMALL, layout="static_carrier")
    with pytest.raises(InputError, match="pitches_px"):
        SLStudioMicroParams(SMALL, pitches_px=(20.0, 1.0, 30.0))
    with pytest.raises(InputError, match="carrier_periods"):
        SLStudioModulatedParams(SMALL, carrier_periods=60)
    with pytest.raises(InputError, match="n_periods"):
        SLStudioDescatterParams(SMALL, n_periods=100)


# --- the plane on the virtual rig -------------------------------------------------------------------------------------


def _plane_residuals(points: np.ndarray) -> np.ndarray:
    def fit(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centre = p.mean(axis=0)
        return centre, np.linalg.svd(p - centre, full_matrices=False)[2][2]

    centre, normal = fit(points)
    res = (points - centre) @ normal
    keep = np.abs(res) <= np.quantile(np.abs(res), 1.0 - OUTLIER_FRACTION)
    centre, normal = fit(points[keep])
    return (points[keep] - centre) @ normal


PLANE_CODECS = (
    ("slstudio_2p1", {}),
    ("slstudio_fast_ratio", {}),
    ("slstudio_micro", {}),
    ("slstudio_modulated", {}),
    ("slstudio_descatter", {"layout": "static_carrier"}),
)


@pytest.mark.parametrize(("name", "params"), PLANE_CODECS)
def test_plane_rms_at_the_noise_limit(renderer: Renderer, model, name: str, params: dict) -> None:
    codec = codec_from_name(name, model.projector.size, **params, **_noise_params())
    rng = np.random.default_rng(sum(map(ord, name)))
    caps = np.array([renderer.render(f, rng=rng) for f in codec.generate()])
    corr = codec.decode(caps)
    truth = renderer.truth
    lit = truth.lit & np.isfinite(truth.u_proj)
    coverage = float((corr.valid & lit).sum() / lit.sum())
    pmap = triangulate(corr, model, 0)
    res = _plane_residuals(pmap.points_mm[pmap.valid])
    rms = float(np.sqrt(np.mean(res**2)))

    size = model.projector.size

    def depth(u: np.ndarray) -> np.ndarray:
        return triangulate(Correspondence(np.where(lit, u, np.nan), None, lit.copy(), size), model, 0).depth_mm

    dz_du = depth(truth.u_proj + 0.5) - depth(truth.u_proj - 0.5)
    use = corr.valid & lit
    sigma_u = corr.uncertainty_px[use].astype(np.float64)
    if name == "slstudio_fast_ratio":
        sigma_u = np.sqrt(sigma_u**2 + ((size.width - 1) / 255.0) ** 2 / 12.0)
    limit = float(np.sqrt(np.mean((dz_du[use] * sigma_u) ** 2)))
    u_err = (corr.u_proj - truth.u_proj)[use]
    print(
        f"\n{name}: {codec.n_frames} frames, coverage {coverage:.4f}, plane RMS {rms * 1000:.1f} um, "
        f"noise limit {limit * 1000:.1f} um ({rms / limit:.2f}x), RMS sigma_u {np.sqrt(np.mean(sigma_u**2)):.3f} px, "
        f"u error vs truth: median {np.median(u_err):+.3f} px, RMS {np.sqrt(np.mean(u_err**2)):.3f} px"
    )
    assert coverage > (MIN_COVERAGE_STATIC_CARRIER if name == "slstudio_descatter" else MIN_COVERAGE)
    assert LOWER_FACTOR * limit <= rms <= NOISE_FACTOR * limit
    # no period errors: every valid pixel is within 6 of its own sigma of its true column
    assert np.mean(np.abs(u_err) > 6 * sigma_u) < 1e-4


# --- the command line ---------------------------------------------------------------------------------------------------

#: ``lightscan scan --codec slstudio_micro --rig-scale 0.25`` on the plane: the micro codec's sigma_u is ~0.21 px
#: (measured above at 0.5 scale; its pitches are fixed in projector px) and dz/du doubles to ~4 mm/px at 0.25
#: scale, so sigma_z ~ 0.85 mm; a period error would cost ~300 mm. The 99th percentile of the error against the
#: ground truth must stay within 4 sigma_z.
CLI_SIGMA_Z_MM = 0.85
CLI_P99_SIGMAS = 4.0


def test_lightscan_scan_with_an_slstudio_codec(tmp_path) -> None:
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    out = tmp_path / "scan"
    args = ["scan", "--codec", "slstudio_micro", "--rig-scale", "0.25", "--scene", "plane", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "manifest.json").read_text())["stats"]
    print(
        f"\nlightscan scan --codec slstudio_micro --rig-scale 0.25: valid {stats['valid_fraction']:.4f}, "
        f"RMS {stats['truth_rms_error_mm']:.3f} mm, p99 {stats['truth_p99_error_mm']:.3f} mm"
    )
    assert stats["valid_fraction"] > MIN_COVERAGE
    assert stats["truth_p99_error_mm"] < CLI_P99_SIGMAS * CLI_SIGMA_Z_MM
