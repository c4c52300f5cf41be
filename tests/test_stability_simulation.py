"""The analytic string transfer function against the gain measured in simulation."""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios, stability


def _amplitude(signal: np.ndarray, time_s: np.ndarray, omega: float) -> complex:
    """Complex Fourier coefficient of ``signal`` at ``omega`` (whole periods expected)."""
    return complex(2.0 * np.mean(signal * np.exp(-1j * omega * time_s)))


@pytest.mark.parametrize(
    ("controller", "h", "period_s"),
    [("ctg", 0.8, 40.0), ("ctg", 0.8, 20.0), ("ctg", 1.2, 10.0), ("acc", 0.6, 10.0), ("acc", 1.1, 20.0)],
)
def test_analytic_gain_matches_simulation(controller, h, period_s):
    # Steady state of the 8-car oscillation: the follower-to-follower amplitude ratio of the
    # acceleration at the leader's frequency equals |Γ(jω)| (vehicles 2 → 3, both on the lag
    # plant; the first 5 periods after the start at 130 s are left for the transient).
    sc = scenarios.paper_oscillation(
        period_s=period_s, controller=controller, time_gap_s=h, n_vehicles=4, duration_s=130.0 + 12 * period_s
    )
    result = cacc_mpc.simulate(sc)
    omega = 2 * np.pi / period_s
    keep = result.time_s >= 130.0 + 5 * period_s
    t = result.time_s[keep][:-1]
    measured = abs(_amplitude(result.accel_mps2[3, keep][:-1], t, omega)) / abs(
        _amplitude(result.accel_mps2[2, keep][:-1], t, omega)
    )
    config = cacc_mpc.controllers.controller_config(controller, time_gap_s=h)
    analytic = abs(stability.frequency_response(config, 0.5, 0.0, np.array([omega]))[0])
    assert measured == pytest.approx(analytic, rel=0.05)
    # the modes stayed in spacing control, where the law is linear
    assert (result.mode[1:, keep] == cacc_mpc.controllers.Mode.SPACING).all()
