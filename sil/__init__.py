"""The ``sil`` tools: runs, processes, logs (the floating-point kernels are pinned first)."""

import controller  # noqa: F401  - pins the floating-point kernels before NumPy loads
