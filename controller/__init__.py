"""The paper's controllers (IMPC, RMPC, SMC), consensus and QP solvers, as a library.

Pure algorithms: no I/O, and no import of ``fmu``, ``bridge`` or ``sil``.  Importing it first
pins the floating-point kernels (:mod:`interfaces.numerics`), so that a run is reproduced bit for
bit on another machine.
"""

import interfaces  # noqa: F401  - pins the floating-point kernels before NumPy loads
