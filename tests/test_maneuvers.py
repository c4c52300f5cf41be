"""The regression manoeuvres (cacc_mpc.maneuvers): each scenario against numbers worked by
hand, and every registered law's verdicts as measured (a law that fails a manoeuvre as
printed is recorded failing it; the criteria are not loosened to make it pass)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from cacc_mpc import maneuvers as mv
from cacc_mpc import simulate
from cacc_mpc.controllers import available_controllers, controller_config
from cacc_mpc.controllers.idm import IDMConfig
from cacc_mpc.errors import ConfigError
from cacc_mpc.leader import leader_trajectory
from cacc_mpc.scenarios import equilibrium_gap_m

LAWS = [name for name in available_controllers() if getattr(type(controller_config(name)), "follows_target", True)]
"""The suite's laws, read from the registry at collection."""
RUN = [m for m in mv.MANEUVERS if "rejected_before_run" not in m.criteria]


@functools.cache
def record(controller: str, name: str) -> mv.ManeuverRecord:
    """One run, shared by the tests of this module (about 20 s for the whole suite)."""
    return mv.run_maneuver(controller, name)


def lead_motion(scenario):
    """Time, position, speed and acceleration of the imposed leader on the run's grid."""
    time_s = np.arange(scenario.n_steps) * scenario.step_s
    return time_s, *leader_trajectory(scenario.leader.profile, scenario.leader.initial_position_m, time_s)


# --- the manoeuvres, worked by hand -------------------------------------------------------------


def test_the_suite_runs_every_registered_law_that_follows_a_target():
    assert mv.suite_controllers() == LAWS
    assert mv.skipped_controllers() == []
    assert [m.name for m in mv.MANEUVERS] == [
        "approach_stopped_25mps_120m", "approach_stopped_20mps_90m", "lead_brakes_1mps2", "lead_brakes_2mps2",
        "lead_brakes_3mps2", "lead_brakes_road_limit", "cut_in_50m", "cut_in_15m", "late_lead_40m", "creeping_lead",
        "resume_from_stop", "set_speed_nan", "set_speed_inf",
    ]  # fmt: skip


def test_a_config_class_that_does_not_follow_a_target_is_skipped(monkeypatch):
    from cacc_mpc.controllers import CTGConfig

    class BlindCruise(CTGConfig):  # a cruise control without a radar
        follows_target = False

    real = mv.controller_config
    monkeypatch.setattr(mv, "available_controllers", lambda: ["blind", "ctg"])
    monkeypatch.setattr(mv, "controller_config", lambda name, **kw: BlindCruise() if name == "blind" else real(name))
    assert mv.suite_controllers() == ["ctg"] and mv.skipped_controllers() == ["blind"]


def test_kinematics_by_hand():
    assert mv.stopping_distance_m(20.0, 2.0) == 100.0  # 400 / 4
    assert mv.stopping_distance_m(20.0, mv.ROAD_LIMIT_DECEL_MPS2) == pytest.approx(400.0 / (2 * 0.8 * 9.81))  # 25.48 m
    assert mv.ROAD_LIMIT_DECEL_MPS2 == pytest.approx(7.848)
    assert mv.matching_decel_mps2(25.0, 120.0, 2.0) == pytest.approx(625.0 / 236.0)  # 2.648 m/s²
    # a −5 m/s² step through a 0.5 s lag from 20 m/s: 10 + 40 − 0.625 = 49.375 m, against the
    # lag integrated numerically (exact discretisation of ȧ = (u − a)/τ)
    assert mv.lag_stopping_distance_m(20.0, 5.0, 0.5) == pytest.approx(49.375)
    dt, a, v, x = 1e-4, 0.0, 20.0, 0.0
    decay = math.exp(-dt / 0.5)
    while v > 0.0:
        a_next = -5.0 + (a + 5.0) * decay
        v_next = v + 0.5 * (a + a_next) * dt
        x += 0.5 * (v + max(v_next, 0.0)) * dt
        a, v = a_next, v_next
    assert x == pytest.approx(49.375, abs=0.01)


