"""The compiled kernels against their NumPy references: Gray exactly, phase within the atan2 error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode import kernels
from lightscan.decode.kernels import (
    FAST_ATAN2_MAX_ERROR_RAD,
    StreamingGrayDecoder,
    decode_gray_fast,
    decode_gray_into,
    fast_atan2,
    float32_phase_error_bound,
    nstep_phase,
    nstep_phase_numpy,
    phase_to_points,
    unwrap_two_level,
    unwrap_two_level_numpy,
    warm_up,
)
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams

SEED = 20240601
CAM_H, CAM_W = 60, 88
#: float64 rounding of the phase sums and of the wrap (rad), far below the atan2 error.
F64_ROUNDING_RAD = 1e-12
#: float32 arithmetic on fringes (|I_k - I_0| <= 2 B): the polynomial + ~1 ulp of 2 pi + (N + 1) eps32 x 2 sum|c_k|.
F32_FRINGE_PHASE_RAD = 2.5e-6
#: float32 modulation: the rounded sums, (N + 1) eps32 x 2 sum|c_k| relative, N <= 6.
F32_MODULATION_RTOL = 2e-6


def _projector_maps(proj: ImageSize, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Projector (u, v) seen by each camera pixel: a tilted view with a depth step and a region off the projector."""
    rows, cols = np.mgrid[0:CAM_H, 0:CAM_W].astype(np.float64)
    u = (cols - 4) * (proj.width / (CAM_W - 12)) * (1 + 0.002 * rows)
    u[:, CAM_W // 2 :] += 7.3  # a depth edge: the code jumps
    v = (rows - 3) * (proj.height / (CAM_H - 8)) + 0.05 * cols
    return u, v


def _gray_captures(codec: GrayCodeCodec, dtype, rng: np.random.Generator, nan: bool = False) -> np.ndarray:
    """The codec's frames through a simple camera: nearest projector pixel, albedo, ambient, noise, shadow."""
    proj = codec.projector_size
    u, v = _projector_maps(proj, rng)
    ui = np.clip(np.rint(u).astype(int), 0, proj.width - 1)
    vi = np.clip(np.rint(v).astype(int), 0, proj.height - 1)
    off = (u < -0.5) | (u > proj.width - 0.5) | (v < -0.5) | (v > proj.height - 0.5)
    frames = codec.generate().astype(np.float64) / 255.0
    seen = frames[:, vi, ui]
    seen[:, off] = 0.0
    albedo = rng.uniform(0.15, 1.0, (CAM_H, CAM_W))
    albedo[10:20, 10:30] = 0.02  # dark patch: fails the contrast mask
    albedo[30:34, 50:60] = 0.2  # next to bright: spill check
    albedo[30:34, 60:64] = 1.0
    signal = 0.03 + albedo * 0.9 * seen + rng.normal(0.0, 0.01, seen.shape)
    if np.dtype(dtype).kind == "f":
        out = signal.astype(dtype)
        if nan:
            out[3, 5, 7] = np.nan
            out[codec.white_index, 6, 8] = np.nan
            out[0, 7, 9] = np.inf
        return out
    full = np.iinfo(dtype).max
    return np.clip(np.rint(signal * full), 0, full).astype(dtype)


def _assert_same_correspondence(fast, ref) -> None:
    assert fast.axes == ref.axes
    np.testing.assert_array_equal(fast.valid, ref.valid)
    for name in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype, name
            np.testing.assert_array_equal(a, b, err_msg=name)


GRAY_CASES = [
    # (params, dtype)
    (dict(), np.uint8),
    (dict(code="binary"), np.uint8),
    (dict(axes="uv", references="first"), np.uint8),
    (dict(axes="v", drop_lsb=2), np.uint8),
    (dict(inverse=False), np.uint8),  # per_pixel
    (dict(classify="per_pixel"), np.uint16),
    (dict(classify="global"), np.uint8),
    (dict(classify="global", global_threshold=120.5, inverse=False), np.uint8),
    (dict(classify="bounds", bounds_margin=0.15), np.uint8),
    (dict(classify="bounds", inverse=False, axes="uv", drop_lsb=1), np.uint16),
    (dict(max_jump_stripes=None, min_relative_contrast=None), np.uint8),
    (dict(min_contrast=30.0, max_jump_stripes=2.5), np.uint8),
    (dict(axes="uv"), np.float32),
    (dict(classify="bounds"), np.float64),
    (dict(classify="global", inverse=False), np.float32),
]


@pytest.mark.parametrize(("kw", "dtype"), GRAY_CASES)
def test_gray_fast_identical_to_numpy(kw, dtype):
    rng = np.random.default_rng(SEED)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(100, 40), **kw))
    captures = _gray_captures(codec, dtype, rng, nan=np.dtype(dtype).kind == "f")
    ref = codec.decode(captures, backend="numpy")
    fast = decode_gray_fast(codec, captures)
    _assert_same_correspondence(fast, ref)
    # a meaningful case: many valid pixels, some masked
    assert 0.05 < ref.valid_fraction < 0.99


