"""Structured decoding plans: what a codec hands the compiled kernels.

A plan says which frame carries which phase step (or code bit) of which axis, how
the levels are unwrapped and which masks apply, as frozen dataclasses of numbers and
tuples. The kernels never see frame labels or codec objects; the codecs (in
``lightscan.patterns``) build the plans, so this module imports nothing above
``decode``.

Phase shifting (:class:`PhaseDecodePlan`):

======================== =================================================================
class                    holds
======================== =================================================================
:class:`FringePlan`      one N-step fringe: frame indices, shifts (rad), pitch (px)
:class:`PhaseAxisPlan`   one axis: its fringes (finest first), the unwrapping method and
                         its constants, the projector extent
:class:`PhaseMaskPlan`   the per-pixel and neighbourhood mask settings shared by the axes
:class:`PhaseNoisePlan`  the camera noise model of ``uncertainty_px``
:class:`PhaseDecodePlan` the axes, the masks, the noise model and the frame count
======================== =================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.decode.phase import resolve_phase_method

__all__ = [
    "PHASE_UNWRAP_METHODS",
    "FringePlan",
    "PhaseAxisPlan",
    "PhaseDecodePlan",
    "PhaseMaskPlan",
    "PhaseNoisePlan",
    "PhaseUnwrap",
    "fringe_plan",
]

#: Unwrapping methods of a phase axis.
#:
#: - ``"spatial"``: one fringe, wrapped phase only (spatial unwrapping follows, outside the kernel);
#: - ``"single_period"``: one fringe whose pitch covers the axis: the phase moved into
#:   ``[start_rad, start_rad + 2 pi)`` is absolute;
#: - ``"cue"``: the finest fringe unwrapped by a one-period cue (the second fringe);
#: - ``"heterodyne"``: the beat hierarchy of all fringes (finest first);
#: - ``"gray"``: the finest fringe unwrapped by a Gray-coded half-period order with a complementary bit.
PHASE_UNWRAP_METHODS = ("spatial", "single_period", "cue", "heterodyne", "gray")
PhaseUnwrap = Literal["spatial", "single_period", "cue", "heterodyne", "gray"]


@dataclass(frozen=True)
class FringePlan:
    """One N-step fringe of one axis.

    ============= ====== ===============================================================
    attribute     unit   meaning
    ============= ====== ===============================================================
    indices       --     frame index of each step in the capture stack
    shifts_rad    rad    phase shift ``delta_k`` of each step
    pitch_px      px     fringe period on the projector
    formula       --     ``"three_step"``, ``"four_step"`` (closed forms for equally spaced
                         shifts) or ``"lsq"`` (least squares), as ``wrapped_phase`` picks
    start_rad     rad    first shift (closed forms)
    direction     --     +1 or -1: sign of the shift increment (closed forms)
    ============= ====== ===============================================================
    """

    indices: tuple[int, ...]
    shifts_rad: tuple[float, ...]
    pitch_px: float
    formula: Literal["three_step", "four_step", "lsq"] = "lsq"
    start_rad: float = 0.0
    direction: int = 1

    def __post_init__(self) -> None:
        if len(self.indices) != len(self.shifts_rad) or len(self.indices) < 3:
            raise InputError(
                f"indices, shifts_rad: expected one shift per frame, at least 3, got {len(self.indices)} frames "
                f"and {len(self.shifts_rad)} shifts"
            )
        want = {"three_step": 3, "four_step": 4}.get(self.formula)
        if want is not None and len(self.indices) != want:
            raise InputError(f"formula: {self.formula!r} needs {want} steps, got {len(self.indices)}")
        if not self.pitch_px > 0:
            raise InputError(f"pitch_px: expected a pitch > 0 (px), got {self.pitch_px!r}")


@dataclass(frozen=True)
class PhaseAxisPlan:
    """How one axis is decoded.

    ===================== ====== ===========================================================
    attribute             unit   meaning
    ===================== ====== ===========================================================
    axis                  --     ``"u"`` (projector columns) or ``"v"`` (rows)
    extent_px             px     projector width (``u``) or height (``v``)
    fringes               --     the fringes, finest first (heterodyne: in pitch order;
                                 cue: fine then cue)
    unwrap                --     one of :data:`PHASE_UNWRAP_METHODS`
    start_rad             rad    start of the absolute interval of the one-period phase
                                 (``single_period``: the fringe; ``cue``: the cue;
                                 ``heterodyne``: the top beat)
    beat_pitches_px       px     heterodyne: the signed pitch of the first beat of every
                                 level of the hierarchy (level 0 = the finest fringe)
    gray_indices          --     gray: frame index of each Gray bit, most significant first
    gray_max_code         --     gray: largest valid half-period code
    anchor_px             px     spatial: the whole-period offset puts the median coordinate
                                 nearest this projector coordinate
    ===================== ====== ===========================================================
    """

    axis: Literal["u", "v"]
    extent_px: int
    fringes: tuple[FringePlan, ...]
    unwrap: PhaseUnwrap
    start_rad: float = 0.0
    beat_pitches_px: tuple[float, ...] = ()
    gray_indices: tuple[int, ...] = ()
    gray_max_code: int = 0
    anchor_px: float = 0.0

    def __post_init__(self) -> None:
        if self.unwrap not in PHASE_UNWRAP_METHODS:
            raise InputError(f"unwrap: expected one of {PHASE_UNWRAP_METHODS}, got {self.unwrap!r}")
        need = {"spatial": 1, "single_period": 1, "cue": 2, "gray": 1}.get(self.unwrap)
        if need is not None and len(self.fringes) != need:
            raise InputError(f"fringes: {self.unwrap!r} unwrapping takes {need} fringe(s), got {len(self.fringes)}")
        if self.unwrap == "heterodyne" and (len(self.fringes) < 2 or len(self.beat_pitches_px) != len(self.fringes)):
            raise InputError(
                f"beat_pitches_px: expected one beat pitch per hierarchy level ({len(self.fringes)}), "
                f"got {len(self.beat_pitches_px)}"
            )
        if self.unwrap == "gray" and not self.gray_indices:
            raise InputError("gray_indices: expected the frame index of every Gray bit, got none")

    @property
    def pitch_px(self) -> float:
        """Pitch of the finest fringe (px): the coordinate's unit of phase."""
        return self.fringes[0].pitch_px


