"""Direct and global light from high-frequency patterns, and bit classification that uses them.

A camera pixel receives *direct* light (the projector pixel that lights its surface
point, reflected once) and *global* light (interreflections from the rest of the scene,
subsurface scattering, ambient room light). Nayar et al. showed that when the scene is
lit by a high-frequency binary pattern with half of the projector pixels on, and by its
inverse, each pixel sees about half of the global light in both frames, while the direct
light is there in one and absent in the other:

``L_max = L_d + L_g / 2``  and  ``L_min = L_g / 2``,  so  ``L_d = L_max - L_min``,
``L_g = 2 L_min``

(with a projector black level ``b`` as a fraction of white: ``L_d = (L_max - L_min) /
(1 - b)``, ``L_g = 2 (L_min - b L_max) / (1 - b**2)``). ``L_max`` and ``L_min`` are the
per-pixel maximum and minimum over the high-frequency frames (a pattern and its inverse
at least; the finest Gray-code bits with their inverses serve).

Xu and Aliaga's rules then classify a bit frame ``p`` and its inverse ``q`` at a pixel
with direct light ``d``, global light ``g`` and a least usable direct light ``m``:

=====================================  ==========
condition                              bit
=====================================  ==========
``d < m``                              uncertain
``d > g`` and ``p > q``                1 (on)
``d > g`` and ``p < q``                0 (off)
``p < d`` and ``q > g``                0 (off)
``p > g`` and ``q < d``                1 (on)
anything else                          uncertain
=====================================  ==========

References: S. K. Nayar, G. Krishnan, M. D. Grossberg, R. Raskar, "Fast separation of
direct and global components of a scene using high frequency illumination", SIGGRAPH
2006; Y. Xu, D. G. Aliaga, "Robust pixel classification for 3D modeling with structured
light", Graphics Interface 2007.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_range

__all__ = ["DirectGlobal", "classify_direct_global", "separate_direct_global"]


@dataclass(frozen=True)
class DirectGlobal:
    """Per-pixel direct and global light (DN, float32), from :func:`separate_direct_global`.

    =========  ======  ===========================================================
    field      unit    meaning
    =========  ======  ===========================================================
    direct     DN      light from the projector pixel that lights the point
    global_    DN      everything else: interreflections, subsurface, ambient
    =========  ======  ===========================================================
    """

    direct: np.ndarray
    global_: np.ndarray

    def __post_init__(self) -> None:
        d = np.asarray(self.direct, dtype=np.float32)
        g = np.asarray(self.global_, dtype=np.float32)
        if d.ndim != 2 or g.shape != d.shape:
            raise ShapeError(f"DirectGlobal: expected two (H, W) maps of one shape, got {d.shape} and {g.shape}")
        object.__setattr__(self, "direct", d)
        object.__setattr__(self, "global_", g)

    @property
    def global_fraction(self) -> np.ndarray:
        """``global / (direct + global)`` (NaN where both are 0)."""
        total = self.direct + self.global_
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, self.global_ / total, np.nan).astype(np.float32)


def separate_direct_global(frames: np.ndarray, *, black_level: float = 0.0) -> DirectGlobal:
    """Direct and global light of every pixel from high-frequency binary frames (Nayar et al.).

    Parameters
    ----------
    frames : (K, H, W) array, K >= 2, any real dtype (DN)
        Captures of high-frequency binary patterns with half of the pixels on, among
        them at least one pattern and its inverse (so that every pixel is lit in one
        frame and dark in another).
    black_level : float
        Light of a black projector pixel as a fraction of a white one, in [0, 1).

    Returns
    -------
    DirectGlobal
        ``direct = (max - min) / (1 - b)``, ``global_ = 2 (min - b max) / (1 - b**2)``,
        both clipped at 0 (DN, float32).

    Raises
    ------
    ShapeError
        If ``frames`` is not (K, H, W) with K >= 2.
    InputError
        For a non-numeric dtype or ``black_level`` outside [0, 1).

    Examples
    --------
    >>> import numpy as np
    >>> lit = np.array([[[100.0]], [[20.0]]])  # a pattern and its inverse
    >>> sep = separate_direct_global(lit)
    >>> float(sep.direct[0, 0]), float(sep.global_[0, 0])
    (80.0, 40.0)
    """
    stack = np.asarray(frames)
    if stack.ndim != 3 or stack.shape[0] < 2:
        raise ShapeError(f"frames: expected (K, H, W) with K >= 2, got shape {stack.shape}")
    if stack.dtype == np.bool_ or not (
        np.issubdtype(stack.dtype, np.integer) or np.issubdtype(stack.dtype, np.floating)
    ):
        raise InputError(f"frames: expected an integer or floating-point stack, got dtype {stack.dtype}")
    b = check_range(black_level, 0.0, 1.0, "black_level")
    if b >= 1.0:
        raise InputError(f"black_level: expected a fraction in [0, 1), got {black_level!r}")
    hi = stack.max(axis=0).astype(np.float32)
    lo = stack.min(axis=0).astype(np.float32)
    direct = (hi - lo) / np.float32(1.0 - b)
    global_ = np.float32(2.0) * (lo - np.float32(b) * hi) / np.float32(1.0 - b * b)
    return DirectGlobal(np.maximum(direct, 0.0), np.maximum(global_, 0.0))


def classify_direct_global(
    frame: np.ndarray, inverse: np.ndarray, separation: DirectGlobal, min_direct: float
) -> tuple[np.ndarray, np.ndarray]:
    """Classify a bit frame against its inverse with the direct/global rules of Xu and Aliaga.

    Parameters
    ----------
    frame, inverse : (H, W) arrays (DN)
        A bit frame and the capture of its inverse pattern.
    separation : DirectGlobal
        The pixels' direct and global light (:func:`separate_direct_global`).
    min_direct : float
        Least direct light (DN) a pixel needs to be classified at all.

    Returns
    -------
    bits : (H, W) bool
        True where the bit is on (meaningless where uncertain).
    uncertain : (H, W) bool
        True where the rules cannot decide (see the module table).

    Raises
    ------
    ShapeError
        If the arrays differ in shape.
    InputError
        If ``min_direct`` is not a finite number >= 0.
    """
    p = np.asarray(frame, dtype=np.float32)
    q = np.asarray(inverse, dtype=np.float32)
    d, g = separation.direct, separation.global_
    if p.shape != q.shape or p.shape != d.shape:
        raise ShapeError(
            f"frame, inverse, separation: expected one (H, W) shape, got {p.shape}, {q.shape} and {d.shape}"
        )
    if isinstance(min_direct, bool) or not isinstance(min_direct, (int, float, np.integer, np.floating)):
        raise InputError(f"min_direct: expected a number >= 0 (DN), got {min_direct!r}")
    if not (np.isfinite(min_direct) and min_direct >= 0):
        raise InputError(f"min_direct: expected a finite number >= 0 (DN), got {min_direct!r}")
    strong = d > g
    on = (strong & (p > q)) | (~strong & (p > g) & (q < d))
    off = (strong & (p < q)) | (~strong & (p < d) & (q > g))
    uncertain = (d < np.float32(min_direct)) | (on == off)
    return on & ~uncertain, uncertain
