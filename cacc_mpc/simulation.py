"""The simulation loop: the one place that owns the tick order.

For every plant step k (t_k = k·Δt, Δt = ``scenario.step_s``):

1. **sense** — radar (gap and range rate to the vehicle directly ahead, range-limited, with
   optional noise and dropout), ego INS, grip estimate μ̂ (see :mod:`cacc_mpc.sensors`);
2. **deliver messages** — every V2V message whose arrival time has come is put in its
   receiver's inbox (the newest by send time is kept per sender);
3. **control** — each follower whose sample instant it is (k multiple of its
   ``sample_period_s``/Δt) gets an :class:`~cacc_mpc.controllers.Observation` and returns a
   :class:`~cacc_mpc.controllers.Command`; between samples the command is held (ZOH);
4. **broadcast** — each vehicle whose broadcast instant it is sends its state, its held
   command and its plan (if any);
5. **record** — state at t_k and the command computed at t_k go into column k;
6. **integrate** — the plants advance to t_{k+1} under the held commands and the road μ;
   the leader takes its imposed state at t_{k+1}; a gap ≤ 0 is a collision: it is recorded
   (time, vehicles) and the run stops there (later samples stay NaN).

All randomness comes from one ``numpy.random.Generator`` seeded by ``scenario.seed`` (or the
``rng`` passed in): the same seed gives the same run, bit for bit.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

import numpy as np

from .channel import DeliverySchedule, V2VMessage
from .controllers.base import Command, ControllerContext, Mode, Observation
from .leader import leader_trajectory
from .plant import LagPlantBank
from .result import INTEGER_SIGNALS, SIGNALS, Collision, Result
from .scenario import Scenario

NAN = math.nan


def _radar_draws(scenario: Scenario, n_followers: int, rng: np.random.Generator) -> tuple[np.ndarray | None, ...]:
    radar = scenario.radar
    shape = (scenario.n_steps, n_followers)
    range_noise = rng.normal(0.0, radar.range_noise_std_m, shape) if radar.range_noise_std_m > 0 else None
    rate_noise = rng.normal(0.0, radar.range_rate_noise_std_mps, shape) if radar.range_rate_noise_std_mps > 0 else None
    dropout = rng.uniform(size=shape) < radar.dropout_probability if radar.dropout_probability > 0 else None
    return range_noise, rate_noise, dropout


def _held_diagnostics(
    followers: tuple,  # type: ignore[type-arg]
    names: list[str],
    steps: list[list[int]],
    values: list[list[tuple[float, ...]]],
    n_steps: int,
    n_run: int,
) -> dict[str, np.ndarray]:
    """vehicle × step arrays of the logged diagnostics, each value held until the next sample
    of its controller (NaN before the first, for other vehicles, and after the run stopped)."""
    out = {name: np.full((len(followers) + 1, n_steps), NAN) for name in names}
    grid = np.arange(n_run)
    for j, f in enumerate(followers):
        if not steps[j]:
            continue
        table = np.asarray(values[j], dtype=float)
        latest = np.searchsorted(np.asarray(steps[j]), grid, side="right") - 1
        seen = latest >= 0
        for col, name in enumerate(type(f.controller).diagnostic_signals):
            out[name][j + 1, :n_run][seen] = table[latest[seen], col]
    return out


def simulate(
    scenario: Scenario,
    *,
    rng: np.random.Generator | None = None,
    progress: bool | TextIO = False,
) -> Result:
    """Run ``scenario`` and return its :class:`~cacc_mpc.result.Result`.

    ``rng`` replaces the generator seeded by ``scenario.seed``; ``progress=True`` (or a text
    stream) prints a progress bar to stderr (or that stream).
    """
    if not isinstance(scenario, Scenario):
        from .errors import ConfigTypeError

        raise ConfigTypeError(f"simulate() needs a Scenario, got {type(scenario).__name__}")
    wall_start = time.perf_counter()
    rng = np.random.default_rng(scenario.seed) if rng is None else rng
    channel_rng, radar_rng = rng.spawn(2)

    dt = scenario.step_s
    n_steps = scenario.n_steps
    followers = scenario.followers
    nf = len(followers)
    n = nf + 1
    time_s = np.arange(n_steps) * dt

    # --- leader trajectory, imposed exactly ----------------------------------------------
    lead = scenario.leader
    lead_x, lead_v, lead_a = leader_trajectory(lead.profile, lead.initial_position_m, time_s)
    visible_step = math.ceil(lead.visible_from_s / dt - 1e-9)

    # --- initial state ---------------------------------------------------------------------
    length = np.array([lead.length_m] + [f.length_m for f in followers])
    x = np.empty(n)
    v = np.empty(n)
    a = np.empty(n)
    x[0], v[0], a[0] = lead_x[0], lead_v[0], lead_a[0]
    for i, f in enumerate(followers, start=1):
        x[i] = x[i - 1] - length[i - 1] - f.initial_gap_m
        v[i] = f.initial_speed_mps
        a[i] = f.initial_accel_mps2
    cmd = np.zeros(n)
    cmd[0] = lead_a[0]

    plants = LagPlantBank([f.plant for f in followers], dt)
    controllers = [
        f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt)) for i, f in enumerate(followers, 1)
    ]
    for c in controllers:
        c.reset()
    ctrl_period = [round(f.controller.sample_period_s / dt) for f in followers]
    set_speed = [f.set_speed_mps for f in followers]
    observations = [Observation(set_speed_mps=s) for s in set_speed]
    held: list[Command] = [Command(float(f.initial_accel_mps2), Mode.SPEED) for f in followers]

    # --- channel -----------------------------------------------------------------------------
    channel = scenario.channel
    links: list[tuple[int, int]] = []
    if channel.enabled:
        for i in range(1, n):
            links.append((i - 1, i))
            if i >= 2:
                links.append((i - 2, i))
    overrides = {(lc.sender, lc.receiver): lc.channel for lc in scenario.link_channels}
    schedule = DeliverySchedule(
        channel, links, n, n_steps, dt, channel_rng, [overrides.get(link, channel) for link in links]
    )
    sent: list[list[V2VMessage | None]] = [[] for _ in range(n)]
    length_f = length.tolist()
    preceding_inbox: list[V2VMessage | None] = [None] * n
    leading_inbox: list[V2VMessage | None] = [None] * n
    arrival_step, link_of, bcast_of = schedule.arrival_step, schedule.link, schedule.broadcast
    n_deliveries = len(arrival_step)
    next_delivery = 0
    senders_with_links = sorted({s for s, _ in links})
    bphase = schedule.phase_steps.tolist()
    bperiod = schedule.period_steps

    # --- sensors -----------------------------------------------------------------------------
    radar_range = scenario.radar.range_m
    range_noise, rate_noise, dropout = _radar_draws(scenario, nf, radar_rng)
    road = scenario.road
    uniform_mu = road.is_uniform
    grip = scenario.grip
    grip_known = grip.mode == "known"
    mu_hat = np.full(n, grip.reference_mu)
    mu_now = np.full(n, road.mu)

    # --- records -----------------------------------------------------------------------------
    rec = {name: np.full((n, n_steps), NAN) for name in SIGNALS if name not in INTEGER_SIGNALS}
    rec_mode = np.zeros((n, n_steps), dtype=np.int8)
    rec_status = np.zeros((n, n_steps), dtype=np.int8)
    rec_iter = np.zeros((n, n_steps), dtype=np.int32)
    # controller-declared diagnostics: logged at each controller's samples, held afterwards
    diag_names: list[str] = []
    for f in followers:
        diag_names += [d for d in type(f.controller).diagnostic_signals if d not in diag_names]
    diag_width = [len(type(f.controller).diagnostic_signals) for f in followers]
    diag_steps: list[list[int]] = [[] for _ in followers]
    diag_values: list[list[tuple[float, ...]]] = [[] for _ in followers]
    r_x, r_v, r_a, r_cmd = rec["position_m"], rec["speed_mps"], rec["accel_mps2"], rec["accel_cmd_mps2"]
    r_gap, r_rr, r_ttc = rec["gap_m"], rec["range_rate_mps"], rec["ttc_inv_1ps"]
    r_age, r_solve, r_mu, r_muhat = rec["msg_age_s"], rec["solve_time_s"], rec["mu"], rec["mu_estimate"]

    out: TextIO | None = (sys.stderr if progress is True else progress) or None
    progress_every = max(1, n_steps // 50)
    collisions: list[Collision] = []
    mode_vec = [0] * n
    mode_vec[0] = Mode.IMPOSED
    status_vec = [0] * n
    age_vec = [NAN] * n

    for k in range(n_steps):
        t = k * dt
        # 1. sense -----------------------------------------------------------------------------
        if not uniform_mu:
            mu_now = road.mu_at(x, t)
        gap = x[:-1] - length[:-1] - x[1:]
        rrate = v[:-1] - v[1:]
        if grip_known:
            mu_hat[:] = mu_now
        else:
            braking = a < -grip.decel_threshold_mps2
            mu_hat[braking] = mu_now[braking]
        xl, vl, al = x.tolist(), v.tolist(), a.tolist()
        gl, rl, muh = gap.tolist(), rrate.tolist(), mu_hat.tolist()

        # 2. deliver messages ---------------------------------------------------------------
        while next_delivery < n_deliveries and arrival_step[next_delivery] <= k:
            sender, receiver = links[link_of[next_delivery]]
            msg = sent[sender][bcast_of[next_delivery]]
            next_delivery += 1
            if msg is None:
                continue
            inbox = preceding_inbox if sender == receiver - 1 else leading_inbox
            old = inbox[receiver]
            if old is None or msg.send_time_s > old.send_time_s:
                inbox[receiver] = msg

        # 3. control ------------------------------------------------------------------------
        for j in range(nf):
            i = j + 1
            if k % ctrl_period[j] == 0:
                obs = observations[j]
                obs.time_s = t
                obs.position_m = xl[i]
                obs.speed_mps = vl[i]
                obs.accel_mps2 = al[i]
                r = gl[j]
                if (
                    (i == 1 and k < visible_step)
                    or not (0.0 < r <= radar_range)
                    or (dropout is not None and dropout[k, j])
                ):
                    obs.range_m = NAN
                    obs.range_rate_mps = NAN
                    obs.target_id = -1
                else:
                    obs.range_m = r if range_noise is None else r + float(range_noise[k, j])
                    obs.range_rate_mps = rl[j] if rate_noise is None else rl[j] + float(rate_noise[k, j])
                    obs.target_id = i - 1
                obs.preceding_msg = preceding_inbox[i]
                obs.leading_msg = leading_inbox[i]
                obs.mu_estimate = muh[i]
                command = controllers[j].step(obs)
                held[j] = command
                cmd[i] = command.accel_mps2
                mode_vec[i] = command.mode
                status_vec[i] = command.status
                r_solve[i, k] = command.solve_time_s
                rec_iter[i, k] = command.iterations
                if diag_width[j]:
                    diag_steps[j].append(k)
                    diag_values[j].append(command.diagnostics or (NAN,) * diag_width[j])

        # 4. broadcast ----------------------------------------------------------------------
        for s in senders_with_links:
            if k >= bphase[s] and (k - bphase[s]) % bperiod == 0:
                payload: V2VMessage | None
                if s == 0:
                    # a leader not yet in the lane (cut-in) is not heard
                    payload = None if k < visible_step else V2VMessage(0, t, xl[0], vl[0], al[0], al[0], length_f[0])
                else:
                    hc = held[s - 1]
                    payload = V2VMessage(
                        s,
                        t,
                        xl[s],
                        vl[s],
                        al[s],
                        hc.accel_mps2,
                        length_f[s],
                        hc.plan,
                    )
                sent[s].append(payload)

        # 5. record -------------------------------------------------------------------------
        r_x[:, k] = x
        r_v[:, k] = v
        r_a[:, k] = a
        r_cmd[:, k] = cmd
        r_gap[1:, k] = gap
        r_rr[1:, k] = rrate
        r_ttc[1:, k] = -rrate / gap
        r_mu[:, k] = mu_now
        r_muhat[:, k] = mu_hat
        for i in range(1, n):
            m = preceding_inbox[i]
            age_vec[i] = NAN if m is None else t - m.send_time_s
        r_age[:, k] = age_vec
        rec_mode[:, k] = mode_vec
        rec_status[:, k] = status_vec
        if k < visible_step:
            r_gap[1, k] = r_rr[1, k] = r_ttc[1, k] = NAN
        if out is not None and k % progress_every == 0:
            done = int(50 * k / max(n_steps - 1, 1))
            out.write(f"\r{scenario.name} [{'#' * done}{'.' * (50 - done)}] {t:7.1f} s")
            out.flush()

        # 6. integrate ----------------------------------------------------------------------
        if k == n_steps - 1:
            break
        plants.step(x[1:], v[1:], a[1:], cmd[1:], mu_now[1:])
        x[0], v[0], a[0] = lead_x[k + 1], lead_v[k + 1], lead_a[k + 1]
        cmd[0] = a[0]
        new_gap = x[:-1] - length[:-1] - x[1:]
        if k + 1 < visible_step:
            new_gap[0] = 1.0
        if (new_gap <= 0.0).any():
            for hit in np.flatnonzero(new_gap <= 0.0).tolist():
                collisions.append(Collision(float((k + 1) * dt), hit + 1, hit))
            k_last = k + 1
            r_x[:, k_last] = x
            r_v[:, k_last] = v
            r_a[:, k_last] = a
            r_gap[1:, k_last] = new_gap
            break

    if out is not None:
        out.write("\n")
        out.flush()
    names = ("imposed", *tuple(f.controller.name for f in followers))
    return Result(
        scenario_name=scenario.name,
        time_s=time_s,
        mode=rec_mode,
        solver_status=rec_status,
        iterations=rec_iter,
        diagnostics=_held_diagnostics(followers, diag_names, diag_steps, diag_values, n_steps, k + 1),
        vehicle_length_m=length,
        controller_names=names,
        collisions=tuple(collisions),
        wall_time_s=time.perf_counter() - wall_start,
        metadata={
            "seed": scenario.seed,
            "step_s": dt,
            "time_gap_s": [math.nan] + [f.controller.time_gap_s for f in followers],
            "standstill_gap_m": [math.nan] + [getattr(f.controller, "standstill_gap_m", math.nan) for f in followers],
        },
        **rec,
    )
