"""The plant comparison's safety figures cover every follower, the first one included."""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.reports.plant_comparison import safety_figures


def test_safety_figures_cover_the_first_follower():
    # the paper braking on the lag plant: the CACC's smallest gap is the first follower's
    # (it brakes behind the imposed leader, which has no lag); the report once left it out
    result = cacc_mpc.simulate(scenarios.paper_braking(0.8, "cacc"))
    figures = safety_figures(result)
    gaps = np.nanmin(result.gap_m[1:], axis=1)  # per follower, worked out from the arrays
    assert figures["worst_vehicle"] == 1 + int(np.argmin(gaps)) == 1
    assert figures["min_gap_m"] == pytest.approx(gaps.min()) and figures["min_gap_m"] < gaps[1]
    assert figures["max_decel_mps2"] == pytest.approx(-np.nanmin(result.accel_mps2[1:]))
    assert figures["collided"] is False
