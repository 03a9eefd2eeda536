"""M-arrays of coloured dots: generation with distant windows, error-correcting window decode, dots on the virtual rig.

Plane RMS on the quarter-scale virtual RGB rig (320x256 camera, 320x200 projector): 40x25 dots of
3 colours at an 8 projector px pitch (about 11.5 camera px), 4x4 windows at least 3 dots apart.

Noise limit. A dot's camera position is the centroid ``x = sum_i w_i x_i / W`` of its blob pixels,
``w_i = n_i - 0.3`` (the blob level) with ``n = (y - lo) / S`` the dot channel's normalized colour-corrected signal
(``y = R^-1 I``, ``R`` the camera colour response; ``lo``, ``S = hi - lo`` its local black and
white - black). First order: ``dx/dy_i = (x_i - x) / (W S)``, ``dy/dI_k = R^-1[c, k]``; the local
references enter through ``dx/dhi = -sum_i (x_i - x) n_i / (W S)`` and
``dx/dlo = sum_i (x_i - x) (n_i - 1) / (W S)`` (zero for a symmetric blob; each given one pixel's
variance). The camera noise of the rig (variance ``signal / (e-/DN) + read**2 + 1/12`` DN^2 per pixel and
channel) is evaluated at the noise-free signals of every dot (``Renderer.expected``), taken to u by the
ground truth's ``du/dx, du/dy`` (u at the pixel nearest to the centroid is the dot's centre moved by the
local Jacobian) and to depth by the triangulation's sensitivity
(:func:`~lightscan.geometry.uncertainty.point_sigma_mm`; the reconstruction triangulates from u). The
centroid of a sampled dot is also off its true centre without noise (the dot image is a few pixels
across, sampled by the camera's pixels): that resolution part is measured on the noise-free render
(``Renderer.expected``) decoded against the ground truth, bounded by ``MAX_SAMPLING_BIAS_PX``, and added in
quadrature. The measured plane RMS (depth error against the ground truth at the decoded dots) must lie
within a factor 1.5 of the total.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.marray import decode_window, generate_marray, min_window_distance, window_table
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import MArrayCodec, MArrayParams, codec_from_dict, codec_from_name
from lightscan.patterns.marray import BLOB_LEVEL
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.colour import CameraColour
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.renderer import RenderSettings
from lightscan.sim.scene import Plane, Scene
from lightscan.sim.textures import ColourPatches

RIG_SCALE = 0.25
SEED = 2718
LIMIT_FACTOR = 1.5
WORKING_DISTANCE_MM = 500.0
#: Decoded dots on the plane: the camera sees about 69 % of the projector's width and all of its height less the
#: border rows (dots cut by the image border are dropped): about 27 x 21 of the 40 x 25 dots.
MIN_DOTS = 500
#: A decoded dot farther than half the dot pitch (4 projector px) from the truth took another dot's cell.
HALF_PITCH_PX = 4.0
ORANGE = (0.9, 0.4, 0.15)
#: The noise-free centroid of a sampled dot image (12 projector px, bilinear in the projector, 0.5 px camera blur)
#: is off its true centre by about 0.01 camera px: the dots' own resolution limit, measured on the noise-free render.
MAX_SAMPLING_BIAS_PX = 0.02
PATCH_MM = 30.0
#: Fraction of the white plane's dots still decoded one shot on the 30 mm colour patches.
PATCH_ONE_SHOT_KEPT = 0.3


def _colour_response() -> tuple[tuple[float, float, float], ...]:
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
    dv = (view.correspondence.v_proj - truth.v_proj)[both]
    return {
        "dots": int(both.sum()),
        "rms_mm": float(np.sqrt(np.mean(err_mm**2))) if both.any() else float("nan"),
        "rms_u_px": float(np.sqrt(np.mean(du**2))) if both.any() else float("nan"),
        "rms_v_px": float(np.sqrt(np.mean(dv**2))) if both.any() else float("nan"),
        "max_uv_px": float(max(np.abs(du).max(), np.abs(dv).max())) if both.any() else 0.0,
    }


# --- the array --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rows, cols, k, w, d", [(25, 40, 3, 4, 3), (25, 40, 4, 3, 3), (12, 16, 2, 4, 2), (8, 8, 3, 3, 1)]
)
def test_generated_windows_are_distant(rows: int, cols: int, k: int, w: int, d: int) -> None:
    grid = generate_marray(rows, cols, k, w, d, variant=1)
    assert grid.shape == (rows, cols) and set(np.unique(grid).tolist()) <= set(range(k))
    assert min_window_distance(grid, w) >= d
    np.testing.assert_array_equal(grid, generate_marray(rows, cols, k, w, d, variant=1))  # reproducible


def test_impossible_array_is_refused() -> None:
    with pytest.raises(InputError, match="min_distance"):
        generate_marray(20, 20, 2, 2, 3)  # 361 windows of 4 binary cells: at most 16 words exist


def test_window_decode_corrects_within_the_radius() -> None:
    grid = generate_marray(25, 40, 3, 4, 3)
    table = window_table(grid, 4)
    word = grid[5:9, 7:11].reshape(-1).copy()
    assert decode_window(word, table, 3, 1) == (5, 7, 0)
    word[6] = (word[6] + 1) % 3  # one wrong colour: corrected
    assert decode_window(word, table, 3, 1) == (5, 7, 1)
    assert decode_window(word, table, 3, 0) is None  # no correction asked
    word[11] = (word[11] + 2) % 3  # two wrong: beyond the radius, refused or elsewhere but never silently (5, 7)
    hit = decode_window(word, table, 3, 1)
    assert hit is None or hit[:2] != (5, 7)


# --- decode -----------------------------------------------------------------------------------------------------------


def test_layout_and_exact_decode() -> None:
    codec = MArrayCodec(MArrayParams(ImageSize(160, 96)))
    assert codec.params.grid_shape == (12, 20)
    assert codec.frame_labels() == ("uv m-array",) and codec.white_index is None
    frames = codec.generate()
    assert frames.shape == (1, 96, 160, 3)
    corr = codec.decode(frames)
    assert corr.valid.sum() == 12 * 20  # every dot
    cols = np.broadcast_to(np.arange(160.0), (96, 160))
    rows = np.broadcast_to(np.arange(96.0)[:, None], (96, 160))
    np.testing.assert_allclose(corr.u_proj[corr.valid], cols[corr.valid], atol=1e-9)
    np.testing.assert_allclose(corr.v_proj[corr.valid], rows[corr.valid], atol=1e-9)


#: Other layouts: binary arrays (2 colours; 4x4 windows 2 apart, 5x5 windows 3 apart), 7 colours in 2x2 windows (merely
#: unique), 4 colours in 3x3 windows 3 apart with the white frame.
LAYOUTS = [
    dict(n_colours=2, window=4, min_distance=2),
    dict(n_colours=2, window=5, min_distance=3),
    dict(n_colours=7, window=2, min_distance=1),
    dict(n_colours=4, window=3, min_distance=3, white_frame=True),
]


@pytest.mark.parametrize("kwargs", LAYOUTS)
def test_other_layouts_decode_exactly(kwargs: dict) -> None:
    codec = codec_from_name("marray", ImageSize(160, 96), **kwargs)
    corr = codec.decode(codec.generate())
    assert corr.valid.sum() == 12 * 20
    cols = np.broadcast_to(np.arange(160.0), (96, 160))
    np.testing.assert_allclose(corr.u_proj[corr.valid], cols[corr.valid], atol=1e-9)


def test_binary_array_on_the_rig() -> None:
    """A binary array (two dot colours, 5x5 windows 3 apart) decodes the plane as the 3-colour one does."""
    rig = _rig()
    three = _scan(codec_from_name("marray", rig.model.projector.size, colour_response=_colour_response()), rig)
    rig = _rig()
    codec = codec_from_name(
        "marray", rig.model.projector.size, colour_response=_colour_response(), n_colours=2, window=5, min_distance=3
    )
    binary = _scan(codec, rig)
    print(f"m-array on the plane: 3 colours {three}, binary {binary}")
    assert binary["dots"] >= MIN_DOTS and binary["max_uv_px"] < HALF_PITCH_PX
    assert binary["rms_mm"] < LIMIT_FACTOR * three["rms_mm"]


def test_a_wrong_dot_colour_is_corrected() -> None:
    codec = MArrayCodec(MArrayParams(ImageSize(160, 96)))
    frames = codec.generate()
    s = codec.params.dot_spacing_px
    cell = frames[0, 5 * s : 6 * s, 7 * s : 8 * s]
    cell[...] = np.roll(cell, 1, axis=-1)  # dot (5, 7) shows the next colour
    corr = codec.decode(frames)
    assert corr.valid.sum() == 12 * 20  # every window holding it is corrected, every dot still decoded
    cols = np.broadcast_to(np.arange(160.0), (96, 160))
    np.testing.assert_allclose(corr.u_proj[corr.valid], cols[corr.valid], atol=1e-9)


def _noise_limit_px(codec: MArrayCodec, rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-order sigma_u (projector px) at each noise-free dot: (sigma, rows, nearest columns)."""
    renderer = rig.renderers[0]
    s = renderer.settings
    raw = renderer.expected(codec.generate()[0]).astype(np.float64)
    _, norm, span, _, _ = codec.dot_signal(raw[None])
    inv = np.linalg.inv(np.asarray(codec.params.colour_response))
    signal = norm.max(axis=-1)
    channel = norm.argmax(axis=-1)
    labels, n = ndimage.label(signal > BLOB_LEVEL)
    var_raw = np.maximum(raw, 0) / s.electrons_per_dn + s.read_noise_dn**2 + 1.0 / 12.0  # (H, W, 3)
    truth = rig.truth(0)
    du_dy, du_dx = np.gradient(truth.u_proj)
    h, w = signal.shape
    out = []
    for sl, label in zip(ndimage.find_objects(labels), range(1, n + 1), strict=True):
        ys, xs = np.nonzero(labels[sl] == label)
        ys, xs = ys + sl[0].start, xs + sl[1].start
        if xs.min() == 0 or ys.min() == 0 or xs.max() == w - 1 or ys.max() == h - 1 or len(xs) < 3:
            continue
        c = np.bincount(channel[ys, xs], minlength=3).argmax()
        nn = norm[ys, xs, c]
        wt = nn - BLOB_LEVEL
        total = wt.sum()
        cx, cy = (wt * xs).sum() / total, (wt * ys).sum() / total
        big = span[ys, xs, c]
        var_y = (inv[c] ** 2 * var_raw[ys, xs]).sum(axis=-1)
        bright, dark = np.argmax(nn), np.argmin(nn)
        sig2 = []
        for pos, centre in ((xs, cx), (ys, cy)):
            lever = (pos - centre) / total
            pixel = (lever**2 * var_y / big**2).sum()
            d_hi = (lever * -nn / big).sum()
            d_lo = (lever * (nn - 1) / big).sum()
            sig2.append(pixel + d_hi**2 * var_y[bright] + d_lo**2 * var_y[dark])
        col, row = int(np.rint(cx)), int(np.rint(cy))
        if not truth.lit[row, col]:
            continue
        sigma_u = np.sqrt(du_dx[row, col] ** 2 * sig2[0] + du_dy[row, col] ** 2 * sig2[1])
        out.append((sigma_u, row, col))
    arr = np.asarray(out)
    return arr[:, 0], arr[:, 1].astype(int), arr[:, 2].astype(int)


