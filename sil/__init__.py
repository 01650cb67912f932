"""The ``sil`` tools, in rooms that are the architecture (``docs/architecture.md``):

Bottom to top, each importing only the rooms below it:

- :mod:`sil.experiment`: what is flown: scenarios (true plant, disturbances, start points,
  bounds, formation, reference) and the packaged scenario files;
- :mod:`sil.wire`: what crosses between processes and into logs: message schema, payloads,
  topics, transport, authentication, the run's specification, the flight's result types;
- :mod:`sil.simulation`: the simulation without sockets: world and controller cores, fleet,
  envelope, ground, ArduCopter rules, timeliness, the one-process closed loop;
- :mod:`sil.logs`: the flight log (MCAP writer, reader), summaries, metrics, plots,
  verification;
- :mod:`sil.processes`: the processes of a run, each a thin shell around a core (world,
  controller, recorder, replayer, GCS bridge, JSON physics), the supervisor and launcher;
- :mod:`sil.mavlink`: external vehicles: the pilot, ``sil fly``, ArduCopter SITL instances;
- :mod:`sil.bench`, :mod:`sil.study`: benchmarks and tuning studies;
- :mod:`sil.cli`: the command line, on top.

The floating-point kernels are pinned first.
"""

import interfaces  # noqa: F401  - pins the floating-point kernels before NumPy loads
