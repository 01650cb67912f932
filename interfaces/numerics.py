"""Pinned floating-point kernels: the same inputs give the same bits on any x86-64 machine.

NumPy and SciPy pick their BLAS/LAPACK kernels (OpenBLAS) and their SIMD loops from the CPU they
run on, and kernels of different vector widths round differently in the last bit.  A log flown
on an AVX-512 machine would then not be reproduced bit for bit (``sil replay --verify``) on an
AVX2 one.  Importing :mod:`controller` therefore pins, *before NumPy loads*,

- OpenBLAS to its Nehalem kernels (SSE4.2: what every x86-64 server of the last 15 years runs)
  and one thread;
- NumPy's dispatched SIMD loops to its x86-64-v2 baseline.

The matrices here are tiny (at most 20 x 60), so this costs nothing measurable (``sil run
--inprocess`` takes the same time pinned or not).  ``SIL_NATIVE_MATH=1`` keeps the machine's own
kernels; :func:`math_profile` says which applies, and the flight log records it.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import re
import sys

__all__ = ["PINNED_ENVIRONMENT", "math_profile", "pin_math_kernels"]

#: NumPy's dispatch targets above its x86-64-v2 baseline (NumPy >= 2.3 names them so).
_NUMPY_DISPATCH = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
PINNED_ENVIRONMENT = {
    "OPENBLAS_CORETYPE": "Nehalem",
    "OPENBLAS_NUM_THREADS": "1",
    "NPY_DISABLE_CPU_FEATURES": _NUMPY_DISPATCH,
}

_profile = "native"


def _numpy_version() -> str | None:
    """NumPy's installed version, without importing it (nor :mod:`importlib.metadata`, which
    costs 60 ms of every command's start, the window in which a Ctrl-C is not ours yet)."""
    spec = importlib.util.find_spec("numpy")
    if spec is None or not spec.submodule_search_locations:
        return None
    site = os.path.dirname(next(iter(spec.submodule_search_locations)))
    with os.scandir(site) as entries:
        for entry in entries:
            found = re.fullmatch(r"numpy-([0-9][^-]*)\.dist-info", entry.name)
            if found:
                return found.group(1)
    return None


def _numpy_names_dispatch_groups() -> bool:
    try:
        major, minor = (int(p) for p in (_numpy_version() or "").split(".")[:2])
    except ValueError:
        return False
    return (major, minor) >= (2, 3)


def pin_math_kernels() -> str:
    """Pin the kernels if NumPy is not loaded yet; returns :func:`math_profile`."""
    global _profile
    if _profile != "native":
        return _profile
    if os.environ.get("SIL_NATIVE_MATH") == "1":
        _profile = "native (SIL_NATIVE_MATH=1)"
    elif platform.machine().lower() not in ("x86_64", "amd64"):
        _profile = f"native ({platform.machine()}: no pinned kernels)"
    elif "numpy" in sys.modules:
        _profile = "native (NumPy was imported before formation-sil)"
    elif not _numpy_names_dispatch_groups():
        _profile = "native (NumPy older than 2.3)"
    else:
        os.environ.update(PINNED_ENVIRONMENT)
        _profile = "pinned: OpenBLAS Nehalem, 1 thread; NumPy x86-64-v2"
    return _profile


def math_profile() -> str:
    """Which floating-point kernels this process uses (recorded in flight logs)."""
    return _profile
