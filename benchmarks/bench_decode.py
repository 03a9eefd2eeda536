"""Decode / triangulate benchmark: lightscan's kernels vs its NumPy reference, OpenCV, fringes and the memory floor.

Run (from the repository root)::

    .venv/bin/python -m benchmarks                     # 1920x1200, best of 5
    .venv/bin/python benchmarks/bench_decode.py --size 1920x1200 --repeat 7
    lightscan bench --size 1920x1200 --repeat 5        # the same suite through the CLI

Options: ``--size WxH`` (camera), ``--repeat N`` (best of N), ``--no-peers`` (skip OpenCV and
fringes), ``--skip-slow`` (skip OpenCV's spatial unwrapping, ~15 s at full size).

What is measured, in one run, on the same synthetic captures (``benchmarks/synthetic.py``:
the codecs' own frames through a simple camera model of the default rig, uint8):

- **gray**: 22 frames (10-bit Gray code + inverses + white/black, projector 1024x768) ->
  column map + mask. lightscan's fused kernel (float32 map into preallocated arrays, the
  real-time form), ``decode_gray_fast`` (a full Correspondence, allocated), the streaming
  decoder's last step, the NumPy reference ``GrayCodeCodec.decode``, and OpenCV's
  ``GrayCodePattern.decode``. OpenCV decodes only stereo pairs: it is given two cameras
  (the second a shifted copy) and its time is halved for a per-camera figure; it also
  decodes rows, i.e. 40 pattern frames per camera where lightscan reads 20.
- **phase**: 4-step (and 3-step) phase + modulation, float32 outputs preallocated, against
  the NumPy reference and OpenCV ``SinusoidalPattern`` PSP (3-step) ``computePhaseMap``
  and ``unwrapPhaseMap`` (spatial; once).
- **heterodyne**: two-frequency 4-step, one axis (columns), on the frames ``fringes``
  encodes itself (noise added); lightscan's fused kernel vs its NumPy reference and
  ``fringes.Fringes.decode``.
- **point map**: 3-step fringes + a 3-step phase cue -> 3D points. The real-time path is
  ``phase_to_points`` (one fused pass from the 6 frames to float32 points + mask, with the
  coarse-grid ``GridTriangulationTable``; float32 arithmetic, and float64 for comparison);
  the old unfused path (``unwrap_two_level`` -> u map -> per-pixel ``TriangulationTable``,
  float64 points) and the NumPy path (``unwrap_two_level_numpy`` + ``triangulate``) are kept
  as comparisons, and the fused points are checked against ``triangulate`` (exact) in mm.
- **product path**: captures in memory -> point map through
  ``lightscan.scan.workflow.captures_to_pointmap`` (the codec's default compiled decode, then
  the calibration's cached grid table; what ``lightscan scan`` and ``reconstruct`` run), for
  Gray (22 frames), heterodyne 4-step x 3 frequencies on u and on u+v, and 3-step + 3-step cue,
  beside the same kernels called directly with prepared arguments and reused outputs, and the
  memory floor; the note gives product / kernel.
- **floor** (``benchmarks/floor.py``): for each task, the time to read its inputs plus the
  time to write its outputs into preallocated arrays, each the fastest of a parallel
  64-bit-word loop and NumPy's own (``max`` / ``fill``), best of N. ``x floor`` is time /
  floor. For the Gray and phase kernels the kernel and its floor are timed in
  alternation, round by round, so a slow spell of the machine slows both alike. Non-temporal stores, which no kernel uses, write faster still: the suite notes
  that stricter floor for the phase task.
- **memory**: tracemalloc peak of a full Gray scan (captures -> Correspondence ->
  PointMap) against the size of its inputs + outputs.

Times are the best of ``repeat`` runs (``max(3 repeat, 10)`` for tasks under 50 ms, and for
the floors) after one untimed warm-up call (compilation is reported by ``warm_up``). The machine may be shared: best-of-N reduces, but does not remove,
the noise.
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

if __package__ in (None, ""):  # run as a script: make ``benchmarks`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import floor as _floor
from benchmarks.synthetic import capture_binary, capture_fringes, make_view
from lightscan._core.correspondence import Correspondence
from lightscan._core.types import ImageSize
from lightscan.decode import kernels as K
from lightscan.geometry import PointMap, triangulate
from lightscan.geometry.fast_triangulate import TriangulationTable
from lightscan.geometry.grid_triangulate import GridTriangulationTable
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams

__all__ = ["BenchResult", "Row", "Target", "main", "render", "run_suite"]

DEFAULT_CAMERA = ImageSize(1920, 1200)
PROJECTOR = ImageSize(1024, 768)  # 10 bits per axis: 2 x 10 + 2 = 22 Gray frames with inverses
PITCH_PX = 16.0  # fine fringes: 64 periods over the projector
PITCH_CUE_FINE_PX = 32.0  # fine fringes of the phase-cue pair: 32 periods (3-step noise x 1024/32 stays < 1/4 period)
SEED = 6


@dataclass(frozen=True)
class Row:
    """One measurement: ``time_s`` (best of N), the floor of its task, an optional peer to compare with."""

    group: str
    name: str
    time_s: float | None
    floor_s: float | None = None
    peer: str | None = None  # name of the row this one is compared with (same group)
    note: str = ""


@dataclass(frozen=True)
class Target:
    """One target figure of the suite, measured."""

    text: str
    value: str
    met: bool | None  # None: not measured (peer missing)


@dataclass
class BenchResult:
    camera_size: ImageSize
    repeat: int
    rows: list[Row] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def time(self, group: str, name: str) -> float | None:
        for r in self.rows:
            if r.group == group and r.name == name:
                return r.time_s
        return None


def memory_floor(inputs: list[np.ndarray], outputs: list[np.ndarray], repeat: int) -> float:
    """:func:`benchmarks.floor.memory_floor`, best of ``max(3 repeat, 10)`` (floors are short)."""
    return _floor.memory_floor(inputs, outputs, max(3 * repeat, 10))


def best_of(fn: Callable[[], object], repeat: int, warm: bool = True) -> float:
    """Best wall time of ``repeat`` calls (after one untimed call when ``warm``).

    Calls faster than 50 ms are repeated ``max(3 repeat, 10)`` times instead: on a shared
    machine the best of a few runs of a short task is still often a disturbed one.
    """
    if warm:
        fn()
    best = math.inf
    t = time.perf_counter()
    fn()
    best = time.perf_counter() - t
    n = max(3 * repeat, 10) if best < 0.05 else repeat
    for _ in range(n - 1):
        gc.collect()
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


# --- the suite ----------------------------------------------------------------------------------------------------


def _gray(res: BenchResult, view, rng, repeat: int, peers: bool) -> None:
    g = "gray 22 frames"
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="u"))
    assert codec.n_frames == 22
    caps = capture_binary(view, codec.generate(), rng)
    h, w = view.shape
    coords = np.empty((1, h, w), np.float32)
    valid = np.empty((h, w), bool)
    t, floor = _floor.timed_with_floor(
        lambda: K.decode_gray_into(codec, caps, coords, valid), [caps], [coords, valid], max(6 * repeat, 20)
    )
    res.rows.append(Row(g, "memory floor (read 22 frames, write u f32 + mask)", floor, floor))
    res.rows.append(Row(g, "lightscan kernel (u f32 + mask, preallocated)", t, floor, "OpenCV GrayCodePattern.decode"))
    full_out = [np.empty((h, w)), np.empty((h, w), bool), np.empty((h, w), np.float32), np.empty((h, w), np.float32)]
    floor_full = memory_floor([caps], full_out, repeat)
    t = best_of(lambda: K.decode_gray_fast(codec, caps), repeat)
    res.rows.append(
        Row(g, "lightscan decode_gray_fast (Correspondence f64 + quality, allocated)", t, floor_full,
            "OpenCV GrayCodePattern.decode", "floor of its 4 outputs")
    )  # fmt: skip

    def stream_last() -> float:
        s = K.StreamingGrayDecoder(codec)
        for f in caps[:-1]:
            s.push(f)
        t0 = time.perf_counter()
        s.push(caps[-1])
        s.result()
        return time.perf_counter() - t0

    stream_last()
    t_last = min(stream_last() for _ in range(repeat))
    res.rows.append(Row(g, "lightscan streaming: last push -> result", t_last, None, None, "frames folded on arrival"))
    t = best_of(lambda: codec.decode(caps, backend="numpy"), max(1, min(repeat, 3)), warm=False)
    res.rows.append(
        Row(g, "lightscan NumPy reference (GrayCodeCodec.decode)", t, floor_full, "OpenCV GrayCodePattern.decode")
    )
    res.rows.append(
        _opencv_gray(view, rng, repeat)
        if peers
        else Row(g, "OpenCV GrayCodePattern.decode", None, note="skipped (--no-peers)")
    )


def _opencv_gray(view, rng, repeat: int) -> Row:
    g = "gray 22 frames"
    name = "OpenCV GrayCodePattern.decode"
    try:
        import cv2

        sl = cv2.structured_light
    except (ImportError, AttributeError):
        return Row(g, name, None, note="skipped: cv2.structured_light not installed (opencv-contrib)")
    pattern = sl.GrayCodePattern.create(PROJECTOR.width, PROJECTOR.height)
    _ok, images = pattern.generate()
    frames = np.stack(images)
    black = np.zeros(PROJECTOR.shape, np.uint8)
    white = np.full(PROJECTOR.shape, 255, np.uint8)
    cam1 = capture_binary(view, np.concatenate([frames, white[None], black[None]]), rng)
    # second camera of the pair: the same view shifted by 8 px (a disparity)
    cam2 = np.roll(cam1, 8, axis=2)
    pat = [list(cam1[:-2]), list(cam2[:-2])]
    whites = [cam1[-2], cam2[-2]]
    blacks = [cam1[-1], cam2[-1]]
    t = best_of(lambda: pattern.decode(pat, blackImages=blacks, whiteImages=whites), max(1, min(repeat, 3)))
    return Row(g, name, t / 2, None, None, f"stereo pair / 2; {len(frames)} pattern frames per camera (cols + rows)")


def _phase(res: BenchResult, view, rng, repeat: int, peers: bool, skip_slow: bool) -> None:
    g = "phase + modulation"
    h, w = view.shape
    phase = np.empty((h, w), np.float32)
    mod = np.empty((h, w), np.float32)
    for n in (4, 3):
        caps = capture_fringes(view, PITCH_PX, n, rng)
        t, floor = _floor.timed_with_floor(
            lambda caps=caps: K.nstep_phase(caps, phase_out=phase, modulation_out=mod),
            [caps],
            [phase, mod],
            max(6 * repeat, 20),
        )
        res.rows.append(Row(g, f"memory floor {n}-step (read {n}, write phase + B f32)", floor, floor))
        if n == 4:
            reps = max(3 * repeat, 10)
            strict = _floor.read_time([caps], reps) + _floor.write_time_streaming([phase, mod], reps)
            res.notes.append(
                f"4-step phase: with non-temporal stores (no kernel here uses them) the floor would be "
                f"{strict * 1e3:.2f} ms instead of {floor * 1e3:.2f} ms; the kernel is {t / strict:.2f}x that"
            )
        res.rows.append(
            Row(g, f"lightscan kernel {n}-step", t, floor, "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)")
        )
        t = best_of(lambda caps=caps: K.nstep_phase_numpy(caps), max(1, min(repeat, 3)), warm=False)
        res.rows.append(
            Row(
                g,
                f"lightscan NumPy reference {n}-step",
                t,
                floor,
                "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)",
            )
        )
    try:
        from lightscan.decode.phase import wrapped_phase

        caps = capture_fringes(view, PITCH_PX, 4, rng)
        shifts = 2 * np.pi * np.arange(4) / 4
        t = best_of(lambda: wrapped_phase(caps, shifts), max(1, min(repeat, 3)), warm=False)
        res.rows.append(
            Row(
                g,
                "decode.phase.wrapped_phase 4-step (NumPy reference)",
                t,
                None,
                "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)",
            )
        )
    except Exception as exc:  # the module is being written in parallel; its absence is not an error here
        res.notes.append(f"decode.phase.wrapped_phase not measured ({type(exc).__name__})")
    if not peers:
        res.rows.append(
            Row(g, "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)", None, note="skipped (--no-peers)")
        )
        return
    try:
        import cv2

        params = cv2.structured_light_SinusoidalPattern_Params()
    except (ImportError, AttributeError):
        res.rows.append(
            Row(
                g,
                "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)",
                None,
                note="skipped: no cv2.structured_light",
            )
        )
        return
    params.width = PROJECTOR.width
    params.height = PROJECTOR.height
    params.nbrOfPeriods = int(PROJECTOR.width / PITCH_PX)
    params.shiftValue = float(2 * np.pi / 3)
    params.methodId = cv2.structured_light.PSP
    params.horizontal = False
    params.setMarkers = False
    pattern = cv2.structured_light.SinusoidalPattern_create(params)
    _ok, images = pattern.generate()
    caps = capture_binary(view, np.stack(images), rng)
    imgs = list(caps)
    t = best_of(lambda: pattern.computePhaseMap(imgs), max(1, min(repeat, 3)))
    res.rows.append(Row(g, "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)", t, None))
    if skip_slow:
        res.rows.append(Row(g, "OpenCV SinusoidalPattern.unwrapPhaseMap (spatial)", None, note="skipped (--skip-slow)"))
        return
    wrapped, shadow = pattern.computePhaseMap(imgs)
    t0 = time.perf_counter()
    pattern.unwrapPhaseMap(wrapped, (w, h), shadowMask=shadow)
    res.rows.append(
        Row(g, "OpenCV SinusoidalPattern.unwrapPhaseMap (spatial)", time.perf_counter() - t0, None, None, "once")
    )


def _heterodyne(res: BenchResult, size: ImageSize, rng, repeat: int, peers: bool) -> None:
    g = "two-frequency heterodyne, 4-step, one axis"
    h, w = size.shape
    n_periods = max(2, min(20, w // 16))
    p1, p2 = w / n_periods, w / (n_periods - 1)
    frames = _fringes_frames(size, n_periods)
    source = "fringes.encode()" if frames is not None else "synthetic (fringes absent)"
    if frames is None:
        x = np.broadcast_to(np.arange(w, dtype=np.float64), (h, w))
        k = np.arange(4)[:, None, None]
        frames = np.concatenate([127.5 * (1 + np.cos(2 * np.pi * x / p - 2 * np.pi * k / 4)) for p in (p1, p2)])
    noisy = np.clip(np.rint(10 + 0.9 * frames.astype(np.float32) + rng.normal(0, 1.5, frames.shape)), 0, 255)
    caps = noisy.astype(np.uint8)
    coord = np.empty((h, w), np.float32)
    mod = np.empty((h, w), np.float32)
    valid = np.empty((h, w), bool)
    floor = memory_floor([caps], [coord, mod, valid], repeat)
    res.rows.append(Row(g, "memory floor (read 8, write u + B f32 + mask)", floor, floor))
    kw = dict(n_steps=4, pitch_fine_px=p1, pitch_second_px=p2, extent_px=w, method="heterodyne")
    t = best_of(lambda: K.unwrap_two_level(caps, coord_out=coord, modulation_out=mod, valid_out=valid, **kw), repeat)
    res.rows.append(Row(g, "lightscan kernel", t, floor, "fringes.Fringes.decode", f"frames: {source}"))
    out = K.unwrap_two_level(caps, **kw)
    err = np.abs(out.coord_px[out.valid] - np.arange(w)[None, :].repeat(h, 0)[out.valid])
    res.notes.append(
        f"heterodyne: {100 * out.valid.mean():.2f} % valid, max |u - truth| = {err.max():.3f} px (pitches {p1:.1f}/{p2:.1f} px)"
    )
    t = best_of(lambda: K.unwrap_two_level_numpy(caps, **kw), max(1, min(repeat, 3)), warm=False)
    res.rows.append(Row(g, "lightscan NumPy reference", t, floor, "fringes.Fringes.decode"))
    if not peers:
        res.rows.append(Row(g, "fringes.Fringes.decode", None, note="skipped (--no-peers)"))
        return
    f = _fringes_instance(size, n_periods)
    if f is None:
        res.rows.append(
            Row(g, "fringes.Fringes.decode", None, note="skipped: fringes not installed (pip install '.[bench]')")
        )
        return
    fr_in = caps.reshape(caps.shape[0], h, w, 1)
    t = best_of(lambda: f.decode(fr_in), max(1, min(repeat, 3)))  # the untimed first call compiles
    res.rows.append(Row(g, "fringes.Fringes.decode", t, None, None, "threads: all; unwrap=True"))


def _fringes_instance(size: ImageSize, n_periods: int):
    try:
        import fringes
    except ImportError:
        return None
    logging.getLogger("fringes").setLevel(logging.ERROR)
    f = fringes.Fringes()
    f.X, f.Y = size.width, size.height
    f.axes = (1,)  # columns
    f.K = 2
    f.N = 4
    f.p0 = 0.0
    f.v = (float(n_periods), float(n_periods - 1))
    return f


def _fringes_frames(size: ImageSize, n_periods: int) -> np.ndarray | None:
    f = _fringes_instance(size, n_periods)
    if f is None:
        return None
    return np.asarray(f.encode()).reshape(-1, size.height, size.width)


def _pointmap(res: BenchResult, view, rng, repeat: int) -> None:
    g = "captures -> point map (3-step + 3-step cue)"
    h, w = view.shape
    caps = np.concatenate(
        [capture_fringes(view, PITCH_CUE_FINE_PX, 3, rng), capture_fringes(view, PROJECTOR.width, 3, rng)]
    )
    grid = GridTriangulationTable.build(view.rig, 0, "u")
    table = TriangulationTable.build(view.rig, 0, "u")
    coord = np.empty((h, w), np.float32)
    mod = np.empty((h, w), np.float32)
    valid = np.empty((h, w), bool)
    pm = PointMap(np.empty((h, w, 3)), np.empty((h, w), bool), "world")
    pm32 = PointMap(np.empty((h, w, 3), np.float32), np.empty((h, w), bool), "world")
    kw = dict(
        n_steps=3,
        pitch_fine_px=PITCH_CUE_FINE_PX,
        pitch_second_px=float(PROJECTOR.width),
        extent_px=PROJECTOR.width,
        method="cue",
    )
    kw_pts = {k: v for k, v in kw.items() if k != "extent_px"}

    def fused() -> None:
        K.phase_to_points(caps, grid, out=pm32, **kw_pts)

    def unfused() -> None:
        K.unwrap_two_level(caps, coord_out=coord, modulation_out=mod, valid_out=valid, **kw)
        table.points(coord, valid, out=pm)

    floor = memory_floor([caps], [pm32.points_mm, pm32.valid], repeat)
    res.rows.append(Row(g, "memory floor (read 6, write points f32 + mask)", floor, floor))
    t = best_of(fused, 3 * repeat)
    res.rows.append(
        Row(g, "lightscan fused phase_to_points (f32 points + mask)", t, floor,
            "lightscan NumPy (unwrap + triangulate)",
            f"{1 / t:.0f} point maps/s; grid table {grid.nbytes / 1e6:.2f} MB (step {grid.step_px} px)")
    )  # fmt: skip
    t64 = best_of(lambda: K.phase_to_points(caps, grid, out=pm32, compute_dtype=np.float64, **kw_pts), repeat)
    res.rows.append(
        Row(g, "  same, float64 arithmetic", t64, floor, "lightscan NumPy (unwrap + triangulate)",
            f"{1 / t64:.0f} point maps/s")
    )  # fmt: skip
    floor64 = memory_floor([caps], [pm.points_mm, pm.valid], repeat)
    t = best_of(unfused, repeat)
    res.rows.append(
        Row(g, "lightscan unfused (unwrap + TriangulationTable, f64 points)", t, floor64,
            "lightscan NumPy (unwrap + triangulate)", f"{1 / t:.0f} point maps/s; vs its own floor")
    )  # fmt: skip
    t_un = best_of(lambda: K.unwrap_two_level(caps, coord_out=coord, modulation_out=mod, valid_out=valid, **kw), repeat)
    res.rows.append(Row(g, "  of which unwrap_two_level (u, B f32 + mask)", t_un, None))
    t_tri = best_of(lambda: table.points(coord, valid, out=pm), repeat)
    res.rows.append(
        Row(
            g, "  of which TriangulationTable.points", t_tri, None, None, f"per-pixel table {table.nbytes / 1e6:.0f} MB"
        )
    )
    t_grid = best_of(lambda: grid.points(coord, valid, out=pm32), repeat)
    res.rows.append(Row(g, "  GridTriangulationTable.points (f32 points) on that u", t_grid, None))
    truth = view.u_map
    err = np.abs(coord[valid] - truth[valid])
    res.notes.append(
        f"point map: {100 * valid.mean():.1f} % valid, {100 * view.lit.mean():.1f} % lit, "
        f"max |u - truth| = {err.max():.3f} px, period errors (> {PITCH_CUE_FINE_PX / 2:.0f} px): {int((err > PITCH_CUE_FINE_PX / 2).sum())}"
    )
    # accuracy of the fused path against the exact reference (same coordinates: unwrap in float64)
    un = K.unwrap_two_level(caps, dtype=np.float64, **kw)
    ref = triangulate(Correspondence(un.coord_px, None, un.valid, view.rig.projector.size), view.rig, 0, method="u")
    acc = []
    for cdt in (np.float32, np.float64):
        out = K.phase_to_points(caps, grid, compute_dtype=cdt, dtype=np.float64, **kw_pts)
        both = out.valid & ref.valid
        d = np.linalg.norm(out.points_mm[both] - ref.points_mm[both], axis=-1)
        acc.append(
            f"{np.dtype(cdt).name}: max {d.max():.1e} mm, mask differs at {int((out.valid != ref.valid).sum())} px"
        )
    noise_mm = float(np.nanmedian(np.linalg.norm(ref.points_mm - _truth_points(view), axis=-1)[ref.valid]))
    res.notes.append(
        f"fused vs triangulate(exact) on the same decode: {'; '.join(acc)}; grid build error: rays "
        f"{grid.max_ray_error_px:.1e} camera px, projector correction {grid.max_correction_error_px:.1e} px; "
        f"median |point - truth| from the phase noise: {noise_mm:.3f} mm"
    )

    def slow() -> None:
        out = K.unwrap_two_level_numpy(caps, **kw)
        corr = Correspondence(out.coord_px, None, out.valid, view.rig.projector.size)
        triangulate(corr, view.rig, 0, method="u")

    t = best_of(slow, 1, warm=False)
    res.rows.append(Row(g, "lightscan NumPy (unwrap + triangulate)", t, floor64))


def _product_cases(rng_view) -> list[tuple[str, object]]:
    from lightscan.patterns.registry import codec_from_name

    return [
        ("Gray 22 frames", GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="u"))),
        ("heterodyne 4-step x 3, u", codec_from_name("heterodyne", PROJECTOR, n_steps=4, axes="u")),
        ("heterodyne 4-step x 3, u+v", codec_from_name("heterodyne", PROJECTOR, n_steps=4, axes="uv")),
        ("3-step + 3-step cue, u", codec_from_name("phase_cue", PROJECTOR, n_steps=3, pitch_px=PITCH_CUE_FINE_PX)),
    ]


def _kernel_path(codec, caps: np.ndarray, rig) -> Callable[[], None]:
    """The same work as the product path with every argument prepared: decode kernels + grid kernel, outputs reused."""
    from lightscan.decode._kernels import phase_codec as _pc
    from lightscan.geometry.grid_triangulate import _grid_points_kernel, cached_table, n_blocks

    h, w = caps.shape[1:]
    table = cached_table(rig, 0, "u")
    tab = table.kernel_table()
    nb = n_blocks(h)
    points = np.empty((h, w, 3))
    pvalid = np.empty((h, w), bool)
    if isinstance(codec, GrayCodeCodec):
        coords = np.empty((1, h, w))
        valid = np.empty((h, w), bool)
        contrast = np.empty((h, w), np.float32)
        unc = np.empty((h, w), np.float32)

        def run() -> None:
            K.decode_gray_into(codec, caps, coords, valid, contrast, unc)
            _grid_points_kernel(coords[0], valid, True, *tab, nb, points, pvalid)

        return run
    plan = codec.decode_plan(caps.dtype)
    buf = K.PhaseDecodeBuffers.allocate(len(plan.axes), (h, w))
    bundles = [K._axis_bundles(a, plan.masks, plan.noise, False) for a in plan.axes]

    def run_phase() -> None:
        for a, (lv, uw, pm, noise, nbs) in enumerate(bundles):
            ok = buf.valid if a == 0 else buf.ok
            _pc.phase_axis_kernel(caps, lv, uw, pm, noise, nb, buf.coords[a], ok, buf.modulation, buf.sigma)
            _pc.neighbour_masks_kernel(buf.coords[a], ok, buf.modulation, nbs, nb, buf.ok_tmp, buf.local_max)
            if a == 0:
                np.multiply(buf.modulation, np.float32(2.0), out=buf.contrast)
                buf.uncertainty[...] = buf.sigma
            else:
                np.logical_and(buf.valid, ok, out=buf.valid)
                np.maximum(buf.uncertainty, buf.sigma, out=buf.uncertainty)
        _pc.invalidate_kernel(buf.coords, buf.valid, buf.uncertainty, nb)
        _grid_points_kernel(buf.coords[0], buf.valid, True, *tab, nb, points, pvalid)

    return run_phase


def _product(res: BenchResult, view, rng, repeat: int) -> None:
    """Captures in memory -> point map through ``captures_to_pointmap`` (what ``scan`` / ``reconstruct`` run)."""
    from lightscan.scan.workflow import captures_to_pointmap

    h, w = view.shape
    for label, codec in _product_cases(rng):
        g = f"product path: {label} -> points"
        caps = capture_binary(view, codec.generate(), rng)  # type: ignore[attr-defined]
        kernel = _kernel_path(codec, caps, view.rig)
        floor = memory_floor([caps], [np.empty((h, w, 3)), np.empty((h, w), bool)], repeat)
        t_prod = best_of(lambda codec=codec, caps=caps: captures_to_pointmap(codec, caps, view.rig), repeat)
        t_kern = best_of(kernel, repeat)
        res.rows.append(Row(g, "memory floor (read the frames, write f64 points + mask)", floor, floor))
        res.rows.append(Row(g, "kernels called directly (prepared arguments, outputs reused)", t_kern, floor))
        res.rows.append(
            Row(g, "captures_to_pointmap (decode + cached grid table, allocated)", t_prod, floor,
                note=f"{t_prod / t_kern:.2f}x the kernel path; {int(caps.shape[0])} frames")
        )  # fmt: skip


def _truth_points(view) -> np.ndarray:
    """The synthetic surface's points (world = camera frame) from the view's projector map, by triangulation."""
    corr = Correspondence(view.u_map, None, view.lit, view.rig.projector.size)
    return triangulate(corr, view.rig, 0, method="u").points_mm


def _memory(res: BenchResult, view, rng) -> None:
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="u"))
    caps = capture_binary(view, codec.generate(), rng)
    table = TriangulationTable.build(view.rig, 0, "u")
    h, w = view.shape
    outputs_bytes = h * w * (8 + 1 + 4 + 4) + h * w * (3 * 8 + 1)  # Correspondence + PointMap
    inputs_bytes = caps.nbytes + table.nbytes

    def pipeline_fast():
        corr = K.decode_gray_fast(codec, caps)
        return corr, table.points(corr.u_proj, corr.valid)

    def pipeline_numpy():
        corr = codec.decode(caps, backend="numpy")
        return corr, triangulate(corr, view.rig, 0, method="u")

    for label, fn in (("kernels", pipeline_fast), ("NumPy", pipeline_numpy)):
        fn()
        gc.collect()
        tracemalloc.start()
        result = fn()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        del result
        total = peak + inputs_bytes
        res.notes.append(
            f"peak memory, full Gray scan at {w}x{h} ({label}): {total / 1e6:.0f} MB "
            f"(inputs {inputs_bytes / 1e6:.0f} MB incl. the {table.nbytes / 1e6:.0f} MB table + outputs {outputs_bytes / 1e6:.0f} MB "
            f"= {(inputs_bytes + outputs_bytes) / 1e6:.0f} MB; ratio {total / (inputs_bytes + outputs_bytes):.2f})"
        )
        if label == "kernels":
            ratio = total / (inputs_bytes + outputs_bytes)
            res.targets.append(
                Target(
                    "peak memory of a full scan <= 2x (inputs + outputs)",
                    f"{total / 1e6:.0f} MB, {ratio:.2f}x",
                    ratio <= 2.0,
                )
            )


def _targets(res: BenchResult) -> None:
    def ratio(group, a, b):
        ta, tb = res.time(group, a), res.time(group, b)
        return None if ta is None or tb is None else tb / ta

    g = "gray 22 frames"
    t = res.time(g, "lightscan kernel (u f32 + mask, preallocated)")
    fl = res.time(g, "memory floor (read 22 frames, write u f32 + mask)")
    res.targets.append(
        Target("Gray 22 frames -> column map + mask within 2x the memory floor", f"{t / fl:.2f}x floor", t / fl <= 2)
    )
    r = ratio(g, "lightscan kernel (u f32 + mask, preallocated)", "OpenCV GrayCodePattern.decode")
    res.targets.append(
        Target(
            "Gray: >= 100x faster than OpenCV's decode per camera",
            "n/a" if r is None else f"{r:.0f}x",
            None if r is None else r >= 100,
        )
    )
    g = "phase + modulation"
    t = res.time(g, "lightscan kernel 4-step")
    fl = res.time(g, "memory floor 4-step (read 4, write phase + B f32)")
    res.targets.append(
        Target("4-step phase + modulation within 2x the memory floor", f"{t / fl:.2f}x floor", t / fl <= 2)
    )
    r = ratio(g, "lightscan kernel 4-step", "OpenCV SinusoidalPattern.computePhaseMap (PSP 3-step)")
    res.targets.append(
        Target(
            "4-step phase: >= 50x faster than OpenCV's PSP phase map",
            "n/a" if r is None else f"{r:.0f}x",
            None if r is None else r >= 50,
        )
    )
    g = "two-frequency heterodyne, 4-step, one axis"
    r = ratio(g, "lightscan kernel", "fringes.Fringes.decode")
    res.targets.append(
        Target(
            "heterodyne, one axis: >= 100x faster than fringes",
            "n/a" if r is None else f"{r:.0f}x",
            None if r is None else r >= 100,
        )
    )
    g = "captures -> point map (3-step + 3-step cue)"
    t = res.time(g, "lightscan fused phase_to_points (f32 points + mask)")
    res.targets.append(
        Target("captures -> point map, 3-step + cue: >= 100 point maps/s", f"{1 / t:.0f} /s", 1 / t >= 100)
    )
    for label, _codec in _product_cases(None):
        g = f"product path: {label} -> points"
        tp = res.time(g, "captures_to_pointmap (decode + cached grid table, allocated)")
        tk = res.time(g, "kernels called directly (prepared arguments, outputs reused)")
        if tp is not None and tk is not None:
            res.targets.append(
                Target(f"product path within 1.5x the kernel path: {label}", f"{tp / tk:.2f}x", tp / tk <= 1.5)
            )


def run_suite(
    camera_size: ImageSize = DEFAULT_CAMERA,
    repeat: int = 5,
    *,
    peers: bool = True,
    skip_slow: bool = False,
    progress: Callable[[str], None] | None = None,
) -> BenchResult:
    """Run every benchmark once (best of ``repeat`` each) and return the table rows and target checks."""
    say = progress or (lambda _msg: None)
    rng = np.random.default_rng(SEED)
    res = BenchResult(camera_size, repeat)
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    warm = K.warm_up((np.uint8,))
    res.notes.append(
        f"warm_up(): {warm['total']:.2f} s ({'cache filled' if warm['total'] < 5 else 'compiled: cold cache'}); "
        f"numba threads: {numba.get_num_threads()}"
    )
    say("synthetic captures")
    view = make_view(camera_size, PROJECTOR, rng)
    say("gray")
    _gray(res, view, rng, repeat, peers)
    say("phase")
    _phase(res, view, rng, repeat, peers, skip_slow)
    say("heterodyne")
    _heterodyne(res, camera_size, rng, repeat, peers)
    say("point map")
    _pointmap(res, view, rng, repeat)
    say("product path")
    _product(res, view, rng, repeat)
    say("memory")
    _memory(res, view, rng)
    _targets(res)
    load_end = os.getloadavg()
    res.notes.append(
        f"suite time {time.perf_counter() - t0:.1f} s; load average (1, 5, 15 min) at start "
        f"{', '.join(f'{x:.2f}' for x in load_start)}, at end {', '.join(f'{x:.2f}' for x in load_end)} "
        f"on {os.cpu_count()} CPUs"
    )
    return res


def render(res: BenchResult, console=None) -> None:
    """Print the result as rich tables (times in ms, x floor, speed-up vs the peer of each row)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console(width=max(Console().width, 160))
    times = {(r.group, r.name): r.time_s for r in res.rows}
    table = Table(
        title=f"lightscan decode benchmark, {res.camera_size.width}x{res.camera_size.height}, best of {res.repeat}",
        title_justify="left",
    )
    for col, justify in (
        ("task", "left"),
        ("implementation", "left"),
        ("ms", "right"),
        ("x floor", "right"),
        ("speed-up vs", "right"),
        ("note", "left"),
    ):
        table.add_column(col, justify=justify)
    last = None
    for r in res.rows:
        ms = "-" if r.time_s is None else f"{1e3 * r.time_s:.2f}"
        xf = "" if r.time_s is None or r.floor_s is None or r.floor_s == r.time_s else f"{r.time_s / r.floor_s:.2f}"
        vs = ""
        if r.peer is not None and r.time_s is not None and times.get((r.group, r.peer)):
            vs = f"{times[(r.group, r.peer)] / r.time_s:.0f}x {r.peer.split(' ')[0]}"
        table.add_row(r.group if r.group != last else "", r.name, ms, xf, vs, r.note)
        last = r.group
    console.print(table)
    tt = Table(title="targets", title_justify="left")
    tt.add_column("target")
    tt.add_column("measured", justify="right")
    tt.add_column("met")
    for t in res.targets:
        tt.add_row(t.text, t.value, {True: "[green]yes[/]", False: "[red]no[/]", None: "n/a"}[t.met])
    console.print(tt)
    for n in res.notes:
        console.print(f"- {n}", highlight=False)


def _parse_size(text: str) -> ImageSize:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        return ImageSize(w, h)
    except Exception:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1920x1200, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=_parse_size, default=DEFAULT_CAMERA, help="camera WIDTHxHEIGHT")
    parser.add_argument("--repeat", type=int, default=5, help="best of N")
    parser.add_argument("--no-peers", action="store_true", help="skip OpenCV and fringes")
    parser.add_argument("--skip-slow", action="store_true", help="skip OpenCV's spatial unwrapping")
    args = parser.parse_args(argv)
    res = run_suite(args.size, max(1, args.repeat), peers=not args.no_peers, skip_slow=args.skip_slow,
                    progress=lambda m: print(f"[bench] {m}", file=sys.stderr))  # fmt: skip
    render(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
