"""Warp benchmark: a 1920x1080 video pre-warped onto two boards, lightscan's remap tables vs plain warpPerspective.

Run (from the repository root)::

    .venv/bin/python -m benchmarks.bench_warp                   # 1920x1080 video, 1024x768 projector
    .venv/bin/python -m benchmarks.bench_warp --projector 1920x1080 --frames 120 --repeat 5
    .venv/bin/python -m benchmarks.bench_warp --figure docs/images/correct_before_after.png

What is measured, in one run, on the same clip (``--frames`` synthetic RGB frames of
``--video`` size, in memory: reading a video file is not timed) and the same two boards
(the default virtual scene, :func:`lightscan.correct.live.default_virtual_boards`, with
their true homographies):

- **remap tables**: :class:`lightscan.correct.warp.FrameWarper` — per board, fixed-point
  ``cv2.remap`` tables precomputed on the board's box of the projector frame (in strips of
  16 rows, each as wide as the content in it), written into
  the frame with ``BORDER_TRANSPARENT`` (what ``lightscan correct warp`` and ``live`` run),
  bilinear (the default) and nearest-neighbour;
- **plain warpPerspective**: per board, ``cv2.warpPerspective`` of the video frame over the
  whole projector frame (``BORDER_TRANSPARENT`` into the same frame, so no compositing pass
  is added to it), the straightforward way.

Both start every frame from a black frame. Times are per frame, the best of ``--repeat``
passes over the clip; FPS = 1 / time. The machine may be shared: best-of-N reduces, but
does not remove, the noise. The target is >= 60 FPS for the remap tables.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

if __package__ in (None, ""):  # run as a script: make ``benchmarks`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lightscan._core.types import ImageSize
from lightscan.correct.homography import fit_homography
from lightscan.correct.live import SyntheticSource, default_virtual_boards
from lightscan.correct.warp import FrameWarper
from lightscan.sim import default_rig_model

__all__ = ["TARGET_FPS", "before_after_figure", "main", "run"]

TARGET_FPS = 60.0


def _size(text: str) -> ImageSize:
    w, h = (int(x) for x in text.lower().split("x"))
    return ImageSize(w, h)


def _best_per_frame(fn: Callable[[np.ndarray], object], clip: list[np.ndarray], repeat: int) -> float:
    fn(clip[0])  # warm-up
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for frame in clip:
            fn(frame)
        best = min(best, (time.perf_counter() - t0) / len(clip))
    return best


def run(video: ImageSize, projector: ImageSize, n_frames: int, repeat: int) -> dict[str, float]:
    """Time both paths; return per-frame times (s), FPS, the ratio and the table build time (s)."""
    model = default_rig_model(projector_size=projector)
    homs = []
    for placed in default_virtual_boards(model):
        b = placed.board
        corners = np.array([[0, 0], [b.width_mm, 0], [b.width_mm, b.height_mm], [0, b.height_mm]], np.float64)
        uv = model.projector.project(
            model.proj_from_world.apply(placed.world_from_board.apply(np.c_[corners, np.zeros(4)]))
        )
        homs.append(fit_homography(corners, uv, board_id=b.board_id))
    source = SyntheticSource(video, n_frames)
    clip = []
    while (frame := source.read()) is not None:
        clip.append(frame)

    t0 = time.perf_counter()
    warper = FrameWarper(homs, projector, video)
    build_s = time.perf_counter() - t0
    remap_s = _best_per_frame(warper.warp, clip, repeat)
    nearest = FrameWarper(homs, projector, video, interpolation="nearest")
    nearest_s = _best_per_frame(nearest.warp, clip, repeat)

    # the plain way: one full-frame warpPerspective per board (projector px <- source px)
    proj_from_source = [np.linalg.inv(b.source_from_proj) for b in warper.boards]
    out = np.zeros((*projector.shape, 3), np.uint8)
    dsize = (projector.width, projector.height)

    def plain(frame: np.ndarray) -> np.ndarray:
        out.fill(0)
        for m in proj_from_source:
            cv2.warpPerspective(frame, m, dsize, dst=out, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
        return out

    plain_s = _best_per_frame(plain, clip, repeat)
    # the two paths agree (same sampling; 1/32 px fixed-point maps in the remap tables)
    a = warper.warp(clip[0]).astype(np.int16)
    b_img = plain(clip[0]).astype(np.int16)
    both = (a.max(axis=2) > 0) & (b_img.max(axis=2) > 0)
    agree = float(np.mean(np.abs(a - b_img)[both] <= 2)) if both.any() else float("nan")
    visited = sum(st.width * st.height for b in warper.boards for st in b.strips)
    covered = float(visited) / (projector.width * projector.height)
    return {
        "remap_s": remap_s,
        "plain_s": plain_s,
        "remap_fps": 1.0 / remap_s,
        "nearest_s": nearest_s,
        "nearest_fps": 1.0 / nearest_s,
        "plain_fps": 1.0 / plain_s,
        "ratio": plain_s / remap_s,
        "build_s": build_s,
        "agree_fraction": agree,
        "box_fraction": covered,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", default="1920x1080", help="video frame size WxH (default 1920x1080)")
    parser.add_argument("--projector", default="1024x768", help="projector size WxH (default 1024x768)")
    parser.add_argument("--frames", type=int, default=60, help="frames in the clip (default 60)")
    parser.add_argument("--repeat", type=int, default=5, help="passes over the clip, best kept (default 5)")
    parser.add_argument("--figure", type=Path, default=None, help="also write the before/after picture here (PNG)")
    args = parser.parse_args(argv)
    if args.figure is not None:
        print(f"before/after picture written to {before_after_figure(args.figure)}")
    video, projector = _size(args.video), _size(args.projector)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"threads: OpenCV {cv2.getNumThreads()}, {os.cpu_count()} cores, load {load:.1f}; video {video} RGB, projector {projector}, two boards"
    )
    r = run(video, projector, max(1, args.frames), max(1, args.repeat))
    print(
        f"remap tables built in {1000 * r['build_s']:.1f} ms; the strips cover {100 * r['box_fraction']:.0f} % of the frame"
    )
    print(f"{'path':<28}{'ms/frame':>10}{'FPS':>9}")
    print(f"{'remap tables (lightscan)':<28}{1000 * r['remap_s']:>10.2f}{r['remap_fps']:>9.0f}")
    print(f"{'remap tables, nearest':<28}{1000 * r['nearest_s']:>10.2f}{r['nearest_fps']:>9.0f}")
    print(f"{'plain warpPerspective':<28}{1000 * r['plain_s']:>10.2f}{r['plain_fps']:>9.0f}")
    print(f"ratio: remap tables are {r['ratio']:.2f}x faster than plain warpPerspective per board")
    print(f"pixels agreeing within 2 DN: {100 * r['agree_fraction']:.2f} %")
    met = r["remap_fps"] >= TARGET_FPS
    print(f"target >= {TARGET_FPS:.0f} FPS: {'met' if met else 'NOT met'} ({r['remap_fps']:.0f} FPS)")
    return 0


if __name__ == "__main__":
    sys.exit(main())


def before_after_figure(path: Path, *, seed: int = 0) -> Path:
    """Render the default two-board scene seen by a virtual colour camera: the image shown as is, and pre-warped.

    Detection runs on the virtual sensor boards (8 Gray-code frames per axis with the phase
    refinement); the same test card is then projected unwarped (letterboxed over the whole
    projector frame) and pre-warped for both boards. Written as a small PNG.
    """
    import math

    from lightscan.correct.homography import homographies_from_detection
    from lightscan.correct.live import VirtualDetector
    from lightscan.correct.warp import prewarp
    from lightscan.geometry.camera import CameraModel
    from lightscan.geometry.pose import Pose
    from lightscan.geometry.rig_model import RigModel
    from lightscan.sim import Box, CameraColour, Plane, Renderer, RenderSettings, Scene

    base = default_rig_model(projector_size=ImageSize(1024, 768))
    camera = CameraModel.from_fov(ImageSize(640, 480), fov_x_rad=2 * math.atan(300 / 500))
    model = RigModel(
        base.projector,
        (camera,),
        base.proj_from_world,
        (Pose.look_at((0.0, 0.0, 0.0), (-10.0, 10.0, 500.0)).inverse(),),
    )
    detector = VirtualDetector(model, bits=8, refine=True, rng=seed)
    detection = detector.detect()
    homs = homographies_from_detection(detection, detector.boards)
    objects: list[object] = [Plane((0.0, 0.0, 700.0), (0.0, 0.0, -1.0), albedo=0.35)]
    for p in detector.placed:
        b = p.board
        centre = p.world_from_board.apply(np.array([[b.width_mm / 2, b.height_mm / 2, 1.0]]))[0]
        objects.append(Box((b.width_mm, b.height_mm, 2.0), Pose(p.world_from_board.rotation, centre), albedo=0.9))
    settings = RenderSettings(colour=CameraColour(), ambient=0.05, noise=False, shading="lambert")
    renderer = Renderer(Scene(tuple(objects)), model, 0, settings)

    card = np.zeros((300, 400, 3), np.uint8)
    card[:] = (30, 90, 200)
    for k in range(0, 400, 50):
        card[:, k : k + 3] = 255
    for k in range(0, 300, 50):
        card[k : k + 3, :] = 255
    card[:, -3:] = 255
    card[-3:, :] = 255
    cv2.putText(card, "lightscan", (70, 170), cv2.FONT_HERSHEY_SIMPLEX, 1.6, (255, 220, 40), 4)
    plain = prewarp(card, [_full_frame(projector_size=model.projector.size)], model.projector.size)
    warped = prewarp(card, homs, model.projector.size)
    views = [renderer.render(f, rng=seed) for f in (plain, warped)]
    labelled = []
    for view, text in zip(views, ("as is", "pre-warped"), strict=True):
        img = np.ascontiguousarray(view)
        cv2.putText(img, text, (12, 34), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        labelled.append(img)
    figure = np.concatenate([labelled[0], np.full((480, 8, 3), 255, np.uint8), labelled[1]], axis=1)
    from lightscan._core.files import atomic_write_bytes
    from lightscan._core.images import encode_image

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, encode_image(figure, ".png"), overwrite=True)
    return path


def _full_frame(projector_size: ImageSize):  # type: ignore[no-untyped-def]
    """A homography that maps a board region onto the whole projector frame (content shown as is)."""
    from lightscan.correct.homography import fit_homography

    w, h = projector_size.width, projector_size.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    return fit_homography(corners, corners, board_id=0)
