"""The tuning and validation sets, and the one smallest-passing search."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from cacc_mpc import scenarios
from cacc_mpc.controllers import MPCConfig
from cacc_mpc.errors import ConfigError
from cacc_mpc.paper import PAPER_RUNS
from cacc_mpc.studies import (
    TUNING_RUNS,
    VALIDATION_RUNS,
    NamedRun,
    run_scenarios,
    smallest_passing,
    smallest_passing_search,
)


def test_the_tuning_set_is_the_papers_four_runs():
    assert list(TUNING_RUNS) == list(PAPER_RUNS)
    assert TUNING_RUNS["braking_mu0.5"].scenario("mpc") == scenarios.paper_braking(mu=0.5, controller="mpc")
    assert TUNING_RUNS["oscillation_T20"].scenario("cacc", 0.6) == scenarios.paper_oscillation(20.0, "cacc", 0.6)
    assert not set(TUNING_RUNS) & set(VALIDATION_RUNS)


def test_the_validation_set_holds_what_the_defaults_were_not_chosen_on():
    names = set(VALIDATION_RUNS)
    assert {"oscillation_T10", "oscillation_T30", "oscillation_T60", "platoon20_T20", "platoon20_T40"} <= names
    standstill = [n for n in names if n.startswith("standstill_")]
    assert len(standstill) == 2 * 4 * 3  # 90/130 km/h × μ 0.3/0.5/0.8/1.0 × 0.5/0.9/1.0·μg
    assert {"cut_in_15m", "cut_in_10m", "cut_in_7m", "stop_and_go", "wet_patch"} <= names
    assert len([n for n in names if n.startswith("mismatch_")]) == 10
    sc = VALIDATION_RUNS["standstill_130kmh_mu0.3_0.9g"].scenario("mpc")
    assert sc.road.mu == 0.3 and sc.followers[0].initial_speed_mps == pytest.approx(130 / 3.6)
    assert sc.leader.profile.changes[0].accel_mps2 == pytest.approx(0.9 * 0.3 * 9.81)
    assert VALIDATION_RUNS["platoon20_T40"].scenario("ploeg", 0.6).n_vehicles == 20
    assert VALIDATION_RUNS["cut_in_7m"].scenario("cacc").duration_s == 90.0
    assert VALIDATION_RUNS["detailed_T20"].scenario("mpc").followers[0].plant.name == "detailed"
    assert pickle.loads(pickle.dumps(VALIDATION_RUNS)) == VALIDATION_RUNS
    radar_only = [n for n in names if n.startswith("radar_only_")]
    assert len(radar_only) == 2 * 4 + 3
    for name in radar_only:
        assert not VALIDATION_RUNS[name].scenario("ploeg", 0.6).channel.enabled
    stop = VALIDATION_RUNS["radar_only_standstill_90kmh_mu0.5"].scenario("mpc")
    assert stop.leader.profile.changes[0].accel_mps2 == pytest.approx(0.5 * 9.81) and stop.road.mu == 0.5


def test_model_mismatch_sets_the_plant_lag_and_only_the_mpcs_model():
    run = VALIDATION_RUNS["mismatch_lag0.8_T40"]
    mpc = run.scenario("mpc", 0.6)
    assert all(f.plant.lag_s == 0.8 and f.controller.model_lag_s == 0.5 for f in mpc.followers)
    assert mpc.followers[0].controller == MPCConfig(model_lag_s=0.5)
    cacc = run.scenario("cacc", 0.6)
    assert all(f.plant.lag_s == 0.8 for f in cacc.followers) and not hasattr(
        cacc.followers[0].controller, "model_lag_s"
    )


def test_a_named_run_checks_its_factory_and_kind():
    with pytest.raises(ConfigError, match=r"NamedRun\.factory"):
        NamedRun("x", "no_such_factory", "braking")
    with pytest.raises(ConfigError, match=r"NamedRun\.kind"):
        NamedRun("x", "cut_in", "comfort")


def _monotone(threshold):
    calls = []

    def evaluate(points):
        calls.append(list(points))
        return [(h >= threshold[key], "" if h >= threshold[key] else f"{key} fails at {h:g}") for key, h in points]

    return evaluate, calls


def test_one_search_bisects_many_at_once_and_agrees_with_the_grid_rule():
    grid = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
    threshold = {"a": 0.45, "b": 0.2, "c": 9.0}
    evaluate, calls = _monotone(threshold)
    found = smallest_passing_search(["a", "b", "c"], grid, evaluate)
    assert found == {"a": (0.5, "a fails at 0.4"), "b": (0.2, "below the grid"), "c": (math.inf, "c fails at 0.8")}
    # one batch per round: the top of all three; then bracket (below, 0.8) halved: a at 0.4
    # (fails), 0.6, 0.5 (pass); b at 0.4 and 0.2 (pass, done after two)
    assert calls[0] == [("a", 0.8), ("b", 0.8), ("c", 0.8)]
    assert calls[1:] == [[("a", 0.4), ("b", 0.4)], [("a", 0.6), ("b", 0.2)], [("a", 0.5)]]
    evaluate, calls = _monotone(threshold)
    assert smallest_passing_search(["a", "b", "c"], grid, evaluate, bisect=False) == found
    assert len(calls) == 1 and len(calls[0]) == 21  # every value of every search in one batch


def test_the_grid_rule_ignores_a_pass_below_a_failure():
    passes = {0.2: True, 0.3: False, 0.4: True, 0.5: True}
    found = smallest_passing_search(
        ["k"], list(passes), lambda pts: [(passes[h], f"at {h}") for _, h in pts], bisect=False
    )
    assert found == {"k": (0.4, "at 0.3")}
    assert smallest_passing(list(passes), list(passes.values())) == 0.4
    with pytest.raises(ConfigError, match="grid"):
        smallest_passing_search(["k"], [], lambda pts: [])


def test_run_scenarios_runs_a_list_through_the_sweep(tmp_path):
    import cacc_mpc

    cases = [scenarios.cut_in("ctg", duration_s=20.0), scenarios.stop_and_go("ctg", n_vehicles=2, duration_s=25.0)]
    table = run_scenarios(
        cases, seeds=[0, 3], metrics=["min_gap_m"], executor="serial", progress=False, cache_dir=tmp_path
    )
    assert table["case"].tolist() == [0, 0, 1, 1] and table["seed"].tolist() == [0, 3, 0, 3]
    direct = cacc_mpc.simulate(dataclasses.replace(cases[1], seed=3))

    assert table.loc[3, "min_gap_m"] == float(np.nanmin(direct.gap_m[1:]))
    again = run_scenarios(
        cases, seeds=[0, 3], metrics=["min_gap_m"], executor="serial", progress=False, cache_dir=tmp_path
    )
    assert again.attrs["cached"] == 4 and again.attrs["computed"] == 0
