"""Benchmarks run with pytest-benchmark: ``pytest benchmarks -n 0 --benchmark-enable``.

In the default test run (``--benchmark-disable`` in pyproject) each benchmark body runs once
without timing, so the benchmarks cannot rot. ``-n 0`` turns off the suite's two xdist workers:
pytest-benchmark times nothing under xdist.
"""
