"""Two-colour LED depth benchmark: Table 5.1 (speed), Table 5.2 (platform speed), Table 5.3 (accuracy), masks.

Run (from the repository root)::

    .venv/bin/python -m benchmarks.bench_photometric
    .venv/bin/python -m benchmarks.bench_photometric --sizes 1920x1080 --trials 1 --repeat 30
    .venv/bin/python -m benchmarks.bench_photometric --images docs/images   # also the colour maps

What is measured, in one run, on the virtual LED rig (default field 500 mm wide, LED
balance by the automated dimmer, one ratio -> slope curve for the rig, a calibration per
resolution):

- **accuracy** (Table 5.3's form): the 5 cm block and the 2.7 cm gutter, ``--trials``
  independent road patches and noise draws per resolution. The measured height of the
  object is the median over its top (floor) minus the median over the road around it
  (:func:`lightscan.photometric.evaluate.measured_object_height`); the mean error is the
  mean of ``|measured - real|`` over the trials, as the published method's "mean error of 3 different
  tests". Both the improved algorithm and the faithful published one on the same frames.
- **speed** (Table 5.1's form) on one core: OpenCV and numba limited to one thread; the
  improved path (:func:`lightscan.photometric.depth.measure_height`) against the
  straightforward NumPy implementation of the published row loop
  (:func:`lightscan.photometric.rowwise.rowwise_height`), best of ``--repeat`` in CPU time
  of this process (the machine may be shared: wall time is printed too). The platform
  speed follows Table 5.2's rule (two frames per 1 m frame length).
- **masks**: paint and wet scenes at 800x600: the share of the paint / wet pixels whose
  height errs by more than 5 mm.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import cv2
import numpy as np

from lightscan._core.types import ImageSize
from lightscan.photometric.depth import measure_height
from lightscan.photometric.evaluate import measured_object_height
from lightscan.photometric.output import level_colour_map
from lightscan.photometric.rowwise import RowwiseParams, rowwise_height
from lightscan.photometric.video import platform_speed_kmh
from lightscan.photometric.virtual import (
    balance_virtual_rig,
    virtual_calibration,
    virtual_frame,
    virtual_slope_curve,
)
from lightscan.sim.led_rig import LED_RIG_PRESETS, LedRig
from lightscan.sim.led_scenes import BLOCK_HEIGHT_MM, GUTTER_DEPTH_MM, LED_SCENE_NAMES, led_scene

#: The published method's figures (Tables 5.1 and 5.3) by resolution.
PUBLISHED_FPS = {"800x600": 11.87, "1360x768": 6.24, "1920x1080": 3.64, "1920x1200": 1.76}
PUBLISHED_ERROR_CM = {"800x600": 1.63, "1360x768": 1.48, "1920x1080": 0.82, "1920x1200": 0.81}
MASK_ERROR_MM = 5.0


def _best(fn, repeat: int) -> tuple[float, float]:
    """Best CPU time and best wall time (s) of ``repeat`` calls."""
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(LED_RIG_PRESETS), help="comma-separated presets")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--rowwise-repeat", type=int, default=1)
    ap.add_argument("--images", default=None, help="folder for the colour-map pictures of each scene")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]

    base, balance = balance_virtual_rig(LedRig.preset("800x600"), rng=0)
    print(
        f"LED balance: blue power x{base.blue.power / base.red.power:.3f} "
        f"(white reference red {balance.red_level_dn:.1f} DN, blue {balance.blue_level_dn:.1f} DN)"
    )
    t0 = time.perf_counter()
    curve = virtual_slope_curve(base, rng=1)
    print(
        f"slope curve: {len(curve.slopes)} tilts x {len(curve.heights_mm)} heights x {curve.n_bins} bands "
        f"({time.perf_counter() - t0:.0f} s)"
    )

    acc_rows, speed_rows = [], []
    for name in sizes:
        rig = base.with_size(LED_RIG_PRESETS[name])
        cal = virtual_calibration(rig, rng=2, curve=curve)
        params = RowwiseParams(pixel_mm=cal.pixel_mm, slope_gain=cal.rowwise_gain)
        row = {"size": name, "pixel_mm": rig.pixel_mm}
        frame = None
        for obj, real in (("block", BLOCK_HEIGHT_MM), ("gutter", -GUTTER_DEPTH_MM)):
            imp, fai = [], []
            for trial in range(args.trials):
                scene = led_scene(obj, rig, rng=100 + trial)
                frame = virtual_frame(rig, scene, rng=100 + trial)
                imp.append(abs(measured_object_height(measure_height(frame, cal).height_mm, scene.height_mm) - real))
                th = rowwise_height(frame, cal.rowwise_normalization, params)
                fai.append(abs(measured_object_height(th.height_mm, scene.height_mm) - real))
            row[obj] = (float(np.mean(imp)), float(np.mean(fai)))
        acc_rows.append(row)
        assert frame is not None
        measure_height(frame, cal)  # compile and build the tables outside the timing
        cpu_i, wall_i = _best(lambda f=frame, c=cal: measure_height(f, c), args.repeat)
        cpu_t, wall_t = _best(
            lambda f=frame, c=cal, p=params: rowwise_height(f, c.rowwise_normalization, p), args.rowwise_repeat
        )
        speed_rows.append((name, 1 / cpu_i, 1 / wall_i, 1 / cpu_t, 1 / wall_t))
        print(f"  {name}: done", flush=True)

    print(
        "\nTable 5.3 form: mean error (mm) of the measured object height, mean of "
        f"{args.trials} trials; the published method's figure in mm and the improved one's ratio to it"
    )
    print(
        f"{'resolution':>11} {'px mm':>6} | {'published':>9} | {'block imp':>9} {'faithful':>9} {'x better':>8} | "
        f"{'gutter imp':>10} {'faithful':>9} {'x better':>8}"
    )
    for r in acc_rows:
        th = 10 * PUBLISHED_ERROR_CM[r["size"]]
        bi, bf = r["block"]
        gi, gf = r["gutter"]
        print(
            f"{r['size']:>11} {r['pixel_mm']:6.3f} | {th:7.1f} | {bi:9.2f} {bf:9.2f} {th / max(bi, 1e-9):8.1f} | "
            f"{gi:10.2f} {gf:9.2f} {th / max(gi, 1e-9):8.1f}"
        )

    print(
        "\nTable 5.1 form: frames per second on one core (CPU time; wall time in brackets), and the "
        "platform speed by Table 5.2's rule (km/h, 1 m frame, two frames per metre)"
    )
    print(
        f"{'resolution':>11} | {'published RPi4':>15} | {'improved':>17} | {'NumPy row loop':>17} | {'ratio':>6} | "
        f"{'km/h improved':>13} {'km/h published':>14}"
    )
    for name, fi, wi, ft, wt in speed_rows:
        print(
            f"{name:>11} | {PUBLISHED_FPS[name]:11.2f} | {fi:8.1f} ({wi:6.1f}) | {ft:8.2f} ({wt:6.2f}) | "
            f"{fi / ft:6.0f} | {platform_speed_kmh(fi):13.1f} {platform_speed_kmh(PUBLISHED_FPS[name]):11.2f}"
        )

    rig = base.with_size(LED_RIG_PRESETS["800x600"])
    cal = virtual_calibration(rig, rng=2, curve=curve)
    print("\nmasks at 800x600: share of the pixels with a height error > 5 mm (3 seeds)")
    for scene_name, attr in (("paint", "paint_mask"), ("wet", "specular_mask")):
        shares = []
        for seed in (11, 12, 13):
            scene = led_scene(scene_name, rig, rng=seed)
            res = measure_height(virtual_frame(rig, scene, rng=seed), cal)
            truth = getattr(scene, attr)
            shares.append(float(np.mean(np.abs(res.height_mm - scene.height_mm)[truth] > MASK_ERROR_MM)))
        print(f"  {scene_name:6s} " + "  ".join(f"{100 * s:5.2f} %" for s in shares))

    if args.images:
        out = Path(args.images)
        out.mkdir(parents=True, exist_ok=True)
        small = base.with_size(ImageSize(800, 600))
        for scene_name in LED_SCENE_NAMES:
            scene = led_scene(scene_name, small, rng=42)
            frame = virtual_frame(small, scene, rng=42)
            res = measure_height(frame, cal)
            rgb = level_colour_map(res.height_mm, res.valid)
            pair = np.concatenate([frame, np.full((600, 8, 3), 255, np.uint8), rgb], axis=1)
            pair = cv2.resize(pair, (pair.shape[1] // 2, pair.shape[0] // 2), interpolation=cv2.INTER_AREA)
            path = out / f"photometric_{scene_name}.png"
            cv2.imwrite(str(path), cv2.cvtColor(pair, cv2.COLOR_RGB2BGR))
            print(f"  wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