@dataclass(frozen=True)
class PhaseMaskPlan:
    """Mask settings of a phase decode (``None`` thresholds are resolved per capture dtype by the codec).

    ======================== ====== ============================================================
    attribute                unit   meaning
    ======================== ====== ============================================================
    min_modulation_dn        DN     lowest accepted modulation B of every fringe
    saturation_dn            DN     pixels reaching it in any fringe frame are masked (None: off)
    max_error_periods        period largest disagreement between unwrapping levels
    min_relative_modulation  --     spill: mask pixels below this fraction of the largest B in
                                    the ``spill_window_px`` window (None: off)
    spill_window_px          px     side of the spill window (odd)
    max_jump_periods         period jump and support masks: neighbour limit in finest periods
                                    (None: off)
    min_support              --     valid agreeing 4-neighbours a pixel needs (with the jump check)
    origin_px                px     ``u0``: where the phase of every fringe is 0
    ======================== ====== ============================================================
    """

    min_modulation_dn: float
    saturation_dn: float | None
    max_error_periods: float
    min_relative_modulation: float | None
    spill_window_px: int
    max_jump_periods: float | None
    min_support: int
    origin_px: float


@dataclass(frozen=True)
class PhaseNoisePlan:
    """Camera noise model: ``sigma_I**2 = read**2 + step**2 / 12 + max(A, 0) / gain`` (DN**2).

    ``electrons_per_dn`` None: no shot-noise term.
    """

    read_noise_dn: float
    quantization_step_dn: float
    electrons_per_dn: float | None


@dataclass(frozen=True)
class PhaseDecodePlan:
    """Everything the phase kernels need to decode one capture stack of a phase codec.

    ``contrast`` and the output order follow ``axes``; ``n_frames`` is the stack's frame count,
    ``projector_size`` the projector the coordinates refer to.
    """

    n_frames: int
    projector_size: ImageSize
    axes: tuple[PhaseAxisPlan, ...]
    masks: PhaseMaskPlan
    noise: PhaseNoisePlan

    def __post_init__(self) -> None:
        if not self.axes:
            raise InputError("axes: expected at least one axis plan, got none")
        for a in self.axes:
            used = [i for f in a.fringes for i in f.indices] + list(a.gray_indices)
            if any(not 0 <= i < self.n_frames for i in used):
                raise InputError(f"axes: axis {a.axis!r} names frames outside 0..{self.n_frames - 1}")


def fringe_plan(
    indices: tuple[int, ...],
    shifts_rad: tuple[float, ...],
    pitch_px: float,
    method: Literal["auto", "lsq", "three_step", "four_step"] = "auto",
) -> FringePlan:
    """A :class:`FringePlan` whose formula is the one :func:`~lightscan.decode.phase.wrapped_phase` uses for ``method``.

    Raises
    ------
    InputError
        For a closed form that does not apply to the shifts.
    """
    formula, standard = resolve_phase_method(method, np.asarray(shifts_rad, dtype=np.float64))
    start, direction = (standard[1], standard[2]) if standard is not None else (0.0, 1)
    return FringePlan(
        tuple(int(i) for i in indices),
        tuple(float(x) for x in shifts_rad),
        float(pitch_px),
        formula,
        float(start),
        int(direction),
    )
