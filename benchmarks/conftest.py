"""Benchmarks run with pytest-benchmark: ``pytest benchmarks --benchmark-enable``.

In the default test run (``--benchmark-disable`` in pyproject) each benchmark body runs once
without timing, so the benchmarks cannot rot.
"""
