"""Hall-Holt-Rusinkiewicz stripe-boundary codes: the boundary graph, sparse decode at edge precision, tracking.

Plane RMS on the quarter-scale virtual rig (320x256 camera, 320x200 projector): 111 stripes of
2.9 projector px, 4.2 camera px each (the code needs runs of at least 2 camera px of constant
code on each side of a boundary, so the quarter scale is about the smallest rig it fits).

Noise limit. A boundary's camera column is the mean over the ``m`` frames that change across it
of their 0.5 crossings, each interpolated between the two pixels ``x0, x0 + 1`` around it:
``x_t = x0 + (0.5 - n_a) / (n_b - n_a)`` with ``n = (I - I_black) / (I_white - I_black)``. First
order: ``dx_t/dn_a = -(1 - f) / Delta``, ``dx_t/dn_b = -f / Delta`` (``f`` the crossing's fraction,
``Delta = n_b - n_a``), ``dn/dI = 1/C``, ``dn/dI_white = -n/C``, ``dn/dI_black = (n - 1)/C``
(``C = I_white - I_black``); the frames' own noise averages over the ``m`` frames, the references'
noise is shared by them. With the rig's noise model (variance ``signal / (e-/DN) + read**2 +
1/12`` DN^2 per pixel and frame) evaluated at the noise-free signals (``Renderer.expected``) of
every boundary, ``sigma_u = |du/dx| sigma_x`` (projector px per camera px from the ground
truth), taken to depth by the triangulation's sensitivity
(:func:`~lightscan.geometry.uncertainty.point_sigma_mm`). The measured plane RMS (depth error
against the ground truth, at the valid boundary pixels) must lie within a factor 1.5 of it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.stripe_boundary import find_row_boundaries
from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import BoundaryTracker, StripeBoundaryCodec, StripeBoundaryParams, codec_from_dict
from lightscan.patterns.stripe_boundary import MAX_STRIPES, boundary_graph_edges, boundary_stripe_codes
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import make_scene

RIG_SCALE = 0.25
SEED = 404
LIMIT_FACTOR = 1.5
#: Valid boundary pixels expected on the plane: one per boundary and row. The camera sees about 69 % of the
#: projector's width (256 of 371 mm at 500 mm), 76 of the 110 boundaries per row of 320 pixels: 0.24.
MIN_VALID_FRACTION = 0.2
WORKING_DISTANCE_MM = 500.0
#: Moving plane: it recedes this much per frame (mm): about 0.75 projector px (1.1 camera px) of boundary motion,
#: 4.4 camera px over a code cycle, more than a stripe (4.2 camera px).
SPEED_MM_PER_FRAME = 3.0
#: The tracker's matching radius (camera px): above a frame's motion, below half the boundary spacing.
MAX_SHIFT_PX = 2.0
#: Frames of the stream (two full code cycles).
N_STREAM = 8
#: A decoded boundary farther than this from the truth (projector px) took another boundary's code.
WRONG_BOUNDARY_PX = 1.0


def test_boundary_graph_and_code() -> None:
    edges = boundary_graph_edges()
    assert len(edges) == 112 and MAX_STRIPES == 113
    for a, b in edges:  # visible in at least one of every two consecutive frames (cyclically)
        d = a ^ b
        assert all((d >> t) & 1 or (d >> ((t + 1) % 4)) & 1 for t in range(4))
    codes = boundary_stripe_codes(111)
    pairs = list(zip(codes[:-1].tolist(), codes[1:].tolist(), strict=True))
    assert len(set(pairs)) == 110 and set(pairs) <= set(edges)
    with pytest.raises(InputError, match="n_stripes"):
        boundary_stripe_codes(114)


def test_layout_and_exact_decode() -> None:
    codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(333, 20)))
    assert codec.frame_labels() == (
        "u boundary code 0",
        "u boundary code 1",
        "u boundary code 2",
        "u boundary code 3",
        "white",
        "black",
    )
    frames = codec.generate()
    corr = codec.decode(frames)
    assert corr.v_proj is None
    cols = np.broadcast_to(np.arange(333.0), (20, 333))
    assert corr.valid.sum() == 20 * 110  # every boundary of every row
    np.testing.assert_allclose(corr.u_proj[corr.valid], cols[corr.valid], atol=1e-9)


def _noise_limit_px(codec: StripeBoundaryCodec, rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-order sigma_u (projector px) at each noise-free boundary: (sigma, rows, nearest columns)."""
    renderer = rig.renderers[0]
    s = renderer.settings
    expected = np.stack([renderer.expected(f) for f in codec.generate()]).astype(np.float64)
    white, black = expected[4], expected[5]
    contrast = white - black
    lit = rig.truth(0).lit & (contrast > 0)
    norm = np.where(lit, (expected[:4] - black) / np.where(lit, contrast, 1.0), 0.0)
    found = find_row_boundaries(norm.astype(np.float32), lit)
    rows, xc = found[:, 0].astype(int), found[:, 1]
    diff = found[:, 2].astype(int) ^ found[:, 3].astype(int)
    x0 = np.floor(xc).astype(int)
    m = np.zeros(len(xc))
    var_frames = np.zeros(len(xc))
    coef = {key: np.zeros(len(xc)) for key in ("wa", "ba", "wb", "bb")}

    def var(level: np.ndarray) -> np.ndarray:
        return np.maximum(level, 0) / s.electrons_per_dn + s.read_noise_dn**2 + 1.0 / 12.0

    ca, cb = contrast[rows, x0], contrast[rows, x0 + 1]
    for t in range(4):
        on = ((diff >> t) & 1).astype(bool)
        na, nb = norm[t, rows, x0], norm[t, rows, x0 + 1]
        delta = nb - na
        with np.errstate(divide="ignore", invalid="ignore"):
            f = (0.5 - na) / delta
            da, db = -(1 - f) / delta, -f / delta
        da, db = np.where(on, da, 0.0), np.where(on, db, 0.0)
        m += on
        var_frames += da**2 * var(expected[t, rows, x0]) / ca**2 + db**2 * var(expected[t, rows, x0 + 1]) / cb**2
        coef["wa"] += da * (-na / ca)
        coef["ba"] += da * ((na - 1) / ca)
        coef["wb"] += db * (-nb / cb)
        coef["bb"] += db * ((nb - 1) / cb)
    shared = (
        coef["wa"] ** 2 * var(white[rows, x0])
        + coef["ba"] ** 2 * var(black[rows, x0])
        + coef["wb"] ** 2 * var(white[rows, x0 + 1])
        + coef["bb"] ** 2 * var(black[rows, x0 + 1])
    )
    sigma_x = np.sqrt(var_frames + shared) / m
    slope = np.gradient(rig.truth(0).u_proj, axis=1)[rows, np.rint(xc).astype(int)]
    return np.abs(slope) * sigma_x, rows, np.rint(xc).astype(int)


