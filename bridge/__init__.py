"""MAVLink links to the outside: frames, SET_ATTITUDE_TARGET codec."""

import controller  # noqa: F401  - pins the floating-point kernels before NumPy loads