def test_gray_fast_projector_identity_and_quality_off():
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(77, 9), axes="uv"))
    corr = decode_gray_fast(codec, codec.generate(), quality=False)
    assert corr.contrast is None and corr.uncertainty_px is None
    rows, cols = np.mgrid[0:9, 0:77]
    np.testing.assert_array_equal(corr.u_proj, cols)
    np.testing.assert_array_equal(corr.v_proj, rows)


def test_gray_into_float32_outputs_match():
    rng = np.random.default_rng(SEED + 1)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(100, 40), axes="uv"))
    captures = _gray_captures(codec, np.uint8, rng)
    ref = codec.decode(captures, backend="numpy")
    coords = np.empty((2, CAM_H, CAM_W), np.float32)
    valid = np.empty((CAM_H, CAM_W), bool)
    decode_gray_into(codec, captures, coords, valid)
    np.testing.assert_array_equal(valid, ref.valid)
    np.testing.assert_array_equal(coords[0], ref.u_proj.astype(np.float32))
    np.testing.assert_array_equal(coords[1], ref.v_proj.astype(np.float32))


def test_gray_fast_other_dtype_falls_back():
    rng = np.random.default_rng(SEED + 2)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(100, 40)))
    captures = _gray_captures(codec, np.uint16, rng).astype(np.int32)
    _assert_same_correspondence(decode_gray_fast(codec, captures), codec.decode(captures, backend="numpy"))


def test_gray_errors():
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
    frames = codec.generate()
    with pytest.raises(ShapeError):
        decode_gray_fast(codec, frames[:-1])
    with pytest.raises(InputError, match="GrayCodeCodec"):
        decode_gray_into(object(), frames, np.empty((1, 8, 64)), np.empty((8, 64), bool))
    with pytest.raises(ShapeError, match="coords_out"):
        decode_gray_into(codec, frames, np.empty((2, 8, 64)), np.empty((8, 64), bool))
    with pytest.raises(InputError, match="dtype"):
        decode_gray_into(codec, frames.astype(np.int16), np.empty((1, 8, 64)), np.empty((8, 64), bool))


STREAM_CASES = [
    (dict(), np.uint8),  # inverse, references last: folded on arrival
    (dict(axes="uv", references="first", inverse=False), np.uint8),  # per_pixel with references first
    (dict(inverse=False), np.uint16),  # per_pixel, references last: kept until white/black
    (dict(classify="global"), np.uint8),
    (dict(classify="bounds", axes="uv"), np.float32),
]


@pytest.mark.parametrize(("kw", "dtype"), STREAM_CASES)
def test_streaming_equals_batch(kw, dtype):
    rng = np.random.default_rng(SEED + 3)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(100, 40), **kw))
    captures = _gray_captures(codec, dtype, rng, nan=np.dtype(dtype).kind == "f")
    stream = StreamingGrayDecoder(codec)
    buffer = np.empty(captures.shape[1:], captures.dtype)  # a camera that reuses its buffer
    for i, frame in enumerate(captures):
        assert not stream.done
        buffer[...] = frame
        stream.push(buffer)
        assert stream.n_pushed == i + 1
    assert stream.done
    _assert_same_correspondence(stream.result(), codec.decode(captures, backend="numpy"))
    # a second sequence after reset gives the same answer
    stream.reset()
    for frame in captures:
        stream.push(frame)
    _assert_same_correspondence(stream.result(), codec.decode(captures, backend="numpy"))