@pytest.mark.parametrize("law", LAWS)
def test_approach_a_stopped_car(law):
    for name, speed, gap in (("approach_stopped_25mps_120m", 25.0, 120.0), ("approach_stopped_20mps_90m", 20.0, 90.0)):
        m = mv.maneuver(name)
        sc = m.build(controller_config(law))
        ego = sc.followers[0]
        assert (ego.initial_gap_m, ego.initial_speed_mps, ego.set_speed_mps) == (gap, speed, speed)
        _, _, lead_speed, _ = lead_motion(sc)
        assert np.all(lead_speed == 0.0)  # the car stands from t = 0
        assert m.last_event_s == 2 * gap / speed  # 9.6 s and 9 s: a uniform braking over the gap
        assert sc.duration_s == pytest.approx(m.last_event_s + 30.0)
        assert len(sc.followers) == 1 and sc.road.mu == 0.8


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize(("name", "decel", "stop_s", "stop_m"), [
    ("lead_brakes_1mps2", 1.0, 25.0, 200.0),
    ("lead_brakes_2mps2", 2.0, 15.0, 100.0),
    ("lead_brakes_3mps2", 3.0, 5.0 + 20.0 / 3.0, 400.0 / 6.0),
    ("lead_brakes_road_limit", 7.848, 5.0 + 20.0 / 7.848, 400.0 / (2 * 7.848)),
])  # fmt: skip
def test_lead_brakes_to_a_stop(law, name, decel, stop_s, stop_m):
    config = controller_config(law)
    m = mv.maneuver(name)
    sc = m.build(config)
    ego = sc.followers[0]
    # steady following at 20 m/s at the law's own equilibrium gap behind a lead that declares no lag
    assert (
        ego.initial_gap_m == equilibrium_gap_m(config, 20.0, 25.0, predecessor_declares_lag=False)
        and ego.initial_speed_mps == 20.0
    )
    time_s, x, v, a = lead_motion(sc)
    assert v[0] == 20.0 and ego.set_speed_mps == 25.0
    braking = (time_s >= 5.0) & (time_s < stop_s - 1e-9)
    assert np.allclose(a[braking], -decel)
    assert m.last_event_s == pytest.approx(stop_s)
    k5, kstop = round(5.0 / sc.step_s), int(np.ceil(stop_s / sc.step_s))
    assert x[-1] - x[k5] == pytest.approx(stop_m, rel=1e-4)  # v²/(2a) from the braking onset
    assert v[kstop] == 0.0 and v[-1] == 0.0


def test_initial_gaps_of_steady_following_by_hand():
    # d₀ + h v at 20 m/s: ACC and CTG 2 + 1.1·20 = 24 m, CACC 2 + 0.6·20 = 14 m, Ploeg 2 + 0.7·20 = 16 m
    gaps = {law: mv.maneuver("lead_brakes_2mps2").build(controller_config(law)).followers[0].initial_gap_m
            for law in ("acc", "ctg", "cacc", "ploeg")}  # fmt: skip
    assert gaps == pytest.approx({"acc": 24.0, "ctg": 24.0, "cacc": 14.0, "ploeg": 16.0})


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize(("name", "gap", "ego_speed", "lead_speed"), [
    ("cut_in_50m", 50.0, 20.0, 15.0), ("cut_in_15m", 15.0, 20.0, 15.0), ("late_lead_40m", 40.0, 25.0, 15.0),
])  # fmt: skip
def test_a_lead_appears_at_its_gap_and_closing_speed(law, name, gap, ego_speed, lead_speed):
    sc = mv.maneuver(name).build(controller_config(law))
    assert sc.leader.visible_from_s == 2.0 and sc.followers[0].set_speed_mps == ego_speed
    # the lead was in the lane, unseen, from t = 0: gap + Δv·2 s back then (60, 25 and 60 m)
    assert sc.followers[0].initial_gap_m == gap + (ego_speed - lead_speed) * 2.0
    result = simulate(sc.replace(duration_s=2.5))
    k = round(2.0 / sc.step_s)
    assert np.isnan(result.gap_m[1, :k]).all()  # no lead before it appears
    assert result.gap_m[1, k] == pytest.approx(gap, abs=1e-6)  # the ego cruised at its set speed till then
    assert result.speed_mps[1, k] - result.speed_mps[0, k] == pytest.approx(ego_speed - lead_speed, abs=1e-9)


