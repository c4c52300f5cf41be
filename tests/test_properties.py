"""Property-based tests over physical ranges of initial gaps, speeds, μ, latency, loss and
time gap: no NaN or inf in any result, commands and accelerations within their limits (for
every registered controller: the ``registered_controller`` parameter of ``conftest.py``), and
no MPC collision whenever the initial state admits a stop."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import cacc_mpc
from cacc_mpc.channel import ChannelConfig
from cacc_mpc.constants import GRAVITY_MPS2
from cacc_mpc.controllers import controller_config
from cacc_mpc.leader import PiecewiseSpeed, SpeedChange
from cacc_mpc.road import RoadFriction
from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec
from cacc_mpc.sensors import RadarConfig

BRAKE_START_S = 1.0
SETTINGS = settings(
    max_examples=int(os.environ.get("CACC_MPC_PROPERTY_EXAMPLES", "12")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@st.composite
def situations(draw, controllers):
    """Two followers (one of ``controllers``) behind a leader that cruises, then brakes at up to its tyre limit."""
    mu = draw(st.floats(0.2, 1.0))
    latency_s = draw(st.floats(0.005, 0.3))
    return {
        "controller": draw(st.sampled_from(controllers)),
        "time_gap_s": draw(st.floats(0.4, 2.0)),
        "mu": mu,
        "lead_speed_mps": draw(st.floats(1.0, 35.0)),
        "lead_decel_mps2": draw(st.floats(0.5, 1.0)) * mu * GRAVITY_MPS2,
        "speeds_mps": (draw(st.floats(0.0, 35.0)), draw(st.floats(0.0, 35.0))),
        "gaps_m": (draw(st.floats(3.0, 120.0)), draw(st.floats(3.0, 120.0))),
        "channel": ChannelConfig(
            latency_mean_s=latency_s,
            latency_std_s=0.2 * latency_s,
            latency_min_s=0.5 * latency_s,
            latency_max_s=1.5 * latency_s,
            loss_model=draw(st.sampled_from(("delay", "bernoulli", "gilbert_elliott"))),
            loss_probability=draw(st.floats(0.0, 0.3)),
        ),
        "seed": draw(st.integers(0, 2**31 - 1)),
    }


def _scenario(s, duration_s=30.0, brake_start_s=BRAKE_START_S):
    config = controller_config(s["controller"], time_gap_s=s["time_gap_s"])
    leader = LeaderSpec(
        PiecewiseSpeed(s["lead_speed_mps"], (SpeedChange(brake_start_s, 0.0, s["lead_decel_mps2"]),)),
        initial_position_m=300.0,
    )
    followers = tuple(
        VehicleSpec(config, gap, speed, 30.0) for gap, speed in zip(s["gaps_m"], s["speeds_mps"], strict=True)
    )
    return Scenario(
        "property",
        leader,
        followers,
        duration_s=duration_s,
        road=RoadFriction(mu=s["mu"]),
        channel=s["channel"],
        seed=s["seed"],
    )


@SETTINGS
@given(data=st.data())
def test_results_are_finite_and_within_limits(registered_controller, data):
    s = data.draw(situations(controllers=(registered_controller,)))
    r = cacc_mpc.simulate(_scenario(s))
    ran = np.isfinite(r.speed_mps[1])  # samples up to the end, or to a collision
    assert ran[: ran.sum()].all() and (ran.sum() == r.time_s.size or r.collided)
    for name in ("position_m", "speed_mps", "accel_mps2"):
        assert np.isfinite(r[name][:, ran]).all(), name
    if r.collided:  # the collision instant holds the state only, no command
        ran[ran.sum() - 1] = False
    for name in ("accel_cmd_mps2", "mu", "mu_estimate"):
        assert np.isfinite(r[name][:, ran]).all(), name
    config = controller_config(s["controller"], time_gap_s=s["time_gap_s"])
    cmd = r.accel_cmd_mps2[1:, ran]
    # the MPC may brake beyond accel_min_mps2 in an emergency, to its emergency limit (≥ −μ̂ g)
    lowest = getattr(config, "emergency_accel_min_mps2", None)  # None: a law without an emergency brake
    lowest = getattr(config, "accel_min_mps2", -np.inf) if lowest is None else lowest
    assert cmd.min() >= lowest - 1e-9
    assert cmd.max() <= getattr(config, "accel_max_mps2", np.inf) + 1e-9
    assert np.abs(r.accel_mps2[1:, ran]).max() <= s["mu"] * GRAVITY_MPS2 + 1e-9  # the tyre
    assert (r.speed_mps[:, ran] >= 0.0).all()


def _stop_admitting_gaps_m(s, dead_time_s, extra_m):
    """Initial gaps at which each car can just stop behind the car ahead when all brake from
    t = 0 at the ACC deceleration limit a = min(5 m/s², μg): the gap plus the predecessor's
    braking distance v_p²/(2a) is d_min plus the follower's dead-time distance v·t_d plus
    its braking distance v²/(2a), plus ``extra_m``."""
    decel = min(5.0, s["mu"] * GRAVITY_MPS2)
    ahead = s["lead_speed_mps"]
    gaps = []
    for speed, extra in zip(s["speeds_mps"], extra_m, strict=True):
        need = 2.0 + speed * dead_time_s + (speed**2 - ahead**2) / (2.0 * decel)
        gaps.append(max(need, 0.0) + extra)
        ahead = speed
    return tuple(gaps)


@SETTINGS
@given(situations(controllers=("mpc",)), st.tuples(st.floats(0.5, 20.0), st.floats(0.5, 20.0)))
def test_mpc_never_collides_when_the_initial_state_admits_a_stop(s, extra_m):
    # The leader brakes from t = 0 to a stop at the followers' own deceleration limit
    # min(5 m/s², μg) (the MPC's a_min; harder braking ahead is emergency braking's domain, not
    # an ACC's: ISO 22179). The follower's dead time: the lag τ = 0.5 s, the MPC's sample
    # period 0.1 s, its reaction allowance 0.2 s, half its 0.2 s brake rise, and the V2V
    # latency with which it learns that the car ahead brakes (the radar gives no acceleration).
    s = {**s, "lead_decel_mps2": min(5.0, s["mu"] * GRAVITY_MPS2)}
    dead_time_s = 0.5 + 0.1 + 0.2 + 0.1 + s["channel"].latency_max_s
    s["gaps_m"] = _stop_admitting_gaps_m(s, dead_time_s, extra_m)
    assume(max(s["gaps_m"]) < RadarConfig().range_m - 10.0)  # the radar sees the car ahead
    r = cacc_mpc.simulate(_scenario(s, duration_s=30.0, brake_start_s=0.0))
    assert not r.collided, (r.collisions, s)
