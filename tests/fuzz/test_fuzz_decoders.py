"""Every registered codec's decoder fed ten thousand random and malformed capture stacks.

Most inputs are malformed in form (frame count, shape, dtype, NaN, inf, empty, colour
channels), which the capture check must refuse with a lightscan error; a share are
well-formed stacks with mutated content (noise, swapped, constant, saturated or
random frames), which are decoded in full. Only lightscan's errors may escape.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fuzzkit import N_INPUTS, assert_clean, fuzz

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.patterns.registry import CODEC_FAMILIES, codec_from_name
from lightscan.scan.workflow import decode_stack

pytestmark = pytest.mark.slow

SEED = 1819
#: Projector of the fuzzed codecs and camera of the captures (tiny: the decoders run per pixel).
PROJECTOR = ImageSize(16, 8)
#: Projectors tried in turn for families that need more stripes or periods.
PROJECTORS = (PROJECTOR, ImageSize(64, 16), ImageSize(256, 16), ImageSize(1024, 16))
CAMERA_HW = (6, 10)
#: Share of the inputs decoded in full (well-formed stacks with mutated content).
FULL_DECODE_SHARE = 0.03
#: Parameters a family needs on a 16 px wide projector.
PARAMS: dict[str, dict[str, Any]] = {
    "heterodyne": {"pitches_px": (4.0, 6.0, 7.0)},
    # SLStudio's carrier: 16 periods down the height need 32 rows; 4 periods fit the small projector
    "slstudio_modulated": {"carrier_periods": 4},
    # the coloured dots: 4 px apart (4 rows of dots on the 16 px high projector)
    "marray": {"dot_spacing_px": 4, "dot_radius_px": 1},
}


def _codec(name: str) -> Any:
    """The family on the smallest of :data:`PROJECTORS` it fits (the captures are resampled to the camera)."""
    reasons = []
    for size in PROJECTORS:
        try:
            return codec_from_name(name, size, **PARAMS.get(name, {}))
        except InputError as exc:
            reasons.append(str(exc))
    pytest.skip(f"codec {name!r} cannot be built for a projector of {PROJECTORS[-1]}: {reasons[-1]}")


def _valid(codec: Any, rng: np.random.Generator) -> np.ndarray:
    """The codec's frames as a camera would see them: resampled, scaled, noisy, uint8."""
    frames = codec.generate().astype(np.float64)
    if frames.ndim == 4:
        frames = frames.mean(axis=3)
    rows = np.linspace(0, frames.shape[1] - 1, CAMERA_HW[0]).round().astype(int)
    cols = np.linspace(0, frames.shape[2] - 1, CAMERA_HW[1]).round().astype(int)
    stack = frames[:, rows][:, :, cols] * rng.uniform(0.2, 1.0) + rng.uniform(0, 40)
    return np.clip(stack + rng.normal(0, rng.uniform(0, 20), stack.shape), 0, 255).astype(np.uint8)


def _mutated_content(stack: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    s = stack.copy()
    t = s.shape[0]
    op = int(rng.integers(0, 7))
    if op == 0:
        s = rng.integers(0, 256, s.shape, dtype=np.uint8)
    elif op == 1:
        i, j = rng.integers(0, t, 2)
        s[[i, j]] = s[[j, i]]
    elif op == 2:
        s[int(rng.integers(0, t))] = int(rng.integers(0, 256))
    elif op == 3:
        s[:] = int(rng.choice([0, 255]))
    elif op == 4:
        s = s[::-1].copy()
    elif op == 5:
        s = (s.astype(np.uint16) * 257).astype(np.uint16)
    else:
        mask = rng.random(s.shape) < 0.2
        s[mask] = rng.integers(0, 256, int(mask.sum()), dtype=np.uint8)
    return s


def _malformed(stack: np.ndarray, rng: np.random.Generator) -> Any:
    t, h, w = stack.shape
    op = int(rng.integers(0, 12))
    if op == 0:
        return stack[: int(rng.integers(0, t))]
    if op == 1:
        return np.concatenate([stack, stack[: int(rng.integers(1, t + 1))]])
    if op == 2:
        return stack[0]
    if op == 3:
        return stack[..., None].repeat(int(rng.choice([2, 4])), axis=3)
    if op == 4:
        out = stack.astype(np.float64)
        out.flat[rng.integers(0, out.size, 3)] = rng.choice([np.nan, np.inf, -np.inf])
        return out
    if op == 5:
        return stack.astype(rng.choice([np.int8, np.int64, np.float16, np.complex64, bool]))
    if op == 6:
        return np.zeros((t, 0, w), np.uint8)
    if op == 7:
        return stack.astype(np.float32) * float(rng.choice([-1.0, 1e30, 1e-30]))
    if op == 8:
        return stack.tolist() if rng.random() < 0.5 else None
    if op == 9:
        return np.zeros((t, h, w, 3, 2), np.uint8)
    if op == 10:
        return stack[:, :: int(rng.integers(1, 3)), ::-1]  # non-contiguous views
    return np.asarray(["a"] * t)


def _inputs(codec: Any, rng: np.random.Generator) -> Iterator[tuple[Any, bool]]:
    base = _valid(codec, rng)
    yield base, False
    for _ in range(N_INPUTS - 1):
        if rng.random() < FULL_DECODE_SHARE:
            stack = _mutated_content(_valid(codec, rng), rng)
            yield stack, bool(rng.random() < 0.1)
        else:
            yield _malformed(base, rng), False


#: Findings handed to the codec's owner: the test turns green (and must lose its mark) when fixed.
#: Decoders with a known fault under fuzzing (strict xfail: the test fails once the fault is mended).
KNOWN: dict[str, str] = {}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=KNOWN[n])) if n in KNOWN else n
        for n in sorted(CODEC_FAMILIES)
    ],
)
def test_fuzz_decoder(name: str) -> None:
    codec = _codec(name)
    rng = np.random.default_rng([SEED, *name.encode()])

    def call(item: tuple[Any, bool]) -> object:
        stack, free_running = item
        return decode_stack(codec, stack, free_running=free_running)

    assert_clean(fuzz(f"decoder {name}", call, _inputs(codec, rng)))
