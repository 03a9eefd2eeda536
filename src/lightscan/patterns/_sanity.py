"""Sequence sanity checks: do the captured frames behave as the frames of the codec?

Cheap statistics on a regular grid of at most :data:`SAMPLE_PIXELS` pixels, the rules each
codec applies (:meth:`lightscan.patterns.Codec.check_sequence`):

=====================  ================================================================================
rule                   a frame is named as wrong when
=====================  ================================================================================
references             the "white" frame is darker than the "black" one at more than
                       :data:`MAX_DARKER_WHITE_FRACTION` of the pixels where the two differ by at least
                       the minimum contrast (a white/black pair differs one way)
inverse pairs          a bit frame plus its inverse departs from white plus black by more than
                       :data:`MAX_PAIR_SUM_DEPARTURE` of the contrast on average over the lit pixels
two-level bit frames   more than :data:`MAX_MID_LEVEL_FRACTION` of the lit pixels lie in the middle half
                       between the black and white levels (bit frames whose stripes are at least
                       :data:`MIN_CHECKED_STRIPE_PX` projector px wide: narrower stripes are blurred)
modulated fringes      the median modulation ``B / A`` of an N-step fringe is below
                       :data:`MIN_FRINGE_MODULATION` at the pixels brighter than the minimum contrast
=====================  ================================================================================

"Lit" pixels are those where white minus black is at least the codec's minimum contrast
(4 % of the dtype's full scale by default). With fewer than :data:`MIN_CHECKED_PIXELS` lit
(or, for fringes, bright) sampled pixels a rule passes: a dark scene decodes to an empty
mask, and a handful of light sensors gives no meaningful fractions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "MAX_DARKER_WHITE_FRACTION",
    "MAX_MID_LEVEL_FRACTION",
    "MAX_PAIR_SUM_DEPARTURE",
    "MIN_CHECKED_PIXELS",
    "MIN_CHECKED_STRIPE_PX",
    "MIN_FRINGE_MODULATION",
    "SAMPLE_PIXELS",
    "binary_problems",
    "fringe_problems",
    "reference_problems",
    "sample_pixels",
]

#: Pixels the checks look at (a regular grid over the frame): enough for stable fractions, cheap next to a decode.
SAMPLE_PIXELS = 4096
#: Noise flips the sign of white - black only where the two are close; beyond the minimum contrast a real
#: white/black pair is the other way round at specular glints and moving parts only.
MAX_DARKER_WHITE_FRACTION = 0.10
#: A bit frame and its inverse add up to white + black wherever light adds (blur, defocus and global light
#: included: they are linear in the pattern); noise and saturation move the sum, rarely by a quarter of the
#: contrast on average. Two unrelated stripe frames differ at about half of the pixels: 0.5 on average.
MAX_PAIR_SUM_DEPARTURE = 0.25
#: Under a two-level pattern only pixels near stripe edges sit between the levels; a sinusoid puts half there.
MAX_MID_LEVEL_FRACTION = 0.5
#: Bit frames with narrower stripes are not checked for two levels: camera blur mixes the stripes (on
#: SLStudio's skull scan, 1824 projector columns over the field, 35 % of the lit pixels sit between the
#: levels under 16 px stripes, 23 % under 32 px ones, 63 % under 8 px ones).
MIN_CHECKED_STRIPE_PX = 32
#: Fringes of a real phase-shift capture have B / A well above this; constant or binary-free frames do not.
MIN_FRINGE_MODULATION = 0.05
#: Fractions over fewer lit pixels say nothing (a few light sensors, a tiny crop): the rules then pass.
MIN_CHECKED_PIXELS = 64
#: At most this many frames are named in one message.
MAX_NAMED_FRAMES = 4


#: Largest grey level a sampled pixel may hold (DN); beyond it (or NaN, inf) the pixel is left out.
MAX_SAMPLE_DN = 1e12


def sample_pixels(stack: np.ndarray) -> np.ndarray:
    """``(T, n)`` float32 samples of a ``(T, H, W)`` stack on a regular grid of at most :data:`SAMPLE_PIXELS`.

    Pixels that are not finite in every frame (or beyond :data:`MAX_SAMPLE_DN`) are left out:
    the decoders mask such pixels, so they say nothing about the sequence.
    """
    _, h, w = stack.shape
    step = max(1, int(np.ceil(np.sqrt(h * w / SAMPLE_PIXELS))))
    sample = stack[:, step // 2 :: step, step // 2 :: step].reshape(stack.shape[0], -1)
    if np.issubdtype(sample.dtype, np.floating):
        with np.errstate(invalid="ignore", over="ignore"):
            keep = np.all(np.isfinite(sample) & (np.abs(sample) <= MAX_SAMPLE_DN), axis=0)
        sample = sample[:, keep]
    return sample.astype(np.float32)


def _frames(indices: Sequence[int], labels: Sequence[str]) -> str:
    named = [f"{i} ({labels[i]!r})" for i in list(indices)[:MAX_NAMED_FRAMES]]
    more = len(indices) - len(named)
    text = ", ".join(named) + (f" and {more} more" if more > 0 else "")
    return ("frame " if len(indices) == 1 else "frames ") + text


def _are(indices: Sequence[int]) -> str:
    return "is" if len(indices) == 1 else "are"


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def reference_problems(
    sample: np.ndarray, white: int, black: int, labels: Sequence[str], min_contrast: float
) -> tuple[list[str], np.ndarray]:
    """Problems of the white/black pair, and the lit mask ``(n,)`` of the sampled pixels."""
    diff = sample[white] - sample[black]
    lit = diff >= min_contrast
    differ = np.abs(diff) >= min_contrast
    problems: list[str] = []
    n_differ = int(differ.sum())
    if n_differ < MIN_CHECKED_PIXELS:  # (almost) nothing lit, or a handful of sensors: nothing to judge
        return problems, lit
    darker = float((differ & (diff < 0)).sum() / n_differ)
    if darker > MAX_DARKER_WHITE_FRACTION:
        problems.append(
            f"{_frames([white], labels)} is darker than {_frames([black], labels)} at {_pct(darker)} of the pixels "
            f"where they differ (white and black differ one way; at most {_pct(MAX_DARKER_WHITE_FRACTION)} expected)"
        )
    return problems, lit


def binary_problems(
    sample: np.ndarray,
    white: int,
    black: int,
    lit: np.ndarray,
    pairs: Sequence[tuple[int, int | None, int]],
    labels: Sequence[str],
) -> list[str]:
    """Problems of bit frames: ``pairs`` of (frame, inverse frame or None, narrowest stripe in projector px)."""
    if int(lit.sum()) < MIN_CHECKED_PIXELS:
        return []
    w, b = sample[white, lit], sample[black, lit]
    inv_contrast = 1.0 / (w - b)
    frames = np.array([f for f, _, _ in pairs], dtype=np.intp)
    with_inverse = [(f, i) for f, i, _ in pairs if i is not None]
    bad_sum: list[int] = []
    worst_sum = 0.0
    if with_inverse:
        f_idx, i_idx = (np.array(x, dtype=np.intp) for x in zip(*with_inverse, strict=True))
        sub = sample[:, lit]
        departure = (np.abs(sub[f_idx] + sub[i_idx] - (w + b)) * inv_contrast).mean(axis=1)
        over = departure > MAX_PAIR_SUM_DEPARTURE
        bad_sum = [int(x) for x in f_idx[over]]
        worst_sum = float(departure[over].max()) if over.any() else 0.0
    wide = frames[np.array([stripe >= MIN_CHECKED_STRIPE_PX for _, _, stripe in pairs], dtype=bool)]
    bad_level: list[int] = []
    worst_level = 0.0
    if wide.size:
        t = (sample[wide][:, lit] - b) * inv_contrast
        mid = ((t > 0.25) & (t < 0.75)).mean(axis=1)
        over = mid > MAX_MID_LEVEL_FRACTION
        bad_level = [int(x) for x in wide[over]]
        worst_level = float(mid[over].max()) if over.any() else 0.0
    problems = []
    if bad_sum:
        problems.append(
            f"{_frames(bad_sum, labels)} and {'its inverse does' if len(bad_sum) == 1 else 'their inverses do'} not add up to white + black (up to {_pct(worst_sum)} "
            f"of the contrast on average; at most {_pct(MAX_PAIR_SUM_DEPARTURE)} expected)"
        )
    if bad_level:
        problems.append(
            f"{_frames(bad_level, labels)} {_are(bad_level)} not two-level: up to {_pct(worst_level)} of the lit pixels lie between "
            f"the black and white levels (at most {_pct(MAX_MID_LEVEL_FRACTION)} expected of a stripe pattern)"
        )
    return problems


def fringe_problems(
    sample: np.ndarray,
    fringes: Sequence[tuple[tuple[int, ...], tuple[float, ...]]],
    labels: Sequence[str],
    min_level: float,
) -> list[str]:
    """Problems of N-step fringes: each given as (frame indices, phase shifts in radians)."""
    bad: list[int] = []
    worst = np.inf
    for indices, shifts in fringes:
        frames = sample[list(indices)]
        mean = frames.mean(axis=0)
        bright = mean >= min_level
        if int(bright.sum()) < MIN_CHECKED_PIXELS:  # a dark scene: its decode masks every pixel
            continue
        phasor = np.exp(-1j * np.asarray(shifts))[:, None]
        modulation = 2.0 / len(indices) * np.abs((frames[:, bright] * phasor).sum(axis=0))
        ratio = float(np.median(modulation / mean[bright]))
        if ratio < MIN_FRINGE_MODULATION:
            bad.extend(indices)
            worst = min(worst, ratio)
    if not bad:
        return []
    return [
        f"{_frames(bad, labels)} {_are(bad)} not modulated fringes: median modulation {_pct(worst)} of the mean level "
        f"(at least {_pct(MIN_FRINGE_MODULATION)} expected)"
    ]
