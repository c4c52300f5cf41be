"""The simulation loop: the one place that owns the tick order.

For every plant step k (t_k = k·Δt, Δt = ``scenario.step_s``):

1. **sense** — radar (gap and range rate to the vehicle directly ahead, range-limited, with
   optional noise and dropout), ego INS, grip estimate μ̂
   (:class:`~cacc_mpc.sensors.SensorSuite`);
2. **deliver messages** — every V2V message whose arrival time has come is put in its
   receiver's inbox (the newest by send time is kept per sender;
   :class:`~cacc_mpc.channel.V2VNetwork`);
3. **control** — each follower whose sample instant it is (k multiple of its
   ``sample_period_s``/Δt) gets an :class:`~cacc_mpc.controllers.Observation` and returns a
   :class:`~cacc_mpc.controllers.Command`; between samples the command is held (ZOH);
4. **broadcast** — each vehicle whose broadcast instant it is sends its state, its held
   command and its plan (if any);
5. **record** — state at t_k and the command computed at t_k go into column k
   (:class:`~cacc_mpc.result.Recorder`);
6. **integrate** — the plants (:mod:`cacc_mpc.plants`, any registered plant, mixed plants
   allowed) advance to t_{k+1} under the held commands and the road μ;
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

from .channel import V2VMessage, V2VNetwork
from .controllers.base import Command, ControllerContext, Mode, Observation, SolverStatus
from .errors import ConfigTypeError, SimulationError
from .faults import SolverFault, V2VOutage
from .leader import leader_trajectory
from .plants import PlantGroups
from .result import Collision, Recorder, Result
from .scenario import Scenario
from .sensors import SensorSuite

NAN = math.nan
MODE_CODES = frozenset(int(m) for m in Mode)
STATUS_CODES = frozenset(int(s) for s in SolverStatus)
MAX_ITERATIONS = 2**31 - 1
"""Largest iteration count a command may report (``Result.iterations`` is int32; a larger
count overflows the recorder, which the loop turns into a contract error)."""


def _progress_bar(out: TextIO, name: str, step: int, n_steps: int, time_s: float) -> None:
    done = int(50 * step / max(n_steps - 1, 1))
    out.write(f"\r{name} [{'#' * done}{'.' * (50 - done)}] {time_s:7.1f} s")
    out.flush()


def _nonfinite_command(scenario: Scenario, vehicle: int, time_s: float, command: Command) -> SimulationError:
    controller = scenario.followers[vehicle - 1].controller
    return SimulationError(
        f"vehicle {vehicle} ({controller.name}) commanded a non-finite acceleration "
        f"{command.accel_mps2!r} at t = {time_s:.2f} s in {scenario.name!r} (controller config: {controller!r})"
    )


def _broken_contract(
    scenario: Scenario, vehicle: int, time_s: float, controller: object, returned: object
) -> SimulationError:
    config = scenario.followers[vehicle - 1].controller
    n_diag = len(type(config).diagnostic_signals)
    return SimulationError(
        f"vehicle {vehicle}: controller {config.name!r} ({type(controller).__name__}) broke the controller contract "
        f"at t = {time_s:.2f} s in {scenario.name!r}: step() returned {returned!r}; it must return a Command with a "
        f"finite accel_mps2, mode in {sorted(MODE_CODES)} (Mode), status in {sorted(STATUS_CODES)} (SolverStatus), "
        f"0 <= iterations <= {MAX_ITERATIONS} and diagnostics of length {n_diag} "
        f"({', '.join(type(config).diagnostic_signals) or 'none declared'}) or empty"
    )


def _valid_codes(command: Command) -> bool:
    try:
        return command.mode in MODE_CODES and command.status in STATUS_CODES and command.iterations >= 0
    except TypeError:
        return False


def _check_recorded_codes(scenario: Scenario, recorder: Recorder, controllers: list, step_s: float) -> None:
    """After the run, once for all samples (the loop stays free of per-command checks): every
    recorded mode is a :class:`Mode` code, every status a :class:`SolverStatus` code and no
    iteration count is negative; else the first offending sample is a :class:`SimulationError`
    naming the vehicle, the controller, the time and the value."""
    for name, values, allowed in (
        ("mode", recorder.mode[1:], MODE_CODES),
        ("status", recorder.solver_status[1:], STATUS_CODES),
        ("iterations", recorder.iterations[1:], None),
    ):
        bad = values < 0 if allowed is None else ~np.isin(values, sorted(allowed))
        if bad.any():
            rows, steps = np.nonzero(bad)
            first = int(np.argmin(steps))
            j, k = int(rows[first]), int(steps[first])
            config = scenario.followers[j].controller
            raise SimulationError(
                f"vehicle {j + 1}: controller {config.name!r} ({type(controllers[j]).__name__}) broke the controller "
                f"contract at t = {k * step_s:.2f} s in {scenario.name!r}: it returned {name}={int(values[j, k])}; "
                f"allowed: mode in {sorted(MODE_CODES)} (Mode), status in {sorted(STATUS_CODES)} (SolverStatus), "
                "iterations >= 0"
            )


def _nonfinite_state(scenario: Scenario, x: np.ndarray, v: np.ndarray, a: np.ndarray, time_s: float) -> SimulationError:
    bad = ~(np.isfinite(x) & np.isfinite(v) & np.isfinite(a))
    vehicle = int(np.flatnonzero(bad)[0])
    plant = scenario.followers[vehicle - 1].plant if vehicle else "the imposed leader"
    return SimulationError(
        f"vehicle {vehicle} has a non-finite state (x={x[vehicle]!r}, v={v[vehicle]!r}, a={a[vehicle]!r}) "
        f"at t = {time_s:.2f} s in {scenario.name!r} (plant: {plant!r})"
    )


def simulate(
    scenario: Scenario,
    *,
    rng: np.random.Generator | None = None,
    progress: bool | TextIO = False,
) -> Result:
    """Run ``scenario`` and return its :class:`~cacc_mpc.result.Result`.

    ``rng`` replaces the generator seeded by ``scenario.seed``; ``progress=True`` (or a text
    stream) prints a progress bar to stderr (or that stream). A controller that returns a
    non-finite command, or a state that turns non-finite, stops the run with a
    :class:`~cacc_mpc.errors.SimulationError` naming the vehicle, the time and the controller.
    So does a controller that breaks the contract of :class:`~cacc_mpc.controllers.Command`:
    something else returned, an acceleration that is not a number, a mode, status or
    iteration count that does not fit its integer column, diagnostics of the wrong length;
    a mode or status that fits but is no :class:`~cacc_mpc.controllers.Mode` /
    :class:`~cacc_mpc.controllers.SolverStatus` code, or a negative iteration count, is found
    in the recorded columns after the run (one vectorised check instead of one per command)
    and reported with the time of its first sample.
    """
    if not isinstance(scenario, Scenario):
        raise ConfigTypeError(f"simulate() needs a Scenario, got {type(scenario).__name__}")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ConfigTypeError(f"simulate(rng=...) must be a numpy.random.Generator or None, got {rng!r}")
    if not isinstance(progress, bool) and not callable(getattr(progress, "write", None)):
        raise ConfigTypeError(f"simulate(progress=...) must be a bool or a text stream, got {progress!r}")
    wall_start = time.perf_counter()
    rng = np.random.default_rng(scenario.seed) if rng is None else rng
    channel_rng, radar_rng = rng.spawn(2)

    dt = scenario.step_s
    n_steps = scenario.n_steps
    followers = scenario.followers
    nf = len(followers)
    n = nf + 1

    # leader trajectory, imposed exactly
    lead = scenario.leader
    lead_x, lead_v, lead_a = leader_trajectory(lead.profile, lead.initial_position_m, np.arange(n_steps) * dt)
    visible_step = math.ceil(min(lead.visible_from_s / dt, n_steps) - 1e-9)  # a leader appearing after the end

    # initial state: x, v, a, command; row 0 the leader
    length = np.array([lead.length_m] + [f.length_m for f in followers])
    x, v, a = np.empty(n), np.empty(n), np.empty(n)
    x[0], v[0], a[0] = lead_x[0], lead_v[0], lead_a[0]
    for i, f in enumerate(followers, start=1):
        x[i] = x[i - 1] - length[i - 1] - f.initial_gap_m
        v[i] = f.initial_speed_mps
        a[i] = f.initial_accel_mps2
    cmd = np.zeros(n)
    cmd[0] = lead_a[0]

    plants = PlantGroups([f.plant for f in followers], dt, v[1:], a[1:])
    controllers = [
        f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt)) for i, f in enumerate(followers, 1)
    ]
    for c in controllers:
        c.reset()
    ctrl_period = [round(f.controller.sample_period_s / dt) for f in followers]
    observations = [Observation(set_speed_mps=f.set_speed_mps) for f in followers]
    held = [Command(float(f.initial_accel_mps2), Mode.SPEED) for f in followers]
    faults = scenario.faults
    network = V2VNetwork(
        scenario.channel,
        {(lc.sender, lc.receiver): lc.channel for lc in scenario.link_channels},
        n,
        n_steps,
        dt,
        channel_rng,
        tuple(f for f in faults if isinstance(f, V2VOutage)),
    )
    sensors = SensorSuite(scenario.radar, scenario.grip, scenario.road, n, n_steps, dt, radar_rng, faults)
    solver_faults = [
        [(f.start_s, f.end_s) for f in faults if isinstance(f, SolverFault) and f.vehicle == i] for i in range(1, n)
    ]
    recorder = Recorder(n, n_steps, [type(f.controller).diagnostic_signals for f in followers], plants.signal_names)
    logs_more = [bool(type(f.controller).diagnostic_signals) for f in followers]
    length_f = length.tolist()
    out: TextIO | None = (sys.stderr if progress is True else progress) or None
    progress_every = max(1, n_steps // 50)
    collisions: list[Collision] = []
    mode_vec = [Mode.IMPOSED] + [0] * nf
    status_vec = [0] * n

    for k in range(n_steps):
        t = k * dt
        # 1. sense: grip under each car, true gaps (radar per follower below)
        sensors.sense_grip(x, a, t)
        gap = x[:-1] - length[:-1] - x[1:]
        rrate = v[:-1] - v[1:]
        xl, vl, al = x.tolist(), v.tolist(), a.tolist()
        gl, rl, muh = gap.tolist(), rrate.tolist(), sensors.mu_estimate.tolist()

        # 2. deliver messages
        network.deliver(k)

        # 3. control
        for j in range(nf):
            if k % ctrl_period[j]:
                continue
            i = j + 1
            obs = observations[j]
            obs.time_s, obs.position_m, obs.speed_mps, obs.accel_mps2 = t, xl[i], vl[i], al[i]
            if i == 1 and k < visible_step:
                obs.range_m = obs.range_rate_mps = NAN
            else:
                obs.range_m, obs.range_rate_mps = sensors.radar(k, j, gl[j], rl[j])
            obs.target_id = -1 if obs.range_m != obs.range_m else i - 1
            obs.preceding_msg = network.preceding_inbox[i]
            obs.leading_msg = network.leading_inbox[i]
            obs.mu_estimate = muh[i]
            if solver_faults[j]:
                obs.solver_fault = any(start <= t < end for start, end in solver_faults[j])
            command = controllers[j].step(obs)
            try:  # costs nothing until a controller returns something without a numeric accel_mps2
                finite = math.isfinite(command.accel_mps2)
            except (AttributeError, TypeError):
                raise _broken_contract(scenario, i, t, controllers[j], command) from None
            if not finite:
                raise _nonfinite_command(scenario, i, t, command)
            held[j] = command
            cmd[i] = command.accel_mps2
            mode_vec[i] = command.mode
            status_vec[i] = command.status
            if (
                logs_more[j]
                or command.iterations
                or command.solve_time_s == command.solve_time_s
                or command.diagnostics
            ):
                try:  # an iteration count beyond int32 or diagnostics of the wrong length raise here
                    if not logs_more[j] and command.diagnostics:
                        raise ValueError("diagnostics from a controller that declares none")
                    recorder.controller_sample(j, k, command)
                except (TypeError, ValueError, OverflowError) as err:
                    raise _broken_contract(scenario, i, t, controllers[j], command) from err

        # 4. broadcast: state, held command and plan (a leader not yet in the lane is not heard)
        for s in network.broadcasting(k):
            if s == 0:
                network.send(0, None if k < visible_step else V2VMessage(0, t, xl[0], vl[0], al[0], al[0], length_f[0]))
            else:
                hc = held[s - 1]
                network.send(s, V2VMessage(s, t, xl[s], vl[s], al[s], hc.accel_mps2, length_f[s], hc.plan))

        # 5. record
        ages = network.preceding_ages_s(t)
        ages[0] = NAN
        try:  # a mode or status that is not a small integer fails here (int8 columns)
            recorder.sample(k, (x, v, a, cmd), gap, rrate, sensors.mu, sensors.mu_estimate, ages, mode_vec, status_vec)
        except (TypeError, ValueError, OverflowError) as err:
            j = next((j for j in range(nf) if not _valid_codes(held[j])), None)
            if j is None:
                raise
            raise _broken_contract(scenario, j + 1, t, controllers[j], held[j]) from err
        if k < visible_step:
            recorder.hide_leader(k)
        if out is not None and k % progress_every == 0:
            _progress_bar(out, scenario.name, k, n_steps, t)

        # 6. integrate; the leader takes its imposed state; a gap <= 0 is a collision
        if k == n_steps - 1:
            break
        recorder.plant_sample(k, plants.step(x[1:], v[1:], a[1:], cmd[1:], sensors.mu[1:]))
        x[0], v[0], a[0] = lead_x[k + 1], lead_v[k + 1], lead_a[k + 1]
        cmd[0] = a[0]
        new_gap = x[:-1] - length[:-1] - x[1:]
        if not (new_gap > 0.0).all():  # a collision, or a non-finite state (NaN > 0 is False)
            if not (np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(a).all()):
                raise _nonfinite_state(scenario, x, v, a, (k + 1) * dt)
            if k + 1 < visible_step:
                new_gap[0] = 1.0
            hits = np.flatnonzero(new_gap <= 0.0).tolist()
            if hits:
                collisions += [Collision(float((k + 1) * dt), hit + 1, hit) for hit in hits]
                recorder.final_state(k + 1, x, v, a, new_gap)
                break

    if out is not None:
        out.write("\n")
        out.flush()
    _check_recorded_codes(scenario, recorder, controllers, dt)
    return Result(
        scenario_name=scenario.name,
        time_s=np.arange(n_steps) * dt,
        mode=recorder.mode,
        solver_status=recorder.solver_status,
        iterations=recorder.iterations,
        diagnostics=recorder.diagnostics(),
        plant_signals=recorder.plant_signals(),
        vehicle_length_m=length,
        controller_names=("imposed", *tuple(f.controller.name for f in followers)),
        collisions=tuple(collisions),
        wall_time_s=time.perf_counter() - wall_start,
        metadata={
            "seed": scenario.seed,
            "step_s": dt,
            "time_gap_s": [math.nan] + [f.controller.time_gap_s for f in followers],
            "standstill_gap_m": [math.nan] + [getattr(f.controller, "standstill_gap_m", math.nan) for f in followers],
            "plants": ["imposed", *(f.plant.name for f in followers)],
        },
        **recorder.arrays,
    )