def test_plane_rms_is_at_the_edge_noise_limit() -> None:
    rig = make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED)
    codec = StripeBoundaryCodec(StripeBoundaryParams(rig.model.projector.size))
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, rig.model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    rms_mm = float(np.sqrt(np.mean(err_mm**2)))
    du = (view.correspondence.u_proj - truth.u_proj)[both]
    sigma_px, rows, cols = _noise_limit_px(codec, rig)
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model)[rows, cols]
    limit_mm = float(np.sqrt(np.nanmean((sigma_px * sens) ** 2)))
    limit_px = float(np.sqrt(np.nanmean(sigma_px**2)))
    print(
        f"stripe boundary (111 stripes, quarter-scale rig): valid {both.mean():.3f} of the pixels, plane RMS "
        f"{rms_mm:.4f} mm vs edge-noise limit {limit_mm:.4f} mm (ratio {rms_mm / limit_mm:.3f}); u RMS "
        f"{np.sqrt(np.mean(du**2)):.4f} px vs {limit_px:.4f} px"
    )
    assert both.mean() >= MIN_VALID_FRACTION
    assert np.abs(du).max() < WRONG_BOUNDARY_PX
    assert 1 / LIMIT_FACTOR <= rms_mm / limit_mm <= LIMIT_FACTOR


def _moving_stream(codec: StripeBoundaryCodec):
    """Captures of a plane receding by SPEED_MM_PER_FRAME per frame: references at frame 0, then N_STREAM code frames."""
    model = scaled_rig_model(RIG_SCALE)
    frames = codec.generate()
    rigs, captures = [], []
    for k in range(N_STREAM):
        scene = make_scene("plane", working_distance_mm=WORKING_DISTANCE_MM + SPEED_MM_PER_FRAME * k)
        rig = make_virtual_rig(scene, model=model, rng=SEED + k)
        rigs.append(rig)
        captures.append(rig.renderers[0].render(frames[k % 4], rng=SEED + k))
    references = [rigs[0].renderers[0].render(frames[i], rng=SEED + 100 + i) for i in (4, 5)]
    return rigs, captures, references


def _depth_rms(corr: Correspondence, rig) -> tuple[float, float]:
    pm = triangulate_fast(corr, rig.model, 0)
    truth = rig.truth(0)
    both = pm.valid & truth.lit
    err = np.linalg.norm(pm.points_mm[both] - truth.points_mm[both], axis=-1)
    return float(np.sqrt(np.mean(err**2))) if both.any() else float("inf"), float(both.mean())