@pytest.mark.parametrize("law", LAWS)
def test_creep_and_resume_start_at_the_standstill_gap(law):
    config = controller_config(law)
    for name, final, at_speed_s in (("creeping_lead", 0.5, 3.0), ("resume_from_stop", 10.0, 5.0 + 10.0 / 1.5)):
        m = mv.maneuver(name)
        sc = m.build(config)
        ego = sc.followers[0]
        assert ego.initial_speed_mps == 0.0 and ego.initial_gap_m == equilibrium_gap_m(
            config, 0.0, predecessor_declares_lag=False
        )
        _, _, v, _ = lead_motion(sc)
        assert v[0] == 0.0 and v[-1] == pytest.approx(final) and m.final_lead_speed_mps == final
        assert m.last_event_s == pytest.approx(at_speed_s)
        k = int(np.ceil(at_speed_s / sc.step_s))
        assert np.all(v[k:] == pytest.approx(final))


def test_policy_gaps_by_hand():
    # d₀ + h·v_end of the laws at their defaults (the MPC: its planning gap d_q + h_q v, as the
    # imposed lead declares no lag to credit)
    assert record("acc", "cut_in_50m").policy_gap_m == pytest.approx(2.0 + 1.1 * 15.0)  # 18.5 m
    assert record("ploeg", "late_lead_40m").policy_gap_m == pytest.approx(2.0 + 0.7 * 15.0)  # 12.5 m
    assert record("ctg", "creeping_lead").policy_gap_m == pytest.approx(2.0 + 1.1 * 0.5)  # 2.55 m
    assert record("cacc", "resume_from_stop").policy_gap_m == pytest.approx(2.0 + 0.6 * 10.0)  # 8 m
    assert record("ctg", "lead_brakes_1mps2").policy_gap_m == 2.0
    mpc = controller_config("mpc")
    uncredited = mpc.equilibrium_gap_m(15.0, predecessor_declares_lag=False)
    assert record("mpc", "cut_in_15m").policy_gap_m == pytest.approx(uncredited)
    assert uncredited > mpc.equilibrium_gap_m(15.0) + 5.0  # 18.3 m, not the 11.8 m behind a declaring car


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_an_invalid_set_speed_is_rejected_before_the_run(law, value):
    m = mv.maneuver(f"set_speed_{value!r}")
    with pytest.raises(ConfigError, match=rf"VehicleSpec\.set_speed_mps must be finite, got {value!r}"):
        m.build(controller_config(law))
    r = mv.run_maneuver(law, m)
    assert r.criteria == {"rejected_before_run": True} and "set_speed_mps" in r.error and repr(value) in r.error


def test_a_scenario_that_is_not_rejected_fails_the_rejection_criterion():
    m = mv.invalid_set_speed(20.0)  # a finite set speed: nothing to reject
    assert mv.run_maneuver("ctg", m).criteria == {"rejected_before_run": False}


def test_an_unknown_maneuver_names_the_known_ones():
    with pytest.raises(ConfigError, match=r"maneuver must be one of \['approach_stopped_25mps_120m'"):
        mv.maneuver("approach")


# --- what each law does, as measured --------------------------------------------------------------

