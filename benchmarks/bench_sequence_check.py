"""Cost of the sequence sanity check against the decode it guards, on full-HD captures.

Run (from the repository root)::

    .venv/bin/python benchmarks/bench_sequence_check.py --size 1920x1080 --repeat 15

For each codec the projector's own frames at the camera size (uint8) are decoded with
``check=False`` and checked alone (:meth:`lightscan.patterns.Codec.check_sequence` on an
accepted stack); both are the best of ``repeat`` runs after a warm-up, and the note gives
the check as a percentage of the decode.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from lightscan._core.types import ImageSize
from lightscan.patterns import codec_from_name

CODECS: dict[str, dict] = {
    "gray": {},
    "gray, no inverse": {"inverse": False},
    "phase 4-step": {"n_steps": 4, "pitch_px": 16},
    "ensemble": {},
}


def _best(fn: Callable[[], object], repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080", help="camera (= projector) size WxH")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args(argv)
    width, height = (int(x) for x in args.size.lower().split("x"))
    size = ImageSize(width, height)
    print(f"{'codec':18s} {'frames':>6s} {'decode ms':>10s} {'check ms':>9s} {'check %':>8s}")
    for label, params in CODECS.items():
        name = label.split(",")[0].split()[0]
        codec = codec_from_name(name, size, **params)
        stack = np.ascontiguousarray(codec.generate())
        decode = _best(lambda codec=codec, stack=stack: codec.decode(stack, check=False), args.repeat)
        check = _best(lambda codec=codec, stack=stack: codec._check_stack(stack), args.repeat)
        print(f"{label:18s} {codec.n_frames:6d} {1e3 * decode:10.1f} {1e3 * check:9.2f} {100 * check / decode:7.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
