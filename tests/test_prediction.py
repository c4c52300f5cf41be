"""Plans, their shift by the receiver, dead-reckoning and extrapolated previews."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc.channel import V2VMessage
from cacc_mpc.controllers.base import Command, ControllerConfig, ControllerContext, Mode, Observation
from cacc_mpc.controllers.prediction import Plan, dead_reckon, preview_accel_mps2, stop_at_standstill
from cacc_mpc.scenarios import stop_and_go


def test_plan_started_0p3_s_ago_moves_by_three_samples():
    plan = Plan(start_time_s=10.0, step_s=0.1, accel_mps2=tuple(float(k) for k in range(10)))
    msg = V2VMessage(1, 10.05, 0.0, 20.0, 0.0, 0.0, 4.1, plan)
    preview = preview_accel_mps2(msg, 10.3, 4, 0.1)
    # t − start = 0.3 s = 3 samples: the receiver's j-th sample is the plan's (3 + j)-th,
    # whatever the message's own age (0.25 s here)
    np.testing.assert_allclose(preview, [3.0, 4.0, 5.0, 6.0], atol=1e-12)


def test_plan_interpolates_between_samples_and_holds_past_its_end():
    plan = Plan(2.0, 0.1, (0.0, 1.0, -1.0))
    np.testing.assert_allclose(plan.sample(np.array([2.05, 2.15, 2.2, 3.0])), [0.5, 0.0, -1.0, -1.0], atol=1e-12)


def test_dead_reckoning_by_hand():
    assert dead_reckon(60.0, 20.0, -2.0, 0.1) == (pytest.approx(61.99, abs=1e-12), pytest.approx(19.8))
    # stops after 0.1 s at x = 10 + 0.5·0.1 − 2.5·0.01 = 10.025 m
    assert dead_reckon(10.0, 0.5, -5.0, 0.4) == (pytest.approx(10.025, abs=1e-12), 0.0)
    assert dead_reckon(0.0, 10.0, 1.0, -1.0) == (0.0, 10.0)


def test_extrapolations_hold_decay_and_stop():
    msg = V2VMessage(1, 0.0, 0.0, 20.0, -2.0, -2.0, 4.1)
    np.testing.assert_allclose(preview_accel_mps2(msg, 0.5, 3, 0.1, extrapolation="hold"), [-2.0] * 3)
    decay = preview_accel_mps2(msg, 0.5, 3, 0.1, extrapolation="decay", decay_time_s=1.5)
    np.testing.assert_allclose(decay, [-2.0 * math.exp(-t / 1.5) for t in (0.5, 0.6, 0.7)])
    # 1 m/s at −4 m/s²: stops after 0.25 s, i.e. in the third 0.1 s step (−1 m/s² then)
    np.testing.assert_allclose(stop_at_standstill(np.full(5, -4.0), 1.0, 0.1), [-4, -4, -2, 0, 0], atol=1e-12)
    # 1 − 5·0.1·2 = 0: the speed just reaches 0 at the end, nothing to cut; an empty preview stays empty
    np.testing.assert_array_equal(stop_at_standstill(np.full(5, -2.0), 1.0, 0.1), np.full(5, -2.0))
    assert stop_at_standstill(np.zeros(0), 1.0, 0.1).size == 0


_PLANNER_PERIOD_S = 0.1


@dataclass(frozen=True)
class _TimePlanner(ControllerConfig):
    """Test controller: its plan's value at every sample *is* the absolute time of that sample,
    so a receiver that shifts it correctly reads back its own clock."""

    name = "time_planner"
    diagnostic_signals = ("preview_clock_error_s", "message_age_s")
    sample_period_s: float = _PLANNER_PERIOD_S

    def build(self, context: ControllerContext) -> _TimePlannerController:
        return _TimePlannerController()


class _TimePlannerController:
    sample_period_s = _PLANNER_PERIOD_S

    def reset(self) -> None:
        pass

    def step(self, observation: Observation) -> Command:
        t = observation.time_s
        plan = Plan(t, _PLANNER_PERIOD_S, tuple(t + _PLANNER_PERIOD_S * k for k in range(20)))
        msg = observation.preceding_msg
        error = age = math.nan
        if msg is not None and msg.plan is not None:
            preview = preview_accel_mps2(msg, t, 5, _PLANNER_PERIOD_S)
            error = float(np.max(np.abs(preview - (t + _PLANNER_PERIOD_S * np.arange(5)))))
            age = t - msg.send_time_s
        return Command(0.0, Mode.SPACING, plan=plan, diagnostics=(error, age))


def test_receiver_reads_the_senders_plan_at_the_same_absolute_times():
    sc = stop_and_go(controller=_TimePlanner(), n_vehicles=3, duration_s=5.0, seed=3)
    assert sc.channel.random_phase  # broadcasts are not in phase with the planners
    result = cacc_mpc.simulate(sc)
    error = result["preview_clock_error_s"][2]
    age = result["message_age_s"][2]
    heard = np.isfinite(error)
    assert heard.sum() > 300
    np.testing.assert_allclose(error[heard], 0.0, atol=1e-9)
    # the sender broadcasts between its planner instants (random phase), so a message is sent
    # (t − age) off the plan's start time: shifting the plan by the age would be off by that
    sent_after_plan_s = np.remainder(-age[heard], _PLANNER_PERIOD_S)
    assert (np.minimum(sent_after_plan_s, _PLANNER_PERIOD_S - sent_after_plan_s) > 0.005).all()
    # a controller without the signal records NaN; the leader too
    assert np.isnan(result["preview_clock_error_s"][0]).all()


def test_diagnostics_survive_save_load_and_dataframe(tmp_path):
    from cacc_mpc.result import Result

    result = cacc_mpc.simulate(stop_and_go(controller=_TimePlanner(), n_vehicles=2, duration_s=2.0))
    back = Result.load(result.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back["message_age_s"], result["message_age_s"])
    assert "preview_clock_error_s" in result.to_dataframe().columns
