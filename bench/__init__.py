"""Benchmarks: ``python -m bench runtime`` (and later ``quality``) write bench/results/."""
