"""Benchmarks: ``python -m bench runtime`` and ``quality`` write bench/results/local (``--out bench/results`` refreshes the committed results)."""
