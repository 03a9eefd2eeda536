"""Direct codification: the intensity-ratio ramp and the rainbow hue ramp.

Plane RMS on the quarter-scale virtual rig (320x256 camera, 320x200 projector; direct codes
have no spatial structure, so the resolution only sets the number of samples) against each
codec's noise limit. Every code word of a direct code is a grey level or a hue, so the noise
of one pixel goes straight into u:

- ramp: ``sigma_u = (Wp - 1) * sqrt(var_I + r**2 var_W + (1 - r)**2 var_B) / (I_white - I_black)``;
- rainbow: ``sigma_u = (Wp - 1) * 60 / hue_max * sigma_p``, ``sigma_p`` the noise of the recovered
  primary drive (the camera noise through the inverse of the pixel's colour response).

Both are computed here as the first-order propagation of the rig's noise model (shot noise
``signal / (e-/DN)``, read noise, 1/12 DN^2 of rounding, per frame and channel) through the
codec's decode at the noise-free signals of the rig (``Renderer.expected``), plus the projector's
own uint8 rounding of the ramp (``(Wp - 1) / 255 / sqrt(12)`` px for the ramp, times 60 / 300
for the rainbow), and taken to depth by the triangulation's sensitivity (mm per projector px,
:func:`~lightscan.geometry.uncertainty.point_sigma_mm`). The measured plane RMS (depth error
against the ground truth) must lie within a factor 1.5 of that limit either way.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import RainbowCodec, RainbowParams, RampCodec, RampParams, codec_from_dict, codec_from_name
from lightscan.patterns.direct import hue_deg, rainbow_rgb
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.colour import CameraColour
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.renderer import RenderSettings

RIG_SCALE = 0.25
SEED = 2024
#: Measured plane RMS / noise limit must lie in [1 / LIMIT_FACTOR, LIMIT_FACTOR].
LIMIT_FACTOR = 1.5
#: Pixels sampled for the noise propagation (a regular grid over the lit pixels).
N_SAMPLE = 300
#: Finite-difference step of the propagation (DN): far below the noise, far above float64 rounding.
STEP_DN = 1e-3


def _rig(colour: bool):
    settings = RenderSettings(colour=CameraColour()) if colour else None
    return make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED, settings=settings)


def _noise_limit_px(codec, rig, pattern_quantization_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Per sampled pixel: first-order sigma_u (px) from the rig's noise model, and the pixel indices."""
    renderer = rig.renderers[0]
    s = renderer.settings
    expected = np.stack([renderer.expected(f) for f in codec.generate()]).astype(np.float64)
    lit = np.flatnonzero(rig.truth(0).lit.reshape(-1))
    pick = lit[:: max(1, len(lit) // N_SAMPLE)]
    x = expected.reshape(expected.shape[0], -1, *expected.shape[3:])[:, pick]  # (T, n[, 3])
    var = np.maximum(x, 0) / s.electrons_per_dn + s.read_noise_dn**2 + 1.0 / 12.0

    def u_of(values: np.ndarray) -> np.ndarray:
        return codec.decode(values[:, None], check=False).u_proj[0]

    base = u_of(x)
    total = np.zeros_like(base)
    for index in np.ndindex(x.shape[0], *x.shape[2:]):
        t, rest = index[0], index[1:]
        plus, minus = x.copy(), x.copy()
        sl = (t, slice(None), *rest)
        plus[sl] += STEP_DN
        minus[sl] -= STEP_DN
        jac = (u_of(plus) - u_of(minus)) / (2 * STEP_DN)
        total += jac**2 * var[sl]
    return np.sqrt(total + pattern_quantization_px**2), pick


def _plane_figures(codec, rig, pattern_quantization_px: float) -> dict[str, float]:
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, rig.model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    sigma_px, pick = _noise_limit_px(codec, rig, pattern_quantization_px)
    shape = truth.lit.shape
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model).reshape(-1)[pick]
    figures = {
        "valid_fraction": float(both.mean()),
        "rms_mm": float(np.sqrt(np.mean(err_mm**2))),
        "limit_mm": float(np.sqrt(np.mean((sigma_px * sens) ** 2))),
        "rms_u_px": float(np.sqrt(np.nanmean((view.correspondence.u_proj - truth.u_proj)[both] ** 2))),
        "limit_u_px": float(np.sqrt(np.mean(sigma_px**2))),
    }
    figures["ratio"] = figures["rms_mm"] / figures["limit_mm"]
    return figures


def test_ramp_plane_rms_is_at_its_noise_limit() -> None:
    rig = _rig(colour=False)
    codec = codec_from_name("ramp", rig.model.projector.size)
    wp = rig.model.projector.size.width
    figures = _plane_figures(codec, rig, (wp - 1) / 255 / math.sqrt(12))
    print(f"ramp (quarter-scale rig, plane at 500 mm): {figures}")
    assert figures["valid_fraction"] > 0.99
    assert 1 / LIMIT_FACTOR <= figures["ratio"] <= LIMIT_FACTOR


def test_rainbow_plane_rms_is_at_its_noise_limit() -> None:
    rig = _rig(colour=True)
    codec = codec_from_name("rainbow", rig.model.projector.size)
    wp = rig.model.projector.size.width
    figures = _plane_figures(codec, rig, (wp - 1) * 60 / 300 / 255 / math.sqrt(12))
    print(f"rainbow (quarter-scale RGB rig, plane at 500 mm): {figures}")
    assert figures["valid_fraction"] > 0.99
    assert 1 / LIMIT_FACTOR <= figures["ratio"] <= LIMIT_FACTOR


@pytest.mark.parametrize("name", ["ramp", "rainbow"])
def test_reported_uncertainty_matches_the_scatter(name: str) -> None:
    """The codec's own ``uncertainty_px`` (first-order noise of the captured levels) predicts its scatter."""
    rig = _rig(colour=name == "rainbow")
    codec = codec_from_name(name, rig.model.projector.size)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    corr = codec.decode(stack)
    truth = rig.truth(0)
    both = corr.valid & truth.lit
    scatter = float(np.sqrt(np.mean((corr.u_proj - truth.u_proj)[both] ** 2)))
    predicted = float(np.sqrt(np.mean(corr.uncertainty_px[both] ** 2)))
    print(f"{name}: u scatter {scatter:.3f} px, reported uncertainty {predicted:.3f} px")
    assert 1 / LIMIT_FACTOR <= scatter / predicted <= LIMIT_FACTOR


# --- the colour codec's invariance -----------------------------------------------------------------------------------

#: A coloured surface: the per-pixel colour response (primary frames) removes its colour; the decoded u must stay
#: at the projector looking at itself within the rounding bound of the contract (0.5 level over 60 of 300 deg).
SURFACE_RGB = (0.9, 0.4, 0.15)


def test_rainbow_decode_ignores_surface_colour_and_crosstalk() -> None:
    size = ImageSize(64, 4)
    codec = RainbowCodec(RainbowParams(size))
    frames = codec.generate().astype(np.float64)
    crosstalk = np.asarray(CameraColour().response((1.0, 1.0, 1.0)))
    seen = frames * np.asarray(SURFACE_RGB) @ crosstalk.T + 3.0  # colour surface, camera cross-talk, dark offset
    corr = codec.decode(seen)
    bound = 0.5 / 255 * 60 / 300 * (size.width - 1)
    assert corr.valid.all()
    assert np.abs(corr.u_proj - np.arange(size.width)).max() <= bound
    # per-channel normalization alone (no primary frames) would be off by many pixels
    naive = (seen[0] - seen[2]) / (seen[1] - seen[2])
    naive_u = hue_deg(naive) / 300 * (size.width - 1)
    assert np.nanmax(np.abs(naive_u - np.arange(size.width))) > 10 * bound


def test_rainbow_hues() -> None:
    hue = np.linspace(0, 330, 331)
    np.testing.assert_allclose(hue_deg(rainbow_rgb(hue)), hue, atol=1e-9)
    assert np.isnan(hue_deg(np.array([0.3, 0.3, 0.3])))


# --- layout, parameters, checks ---------------------------------------------------------------------------------------


def test_layouts() -> None:
    ramp = RampCodec(RampParams(ImageSize(100, 10)))
    assert ramp.frame_labels() == ("u ramp", "white", "black")
    frames = ramp.generate()
    assert frames[0, 0, 0] == 0 and frames[0, 0, -1] == 255 and (np.diff(frames[0, 0].astype(int)) >= 0).all()
    rainbow = RainbowCodec(RainbowParams(ImageSize(100, 10)))
    assert rainbow.generate().shape == (6, 10, 100, 3)
    assert rainbow.frame_channels == rainbow.capture_channels == 3


@pytest.mark.parametrize(
    "cls, kwargs, match",
    [
        (RampParams, dict(projector_size=ImageSize(1, 4)), "projector_size"),
        (RampParams, dict(projector_size=ImageSize(8, 4), electrons_per_dn=0), "electrons_per_dn"),
        (RampParams, dict(projector_size=ImageSize(8, 4), read_noise_dn=-1), "read_noise_dn"),
        (RainbowParams, dict(projector_size=ImageSize(8, 4), hue_max_deg=360), "hue_max_deg"),
        (RainbowParams, dict(projector_size=ImageSize(8, 4), min_saturation=1.0), "min_saturation"),
        (RainbowParams, dict(projector_size=ImageSize(8, 4), electrons_per_dn=-2), "electrons_per_dn"),
        (RainbowParams, dict(projector_size=(8, 4)), "projector_size"),
    ],
)
def test_bad_parameters_name_themselves(cls, kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        cls(**kwargs)


@pytest.mark.parametrize("name", ["ramp", "rainbow"])
def test_round_trip_and_reference_check(name: str) -> None:
    codec = codec_from_name(name, ImageSize(32, 8))
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    frames = codec.generate()
    swapped = frames[[0, 2, 1, *range(3, codec.n_frames)]]
    with pytest.raises(SequenceError, match="darker than"):
        codec.decode(swapped)
    assert codec.decode(swapped, check=False).valid.sum() == 0  # white - black negative everywhere: masked


def test_rainbow_refuses_grey_captures() -> None:
    codec = RainbowCodec(RainbowParams(ImageSize(32, 8)))
    with pytest.raises(ShapeError, match="3 channels"):
        codec.decode(codec.generate()[..., 0])


# --- the command line ------------------------------------------------------------------------------------------------

#: The plane-RMS limits these tests derive on the quarter-scale rig (mm): ramp and rainbow above, the n-ary
#: quantization limit and the stripe-boundary edge-noise limit in test_nary.py / test_stripe_boundary.py; the
#: least valid fraction of each (the boundary code is sparse: one pixel per boundary and row).
CLI_LIMITS_MM = {"ramp": 15.50, "rainbow": 6.55, "nary": 5.95, "stripe_boundary": 0.0305}
CLI_MIN_VALID = {"ramp": 0.99, "rainbow": 0.99, "nary": 0.99, "stripe_boundary": 0.2}


@pytest.mark.parametrize("name", sorted(CLI_LIMITS_MM))
def test_lightscan_scan_with_the_codec(tmp_path, name: str) -> None:
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    out = tmp_path / "scan"
    args = ["scan", "--codec", name, "--rig-scale", str(RIG_SCALE), "--scene", "plane", "--out", str(out)]
    if name == "rainbow":
        args.append("--colour")
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "manifest.json").read_text())["stats"]
    print(
        f"\nlightscan scan --codec {name} --rig-scale {RIG_SCALE}: coverage {stats['coverage_of_lit']:.3f}, "
        f"RMS {stats['truth_rms_error_mm']:.4f} mm (limit {CLI_LIMITS_MM[name]} mm)"
    )
    assert stats["coverage_of_lit"] >= CLI_MIN_VALID[name]
    assert stats["truth_rms_error_mm"] <= LIMIT_FACTOR * CLI_LIMITS_MM[name]


def test_lightscan_scan_rainbow_needs_a_colour_camera(tmp_path) -> None:
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    args = [
        "scan",
        "--codec",
        "rainbow",
        "--rig-scale",
        str(RIG_SCALE),
        "--scene",
        "plane",
        "--out",
        str(tmp_path / "s"),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1
    assert "expected 3 channels" in result.output and "Traceback" not in result.output


def test_sequence_checks_of_the_coded_frames() -> None:
    ramp = RampCodec(RampParams(ImageSize(64, 16)))
    frames = ramp.generate().astype(np.float64) * 0.5 + 20  # exposure and offset do not matter
    ramp.check_sequence(frames)
    frames[0] = 255.0  # brighter than white: not a ramp behind the same references
    with pytest.raises(SequenceError, match=r"outside the black\.\.white range"):
        ramp.decode(frames)
    rainbow = RainbowCodec(RainbowParams(ImageSize(64, 16)))
    frames = rainbow.generate()
    rainbow.check_sequence(frames)
    frames[5] = frames[1]  # white instead of blue: the primaries no longer add up to white
    with pytest.raises(SequenceError, match="do not add up to white"):
        rainbow.decode(frames)
