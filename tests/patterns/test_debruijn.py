"""De Bruijn colour stripes: the sequence, one-shot decode at the stripe edges, surface colour, broken windows.

Plane RMS on the quarter-scale virtual RGB rig (320x256 camera, 320x200 projector): B(5, 3) gives
125 stripes of 3 projector px (about 4.3 camera px), about the narrowest the edge detector resolves
(runs of at least 2 camera px of one colour on each side of an edge), so the quarter scale fits.

Noise limit. The edge is located to a fraction of a pixel, so the limit is the noise of that
location, not a quantization. An edge's camera column is the mean over the ``m`` channels that
change across it of their 0.5 crossings, each interpolated between the two pixels ``x0, x0 + 1``
around it: ``x_c = x0 + (0.5 - n_a) / (n_b - n_a)`` with ``n = (y - lo) / (hi - lo)``, ``y = R^-1 I``
the colour-corrected signal (``R`` the camera colour response) and ``lo, hi`` the channel's local
black and white. First order: ``dx_c/dn_a = -(1 - f) / Delta``, ``dx_c/dn_b = -f / Delta`` (``f`` the
crossing's fraction, ``Delta = n_b - n_a``), ``dn/dy = 1/S``, ``dn/dhi = -n/S``, ``dn/dlo = (n - 1)/S``
(``S = hi - lo``), ``dy_c/dI_k = R^-1[c, k]``. The camera noise of the rig (variance
``signal / (e-/DN) + read**2 + 1/12`` DN^2 per pixel and channel) enters through the raw channels of
the two pixels (shared by the colour-corrected channels) and through ``hi`` and ``lo`` (each the value
of one pixel, the local extreme: given the variance of the brighter, respectively darker, of the two
pixels). It is evaluated at the noise-free signals of every edge (``Renderer.expected``), taken to u by
``|du/dx|`` (projector px per camera px, from the ground truth) and to depth by the triangulation's
sensitivity (:func:`~lightscan.geometry.uncertainty.point_sigma_mm`). The measured plane RMS (depth
error against the ground truth at the valid edge pixels) must lie within a factor 1.5 of it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.debruijn import align_edges, de_bruijn
from lightscan.decode.stripe_boundary import find_row_boundaries
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import DeBruijnCodec, DeBruijnParams, codec_from_dict, codec_from_name
from lightscan.patterns.debruijn import debruijn_stripe_colours
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.colour import CameraColour
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.renderer import RenderSettings
from lightscan.sim.scene import Plane, Scene
from lightscan.sim.textures import ColourPatches

RIG_SCALE = 0.25
SEED = 3141
LIMIT_FACTOR = 1.5
WORKING_DISTANCE_MM = 500.0
#: Valid edge pixels on the plane: one per edge and row. The camera sees about 69 % of the projector's width, 85 of
#: the 124 edges per row of 320 pixels: 0.27; edges near the image borders lack a neighbour for the slope.
MIN_VALID_FRACTION = 0.2
#: A decoded edge farther than one stripe (3 projector px) from the truth took another edge's place.
STRIPE_PX = 3.0
#: A coloured plane of uniform albedo (orange: the blue band returns 1/6 of the red).
ORANGE = (0.9, 0.4, 0.15)
#: The colour chart of the virtual rig in 30 mm patches (about 37 camera px, the size of the normalization window).
PATCH_MM = 30.0
#: On the patches, one shot: the running black / white straddles patch borders there, and edges within a window
#: of a border are lost or shifted; at least this fraction of the white plane's edge pixels remain.
PATCH_ONE_SHOT_KEPT = 0.2


def _colour_response() -> tuple[tuple[float, float, float], ...]:
    """The calibrated colour response of the virtual RGB camera (cross-talk with white balance)."""
    response = CameraColour().response(RenderSettings().projector_primaries)
    return tuple(tuple(float(x) for x in row) for row in np.asarray(response))


def _rig(scene="plane"):
    settings = RenderSettings(colour=CameraColour())
    return make_virtual_rig(scene, model=scaled_rig_model(RIG_SCALE), rng=SEED, settings=settings)


def _coloured_plane(texture=None, albedo=0.9) -> Scene:
    point = np.array([0.0, 0.0, WORKING_DISTANCE_MM])
    return Scene((Plane(point, np.array([0.0, 0.0, -1.0]), albedo=albedo, texture=texture),))


def _scan(codec, rig) -> dict[str, float]:
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, rig.model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    du = (view.correspondence.u_proj - truth.u_proj)[both]
    return {
        "valid_fraction": float(both.mean()),
        "rms_mm": float(np.sqrt(np.mean(err_mm**2))),
        "rms_u_px": float(np.sqrt(np.mean(du**2))),
        "max_u_px": float(np.abs(du).max()),
    }


# --- the sequence -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k, n", [(2, 3), (3, 2), (5, 3), (4, 4), (7, 2)])
def test_de_bruijn_has_every_word_once(k: int, n: int) -> None:
    seq = de_bruijn(k, n)
    assert len(seq) == k**n
    cyclic = np.concatenate([seq, seq[: n - 1]])
    words = {tuple(cyclic[i : i + n]) for i in range(k**n)}
    assert len(words) == k**n


def test_stripe_colours_differ_and_windows_are_unique() -> None:
    colours = debruijn_stripe_colours(5, 3)
    assert len(colours) == 125 and set(colours.tolist()) <= set(range(8))
    assert (colours[1:] != colours[:-1]).all()  # adjacent stripes always differ
    edges = [tuple(colours[i : i + 4]) for i in range(len(colours) - 3)]  # 3 consecutive edges = 4 stripes
    assert len(set(edges)) == len(edges)
    with pytest.raises(InputError, match="n_colours"):
        debruijn_stripe_colours(8, 3)


def test_alignment_tolerates_a_broken_window() -> None:
    colours = debruijn_stripe_colours(5, 3)
    left, right = colours[:-1], colours[1:]
    seen = np.arange(30, 60)
    ol, orr = left[seen].copy(), right[seen].copy()
    # one misread stripe (both of its edges read a wrong colour), one spurious edge, one missed edge
    ol[10] = orr[9] = (orr[9] + 1) % 8
    ol = np.insert(ol, 20, 3)
    orr = np.insert(orr, 20, 5)
    ol, orr = np.delete(ol, 25), np.delete(orr, 25)
    got = align_edges(ol, orr, left, right, 3)
    truth = np.insert(seen, 20, -1)
    truth = np.delete(truth, 25)
    truth[[9, 10, 20]] = -1
    matched = got >= 0
    np.testing.assert_array_equal(got[matched], truth[matched])  # nothing matched wrongly
    assert matched.sum() >= len(seen) - 6  # the broken windows cost a few edges only


# --- decode -----------------------------------------------------------------------------------------------------------


def test_layout_and_exact_decode() -> None:
    codec = DeBruijnCodec(DeBruijnParams(ImageSize(375, 6)))
    assert codec.params.stripe_px == 3 and codec.params.n_stripes == 125
    assert codec.frame_labels() == ("u de bruijn",) and codec.white_index is None
    frames = codec.generate()
    assert frames.shape == (1, 6, 375, 3)
    corr = codec.decode(frames)
    assert corr.v_proj is None
    assert corr.valid.sum() == 6 * 124  # every edge of every row
    cols = np.broadcast_to(np.arange(375.0), (6, 375))
    np.testing.assert_allclose(corr.u_proj[corr.valid], cols[corr.valid], atol=1e-9)
    two = DeBruijnCodec(DeBruijnParams(ImageSize(375, 6), white_frame=True))
    assert two.frame_labels() == ("u de bruijn", "white") and two.white_index == 1
    np.testing.assert_array_equal(two.decode(two.generate()).valid, corr.valid)


def _noise_limit_px(codec: DeBruijnCodec, rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-order sigma_u (projector px) at each noise-free edge: (sigma, rows, nearest columns)."""
    renderer = rig.renderers[0]
    s = renderer.settings
    raw = renderer.expected(codec.generate()[0]).astype(np.float64)  # (H, W, 3)
    norm, ok, _ = codec.normalized(raw[None])
    norm = norm.astype(np.float64)
    inv = np.linalg.inv(np.asarray(codec.params.colour_response))
    y = raw @ inv.T
    found = find_row_boundaries(norm.astype(np.float32), ok & rig.truth(0).lit)
    rows, xc = found[:, 0].astype(int), found[:, 1]
    diff = found[:, 2].astype(int) ^ found[:, 3].astype(int)
    x0 = np.clip(np.floor(xc).astype(int), 0, raw.shape[1] - 2)

    def var(level: np.ndarray) -> np.ndarray:
        return np.maximum(level, 0) / s.electrons_per_dn + s.read_noise_dn**2 + 1.0 / 12.0

    m = np.zeros(len(xc))
    jac_a = np.zeros((len(xc), 3))  # d x_edge / d I_k at pixel x0 (summed over channels, before / m)
    jac_b = np.zeros((len(xc), 3))
    ref_var = np.zeros(len(xc))
    for c in range(3):
        on = ((diff >> c) & 1).astype(bool)
        na, nb = norm[c, rows, x0], norm[c, rows, x0 + 1]
        ya, yb = y[rows, x0, c], y[rows, x0 + 1, c]
        with np.errstate(divide="ignore", invalid="ignore"):
            span = np.where(np.abs(na - nb) > 0, (ya - yb) / (na - nb), np.nan)  # S = hi - lo, from the two pixels
            delta = nb - na
            f = (0.5 - na) / delta
            da, db = -(1 - f) / delta, -f / delta
        da, db = np.where(on, da, 0.0), np.where(on, db, 0.0)
        m += on
        jac_a += (da / span)[:, None] * inv[c][None, :]
        jac_b += (db / span)[:, None] * inv[c][None, :]
        d_hi = (da * -na + db * -nb) / span
        d_lo = (da * (na - 1) + db * (nb - 1)) / span
        bright = np.where(ya > yb, x0, x0 + 1)
        dark = np.where(ya > yb, x0 + 1, x0)
        var_bright = (inv[c] ** 2 * var(raw[rows, bright])).sum(axis=-1)
        var_dark = (inv[c] ** 2 * var(raw[rows, dark])).sum(axis=-1)
        ref_var += np.where(on, d_hi**2 * var_bright + d_lo**2 * var_dark, 0.0)
    pixel_var = (jac_a**2 * var(raw[rows, x0])).sum(axis=1) + (jac_b**2 * var(raw[rows, x0 + 1])).sum(axis=1)
    sigma_x = np.sqrt(pixel_var + ref_var) / np.maximum(m, 1)
    slope = np.gradient(rig.truth(0).u_proj, axis=1)[rows, np.rint(xc).astype(int)]
    good = np.isfinite(sigma_x) & (m > 0)
    return (np.abs(slope) * sigma_x)[good], rows[good], np.rint(xc).astype(int)[good]


