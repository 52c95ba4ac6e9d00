"""Benchmarks: `python -m benchmarks.<name> [--smoke]`; each prints a table and writes JSON
under benchmarks/results/."""
