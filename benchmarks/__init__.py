"""Benchmarks of formation-sil components."""