def test_plane_rms_is_at_the_edge_noise_limit() -> None:
    rig = _rig()
    codec = codec_from_name("debruijn", rig.model.projector.size, colour_response=_colour_response())
    figures = _scan(codec, rig)
    sigma_px, rows, cols = _noise_limit_px(codec, rig)
    truth = rig.truth(0)
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model)[rows, cols]
    limit_mm = float(np.sqrt(np.nanmean((sigma_px * sens) ** 2)))
    limit_px = float(np.sqrt(np.nanmean(sigma_px**2)))
    ratio = figures["rms_mm"] / limit_mm
    print(
        f"de bruijn B(5, 3), one shot, quarter-scale RGB rig: valid {figures['valid_fraction']:.3f} of the pixels, "
        f"plane RMS {figures['rms_mm']:.4f} mm vs edge-noise limit {limit_mm:.4f} mm (ratio {ratio:.3f}); "
        f"u RMS {figures['rms_u_px']:.4f} px vs {limit_px:.4f} px"
    )
    assert figures["valid_fraction"] >= MIN_VALID_FRACTION
    assert figures["max_u_px"] < STRIPE_PX
    assert 1 / LIMIT_FACTOR <= ratio <= LIMIT_FACTOR


def test_uncalibrated_colour_response_biases_the_edges() -> None:
    """Without the camera's colour response the cross-talk moves every channel's half level: a bias of the edges."""
    rig = _rig()
    calibrated = _scan(codec_from_name("debruijn", rig.model.projector.size, colour_response=_colour_response()), rig)
    rig = _rig()
    ideal = _scan(codec_from_name("debruijn", rig.model.projector.size), rig)
    print(f"de bruijn: u RMS {calibrated['rms_u_px']:.4f} px calibrated, {ideal['rms_u_px']:.4f} px with identity")
    assert ideal["rms_u_px"] > 2 * calibrated["rms_u_px"]
    assert ideal["max_u_px"] < STRIPE_PX  # still the right stripes


