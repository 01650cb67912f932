"""MAVLink links to the outside: frames, the SET_ATTITUDE_TARGET codec, ground-station telemetry
and our simulated UAVs as MAVLink vehicles.  Wire formats only: no algorithms, and no import of
``controller`` or ``sil`` (shared value types come from :mod:`interfaces`)."""

import interfaces  # noqa: F401  - pins the floating-point kernels before NumPy loads
