"""An MPC's constants as C: the native tick's ``problem_t`` (``controller/dense_qp_core.h``)
written as static data, for a controller compiled without Python.

:func:`problem_c` writes, for one :class:`~controller.dense_qp.MpcKernel`, every array the tick
reads (the condensed Hessian ``H``, its factor ``J0 = L^-T`` with ``H = L L'``, the constraint
matrix ``Gamma``, the fused prediction matrix, ``Theta``'s constant part and, with soft state
constraints, the soft QP over ``w = [dU; eps]``) and a ``problem_t`` named after them.  Each
double is written as a C99 hexadecimal literal (``float.hex``), so the compiled constants are
the very bits the library computed, and :c:func:`dqp_mpc_tick` on them gives the record
:meth:`MpcKernel.tick` gives (``tests/controller/test_c_export.py``).  Infinite bounds are
``INFINITY`` (``<math.h>``); no constant is NaN (a NaN would be refused).
"""

from __future__ import annotations

import math
import re

import numpy as np

from controller.dense_qp import KernelConstants, MpcKernel

__all__ = ["c_array", "c_double", "problem_c"]

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_PER_LINE = 3


def c_double(value: float) -> str:
    """``value`` as a C99 literal of the same bits (hexadecimal; ``INFINITY`` for infinities).

    Raises
    ------
    ValueError
        ``value`` is NaN (no constant of a controller is).
    """
    value = float(value)
    if math.isnan(value):
        raise ValueError("a NaN constant has no place in a controller")
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return value.hex()


def c_array(name: str, values: np.ndarray) -> str:
    """``static double name[] = {...};`` of ``values`` flattened in C order (at least one
    element: an empty array is written as ``{0}``, which nothing reads)."""
    flat = np.ascontiguousarray(values, dtype=float).ravel()
    items = [c_double(v) for v in flat.tolist()] or ["0"]
    lines = [", ".join(items[i:i + _PER_LINE]) for i in range(0, len(items), _PER_LINE)]
    body = ",\n    ".join(lines)
    return f"static double {name}[{max(flat.size, 1)}] = {{\n    {body}\n}};\n"


def problem_c(kernel: MpcKernel | KernelConstants, name: str) -> str:
    """C source defining ``static problem_t name`` (and its arrays ``name_H``, ...) of
    ``kernel``; include ``dense_qp_core.h`` and ``<math.h>`` before it.

    Parameters
    ----------
    kernel : MpcKernel or KernelConstants
        The tick to write (``IncrementalMpc.kernel``).
    name : str
        A C identifier.

    Returns
    -------
    str
        The definitions.

    Raises
    ------
    ValueError
        ``name`` is not a C identifier, or a constant is NaN.
    """
    if not _IDENTIFIER.match(name):
        raise ValueError(f"{name!r} is not a C identifier")
    constants = kernel.constants if isinstance(kernel, MpcKernel) else kernel
    arrays = constants.problem_arrays()
    parts = [c_array(f"{name}_{key}", value) for key, value in arrays.items()]
    n, rows = arrays["H"].shape[0], arrays["Gamma"].shape[0]
    n_e = arrays["fused"].shape[1] if arrays["fused"].size else 0
    soft = "NULL"
    n_s, rho, zeta = 0, "NULL", "NULL"
    if constants.soft is not None:
        n_s = arrays["rho"].size
        rho, zeta, soft = f"{name}_rho", f"{name}_zeta", f"&{name}_soft"
        parts.append(
            f"static problem_t {name}_soft = {{\n"
            f"    .n = {n + n_s}, .rows = {rows + n_s}, .n_e = 0, .n_aug = 0,\n"
            f"    .H = {name}_H_w, .J0 = {name}_J0_w, .Gamma = {name}_Gamma_w,\n"
            f"    .fused = NULL, .theta0 = NULL, .feas_tol = 0.0,\n"
            f"    .n_s = 0, .rho = NULL, .zeta = NULL, .soft = NULL,\n}};\n")
    parts.append(
        f"static problem_t {name} = {{\n"
        f"    .n = {n}, .rows = {rows}, .n_e = {n_e}, .n_aug = {constants.n_aug},\n"
        f"    .H = {name}_H, .J0 = {name}_J0, .Gamma = {name}_Gamma,\n"
        f"    .fused = {name}_fused, .theta0 = {name}_theta0,\n"
        f"    .feas_tol = {c_double(constants.feasibility_tol)},\n"
        f"    .n_s = {n_s}, .rho = {rho}, .zeta = {zeta}, .soft = {soft},\n}};\n")
    return "\n".join(parts)