def test_coloured_surfaces() -> None:
    """A uniformly coloured plane decodes one shot as well as a white one; colour patches need the white frame."""
    white_plane = _scan(
        codec_from_name("debruijn", scaled_rig_model(RIG_SCALE).projector.size, colour_response=_colour_response()),
        _rig(),
    )
    results = {}
    for label, scene in (
        ("orange", _coloured_plane(albedo=ORANGE)),
        ("patches", _coloured_plane(ColourPatches(PATCH_MM))),
    ):
        for white in (False, True):
            rig = _rig(scene)
            codec = codec_from_name(
                "debruijn", rig.model.projector.size, colour_response=_colour_response(), white_frame=white
            )
            results[label, white] = _scan(codec, rig)
            print(f"de bruijn on {label} plane, white frame {white}: {results[label, white]}")
    print(f"de bruijn on the white plane: {white_plane}")
    for key, figures in results.items():
        assert figures["max_u_px"] < STRIPE_PX, key  # no edge takes another edge's place
    for key in (("orange", False), ("orange", True), ("patches", True)):
        assert results[key]["valid_fraction"] >= 0.95 * white_plane["valid_fraction"], key
        assert results[key]["rms_u_px"] < 3 * white_plane["rms_u_px"], key
    assert results["patches", False]["valid_fraction"] >= PATCH_ONE_SHOT_KEPT * white_plane["valid_fraction"]


