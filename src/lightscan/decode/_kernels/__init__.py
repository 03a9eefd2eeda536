"""Compiled (numba) kernels behind :mod:`lightscan.decode.kernels`; import that module, not this package."""

import numba

# Prefer OpenMP, then numba's own work queue: Open3D ships an older TBB, and when numba
# finds it first it warns that the TBB layer is too old (an error under our test settings).
numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]  # type: ignore[attr-defined]

__all__: list[str] = []