MEASURED_FAILURES: dict[str, dict[str, tuple[str, ...]]] = {
    "acc": {
        "approach_stopped_25mps_120m": ("steady_gap",),
        "approach_stopped_20mps_90m": ("steady_gap",),
        "lead_brakes_road_limit": ("no_collision", "steady_gap"),
        "cut_in_50m": ("steady_gap",),
    },
    "acc_spacing_to_parabolic": {
        "approach_stopped_25mps_120m": ("steady_gap",),
        "approach_stopped_20mps_90m": ("steady_gap",),
        "lead_brakes_2mps2": ("steady_gap",),
        "lead_brakes_3mps2": ("steady_gap",),
        "lead_brakes_road_limit": ("no_collision", "steady_gap"),
        "cut_in_50m": ("steady_gap",),
    },
    **{
        cacc: {
            "approach_stopped_25mps_120m": ("steady_gap",),
            "approach_stopped_20mps_90m": ("steady_gap",),
            "lead_brakes_3mps2": ("steady_gap",),
            "lead_brakes_road_limit": ("no_collision", "steady_gap"),
            "cut_in_50m": ("steady_gap",),
            "late_lead_40m": ("steady_gap",),
        }
        for cacc in ("cacc", "cacc_h_mod_gains", "cacc_spacing_to_parabolic")
    },
    "idm": {  # the human driver: stops 1.4-1.7 m behind (s0 = 2 m) after its 0.75 s reaction
        "approach_stopped_25mps_120m": ("steady_gap",),
        "approach_stopped_20mps_90m": ("steady_gap",),
        "lead_brakes_1mps2": ("steady_gap",),
        "lead_brakes_2mps2": ("steady_gap",),
        "lead_brakes_3mps2": ("steady_gap",),
        "lead_brakes_road_limit": ("no_collision", "steady_gap"),
        "cut_in_15m": ("steady_gap",),
        "creeping_lead": ("steady_gap",),
        "resume_from_stop": ("steady_gap",),
    },
    "ctg": {
        "approach_stopped_25mps_120m": ("steady_gap",),
        "approach_stopped_20mps_90m": ("steady_gap",),
        "lead_brakes_road_limit": ("no_collision", "steady_gap"),
    },
    "ploeg": {
        "approach_stopped_25mps_120m": ("steady_gap",),
        "approach_stopped_20mps_90m": ("steady_gap",),
        "lead_brakes_road_limit": ("no_collision", "steady_gap"),
    },
    "mpc": {"lead_brakes_road_limit": ("steady_gap",)},
}
"""The criteria each law fails at its defaults (docs/maneuvers.md); every other one passes."""


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("m", RUN, ids=lambda m: m.name)
def test_each_law_passes_what_it_passes_and_fails_what_it_fails(law, m):
    r = record(law, m.name)
    # the record is consistent whatever the law
    assert tuple(r.criteria) == m.criteria and r.passed == all(r.criteria.values())
    assert r.criteria["no_collision"] == math.isnan(r.collision_time_s)
    assert r.peak_decel_mps2 >= 0.0 and r.jerk_p95_mps3 >= 0.0
    if r.criteria["no_collision"]:
        assert r.min_gap_m > 0.0
        assert r.criteria["steady_gap"] == (abs(r.steady_gap_m / r.policy_gap_m - 1.0) <= 0.10)
    else:
        assert math.isnan(r.steady_gap_m) and not r.criteria["steady_gap"]  # no steady state after a crash
    if law not in MEASURED_FAILURES:
        pytest.skip(
            f"{law}: a newly registered law, no measured verdicts recorded here yet (docs/maneuvers.md has them)"
        )
    assert r.failed_criteria == MEASURED_FAILURES[law].get(m.name, ()), (law, m.name, r)


