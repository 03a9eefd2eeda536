"""Binary patterns for 1-bit projectors: temporal dithering and binary defocusing.

A 1-bit high-speed projector (a DMD without grey levels) shows grey fringes in two ways:

- **temporal dithering** (:func:`temporal_dither`): each grey frame becomes ``K`` binary
  subframes shown within one camera exposure; the camera integrates them, so a capture
  is that of the subframes' mean. One pixel can only reach the ``K + 1`` levels
  ``n / K``; ``"ordered"`` rounds each pixel to the nearest of them (quantization error
  uniform within ``1 / (2 K)`` of full scale), ``"error_diffusion"`` diffuses each pixel's
  rounding error to its neighbours (Floyd-Steinberg), so that the local mean over a
  few pixels follows the grey level much more closely than one pixel can. The ``n``
  on-subframes of a pixel are spread over the exposure in bit-reversed order.
- **binary defocusing** (:class:`BinaryDefocusCodec`): one binary frame per grey frame
  (a square wave, or a spatial dither: Bayer ordered or Floyd-Steinberg); a defocused
  projector low-passes it into a sinusoid. The codec decodes as the fringe codec it
  binarizes. It is not in the codec registry: its own frames decode to the projector
  pixel only through the optics' blur, not on the projector looking at itself.

Levels are uint8 projector values: 0 and 255 for binary frames.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numba
import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_choice
from lightscan.patterns._base import Codec

__all__ = [
    "BINARIZE_METHODS",
    "DITHER_METHODS",
    "SQUARE_THRESHOLD",
    "BinaryDefocusCodec",
    "bayer_matrix",
    "binarize",
    "temporal_dither",
]

#: Temporal dithering methods.
DITHER_METHODS = ("ordered", "error_diffusion")
#: Spatial binarization methods of binary defocusing.
BINARIZE_METHODS = ("square", "bayer", "floyd_steinberg")
#: ``"square"`` binarization: on from this level up. A fringe's mean is 127.5; its zero crossings round to 127 or
#: 128 depending on the last bit of the cosine, so both count as on: the square wave stays symmetric about each
#: crest (a one-sided rule would move it by half a pixel at even pitches, 0.2 rad at 16 px).
SQUARE_THRESHOLD = 127


def _check_frames(frames: Any, name: str = "frames") -> np.ndarray:
    f = np.asarray(frames)
    if f.dtype != np.uint8:
        raise InputError(f"{name}: expected uint8 projector frames, got dtype {f.dtype}")
    if f.ndim not in (2, 3):
        raise ShapeError(f"{name}: expected (Hp, Wp) or (T, Hp, Wp), got shape {f.shape}")
    return f


def _check_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


@numba.njit(cache=True)
def _floyd_steinberg(target: np.ndarray, levels: int) -> np.ndarray:  # pragma: no cover - compiled
    """Error diffusion of ``target`` (H, W) in [0, 1] to ``levels + 1`` levels ``n / levels``; returns ``n``."""
    h, w = target.shape
    work = target.copy()
    out = np.zeros((h, w), dtype=np.int64)
    for r in range(h):
        for c in range(w):
            value = min(max(work[r, c], 0.0), 1.0)
            n = int(np.floor(value * levels + 0.5))
            out[r, c] = n
            err = work[r, c] - n / levels
            if c + 1 < w:
                work[r, c + 1] += err * 7.0 / 16.0
            if r + 1 < h:
                if c > 0:
                    work[r + 1, c - 1] += err * 3.0 / 16.0
                work[r + 1, c] += err * 5.0 / 16.0
                if c + 1 < w:
                    work[r + 1, c + 1] += err * 1.0 / 16.0
    return out


def _bit_reversed_order(k: int) -> np.ndarray:
    """A permutation of ``0..k-1`` that spreads the first ``n`` entries over the exposure (bit-reversed ranks)."""
    bits = max(1, int(np.ceil(np.log2(k))))
    rev = np.array([int(format(i, f"0{bits}b")[::-1], 2) for i in range(1 << bits)])
    return rev[rev < k]  # rank of subframe j: a pixel with n on-subframes lights those of rank < n


def temporal_dither(frames: Any, n_subframes: int, *, method: str = "error_diffusion") -> np.ndarray:
    """Binary subframes whose mean over each exposure approximates each grey frame.

    Parameters
    ----------
    frames : (T, Hp, Wp) or (Hp, Wp) uint8
        Grey projector frames (e.g. a fringe codec's ``generate()``).
    n_subframes : int
        ``K`` >= 1 binary subframes per frame (one camera exposure spans them).
    method : {"ordered", "error_diffusion"}
        ``"ordered"``: each pixel shows ``round(K level / 255)`` on-subframes;
        ``"error_diffusion"``: the rounding error of each pixel is diffused to its
        neighbours (Floyd-Steinberg over the frame) before the count is chosen.

    Returns
    -------
    (T, K, Hp, Wp) uint8 (or (K, Hp, Wp) for one frame)
        0 or 255; subframe ``k`` of a pixel with ``n`` on-subframes is on if its
        bit-reversed rank is below ``n``.

    Raises
    ------
    InputError
        For a dtype other than uint8, ``n_subframes`` < 1 or an unknown method.
    ShapeError
        For frames that are not 2-D or 3-D.

    Examples
    --------
    >>> sub = temporal_dither(np.array([[0, 64, 128, 255]], np.uint8), 4, method="ordered")
    >>> sub.shape, (sub.mean(axis=0) / 255).tolist()
    ((4, 1, 4), [[0.0, 0.25, 0.5, 1.0]])
    """
    f = _check_frames(frames)
    k = _check_count(n_subframes, "n_subframes")
    check_choice(method, DITHER_METHODS, "method")
    single = f.ndim == 2
    stack = f[None] if single else f
    order = _bit_reversed_order(k)
    out = np.empty((stack.shape[0], k, *stack.shape[1:]), dtype=np.uint8)
    for t, frame in enumerate(stack):
        target = frame.astype(np.float64) / 255.0
        if method == "ordered":
            counts = np.floor(target * k + 0.5).astype(np.int64)
        else:
            counts = _floyd_steinberg(target, k)
        for j in range(k):
            out[t, j] = np.where(order[j] < counts, 255, 0)
    return out[0] if single else out


def bayer_matrix(order: int) -> np.ndarray:
    """The ``2**order`` square Bayer threshold matrix, values ``(i + 0.5) / n**2`` in (0, 1).

    Examples
    --------
    >>> (bayer_matrix(1) * 4 - 0.5).astype(int).tolist()
    [[0, 2], [3, 1]]
    """
    n = _check_count(order, "order")
    m = np.zeros((1, 1), dtype=np.int64)
    for _ in range(n):
        m = np.block([[4 * m, 4 * m + 2], [4 * m + 3, 4 * m + 1]])
    return (m + 0.5) / m.size


def binarize(frames: Any, *, method: str = "square", bayer_order: int = 3) -> np.ndarray:
    """Binary versions of grey frames, for a defocused projector to low-pass.

    Parameters
    ----------
    frames : (T, Hp, Wp) or (Hp, Wp) uint8
    method : {"square", "bayer", "floyd_steinberg"}
        ``"square"``: on where the level is >= :data:`SQUARE_THRESHOLD` (a sinusoid
        becomes a square wave of the same phase); ``"bayer"``: ordered dither with the ``2**bayer_order`` Bayer
        matrix; ``"floyd_steinberg"``: error diffusion.
    bayer_order : int
        Size exponent of the Bayer matrix (3: 8x8).

    Returns
    -------
    uint8 array of the input's shape, 0 or 255

    Raises
    ------
    InputError, ShapeError
        As :func:`temporal_dither`.

    Examples
    --------
    >>> binarize(np.array([[0, 100, 127, 255]], np.uint8)).tolist()
    [[0, 0, 255, 255]]
    """
    f = _check_frames(frames)
    check_choice(method, BINARIZE_METHODS, "method")
    single = f.ndim == 2
    stack = f[None] if single else f
    out = np.empty_like(stack)
    for t, frame in enumerate(stack):
        if method == "square":
            out[t] = np.where(frame >= SQUARE_THRESHOLD, 255, 0)
        elif method == "bayer":
            m = bayer_matrix(bayer_order)
            h, w = frame.shape
            tiles = np.tile(m, (h // m.shape[0] + 1, w // m.shape[1] + 1))[:h, :w]
            out[t] = np.where(frame / 255.0 > tiles, 255, 0)
        else:
            out[t] = np.where(_floyd_steinberg(frame.astype(np.float64) / 255.0, 1) > 0, 255, 0)
    return out[0] if single else out


class BinaryDefocusCodec(Codec):
    """A fringe codec whose frames are binarized for a defocused projector.

    ``generate()`` returns :func:`binarize` of the wrapped codec's frames; decoding is the
    wrapped codec's (captures through a defocused projector are its sinusoids, less the
    harmonics the blur has not removed). Layout, labels and references are the wrapped
    codec's.

    Parameters
    ----------
    codec : Codec
        The fringe codec to binarize (grey frames, ``frame_channels == 1``).
    method : {"square", "bayer", "floyd_steinberg"}
        See :func:`binarize`.
    bayer_order : int
        See :func:`binarize`.

    Raises
    ------
    InputError
        For a codec that is not a grey :class:`Codec`, or a bad method.

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> from lightscan.patterns import codec_from_name
    >>> codec = BinaryDefocusCodec(codec_from_name("gray_phase", ImageSize(64, 8), pitch_px=16))
    >>> frames = codec.generate()
    >>> sorted(np.unique(frames).tolist()), codec.n_frames
    ([0, 255], 7)
    """

    NAME: ClassVar[str] = "binary_defocus"

    def __init__(self, codec: Codec, method: str = "square", bayer_order: int = 3) -> None:
        if not isinstance(codec, Codec):
            raise InputError(f"codec: expected a Codec, got {type(codec).__name__}")
        if codec.frame_channels != 1:
            raise InputError(f"codec: expected a codec of grey frames, got {codec.name} with colour frames")
        check_choice(method, BINARIZE_METHODS, "method")
        self._codec = codec
        self._method = method
        self._bayer_order = _check_count(bayer_order, "bayer_order")

    @property
    def name(self) -> str:
        """``"binary_defocus"``."""
        return self.NAME

    @property
    def codec(self) -> Codec:
        """The wrapped fringe codec."""
        return self._codec

    @property
    def method(self) -> str:
        """The binarization method."""
        return self._method

    @property
    def params(self) -> Any:
        """The wrapped codec's parameters."""
        return self._codec.params

    def frame_labels(self) -> tuple[str, ...]:
        """The wrapped codec's labels."""
        return self._codec.frame_labels()

    @property
    def white_index(self) -> int | None:
        return self._codec.white_index

    @property
    def black_index(self) -> int | None:
        return self._codec.black_index

    def _layout_summary(self) -> str:
        return f"binary ({self._method}) {self._codec._layout_summary()}"

    def generate(self) -> np.ndarray:
        """The binarized frames, ``(T, Hp, Wp)`` uint8 of 0 and 255."""
        return binarize(self._codec.generate(), method=self._method, bayer_order=self._bayer_order)

    def check_sequence(self, captures: np.ndarray) -> None:
        """The wrapped codec's sequence check (see :meth:`Codec.check_sequence`)."""
        self._codec.check_sequence(captures)

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode with the wrapped codec (see its ``decode``)."""
        return self._codec.decode(captures, check=check)

    def to_dict(self) -> dict[str, Any]:
        """``{"name": "binary_defocus", "codec": <wrapped to_dict()>, "method": ..., "bayer_order": ...}``."""
        return {
            "name": self.NAME,
            "codec": self._codec.to_dict(),
            "method": self._method,
            "bayer_order": self._bayer_order,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Codec:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``data`` is not such a mapping.
        """
        from lightscan.patterns.registry import codec_from_dict

        if not isinstance(data, dict) or data.get("name") != cls.NAME or not isinstance(data.get("codec"), dict):
            raise InputError(f"data: expected a mapping with name {cls.NAME!r} and a 'codec' mapping, got {data!r}")
        return cls(codec_from_dict(data["codec"]), data.get("method", "square"), data.get("bayer_order", 3))
