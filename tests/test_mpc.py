"""The MPC: model by hand, limits on every step, solver agreement, fallback, paper results."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cacc_mpc
from cacc_mpc import metrics, scenarios, stability
from cacc_mpc.bench import record_steps
from cacc_mpc.channel import ChannelConfig
from cacc_mpc.controllers import Mode, MPCConfig, SolverStatus
from cacc_mpc.controllers.mpc import controller as mpc_controller
from cacc_mpc.controllers.mpc.config import connected_config, planning_config
from cacc_mpc.controllers.mpc.linear import SampledStringResponse, linear_law
from cacc_mpc.controllers.mpc.model import discrete_model
from cacc_mpc.controllers.mpc.replay import replay
from cacc_mpc.controllers.mpc.solvers import QPOutcome, installed_qpsolvers
from cacc_mpc.errors import ConfigError

G = 9.81


def test_discretisation_by_hand():
    # h = 0.6 s, τ = 0.5 s, T = 0.1 s: e^{−T/τ} = e^{−0.2} = 0.818730753
    a, b, e = discrete_model(0.6, 0.5, 0.1)
    decay = math.exp(-0.2)
    assert a[3, 3] == pytest.approx(decay, abs=1e-12)
    assert b[3] == pytest.approx(1.0 - decay, abs=1e-12)
    # v gains T − τ(1 − e^{−T/τ}) = 0.1 − 0.5·0.181269 = 0.0093654 m/s per m/s² of input
    assert b[2] == pytest.approx(0.1 - 0.5 * (1.0 - decay), abs=1e-12)
    # the predecessor's acceleration: Δv += T·a_p, e += T²/2·a_p
    assert e[1] == pytest.approx(0.1, abs=1e-12)
    assert e[0] == pytest.approx(0.005, abs=1e-12)
    # e from a(t) = a₀e^{−t/τ}: ė = Δv − h a and Δv̇ = −a give −h·τ(1 − e^{−T/τ}) directly
    # plus −τ(T − τ(1 − e^{−T/τ})) through Δv: −0.0543808 − 0.0046827 = −0.0590635 per m/s²
    assert a[0, 3] == pytest.approx(-0.6 * 0.5 * (1.0 - decay) - 0.5 * (0.1 - 0.5 * (1.0 - decay)), abs=1e-12)


def test_config_validation_names_field_and_value():
    with pytest.raises(ConfigError, match="horizon"):
        MPCConfig(horizon=1)
    with pytest.raises(ConfigError, match=r"solver='nope'.*installed.*daqp"):
        MPCConfig(solver="nope")
    with pytest.raises(ConfigError, match="preview_extrapolation"):
        MPCConfig(preview_extrapolation="linear")
    with pytest.raises(ConfigError, match="accel_min_mps2"):
        MPCConfig(accel_min_mps2=1.0)
    with pytest.raises(ConfigError, match="jerk_comfort_mps3"):
        MPCConfig(jerk_comfort_mps3=float("nan"))
    assert cacc_mpc.controllers.controller_config("mpc").time_gap_s == 0.6


def test_limit_and_jerk_laws_by_hand():
    cfg = MPCConfig()
    assert mpc_controller.accel_limits_mps2(cfg, 0.8) == (-5.0, 2.0)
    assert mpc_controller.accel_limits_mps2(cfg, 0.3) == pytest.approx((-0.3 * G, 2.0))
    assert mpc_controller.accel_limits_mps2(cfg, 0.1) == pytest.approx((-0.981, 0.981))
    assert mpc_controller.jerk_limits_mps3(cfg, -5.0, False) == (-2.5, 2.5)
    # comfort jerk scaled with the grip: μ = 0.3 → 2.5·2.943/5 = 1.4715 m/s³ both ways
    assert mpc_controller.jerk_limits_mps3(cfg, -0.3 * G, False) == pytest.approx((-1.4715, 1.4715))
    # emergency: reach the limit within 0.2 s → −5/0.2 = −25, −2.943/0.2 = −14.715 m/s³
    assert mpc_controller.jerk_limits_mps3(cfg, -5.0, True) == (-25.0, 2.5)
    assert mpc_controller.jerk_limits_mps3(cfg, -0.3 * G, True) == pytest.approx((-14.715, 1.4715))
    # μ = 0.04: a_min = −0.3924, comfort 2.5·0.3924/5 = 0.1962, emergency 0.3924/0.2 = 1.962
    assert mpc_controller.jerk_limits_mps3(cfg, -0.04 * G, True)[0] == pytest.approx(-1.962)
    # the emergency limit on a dry road (μ = 0.8): max(−9.81, −7.848) = −7.848 → −39.24 m/s³
    a_e = mpc_controller.emergency_accel_min_mps2(cfg, 0.8)
    assert a_e == pytest.approx(-0.8 * G)
    assert mpc_controller.emergency_accel_min_mps2(cfg, 1.2) == -9.81
    assert mpc_controller.jerk_limits_mps3(cfg, -5.0, True, a_e)[0] == pytest.approx(-39.24)
    # the first iteration's margin (t_r = 0.1 s now): 20 − 0.1·20 − (400 − 225)/10 − 2 = −1.5 m
    assert mpc_controller.braking_margin_m(20.0, 20.0, 15.0, 5.0, cfg) == pytest.approx(-1.5)
    # the stopping margin: R = 30, v = v_p = 20, a = 0, t_d = 0.3, τ = 0.5, b_e = b_p = 8:
    # D = 0.3·20 + 0.5·20 + 400/16 + ½·8·0.25 = 42; 30 − 42 + 400/16 − 2 = 11 m
    margin = mpc_controller.stopping_margin_m(
        30.0, 20.0, 0.0, 20.0, dead_time_s=0.3, lag_s=0.5, decel_mps2=8.0, pred_decel_mps2=8.0, standstill_gap_m=2.0
    )
    assert margin == pytest.approx(11.0)
    # accelerating at 1 m/s²: w = 20 + 0.8 = 20.8, D = 6 + 0.045 + 10.4 + 27.04 + 1 = 44.485
    assert mpc_controller.stopping_distance_m(20.0, 1.0, 0.3, 0.5, 8.0) == pytest.approx(44.485)


def test_first_move_bounds_by_hand():
    """The jerk rows start from the applied command; what does not fit is relaxed least."""
    ts = 0.1
    # fits: nothing moves
    assert mpc_controller.first_move_bounds(0.5, (-5.0, 2.0), (-2.5, 2.5), ts, -7.8) == (0.5, (-5.0, 2.0), 0.0)
    # μ̂ dropped to 0.1 (a_max 0.981) under a command of 2.0: the first move must reach 0.981 at
    # −2.5 m/s³: it starts from 0.981 + 0.25 = 1.231, a relaxation of 0.769/0.1 = 7.69 m/s³
    start, bounds, relax = mpc_controller.first_move_bounds(2.0, (-0.981, 0.981), (-2.5, 2.5), ts, -0.981)
    assert start == pytest.approx(1.231) and bounds == (-0.981, 0.981) and relax == pytest.approx(7.69)
    # an emergency ended at −7.0 with the normal −5 back: the lower bound widens to −6.75 (within
    # the tyre's −7.848), the jerk bound holds
    start, bounds, relax = mpc_controller.first_move_bounds(-7.0, (-5.0, 2.0), (-2.5, 2.5), ts, -7.848)
    assert start == -7.0 and bounds == pytest.approx((-6.75, 2.0)) and relax == 0.0


def _unconstrained_record():
    """A recorded step deep in steady oscillation following, with no constraint active."""
    records = record_steps(scenarios.paper_oscillation(period_s=20.0, controller="mpc", n_vehicles=2, duration_s=160.0))
    return [r for r in records if r.time_s > 150.0 and not r.active()]


def test_unconstrained_solution_is_the_linear_law():
    # car 1 behind the paper's lag-free leader: no credit, the radar-only planning gap with the
    # lag interval's upper end τ_e = 1.2·0.5 s
    cfg = planning_config(MPCConfig(), 0.5)  # the time gap the controller plans on
    assert cfg.time_gap_s == pytest.approx(0.6 + 0.1 + 0.5 * 0.2 * (1 + 2 / 9.81) + 0.1)
    law = linear_law(cfg, 0.5)
    for rec in _unconstrained_record()[:20]:
        expected = law.state_gain @ rec.state + law.previous_cmd_gain * rec.previous_cmd_mps2
        expected += law.preview_gain @ rec.preview_mps2
        assert rec.first_input_mps2 == pytest.approx(expected, abs=1e-9)
    assert law.state_gain[2] == pytest.approx(0.0, abs=1e-12)  # v enters only through e


@pytest.fixture(scope="module")
def braking_records():
    """Recorded solves of both followers in the wet braking (constraints active in many)."""
    return record_steps(scenarios.paper_braking(mu=0.5, controller="mpc", duration_s=165.0))


def test_recorded_steps_have_active_constraints(braking_records):
    active = [r for r in braking_records if r.active()]
    assert len(active) > 100
    # the braking rows keep a plan nearly feasible all through the wet braking: the largest
    # slack any solve needed is centimetres (measured 0.06 m; the first iteration's, 9 m;
    # with the connected rows car 2 at h = 0.6 s: 0.18 m while re-accelerating at 8 m/s; since
    # the credit in force is capped by the newest message's: 0.23 m at 157.3 s, one step, which
    # marks an emergency and eases the command)
    assert max(r.slack_m for r in braking_records) < 0.3


def test_osqp_sparse_form_agrees_on_recorded_steps(braking_records):
    records = [r for r in braking_records if 148.0 <= r.time_s <= 160.0]
    assert sum(r.active() for r in records) > 30
    reference = np.array([r.first_input_mps2 for r in records])
    got = replay(records, MPCConfig(solver="osqp")).first_input_mps2
    # every step solved (measured: 1e-12 m/s² from DAQP where polishing succeeds, all of these)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, reference, atol=1e-4)


_QPSOLVERS = [name for name in installed_qpsolvers() if name not in ("osqp", "daqp")]


@pytest.mark.parametrize("name", _QPSOLVERS)
def test_qpsolvers_backends_agree_on_recorded_steps(braking_records, name):
    records = [r for r in braking_records if 149.0 <= r.time_s <= 153.0]
    assert sum(r.active() for r in records) > 5  # 9 with the connected rows (12 before)
    reference = np.array([r.first_input_mps2 for r in records])
    got = replay(records, MPCConfig(solver=name)).first_input_mps2  # through qpsolvers.solve_problem
    ok = np.isfinite(got)
    assert ok.mean() > 0.95
    # measured with the default seed's channel: within 1e-4 but on one step (car 1 at 152.9 s,
    # DAQP at the grip bound −μg = −4.905 m/s²), where Clarabel stops 1.4e-4 and PIQP 2.2e-4
    # inside the bound (interior-point tolerance)
    np.testing.assert_allclose(got[ok], reference[ok], atol=3e-4)
    assert (np.abs(got[ok] - reference[ok]) > 1e-4).sum() <= 1


def test_casadi_formulation_agrees_on_active_steps(braking_records):
    # car 2 at 155–157 s: braking rows active in DAQP's solution at every step (measured), bounds on some
    vehicle2 = [r for r in braking_records if r.vehicle == 2 and 155.0 <= r.time_s <= 157.0]
    picked = [r for r in vehicle2 if r.active()][:4] + [r for r in vehicle2 if not r.active()][:2]
    assert len(picked) == 6
    got = replay(picked, MPCConfig(backend="casadi")).first_input_mps2
    np.testing.assert_allclose(got, [r.first_input_mps2 for r in picked], atol=1e-4)


def test_osqp_is_set_up_once_per_vehicle_and_run(monkeypatch):
    import osqp

    calls = []
    original = osqp.OSQP.setup

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(osqp.OSQP, "setup", counting)
    records = record_steps(scenarios.paper_braking(mu=0.8, controller=MPCConfig(solver="osqp"), duration_s=20.0))
    # one workspace per follower (the radar-only gap is h by default), however many solves
    workspaces = {(r.vehicle, r.time_gap_s) for r in records}
    assert len(records) == 2 * 201 and {v for v, _ in workspaces} == {1, 2}
    assert len(calls) == len(workspaces)


class _FailingSolver:
    """Fails every solve of every third step (a step that solves again after its plan left
    the linearisation band calls twice with the same state), otherwise delegates."""

    def __init__(self, inner):
        self.inner, self.count, self.state = inner, 0, None

    def solve(self, qp, matrices_changed):
        if qp.step.state is not self.state:
            self.state, self.count = qp.step.state, self.count + 1
        outcome = self.inner.solve(qp, matrices_changed)
        return QPOutcome(None, math.nan, 0) if self.count % 3 == 0 else outcome


def test_injected_solver_failures_fall_back_and_are_counted(monkeypatch):
    original = mpc_controller.make_solver
    monkeypatch.setattr(mpc_controller, "make_solver", lambda *a: _FailingSolver(original(*a)))
    result = cacc_mpc.simulate(scenarios.paper_braking(mu=0.5, controller="mpc"))
    assert not result.collided
    sampled = result.solver_status[1:, ::10]
    fallback_share = (sampled == SolverStatus.FALLBACK).mean()
    assert fallback_share == pytest.approx(1 / 3, abs=0.01)
    # in the braking the fallback reuses the plans made in the emergency: both followers slow
    # about as with the exact solution (measured 2.87 and 3.76 m/s, exact 3.28 and 4.25 m/s);
    # braking to a_min at every failure ratcheted car 2 to a standstill and out of radar range
    assert result.speed_mps[1:, result.time_s > 150.0].min() > 2.0
    assert np.isnan(result["max_slack_m"][1:, ::10][sampled == SolverStatus.FALLBACK]).all()


@pytest.mark.parametrize("mu", [0.8, 0.5])
def test_a_solver_that_always_fails_still_brakes_safely(monkeypatch, mu):
    # no plan is ever made: the unconstrained law, and a_min in an emergency or while the braking
    # margin is < 0
    monkeypatch.setattr(mpc_controller, "make_solver", lambda *a: _AlwaysFail())
    result = cacc_mpc.simulate(scenarios.paper_braking(mu=mu, controller="mpc"))
    assert not result.collided
    assert (result.solver_status[1:, ::10] == SolverStatus.FALLBACK).all()
    _assert_limits(result, mu)


def _assert_limits(r, mu):
    """Every recorded command of every follower within the laws, from the records (no
    clipping): a_max(μ) above; below, a_min(μ) = max(−5, −μg), or a_e(μ) = max(−9.81, −μg) on a
    step flagged an emergency (full braking there commands −9.81 m/s², the tyres' to limit)
    (or the widened bound of a first move after one); jerk within
    ±j_c(μ) = 2.5·|a_min(μ)|/5, downwards −max(j_c(μ), |a_e(μ)|/0.2) in an emergency, plus the
    recorded relaxation of the first move."""
    a_lo, a_hi = max(-5.0, -mu * G), min(2.0, mu * G)
    a_e = max(-9.81, -mu * G)
    j_c = 2.5 * abs(a_lo) / 5.0
    cmd = r.accel_cmd_mps2[1:, ::10]
    kept = np.isfinite(cmd).all(axis=0)  # a run ends at a collision (NaN after it)
    cmd = cmd[:, kept]
    emergency = r["emergency"][1:, ::10][:, kept] == 1.0
    relax = np.nan_to_num(r["jerk_relaxation_mps3"][1:, ::10][:, kept])
    assert cmd.max() <= a_hi + 1e-9
    # full braking in an emergency commands the authority −9.81 m/s², which the tyres limit: as
    # the model sees it, that is a_e(μ); the jerk bounds hold for that command
    assert cmd.min() >= -9.81 - 1e-9
    authority = cmd < a_e - 1e-9
    assert (~authority | emergency).all() and np.all(cmd[authority] == -9.81)
    cmd = np.maximum(cmd, a_e)
    below_normal = cmd < a_lo - 1e-9
    previous = np.concatenate([cmd[:, :1], cmd[:, :-1]], axis=1)
    widened = previous + j_c * 0.1 >= cmd - 1e-9  # the first move after an emergency: at most j_c up
    assert (~below_normal | emergency | widened).all()
    jerk = np.diff(cmd, axis=1) / 0.1
    tol = 1e-4  # m/s³: DAQP's primal tolerance 1e-6 m/s² on a command, over T_s = 0.1 s, with margin
    # upwards: j_c, or the fast release of a brake behind a credited message (its bound recorded)
    up = np.maximum(j_c, np.nan_to_num(r["jerk_max_mps3"][1:, ::10][:, kept][:, 1:])) + relax[:, 1:] + tol
    down = np.where(emergency[:, 1:], max(j_c, abs(a_e) / 0.2), j_c) + relax[:, 1:] + tol
    assert (jerk <= up).all(), jerk.max()
    assert (jerk >= -down).all(), jerk.min()


class _AlwaysFail:
    def solve(self, qp, matrices_changed):
        return QPOutcome(None, math.nan, 0)


@st.composite
def _initial_conditions(draw):
    return {
        "gap_m": draw(st.floats(5.0, 80.0)),
        "speed_mps": draw(st.floats(5.0, 35.0)),
        "lead_speed_mps": draw(st.floats(0.0, 35.0)),
        "mu": draw(st.floats(0.15, 1.0)),
        "latency_s": draw(st.floats(0.005, 0.2)),
    }


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_initial_conditions())
def test_limits_hold_on_every_step(ic):
    from cacc_mpc.leader import ConstantSpeed
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec

    cfg = MPCConfig()
    latency = ChannelConfig(
        latency_mean_s=ic["latency_s"],
        latency_min_s=ic["latency_s"] * 0.5,
        latency_max_s=ic["latency_s"] * 1.5,
        latency_std_s=ic["latency_s"] * 0.1,
    )
    sc = Scenario(
        name="hypothesis",
        leader=LeaderSpec(ConstantSpeed(ic["lead_speed_mps"]), initial_position_m=200.0),
        followers=tuple(VehicleSpec(cfg, ic["gap_m"], ic["speed_mps"], 30.0) for _ in range(2)),
        duration_s=15.0,
        road=RoadFriction(mu=ic["mu"]),
        channel=latency,
    )
    r = cacc_mpc.simulate(sc)
    _assert_limits(r, ic["mu"])


@pytest.mark.parametrize("mu", [0.8, 0.5])
def test_paper_braking_every_follower_safe_within_limits(mu):
    r = cacc_mpc.simulate(scenarios.paper_braking(mu=mu, controller="mpc"))
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 2.0  # every follower stays beyond d_min
    _assert_limits(r, mu)
    # every sample instant solved: by the unconstrained check (0 iterations) or by DAQP
    assert (r.solver_status[1:, ::10] == SolverStatus.OPTIMAL).mean() > 0.9
    assert 0.0 < (r.iterations[1:, ::10] > 0).mean() < 0.9
    assert np.isfinite(r["qp_update_time_s"][1:, ::10]).mean() > 0.9


@pytest.fixture(scope="module", params=[40.0, 20.0])
def oscillation(request):
    return request.param, cacc_mpc.simulate(scenarios.paper_oscillation(period_s=request.param, controller="mpc"))


def test_oscillation_string_stable_and_below_the_papers_cacc(oscillation):
    period, r = oscillation
    for norm in ("l2", "linf"):
        gains = metrics.string_gain(r, norm=norm, window_s=(130.0, 300.0))
        assert gains.max() <= 1.0, (norm, gains)
    rms_last = metrics.summarize(r, window_s=(130.0, 210.0))["rms_accel_mps2"].iloc[-1]
    paper_cacc = {40.0: 0.101, 20.0: 0.170}[period]
    assert rms_last < paper_cacc
    assert (r.mode[1:, 13000:] == Mode.MPC).all()


def _amplitude(signal, time_s, omega):
    return complex(2.0 * np.mean(signal * np.exp(-1j * omega * time_s)))


@pytest.mark.parametrize("period_s", [20.0, 8.0])
def test_sampled_string_response_matches_the_harness(period_s):
    # Leader → first follower, which hears the leader's acceleration 0.1 s late: broadcasts in
    # phase with the 10 Hz controller, 20 ms latency, so each sample uses last period's message.
    channel = ChannelConfig(random_phase=False, latency_std_s=0.0, loss_model="none")
    sc = scenarios.paper_oscillation(
        period_s=period_s, controller="mpc", n_vehicles=2, duration_s=130.0 + 12 * period_s, channel=channel
    )
    r = cacc_mpc.simulate(sc)
    omega = 2 * np.pi / period_s
    keep = r.time_s >= 130.0 + 5 * period_s
    t = r.time_s[keep][:-1]
    measured = abs(_amplitude(r.accel_mps2[1, keep][:-1], t, omega)) / abs(
        _amplitude(r.accel_mps2[0, keep][:-1], t, omega)
    )
    analytic = abs(SampledStringResponse(planning_config(MPCConfig(), 0.5), 0.5, 0.1).frequency_response(omega))
    assert measured == pytest.approx(analytic, rel=0.01)
    # the config's own Γ analyses the connected gap (h = 0.6 s), the one it plans on behind a
    # predecessor declaring its lag (car 1 here follows the lag-free leader: the radar-only gap)
    connected = abs(SampledStringResponse(connected_config(MPCConfig(), 0.5), 0.5, 0.1).frequency_response(omega))
    assert abs(MPCConfig().string_transfer_function(0.5, 0.1).frequency_response(omega)) == pytest.approx(connected)


def test_stability_module_knows_the_mpc():
    peak = stability.peak_string_gain("mpc", lag_s=0.5, delay_s=0.1)
    assert peak <= 1.0 + stability.PEAK_TOLERANCE
    # the law itself, on the time gap it is given (keep_safe_gap=False: no planning gap)
    bare = MPCConfig(keep_safe_gap=False)
    h_min = stability.min_stable_time_gap(bare, lag_s=0.5, delay_s=0.1, time_gap_bounds_s=(0.05, 3.0))
    assert h_min <= 0.6
    # and a large V2V delay needs a larger gap
    assert stability.min_stable_time_gap(bare, lag_s=0.5, delay_s=0.4, time_gap_bounds_s=(0.05, 3.0)) > h_min


def test_two_predecessor_preview_is_the_samplewise_minimum():
    from cacc_mpc.channel import V2VMessage
    from cacc_mpc.controllers.base import ControllerContext, Observation

    cfg = MPCConfig(use_leading_vehicle=True, preview_extrapolation="hold")
    controller = cfg.build(ControllerContext(2, 4.1, 0.5, 0.01))
    obs = Observation(time_s=10.0, speed_mps=20.0, range_m=14.0, range_rate_mps=0.0)
    obs.preceding_msg = V2VMessage(1, 9.95, 30.0, 20.0, -0.5, -0.5, 4.1)
    obs.leading_msg = V2VMessage(0, 9.95, 50.0, 20.0, -4.0, -4.0, 4.1)
    preview, connected, age = controller._preview(obs)
    assert connected and age == pytest.approx(0.05)
    # the leader's −4 m/s² reaches the predecessor τ/T = 5 samples later; before, its own −0.5
    np.testing.assert_allclose(preview[:5], -0.5)
    assert preview[5] == pytest.approx(-4.0)
    # without the option the leading car is ignored
    plain = MPCConfig(preview_extrapolation="hold").build(ControllerContext(2, 4.1, 0.5, 0.01))
    np.testing.assert_allclose(plain._preview(obs)[0][:10], -0.5)


def test_without_v2v_the_mpc_degrades_to_the_larger_gap():
    off = ChannelConfig(enabled=False)
    cfg = MPCConfig(degraded_time_gap_s=1.1)
    r = cacc_mpc.simulate(scenarios.paper_braking(mu=0.5, controller=cfg, channel=off))
    assert not r.collided
    following = r.mode[1:, :14000] == Mode.SPACING_DEGRADED
    assert following.any() and not (r.mode[1:] == Mode.MPC).any()
    # steady following before the braking at the radar-only gap d_q + 1.1 s·v, d_q at μ = 0.5:
    # 2 + ½·4.905·0.25 + 4/9.81 + 0.5 = 3.52 m (25 m/s → 31.02 m)
    d_q = 2.0 + 0.5 * 0.5 * G * 0.25 + 4.0 / (2 * 0.5 * G) + 0.5
    assert r.gap_m[2, 14900] == pytest.approx(d_q + 1.1 * r.speed_mps[2, 14900], abs=0.5)
    assert np.nanmin(r.gap_m[1:]) > 2.0


@pytest.mark.parametrize("mu", [0.8, 0.5])
def test_radar_dropouts_are_bridged_not_speed_control(mu):
    from cacc_mpc.sensors import RadarConfig

    radar = RadarConfig(dropout_probability=0.3)
    r = cacc_mpc.simulate(scenarios.paper_braking(mu=mu, controller="mpc", radar=radar))
    assert not r.collided
    sampled = r.mode[1:, 14000:16000:10]
    # a 30 % dropout never hands a following car to the speed controller; held samples say so
    assert not (sampled == Mode.SPEED).any()
    assert (sampled == Mode.SPACING_DEGRADED).mean() == pytest.approx(0.3, abs=0.05)


def test_approach_to_a_stopped_car_from_30_mps():
    from cacc_mpc.leader import ConstantSpeed
    from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec

    # 30 m/s towards a stopped car 130 m ahead: 90 m braking at 5 m/s² plus the lag's 15 m
    sc = Scenario(
        name="stopped_target",
        leader=LeaderSpec(ConstantSpeed(0.0), initial_position_m=200.0),
        followers=(VehicleSpec(MPCConfig(), 130.0, 30.0, 30.0),),
        duration_s=20.0,
    )
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    # it stops and then creeps up to its planning standstill gap d_q, never closer than
    # d_min = 2 m; its braking rows take the top of the lag interval, τ_e = 1.2·0.5 = 0.6 s
    # (μ = 0.8: d_q = 2 + ½·7.85·0.36 + 4/15.7 + 0.5 = 4.17 m)
    assert np.nanmin(r.gap_m[1]) > 2.0
    assert r.speed_mps[1, -1] < 0.1 and r.gap_m[1, -1] == pytest.approx(_steady_gap_m(0.0, lag_s=0.6), abs=0.5)


def test_braking_at_the_grip_limit_at_mu_0p4():
    # the paper's −4.5 m/s² exceeds 0.4 g = 3.92 m/s²: the road cannot carry it (rejected);
    # with the leader braking at its tyre limit the MPC cars, equally limited, stop behind it
    with pytest.raises(ConfigError, match=r"\|a\| = 4.5 m/s² at t = 150.00 s, beyond the tyre limit"):
        scenarios.paper_braking(mu=0.4, controller="mpc")
    r = cacc_mpc.simulate(scenarios.paper_braking(mu=0.4, controller="mpc", leader_decel_mps2=0.4 * G))
    assert not r.collided


def test_casadi_conic_plugin_solves(braking_records):
    picked = [r for r in braking_records if r.vehicle == 2 and 156.25 <= r.time_s <= 157.0][:5]  # braking rows active
    got = replay(picked, MPCConfig(backend="casadi", casadi_solver="qpoases")).first_input_mps2
    np.testing.assert_allclose(got, [r.first_input_mps2 for r in picked], atol=1e-6)


def test_emergency_preview_holds_a_braking_predecessor_until_it_stops():
    # decaying preview −2·e^{−t/3 s}; in an emergency the −2 m/s² is held: from 1 m/s at
    # 0.1 s steps the predecessor stops after 5 steps (1 − 5·0.2 = 0), then a_p = 0
    preview = -2.0 * np.exp(-0.1 * np.arange(10) / 3.0)
    held = mpc_controller.emergency_preview(preview, 1.0, 0.1)
    np.testing.assert_allclose(held, [-2.0] * 5 + [0.0] * 5, atol=1e-12)
    # a predecessor that is not braking keeps its preview; a harder later braking is kept
    rising = np.array([0.5, 0.2, -0.1])
    assert mpc_controller.emergency_preview(rising, 10.0, 0.1) is rising
    later = np.array([-1.0, -3.0, -0.5])
    np.testing.assert_allclose(mpc_controller.emergency_preview(later, 10.0, 0.1), [-1.0, -3.0, -1.0])


def test_under_bursty_loss_an_old_plan_keeps_the_string_stable():
    # Gilbert–Elliott bursts (20 ms, 10 % loss, mean burst 2 messages), T = 40 s, h = 0.6 s:
    # with the plan dropped at 0.5 s the followers fall to the radar-only preview and back
    # (L∞ gain 1.106, seed 0); with plans used up to 2 s every gain stays ≤ 1 (0.993). The
    # 2 s were chosen at h = 1.0 s, 30 % loss; this is another point.
    from cacc_mpc.reports.mpc import study_channel

    channel = study_channel(0.02, 0.1, "gilbert_elliott")

    def worst_linf(config):
        r = cacc_mpc.simulate(scenarios.paper_oscillation(period_s=40.0, controller=config, channel=channel))
        return float(np.max(metrics.string_gain(r, norm="linf", window_s=(130.0, 300.0))))

    # at the connected gap (h = 0.6 s effective, the second iteration kept 0.82 s): 1.0014
    # (measured, car 5; a switch to the radar-only QP at every message older than 0.5 s: 1.286)
    assert worst_linf(MPCConfig()) <= 1.005
    assert worst_linf(MPCConfig(preview_max_age_s=0.5)) > 1.05


def test_preview_max_age_is_at_least_the_message_age_limit():
    with pytest.raises(ConfigError, match=r"preview_max_age_s.*0\.3"):
        MPCConfig(preview_max_age_s=0.3)
    assert MPCConfig(preview_max_age_s=0.5).preview_max_age_s == 0.5


def _closing_observation(time_s, message_age_s, with_plan, range_rate_mps):
    from cacc_mpc.channel import Plan, V2VMessage
    from cacc_mpc.controllers import Observation

    # 25 m/s at 24.25 m, closing: the stopping margin now is negative (an emergency); the
    # predecessor's newest message, message_age_s old, plans to cruise at 23.5 m/s
    sent = time_s - message_age_s
    plan = Plan(sent, 0.1, (0.0,) * 51) if with_plan else None
    msg = V2VMessage(0, sent, 1000.0, 23.5, 0.0, 0.0, 4.1, plan)
    return Observation(
        time_s=time_s,
        position_m=1000.0 + 23.5 * message_age_s - 4.1 - 24.25,
        speed_mps=25.0,
        range_m=24.25,
        range_rate_mps=range_rate_mps,
        target_id=0,
        preceding_msg=msg,
        mu_estimate=0.8,
        set_speed_mps=30.0,
    )


def _two_reading_accel_mps2(speed_change_mps):
    """The radar's Kalman filter after two readings of v + Ṙ a sample apart (an ideal radar:
    the floor σ = 0.03 m/s; q = 3 m²/s⁵, σ_a0 = 5 m/s², T = 0.1 s): â = P_va/(P_vv + σ²)·Δ
    with P_vv = σ² + T² σ_a0² + q T³/3, P_va = T σ_a0² + q T²/2; its σ_a ≈ 0.53 m/s², so a
    braking of a few m/s² is sure at 2σ (the controller acts on â itself)."""
    sigma, q, s0, t = 0.03, 3.0, 5.0, 0.1
    p_vv, p_va = sigma**2 + t * t * s0**2 + q * t**3 / 3.0, t * s0**2 + q * t * t / 2.0
    return p_va / (p_vv + sigma**2) * speed_change_mps


def test_an_old_message_feeds_the_preview_but_in_an_emergency_the_radar_decides():
    # a message is used up to preview_max_age_s = 2 s, trusted up to max_message_age_s =
    # 0.5 s (Mode.MPC); between the two the link is degraded (Mode.SPACING_DEGRADED) and in an
    # emergency the preview is the deceleration the radar measures, held until the stop:
    # Ṙ −1.5 then −1.8 m/s at 25 m/s, Δ(v + Ṙ) = −0.3 m/s in 0.1 s: the radar's filter
    # reads â = −2.985 m/s² (−3 m/s² is the difference quotient), as with no message
    def two_steps(age, with_plan):
        ctrl = MPCConfig().build(mpc_controller.ControllerContext(1, 4.1, 0.5, 0.01))
        return [
            ctrl.step(_closing_observation(10.0 + 0.1 * k, age, with_plan, rdot)) for k, rdot in enumerate((-1.5, -1.8))
        ]

    fresh, old, old_no_plan, gone = (
        two_steps(0.1, True),
        two_steps(1.0, True),
        two_steps(1.0, False),
        two_steps(2.5, True),
    )
    emergency = MPCConfig.diagnostic_signals.index("emergency")
    assert all(c.diagnostics[emergency] == 1.0 for c in fresh + old + old_no_plan + gone)  # every step an emergency
    assert [c.mode for c in fresh] == [Mode.MPC] * 2
    assert [c.mode for c in old + old_no_plan + gone] == [Mode.SPACING_DEGRADED] * 6
    assert fresh[1].diagnostics[2] == 0.0  # a trusted plan: the predecessor cruises
    assert old[1].diagnostics[2] == pytest.approx(_two_reading_accel_mps2(-0.3), abs=1e-9)  # the radar's
    assert old[0].diagnostics[2] == 0.0  # no earlier radar sample: not braking
    assert math.isnan(gone[1].diagnostics[2])  # no message at all
    for cmds in (old, old_no_plan):  # an old message in an emergency acts as none does
        assert [c.accel_mps2 for c in cmds] == pytest.approx([c.accel_mps2 for c in gone], abs=1e-12)


def _brief_braking(controllers, **fields):
    # steady following at 130 km/h on a dry road (μ = 1.0); at 60 s the leader brakes at
    # −3 m/s² for one second and drives on at 33.1 m/s
    import dataclasses

    from cacc_mpc.leader import PiecewiseSpeed, SpeedChange

    v0 = 130.0 / 3.6
    built = [
        scenarios.braking_to_standstill(c, mu=1.0, initial_speed_kmh=130.0, n_vehicles=3, **fields) for c in controllers
    ]
    followers = tuple(sc.followers[i] for i, sc in enumerate(built))
    leader = dataclasses.replace(built[0].leader, profile=PiecewiseSpeed(v0, (SpeedChange(60.0, v0 - 3.0, 3.0),)))
    return dataclasses.replace(built[0], leader=leader, followers=followers, duration_s=90.0)


def test_a_brief_braking_without_v2v_is_answered_by_a_brief_braking():
    # radar only, every car an MPC: each keeps above 30 m/s, within about 3 m/s of the
    # leader's lowest speed (31.7 m/s with V2V). With the worst case −μ̂ g as the emergency
    # preview (an earlier version) the first follower braked to 15.8 m/s
    r = cacc_mpc.simulate(_brief_braking(["mpc", "mpc"], channel=ChannelConfig(enabled=False)))
    assert not r.collided
    assert np.nanmin(r.speed_mps[1:]) > 30.0
    assert np.nanmin(r.accel_cmd_mps2[1:]) > -5.0  # no emergency authority needed


@pytest.mark.parametrize("leader_lag_s", [None, 0.5], ids=["lag_free_leader", "car_leader"])
def test_a_lost_message_during_a_brief_braking_does_not_reach_the_car_behind(leader_lag_s):
    # the leader's messages are lost from 60.3 s: its last message (braking at −3 m/s²,
    # extrapolated) ages past 0.5 s while the radar sees the gap open. An earlier version
    # flagged the emergency from the old message, braked at −9.81 m/s² to 12.2 m/s, and the
    # ACC at h = 0.8 s behind it hit it. Behind the lag-free leader (no credit) the MPC
    # brakes no harder than without the fault; behind the car leader car 1 holds a credit
    # for the leader's lag, and losing it while the leader brakes costs braking (measured
    # −4.35 m/s² against −4.00 without the fault), never the emergency authority
    from cacc_mpc.controllers import controller_config
    from cacc_mpc.faults import V2VOutage

    acc = controller_config("acc", time_gap_s=0.8)
    outage = (V2VOutage(sender=0, start_s=60.3, end_s=500.0),)
    lost = cacc_mpc.simulate(_brief_braking(["mpc", acc], faults=outage, leader_lag_s=leader_lag_s))
    clean = cacc_mpc.simulate(_brief_braking(["mpc", acc], leader_lag_s=leader_lag_s))
    assert not lost.collided and not clean.collided
    if leader_lag_s is None:
        assert np.nanmin(lost.accel_cmd_mps2[1]) >= np.nanmin(clean.accel_cmd_mps2[1]) - 0.1
    else:
        assert np.nanmin(lost.accel_cmd_mps2[1]) > -5.0  # not the emergency authority's −9.81
    assert np.nanmin(lost.gap_m[2]) > 0.9 * np.nanmin(clean.gap_m[2])


def test_the_radar_deceleration_ignores_a_new_target_and_stops_at_the_grip_limit():
    # an old message (1 s) in an emergency: the preview is the radar filter's â (−2.985 m/s²
    # for Δ(v + Ṙ) = −0.3 m/s in a sample); a new target (a cut-in) is a jump of v + Ṙ, not a
    # braking (0); a jump of −2 m/s in a sample of the same target reads â = −19.9 m/s², beyond
    # what a tyre gives: held at the ego's own authority, −9.81 m/s² (a braking measured beyond
    # −μ̂ g = −7.848 says the grip is better than μ̂; beyond 1 g it is a misreading)
    import dataclasses

    def second_preview(rdot, target):
        ctrl = MPCConfig().build(mpc_controller.ControllerContext(1, 4.1, 0.5, 0.01))
        ctrl.step(_closing_observation(10.0, 1.0, True, -1.5))
        obs = dataclasses.replace(_closing_observation(10.1, 1.0, True, rdot), target_id=target)
        return ctrl.step(obs).diagnostics[2]

    assert second_preview(-1.8, 0) == pytest.approx(_two_reading_accel_mps2(-0.3), abs=1e-9)
    assert second_preview(-1.8, 1) == 0.0
    assert second_preview(-3.5, 0) == -9.81


@pytest.mark.parametrize("leader_lag_s", [None, 0.5], ids=["lag_free_leader", "car_leader"])
@pytest.mark.parametrize(
    "radar",
    [{"dropout_probability": 0.3}, {"range_rate_noise_std_mps": 0.3, "range_noise_std_m": 0.1}],
    ids=["dropouts_30pct", "noise_0.3mps"],
)
def test_a_lost_message_and_a_poor_radar_still_stop_behind_the_leader(radar, leader_lag_s):
    # the leader brakes at μg = 2.94 m/s² from 130 km/h to a standstill on μ = 0.3 and its
    # messages are lost from 60.2 s: the radar decides, one sample in three missing or with
    # 0.3 m/s of range-rate noise. The braking it measured is held through the emergency
    # (a reading of the last sample alone collided in both, at 1.2 and 1.4 m/s). Behind the
    # lag-free leader car 1 keeps its radar-only gap and stays above d_min. Behind the car
    # leader it drives at the gap its credit for the leader's lag allows (23.7 m instead of
    # 37.7 m); the outage at the start of a stop on the grip limit, where neither car can
    # brake harder than the other, leaves it exposed: below d_min at this phase (measured 1.24
    # and 1.40 m; 3.21 and 3.13 m without the outage, 3.01 m with an ideal radar), a collision
    # at others (the test below; docs/mpc_connected.md measures the phases)
    from cacc_mpc.faults import V2VOutage
    from cacc_mpc.sensors import RadarConfig

    sc = scenarios.braking_to_standstill(
        "mpc",
        mu=0.3,
        decel_fraction=1.0,
        initial_speed_kmh=130.0,
        n_vehicles=4,
        seed=1,
        radar=RadarConfig(**radar),
        faults=(V2VOutage(sender=0, start_s=60.2, end_s=300.0),),
        leader_lag_s=leader_lag_s,
    )
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    if leader_lag_s is None:
        assert np.nanmin(r.gap_m[1:]) > 2.0  # d_min
    else:
        assert np.nanmin(r.gap_m[2:]) > 2.0  # the cars whose messages keep coming


@pytest.mark.xfail(
    strict=True,
    reason="the credit's exposure: the leader's messages lost as its stop at the grip limit starts, a poor "
    "radar (σ_Ṙ 0.3 m/s) is too late to make up the credit's gap (docs/mpc_connected.md)",
)
def test_an_outage_as_the_stop_starts_with_a_poor_radar_at_the_grip_limit_behind_the_car_leader():
    # behind the car leader car 1 holds the credited gap (23.7 m at 130 km/h); the outage
    # starts with the leader's braking at μg = 2.94 m/s² on μ = 0.3. Measured: car 1 hits the
    # leader (seeds 1–3; behind the lag-free leader it keeps its radar-only gap, 3.39 m)
    from cacc_mpc.faults import V2VOutage
    from cacc_mpc.sensors import RadarConfig

    sc = scenarios.braking_to_standstill(
        "mpc", mu=0.3, decel_fraction=1.0, initial_speed_kmh=130.0, n_vehicles=2, seed=1,
        radar=RadarConfig(range_rate_noise_std_mps=0.3, range_noise_std_m=0.1),
        faults=(V2VOutage(sender=0, start_s=60.0, end_s=300.0),),
    )  # fmt: skip
    assert not cacc_mpc.simulate(sc).collided


def test_radar_emergency_preview_holds_the_measured_deceleration_until_the_stop():
    # from 1 m/s at −3 m/s², 0.1 s steps: 0.7, 0.4, 0.1 m/s, then the last 0.1 m/s in one step
    got = mpc_controller.radar_emergency_preview(6, 1.0, -3.0, 0.1)
    np.testing.assert_allclose(got, [-3.0, -3.0, -3.0, -1.0, 0.0, 0.0], atol=1e-12)
    # a predecessor that is not braking (a slower car cut in) keeps its speed
    np.testing.assert_array_equal(mpc_controller.radar_emergency_preview(3, 10.0, 0.4, 0.1), np.zeros(3))


@pytest.mark.parametrize("speed_kmh", [90.0, 130.0])
def test_radar_only_stop_at_the_road_limit_keeps_every_car_apart(speed_kmh):
    # V2V off, the leader brakes at μg = 2.94 m/s² to a standstill on μ = 0.3: with the
    # constant-speed preview in an emergency, car 1 braked at −2.05 m/s² for the first
    # 0.4 s and hit the leader from 130 km/h (gap −0.01 m at 72.8 s); with the rows' worst
    # case it brakes at the road's limit within 0.3 s of the leader
    sc = scenarios.braking_to_standstill(
        "mpc",
        mu=0.3,
        decel_fraction=1.0,
        initial_speed_kmh=speed_kmh,
        channel=ChannelConfig(enabled=False),
        leader_lag_s=None,  # a lag-free leader: its braking steps to μg, the radar's hardest case
    )
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 1.5  # d_min 2 m less the radar's share of the lag
    start = int(np.argmax(r.accel_mps2[0] < -0.5))
    within = slice(start, start + 40)  # 0.4 s at 100 Hz (0.3 s at the second iteration's smaller gap)
    assert r.accel_cmd_mps2[1, within].min() < -0.95 * 0.3 * G  # at the road's limit, −2.94 m/s²
    assert (r.mode[1:, np.isfinite(r.speed_mps[1])] == int(Mode.SPACING_DEGRADED)).mean() > 0.9


@pytest.mark.parametrize("v2v", [True, False])
def test_radar_hold_ends_after_half_a_second_then_no_acceleration(v2v):
    # car 1's radar is blind from 20 s to 22 s in steady following behind a constant-speed
    # leader: held estimate (SPACING_DEGRADED) until 20.5 s; then, with V2V, the leader's
    # messages keep the track (still SPACING_DEGRADED) to brake for only; without V2V the
    # target is lost: speed control under the 0 m/s² ceiling (it would ask
    # 0.3·(27.8 − 22.2) = 1.7 m/s² otherwise). Never a positive command in either case.
    from cacc_mpc.faults import RadarDropout

    sc = scenarios.paper_oscillation(controller="mpc", n_vehicles=2, duration_s=30.0)
    if not v2v:
        sc = sc.replace(channel=ChannelConfig(enabled=False))
    r = cacc_mpc.simulate(sc.replace(faults=(RadarDropout(1, 20.0, 22.0),)))
    t = r.time_s
    held = (t >= 20.0) & (t < 20.5)
    lost = (t >= 20.6) & (t < 22.0)
    assert (r.mode[1, held] == Mode.SPACING_DEGRADED).all()
    assert (r.mode[1, lost] == (Mode.SPACING_DEGRADED if v2v else Mode.SPEED)).all()
    assert r.accel_cmd_mps2[1, lost].max() <= 1e-9
    back = (t > 22.2) & (t < 30.0)  # radar back: the MPC again (radar-only: degraded)
    assert (r.mode[1, back] == (Mode.MPC if v2v else Mode.SPACING_DEGRADED)).all()


# --------------------------------------------------------------------------- a safe fallback


def _steady_gap_m(speed_mps, mu=0.8, lag_s=0.5):
    """The MPC's planning gap by hand: d_q + h_q v with b_e = μg (μ ≤ 1),
    d_q = 2 + ½ b_e τ² + β²/(2 b_e) + 0.5 m, h_q = τ + 0.1 + ½·0.2·(1 + 2/9.81) + 0.1 s."""
    b = min(mu * G, 9.81)
    d_q = 2.0 + 0.5 * b * lag_s**2 + 2.0**2 / (2 * b) + 0.5
    return d_q + (lag_s + 0.1 + 0.1 * (1 + 2 / 9.81) + 0.1) * speed_mps


def _mpc_observation(time_s, msg_accel_mps2, speed_mps=25.0):
    from cacc_mpc.channel import V2VMessage
    from cacc_mpc.controllers import Observation

    # steady following at the MPC's planning gap (25 m/s, μ̂ = 0.8: 24.25 m), the predecessor's
    # fresh message says it brakes at msg_accel_mps2 (no plan)
    gap = _steady_gap_m(speed_mps)
    msg = V2VMessage(0, time_s - 0.02, 1000.0, speed_mps, msg_accel_mps2, msg_accel_mps2, 4.1)
    return Observation(
        time_s=time_s,
        position_m=1000.0 - 4.1 - gap,
        speed_mps=speed_mps,
        range_m=gap,
        range_rate_mps=0.0,
        target_id=0,
        preceding_msg=msg,
        mu_estimate=0.8,
        set_speed_mps=30.0,
    )


def _fault_step(ctrl, time_s, msg_accel_mps2, solver_fault):
    """One step of ``ctrl`` on :func:`_mpc_observation`, its solver failing when ``solver_fault``
    (as the loop tells it of a :class:`cacc_mpc.faults.SolverFault`)."""
    ctrl.inject_solver_fault(solver_fault)
    return ctrl.step(_mpc_observation(time_s, msg_accel_mps2))


def test_fallback_in_an_emergency_brakes_to_the_grip_limit_at_the_jerk_bound():
    # a plan made while the predecessor cruised (≈ 0 m/s² over the horizon), then the
    # predecessor brakes at 4.5 m/s² (beyond the 2 m/s² emergency threshold) and the solver
    # fails: not the stale plan but u = max(a_e, u_prev + j_min T_s) with the emergency limit
    # a_e = max(−9.81, −0.8 g) = −7.848 and jerk −|a_e|/t_rise = −39.24 m/s³: −3.924, then −7.848
    # (the second iteration's rows and gap: the observation is at its planning gap)
    ctrl = MPCConfig(model_lag_max_s=0.5, v2v_credit=False).build(mpc_controller.ControllerContext(1, 4.1, 0.5, 0.01))
    cruising = _fault_step(ctrl, 10.0, 0.0, False)
    assert cruising.status == SolverStatus.OPTIMAL and abs(cruising.accel_mps2) < 1e-6
    first = _fault_step(ctrl, 10.1, -4.5, True)
    second = _fault_step(ctrl, 10.2, -4.5, True)
    assert first.status == second.status == SolverStatus.FALLBACK
    assert first.accel_mps2 == pytest.approx(cruising.accel_mps2 - 3.924, abs=1e-9)
    # −7.848 is full braking as the model sees it: the command is the authority, the tyres limit it
    assert second.accel_mps2 == -9.81
    assert first.plan is not None and min(first.plan.accel_mps2) < -4.0  # the plan says it brakes
    assert math.isnan(ctrl.last_slack_m) and ctrl.last_inputs is None


def test_fallback_in_an_emergency_reuses_a_plan_made_in_the_emergency():
    # the solve at 10.1 s already knew the braking ahead (an emergency plan): the failed solve
    # at 10.2 s applies that plan shifted by one sample, not a_min
    ctrl = MPCConfig().build(mpc_controller.ControllerContext(1, 4.1, 0.5, 0.01))
    _fault_step(ctrl, 10.0, 0.0, False)
    braking = _fault_step(ctrl, 10.1, -4.5, False)
    assert braking.status == SolverStatus.OPTIMAL and ctrl._plan_in_emergency
    plan = ctrl._plan_inputs.copy()
    cmd = _fault_step(ctrl, 10.2, -4.5, True)
    assert cmd.status == SolverStatus.FALLBACK
    assert cmd.accel_mps2 == pytest.approx(float(plan[1]), abs=1e-12) and cmd.accel_mps2 > -0.8 * G


def test_fallback_outside_an_emergency_keeps_the_shifted_plan():
    # the predecessor keeps cruising: the failed solve uses the last plan shifted by a sample
    ctrl = MPCConfig().build(mpc_controller.ControllerContext(1, 4.1, 0.5, 0.01))
    _fault_step(ctrl, 10.0, 0.0, False)
    plan = ctrl._plan_inputs.copy()
    cmd = _fault_step(ctrl, 10.1, 0.0, True)
    assert cmd.status == SolverStatus.FALLBACK
    assert cmd.accel_mps2 == pytest.approx(float(plan[1]), abs=1e-12)


@pytest.mark.parametrize("vehicle", [1, 2])
@pytest.mark.parametrize("mu", [0.2, 0.3, 0.5, 0.8])
def test_a_solver_failing_through_the_whole_braking_does_not_collide(mu, vehicle):
    # every solve of one follower fails from the leader's braking at 150 s on (full braking
    # at μ ≤ 0.45, the paper's 4.5 m/s² above). Before the fix the first follower drove 1 s
    # on the plan made while the leader cruised and collided at every μ (153.4–156.5 s); the
    # second kept 2.5, 2.0, 0.4, 0.9 m. The smallest gap of either car to 175 s stays above
    # 4 m with either car failing.
    from cacc_mpc.faults import SolverFault

    sc = scenarios.paper_braking(
        mu=mu,
        controller="mpc",
        leader_decel_mps2=min(4.5, mu * G),
        duration_s=175.0,
        faults=(SolverFault(vehicle, 150.0, 175.0),),
    )
    result = cacc_mpc.simulate(sc)
    assert not result.collided, result.collisions
    assert np.nanmin(result.gap_m[1:]) > 2.0  # d_min (4 m at the second iteration's 0.82 s; 2.36 at 0.6 s)
    failing = (result.time_s >= 150.0) & (result.time_s < 175.0)
    assert (result.solver_status[vehicle, failing] == SolverStatus.FALLBACK).all()
    _assert_limits(result, mu)
    assert np.nanmax(np.abs(result.accel_mps2[1:])) <= mu * G + 1e-9
    # the fallback releases the brake when the predecessor stops braking and follows again.
    # It brakes harder than the exact solution, to the emergency limit max(−9.81, −μg): at
    # μ = 0.8 a failing car stood still for 3.6 s (car 1) and 4.6 s (car 2), measured; at
    # 175 s it is still catching up (car 2 at μ = 0.2: 9.6 m/s behind the leader's 8.3)
    standing_s = np.count_nonzero(result.speed_mps[vehicle, failing] < 0.1) * result.step_s
    assert standing_s < 5.0
    assert result.speed_mps[vehicle, -1] > 30 / 3.6 - 1.5  # driving again (catching up: 11.1 m/s at μ = 0.8)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.2, 0.3])
def test_osqp_fallbacks_do_not_collide(mu):
    # the leader brakes at μg on a slippery road. The first iteration's OSQP stopped at its
    # iteration limit on some steps of car 1 and those fallbacks collided at 156.2 and 154.4 s.
    # Measured now: OSQP falls back on a few steps at μ = 0.2 (up to 47 of 50 braking rows
    # active at once) and on none at μ = 0.3; no collision, the smallest gap 11.4 m at μ = 0.2
    result = cacc_mpc.simulate(
        scenarios.paper_braking(mu=mu, controller=MPCConfig(solver="osqp"), leader_decel_mps2=mu * G)
    )
    assert not result.collided, result.collisions
    assert np.nanmin(result.gap_m[1:]) > 4.5


def test_numpy_scalars_are_accepted_and_stored_as_python_numbers():
    # np.int64(50) used to be rejected as "not an integer"; now it is 50, and the config
    # equals and hashes like the one built from Python numbers
    cfg = MPCConfig(horizon=np.int64(50), time_gap_s=np.float32(0.75), use_leading_vehicle=np.bool_(True))
    plain = MPCConfig(horizon=50, time_gap_s=0.75, use_leading_vehicle=True)
    assert cfg == plain and hash(cfg) == hash(plain) and repr(cfg) == repr(plain)
    assert type(cfg.horizon) is int and type(cfg.time_gap_s) is float and type(cfg.use_leading_vehicle) is bool
    for bad in (True, np.bool_(True), 50.0, np.float64(50.0)):
        with pytest.raises(TypeError, match=r"MPCConfig\.horizon must be an integer"):
            MPCConfig(horizon=bad)


# --------------------------------------------------------------------------- the step's data, the unconstrained check


def _step(qp, state, preview, u_prev=0.3, accel=(-4.0, 2.0), jerk=(-2.5, 2.5), v_bar=None, decel=4.0):
    from cacc_mpc.controllers.mpc.condensed import StepData

    return StepData(np.asarray(state, dtype=float), np.asarray(preview, dtype=float), u_prev, accel, jerk,
                    state[2] if v_bar is None else v_bar, decel)  # fmt: skip


def test_vectors_from_the_step_data_are_the_definitions():
    # f, the jerk bounds and the soft rows' lower bounds of one step, written out from the
    # model (free response X₀ = Φ x + Ψ d at U = 0) against the QP's one affine map
    from cacc_mpc.controllers.mpc.config import build_qp

    cfg = MPCConfig(horizon=10, terminal_cost="diagonal", keep_safe_gap=False, model_lag_max_s=0.5)
    qp = build_qp(cfg, 0.5)
    n, ts, h = 10, 0.1, 0.6
    preview = -1.0 * np.exp(-0.1 * np.arange(n))
    step = _step(qp, [1.5, -2.0, 20.0, -0.5], preview)
    assert qp.update(step) is True  # the first step builds the braking rows (v̄ = 20, b = 4)
    assert qp.step is step and qp.step.jerk_bounds_mps3 == (-2.5, 2.5)
    free = (qp.phi @ step.state + qp.psi @ preview).reshape(n, 4)
    e, v, a = free[:, 0], free[:, 2], free[:, 3]
    qbar = np.tile([0.3, 3.0, 0.0, 5.0], n)
    qbar[-4:] += [1.0, 1.0, 0.0, 0.0]
    f = qp.gamma.T @ (qbar * free.reshape(-1))
    f[0] -= 0.03 / ts**2 * 0.3  # the jerk cost's −r_j/T² u₋₁ u₀
    np.testing.assert_allclose(qp.linear[:n], f, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(qp.linear[n:], [1.0e3, 1.0e3, 1.0e3])  # ε_gap, ε_brake, ε_stand
    m = n + 3
    assert qp.lower[m] == pytest.approx(-0.25 + 0.3, abs=1e-15) and qp.upper[m] == pytest.approx(0.25 + 0.3)
    np.testing.assert_allclose(qp.lower[m + n : m + 2 * n], -(e + h * v), atol=1e-9)  # R ≥ d_min
    np.testing.assert_allclose(qp.lower[m + 3 * n :], -v, atol=1e-9)  # v ≥ 0
    v_p = np.maximum(-2.0 + 20.0 + ts * np.cumsum(preview), 0.0)
    # braking rows at w̄ = 20, b = 4, t_d = 0.1, τ = 0.5: s = 0.5 + 20/4 = 5.5,
    # c_v = 0.6 − 0.1 − 5.5 = −5.0, c_a = −(½·0.01 + 0.6·5.5) = −3.305,
    # rhs = ½·4·0.25 + (4 − 400)/8 − v_p²/8 = −49 − v_p²/8
    coef_v, coef_a = -5.0, -3.305
    rhs = -49.0 - v_p**2 / 8.0
    np.testing.assert_allclose(qp.brake_coef_v, coef_v, atol=1e-12)
    np.testing.assert_allclose(qp.brake_coef_a, coef_a, atol=1e-12)
    np.testing.assert_allclose(qp.lower[m + 2 * n : m + 3 * n], rhs - (e + coef_v * v + coef_a * a), atol=1e-9)
    np.testing.assert_allclose(qp.brake_rhs(step), rhs, atol=1e-12)
    np.testing.assert_allclose(step.pred_speed_mps(ts), v_p, atol=1e-12)
    # the earlier per-step call still works and keeps the braking rows in force
    qp.vectors(step.state, preview, 0.3, (-4.0, 2.0), (-2.5, 2.5))
    assert qp.step.linear_speed_mps == 20.0 and qp.step.brake_decel_mps2 == 4.0


def test_unconstrained_check_returns_the_linear_law_or_nothing():
    from cacc_mpc.controllers.mpc.config import build_qp

    cfg = MPCConfig(model_lag_max_s=0.5)  # the rows' lag τ = τ̂ = 0.5 s
    qp = build_qp(cfg, 0.5)
    law = linear_law(cfg, 0.5)
    # on the policy at 20 m/s behind a cruising predecessor: nothing active, U* = the linear law
    calm = _step(qp, [0.2, 0.1, 20.0, 0.0], np.zeros(50), u_prev=0.0)
    qp.update(calm)
    inputs = qp.unconstrained_inputs()
    assert inputs is not None
    assert inputs[0] == pytest.approx(law.state_gain @ calm.state + law.preview_gain @ calm.preview_mps2, abs=1e-12)
    # 10 m too close and closing at 5 m/s: the unconstrained answer brakes beyond the jerk bound
    close = _step(qp, [-10.0, -5.0, 20.0, 0.0], np.zeros(50), u_prev=0.0)
    qp.update(close)
    assert qp.unconstrained_inputs() is None


class _CountingSolver:
    def __init__(self):
        self.calls = []

    def solve(self, qp, matrices_changed):
        self.calls.append(matrices_changed)
        return QPOutcome(np.zeros(qp.horizon), 0.0, 3)


class _ScriptedQP:
    horizon = 3

    def __init__(self, feasible):
        self.feasible = iter(feasible)

    def unconstrained_inputs(self):
        return np.ones(3) if next(self.feasible) else None


def test_a_matrix_change_on_a_skipped_step_reaches_the_next_solver_call():
    from cacc_mpc.controllers.mpc.solvers import UnconstrainedCheck

    inner = _CountingSolver()
    check = UnconstrainedCheck(inner)
    qp = _ScriptedQP([True, False, False])
    skipped = check.solve(qp, True)  # the braking rows rebuilt on a step DAQP does not see
    assert skipped.unconstrained and skipped.iterations == 0 and skipped.slack_m == 0.0
    assert inner.calls == []
    assert check.solve(qp, False).iterations == 3 and inner.calls == [True]  # told once
    check.solve(qp, False)
    assert inner.calls == [True, False]


def _three_runs():
    return [
        scenarios.paper_braking(mu=0.8, controller="mpc", duration_s=170.0),
        scenarios.paper_braking(mu=0.5, controller="mpc", duration_s=170.0),
        scenarios.paper_oscillation(period_s=20.0, controller="mpc", n_vehicles=3, duration_s=160.0),
    ]


@pytest.mark.parametrize("run", [0, 1, 2], ids=["braking_mu0.8", "braking_mu0.5", "oscillation_T20"])
def test_unconstrained_check_gives_daqps_first_input_on_every_recorded_step(run):
    from cacc_mpc.controllers.mpc.solvers import DaqpSolver

    records = record_steps(_three_runs()[run])
    checked = replay(records, MPCConfig())
    daqp = replay(records, MPCConfig(), make=lambda qp: DaqpSolver())
    assert np.isfinite(daqp.first_input_mps2).all()
    np.testing.assert_allclose(checked.first_input_mps2, daqp.first_input_mps2, rtol=0.0, atol=1e-9)
    skipped = checked.iterations == 0
    assert 0.5 < skipped.mean() < 1.0  # most steps need no solver call; the braking needs DAQP
    # the run recorded the same first inputs (its controller used the check)
    np.testing.assert_allclose([r.first_input_mps2 for r in records], daqp.first_input_mps2, atol=1e-9)


def test_mpc_radar_hold_holds_the_predecessors_speed_by_hand():
    from cacc_mpc.controllers.base import ControllerContext, Observation
    from cacc_mpc.controllers.degraded import RADAR_HELD, RADAR_LOST, RADAR_MEASURED, RadarHold

    def obs(t, r=math.nan, rdot=math.nan, v=20.0):
        return Observation(time_s=t, position_m=0.0, speed_mps=v, range_m=r, range_rate_mps=rdot,
                           target_id=0 if r == r else -1, set_speed_mps=30.0, mu_estimate=0.8)  # fmt: skip

    # R₀ = 20 m, Ṙ₀ = −1 m/s at v₀ = 20 m/s: the predecessor drives 19 m/s. The ego brakes to
    # 19 then 18 m/s: Ṙ = 0 then +1 m/s; R = 20 + ½(−1 + 0)·0.1 = 19.95, then + ½(0 + 1)·0.1 = 20.0
    hold = RadarHold(0.5, 2.0, 0.5, hold_predecessor_speed=True)
    assert hold.update(obs(10.0, 20.0, -1.0)) == RADAR_MEASURED
    assert hold.update(obs(10.1, v=19.0)) == RADAR_HELD
    assert (hold.range_m, hold.range_rate_mps) == (pytest.approx(19.95, abs=1e-12), 0.0)
    assert hold.update(obs(10.2, v=18.0)) == RADAR_HELD
    assert (hold.range_m, hold.range_rate_mps) == (pytest.approx(20.0, abs=1e-12), 1.0)
    assert hold.update(obs(10.6, v=18.0)) == RADAR_LOST and hold.accel_ceiling_mps2 == 0.0
    # the MPC's hold is this one
    ctrl = MPCConfig().build(ControllerContext(1, 4.1, 0.5, 0.01))
    assert isinstance(ctrl._radar_hold, RadarHold) and ctrl._radar_hold.hold_predecessor_speed


def test_model_lag_sets_the_prediction_model_not_the_plant():
    """MPCConfig(model_lag_s=τ̂): the QP's discrete model is the ZOH of the τ̂ lag, so its a-row
    decays by exp(−T_s/τ̂); None keeps the plant's lag. The string response keeps the plant's τ."""
    from cacc_mpc.controllers.base import ControllerContext

    context = ControllerContext(vehicle_index=1, length_m=4.5, lag_s=0.8, plant_step_s=0.01)
    qp, _, _ = MPCConfig(model_lag_s=0.5).build(context)._workspace(True)
    assert qp.a[3, 3] == pytest.approx(math.exp(-0.1 / 0.5), abs=1e-12)
    own = MPCConfig().build(context)
    assert own._workspace(True)[0].a[3, 3] == pytest.approx(math.exp(-0.1 / 0.8), abs=1e-12)
    with pytest.raises(ValueError, match="model_lag_s"):
        MPCConfig(model_lag_s=0.0)
    # the same gains on a slower plant give another loop: Γ differs, Γ(0) = 1 both
    matched = MPCConfig(model_lag_s=0.8).string_transfer_function(0.8, 0.05)
    slow_plant = MPCConfig(model_lag_s=0.5).string_transfer_function(0.8, 0.05)
    assert abs(matched.magnitude(0.5) - slow_plant.magnitude(0.5)) > 1e-3


def test_terminal_weight_solves_the_riccati_equation():
    """P of ξ = [e, Δv, a, u₋₁] with the jerk as input: P = Q + ĀᵀPĀ − ĀᵀPB̄(R + B̄ᵀPB̄)⁻¹B̄ᵀPĀ,
    P ⪰ Q, and the closed loop Ā − B̄K it implies is stable; "diagonal" is the earlier q + p."""
    from cacc_mpc.controllers.mpc.config import build_qp

    qp = build_qp(MPCConfig(), 0.5)
    p = qp.terminal_weight
    r = [0, 1, 3]
    a_bar = np.zeros((4, 4))
    a_bar[:3, :3], a_bar[:3, 3], a_bar[3, 3] = qp.a[np.ix_(r, r)], qp.b[r], 1.0
    b_bar = np.append(qp.b[r], 1.0)[:, None]
    q = np.diag([0.3, 3.0, 5.0, 0.0])
    rj = np.array([[0.03 / 0.1**2]])
    gain = np.linalg.solve(rj + b_bar.T @ p @ b_bar, b_bar.T @ p @ a_bar)
    residual = q + a_bar.T @ p @ a_bar - a_bar.T @ p @ b_bar @ gain - p
    assert np.abs(residual).max() < 1e-8 * np.abs(p).max()
    assert np.linalg.eigvalsh(p - q).min() > -1e-9
    assert np.abs(np.linalg.eigvals(a_bar - b_bar @ gain)).max() < 1.0
    diagonal = build_qp(MPCConfig(terminal_cost="diagonal"), 0.5).terminal_weight
    np.testing.assert_allclose(diagonal, np.diag([1.3, 4.0, 5.0, 0.0]))


# --- the second iteration's findings, each reproduced on the first iteration's code -----------


def _leader_stop(mu, decel_mps2, speed_kmh, n_vehicles=3, **fields):
    """Steady following at ``speed_kmh``, then the leader brakes to a standstill at 100 s."""
    import dataclasses

    from cacc_mpc.leader import PiecewiseSpeed, SpeedChange
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import LeaderSpec

    base = scenarios.paper_oscillation(40.0, "mpc", n_vehicles=n_vehicles, **fields)
    v0 = speed_kmh / 3.6
    gap = scenarios.equilibrium_gap_m(base.followers[0].controller, v0)
    leader = LeaderSpec(PiecewiseSpeed(v0, (SpeedChange(100.0, 0.0, decel_mps2),)))
    followers = tuple(dataclasses.replace(f, initial_gap_m=gap, initial_speed_mps=v0) for f in base.followers)
    return dataclasses.replace(base, leader=leader, followers=followers, road=RoadFriction(mu=mu), duration_s=130.0)


@pytest.mark.parametrize(("mu", "decel", "speed_kmh"), [(0.5, 0.5 * G, 90.0), (1.0, 5.0, 90.0), (1.0, G, 130.0)])
def test_a_leader_braking_to_a_standstill_at_the_road_limit_is_not_hit(mu, decel, speed_kmh):
    # the first iteration: car 1 hit a lag-free leader braking from 90 km/h to 0 at μg (its
    # braking row left out the ego's lag and its secant was optimistic at low predicted speeds)
    r = cacc_mpc.simulate(_leader_stop(mu, decel, speed_kmh))
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 2.0  # every follower stops beyond d_min
    _assert_limits(r, mu)


def test_each_soft_row_class_has_its_own_slack():
    # a step whose gap rows are feasible but whose braking rows are not (17 m = d_min + 0.6 s·v at
    # 25 m/s behind a car at 25 m/s: R ≥ d_min holds; a stop with t_d = 0.1 s, τ = 0.5 s,
    # b = 7.848 m/s² needs 2 + 0.1·25 + 0.5·25 + ½·7.848·0.25 = 17.98 m plus the secant's
    # β²/(2b) = 0.25 m): only ε_brake is positive, in metres
    from cacc_mpc.controllers.mpc.condensed import BRAKE_SLACK, GAP_SLACK, STAND_SLACK, StepData
    from cacc_mpc.controllers.mpc.config import build_qp
    from cacc_mpc.controllers.mpc.solvers import DaqpSolver

    qp = build_qp(MPCConfig(keep_safe_gap=False, model_lag_max_s=0.5), 0.5)  # rows at τ = 0.5 s
    state = np.array([0.0, 0.0, 25.0, 0.0])
    qp.update(StepData(state, np.zeros(50), 0.0, (-5.0, 2.0), (-2.5, 2.5), 25.0, 7.848))
    outcome = DaqpSolver().solve(qp, True)
    assert outcome.slacks[GAP_SLACK] == pytest.approx(0.0, abs=1e-7)
    assert outcome.slacks[STAND_SLACK] == pytest.approx(0.0, abs=1e-7)
    assert 0.5 < outcome.slacks[BRAKE_SLACK] < 1.3 and outcome.slack_m == outcome.slacks[BRAKE_SLACK]
    # the plan keeps every predicted gap at d_min or beyond
    x = (qp.phi @ state + qp.gamma @ outcome.inputs).reshape(50, 4)
    assert (x[:, 0] + 0.6 * x[:, 2] >= -1e-6).all()


def test_jerk_after_a_drop_of_the_grip_estimate_is_within_the_law():
    # the first iteration clipped the previous command into the new limits and built the jerk
    # row from the clipped value: +4.05 m/s³ against +2.5 for car 1 near 60.9 s
    r = cacc_mpc.simulate(scenarios.wet_patch(controller="mpc", patch_mu=0.3))
    assert not r.collided
    cmd = r.accel_cmd_mps2[1:, ::10]
    mu_hat = r.mu_estimate[1:, ::10]
    relax = np.nan_to_num(r["jerk_relaxation_mps3"][1:, ::10])
    a_lo = np.maximum(-5.0, -mu_hat * G)
    j_c = 2.5 * np.abs(a_lo) / 5.0
    # full braking commands −9.81 m/s², which the tyres limit: the jerk rows see a_e(μ̂)
    jerk = np.diff(np.maximum(cmd, np.maximum(-9.81, -mu_hat * G)), axis=1) / 0.1
    # or the fast release of a brake harder than a credited predecessor's broadcast braking,
    # |a_e(μ̂)|/t_rise (measured 13.9 m/s³ at μ̂ = 0.3), whose bound the MPC records
    release = np.nan_to_num(r["jerk_max_mps3"][1:, ::10])
    assert (jerk <= np.maximum(j_c, release)[:, 1:] + relax[:, 1:] + 1e-6).all(), jerk.max()


def test_an_emergency_is_seen_from_the_whole_preview_in_the_same_sample():
    # the predecessor cruises now but its plan brakes at −5 m/s² from 0.3 s on: the first
    # iteration looked at the first preview sample only and saw it one sample late
    from cacc_mpc.channel import Plan, V2VMessage
    from cacc_mpc.controllers.base import ControllerContext

    ctrl = MPCConfig().build(ControllerContext(1, 4.1, 0.5, 0.01))
    obs = _mpc_observation(10.0, 0.0)
    plan = Plan(9.98, 0.1, (0.0, 0.0, 0.0, -5.0, -5.0, -5.0, -5.0))
    obs.preceding_msg = V2VMessage(0, 9.98, 1000.0, 25.0, 0.0, 0.0, 4.1, plan)
    command = ctrl.step(obs)
    names = MPCConfig.diagnostic_signals
    assert command.diagnostics[names.index("emergency")] == 1.0
    assert command.diagnostics[names.index("preview_accel_mps2")] == pytest.approx(0.0, abs=1e-9)


def test_the_broadcast_plan_starts_with_the_applied_command():
    # a far target below the set speed: the speed law asks for less than the MPC and is
    # applied (Mode.SPEED); the plan's first predicted acceleration is that command through the
    # lag, a₁ = a₀ e^{−T/τ} + u (1 − e^{−T/τ}) (the first iteration broadcast the MPC's own u)
    from cacc_mpc.controllers import Observation
    from cacc_mpc.controllers.base import ControllerContext

    ctrl = MPCConfig().build(ControllerContext(1, 4.1, 0.5, 0.01))
    obs = Observation(time_s=5.0, speed_mps=29.9, range_m=150.0, range_rate_mps=0.0, target_id=0,
                      mu_estimate=0.8, set_speed_mps=30.0)  # fmt: skip
    first = ctrl.step(obs)
    command = ctrl.step(Observation(time_s=5.1, speed_mps=29.9, range_m=150.0, range_rate_mps=0.0, target_id=0,
                                    mu_estimate=0.8, set_speed_mps=30.0))  # fmt: skip
    assert Mode.SPEED in (first.mode, command.mode)
    decay = math.exp(-0.1 / 0.5)
    for cmd in (first, command):
        assert cmd.plan.accel_mps2[1] == pytest.approx(0.0 * decay + cmd.accel_mps2 * (1 - decay), abs=1e-9)


def test_without_v2v_a_plan_that_needs_braking_slack_brakes_at_once():
    # radar only, the leader brakes from 90 km/h to a standstill at 0.8 g: the QP's finite
    # slack penalty let car 1 brake at −4.9 … −7.3 m/s² with up to 4.9 m of braking slack and
    # it hit the leader at 63.8 s; now a plan needing slack brakes as fast as the jerk allows.
    # Not d_min, though: the smallest gap is 1.9 m (measured), the radar-only dead time is
    # longer than the rows assume (the braking is seen through Ṙ only)
    sc = scenarios.braking_to_standstill("mpc", mu=0.8, decel_fraction=1.0, initial_speed_kmh=90.0,
                                         channel=ChannelConfig(enabled=False))  # fmt: skip
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 1.0
    _assert_limits(r, 0.8)


def test_the_secant_never_states_more_margin_than_the_exact_braking_condition():
    # a closing at 25 m/s on a car at 20 m/s (braking rows active): the plan DAQP returns, with
    # its speeds inside the rows' ±β bands, keeps the exact condition R − D_e + v_p²/(2b) − d_min
    # at least −ε_brake at every horizon step
    from cacc_mpc.controllers.mpc.condensed import BRAKE_SLACK, StepData
    from cacc_mpc.controllers.mpc.config import build_qp
    from cacc_mpc.controllers.mpc.solvers import DaqpSolver

    qp = build_qp(MPCConfig(keep_safe_gap=False), 0.5)
    state = np.array([30.0 - 2.0 - 0.6 * 25.0, -5.0, 25.0, 0.0])
    solver = DaqpSolver()
    points = np.full(50, 25.0)
    for _ in range(3):  # move the points onto the plan, as the controller does
        step = StepData(state, np.zeros(50), 0.0, (-7.848, 2.0), (-39.24, 2.5), float(points[0]), 7.848, points)
        qp.update(step)
        outcome = solver.solve(qp, True)
        new_points = qp.plan_points_mps(state, outcome.inputs)
        if np.all(np.abs(new_points - points) <= qp.speed_band_mps):
            break
        points = new_points
    assert np.all(np.abs(qp.plan_points_mps(state, outcome.inputs) - points) <= qp.speed_band_mps)
    exact = qp.braking_margins_m(state, np.zeros(50), outcome.inputs)
    assert exact.min() >= -outcome.slacks[BRAKE_SLACK] - 1e-6


def test_sight_speed_by_hand():
    from cacc_mpc.controllers.mpc.model import sight_speed_mps, stopping_distance_m

    # μ̂ g = 1.9728 m/s² (μ̂ = 0.2012), t_d = 0.1 + ½·0.2·(1 + 1) = 0.3 s, τ_e = 0.6 s, range
    # 150 m, d_min 2 m: room = 150 − 2 − ½·1.9728·0.36 = 147.645 m and
    # v = 1.9728 (√(0.81 + 2·147.645/1.9728) − 0.9) = 22.43 m/s
    v = sight_speed_mps(150.0, 0.3, 0.6, 1.9728, 2.0)
    assert v == pytest.approx(22.43, abs=0.01)
    assert stopping_distance_m(v, 0.0, 0.3, 0.6, 1.9728) + 2.0 == pytest.approx(150.0)
    assert sight_speed_mps(math.inf, 0.3, 0.6, 1.9728, 2.0) == math.inf
    assert sight_speed_mps(2.1, 0.3, 0.6, 1.9728, 2.0) == 0.0


def test_without_a_target_the_mpc_does_not_outdrive_its_radar():
    # found by the property test: on μ = 0.2 the leader drives away at 35 m/s and brakes at μ g
    # to a stop; car 1, standing 1 m behind it, loses it beyond the radar's 150 m and sped up
    # towards its 30 m/s set speed (22.8 m/s when the stopped leader reappeared at 147 m,
    # where 22.8²/(2·1.97) = 132 m of braking and its dead time and lag leave no room): it hit
    # the leader at 26.2 s. Now its speed without a target stays below the sight speed
    # (22.43 m/s, test above) and it stops behind d_min
    from cacc_mpc.leader import PiecewiseSpeed, SpeedChange
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec

    mu = 0.201171875
    config = MPCConfig(time_gap_s=1.0)
    leader = LeaderSpec(PiecewiseSpeed(35.0, (SpeedChange(0.0, 0.0, mu * 9.80665),)), initial_position_m=300.0)
    channel = ChannelConfig(latency_mean_s=0.25, latency_std_s=0.05, latency_min_s=0.125, latency_max_s=0.375)
    followers = (VehicleSpec(config, 1.0, 0.0, 30.0), VehicleSpec(config, 3.0, 0.0, 30.0))
    sc = Scenario("a leader lost beyond the radar's range", leader, followers, duration_s=30.0,
                  road=RoadFriction(mu=mu), channel=channel)  # fmt: skip
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    lost = r.mode[1] == Mode.SPEED
    assert lost.sum() > 500  # more than 5 s without a target
    assert r.speed_mps[1][lost].max() <= 22.43
    assert r.gap_m[1, -1] > 2.0 and r.speed_mps[1, -1] == pytest.approx(0.0, abs=0.05)
