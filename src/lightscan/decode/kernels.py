"""Fused, compiled decoding kernels (numba): Gray code, N-step phase, two-level unwrapping, captures -> points, streaming.

The NumPy implementations stay the readable specification; every kernel here is
checked against one of them:

================================  =====================================  ==========================
kernel                            reference                              agreement
================================  =====================================  ==========================
:func:`decode_gray_fast`          :meth:`GrayCodeCodec.decode`           identical (bit for bit)
:class:`StreamingGrayDecoder`     :meth:`GrayCodeCodec.decode`           identical
:func:`nstep_phase`               :func:`nstep_phase_numpy`              phase within
                                                                         :data:`FAST_ATAN2_MAX_ERROR_RAD`
                                                                         (+ float32 rounding)
:func:`unwrap_two_level`          :func:`unwrap_two_level_numpy`         same mask, coordinate within
(from a codec's two-fringe plan                                          the atan2 error x pitch / 2 pi
or :func:`two_level_plan`)                                               (float64 arithmetic)
:func:`phase_to_points`           :func:`unwrap_two_level` +             same mask up to threshold ties,
                                  ``triangulate(..., "exact")``          points within the grid
                                                                         table's error (+ 1e-3 mm for
                                                                         float32 arithmetic)
:func:`decode_phase_plan`         the phase codecs'                      same masks but at threshold ties
(every phase codec's default      ``decode(..., backend="numpy")``       (0-6 px per 1.3 million on the
decode)                                                                  virtual rig, < 1e-4 asserted),
                                                                         coordinate within
                                                                         :data:`PHASE_COORD_TOLERANCE_PER_PITCH`
                                                                         x pitch (measured 9.5e-8 px at
                                                                         16 px), ``uncertainty_px`` and
                                                                         ``contrast`` within 1e-6 relative
================================  =====================================  ==========================

The product path (``scan.workflow.captures_to_maps``) triangulates through
``geometry.grid_triangulate.triangulate_fast`` (``method="auto"``): one decoded coordinate, the
camera ray against its projector plane; u and v, both depths along the camera ray combined by
inverse-variance weights, with ``residual_mm`` (a different estimator from the ray-ray midpoint
of ``triangulate(..., method="uv")``).

Warm-up groups (:data:`WARM_UP_GROUPS`): ``"gray"`` (:func:`decode_gray_fast`), ``"gray_into"``
(:func:`decode_gray_into`), ``"gray_stream"`` (:class:`StreamingGrayDecoder`), ``"phase"``
(:func:`nstep_phase`, :func:`unwrap_two_level`, :func:`decode_phase_plan`), ``"triangulate"`` (the
product path's grid-table kernel), ``"tables"`` (the other table kernels, :func:`fast_atan2`),
``"points"`` (:func:`phase_to_points`). ``"gray"`` + ``"triangulate"`` is the default scan.

Design (see ``lightscan/decode/_kernels``): one ``prange`` iteration per block of rows
(both cores), rows streamed frame by frame through row buffers, all masks computed in
the same pass through a rolling window of rows, no full-size temporary besides the
outputs, compiled with ``cache=True`` (the first call after installation compiles and
writes the cache next to the sources; :func:`warm_up` does it up front and reports
the times).

Supported capture dtypes: uint8, uint16, float32, float64 (others: :func:`decode_gray_fast`
given a codec falls back to its NumPy reference; the other functions raise :class:`InputError`).

The Gray kernels decode from a :class:`~lightscan.decode.plan.GrayPlan` (which frame carries
which bit of which axis, and the decode settings), made by the codec
(``GrayCodeCodec.kernel_plan()``); given the codec itself they take its plan and its
capture check.

Phase conventions (until ``decode/phase.py`` / ``decode/unwrap.py`` are wired in):
frame ``k`` of an N-step set is ``I_k = A + B cos(phi - delta_k)`` with
``delta_k = 2 pi k / N`` unless ``shifts`` is given (the convention of
``decode/phase.py``), and a fringe of pitch ``p`` px gives ``phi = 2 pi u / p`` at
projector column (or row) ``u`` (pixel-centre convention, phase 0 at ``u = 0``).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_choice, check_positive
from lightscan.decode._kernels import gray as _gk
from lightscan.decode._kernels import phase as _pk
from lightscan.decode._kernels import phase_codec as _pc
from lightscan.decode.binarize import contrast_mask, default_min_contrast
from lightscan.decode.filters import SPILL_WINDOW_PX, spill_mask
from lightscan.decode.phase_plan import FringePlan, PhaseAxisPlan, PhaseDecodePlan, PhaseMaskPlan, PhaseNoisePlan
from lightscan.decode.plan import GrayAxisPlan, GrayDecodeSettings, GrayPlan, GrayPlanSource

__all__ = [
    "F32_WRAP_ROUNDING_RAD",
    "FAST_ATAN2_MAX_ERROR_RAD",
    "GraySource",
    "float32_phase_error_bound",
    "SUPPORTED_DTYPES",
    "PHASE_COORD_TOLERANCE_PER_PITCH",
    "PhaseDecodeBuffers",
    "PhaseMaps",
    "StreamingGrayDecoder",
    "TwoLevelSource",
    "UnwrappedMaps",
    "decode_gray_fast",
    "decode_gray_into",
    "decode_phase_into",
    "decode_phase_plan",
    "fast_atan2",
    "nstep_phase",
    "nstep_phase_numpy",
    "phase_to_points",
    "two_level_plan",
    "unwrap_two_level",
    "unwrap_two_level_numpy",
    "WARM_UP_GROUPS",
    "warm_up",
]

#: Largest error of the polynomial atan2 (rad): 3.75e-8 measured on 2e6 points of [0, 1], rounded up.
#: The phase noise of a good fringe decode is ~1e-3 rad, so this is >= 10^4 times below it.
FAST_ATAN2_MAX_ERROR_RAD = 5e-8
#: float32 rounding in the atan2 of the real-time (float32) path: ratio, polynomial, wrap (~1 ulp of 2 pi), rad.
F32_WRAP_ROUNDING_RAD = 4.8e-7
#: Capture dtypes the kernels are compiled for.
SUPPORTED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32), np.dtype(np.float64))

_METHOD_CODES = {"inverse": _gk.INVERSE, "per_pixel": _gk.PER_PIXEL, "global": _gk.GLOBAL, "bounds": _gk.BOUNDS}
_EMPTY_F32 = np.zeros((0, 0), np.float32)
_OUT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _n_blocks(height: int) -> int:
    """Row blocks for the ``prange`` loops: 4 per thread (load balance) but at least 16 rows each."""
    return max(1, min(4 * numba.get_num_threads(), height // 16))


def _check_dtype(stack: np.ndarray, name: str) -> None:
    if stack.dtype not in SUPPORTED_DTYPES:
        listed = ", ".join(str(d) for d in SUPPORTED_DTYPES)
        raise InputError(f"{name}: expected one of the dtypes {listed}, got {stack.dtype}")


# ---------------------------------------------------------------------------------------------------------------
# Gray / binary code
# ---------------------------------------------------------------------------------------------------------------

#: What the Gray kernels decode from: a :class:`~lightscan.decode.plan.GrayPlan`, or a codec that makes one
#: (a :class:`~lightscan.decode.plan.GrayPlanSource`: ``GrayCodeCodec``).
GraySource = GrayPlan | GrayPlanSource


def _gray_source(source: GraySource, captures: np.ndarray) -> tuple[GrayPlan, np.ndarray]:
    """The plan and the checked capture stack: the codec's own check (colour converted), or the plan's frame count."""
    if isinstance(source, GrayPlanSource):
        return source.kernel_plan(), source.check_captures(captures)
    if isinstance(source, GrayPlan):
        stack = np.asarray(captures)
        n = source.n_frames
        if stack.ndim != 3:
            raise ShapeError(
                f"captures: expected shape ({n}, H, W) (grey frames; a codec's check_captures converts colour), "
                f"got {stack.shape}"
            )
        if stack.shape[0] != n:
            raise ShapeError(
                f"captures: expected {n} frames ({source.describe()}), got {stack.shape[0]} (shape {stack.shape})"
            )
        return source, stack
    raise InputError(f"codec: expected a GrayPlan or a Gray-code codec (GrayCodeCodec), got {type(source).__name__}")


def _gray_plan_of(source: GraySource) -> GrayPlan:
    if isinstance(source, GrayPlanSource):
        return source.kernel_plan()
    if isinstance(source, GrayPlan):
        return source
    raise InputError(f"codec: expected a GrayPlan or a Gray-code codec (GrayCodeCodec), got {type(source).__name__}")


@functools.lru_cache(maxsize=64)
def _gray_layout(plan: GrayPlan) -> _gk.Layout:
    """The plan's frame indices as the kernels' :class:`~lightscan.decode._kernels.gray.Layout` (arrays, -1 padded)."""
    n_axes = len(plan.axes)
    width = max(a.n_bits for a in plan.axes)
    bit_idx = np.full((n_axes, width), -1, np.int64)
    inv_idx = np.full((n_axes, width), -1, np.int64)
    for k, a in enumerate(plan.axes):
        bit_idx[k, : a.n_bits] = a.bit_frames
        if a.inverse_frames is not None:
            inv_idx[k, : a.n_bits] = a.inverse_frames
    return _gk.Layout(
        white=int(plan.white_index),
        black=int(plan.black_index),
        bit_idx=bit_idx,
        inv_idx=inv_idx,
        nbits=np.array([a.n_bits for a in plan.axes], np.int64),
        sizes=np.array([a.extent_px for a in plan.axes], np.int64),
        drops=np.array([a.drop_lsb for a in plan.axes], np.int64),
    )


def _gray_classify(plan: GrayPlan, dtype: np.dtype, threshold: float) -> _gk.Classify:
    """The classification bundle for frames of ``dtype`` (``threshold``: the "global" one, else unused)."""
    m = float(plan.settings.bounds_margin)
    return _gk.Classify(
        method=_METHOD_CODES[plan.settings.method],
        is_gray=plan.code == "gray",
        threshold=_threshold_arg(threshold, dtype),
        margin32=np.float32(m),
        hi32=np.float32(0.5 + m),
        lo32=np.float32(0.5 - m),
        check_finite=dtype.kind == "f",
    )


def _gray_masks(plan: GrayPlan, dtype: np.dtype) -> _gk.Masks:
    """The mask bundle for captures of ``dtype`` (the default contrast threshold depends on it)."""
    s = plan.settings
    mc = s.min_contrast if s.min_contrast is not None else default_min_contrast(dtype)
    return _gk.Masks(
        min_contrast32=np.float32(mc),
        spill_on=s.min_relative_contrast is not None,
        ratio32=np.float32(s.min_relative_contrast if s.min_relative_contrast is not None else 0.5),
        jump_on=s.max_jump_px is not None,
        jump_limit_px=float(s.max_jump_px) if s.max_jump_px is not None else 1.0,
        uncertainty_k32=np.float32(s.uncertainty_per_px),
    )


def _global_threshold(plan: GrayPlan, white: np.ndarray, black: np.ndarray) -> float:
    """The "global" threshold exactly as :meth:`GrayCodeCodec.decode` computes it (NumPy, not on the hot path)."""
    s = plan.settings
    if s.global_threshold is not None:
        return float(s.global_threshold)
    mc = s.min_contrast if s.min_contrast is not None else default_min_contrast(white.dtype)
    contrast, valid = contrast_mask(white, black, mc)
    if s.min_relative_contrast is not None:
        valid &= ~spill_mask(contrast, valid, s.min_relative_contrast, SPILL_WINDOW_PX)
    mid = (white.astype(np.float32) + black.astype(np.float32)) * np.float32(0.5)
    return float(mid[valid].mean(dtype=np.float64)) if valid.any() else 0.0


def _threshold_arg(threshold: float, dtype: np.dtype):
    """The threshold in the precision NumPy compares it with ``dtype`` (float32 frames: float32)."""
    return np.float32(threshold) if dtype == np.float32 else np.float64(threshold)


def _check_outputs(shape, n_axes, coords_out, valid_out, contrast_out, uncertainty_out):
    h, w = shape
    if (
        not isinstance(coords_out, np.ndarray)
        or coords_out.shape != (n_axes, h, w)
        or coords_out.dtype not in _OUT_DTYPES
    ):
        raise ShapeError(
            f"coords_out: expected a float32 or float64 array of shape {(n_axes, h, w)}, got "
            f"{getattr(coords_out, 'shape', None)} {getattr(coords_out, 'dtype', type(coords_out).__name__)}"
        )
    if not isinstance(valid_out, np.ndarray) or valid_out.shape != (h, w) or valid_out.dtype != np.bool_:
        raise ShapeError(f"valid_out: expected a bool array of shape {(h, w)}, got {getattr(valid_out, 'shape', None)}")
    for name, arr in (("contrast_out", contrast_out), ("uncertainty_out", uncertainty_out)):
        if arr is not None and (not isinstance(arr, np.ndarray) or arr.shape != (h, w) or arr.dtype != np.float32):
            raise ShapeError(
                f"{name}: expected None or a float32 array of shape {(h, w)}, got {getattr(arr, 'shape', None)}"
            )
    for name, arr in (("coords_out", coords_out), ("valid_out", valid_out)):
        if not arr.flags.writeable:
            raise InputError(f"{name}: expected a writeable array")


def _gray_outputs(coords_out, valid_out, contrast_out, uncertainty_out) -> _gk.Outputs:
    return _gk.Outputs(
        coords_out,
        valid_out,
        _EMPTY_F32 if contrast_out is None else contrast_out,
        _EMPTY_F32 if uncertainty_out is None else uncertainty_out,
    )


def decode_gray_into(
    codec: GraySource,
    captures: np.ndarray,
    coords_out: np.ndarray,
    valid_out: np.ndarray,
    contrast_out: np.ndarray | None = None,
    uncertainty_out: np.ndarray | None = None,
) -> None:
    """Decode a Gray/binary capture stack into preallocated arrays (the real-time form).

    The same result as :meth:`GrayCodeCodec.decode` (classification, Gray -> binary,
    contrast mask, code range, spill and jump masks), in one pass over the stack.

    Parameters
    ----------
    codec : GrayPlan or GrayCodeCodec
        The plan of the frames (:meth:`GrayCodeCodec.kernel_plan`), or the codec, whose
        :meth:`~lightscan.patterns.Codec.check_captures` then checks the captures (and
        converts RGB stacks to grey).
    captures : (T, H, W) uint8, uint16, float32 or float64
        The frames in the order of ``codec.frame_labels()`` (DN).
    coords_out : (A, H, W) float32 or float64
        Written: the stripe centre per decoded axis (``A`` = the plan's axes, in their
        order), projector px, NaN where invalid. float32 is exact (centres are multiples
        of 0.5 below 2**16).
    valid_out : (H, W) bool
        Written: the validity mask.
    contrast_out : (H, W) float32 or None
        Written when given: white - black (DN), everywhere.
    uncertainty_out : (H, W) float32 or None
        Written when given: stripe width / sqrt(12) (px), NaN where invalid.

    Raises
    ------
    ShapeError
        For a stack of the wrong frame count or outputs of the wrong shape or dtype.
    InputError
        For an unsupported dtype, or a ``codec`` that is neither a GrayPlan nor a Gray-code codec.
    """
    plan, stack = _gray_source(codec, captures)
    _check_dtype(stack, "captures")
    stack = np.ascontiguousarray(stack)
    _check_outputs(stack.shape[1:], len(plan.axes), coords_out, valid_out, contrast_out, uncertainty_out)
    threshold = 0.0
    if plan.settings.method == "global":
        threshold = _global_threshold(plan, stack[plan.white_index], stack[plan.black_index])
    _gk.gray_batch_kernel(
        stack,
        _gray_layout(plan),
        _gray_classify(plan, stack.dtype, threshold),
        _gray_masks(plan, stack.dtype),
        _n_blocks(stack.shape[1]),
        _gray_outputs(coords_out, valid_out, contrast_out, uncertainty_out),
    )


def _correspondence(plan: GrayPlan, coords, valid, contrast, uncertainty) -> Correspondence:
    axes = plan.axis_names
    return Correspondence(
        u_proj=coords[axes.index("u")] if "u" in axes else None,
        v_proj=coords[axes.index("v")] if "v" in axes else None,
        valid=valid,
        projector_size=plan.projector_size,
        contrast=contrast,
        uncertainty_px=uncertainty,
    )


def decode_gray_fast(codec: GraySource, captures: np.ndarray, *, quality: bool = True) -> Correspondence:
    """:meth:`GrayCodeCodec.decode`, compiled and fused: the identical Correspondence, much faster.

    Parameters
    ----------
    codec : GrayPlan or GrayCodeCodec
        The plan of the frames, or the codec (its ``check_captures`` checks the captures
        and converts RGB stacks to grey).
    captures : (T, H, W) array
        The frames in the order of ``codec.frame_labels()``. Given a codec, dtypes other
        than uint8, uint16, float32 and float64 are decoded by its NumPy reference
        (``decode(..., backend="numpy")``); given a plan, they raise :class:`InputError`.
    quality : bool, default True
        Also fill ``contrast`` and ``uncertainty_px``; ``False`` leaves them ``None``
        (less memory traffic).

    Returns
    -------
    Correspondence
        Equal, array for array, to ``codec.decode(captures, backend="numpy")`` (with
        ``quality=True``). ``u_proj`` and ``v_proj`` are views of one (A, H, W) float64 array.

    Raises
    ------
    ShapeError, InputError
        As :meth:`GrayCodeCodec.decode`.

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams
    >>> codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
    >>> corr = decode_gray_fast(codec.kernel_plan(), codec.generate())
    >>> bool((corr.u_proj[0] == np.arange(64)).all())
    True
    """
    plan, stack = _gray_source(codec, captures)
    if stack.dtype not in SUPPORTED_DTYPES and isinstance(codec, GrayPlanSource):
        corr = codec.decode(stack, backend="numpy")  # the NumPy reference
        return corr if quality else _drop_quality(corr)
    _check_dtype(stack, "captures")
    h, w = stack.shape[1:]
    coords = np.empty((len(plan.axes), h, w), np.float64)
    valid = np.empty((h, w), bool)
    contrast = np.empty((h, w), np.float32) if quality else None
    uncertainty = np.empty((h, w), np.float32) if quality else None
    decode_gray_into(plan, stack, coords, valid, contrast, uncertainty)
    return _correspondence(plan, coords, valid, contrast, uncertainty)


def _drop_quality(corr: Correspondence) -> Correspondence:
    return Correspondence(corr.u_proj, corr.v_proj, corr.valid, corr.projector_size)


class StreamingGrayDecoder:
    """Decode Gray/binary captures frame by frame, as they arrive from the Sequencer.

    Each :meth:`push` folds the frame into per-pixel accumulators (the code so far, the
    Gray running bit, a per-pixel ok flag) as soon as everything its classification
    needs has arrived; the last push runs the final contrast / range / spill / jump
    pass, so the Correspondence is ready right after the last frame. The result is
    identical to :meth:`GrayCodeCodec.decode` of the whole stack.

    How much work is left for the last frame depends on the frame order: with
    inverse frames ("inverse" classification) or with ``references="first"`` every
    bit frame is folded on arrival; with ``references="last"`` and a classification
    that needs white and black ("per_pixel", "bounds", "global"), the bit frames are
    kept (copied) until the references arrive and folded then.

    Parameters
    ----------
    codec : GrayPlan or GrayCodeCodec
        The plan of the frames (or the codec, for its :meth:`GrayCodeCodec.kernel_plan`).

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams
    >>> codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 8)))
    >>> stream = StreamingGrayDecoder(codec)
    >>> for frame in codec.generate():
    ...     stream.push(frame)
    >>> bool((stream.result().u_proj[0] == np.arange(64)).all())
    True
    """

    def __init__(self, codec: GraySource) -> None:
        plan = _gray_plan_of(codec)
        self._plan = plan
        self._layout = _gray_layout(plan)
        method = plan.settings.method
        self._needs_refs = method in ("per_pixel", "bounds", "global")
        self._needs_inverse = method in ("inverse", "bounds") and plan.has_inverse
        # frame index -> (axis, position in that axis's bit order)
        self._role: dict[int, tuple[int, int]] = {}
        self._inverse_of: dict[int, int] = {}
        for a, axis in enumerate(plan.axes):
            for k, f_idx in enumerate(axis.bit_frames):
                self._role[f_idx] = (a, k)
                if axis.inverse_frames is not None:
                    self._inverse_of[axis.inverse_frames[k]] = f_idx
        self._shape: tuple[int, int] | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every pushed frame (the accumulators are reused for the next sequence)."""
        self._n = 0
        self._frames: dict[int, np.ndarray] = {}
        self._owned: set[int] = set()
        self._next = [0] * len(self._plan.axes)
        self._threshold: float | None = None
        self._result: Correspondence | None = None
        self._dtype: np.dtype | None = None
        if self._shape is not None:
            self._code.fill(0)
            self._ok.fill(1)

    @property
    def n_pushed(self) -> int:
        """Frames pushed since the start (or the last :meth:`reset`)."""
        return self._n

    @property
    def done(self) -> bool:
        """True once every frame of the codec has been pushed."""
        return self._result is not None

    def push(self, frame: np.ndarray) -> None:
        """Add the next frame (in the order of ``codec.frame_labels()``).

        Parameters
        ----------
        frame : (H, W) uint8, uint16, float32 or float64
            Kept by reference only while it is being folded; frames that must wait
            (a bit frame before its inverse, white/black) are copied.

        Raises
        ------
        InputError
            After the last frame (call :meth:`reset` first), or for an unsupported or changing dtype.
        ShapeError
            For a frame that is not 2-D or not the size of the first one.
        """
        plan = self._plan
        if self._result is not None:
            raise InputError(
                f"push: all {plan.n_frames} frames were pushed already; call reset() to start a new sequence"
            )
        f = np.asarray(frame)
        if f.ndim != 2:
            raise ShapeError(f"frame: expected a grey-level (H, W) image, got shape {f.shape}")
        _check_dtype(f, "frame")
        if self._shape is None or (self._n == 0 and self._shape != f.shape):
            self._allocate(f.shape)
        if f.shape != self._shape:
            raise ShapeError(f"frame: expected shape {self._shape} like the first frame, got {f.shape}")
        if self._dtype is None:
            self._dtype = f.dtype
        elif f.dtype != self._dtype:
            raise InputError(f"frame: expected dtype {self._dtype} like the first frame, got {f.dtype}")
        index = self._n
        self._n += 1
        self._frames[index] = np.ascontiguousarray(f)  # by reference while it is folded
        if plan.settings.method == "global" and self._threshold is None and self._has_refs():
            self._threshold = _global_threshold(plan, self._frames[plan.white_index], self._frames[plan.black_index])
        self._fold_ready()
        if self._n == plan.n_frames:
            self._finalize()
            return
        for i in list(self._frames):
            if i in (plan.white_index, plan.black_index) or not self._folded(i):
                if i not in self._owned:  # kept beyond this call: take a copy (the caller may reuse its buffer)
                    self._frames[i] = self._frames[i].copy()
                    self._owned.add(i)
            else:
                del self._frames[i]
                self._owned.discard(i)

    def result(self) -> Correspondence:
        """The Correspondence, once every frame has been pushed.

        Raises
        ------
        InputError
            If frames are still missing.
        """
        if self._result is None:
            raise InputError(f"result: expected {self._plan.n_frames} frames pushed, got {self._n}")
        return self._result

    # --- internals --------------------------------------------------------------------------------------------

    def _allocate(self, shape: tuple[int, int]) -> None:
        self._shape = shape
        self._code = np.zeros((len(self._plan.axes), *shape), np.int32)
        self._ok = np.ones(shape, np.uint8)

    def _has_refs(self) -> bool:
        return self._plan.white_index in self._frames and self._plan.black_index in self._frames

    def _folded(self, index: int) -> bool:
        if index in self._role:
            a, k = self._role[index]
            return self._next[a] > k
        if index in self._inverse_of:
            return self._folded(self._inverse_of[index])
        return True

    def _fold_ready(self) -> None:
        plan = self._plan
        for a, axis in enumerate(plan.axes):
            while self._next[a] < axis.n_bits:
                k = self._next[a]
                f_idx = axis.bit_frames[k]
                g_idx = axis.inverse_frames[k] if axis.inverse_frames is not None else -1
                if f_idx not in self._frames:
                    break
                if self._needs_inverse and g_idx not in self._frames:
                    break
                if self._needs_refs and not self._has_refs():
                    break
                frame = self._frames[f_idx]
                inverse = self._frames[g_idx] if self._needs_inverse else frame
                white = self._frames[plan.white_index] if self._needs_refs else frame
                black = self._frames[plan.black_index] if self._needs_refs else frame
                threshold = self._threshold if self._threshold is not None else 0.0
                _gk.gray_stream_bit_kernel(
                    frame, inverse, white, black, self._needs_inverse, _gray_classify(plan, frame.dtype, threshold),
                    self._code[a], self._ok,
                )  # fmt: skip
                self._next[a] = k + 1

    def _finalize(self) -> None:
        plan = self._plan
        white = self._frames[plan.white_index]
        black = self._frames[plan.black_index]
        assert self._shape is not None  # set by the first push
        h, w = self._shape
        coords = np.empty((len(plan.axes), h, w), np.float64)
        valid = np.empty((h, w), bool)
        contrast = np.empty((h, w), np.float32)
        uncertainty = np.empty((h, w), np.float32)
        _gk.gray_stream_finalize_kernel(
            white, black, self._code, self._ok, self._layout, _gray_masks(plan, white.dtype), _n_blocks(h),
            _gray_outputs(coords, valid, contrast, uncertainty),
        )  # fmt: skip
        self._result = _correspondence(plan, coords, valid, contrast, uncertainty)
        self._frames.clear()
        self._owned.clear()