def test_plane_rms_is_at_the_centroid_noise_limit() -> None:
    rig = _rig()
    codec = codec_from_name("marray", rig.model.projector.size, colour_response=_colour_response())
    figures = _scan(codec, rig)
    sigma_px, rows, cols = _noise_limit_px(codec, rig)
    truth = rig.truth(0)
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model)[rows, cols]
    noise_mm = float(np.sqrt(np.nanmean((sigma_px * sens) ** 2)))
    noise_px = float(np.sqrt(np.nanmean(sigma_px**2)))
    # the resolution part: the centroid of the sampled dot images without noise, against the true dot centres
    clean = codec.decode(rig.renderers[0].expected(codec.generate()[0])[None].astype(np.float64), check=False)
    at = clean.valid & truth.lit
    bias_px = (clean.u_proj - truth.u_proj)[at]
    full_sens = point_sigma_mm(unit, rig.model)[at]
    sampling_mm = float(np.sqrt(np.mean((bias_px * full_sens) ** 2)))
    sampling_px = float(np.sqrt(np.mean(bias_px**2)))
    limit_mm = float(np.hypot(noise_mm, sampling_mm))
    ratio = figures["rms_mm"] / limit_mm
    print(
        f"m-array 3 colours, 4x4 windows 3 apart, one shot, quarter-scale RGB rig: {figures['dots']} dots, plane RMS "
        f"{figures['rms_mm']:.4f} mm vs limit {limit_mm:.4f} mm (centroid noise {noise_mm:.4f} mm, dot sampling "
        f"{sampling_mm:.4f} mm; ratio {ratio:.3f}); u RMS {figures['rms_u_px']:.4f} px vs noise {noise_px:.4f} px "
        f"and sampling {sampling_px:.4f} px, v RMS {figures['rms_v_px']:.4f} px"
    )
    assert figures["dots"] >= MIN_DOTS
    assert figures["max_uv_px"] < HALF_PITCH_PX
    assert sampling_px < MAX_SAMPLING_BIAS_PX
    assert 1 / LIMIT_FACTOR <= ratio <= LIMIT_FACTOR


