"""lightscan: structured-light 3D measurement."""

from lightscan._core.errors import LightscanError

__version__ = "0.1.0"

__all__ = ["LightscanError", "__version__"]