def test_streaming_errors():
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
    frames = codec.generate()
    stream = StreamingGrayDecoder(codec)
    with pytest.raises(InputError, match="result"):
        stream.result()
    stream.push(frames[0])
    with pytest.raises(ShapeError):
        stream.push(frames[1][:, :10])
    with pytest.raises(InputError, match="dtype"):
        stream.push(frames[1].astype(np.uint16))
    for frame in frames[1:]:
        stream.push(frame)
    with pytest.raises(InputError, match="reset"):
        stream.push(frames[0])


# --- phase ---------------------------------------------------------------------------------------------------


def test_fast_atan2_error_bound():
    angles = np.linspace(-np.pi, np.pi, 400_001)
    radius = np.random.default_rng(SEED).uniform(1e-3, 1e3, angles.size)
    y, x = radius * np.sin(angles), radius * np.cos(angles)
    err = np.abs(fast_atan2(y, x) - np.arctan2(y, x))
    err = np.minimum(err, 2 * np.pi - err)  # +-pi are the same angle
    assert err.max() <= FAST_ATAN2_MAX_ERROR_RAD
    # exact cases: axes, origin, non-finite
    y = np.array([0.0, 1.0, 0.0, -1.0, 0.0, np.nan, 1.0])
    x = np.array([1.0, 0.0, -1.0, 0.0, 0.0, 1.0, np.inf])
    got = fast_atan2(y, x)
    np.testing.assert_allclose(got[:5], np.arctan2(y[:5], x[:5]), atol=FAST_ATAN2_MAX_ERROR_RAD)
    assert np.isnan(got[5:]).all()


def _fringes(u: np.ndarray, pitch: float, n: int, rng, a=110.0, b=80.0, noise=1.0, shifts=None, dtype=np.uint8):
    d = 2 * np.pi * np.arange(n) / n if shifts is None else np.asarray(shifts)
    phi = 2 * np.pi * u / pitch
    frames = a + b * np.cos(phi[None] - d[:, None, None]) + rng.normal(0, noise, (n, *u.shape))
    if np.dtype(dtype).kind == "f":
        return frames.astype(dtype)
    return np.clip(np.rint(frames), 0, np.iinfo(dtype).max).astype(dtype)


def _phase_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(a.astype(np.float64) - b)
    return np.minimum(d, 2 * np.pi - d)  # 0 and 2 pi are the same phase


@pytest.mark.parametrize(
    ("n", "dtype", "shifts"),
    [(3, np.uint8, None), (4, np.uint8, None), (4, np.uint16, None), (5, np.float32, None), (6, np.float64, "random")],
)
def test_nstep_phase_matches_reference(n, dtype, shifts):
    rng = np.random.default_rng(SEED + n)
    u = np.add.outer(np.arange(CAM_H) * 0.3, np.arange(CAM_W) * 1.7)
    d = None if shifts is None else np.sort(rng.uniform(0, 2 * np.pi, n))
    frames = _fringes(u, 23.0, n, rng, shifts=d, dtype=dtype)
    ref = nstep_phase_numpy(frames, d)
    fast64 = nstep_phase(frames, d, dtype=np.float64)
    assert _phase_error(fast64.phase, ref.phase).max() <= FAST_ATAN2_MAX_ERROR_RAD + F64_ROUNDING_RAD
    np.testing.assert_allclose(fast64.modulation, ref.modulation, rtol=1e-12, atol=1e-9)
    assert ((fast64.phase >= 0) & (fast64.phase < 2 * np.pi)).all()
    fast32 = nstep_phase(frames, d)
    assert fast32.phase.dtype == np.float32
    err32 = _phase_error(fast32.phase, ref.phase)
    assert (err32 <= float32_phase_error_bound(frames, d)).all()
    assert err32.max() <= F32_FRINGE_PHASE_RAD  # fringes: the bound is ~1e-6 rad whatever the background
    np.testing.assert_allclose(fast32.modulation, ref.modulation, rtol=F32_MODULATION_RTOL, atol=1e-3)
    # and the decode is right: the noise-free phase within a few noise sigmas (sigma = sqrt(2/N) sigma_I / B)
    sigma = math.sqrt(2 / n) * 1.0 / 80.0
    if shifts is None:
        truth = np.mod(2 * np.pi * u / 23.0, 2 * np.pi)
        assert np.sqrt(np.mean(_phase_error(ref.phase, truth) ** 2)) < 1.3 * sigma + 0.003