# --- layout, parameters, checks ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_colours=0), "n_colours"),
        (dict(n_colours=8), "n_colours"),
        (dict(window=0), "window"),
        (dict(stripe_width_px=1), "stripe_width_px"),
        (dict(colour_response=((1, 0, 0), (1, 0, 0), (0, 0, 1))), "colour_response"),
        (dict(normalize_window_px=1), "normalize_window_px"),
        (dict(min_contrast=-1.0), "min_contrast"),
        (dict(white_frame="yes"), "white_frame"),
    ],
)
def test_bad_parameters_name_themselves(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        DeBruijnParams(ImageSize(320, 8), **kwargs)


def test_round_trip_sequence_check_and_grey_captures() -> None:
    codec = codec_from_name(
        "debruijn", ImageSize(64, 8), stripe_width_px=4, white_frame=True, colour_response=_colour_response()
    )
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    frames = codec.generate()
    with pytest.raises(SequenceError, match="brighter than"):
        codec.decode(frames[::-1])  # white and stripes swapped
    assert codec.decode(frames[::-1], check=False).valid.sum() == 0
    with pytest.raises(ShapeError, match="3 channels"):
        codec.decode(frames[..., 0])
    one_shot = codec_from_name("debruijn", ImageSize(64, 8), stripe_width_px=4)
    one_shot.check_sequence(one_shot.generate()[:, ::-1])  # no reference frame: no rule to break


def test_cli_scans_with_the_codec(tmp_path) -> None:
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    out = tmp_path / "scan"
    args = ["scan", "--codec", "debruijn", "--rig-scale", "0.25", "--colour", "--scene", "plane", "--out", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stats"]["truth_rms_error_mm"] < 1.0
    mono = ["scan", "--codec", "debruijn", "--rig-scale", "0.25", "--scene", "plane", "--out", str(tmp_path / "grey")]
    grey = CliRunner().invoke(app, mono)
    assert grey.exit_code == 1 and "3 channels" in grey.output  # a monochrome camera cannot see the colours
