"""Benchmarks: each `bench_*.py` has `run(quick=False) -> dict` and prints JSON as a script. Not tests."""