@pytest.mark.parametrize(("n", "dtype"), [(3, np.uint8), (5, np.float32), (8, np.uint16), (6, np.float64)])
def test_float32_phase_error_bound_holds_off_fringes(n, dtype):
    """On random frames (modulation down in the noise) the float32 error grows, but stays inside the bound."""
    rng = np.random.default_rng(SEED + 17 * n)
    hi = 65535 if dtype == np.uint16 else 255
    frames = rng.uniform(0, hi, (n, 80, 120)).astype(dtype)
    d = np.sort(rng.uniform(0, 2 * np.pi, n)) if n == 6 else None
    err = _phase_error(nstep_phase(frames, d).phase, nstep_phase_numpy(frames, d).phase)
    bound = float32_phase_error_bound(frames, d)
    assert (err <= bound).all()
    assert np.median(err / bound) < 0.5  # and the bound is not vacuous


def test_nstep_phase_nan_and_outputs():
    rng = np.random.default_rng(SEED)
    frames = _fringes(np.ones((4, 5)), 10.0, 4, rng, dtype=np.float64)
    frames[2, 1, 1] = np.nan
    out = np.empty((4, 5), np.float64)
    maps = nstep_phase(frames, phase_out=out, modulation_out=np.empty((4, 5), np.float32))
    assert maps.phase is out
    assert np.isnan(out[1, 1]) and np.isfinite(np.delete(out.ravel(), 6)).all()
    with pytest.raises(ShapeError):
        nstep_phase(frames, phase_out=np.empty((3, 5)))
    with pytest.raises(InputError, match="shifts"):
        nstep_phase(frames, np.zeros(4))
    with pytest.raises(ShapeError):
        nstep_phase(frames[0])


def test_nstep_phase_agrees_with_decode_phase_module():
    phase_mod = pytest.importorskip("lightscan.decode.phase")
    if not hasattr(phase_mod, "wrapped_phase"):
        pytest.skip("decode/phase.py has no wrapped_phase yet")
    rng = np.random.default_rng(SEED)
    u = np.add.outer(np.arange(CAM_H) * 0.3, np.arange(CAM_W) * 1.7)
    for n in (3, 4, 7):
        frames = _fringes(u, 19.0, n, rng)
        shifts = 2 * np.pi * np.arange(n) / n
        ref = phase_mod.wrapped_phase(frames, shifts)
        fast = nstep_phase(frames, shifts, dtype=np.float64)
        assert _phase_error(fast.phase, ref.phase).max() <= FAST_ATAN2_MAX_ERROR_RAD + F64_ROUNDING_RAD
        np.testing.assert_allclose(fast.modulation, ref.modulation, rtol=1e-9)