def test_tracker_follows_a_moving_plane_where_the_static_decode_breaks() -> None:
    model = scaled_rig_model(RIG_SCALE)
    codec = StripeBoundaryCodec(StripeBoundaryParams(model.projector.size))
    rigs, captures, (white, black) = _moving_stream(codec)
    tracker = BoundaryTracker(codec, white, black, max_shift_px=MAX_SHIFT_PX)
    for frame in captures:
        corr = tracker.push(frame)
    last = rigs[-1]
    tracked_rms, tracked_valid = _depth_rms(corr, last)
    # the static decode of the last 4 frames (with the references) mixes 4 positions of every boundary
    static = codec.decode(np.stack([*captures[-4:], white, black]), check=False)
    static_rms, static_valid = _depth_rms(static, last)
    print(
        f"moving plane ({SPEED_MM_PER_FRAME} mm/frame): tracked RMS {tracked_rms:.3f} mm on {tracked_valid:.3f} of "
        f"the pixels; static 4-frame decode RMS {static_rms:.3f} mm on {static_valid:.3f}"
    )
    assert tracked_valid >= MIN_VALID_FRACTION
    assert static_valid < tracked_valid / 2  # most boundaries' 4-frame codes are torn apart by the motion
    assert tracked_rms < static_rms / 10


def test_tracker_before_a_full_cycle_and_bad_frames() -> None:
    codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(222, 6)))
    frames = codec.generate()
    tracker = BoundaryTracker(codec, frames[4], frames[5])
    for k in range(3):
        assert not tracker.push(frames[k]).valid.any()  # no boundary has 4 frames yet
    corr = tracker.push(frames[3])
    assert 0 < corr.valid.sum() < 6 * 110  # the boundaries seen in frame 0 (the others first appear later)
    corr = tracker.push(frames[0])  # the next cycle completes them all
    assert corr.valid.sum() == 6 * 110
    np.testing.assert_allclose(corr.u_proj[corr.valid], np.broadcast_to(np.arange(222.0), (6, 222))[corr.valid])
    with pytest.raises(ShapeError, match="frame"):
        tracker.push(frames[0, :3])
    with pytest.raises(InputError, match="codec"):
        BoundaryTracker("codec", frames[4], frames[5])  # type: ignore[arg-type]


def test_parameters_and_round_trip() -> None:
    with pytest.raises(InputError, match="projector_size"):
        StripeBoundaryParams(ImageSize(200, 8))  # 111 stripes need 222 columns
    with pytest.raises(InputError, match="min_run_px"):
        StripeBoundaryParams(ImageSize(300, 8), min_run_px=0)
    with pytest.raises(InputError, match="electrons_per_dn"):
        StripeBoundaryParams(ImageSize(300, 8), electrons_per_dn=0)
    with pytest.raises(InputError, match="read_noise_dn"):
        StripeBoundaryParams(ImageSize(300, 8), read_noise_dn=-1)
    codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(300, 8), n_stripes=60))
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    frames = codec.generate()
    with pytest.raises(SequenceError, match="darker than"):
        codec.decode(frames[[0, 1, 2, 3, 5, 4]])


def test_sequence_check_refuses_a_uniform_code_frame() -> None:
    codec = StripeBoundaryCodec(StripeBoundaryParams(ImageSize(333, 16)))
    frames = codec.generate()
    codec.check_sequence(frames)
    frames[2] = frames[4]  # white shown instead of code frame 2
    with pytest.raises(SequenceError, match="nearly uniform"):
        codec.decode(frames)


def test_reported_uncertainty_matches_the_scatter() -> None:
    """``uncertainty_px`` (the edge-noise model on the captured levels) predicts the decoded u's scatter."""
    rig = make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED + 1)
    codec = StripeBoundaryCodec(StripeBoundaryParams(rig.model.projector.size))
    corr = codec.decode(Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0])
    truth = rig.truth(0)
    both = corr.valid & truth.lit
    assert corr.uncertainty_px is not None and np.isfinite(corr.uncertainty_px[both]).all()
    scatter = float(np.sqrt(np.mean((corr.u_proj - truth.u_proj)[both] ** 2)))
    reported = float(np.sqrt(np.mean(corr.uncertainty_px[both] ** 2)))
    print(f"stripe boundary: u scatter {scatter:.4f} px, reported uncertainty {reported:.4f} px")
    assert 1 / LIMIT_FACTOR <= scatter / reported <= LIMIT_FACTOR