@pytest.mark.parametrize("law", LAWS)
def test_every_law_drives_off_within_a_second(law):
    # the lead pulls away at 1.5 m/s²: the ego moves within 0.5–0.7 s (the lag plant's 0.5 s and the
    # law); a human driver not before its reaction time more, and (measured: the IDM at s = s0 starts
    # from a(1 - (s*/s)²) = 0, 1.99 s) within the criterion's 2 s
    r = record(law, "resume_from_stop")
    config = controller_config(law)
    reaction_s = config.reaction_time_s if isinstance(config, IDMConfig) else 0.0  # the MPC's t_r is a margin
    upper = 0.7 if reaction_s == 0.0 else mv.DRIVE_OFF_DELAY_S
    assert 0.5 + reaction_s <= r.drive_off_delay_s <= upper


def test_the_road_limit_braking_separates_the_floors():
    # behind a stop in 25.5 m only the MPC, whose emergency authority reaches μg, keeps a gap;
    # it stands 3.24 m behind the lead, beyond d_min = 2 m, short of its 3.93 m planning gap
    mpc = record("mpc", "lead_brakes_road_limit")
    assert mpc.criteria["no_collision"] and 6.5 < mpc.peak_decel_mps2 <= 7.848 + 1e-9
    assert 2.0 < mpc.steady_gap_m < 0.9 * mpc.policy_gap_m
    for law in ("acc", "ctg", "cacc", "ploeg"):
        assert not record(law, "lead_brakes_road_limit").criteria["no_collision"]
        assert record(law, "lead_brakes_road_limit").peak_decel_mps2 <= 5.0 + 1e-9  # their floor


def test_the_acc_brakes_hard_for_a_distant_cut_in():
    # a 5 m/s closing car at 50 m needs 25/(2·(50 − 18.5)) = 0.40 m/s²; the paper's ACC enters
    # its parabolic manoeuvre and brakes at 4.39 m/s², the CTG law at 1.57 m/s²
    acc, ctg = record("acc", "cut_in_50m"), record("ctg", "cut_in_50m")
    assert "PARABOLIC" in acc.modes and acc.peak_decel_mps2 > 4.0 > 1.0 > mv.matching_decel_mps2(5.0, 50.0, 18.5)
    assert ctg.peak_decel_mps2 < 2.0


def test_the_document_states_the_measured_verdicts(tmp_path, monkeypatch):
    from cacc_mpc.reports import maneuvers as report

    records = [record(law, m.name) if m in RUN else mv.run_maneuver(law, m) for law in LAWS for m in mv.MANEUVERS]
    monkeypatch.setattr(mv, "run_suite", lambda controllers=None, **kw: records)
    text = report.write(tmp_path).read_text(encoding="utf-8")
    assert report.summary_table(records) in text and report.numbers_table(records) in text
    verdicts = text.split("## Verdicts")[1].split("## Numbers")[0]
    row = next(line for line in verdicts.splitlines() if line.startswith("| `lead_brakes_road_limit` |"))
    collided = [
        "no_collision" in MEASURED_FAILURES[law]["lead_brakes_road_limit"]
        if law in MEASURED_FAILURES
        else not record(law, "lead_brakes_road_limit").criteria["no_collision"]
        for law in LAWS
    ]
    assert row.count("**FAIL** no_collision, steady_gap") == sum(collided)
    assert "| `cut_in_15m` | ctg |" in text
    assert f"Left out: {report._listing(mv.skipped_controllers())} —" in text


def test_the_shipped_page_is_what_the_code_writes(tmp_path, monkeypatch):
    # docs/maneuvers.md is written by `cacc-mpc docs maneuvers --out docs`, never by hand
    from pathlib import Path

    from cacc_mpc.reports import maneuvers as report

    records = [record(law, m.name) if m in RUN else mv.run_maneuver(law, m) for law in LAWS for m in mv.MANEUVERS]
    monkeypatch.setattr(mv, "run_suite", lambda controllers=None, **kw: records)
    written = report.write(tmp_path).read_text(encoding="utf-8")
    shipped = Path(__file__).resolve().parent.parent / "docs" / "maneuvers.md"
    assert written == shipped.read_text(encoding="utf-8"), (
        "docs/maneuvers.md is stale: cacc-mpc docs maneuvers --out docs"
    )