def test_coloured_surfaces() -> None:
    """A uniformly coloured plane decodes one shot as a white one; colour patches need the white frame."""
    size = scaled_rig_model(RIG_SCALE).projector.size
    white_plane = _scan(codec_from_name("marray", size, colour_response=_colour_response()), _rig())
    results = {}
    for label, scene in (
        ("orange", _coloured_plane(albedo=ORANGE)),
        ("patches", _coloured_plane(ColourPatches(PATCH_MM))),
    ):
        for white in (False, True):
            codec = codec_from_name("marray", size, colour_response=_colour_response(), white_frame=white)
            results[label, white] = _scan(codec, _rig(scene))
            print(f"m-array on {label} plane, white frame {white}: {results[label, white]}")
    print(f"m-array on the white plane: {white_plane}")
    for key, figures in results.items():
        assert figures["max_uv_px"] < HALF_PITCH_PX, key  # no dot takes another dot's cell
    for key in (("orange", False), ("orange", True), ("patches", True)):
        assert results[key]["dots"] >= 0.95 * white_plane["dots"], key
        assert results[key]["rms_u_px"] < 2 * white_plane["rms_u_px"], key
    # one shot on patches: the local white straddles patch borders, dots there are lost (and their 4x4 windows) or
    # pulled towards the brighter patch; a part still decodes, in the right cells
    assert results["patches", False]["dots"] >= PATCH_ONE_SHOT_KEPT * white_plane["dots"]