@pytest.mark.parametrize(
    ("method", "n", "pitch_f", "pitch_2", "dtype"),
    [
        ("heterodyne", 4, 20.0, 21.0, np.uint8),
        ("cue", 3, 16.0, 400.0, np.uint8),
        ("heterodyne", 3, 24.0, 25.5, np.float32),
    ],
)
def test_two_level_unwrap(method, n, pitch_f, pitch_2, dtype):
    extent = 400.0
    rng = np.random.default_rng(SEED + 7)
    u = np.add.outer(np.arange(CAM_H) * 0.8, np.arange(CAM_W) * 4.3) - 3.0  # some pixels off the projector (u < -0.5)
    frames = np.concatenate([_fringes(u, pitch_f, n, rng, dtype=dtype), _fringes(u, pitch_2, n, rng, dtype=dtype)])
    off = (u < -0.5) | (u > extent - 0.5)  # no projector light there: ambient only
    frames[:, off] = 30
    frames[:, 40:50, 5:15] = (
        frames[:, 40:50, 5:15] // 32 if dtype == np.uint8 else frames[:, 40:50, 5:15] / 32
    )  # low modulation
    kw = dict(n_steps=n, pitch_fine_px=pitch_f, pitch_second_px=pitch_2, extent_px=extent, method=method)
    kw["min_modulation_dn"] = 10.0
    ref = unwrap_two_level_numpy(frames, **kw)
    fast = unwrap_two_level(frames, dtype=np.float64, **kw)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    # the coordinate error of the fast atan2 is its phase error times pitch / 2 pi
    tol = (FAST_ATAN2_MAX_ERROR_RAD + F64_ROUNDING_RAD) * pitch_f / (2 * np.pi) + 1e-9
    np.testing.assert_allclose(fast.coord_px[fast.valid], ref.coord_px[ref.valid], rtol=0, atol=tol)
    assert np.isnan(fast.coord_px[~fast.valid]).all()
    # the unwrapping is right: every valid pixel within 1 px of the truth, no period errors, masks where they belong
    assert np.abs(ref.coord_px[ref.valid] - u[ref.valid]).max() < 1.0
    assert not ref.valid[40:50, 5:15].any()
    assert not ref.valid[off].any()
    inside = (u > 2) & (u < extent - 3)
    inside[40:50, 5:15] = False
    assert ref.valid[inside].mean() > 0.99
    fast32 = unwrap_two_level(frames, **kw)  # float32 arithmetic
    assert fast32.coord_px.dtype == np.float32
    ties = _near_tie(frames, kw, extent)
    assert ties.mean() < 0.01
    np.testing.assert_array_equal(fast32.valid[~ties], ref.valid[~ties])
    both = fast32.valid & ref.valid
    np.testing.assert_allclose(fast32.coord_px[both], ref.coord_px[both], rtol=0, atol=F32_COORD_PX)
    assert np.isnan(fast32.coord_px[~fast32.valid]).all()


def test_two_level_errors():
    frames = np.zeros((8, 4, 4), np.uint8)
    with pytest.raises(InputError, match="cover"):
        unwrap_two_level(frames, n_steps=4, pitch_fine_px=10, pitch_second_px=11, extent_px=1000)
    with pytest.raises(InputError, match="pitch_second_px"):
        unwrap_two_level(frames, n_steps=4, pitch_fine_px=10, pitch_second_px=9, extent_px=10)
    with pytest.raises(ShapeError):
        unwrap_two_level(frames, n_steps=3, pitch_fine_px=10, pitch_second_px=1000, extent_px=100, method="cue")
    with pytest.raises(InputError, match="method"):
        unwrap_two_level(frames, n_steps=4, pitch_fine_px=10, pitch_second_px=1000, extent_px=100, method="gray")


def test_two_level_plan_form_equals_keyword_form():
    from lightscan.decode.kernels import two_level_plan

    rng = np.random.default_rng(SEED + 9)
    u = np.add.outer(np.arange(CAM_H) * 0.8, np.arange(CAM_W) * 4.3)
    frames = np.concatenate([_fringes(u, 20.0, 4, rng), _fringes(u, 21.0, 4, rng)])
    kw = dict(n_steps=4, pitch_fine_px=20.0, pitch_second_px=21.0, extent_px=400.0, method="heterodyne")
    plan = two_level_plan(**kw)
    for dt in (np.float32, np.float64):
        a = unwrap_two_level(frames, dtype=dt, **kw)
        b = unwrap_two_level(frames, plan, dtype=dt)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.coord_px, b.coord_px)
        np.testing.assert_array_equal(a.modulation, b.modulation)
    with pytest.raises(InputError, match="not both"):
        unwrap_two_level(frames, plan, n_steps=4)
    with pytest.raises(InputError, match="plan"):
        unwrap_two_level(frames)


def test_warm_up_reports_times():
    times = warm_up((np.uint8, np.uint16))
    assert set(times) == {
        "gray", "gray_into", "gray_stream", "phase", "unwrap", "phase_codecs", "triangulate", "tables", "points", "total"
    }  # fmt: skip
    assert set(warm_up((np.uint8,), groups=("gray", "triangulate"))) == {"gray", "triangulate", "total"}
    with pytest.raises(InputError, match="groups"):
        warm_up((np.uint8,), groups=("everything",))
    assert all(t >= 0 for t in times.values())
    with pytest.raises(InputError):
        warm_up((np.int8,))


