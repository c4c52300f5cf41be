"""Documents built on the runs and studies: each module computes the numbers of one page of
``docs/`` (the scripts in ``scripts/`` write them).

- :mod:`.plant_comparison`: every scenario factory and controller on the lag and on the
  detailed plant (``docs/plant_comparison.md``).
"""
