"""Structured-light codecs: each generates its frames and decodes their captures.

:func:`rgb_to_grey` is the one conversion a grey codec applies to RGB captures.
"""

from lightscan._core.colour import LUMA_WEIGHTS_RGB, rgb_to_grey
from lightscan.patterns._base import Codec, CodecParams
from lightscan.patterns.debruijn import DeBruijnCodec, DeBruijnParams
from lightscan.patterns.direct import RainbowCodec, RainbowParams, RampCodec, RampParams
from lightscan.patterns.dithering import BinaryDefocusCodec, binarize, temporal_dither
from lightscan.patterns.ensemble import EnsembleCodec, EnsembleParams
from lightscan.patterns.gray import (
    GrayCodeCodec,
    GrayCodeParams,
    RobustGrayCodec,
    RobustGrayParams,
    gray_decode,
    gray_encode,
    n_code_bits,
)
from lightscan.patterns.line_sweep import LineSweepCodec, LineSweepParams
from lightscan.patterns.marray import MArrayCodec, MArrayParams
from lightscan.patterns.nary import NaryCodec, NaryParams
from lightscan.patterns.phase_shift import (
    FringeParams,
    GrayPhaseCodec,
    GrayPhaseParams,
    HeterodyneCodec,
    HeterodyneParams,
    PhaseCueCodec,
    PhaseCueParams,
    PhaseShiftCodec,
    PhaseShiftParams,
)
from lightscan.patterns.registry import (
    CODEC_FAMILIES,
    CodecFamily,
    codec_from_dict,
    codec_from_name,
    register_codec_family,
    slstudio_calibration_params,
    slstudio_gray_params,
)
from lightscan.patterns.slstudio_phase import (
    SLStudio2p1Codec,
    SLStudioDescatterCodec,
    SLStudioFastRatioCodec,
    SLStudioMicroCodec,
    SLStudioModulatedCodec,
)
from lightscan.patterns.speckle import SpeckleCodec, SpeckleParams, SpeckleReference
from lightscan.patterns.stripe_boundary import BoundaryTracker, StripeBoundaryCodec, StripeBoundaryParams

__all__ = [
    "DeBruijnCodec",
    "DeBruijnParams",
    "MArrayCodec",
    "MArrayParams",
    "CODEC_FAMILIES",
    "LUMA_WEIGHTS_RGB",
    "Codec",
    "CodecFamily",
    "CodecParams",
    "FringeParams",
    "GrayPhaseCodec",
    "GrayPhaseParams",
    "HeterodyneCodec",
    "HeterodyneParams",
    "PhaseCueCodec",
    "PhaseCueParams",
    "PhaseShiftCodec",
    "PhaseShiftParams",
    "GrayCodeCodec",
    "GrayCodeParams",
    "codec_from_dict",
    "codec_from_name",
    "gray_decode",
    "gray_encode",
    "n_code_bits",
    "EnsembleCodec",
    "EnsembleParams",
    "RobustGrayCodec",
    "RobustGrayParams",
    "register_codec_family",
    "rgb_to_grey",
    "slstudio_calibration_params",
    "slstudio_gray_params",
    "SLStudio2p1Codec",
    "SLStudioDescatterCodec",
    "SLStudioFastRatioCodec",
    "SLStudioMicroCodec",
    "SLStudioModulatedCodec",
    "BinaryDefocusCodec",
    "binarize",
    "temporal_dither",
    "BoundaryTracker",
    "LineSweepCodec",
    "LineSweepParams",
    "NaryCodec",
    "NaryParams",
    "RainbowCodec",
    "RainbowParams",
    "RampCodec",
    "RampParams",
    "SpeckleCodec",
    "SpeckleParams",
    "SpeckleReference",
    "StripeBoundaryCodec",
    "StripeBoundaryParams",
]
