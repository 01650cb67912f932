"""Quadrotor plant as an FMI 2.0 and 3.0 Co-Simulation FMU: build, validation, Python wrapper."""

import interfaces  # noqa: F401  - pins the floating-point kernels before NumPy loads
from fmu.build import FmuBuildError, build_fmu, ensure_fmu, fmu_sources_dir, source_hash

__all__ = [
    "FmuBuildError",
    "build_fmu",
    "ensure_fmu",
    "fmu_sources_dir",
    "source_hash",
]
