"""Measurement: geometric fits with uncertainties, regions of interest, reports."""

from lightscan.measure.fit import (
    CircleFit,
    CylinderFit,
    FitResult,
    LineFit,
    PlaneFit,
    SphereFit,
    fit_circle,
    fit_cylinder,
    fit_from_dict,
    fit_line,
    fit_plane,
    fit_sphere,
)

__all__ = [
    "CircleFit",
    "CylinderFit",
    "FitResult",
    "LineFit",
    "PlaneFit",
    "SphereFit",
    "fit_circle",
    "fit_cylinder",
    "fit_from_dict",
    "fit_line",
    "fit_plane",
    "fit_sphere",
]
