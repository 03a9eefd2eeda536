"""An ensemble of stripe codes that masks the pixels global illumination decodes wrongly.

Each kind of global light spoils a different code (Gupta et al.): interreflections the
wide stripes of a Gray code, subsurface scattering and defocus its narrow ones. Decoded
separately, the codes agree where the direct light decides every bit, and disagree where
global light flipped one of them. :class:`EnsembleCodec` projects the conventional Gray
code, XOR-04, XOR-02 and the max-min stripe-width code (any subset of at least two, in
any order) with one shared white and black frame, decodes each, and keeps a pixel only
where enough codes agree within ``agree_px`` of their median.

Frame order: the bit frames (with inverses) of each member in ``codes`` order, labelled
``"<code>: u bit 9"``; then ``"white"`` and ``"black"``.

References: M. Gupta, A. Agrawal, A. Veeraraghavan, S. G. Narasimhan, "Structured light
3D scanning in the presence of global illumination", CVPR 2011.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.decode.binarize import default_min_contrast
from lightscan.decode.plan import UNIFORM_STD_PER_PX
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict
from lightscan.patterns._sanity import binary_problems, reference_problems
from lightscan.patterns.gray import (
    AXES,
    ROBUST_CODES,
    GrayCodeCodec,
    GrayCodeParams,
    RobustGrayCodec,
    RobustGrayParams,
)

__all__ = ["ENSEMBLE_CODES", "EnsembleCodec", "EnsembleParams"]

#: The codes an ensemble may combine.
ENSEMBLE_CODES = ("gray", *ROBUST_CODES)


@dataclass(frozen=True)
class EnsembleParams:
    """Parameters of an ensemble of stripe codes.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size in pixels.
    codes : tuple of str
        At least two distinct codes of :data:`ENSEMBLE_CODES` (default all four:
        conventional Gray, XOR-04, XOR-02, max-min-SW).
    axes : {"u", "v", "uv"}
        Decoded projector axes.
    agree_px : float
        Codes agree at a pixel when they are within this many projector px of the median
        of the codes' values (default 1: one stripe of the finest code).
    min_agreeing : int or None
        Codes that must decode the pixel and agree; ``None`` (default): all of them.
    classify : {"auto", "per_pixel", "inverse", "direct_global"}
        Pixel classification of the XOR and max-min-SW members (see
        :class:`~lightscan.patterns.gray.RobustGrayParams`); the Gray member uses the
        Gray codec's "auto" (against the inverse frames).
    min_contrast : float or None
        Smallest accepted ``white - black`` (DN); ``None``: 4 % of the dtype's full scale.
    max_jump_stripes : float or None
        Jump mask of every member, in projector px (``None`` disables).

    Inverse frames are always projected: without them global light cannot be told apart.
    """

    projector_size: ImageSize
    codes: tuple[str, ...] = ENSEMBLE_CODES
    axes: Literal["u", "v", "uv"] = "u"
    agree_px: float = 1.0
    min_agreeing: int | None = None
    classify: Literal["auto", "per_pixel", "inverse", "direct_global"] = "auto"
    min_contrast: float | None = None
    max_jump_stripes: float | None = 4.0

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        if isinstance(self.codes, str) or not isinstance(self.codes, (tuple, list)):
            raise InputError(f"codes: expected a tuple of codes from {list(ENSEMBLE_CODES)}, got {self.codes!r}")
        codes = tuple(self.codes)
        for code in codes:
            check_choice(code, ENSEMBLE_CODES, "codes")
        if len(codes) < 2 or len(set(codes)) != len(codes):
            raise InputError(f"codes: expected at least two distinct codes of {list(ENSEMBLE_CODES)}, got {codes}")
        object.__setattr__(self, "codes", codes)
        check_choice(self.axes, AXES, "axes")
        a = self.agree_px
        if isinstance(a, bool) or not isinstance(a, (int, float, np.integer, np.floating)) or not 0 <= a < np.inf:
            raise InputError(f"agree_px: expected a finite number >= 0 (projector px), got {a!r}")
        m = self.min_agreeing
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 1 <= m <= len(codes)):
            raise InputError(f"min_agreeing: expected an integer in [1, {len(codes)}] or None, got {m!r}")
        # the members validate the rest
        RobustGrayParams(
            self.projector_size,
            axes=self.axes,
            classify=self.classify,
            min_contrast=self.min_contrast,
            max_jump_stripes=self.max_jump_stripes,
        )

    @property
    def n_agreeing(self) -> int:
        """Codes that must agree (``min_agreeing`` resolved)."""
        return len(self.codes) if self.min_agreeing is None else int(self.min_agreeing)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``projector_size`` as a dict, ``codes`` as a list)."""
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnsembleParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            If ``projector_size`` is missing or a key is unknown (lists the valid keys).
        """
        return params_from_dict(cls, data, tuple_fields=("codes",))


class EnsembleCodec(Codec):
    """Several stripe codes decoded separately; pixels where they disagree are masked.

    Parameters
    ----------
    params : EnsembleParams

    Examples
    --------
    >>> codec = EnsembleCodec(EnsembleParams(ImageSize(64, 8), codes=("gray", "xor04")))
    >>> codec.n_frames, codec.frame_labels()[0]
    (26, 'gray: u bit 5')
    >>> bool((codec.decode(codec.generate()).u_proj[0] == np.arange(64)).all())
    True
    """

    def __init__(self, params: EnsembleParams) -> None:
        if not isinstance(params, EnsembleParams):
            raise InputError(f"params: expected EnsembleParams, got {type(params).__name__}")
        self._params = params
        members: list[Codec] = []
        for code in params.codes:
            if code == "gray":
                members.append(
                    GrayCodeCodec(
                        GrayCodeParams(
                            params.projector_size,
                            axes=params.axes,
                            min_contrast=params.min_contrast,
                            max_jump_stripes=params.max_jump_stripes,
                        )
                    )
                )
            else:
                members.append(
                    RobustGrayCodec(
                        RobustGrayParams(
                            params.projector_size,
                            code=code,  # type: ignore[arg-type]
                            axes=params.axes,
                            classify=params.classify,
                            min_contrast=params.min_contrast,
                            max_jump_stripes=params.max_jump_stripes,
                        )
                    )
                )
        labels: list[str] = []
        member_frames: list[list[int]] = []
        for code, member in zip(params.codes, members, strict=True):
            refs = (member.white_index, member.black_index)
            own = [i for i in range(member.n_frames) if i not in refs]
            member_frames.append(own)
            labels.extend(f"{code}: {member.frame_labels()[i]}" for i in own)
        labels.extend(["white", "black"])
        self._members = tuple(members)
        self._labels = tuple(labels)
        # for member k: the index into the ensemble's stack of each of the member's frames
        white, black = len(labels) - 2, len(labels) - 1
        self._gather: list[np.ndarray] = []
        start = 0
        for member, own in zip(members, member_frames, strict=True):
            gather = np.empty(member.n_frames, dtype=np.intp)
            gather[own] = np.arange(start, start + len(own))
            gather[member.white_index] = white
            gather[member.black_index] = black
            start += len(own)
            self._gather.append(gather)

    # --- the Codec contract -----------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """``"ensemble"``."""
        return "ensemble"

    @property
    def params(self) -> EnsembleParams:
        """The :class:`EnsembleParams`."""
        return self._params

    @property
    def members(self) -> tuple[Codec, ...]:
        """The member codecs, in ``params.codes`` order."""
        return self._members

    @property
    def white_index(self) -> int:
        """Index of the shared all-white frame (second to last)."""
        return len(self._labels) - 2

    @property
    def black_index(self) -> int:
        """Index of the shared all-black frame (last)."""
        return len(self._labels) - 1

    def frame_labels(self) -> tuple[str, ...]:
        """One label per frame, e.g. ``"xor04: u bit 9 inverse"``, ``"white"``."""
        return self._labels

    def _layout_summary(self) -> str:
        return f"ensemble of {', '.join(self._params.codes)}, axes {self._params.axes}"

    def generate(self) -> np.ndarray:
        """The frames to project, ``(T, Hp, Wp)`` uint8, in the order of :meth:`frame_labels`."""
        height, width = self.projector_size.shape
        frames = np.empty((self.n_frames, height, width), dtype=np.uint8)
        for member, gather in zip(self._members, self._gather, strict=True):
            frames[gather] = member.generate()
        return frames

    def member_stack(self, captures: np.ndarray, index: int) -> np.ndarray:
        """The frames of member ``index`` (its own order, shared white and black) from an ensemble stack.

        Raises
        ------
        ShapeError, InputError
            As :meth:`check_captures`, or for an ``index`` out of range.
        """
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < len(self._members):
            raise InputError(f"index: expected 0..{len(self._members) - 1}, got {index!r}")
        return self.check_captures(captures)[self._gather[index]]

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        c = self._params.min_contrast
        min_contrast = float(c) if c is not None else default_min_contrast(dtype)
        labels = self.frame_labels()
        problems, lit = reference_problems(sample, self.white_index, self.black_index, labels, min_contrast)
        if problems:
            return problems
        pairs: list[tuple[int, int | None, int]] = []
        for member, gather in zip(self._members, self._gather, strict=True):
            assert isinstance(member, (GrayCodeCodec, RobustGrayCodec))
            own = member.bit_frame_pairs()
            pairs.extend((int(gather[f]), None if i is None else int(gather[i]), w) for f, i, w in own)
        return binary_problems(sample, self.white_index, self.black_index, lit, pairs, labels)

    def decode_members(self, captures: np.ndarray, *, check: bool = True) -> tuple[Correspondence, ...]:
        """Each member's own decode, in ``params.codes`` order.

        Raises
        ------
        SequenceError
            With ``check=True``, for frames that do not fit the ensemble (names them).
        ShapeError, InputError
            As :meth:`check_captures`.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        return tuple(m.decode(stack[g], check=False) for m, g in zip(self._members, self._gather, strict=True))

    def decode(self, captures: np.ndarray, *, check: bool = True) -> Correspondence:
        """Decode every member and keep the pixels where enough of them agree.

        Parameters
        ----------
        captures : (T, H, W) or (T, H, W, 3) array, any integer or float dtype (DN)
            The frames in the order of :meth:`frame_labels`.
        check : bool
            Refuse frames that do not behave as the ensemble's (:meth:`check_sequence`);
            ``False`` skips the check.

        Returns
        -------
        Correspondence
            Per axis the median of the members' values (projector px, NaN where
            invalid); ``valid`` where at least ``min_agreeing`` members decode the pixel
            within ``agree_px`` of that median (on every axis); ``contrast`` of the
            shared references; ``uncertainty_px`` 1 / sqrt(12) px where valid.

        Raises
        ------
        SequenceError
            With ``check=True``, for frames that do not fit the ensemble (names them).
        ShapeError, InputError
            As :meth:`check_captures`.
        """
        corrs = self.decode_members(captures, check=check)
        p = self._params
        valid_all = np.stack([c.valid for c in corrs])
        valid = np.ones(corrs[0].shape, dtype=bool)
        out: dict[str, np.ndarray] = {}
        agreeing = valid_all.copy()
        for axis in p.axes:
            values = np.stack([c.u_proj if axis == "u" else c.v_proj for c in corrs])  # type: ignore[misc]
            values = np.where(valid_all, values, np.nan)
            any_valid = valid_all.any(axis=0)
            median = np.full(values.shape[1:], np.nan)
            median[any_valid] = np.nanmedian(values[:, any_valid], axis=0)
            with np.errstate(invalid="ignore"):
                agreeing &= np.abs(values - median) <= p.agree_px
            out[axis] = median
        valid &= agreeing.sum(axis=0) >= p.n_agreeing
        for values in out.values():
            values[~valid] = np.nan
        uncertainty = np.where(valid, np.float32(UNIFORM_STD_PER_PX), np.float32(np.nan)).astype(np.float32)
        return Correspondence(
            u_proj=out.get("u"),
            v_proj=out.get("v"),
            valid=valid,
            projector_size=self.projector_size,
            contrast=corrs[0].contrast,
            uncertainty_px=uncertainty,
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnsembleCodec:
        """Inverse of :meth:`to_dict` (the ``"name"`` must be ``"ensemble"``).

        Raises
        ------
        InputError
            If the name is not "ensemble" or a key is unknown.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        kwargs = dict(data)
        name = kwargs.pop("name", "ensemble")
        if name != "ensemble":
            raise InputError(f"name: expected 'ensemble', got {name!r}")
        return cls(EnsembleParams.from_dict(kwargs))
