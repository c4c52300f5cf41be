"""The speed floors: loops integrating the CTG ``paper_oscillation`` with the exact lag and
nothing else (no channel, no recording of extras), for the harness to be measured against.

- :func:`bare_ctg_loop`: vectorised over the vehicles (a few NumPy operations per step);
- :func:`plain_ctg_loop`: a plain Python ``for`` loop over the vehicles in floats, keeping
  each car's state and command at every step.

The budgets (``docs/loop_speed.md``): the harness at most 2× the plain loop at 4 to 64 cars
and at most 4× the vectorised loop at 64 cars.
"""

from __future__ import annotations

from cacc_mpc.reports.loop_speed import bare_ctg_loop, plain_ctg_loop

__all__ = ["bare_ctg_loop", "plain_ctg_loop"]