# --- layout, parameters, checks ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_colours=1), "n_colours"),
        (dict(n_colours=8), "n_colours"),
        (dict(window=1), "window"),
        (dict(min_distance=0), "min_distance"),
        (dict(dot_spacing_px=3), "dot_spacing_px"),
        (dict(dot_spacing_px=100), "dot_spacing_px"),
        (dict(dot_radius_px=4.0), "dot_radius_px"),
        (dict(colour_response=((1, 0, 0), (1, 0, 0), (0, 0, 1))), "colour_response"),
        (dict(white_frame=1), "white_frame"),
        (dict(variant=-1), "variant"),
    ],
)
def test_bad_parameters_name_themselves(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        MArrayParams(ImageSize(320, 200), **kwargs)


def test_round_trip_sequence_check_and_grey_captures() -> None:
    codec = codec_from_name(
        "marray", ImageSize(64, 48), white_frame=True, variant=3, colour_response=_colour_response()
    )
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    np.testing.assert_array_equal(again.grid, codec.grid)
    assert not np.array_equal(codec.grid, codec_from_name("marray", ImageSize(64, 48)).grid)  # another variant
    frames = codec.generate()
    with pytest.raises(SequenceError, match="brighter than"):
        codec.decode(frames[::-1])  # white and dots swapped
    with pytest.raises(ShapeError, match="3 channels"):
        codec.decode(frames[..., 0])


def test_cli_scans_with_the_codec(tmp_path) -> None:
    from typer.testing import CliRunner

    from lightscan.cli.main import app

    out = tmp_path / "scan"
    args = ["scan", "--codec", "marray", "--rig-scale", "0.25", "--colour", "--scene", "plane", "--out", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stats"]["truth_rms_error_mm"] < 1.0
    assert manifest["stats"]["valid_pixels"] >= MIN_DOTS
