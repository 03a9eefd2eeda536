"""The registry of codec families: build a codec by name or from its saved parameters.

:data:`CODEC_FAMILIES` is the one registry: a new codec family is one entry (added
here, or at import time of its module with :func:`register_codec_family`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import partial
from typing import Any

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.patterns._base import Codec
from lightscan.patterns.debruijn import DeBruijnCodec
from lightscan.patterns.direct import RainbowCodec, RampCodec
from lightscan.patterns.ensemble import EnsembleCodec, EnsembleParams
from lightscan.patterns.gray import ROBUST_CODES, GrayCodeCodec, GrayCodeParams, RobustGrayCodec, RobustGrayParams
from lightscan.patterns.line_sweep import LineSweepCodec
from lightscan.patterns.marray import MArrayCodec
from lightscan.patterns.nary import NaryCodec
from lightscan.patterns.phase_shift import (
    GrayPhaseCodec,
    HeterodyneCodec,
    PhaseCueCodec,
    PhaseCueParams,
    PhaseShiftCodec,
)
from lightscan.patterns.slstudio_phase import SLSTUDIO_CODECS, build_slstudio_codec
from lightscan.patterns.speckle import SpeckleCodec, build_speckle_codec
from lightscan.patterns.stripe_boundary import StripeBoundaryCodec

__all__ = [
    "CODEC_FAMILIES",
    "CodecFamily",
    "codec_from_dict",
    "codec_from_name",
    "register_codec_family",
    "slstudio_calibration_params",
    "slstudio_gray_params",
]


@dataclass(frozen=True)
class CodecFamily:
    """One registry entry.

    Attributes
    ----------
    name : str
        Registry name, the ``"name"`` of the codec's ``to_dict()``.
    build : callable ``(projector_size, **params) -> Codec``
        Makes a codec from keyword parameters.
    from_dict : callable ``(data) -> Codec``
        Inverse of the codec's ``to_dict()`` (``data`` includes ``"name"``).
    description : str
        One line for listings.
    """

    name: str
    build: Callable[..., Codec]
    from_dict: Callable[[dict[str, Any]], Codec]
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"CodecFamily.name: expected a non-empty string, got {self.name!r}")


def _gray_builder(code: str) -> Callable[..., Codec]:
    def build(projector_size: ImageSize, **params: Any) -> Codec:
        given = params.pop("code", code)
        if given != code:
            raise InputError(f"code: codec {code!r} has code={code!r}, got {given!r}")
        allowed = [f.name for f in fields(GrayCodeParams) if f.name not in ("projector_size", "code")]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise InputError(f"{code} codec: unknown parameters {unknown}; expected some of {allowed}")
        return GrayCodeCodec(GrayCodeParams(projector_size=projector_size, code=code, **params))  # type: ignore[arg-type]

    return build


def _robust_builder(code: str) -> Callable[..., Codec]:
    def build(projector_size: ImageSize, **params: Any) -> Codec:
        given = params.pop("code", code)
        if given != code:
            raise InputError(f"code: codec {code!r} has code={code!r}, got {given!r}")
        allowed = [f.name for f in fields(RobustGrayParams) if f.name not in ("projector_size", "code")]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise InputError(f"{code} codec: unknown parameters {unknown}; expected some of {allowed}")
        return RobustGrayCodec(RobustGrayParams(projector_size=projector_size, code=code, **params))  # type: ignore[arg-type]

    return build


def _build_ensemble(projector_size: ImageSize, **params: Any) -> Codec:
    allowed = [f.name for f in fields(EnsembleParams) if f.name != "projector_size"]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(f"ensemble codec: unknown parameters {unknown}; expected some of {allowed}")
    if isinstance(params.get("codes"), list):
        params["codes"] = tuple(params["codes"])
    return EnsembleCodec(EnsembleParams(projector_size=projector_size, **params))


_ROBUST_DESCRIPTIONS = {
    "xor02": "Gray code XOR its 2 px stripes (robust to interreflections)",
    "xor04": "Gray code XOR its 4 px stripes (robust to interreflections)",
    "maxminsw": "Gray code with the widest narrowest stripe (robust to blur and subsurface scattering)",
}


def _fringe_builder(codec_cls: Any) -> Callable[..., Codec]:
    def build(projector_size: ImageSize, **params: Any) -> Codec:
        allowed = [f.name for f in fields(codec_cls.PARAMS) if f.name != "projector_size"]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise InputError(f"{codec_cls.NAME} codec: unknown parameters {unknown}; expected some of {allowed}")
        return codec_cls(codec_cls.PARAMS(projector_size=projector_size, **params))

    return build


#: Codec families by registry name.
CODEC_FAMILIES: dict[str, CodecFamily] = {
    "gray": CodecFamily("gray", _gray_builder("gray"), GrayCodeCodec.from_dict, "reflected Gray-code stripes"),
    "binary": CodecFamily("binary", _gray_builder("binary"), GrayCodeCodec.from_dict, "plain binary-code stripes"),
    "phase": CodecFamily(
        "phase",
        _fringe_builder(PhaseShiftCodec),
        PhaseShiftCodec.from_dict,
        "N-step phase shift at one pitch, spatially unwrapped",
    ),
    "phase_cue": CodecFamily(
        "phase_cue",
        _fringe_builder(PhaseCueCodec),
        PhaseCueCodec.from_dict,
        "N-step phase shift plus a one-period cue (coarse to fine)",
    ),
    "heterodyne": CodecFamily(
        "heterodyne",
        _fringe_builder(HeterodyneCodec),
        HeterodyneCodec.from_dict,
        "multi-frequency heterodyne phase shift (beat hierarchy)",
    ),
    "gray_phase": CodecFamily(
        "gray_phase",
        _fringe_builder(GrayPhaseCodec),
        GrayPhaseCodec.from_dict,
        "Gray-code period order + N-step phase shift, complementary Gray bit",
    ),
    **{
        code: CodecFamily(code, _robust_builder(code), RobustGrayCodec.from_dict, _ROBUST_DESCRIPTIONS[code])
        for code in ROBUST_CODES
    },
    "ensemble": CodecFamily(
        "ensemble",
        _build_ensemble,
        EnsembleCodec.from_dict,
        "Gray, XOR-04, XOR-02 and max-min-SW codes; pixels where they disagree are masked",
    ),
    **{
        name: CodecFamily(name, partial(build_slstudio_codec, name), cls.from_dict, cls.DESCRIPTION)
        for name, cls in SLSTUDIO_CODECS.items()
    },
    **{
        cls.NAME: CodecFamily(cls.NAME, _fringe_builder(cls), cls.from_dict, description)
        for cls, description in (
            (NaryCodec, "n-ary Gray-ordered grey-level stripes (3 frames of 4 levels: 64 stripes), calibrated levels"),
            (StripeBoundaryCodec, "Hall-Holt-Rusinkiewicz stripe boundaries (4 frames, 111 stripes), sparse u"),
            (RampCodec, "intensity-ratio grey ramp with white and black (direct codification, noise sensitive)"),
            (RainbowCodec, "rainbow hue ramp with white, black and primaries (colour, direct, noise sensitive)"),
            (DeBruijnCodec, "De Bruijn colour stripes (one shot, 5 colours window 3: 125 stripes), sparse u at edges"),
            (MArrayCodec, "M-array of coloured dots (one shot, 4x4 windows 3 dots apart), sparse u and v at dots"),
            (LineSweepCodec, "a projected line swept across the columns (laser-line scanner), peak frame -> u"),
        )
    },
    "speckle": CodecFamily(
        "speckle",
        build_speckle_codec,
        SpeckleCodec.from_dict,
        "random speckle (one shot, Kinect-style), block matching along rows against a reference capture",
    ),
}


def register_codec_family(family: CodecFamily, *, replace: bool = False) -> None:
    """Add ``family`` to :data:`CODEC_FAMILIES`.

    Raises
    ------
    InputError
        If the name is taken and ``replace`` is false.
    """
    if not isinstance(family, CodecFamily):
        raise InputError(f"family: expected a CodecFamily, got {type(family).__name__}")
    if family.name in CODEC_FAMILIES and not replace:
        raise InputError(f"family: a codec named {family.name!r} is already registered (pass replace=True)")
    CODEC_FAMILIES[family.name] = family


def _family(name: object) -> CodecFamily:
    try:
        return CODEC_FAMILIES[name]  # type: ignore[index]
    except (KeyError, TypeError):
        listed = ", ".join(repr(n) for n in CODEC_FAMILIES)
        raise InputError(f"name: expected a registered codec, one of {listed}, got {name!r}") from None


def codec_from_name(name: str, projector_size: ImageSize, **params: Any) -> Codec:
    """Build a codec of family ``name`` for a projector of ``projector_size``.

    Parameters
    ----------
    name : str
        A key of :data:`CODEC_FAMILIES` (``"gray"``, ``"binary"``, ...).
    projector_size : ImageSize
        Projector image size in pixels.
    **params
        The family's parameters (for "gray"/"binary": the fields of
        :class:`~lightscan.patterns.gray.GrayCodeParams`).

    Raises
    ------
    InputError
        If ``name`` is unknown (the message lists the registered names) or a
        parameter is unknown or invalid.

    Examples
    --------
    >>> codec = codec_from_name("gray", ImageSize(1024, 768), inverse=False)
    >>> codec.n_frames
    12
    """
    return _family(name).build(projector_size, **params)


def codec_from_dict(data: dict[str, Any]) -> Codec:
    """Rebuild a codec from its ``to_dict()`` data (which carries ``"name"``).

    Raises
    ------
    InputError
        If ``data`` is not a mapping with a registered ``"name"`` (lists the names).
    """
    if not isinstance(data, dict) or "name" not in data:
        raise InputError(f"data: expected a mapping with a 'name' key, got {data!r}")
    return _family(data["name"]).from_dict(data)


def slstudio_gray_params(projector_size: ImageSize) -> dict[str, Any]:
    """Keyword parameters of SLStudio's Gray-code layout, for ``codec_from_name("gray", size, **params)``.

    SLStudio (e.g. its ``skull_gray`` example sequence) projects frame 0 all-on,
    frame 1 all-off, then the Gray-code bit planes of the projector column, most
    significant first, in a ``ceil(log2(width))``-bit code space whose least
    significant bit is not projected (each code covers 2 columns), without
    inverse frames: ``axes="u", inverse=False, references="first", drop_lsb=1``.
    For the 1824 x 1140 projector of the example data that is 2 + 10 = 12 frames,
    labelled ``white, black, u bit 10, ..., u bit 1``.

    Parameters
    ----------
    projector_size : ImageSize
        The projector the layout is checked against (it must have at least 2 columns).

    Returns
    -------
    dict
        ``{"axes": "u", "inverse": False, "references": "first", "drop_lsb": 1}``.

    Raises
    ------
    InputError
        If the layout does not fit ``projector_size``.

    Examples
    --------
    >>> size = ImageSize(1824, 1140)
    >>> codec_from_name("gray", size, **slstudio_gray_params(size)).n_frames
    12
    """
    params: dict[str, Any] = {"axes": "u", "inverse": False, "references": "first", "drop_lsb": 1}
    GrayCodeParams(projector_size=projector_size, code="gray", **params)  # validates the fit
    return params


def slstudio_calibration_params(projector_size: ImageSize) -> dict[str, Any]:
    """Keyword parameters of SLStudio's calibration sequence, for ``codec_from_name("phase_cue", size, **params)``.

    SLStudio's calibration codec (e.g. its ``calibration/calseq*`` example sequences)
    projects 12 frames: a 3-step phase shift with 16 periods across the width, a
    3-step phase shift with one period across the width (the cue), then the same for
    the rows; intensity ``0.5 (1 + cos(2 pi x / pitch - shift))`` with shifts 0,
    2 pi/3, 4 pi/3 and ``x`` the 0-based pixel index. That is :class:`PhaseCueCodec`
    with ``axes="uv", n_steps=3, n_periods=16``, the cue pitch the axis size, phase
    origin 0, start phase 0, direction +1, full intensity range. The fine pitch is
    ``width / 16`` on u and ``height / 16`` on v (114 and 71.25 px for 1824 x 1140).

    Parameters
    ----------
    projector_size : ImageSize
        The projector (at least 32 px per axis, so that the fine pitch is >= 2 px).

    Returns
    -------
    dict
        ``{"axes": "uv", "n_steps": 3, "n_periods": 16, "start_phase_rad": 0.0,
        "shift_direction": 1, "phase_origin_px": 0.0, "intensity_range": (0.0, 1.0)}``.

    Raises
    ------
    InputError
        If the layout does not fit ``projector_size``.

    Examples
    --------
    >>> size = ImageSize(1824, 1140)
    >>> codec = codec_from_name("phase_cue", size, **slstudio_calibration_params(size))
    >>> codec.n_frames, codec.fringe_pitches("v")
    (12, {'fine': 71.25, 'cue': 1140.0})
    """
    params: dict[str, Any] = {
        "axes": "uv",
        "n_steps": 3,
        "n_periods": 16,
        "start_phase_rad": 0.0,
        "shift_direction": 1,
        "phase_origin_px": 0.0,
        "intensity_range": (0.0, 1.0),
    }
    PhaseCueParams(projector_size=projector_size, **params)  # validates the fit
    return params
