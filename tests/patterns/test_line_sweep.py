"""The swept line: layout, exact decode of its own frames, and the plane on the virtual rig.

Plane RMS on the quarter-scale virtual rig (320x256 camera, 320x200 projector; the line is
1 projector px wide and the camera samples about one projector px per pixel, so the
temporal peak is resolved at this scale) against the codec's own limit. The limit per
pixel has two parts, both computed from the rig itself:

- the peak interpolation's own error: the decode of the noise-free captures
  (``Renderer.expected``) against the true projector column (the line profile seen
  through the camera's pixel footprint and blur is not exactly Gaussian);
- the noise: the rig's noise model (shot noise ``signal / (e-/DN)``, read noise, 1/12
  DN^2 of rounding, per frame) propagated through the decode by sampling it around the
  noise-free signals (the Gaussian fit's logarithm is far from linear near black, so a
  first-order propagation would overstate it);

``sigma_u = sqrt(bias**2 + noise**2)``, taken to depth by the triangulation's sensitivity
(mm per projector px, :func:`~lightscan.geometry.uncertainty.point_sigma_mm`). The measured
plane RMS (against the ground truth) must lie within a factor 1.5 of it either way.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError
from lightscan._core.types import ImageSize
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import codec_from_dict, codec_from_name
from lightscan.patterns.line_sweep import LineSweepCodec, LineSweepParams, peak_position, peak_sigma
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

RIG_SCALE = 0.25
SEED = 7
#: Measured plane RMS / limit must lie in [1 / LIMIT_FACTOR, LIMIT_FACTOR].
LIMIT_FACTOR = 1.5
#: Pixels sampled for the noise propagation (a regular grid over the lit pixels).
N_SAMPLE = 300
#: Noise draws per sampled pixel for the propagation (the log of the Gaussian fit is far from linear where a
#: neighbour of the peak is near black, so the noise is propagated by sampling, not to first order).
N_DRAWS = 64
#: Float64 rounding of the decode of exact frames (px).
EXACT_PX = 1e-9
#: Lines per frame on the rig: 320 / 8 = 40 sweep frames + 4 Gray frames + white + black.
LINES_PER_FRAME = 8


def _limit(codec, rig) -> dict[str, float]:
    renderer = rig.renderers[0]
    s = renderer.settings
    truth = rig.truth(0)
    expected = np.stack([renderer.expected(f) for f in codec.generate()]).astype(np.float64)
    lit = np.flatnonzero(truth.lit.reshape(-1))
    pick = lit[:: max(1, len(lit) // N_SAMPLE)]
    x = expected.reshape(expected.shape[0], -1)[:, pick]
    var = np.maximum(x, 0) / s.electrons_per_dn + s.read_noise_dn**2 + 1.0 / 12.0

    def u_of(values: np.ndarray) -> np.ndarray:
        return codec.decode(values[:, None], check=False).u_proj[0]

    base = u_of(x)
    bias = base - truth.u_proj.reshape(-1)[pick]
    rng = np.random.default_rng(SEED)
    draws = np.stack([u_of(x + rng.standard_normal(x.shape) * np.sqrt(var)) for _ in range(N_DRAWS)])
    noise_var = np.mean((draws - base) ** 2, axis=0)
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model).reshape(-1)[pick]
    sigma_px = np.sqrt(bias**2 + noise_var)
    return {
        "bias_u_px": float(np.sqrt(np.mean(bias**2))),
        "noise_u_px": float(np.sqrt(np.mean(noise_var))),
        "limit_u_px": float(np.sqrt(np.mean(sigma_px**2))),
        "limit_mm": float(np.sqrt(np.mean((sigma_px * sens) ** 2))),
    }


def _plane_figures(codec, rig) -> dict[str, float]:
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, rig.model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    figures = {
        "frames": codec.n_frames,
        "valid_fraction": float(both.sum() / truth.lit.sum()),
        "rms_mm": float(np.sqrt(np.mean(err_mm**2))),
        "rms_u_px": float(np.sqrt(np.mean((view.correspondence.u_proj - truth.u_proj)[both] ** 2))),
        "reported_u_px": (
            math.nan
            if view.correspondence.uncertainty_px is None
            else float(np.sqrt(np.nanmean(view.correspondence.uncertainty_px[both].astype(np.float64) ** 2)))
        ),
        **_limit(codec, rig),
    }
    figures["ratio"] = figures["rms_mm"] / figures["limit_mm"]
    return figures


@pytest.fixture(scope="module")
def rig():
    return make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED)


@pytest.mark.parametrize("width, method", [(1, "gaussian"), (3, "centroid")], ids=["1px-gaussian", "3px-centroid"])
def test_plane_rms_is_at_its_limit(rig, width: int, method: str) -> None:
    codec = codec_from_name(
        "line_sweep", rig.model.projector.size, lines_per_frame=LINES_PER_FRAME, line_width_px=width, peak_method=method
    )
    figures = _plane_figures(codec, rig)
    print(f"line_sweep {width} px {method} (quarter-scale rig, plane at 500 mm): {figures}")
    assert figures["valid_fraction"] > 0.99
    assert 1 / LIMIT_FACTOR <= figures["ratio"] <= LIMIT_FACTOR
    if method == "centroid":
        # its reported uncertainty is first order: it leaves out the jumps of the peak frame on a flat-topped line
        # (the window moves), so it is a lower bound of the sampled noise, and of the same order
        assert figures["noise_u_px"] / 2 <= figures["reported_u_px"] <= figures["noise_u_px"]


# --- layout and exact decode ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lines", [1, 2, 3, 5, 8])
@pytest.mark.parametrize("method", ["gaussian", "centroid"])
def test_own_frames_decode_exactly(lines: int, method: str) -> None:
    size = ImageSize(64, 6)
    codec = LineSweepCodec(LineSweepParams(size, lines_per_frame=lines, peak_method=method))
    frames = codec.generate()
    spacing = -(-size.width // lines)
    assert codec.n_frames == spacing + (0 if lines == 1 else int(np.ceil(np.log2(lines))) + 1) + 2
    assert (frames[:spacing].astype(int).sum(axis=0) == 255).all()  # every column lit in exactly one sweep frame
    corr = codec.decode(frames)
    assert corr.valid.all()
    assert np.abs(corr.u_proj - np.arange(size.width)).max() <= EXACT_PX


def test_one_line_per_frame_is_the_laser_line() -> None:
    codec = LineSweepCodec(LineSweepParams(ImageSize(16, 4)))
    frames = codec.generate()
    assert codec.n_frames == 18
    for t in range(16):
        assert np.flatnonzero(frames[t, 0]).tolist() == [t]


def test_peak_interpolation_of_a_gaussian_is_exact() -> None:
    t = np.arange(20, dtype=np.float64)
    for centre in (5.0, 7.3, 12.71):
        samples = 100.0 * np.exp(-0.5 * ((t - centre) / 1.3) ** 2)
        pos, _ = peak_position(samples[:, None], "gaussian")
        assert abs(pos[0] - centre) < EXACT_PX
        pos, _ = peak_position(samples[:, None], "centroid", radius=6)
        assert abs(pos[0] - centre) < 1e-3  # the window holds all but the tails beyond 4.6 sigma


def test_params_round_trip_and_validation() -> None:
    codec = codec_from_name("line_sweep", ImageSize(64, 8), lines_per_frame=4, line_width_px=3)
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    for kwargs, match in [
        (dict(line_width_px=2), "line_width_px"),
        (dict(lines_per_frame=0), "lines_per_frame"),
        (dict(lines_per_frame=32), "lines_per_frame"),
        (dict(peak_method="parabola"), "peak_method"),
        (dict(min_peak_fraction=1.0), "min_peak_fraction"),
    ]:
        with pytest.raises(InputError, match=match):
            LineSweepParams(ImageSize(64, 8), **kwargs)


def test_sequence_check_refuses_swapped_references_and_a_flat_sweep() -> None:
    codec = LineSweepCodec(LineSweepParams(ImageSize(64, 8), lines_per_frame=4))
    frames = codec.generate()
    swapped = frames.copy()
    swapped[[-2, -1]] = frames[[-1, -2]]
    with pytest.raises(SequenceError, match="darker"):
        codec.decode(swapped)
    flat = frames.copy()
    flat[:16] = 0
    with pytest.raises(SequenceError, match="no line peak"):
        codec.decode(flat)
    assert codec.decode(flat, check=False).valid.sum() == 0


#: The 1 px Gaussian limit derived above on the quarter-scale rig (mm; test_plane_rms_is_at_its_limit prints it).
CLI_LIMIT_MM = 0.085


def test_lightscan_scan_with_the_line_sweep(tmp_path) -> None:
    """``lightscan scan --codec line_sweep``: one line per frame (322 frames on the 320-column projector)."""
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    out = tmp_path / "scan"
    args = ["scan", "--codec", "line_sweep", "--rig-scale", str(RIG_SCALE), "--scene", "plane", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "manifest.json").read_text())["stats"]
    print(
        f"\nlightscan scan --codec line_sweep --rig-scale {RIG_SCALE}: coverage {stats['coverage_of_lit']:.4f}, "
        f"RMS {stats['truth_rms_error_mm']:.4f} mm (limit {CLI_LIMIT_MM} mm)"
    )
    assert stats["coverage_of_lit"] > 0.99
    assert stats["truth_rms_error_mm"] <= LIMIT_FACTOR * CLI_LIMIT_MM


@pytest.mark.parametrize("lines", [1, 3, 6])
@pytest.mark.parametrize("method", ["gaussian", "centroid"])
def test_wide_lines_decode_exactly_away_from_the_projector_edges(lines: int, method: str) -> None:
    """Flat-topped lines of 3 and 5 px: the middle of the plateau (also across the wrap of the sweep).

    Within ``(w - 1) / 2`` columns of the projector's edges the line is cut off, so its centre
    moves inwards by up to ``(w - 1) / 4`` px there.
    """
    size = ImageSize(64, 4)
    for width in (3, 5):
        codec = LineSweepCodec(LineSweepParams(size, lines_per_frame=lines, line_width_px=width, peak_method=method))
        corr = codec.decode(codec.generate())
        assert corr.valid.all()
        err = np.abs(corr.u_proj - np.arange(size.width))
        half = (width - 1) // 2
        assert err[:, half : size.width - half].max() <= EXACT_PX
        assert err.max() <= (width - 1) / 4


#: Draws of the Monte-Carlo check of the first-order centroid sigma; the sampled standard deviation of
#: N draws has a relative standard error 1 / sqrt(2 N) = 1.6 %; 5 of them.
N_SIGMA_DRAWS = 2000
SIGMA_REL = 5 / math.sqrt(2 * N_SIGMA_DRAWS)


def test_centroid_sigma_matches_monte_carlo_on_a_bright_line() -> None:
    """Far above the noise (no sample near black, no peak-frame jump) first order is exact enough."""
    t = np.arange(12, dtype=np.float64)
    clean = 200.0 * np.exp(-0.5 * ((t - 5.3) / 1.5) ** 2) + 60.0  # every sample in the window well lit
    var = np.full_like(clean, 4.0)
    sigma = float(peak_sigma(clean[:, None], var[:, None], "centroid", radius=2)[0])
    rng = np.random.default_rng(SEED)
    draws = clean[:, None] + rng.normal(0.0, 2.0, (12, N_SIGMA_DRAWS))
    pos, _ = peak_position(draws, "centroid", radius=2)
    assert abs(float(np.std(pos)) / sigma - 1) <= SIGMA_REL
