"""The reference formulations (do-mpc) solve the QP the controller solved (recorded steps)."""

from __future__ import annotations

import numpy as np
import pytest

from cacc_mpc import scenarios
from cacc_mpc.controllers import MPCConfig
from cacc_mpc.controllers.mpc.replay import record_steps, replay


@pytest.fixture(scope="module")
def wet_braking_tail():
    """Car 2's solves at 155–157 s of the wet braking: braking rows active in DAQP's solution
    at every one (measured), input or jerk bounds on the first half."""
    records = record_steps(scenarios.paper_braking(mu=0.5, controller="mpc", duration_s=157.0))
    return [r for r in records if r.vehicle == 2 and 155.0 <= r.time_s <= 157.0]


def test_do_mpc_form_agrees_on_steps_with_active_braking_rows(wet_braking_tail):
    pytest.importorskip("do_mpc")
    from cacc_mpc.controllers.mpc.do_mpc_form import DoMpcSolver

    picked = wet_braking_tail[::4]
    got = replay(picked, MPCConfig(), make=DoMpcSolver).first_input_mps2
    # IPOPT at tol 1e-10 against DAQP's active-set solution: measured 1e-8 m/s²
    np.testing.assert_allclose(got, [r.first_input_mps2 for r in picked], atol=1e-6)