# ---------------------------------------------------------------------------------------------------------------
# Phase shifting
# ---------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PhaseMaps:
    """Wrapped phase and modulation of an N-step stack.

    Attributes
    ----------
    phase : (H, W) float32 or float64
        Wrapped phase in [0, 2 pi) (rad), NaN where a frame is not finite.
    modulation : (H, W) float32 or float64
        Fringe amplitude ``B`` (DN).
    """

    phase: np.ndarray
    modulation: np.ndarray


@dataclass(frozen=True)
class UnwrappedMaps:
    """A projector coordinate from two-level temporal unwrapping.

    Attributes
    ----------
    coord_px : (H, W) float32 or float64
        Projector column (or row) in px, NaN where invalid.
    modulation : (H, W) float32 or float64
        Modulation of the fine fringes (DN).
    valid : (H, W) bool
        Both modulations >= ``min_modulation_dn``, the fine and the coarse coordinate
        agree within ``max_error_periods`` fine periods, and the coordinate lies on
        the projector (``[-0.5, extent_px - 0.5]``).
    """

    coord_px: np.ndarray
    modulation: np.ndarray
    valid: np.ndarray


def _shift_coefficients(n_steps: int, shifts) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``a1`` (B cos phi) and ``a2`` (B sin phi) of the least-squares operator of the shift set.

    The operator is cached per shift set (copies are returned): a real-time loop decodes the
    same set every frame, and the pseudo-inverse costs more than a small frame's decode.
    """
    d = np.asarray(2.0 * np.pi * np.arange(n_steps) / n_steps if shifts is None else shifts, dtype=np.float64).reshape(
        -1
    )
    c1, c2 = _shift_operator(n_steps, tuple(d.tolist()))
    return c1.copy(), c2.copy()


@functools.lru_cache(maxsize=64)
def _shift_operator(n_steps: int, shifts: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(shifts, dtype=np.float64)
    if d.size != n_steps or d.size < 3 or not np.all(np.isfinite(d)):
        raise InputError(f"shifts: expected {n_steps} finite phase shifts (rad), got {np.round(d, 6).tolist()}")
    x = np.stack([np.ones_like(d), np.cos(d), np.sin(d)], axis=1)
    if np.linalg.matrix_rank(x) < 3:
        raise InputError(
            f"shifts: expected at least 3 distinct phase shifts modulo 2 pi, got {np.round(d, 6).tolist()}"
        )
    op = np.linalg.pinv(x)
    return np.ascontiguousarray(op[1]), np.ascontiguousarray(op[2])


def _check_frames(frames: np.ndarray, n: int | None, name: str = "frames") -> np.ndarray:
    stack = np.asarray(frames)
    if stack.ndim != 3 or (n is not None and stack.shape[0] != n):
        want = f"({n}, H, W)" if n is not None else "(N, H, W)"
        raise ShapeError(f"{name}: expected shape {want}, got {stack.shape}")
    _check_dtype(stack, name)
    return np.ascontiguousarray(stack)


def _out_array(out: np.ndarray | None, shape, dtype, name: str) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype)
    if not isinstance(out, np.ndarray) or out.shape != tuple(shape) or out.dtype not in _OUT_DTYPES:
        raise ShapeError(
            f"{name}: expected a float32 or float64 array of shape {tuple(shape)}, got {getattr(out, 'shape', None)}"
        )
    return out


def nstep_phase(
    frames: np.ndarray,
    shifts: np.ndarray | None = None,
    *,
    dtype: type = np.float32,
    phase_out: np.ndarray | None = None,
    modulation_out: np.ndarray | None = None,
) -> PhaseMaps:
    """Wrapped phase and modulation of an N-step stack, in one compiled pass.

    Parameters
    ----------
    frames : (N, H, W) uint8, uint16, float32 or float64
        ``I_k = A + B cos(phi - delta_k)`` (DN), N >= 3.
    shifts : (N,) float or None
        ``delta_k`` (rad); ``None`` is ``2 pi k / N``. Any set that determines the model
        (least squares).
    dtype : float32 or float64
        Output dtype when ``phase_out`` / ``modulation_out`` are not given.
    phase_out, modulation_out : (H, W) float32/float64 arrays or None
        Preallocated outputs (reused in a real-time loop).

    Returns
    -------
    PhaseMaps
        Phase in [0, 2 pi). With float64 outputs the arithmetic is float64 and the phase is
        within :data:`FAST_ATAN2_MAX_ERROR_RAD` of :func:`nstep_phase_numpy`; with float32
        outputs (the real-time form: twice the SIMD lanes) the arithmetic is float32 and the
        phase is within :func:`float32_phase_error_bound` (~1e-6 rad for fringes).

    Raises
    ------
    ShapeError, InputError
        For a stack that is not (N, H, W) of a supported dtype, bad shifts or outputs.
    """
    stack = _check_frames(frames, None)
    coef1, coef2 = _shift_coefficients(stack.shape[0], shifts)
    shape = stack.shape[1:]
    phase = _out_array(phase_out, shape, dtype, "phase_out")
    modulation = _out_array(modulation_out, shape, dtype, "modulation_out")
    cdt = np.float32 if phase.dtype == np.float32 and modulation.dtype == np.float32 else np.float64
    fr = _pk.fringes(coef1, coef2, coef1, coef2, cdt)
    _pk.nstep_kernel(stack, fr, _n_blocks(shape[0]), _pk.PhaseOutputs(phase, modulation))
    return PhaseMaps(phase, modulation)


def float32_phase_error_bound(frames: np.ndarray, shifts: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel bound (rad) on how far :func:`nstep_phase`'s float32 phase is from :func:`nstep_phase_numpy`.

    ``5e-8`` (the polynomial) ``+ 4.8e-7`` (float32 rounding of the ratio, the polynomial and
    the wrap, about one ulp of 2 pi) ``+ (N + 1) eps32 sum_k max(|c1_k|, |c2_k|) |I_k - I_0| / B``
    (the rounded sums, whose error moves the point ``(B cos, B sin)`` by at most that much).
    For fringes ``|I_k - I_0| <= 2 B``, so the bound is ~1e-6 rad whatever the background;
    only where the modulation is lost in the noise does it grow (and there the phase is
    masked anyway). Compare with the phase noise from quantization alone,
    ``sqrt(2 / N) 0.29 / B`` rad: at least 1.6e-3 rad for 8-bit captures (B <= 128 DN),
    1600 times the bound, and still 100 times it for 16-bit ones up to B = 2000 DN.

    Parameters
    ----------
    frames : (N, H, W) array
        The stack given to :func:`nstep_phase`.
    shifts : (N,) float or None
        As for :func:`nstep_phase`.

    Returns
    -------
    (H, W) float64
        The bound (rad); ``inf`` where the modulation is 0.
    """
    stack = _check_frames(frames, None)
    coef1, coef2 = _shift_coefficients(stack.shape[0], shifts)
    f = stack.astype(np.float64)
    spread = np.tensordot(np.maximum(np.abs(coef1), np.abs(coef2)), np.abs(f - f[:1]), axes=1)
    modulation = np.hypot(np.tensordot(coef1, f, axes=1), np.tensordot(coef2, f, axes=1))
    eps = float(np.finfo(np.float32).eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(modulation > 0, spread / modulation, np.inf)
    return FAST_ATAN2_MAX_ERROR_RAD + F32_WRAP_ROUNDING_RAD + (stack.shape[0] + 1) * eps * rel


def nstep_phase_numpy(frames: np.ndarray, shifts: np.ndarray | None = None) -> PhaseMaps:
    """NumPy reference of :func:`nstep_phase` (float64): ``atan2(a2, a1)`` wrapped into [0, 2 pi), ``hypot(a1, a2)``.

    ``a1 = sum_k c1_k I_k``, ``a2 = sum_k c2_k I_k`` with ``c1, c2`` the rows of the
    least-squares operator of the shift set (``2/N cos(delta_k)``, ``2/N sin(delta_k)``
    for equal shifts: the standard N-step formula).
    """
    stack = _check_frames(frames, None)
    coef1, coef2 = _shift_coefficients(stack.shape[0], shifts)
    f = stack.astype(np.float64)
    a1 = np.tensordot(coef1, f, axes=1)
    a2 = np.tensordot(coef2, f, axes=1)
    phase = np.mod(np.arctan2(a2, a1), 2.0 * np.pi)
    phase = np.where(phase >= 2.0 * np.pi, phase - 2.0 * np.pi, phase)
    return PhaseMaps(phase, np.hypot(a1, a2))


Method2 = Literal["heterodyne", "cue"]
#: What the two-level kernels decode from: a phase codec's plan (one axis of two fringes unwrapped by
#: ``"cue"`` or ``"heterodyne"``) or the plan of that one axis.
TwoLevelSource = PhaseDecodePlan | PhaseAxisPlan


def _check_n_steps(n_steps) -> int:
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 3:
        raise InputError(f"n_steps: expected an integer >= 3, got {n_steps!r}")
    return int(n_steps)


def _coarse_pitch(method: str, pf: float, p2: float, extent: float) -> float:
    """The coarse pitch (px) of a fine + second pair: the beat's for ``"heterodyne"``, checked to cover ``extent``."""
    if method == "heterodyne":
        if not p2 > pf:
            raise InputError(
                f"pitch_second_px: expected a pitch > pitch_fine_px = {pf} px for a heterodyne beat, got {p2}"
            )
        pc = pf * p2 / (p2 - pf)
    else:
        pc = p2
    if pc < extent * (1 - 1e-9):  # rounding of p1 p2 / (p2 - p1)
        raise InputError(
            f"pitch_second_px: the coarse pitch ({'beat ' if method == 'heterodyne' else ''}{pc:.6g} px) must cover "
            f"extent_px = {extent:g} px to be unambiguous, got pitch_second_px = {p2}"
        )
    return pc


def _mask_thresholds(dtype: np.dtype, min_modulation_dn, max_error_periods) -> tuple[float, float]:
    mm = default_min_contrast(dtype) / 2.0 if min_modulation_dn is None else float(min_modulation_dn)
    if not math.isfinite(mm):
        raise InputError(f"min_modulation_dn: expected a finite number (DN) or None, got {min_modulation_dn!r}")
    me = float(max_error_periods)
    if not 0.0 < me <= 0.5:
        raise InputError(f"max_error_periods: expected a number in (0, 0.5], got {max_error_periods!r}")
    return mm, me


def two_level_plan(
    *,
    n_steps: int,
    pitch_fine_px: float,
    pitch_second_px: float,
    extent_px: float,
    method: Method2 = "heterodyne",
    axis: Literal["u", "v"] = "u",
) -> PhaseAxisPlan:
    """The :class:`~lightscan.decode.phase_plan.PhaseAxisPlan` of two N-step fringe sets in one stack.

    Frames ``0 .. N - 1`` are the fine set (pitch ``pitch_fine_px``), frames ``N .. 2 N - 1`` the
    second set (``pitch_second_px``), each with the shifts ``2 pi k / N``; ``"cue"``: the second set
    is a one-period cue; ``"heterodyne"``: the two beat (beat pitch ``p1 p2 / (p2 - p1)``). Either
    coarse pitch must cover ``extent_px``. This is the plan :func:`unwrap_two_level` and
    :func:`phase_to_points` build from their keyword form.

    Raises
    ------
    InputError
        For a bad ``n_steps``, ``method``, pitch or extent, or pitches that do not cover ``extent_px``.

    Examples
    --------
    >>> plan = two_level_plan(n_steps=3, pitch_fine_px=16, pitch_second_px=400, extent_px=400, method="cue")
    >>> plan.unwrap, plan.pitch_px, [f.indices for f in plan.fringes]
    ('cue', 16.0, [(0, 1, 2), (3, 4, 5)])
    """
    check_choice(method, ("heterodyne", "cue"), "method")
    check_choice(axis, ("u", "v"), "axis")
    n = _check_n_steps(n_steps)
    pf = check_positive(pitch_fine_px, "pitch_fine_px")
    p2 = check_positive(pitch_second_px, "pitch_second_px")
    extent = check_positive(extent_px, "extent_px")
    pc = _coarse_pitch(method, pf, p2, extent)
    shifts = tuple((2.0 * np.pi * np.arange(n) / n).tolist())  # the convention of the module notes
    fringes = (
        FringePlan(tuple(range(n)), shifts, pf, "lsq"),
        FringePlan(tuple(range(n, 2 * n)), shifts, p2, "lsq"),
    )
    beats = (pf, pc) if method == "heterodyne" else ()
    return PhaseAxisPlan(axis, math.ceil(extent), fringes, method, 0.0, beats)


@dataclass(frozen=True)
class _TwoLevel:
    """A two-level axis as the kernels take it: the fringe rows, the constants' inputs, the frame count."""

    cos_f: np.ndarray
    sin_f: np.ndarray
    cos_c: np.ndarray
    sin_c: np.ndarray
    first_f: int
    first_c: int
    pitch_f: float
    pitch_c: float
    heterodyne: bool
    start: float
    origin: float
    extent: float
    n_frames: int
    min_modulation_dn: float | None
    max_error_periods: float
    axis: str

    def bundles(self, frames_dtype: np.dtype, compute_dtype, min_modulation_dn, max_error_periods):
        """``(Fringes, UnwrapConsts)`` in ``compute_dtype`` (the keywords override the plan's thresholds)."""
        mm, me = _mask_thresholds(
            frames_dtype,
            self.min_modulation_dn if min_modulation_dn is None else min_modulation_dn,
            self.max_error_periods if max_error_periods is None else max_error_periods,
        )
        fr = _pk.fringes(self.cos_f, self.sin_f, self.cos_c, self.sin_c, compute_dtype, self.first_f, self.first_c)
        k = _pk.unwrap_constants(
            compute_dtype, self.pitch_f, self.pitch_c, self.heterodyne, mm, me, self.extent, self.start, self.origin
        )
        return fr, k


def _contiguous_first(indices: tuple[int, ...], name: str) -> int:
    if list(indices) != list(range(indices[0], indices[0] + len(indices))):
        raise InputError(
            f"plan: the two-level kernels read each fringe from consecutive frames, {name} uses {list(indices)}; "
            "decode it with decode_phase_plan"
        )
    return int(indices[0])


def _two_level(source, axis, legacy: dict) -> _TwoLevel:
    """The plan (given, or built from the keyword form ``legacy``) of a two-level decode, checked for the kernels."""
    given = {k: v for k, v in legacy.items() if v is not None}
    if source is None:
        missing = [k for k in ("n_steps", "pitch_fine_px", "pitch_second_px", "extent_px") if k not in given]
        if missing:
            raise InputError(f"plan: expected a PhaseDecodePlan / PhaseAxisPlan, or the keywords {missing}")
        source = two_level_plan(**{"method": "heterodyne", **given})
    elif given:
        raise InputError(f"plan: give a plan or the keywords {sorted(given)}, not both")
    masks = None
    n_frames = None
    if isinstance(source, PhaseDecodePlan):
        names = [a.axis for a in source.axes]
        if axis is None and len(names) != 1:
            raise InputError(f"axis: the plan decodes the axes {names}; name the one to unwrap")
        a = source.axes[names.index(axis)] if axis is not None and axis in names else source.axes[0]
        if axis is not None and axis not in names:
            raise InputError(f"axis: expected one of the plan's axes {names}, got {axis!r}")
        masks, n_frames, source = source.masks, source.n_frames, a
    if not isinstance(source, PhaseAxisPlan):
        raise InputError(f"plan: expected a PhaseDecodePlan or a PhaseAxisPlan, got {type(source).__name__}")
    if source.unwrap not in ("cue", "heterodyne") or len(source.fringes) != 2:
        raise InputError(
            f"plan: the two-level kernels unwrap one fringe by a cue or a two-fringe heterodyne beat, got "
            f"{source.unwrap!r} with {len(source.fringes)} fringe(s); decode it with decode_phase_plan"
        )
    fine, second = source.fringes
    pc = second.pitch_px if source.unwrap == "cue" else float(source.beat_pitches_px[1])
    if not pc > 0:
        raise InputError(f"plan: expected a positive beat pitch (fine fringe first), got {pc} px")
    if pc < source.extent_px * (1 - 1e-9):
        raise InputError(
            f"plan: the coarse pitch ({pc:.6g} px) must cover extent_px = {source.extent_px} px to be unambiguous"
        )
    cf, sf = _shift_operator(len(fine.indices), fine.shifts_rad)
    cc, sc = _shift_operator(len(second.indices), second.shifts_rad)
    used = max(max(fine.indices), max(second.indices)) + 1
    return _TwoLevel(
        cf, sf, cc, sc,
        _contiguous_first(fine.indices, "the fine fringe"),
        _contiguous_first(second.indices, "the second fringe"),
        float(fine.pitch_px), float(pc), source.unwrap == "heterodyne", float(source.start_rad),
        float(masks.origin_px) if masks is not None else 0.0,
        float(given.get("extent_px", source.extent_px)),  # the keyword form's extent may be fractional
        n_frames if n_frames is not None else used,
        masks.min_modulation_dn if masks is not None else None,
        masks.max_error_periods if masks is not None else 0.25,
        source.axis,
    )  # fmt: skip


def _two_level_frames(frames, tl: _TwoLevel, legacy_n_steps) -> np.ndarray:
    n = 2 * int(legacy_n_steps) if legacy_n_steps is not None else tl.n_frames
    return _check_frames(frames, n)


def unwrap_two_level(
    frames: np.ndarray,
    plan: TwoLevelSource | None = None,
    *,
    axis: Literal["u", "v"] | None = None,
    min_modulation_dn: float | None = None,
    max_error_periods: float | None = None,
    dtype: type = np.float32,
    coord_out: np.ndarray | None = None,
    modulation_out: np.ndarray | None = None,
    valid_out: np.ndarray | None = None,
    n_steps: int | None = None,
    pitch_fine_px: float | None = None,
    pitch_second_px: float | None = None,
    extent_px: float | None = None,
    method: Method2 | None = None,
) -> UnwrappedMaps:
    """Projector coordinate from two N-step fringe sets: phase, modulation and unwrapping in one pass.

    The fast per-pixel path of a two-fringe phase axis (a fine fringe unwrapped by a one-period
    cue or by a heterodyne beat), decoded from the same plan as the codec's
    :func:`decode_phase_plan`. It computes the per-pixel masks only (both modulations, the
    agreement of the levels, the projector range); the codec decode's saturation, jump, spill
    and support masks and ``uncertainty_px`` are :func:`decode_phase_plan`'s — use that for a
    scan, this for a real-time coordinate map.

    Parameters
    ----------
    frames : (T, H, W) uint8, uint16, float32 or float64
        The plan's frames (``T = plan.n_frames``; for a :class:`PhaseAxisPlan` at least its
        frames). Keyword form: first the N frames of the fine fringes, then the N of the second set.
    plan : PhaseDecodePlan or PhaseAxisPlan or None
        A codec's plan (``codec.decode_plan(dtype)``; its ``masks`` give the modulation and
        agreement thresholds and the phase origin) or one axis's plan (:func:`two_level_plan`);
        the axis must be ``"cue"`` or a two-fringe ``"heterodyne"``, each fringe on consecutive frames.
    axis : {"u", "v"} or None
        The axis of a several-axis :class:`PhaseDecodePlan` to unwrap.
    min_modulation_dn : float or None
        Smallest accepted modulation of each set (DN); ``None``: the plan's, else 2 % of the
        dtype's full scale (half of the Gray default contrast).
    max_error_periods : float in (0, 0.5] or None
        Largest accepted disagreement between the coarse and the unwrapped coordinate, in fine
        periods (the consistency check); ``None``: the plan's, else 0.25.
    dtype : float32 or float64
        Output dtype of the coordinate and the modulation when not given. The arithmetic
        follows: float64 outputs are computed in float64 (the mask equals
        :func:`unwrap_two_level_numpy`'s, the coordinate within the polynomial atan2's error),
        float32 outputs in float32 (the real-time form; coordinate within ~1e-4 px, the mask
        the same but within float32 rounding of a threshold).
    coord_out, modulation_out, valid_out : arrays or None
        Preallocated outputs.
    n_steps, pitch_fine_px, pitch_second_px, extent_px, method
        The keyword form instead of ``plan`` (:func:`two_level_plan`'s parameters; ``method``
        ``"heterodyne"`` by default).

    Returns
    -------
    UnwrappedMaps

    Raises
    ------
    ShapeError, InputError
        For bad frames, a plan the two-level kernel cannot decode, both a plan and the keyword
        form, pitches that do not cover the extent or bad outputs.
    """
    legacy = dict(
        n_steps=n_steps,
        pitch_fine_px=pitch_fine_px,
        pitch_second_px=pitch_second_px,
        extent_px=extent_px,
        method=method,
    )
    tl = _two_level(plan, axis, legacy)
    stack = _two_level_frames(frames, tl, n_steps)
    shape = stack.shape[1:]
    coord = _out_array(coord_out, shape, dtype, "coord_out")
    modulation = _out_array(modulation_out, shape, dtype, "modulation_out")
    if valid_out is None:
        valid = np.empty(shape, bool)
    elif not isinstance(valid_out, np.ndarray) or valid_out.shape != shape or valid_out.dtype != np.bool_:
        raise ShapeError(f"valid_out: expected a bool array of shape {shape}, got {getattr(valid_out, 'shape', None)}")
    else:
        valid = valid_out
    cdt = np.float32 if coord.dtype == np.float32 and modulation.dtype == np.float32 else np.float64
    fr, k = tl.bundles(stack.dtype, cdt, min_modulation_dn, max_error_periods)
    _pk.two_level_kernel(stack, fr, k, _n_blocks(shape[0]), _pk.UnwrapOutputs(coord, modulation, valid))
    return UnwrappedMaps(coord, modulation, valid)


def unwrap_two_level_numpy(
    frames: np.ndarray,
    *,
    n_steps: int,
    pitch_fine_px: float,
    pitch_second_px: float,
    extent_px: float,
    method: Method2 = "heterodyne",
    min_modulation_dn: float | None = None,
    max_error_periods: float = 0.25,
) -> UnwrappedMaps:
    """NumPy reference of :func:`unwrap_two_level` (float64), the readable specification.

    ``u_c = phi_c p_c / 2 pi`` (coarse), ``u_f = phi_f p_f / 2 pi`` (fine, wrapped),
    ``u = u_f + floor((u_c - u_f) / p_f + 1/2) p_f``; valid where both modulations reach
    ``min_modulation_dn``, ``|u_c - u| <= max_error_periods p_f`` and u is on the projector.
    """
    plan = two_level_plan(
        n_steps=n_steps, pitch_fine_px=pitch_fine_px, pitch_second_px=pitch_second_px, extent_px=extent_px,
        method=method,
    )  # fmt: skip
    n = int(n_steps)
    stack = _check_frames(frames, 2 * n)
    mm, me = _mask_thresholds(stack.dtype, min_modulation_dn, max_error_periods)
    pf = plan.pitch_px
    pc = plan.beat_pitches_px[1] if method == "heterodyne" else plan.fringes[1].pitch_px
    extent = float(extent_px)
    fine = nstep_phase_numpy(stack[:n])
    second = nstep_phase_numpy(stack[n:])
    phc = second.phase
    if method == "heterodyne":
        beat = fine.phase - second.phase
        phc = np.where(beat < 0, beat + 2 * np.pi, beat)
    uc = phc * (pc / (2 * np.pi))
    uf = fine.phase * (pf / (2 * np.pi))
    u = uf + np.floor((uc - uf) * (1.0 / pf) + 0.5) * pf
    err = (uc - u) * (1.0 / pf)
    with np.errstate(invalid="ignore"):
        valid = (
            (fine.modulation >= mm)
            & (second.modulation >= mm)
            & (np.abs(err) <= me)
            & (u >= -0.5)
            & (u <= extent - 0.5)
        )
    return UnwrappedMaps(np.where(valid, u, np.nan), fine.modulation, valid)


def phase_to_points(
    frames: np.ndarray,
    table,
    plan: TwoLevelSource | None = None,
    *,
    axis: Literal["u", "v"] | None = None,
    min_modulation_dn: float | None = None,
    max_error_periods: float | None = None,
    dtype: type = np.float32,
    compute_dtype: type = np.float32,
    out=None,
    n_steps: int | None = None,
    pitch_fine_px: float | None = None,
    pitch_second_px: float | None = None,
    method: Method2 | None = None,
):
    """Captures straight to a point map: N-step phase, two-level unwrapping and triangulation fused in one pass.

    The real-time path of a two-fringe phase scan (a separate fast path, not the codec decode):
    per block of rows (both cores) the two phases, the unwrapped projector coordinate and its
    per-pixel mask (as :func:`unwrap_two_level`: both modulations, the agreement of the levels,
    the projector range) and the depth along each pixel's ray (from a coarse-grid
    :class:`~lightscan.geometry.grid_triangulate.GridTriangulationTable`) are computed and
    ``(x, y, z)`` is written once; no coordinate map is materialized. It skips what the codec
    decode (:func:`decode_phase_plan`, then ``triangulate_fast``: the product path of a scan)
    adds: the saturation, jump, spill and support masks and ``uncertainty_px``. Use it for a
    live preview or a measurement loop on clean captures; use the codec decode for a scan.

    Parameters
    ----------
    frames : (T, H, W) uint8, uint16, float32 or float64
        The plan's frames, of the table's camera size (keyword form: N fine frames then N frames
        of the second set, see :func:`unwrap_two_level`).
    table : GridTriangulationTable
        Built for this camera and the decoded axis (its projector extent is the axis's).
    plan : PhaseDecodePlan or PhaseAxisPlan or None
        As :func:`unwrap_two_level` (the axis must be the table's).
    axis, min_modulation_dn, max_error_periods
        As :func:`unwrap_two_level`.
    dtype : float32 or float64
        Dtype of the points when ``out`` is None. float32 (the default) halves the output
        (27.6 MB instead of 55 MB at 1920x1200) and rounds to ~6e-8 relative (3e-5 mm at 500 mm).
    compute_dtype : float32 or float64
        Arithmetic of the kernel. float32 (the default, the real-time path: 8 SIMD lanes, ~1.8x
        faster) computes the phases within ~3e-7 rad, the coordinate within ~1e-4 px and the
        points within ~1e-3 mm of the float64 kernel. float64 reproduces :func:`unwrap_two_level`'s
        coordinate within 1e-12 px. Either mask equals :func:`unwrap_two_level`'s (and
        ``triangulate``'s) except at pixels that lie on a threshold within rounding — uint8
        frames make exact ties happen: 1-2 px of 2.3 million in the benchmark, as between
        :func:`unwrap_two_level` and :func:`unwrap_two_level_numpy` themselves.
    out : PointMap or None
        A point map of the camera's size (C-contiguous float32/float64 points) to overwrite.
    n_steps, pitch_fine_px, pitch_second_px, method
        The keyword form instead of ``plan`` (``method`` ``"cue"`` by default here; the extent is the table's).

    Returns
    -------
    PointMap
        ``points_mm (H, W, 3)`` in the rig's world frame (``frame="world"``), NaN where
        invalid; ``valid`` = the unwrapping mask and a point in front of both devices.

    Raises
    ------
    ShapeError, InputError
        For bad frames, pitches, plan, ``dtype`` or ``out``, or a table that is not a GridTriangulationTable.
    CalibrationError
        When the frames are not the size of the table's camera.

    Examples
    --------
    >>> from lightscan.sim.default_rig import scaled_rig_model
    >>> from lightscan.geometry.grid_triangulate import GridTriangulationTable
    >>> rig = scaled_rig_model(0.125)
    >>> table = GridTriangulationTable.build(rig)
    >>> h, w = rig.cameras[0].size.shape
    >>> pm = phase_to_points(np.zeros((6, h, w), np.uint8), table, n_steps=3, pitch_fine_px=16,
    ...                      pitch_second_px=rig.projector.size.width)
    >>> pm.points_mm.dtype, bool(pm.valid.any())
    (dtype('float32'), False)
    """
    from lightscan._core.errors import CalibrationError
    from lightscan.decode._kernels import fused as _fk
    from lightscan.geometry.grid_triangulate import GridTriangulationTable, n_blocks
    from lightscan.geometry.pointmap import PointMap

    if not isinstance(table, GridTriangulationTable):
        raise InputError(f"table: expected a GridTriangulationTable, got {type(table).__name__}")
    legacy: dict[str, object] = dict(
        n_steps=n_steps, pitch_fine_px=pitch_fine_px, pitch_second_px=pitch_second_px, method=method
    )
    if plan is None:
        legacy.update(method="cue" if method is None else method, axis=table.axis, extent_px=table.extent_px)
    tl = _two_level(plan, axis, legacy)
    if tl.axis != table.axis or tl.extent != table.extent_px:
        raise InputError(
            f"table: built for axis {table.axis!r} of extent {table.extent_px} px, the plan decodes "
            f"{tl.axis!r} of {tl.extent:g} px"
        )
    stack = _two_level_frames(frames, tl, n_steps)
    h, w = table.camera_size.shape
    if stack.shape[1:] != (h, w):
        raise CalibrationError(
            f"frames: the table is for {w}x{h} images, the frames are {stack.shape[2]}x{stack.shape[1]}"
        )
    cdt = np.dtype(compute_dtype)
    if cdt not in (np.float32, np.float64):
        raise InputError(f"compute_dtype: expected float32 or float64, got {cdt}")
    points, valid = table.check_out(out, dtype)
    fr, k = tl.bundles(stack.dtype, cdt, min_modulation_dn, max_error_periods)
    _fk.phase_points_kernel(stack, fr, k, *table.kernel_table(cdt), n_blocks(h), _fk.PointsOutputs(points, valid))
    return out if out is not None else PointMap(points, valid, "world", None)


# ---------------------------------------------------------------------------------------------------------------
# Phase codecs: a PhaseDecodePlan -> Correspondence (the default decode of every phase codec)
# ---------------------------------------------------------------------------------------------------------------

#: Bound on ``|coordinate - reference coordinate|`` of :func:`decode_phase_plan` per finest pitch (px per px of
#: pitch): the polynomial atan2's error (:data:`FAST_ATAN2_MAX_ERROR_RAD`) plus float64 rounding of the phase
#: sums and of the unwrapping (a few ulp of the absolute phase, < 1e-12 rad at 2 pi x 1000 periods), over 2 pi.
PHASE_COORD_TOLERANCE_PER_PITCH = (FAST_ATAN2_MAX_ERROR_RAD + 1e-12) / (2.0 * math.pi)


@functools.lru_cache(maxsize=64)
def _axis_bundles(axis: PhaseAxisPlan, masks: PhaseMaskPlan, noise: PhaseNoisePlan, float_frames: bool):
    """The kernel bundles of one axis (cached: a plan is immutable, a real-time loop reuses it)."""
    from lightscan.decode.phase import shift_design

    n_lv = len(axis.fringes)
    n_max = max(len(f.indices) for f in axis.fringes)
    idx = np.full((n_lv, n_max), -1, np.int64)
    op = np.zeros((n_lv, 3, n_max), np.float64)
    nsteps = np.zeros(n_lv, np.int64)
    formula = np.zeros(n_lv, np.int64)
    start = np.zeros(n_lv, np.float64)
    direction = np.ones(n_lv, np.float64)
    codes = {"lsq": _pc.FORMULA_LSQ, "three_step": _pc.FORMULA_THREE_STEP, "four_step": _pc.FORMULA_FOUR_STEP}
    for lvl, f in enumerate(axis.fringes):
        n = len(f.indices)
        idx[lvl, :n] = f.indices
        op[lvl, :, :n] = shift_design(np.asarray(f.shifts_rad))[0]
        nsteps[lvl] = n
        formula[lvl] = codes[f.formula]
        # the closed forms wrap start + psi by exact steps for |start| <= 2 pi (a larger start is reduced once)
        start[lvl] = f.start_rad if abs(f.start_rad) <= 2.0 * math.pi else float(np.mod(f.start_rad, 2.0 * math.pi))
        direction[lvl] = f.direction
    levels = _pc.Levels(idx, nsteps, formula, op, start, direction)
    ratio = axis.fringes[1].pitch_px / axis.fringes[0].pitch_px if axis.unwrap == "cue" else 1.0
    beat = np.asarray(axis.beat_pitches_px if axis.beat_pitches_px else (axis.pitch_px,), np.float64)
    unwrap = _pc.Unwrap(
        _pc.UNWRAP_CODES[axis.unwrap],
        float(axis.start_rad),
        float(ratio),
        beat,
        np.asarray(axis.gray_indices if axis.gray_indices else (0,), np.int64)[: len(axis.gray_indices)],
        int(axis.gray_max_code),
        float(masks.max_error_periods),
    )
    sat = masks.saturation_dn
    mm = float(masks.min_modulation_dn)
    pixel = _pc.PixelMasks(
        mm * mm if mm > 0 else -1.0,
        (3.0 * mm) ** 2 if mm > 0 else -1.0,
        (2.0 * mm) ** 2 if mm > 0 else -1.0,
        float(sat) if sat is not None else math.inf,
        bool(float_frames),
        float(axis.pitch_px),
        float(masks.origin_px),
        -0.5,
        float(axis.extent_px) - 0.5,
    )
    cov = shift_design(np.asarray(axis.fringes[0].shifts_rad))[1]
    c11, c22, c12 = float(cov[1, 1]), float(cov[2, 2]), float(cov[1, 2])
    iso = abs(c11 - c22) <= 1e-12 * c11 and abs(c12) <= 1e-12 * c11
    gain = noise.electrons_per_dn
    noise_b = _pc.Noise(
        float(noise.read_noise_dn**2 + noise.quantization_step_dn**2 / 12.0),
        0.0 if gain is None else 1.0 / float(gain),
        0.5 * (c11 + c22) if iso else c11,
        c22,
        c12,
        iso,
    )
    jump = masks.max_jump_periods
    spill = masks.min_relative_modulation
    neighbours = _pc.Neighbours(
        jump is not None,
        float(jump * axis.pitch_px) if jump is not None else 1.0,
        spill is not None,
        np.float32(spill if spill is not None else 0.5),
        int(masks.spill_window_px) // 2,
        int(masks.min_support),
    )
    return levels, unwrap, pixel, noise_b, neighbours


def _spatial_coordinate(phase: np.ndarray, ok: np.ndarray, axis: PhaseAxisPlan, origin_px: float):
    """The ``spatial`` method after the kernel: scikit-image unwrapping, the period offset, the coordinate."""
    from lightscan.decode.unwrap import spatial_unwrap

    absolute, ok = spatial_unwrap(phase, ok)
    pitch = axis.pitch_px
    if ok.any():
        coord = origin_px + pitch * absolute[ok] / (2.0 * math.pi)
        absolute = absolute + 2.0 * math.pi * np.rint((axis.anchor_px - np.median(coord)) / pitch)
    coord = origin_px + pitch * absolute / (2.0 * math.pi)
    with np.errstate(invalid="ignore"):
        ok &= (coord >= -0.5) & (coord <= axis.extent_px - 0.5)
    return coord, ok


@dataclass
class PhaseDecodeBuffers:
    """Preallocated outputs and scratch of :func:`decode_phase_into` for ``A`` axes of ``(H, W)`` captures.

    The first axis decodes straight into the outputs (its mask into ``valid``, B into ``contrast``,
    sigma into ``uncertainty``); ``ok``, ``modulation`` and ``sigma`` are the scratch of the others.
    """

    coords: np.ndarray  # (A, H, W) float64
    valid: np.ndarray  # (H, W) bool
    contrast: np.ndarray  # (H, W) float32
    uncertainty: np.ndarray  # (H, W) float32
    ok: np.ndarray  # (H, W) bool scratch
    ok_tmp: np.ndarray  # (H, W) bool scratch
    modulation: np.ndarray  # (H, W) float32 scratch
    sigma: np.ndarray  # (H, W) float32 scratch
    local_max: np.ndarray  # (H, W) float32 scratch

    @classmethod
    def allocate(cls, n_axes: int, shape: tuple[int, int]) -> PhaseDecodeBuffers:
        """New buffers for ``n_axes`` axes of ``shape = (H, W)`` captures."""
        return cls(
            np.empty((n_axes, *shape), np.float64),
            np.empty(shape, bool),
            np.empty(shape, np.float32),
            np.empty(shape, np.float32),
            np.empty(shape, bool),
            np.empty(shape, bool),
            np.empty(shape, np.float32),
            np.empty(shape, np.float32),
            np.empty(shape, np.float32),
        )


def decode_phase_into(plan: PhaseDecodePlan, captures: np.ndarray, buffers: PhaseDecodeBuffers) -> None:
    """Decode a phase codec's captures by its plan into preallocated buffers (the real-time form).

    Per axis: :func:`~lightscan.decode._kernels.phase_codec.phase_axis_kernel` (phases, masks,
    unwrapping, coordinate, uncertainty), then for ``spatial`` axes scikit-image's unwrapping, then
    :func:`~lightscan.decode._kernels.phase_codec.neighbour_masks_kernel` (jump, spill, support).
    ``buffers.coords[a]`` gets axis ``a``'s coordinate (projector px, NaN where invalid),
    ``buffers.valid`` the mask (all axes), ``buffers.contrast`` ``2 B`` of the first axis's finest
    fringe (DN), ``buffers.uncertainty`` the largest axis sigma (px, NaN where invalid).

    Raises
    ------
    ShapeError, InputError
        For captures that are not ``(n_frames, H, W)`` of a supported dtype, or buffers of another shape.
    """
    stack = _check_frames(captures, plan.n_frames, "captures")
    shape = stack.shape[1:]
    if buffers.coords.shape != (len(plan.axes), *shape):
        raise ShapeError(
            f"buffers: expected buffers for {len(plan.axes)} axes of {shape}, got coords {buffers.coords.shape}"
        )
    nb = _n_blocks(shape[0])
    float_frames = stack.dtype.kind == "f"
    b = buffers
    for a, axis in enumerate(plan.axes):
        levels, unwrap, pixel, noise, neighbours = _axis_bundles(axis, plan.masks, plan.noise, float_frames)
        coord = b.coords[a]
        ok, mod, sigma = (b.valid, b.contrast, b.uncertainty) if a == 0 else (b.ok, b.modulation, b.sigma)
        _pc.phase_axis_kernel(stack, levels, unwrap, pixel, noise, nb, coord, ok, mod, sigma)
        if axis.unwrap == "spatial":
            c, o = _spatial_coordinate(coord, ok, axis, plan.masks.origin_px)
            coord[...] = c
            ok[...] = o
        _pc.neighbour_masks_kernel(coord, ok, mod, neighbours, nb, b.ok_tmp, b.local_max)
        if a > 0:
            np.logical_and(b.valid, ok, out=b.valid)
            np.maximum(b.uncertainty, sigma, out=b.uncertainty)
    np.multiply(b.contrast, np.float32(2.0), out=b.contrast)
    _pc.invalidate_kernel(b.coords, b.valid, b.uncertainty, nb)


def decode_phase_plan(plan: PhaseDecodePlan, captures: np.ndarray) -> Correspondence:
    """Decode a phase codec's captures by its plan: the compiled form of the codec's NumPy decode.

    Parameters
    ----------
    plan : PhaseDecodePlan
        From the codec (``codec.decode_plan(dtype)``).
    captures : (T, H, W) uint8, uint16, float32 or float64
        The frames in the codec's order (DN).

    Returns
    -------
    Correspondence
        ``u_proj`` / ``v_proj`` as the axes of the plan (views of one (A, H, W) float64 array).
        Equal to the codec's ``decode(..., backend="numpy")`` but at threshold ties, coordinates within
        :data:`PHASE_COORD_TOLERANCE_PER_PITCH` x the finest pitch (see the module table).

    Raises
    ------
    ShapeError, InputError
        As :func:`decode_phase_into`.
    """
    stack = _check_frames(captures, plan.n_frames, "captures")
    buffers = PhaseDecodeBuffers.allocate(len(plan.axes), stack.shape[1:])
    decode_phase_into(plan, stack, buffers)
    names = [a.axis for a in plan.axes]
    return Correspondence(
        u_proj=buffers.coords[names.index("u")] if "u" in names else None,
        v_proj=buffers.coords[names.index("v")] if "v" in names else None,
        valid=buffers.valid,
        projector_size=plan.projector_size,
        contrast=buffers.contrast,
        uncertainty_px=buffers.uncertainty,
    )


def fast_atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The kernels' polynomial ``atan2`` in (-pi, pi] (float64), within :data:`FAST_ATAN2_MAX_ERROR_RAD` of ``np.arctan2``.

    NaN where ``y`` or ``x`` is not finite. Inputs broadcast.
    """
    yb, xb = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    yf = np.ascontiguousarray(yb).reshape(-1)
    xf = np.ascontiguousarray(xb).reshape(-1)
    out = np.empty(yf.size, np.float64)
    _pk.fast_atan2_kernel(yf, xf, out)
    return out.reshape(yb.shape)


# ---------------------------------------------------------------------------------------------------------------
# Warm-up
# ---------------------------------------------------------------------------------------------------------------


#: Kernel groups of :func:`warm_up` and what each compiles. ``"gray"`` and ``"triangulate"`` are
#: exactly what the default scan runs (``GrayCodeCodec.decode``, then the product path's cached grid
#: table in float64 with a mask); the set-up compiles those two, one process each.
WARM_UP_GROUPS = {
    "gray": "decode_gray_fast (the batch Gray kernel that GrayCodeCodec.decode runs)",
    "gray_into": "decode_gray_into (the Gray kernel writing into preallocated float32 outputs)",
    "gray_stream": "StreamingGrayDecoder",
    "phase": "nstep_phase, unwrap_two_level and the phase codecs' decode (phase_codec kernels)",
    "triangulate": "the product path's GridTriangulationTable point kernel (float64, with a mask)",
    "tables": "the other grid-table variants, the per-pixel TriangulationTable kernels, fast_atan2",
    "points": "phase_to_points (the fused captures -> points kernels)",
}


def warm_up(
    dtypes: tuple = (np.uint8, np.uint16), *, groups: tuple[str, ...] = tuple(WARM_UP_GROUPS)
) -> dict[str, float]:
    """Compile (or load from the cache) every kernel for the common capture dtypes.

    With the on-disk cache filled (after the first run after installation) this takes
    well under a second; with an empty cache it compiles, which is the cold-start cost.

    Parameters
    ----------
    dtypes : tuple of dtypes
        Capture dtypes to prepare (each among :data:`SUPPORTED_DTYPES`).
    groups : tuple of str
        Kernel groups to compile (keys of :data:`WARM_UP_GROUPS`; default all). The default
        scan (Gray code, uint8 captures, then triangulation) needs exactly
        ``warm_up((np.uint8,), groups=("gray", "triangulate"))``.

    Returns
    -------
    dict of str to float
        Seconds spent per timing entry of the groups compiled (``"gray"``, ``"gray_into"``,
        ``"gray_stream"``; ``"phase"``, ``"unwrap"``, ``"phase_codecs"``; ``"triangulate"``;
        ``"tables"``; ``"points"``) and ``"total"``.

    Raises
    ------
    InputError
        For an unsupported dtype or an unknown group.
    """
    for g in groups:
        check_choice(g, tuple(WARM_UP_GROUPS), "groups")
    from lightscan._core.types import ImageSize
    from lightscan.geometry.fast_triangulate import _warm_up as _warm_tri
    from lightscan.geometry.grid_triangulate import _warm_up as _warm_grid

    times: dict[str, float] = {}
    plan, frames = _warm_gray_plan(ImageSize(16, 4))
    start_all = time.perf_counter()
    names = tuple(g for g in ("gray", "gray_into", "gray_stream") if g in groups) + (
        ("phase", "unwrap", "phase_codecs") if "phase" in groups else ()
    )
    for name in names:
        times[name] = 0.0
    for dt in dtypes:
        dt = np.dtype(dt)
        if dt not in SUPPORTED_DTYPES:
            raise InputError(f"dtypes: expected dtypes among {[str(d) for d in SUPPORTED_DTYPES]}, got {dt}")
        scale = 1.0 / 255.0 if dt.kind == "f" else (257 if dt == np.uint16 else 1)
        stack = (frames.astype(np.float64) * scale).astype(dt)
        _warm_gray_groups(plan, stack, groups, times)
        if "phase" in groups:
            _warm_phase_group(dt, times)
    if "triangulate" in groups:
        t = time.perf_counter()
        _warm_grid(product_only=True)
        times["triangulate"] = time.perf_counter() - t
    if "tables" in groups:
        t = time.perf_counter()
        _warm_tri()
        _warm_grid(product_only=False)
        fast_atan2(np.zeros(1), np.ones(1))
        times["tables"] = time.perf_counter() - t
    if "points" in groups:
        t = time.perf_counter()
        _warm_fused(dtypes)
        times["points"] = time.perf_counter() - t
    times["total"] = time.perf_counter() - start_all
    return times


def _warm_gray_groups(plan, stack: np.ndarray, groups: tuple[str, ...], times: dict[str, float]) -> None:
    """The Gray groups (``"gray"``, ``"gray_into"``, ``"gray_stream"``) asked for, for one capture dtype."""
    if "gray" in groups:
        t = time.perf_counter()
        decode_gray_fast(plan, stack)
        times["gray"] += time.perf_counter() - t
    if "gray_into" in groups:
        t = time.perf_counter()
        h, w = stack.shape[1:]
        decode_gray_into(plan, stack, np.empty((1, h, w), np.float32), np.empty((h, w), bool))
        times["gray_into"] += time.perf_counter() - t
    if "gray_stream" in groups:
        t = time.perf_counter()
        stream = StreamingGrayDecoder(plan)
        for f in stack:
            stream.push(f)
        times["gray_stream"] += time.perf_counter() - t


def _warm_phase_group(dt: np.dtype, times: dict[str, float]) -> None:
    """The ``"phase"`` group for one capture dtype: the N-step and two-level kernels and the codec kernels."""
    fr = np.zeros((8, 4, 16), dt)
    t = time.perf_counter()
    nstep_phase(fr[:4])
    nstep_phase(fr[:4], dtype=np.float64)
    times["phase"] += time.perf_counter() - t
    t = time.perf_counter()
    for out_dtype in (np.float32, np.float64):
        unwrap_two_level(
            fr, n_steps=4, pitch_fine_px=4, pitch_second_px=16, extent_px=16, method="cue", dtype=out_dtype
        )
    times["unwrap"] += time.perf_counter() - t
    t = time.perf_counter()
    for plan in _warm_phase_plans():
        decode_phase_plan(plan, np.zeros((plan.n_frames, 4, 16), dt))
    times["phase_codecs"] += time.perf_counter() - t


def _warm_phase_plans() -> list[PhaseDecodePlan]:
    """One small plan per unwrapping method and phase formula (the codec kernels' specializations)."""
    from lightscan._core.types import ImageSize
    from lightscan.decode.phase import equal_shifts
    from lightscan.decode.phase_plan import fringe_plan

    def fringe(first: int, n: int, pitch: float, method="auto"):
        return fringe_plan(tuple(range(first, first + n)), tuple(equal_shifts(n).tolist()), pitch, method)

    masks = PhaseMaskPlan(5.0, 255.0, 0.25, 0.25, 5, 0.5, 2, 0.0)
    noise = PhaseNoisePlan(1.0, 1.0, None)
    axes = [
        (4, PhaseAxisPlan("u", 16, (fringe(0, 4, 4.0),), "spatial", anchor_px=7.5)),
        (3, PhaseAxisPlan("u", 16, (fringe(0, 3, 32.0),), "single_period", start_rad=-1.0)),
        (8, PhaseAxisPlan("u", 16, (fringe(0, 4, 4.0), fringe(4, 4, 32.0, "lsq")), "cue", start_rad=-1.0)),
        (
            12,
            PhaseAxisPlan(
                "u", 16, (fringe(0, 4, 4.0), fringe(4, 4, 4.5), fringe(8, 4, 5.1)), "heterodyne",
                beat_pitches_px=(4.0, 36.0, -300.0),
            ),
        ),
        (6, PhaseAxisPlan("u", 16, (fringe(0, 4, 8.0),), "gray", gray_indices=(4, 5), gray_max_code=3)),
    ]  # fmt: skip
    return [PhaseDecodePlan(n, ImageSize(16, 16), (axis,), masks, noise) for n, axis in axes]


def _warm_gray_plan(size) -> tuple[GrayPlan, np.ndarray]:
    """A 4-bit Gray code of the columns with inverse frames, white and black last, and its frames (uint8)."""
    n_bits = 4
    axis = GrayAxisPlan(
        "u",
        bit_frames=tuple(range(0, 2 * n_bits, 2)),
        inverse_frames=tuple(range(1, 2 * n_bits, 2)),
        code_bits=n_bits,
        drop_lsb=0,
        extent_px=size.width,
    )
    n_frames = 2 * n_bits + 2
    plan = GrayPlan(n_frames, n_frames - 2, n_frames - 1, "gray", (axis,), size, GrayDecodeSettings("inverse"))
    u = np.arange(size.width)
    code = u ^ (u >> 1)
    frames = np.zeros((n_frames, size.height, size.width), np.uint8)
    for k in range(n_bits):
        frames[2 * k] = ((code >> (n_bits - 1 - k)) & 1) * 255
        frames[2 * k + 1] = 255 - frames[2 * k]
    frames[n_frames - 2] = 255
    return plan, frames


def _warm_fused(dtypes) -> None:
    """Compile :func:`phase_to_points` for the capture dtypes (float32 and float64 paths), with and without distortion."""
    from lightscan._core.types import ImageSize
    from lightscan.geometry.camera import CameraModel
    from lightscan.geometry.grid_triangulate import GridTriangulationTable
    from lightscan.geometry.pose import Pose
    from lightscan.geometry.rig_model import RigModel

    cam = CameraModel.from_fov(ImageSize(16, 4), 0.8, distortion=[-0.05, 0, 0, 0, 0])
    for pd in ([0.02, 0, 0, 0, 0], [0, 0, 0, 0, 0]):
        proj = CameraModel.from_fov(ImageSize(16, 4), 0.7, distortion=pd)
        table = GridTriangulationTable.build(
            RigModel.single(cam, proj, Pose.from_rvec_tvec([0, -0.2, 0], [-100, 0, 0]))
        )
        for dt in dtypes:
            fr = np.zeros((6, 4, 16), np.dtype(dt))
            for cdt in (np.float32, np.float64):  # float32 points from float32 arithmetic, float64 from float64
                phase_to_points(fr, table, n_steps=3, pitch_fine_px=4, pitch_second_px=16, dtype=cdt, compute_dtype=cdt)