def test_public_names():
    for name in kernels.__all__:
        assert hasattr(kernels, name), name


# ---------------------------------------------------------------------------------------------------------------
# captures -> points (fused) against decode -> triangulate
# ---------------------------------------------------------------------------------------------------------------

#: Fused float32 arithmetic: float32 rounding of u (~6e-5 px at 1000 px) plus the float32 atan2 (3e-7 rad x pitch / 2 pi).
F32_COORD_PX = 1.5e-4
#: ... and of the depth (the denominator's cancellation: ~1e-6 relative).
F32_DEPTH_RELATIVE = 2e-6
#: A pixel may flip between the float32 and the float64 masks only this close to a threshold (periods, DN, px).
TIE_PERIODS, TIE_DN, TIE_PX = 1e-4, 1e-3, 1e-3


def _points_setup(n: int, method: str, rng):
    from lightscan.geometry.grid_triangulate import GridTriangulationTable
    from lightscan.sim.default_rig import default_rig_model

    rig = default_rig_model(camera_size=ImageSize(320, 240), projector_size=ImageSize(400, 250))
    cam = rig.cameras[0]
    grid = cam.pixel_grid()
    depth = 470.0 + 40.0 * grid[..., 0] / 320 + 20.0 * np.sin(grid[..., 1] / 17.0)
    u = rig.projector.project(rig.proj_from_cam(0).apply(cam.unproject(grid, depth)))[..., 0]
    pitch_f, pitch_2 = (16.0, 400.0) if method == "cue" else (20.0, 21.0)
    frames = np.concatenate([_fringes(u, pitch_f, n, rng), _fringes(u, pitch_2, n, rng)])
    frames[:, 100:120, 30:60] //= 16  # a dark patch: low modulation
    kw = dict(n_steps=n, pitch_fine_px=pitch_f, pitch_second_px=pitch_2, method=method, min_modulation_dn=10.0)
    return rig, GridTriangulationTable.build(rig), frames, kw


def _mm_per_px(rig) -> float:
    """Point motion bound (mm) per px of ray or projector-coordinate error: 1.25 z^2 / (f b) at 560 mm."""
    f = min(rig.cameras[0].matrix[0, 0], rig.projector.matrix[0, 0])
    return 1.25 * 560.0**2 / (f * np.linalg.norm(rig.proj_from_cam(0).translation_mm))


def _near_tie(frames, kw, extent) -> np.ndarray:
    """Pixels whose float64 unwrapping lies within float32 rounding of one of its thresholds."""
    n = kw["n_steps"]
    fine, second = nstep_phase_numpy(frames[:n]), nstep_phase_numpy(frames[n:])
    pf, p2 = kw["pitch_fine_px"], kw["pitch_second_px"]
    if kw["method"] == "heterodyne":
        phc, pc = np.mod(fine.phase - second.phase, 2 * np.pi), pf * p2 / (p2 - pf)
    else:
        phc, pc = second.phase, p2
    uc, uf = phc * pc / (2 * np.pi), fine.phase * pf / (2 * np.pi)
    u = uf + np.floor((uc - uf) / pf + 0.5) * pf
    err = (uc - u) / pf
    mm = kw["min_modulation_dn"]
    return (
        (np.abs(np.abs(err) - 0.25) < TIE_PERIODS)
        | (np.abs(np.minimum(fine.modulation, second.modulation) - mm) < TIE_DN)
        | (np.abs(u + 0.5) < TIE_PX)
        | (np.abs(u - (extent - 0.5)) < TIE_PX)
        | (np.abs(np.mod((uc - uf) / pf + 0.5 + TIE_PERIODS, 1.0)) < 2 * TIE_PERIODS)  # the period choice
    )


