"""Benchmarks of formation-sil (``sil bench fmu|controller|run``): each prints its figures beside
its targets and exits 1 when one is missed."""
