"""The paper's controllers (IMPC, RMPC, SMC), consensus and QP solvers, as a library.

Importing it first pins the floating-point kernels (:mod:`controller.numerics`), so that a run
is reproduced bit for bit on another machine.
"""

from controller.numerics import pin_math_kernels

pin_math_kernels()
