"""The ``sil`` tools, in rooms that are the architecture (``docs/architecture.md``):

- :mod:`sil.run`: a run's processes (world, controllers), lockstep cores, launcher, transport,
  protocol and messages;
- :mod:`sil.logs`: the flight log (recorder, MCAP writer, reader), summaries, plots, replay,
  verification;
- :mod:`sil.mavlink`: the run seen from MAVLink: ground-station stream, the pilot of an external
  vehicle, ``sil fly``;
- :mod:`sil.bench`: the benchmarks;
- :mod:`sil.cli`: the command line, on top.

The floating-point kernels are pinned first.
"""

import interfaces  # noqa: F401  - pins the floating-point kernels before NumPy loads