@pytest.mark.parametrize(("n", "method"), [(3, "cue"), (4, "heterodyne")])
def test_phase_to_points_equals_decode_then_triangulate(n, method):
    from lightscan.geometry import triangulate
    from lightscan.geometry.fast_triangulate import TriangulationTable

    rng = np.random.default_rng(SEED + n)
    rig, table, frames, kw = _points_setup(n, method, rng)
    extent = rig.projector.size.width
    un = unwrap_two_level(frames, extent_px=extent, dtype=np.float64, **kw)
    corr = Correspondence(un.coord_px, None, un.valid, rig.projector.size)
    ref = triangulate(corr, rig, 0, method="u", projector_distortion="exact")
    assert ref.valid.mean() > 0.8
    assert not ref.valid[100:120, 30:60].any()
    mm_px = _mm_per_px(rig)
    bound_mm = mm_px * (table.max_ray_error_px + table.max_correction_error_px)
    assert bound_mm < 0.05  # this small camera (f = 625 px) is coarse; at 1920x1200 the bound is < 1e-3 mm
    # float64 arithmetic: the very mask of unwrap_two_level + triangulate, points within the grid's error
    ties = _near_tie(frames, kw, extent)
    assert ties.mean() < 1e-3  # the allowance is a handful of pixels, not a loophole
    fused = phase_to_points(frames, table, dtype=np.float64, compute_dtype=np.float64, **kw)
    assert fused.frame == "world" and fused.points_mm.dtype == np.float64
    assert not ((fused.valid != ref.valid) & ~ties).any()
    ref_valid = ref.valid & fused.valid
    diff = np.linalg.norm(fused.points_mm[ref_valid] - ref.points_mm[ref_valid], axis=-1)
    assert diff.max() <= bound_mm
    assert np.isnan(fused.points_mm[~fused.valid]).all()
    # the same arithmetic unfused: the grid table's own kernel on the decoded coordinate
    unfused = table.points(un.coord_px, un.valid, dtype=np.float64)
    np.testing.assert_array_equal(unfused.valid, ref.valid)
    assert np.abs(unfused.points_mm[ref_valid] - fused.points_mm[ref_valid]).max() < 1e-9
    # the per-pixel TriangulationTable path (decode -> table): the same within both tables' errors
    per_pixel = TriangulationTable.build(rig).points(un.coord_px, un.valid)
    np.testing.assert_array_equal(per_pixel.valid, ref.valid)
    dpp = np.linalg.norm(fused.points_mm[ref_valid] - per_pixel.points_mm[ref_valid], axis=-1)
    assert dpp.max() <= bound_mm + mm_px * TriangulationTable.build(rig).max_fit_error_px
    # float32 arithmetic and points (the real-time default): masks differ at most at threshold ties
    fast = phase_to_points(frames, table, **kw)
    assert fast.points_mm.dtype == np.float32
    assert not ((fast.valid != ref.valid) & ~ties).any()
    both = fast.valid & ref.valid
    d32 = np.linalg.norm(fast.points_mm[both] - ref.points_mm[both], axis=-1)
    assert d32.max() <= bound_mm + mm_px * F32_COORD_PX + 560.0 * F32_DEPTH_RELATIVE


def test_phase_to_points_out_and_errors():
    from lightscan.geometry import PointMap
    from lightscan.geometry.fast_triangulate import TriangulationTable

    rng = np.random.default_rng(SEED)
    rig, table, frames, kw = _points_setup(3, "cue", rng)
    out = PointMap(np.empty((240, 320, 3), np.float32), np.empty((240, 320), bool), "world")
    assert phase_to_points(frames, table, out=out, **kw) is out
    np.testing.assert_array_equal(out.valid, phase_to_points(frames, table, **kw).valid)
    with pytest.raises(InputError, match="table"):
        phase_to_points(frames, TriangulationTable.build(rig), **kw)
    with pytest.raises(Exception, match="320x240"):
        phase_to_points(frames[:, :100], table, **kw)
    with pytest.raises(InputError, match="compute_dtype"):
        phase_to_points(frames, table, compute_dtype=np.int32, **kw)
    with pytest.raises(InputError, match="dtype"):
        phase_to_points(frames, table, dtype=np.int32, **kw)
    with pytest.raises(ShapeError):
        phase_to_points(frames[:5], table, **kw)
    with pytest.raises(InputError, match="cover"):
        phase_to_points(frames, table, **{**kw, "pitch_second_px": 100.0})
