"""Documents built on the runs and studies: each module computes the numbers of one page of
``docs/`` (the scripts in ``scripts/`` write them).

- :mod:`.main_job`: ``cacc-mpc reproduce``, the paper's runs with the MPC and the CTG law,
  the figures and ``metrics.csv``/``metrics.md``.
- :mod:`.plant_comparison`: every scenario factory and controller on the lag and on the
  detailed plant (``docs/plant_comparison.md``).
"""
