"""What every package of formation-sil shares, at the bottom of the imports.

- :mod:`interfaces.types`: the value types at the seams between packages (the vehicle state
  layout, :class:`~interfaces.types.AttitudeTarget`, :class:`~interfaces.types.ReferenceSample`),
  so that the wire codecs (``bridge``) and the algorithms (``controller``) need not import each
  other.
- :mod:`interfaces.numerics`: the pinned floating-point kernels.  Importing this package pins
  them before NumPy loads, so every package imports it first and a run is reproduced bit for bit
  on another machine.
"""

from interfaces.numerics import pin_math_kernels

pin_math_kernels()
