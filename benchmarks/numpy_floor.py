"""The speed floor: a bare NumPy loop integrating the 8-car ``paper_oscillation`` with the
CTG law and the exact lag, vectorised over vehicles, no channel, no recording of extras.

The harness is measured against it (our budget: at most 10× this loop's time).
"""

from __future__ import annotations

import math

import numpy as np

from cacc_mpc.leader import leader_trajectory
from cacc_mpc.scenario import Scenario


def bare_ctg_loop(scenario: Scenario) -> np.ndarray:
    """Integrate ``scenario`` (CTG followers, lag plant) and return the speeds (vehicles × steps)."""
    dt, n_steps = scenario.step_s, scenario.n_steps
    t = np.arange(n_steps) * dt
    lx, lv, la = leader_trajectory(scenario.leader.profile, scenario.leader.initial_position_m, t)
    f = scenario.followers
    h = np.array([c.controller.time_gap_s for c in f])
    lam = np.array([c.controller.gain_lambda_1ps for c in f])
    d0 = np.array([c.controller.standstill_gap_m for c in f])
    tau = np.array([c.plant.lag_s for c in f])
    length = np.array([scenario.leader.length_m] + [c.length_m for c in f])
    decay = np.exp(-dt / tau)
    c_v, c_x = tau * (1 - decay), tau * (dt - tau * (1 - decay))
    x = np.empty(len(f) + 1)
    x[0] = lx[0]
    for i, c in enumerate(f, 1):
        x[i] = x[i - 1] - length[i - 1] - c.initial_gap_m
    v = np.array([lv[0]] + [c.initial_speed_mps for c in f])
    a = np.zeros(len(f) + 1)
    speeds = np.empty((len(f) + 1, n_steps))
    tyre = scenario.road.mu * 9.81
    for k in range(n_steps):
        speeds[:, k] = v
        gap = x[:-1] - length[:-1] - x[1:]
        u = np.clip(((v[:-1] - v[1:]) - lam * (d0 + h * v[1:] - gap)) / h, -min(5.0, tyre), min(2.0, tyre))
        da = a[1:] - u
        x[1:] += v[1:] * dt + 0.5 * dt * dt * u + da * c_x
        v[1:] += u * dt + da * c_v
        a[1:] = u + da * decay
        if k + 1 < n_steps:
            x[0], v[0], a[0] = lx[k + 1], lv[k + 1], la[k + 1]
    if not math.isfinite(speeds.sum()):
        raise RuntimeError("the floor loop diverged")
    return speeds
