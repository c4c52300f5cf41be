"""The simulation loop: the one place that owns the tick order.

For every plant step k (t_k = k·Δt, Δt = ``scenario.step_s``):

1. **sense** — radar (gap and range rate to the vehicle directly ahead in the lane,
   :class:`~cacc_mpc.lane.Lane`, range-limited, with optional noise and dropout), ego INS,
   grip estimate μ̂ (:class:`~cacc_mpc.sensors.SensorSuite`);
2. **deliver messages** — every V2V message whose arrival time has come is put in its
   receiver's inbox (the newest by send time is kept per sender;
   :class:`~cacc_mpc.channel.V2VNetwork`);
3. **control** — each follower whose sample instant it is (k multiple of its
   ``sample_period_s``/Δt) gets an :class:`~cacc_mpc.controllers.Observation` and returns a
   :class:`~cacc_mpc.controllers.Command`; between samples the command is held (ZOH);
4. **broadcast** — each connected vehicle whose broadcast instant it is sends its state, its
   held command and its plan (if any); a vehicle is silent until it enters the lane, and
   keeps sending after it leaves it (it stays in the radio network);
5. **record** — state at t_k and the command computed at t_k go into column k
   (:class:`~cacc_mpc.result.Recorder`);
6. **integrate** — the plants (:mod:`cacc_mpc.plants`, any registered plant, mixed plants
   allowed) advance to t_{k+1} under the held commands and the road μ;
   the leader takes its imposed state at t_{k+1}; the lane applies the entries and exits of
   step k + 1 (who is ahead of whom, :mod:`cacc_mpc.lane`, and the V2V inboxes with it); a
   gap ≤ 0 to the vehicle ahead in the lane is a collision: it is recorded (time,
   vehicles) and the run stops there (later samples stay NaN).

Randomness (:mod:`cacc_mpc.streams`): every random quantity has its own stream, keyed by
``scenario.seed`` and what it belongs to — each link's latency and loss, each sender's
broadcast phase, each radar's range noise, range-rate noise and dropouts — all drawn before
the run (none in the loop). The same seed gives the same run, bit for bit; and because no
stream depends on another or on how much of it is drawn, runs that differ in the platoon's
size, the duration or one link's channel share every other draw (common random numbers, for
paired comparisons of settings). An explicit ``rng`` stands for the seed it draws once,
``rng.integers(2**63)``, recorded as ``metadata["seed"]``.

The loop knows no controller, plant or scenario by name. What a scenario adds (a car cutting
in, one leaving the lane, a merge) lives in the lane (:attr:`~cacc_mpc.scenario.Scenario.in_lane_from_s`,
:attr:`~cacc_mpc.scenario.Scenario.in_lane_until_s`), the one place that answers who is
ahead of whom; an injected
solver failure (:class:`~cacc_mpc.faults.SolverFault`) goes only to a controller that has a
solver, which says so by its method ``inject_solver_fault(active)``
(:class:`~cacc_mpc.controllers.base.SolverFaultTarget`), called when the fault starts and ends.
"""

from __future__ import annotations

import functools
import math
import operator
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO, cast

import numpy as np

from .channel import Plan, V2VMessage, V2VNetwork, lying_message
from .constants import GRAVITY_MPS2
from .controllers.base import (
    BatchInputs,
    BatchLaw,
    Command,
    Controller,
    ControllerContext,
    Mode,
    Observation,
    SolverStatus,
    spacing_policy,
)
from .errors import ConfigError, ConfigTypeError, SimulationError
from .faults import LyingMessages, SolverFault, V2VOutage
from .lane import NONE, Lane, steps_of
from .leader import leader_command_mps2, leader_trajectory
from .plants import PlantGroups
from .result import Collision, Recorder, Result
from .scenario import Scenario, declarations, initial_positions_m
from .sensors import SensorSuite
from .streams import RandomStreams

NAN = math.nan
INF = math.inf
MODE_CODES = frozenset(int(m) for m in Mode)
STATUS_CODES = frozenset(int(s) for s in SolverStatus)
MAX_ITERATIONS = 2**31 - 1
"""Largest iteration count a command may report (``Result.iterations`` is int32; a larger
count overflows the recorder, which the loop turns into a contract error)."""
BATCH_MIN_FOLLOWERS = 8
"""Fewest consecutive followers the loop steps as one batch (:class:`~cacc_mpc.controllers.base.BatchLaw`):
a batch costs a fixed dozen NumPy calls per instant, which beats calling each follower's
``step`` from about seven or eight followers on (CTG, measured side by side in one process,
``docs/loop_speed.md``); smaller runs step each follower, with the same commands."""
MAX_SCHEDULE_STEPS = 10_000
"""Longest cycle of sample instants precomputed (the least common multiple of the
controllers' periods in steps); a longer one is worked out step by step."""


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
        f"finite accel_mps2, an integer mode in {sorted(MODE_CODES)} (Mode), an integer status in "
        f"{sorted(STATUS_CODES)} (SolverStatus), an integer 0 <= iterations <= {MAX_ITERATIONS} and diagnostics of "
        f"length {n_diag} ({', '.join(type(config).diagnostic_signals) or 'none declared'}), a mapping of those "
        "names, or empty"
    )


def _valid_codes(command: Command) -> bool:
    """Whether ``command``'s mode, status and iteration count are integers (``int``, ``bool``,
    an ``IntEnum``, a NumPy integer: what ``operator.index`` takes; a float such as 2.999 is
    not, whatever its value) of the allowed codes and >= 0."""
    try:
        mode, status, iterations = (operator.index(v) for v in (command.mode, command.status, command.iterations))
    except TypeError:
        return False
    return mode in MODE_CODES and status in STATUS_CODES and iterations >= 0


def _outside(codes: np.ndarray, allowed: frozenset[int]) -> np.ndarray:
    """Where the int8 ``codes`` are not in ``allowed``: a lookup in a table of the 256 byte
    values (what ``~np.isin`` gives, without its sort)."""
    table = np.ones(256, dtype=bool)
    table[[code % 256 for code in allowed]] = False  # -1 is byte 255, as the uint8 view reads it
    return table[codes.view(np.uint8)]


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
        bad = values < 0 if allowed is None else _outside(values, allowed)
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


_Member = tuple[int, int, Observation, Callable[[Observation], Command], bool, bool]
"""What the control phase needs of a follower: its index j, its vehicle j + 1, its
observation, its controller's ``step``, whether a solver fault is scheduled for it, whether
it declares diagnostics."""


class _Batch:
    """A run of consecutive followers ``lo ≤ j < hi`` of one controller class and one sample
    period whose class steps them at once (:class:`~cacc_mpc.controllers.base.BatchLaw`)."""

    def __init__(self, law: BatchLaw, members: list[_Member], period: int) -> None:
        self.law = law
        self.members = members
        self.period = period
        self.lo, self.hi = members[0][0], members[-1][0] + 1
        self.vehicles = slice(self.lo + 1, self.hi + 1)
        self.zeros = [0] * len(members)
        self.whole = False
        """Whether the batch is every follower of the run (its inputs need no slicing)."""
        self.trues, self.falses = [True] * len(members), [False] * len(members)


def _batches(
    controllers: list[Controller], observations: list[Observation], members: list[_Member], periods: list[int]
) -> list[_Batch]:
    """The batches of a run: each maximal run of consecutive followers with the same
    controller class and sample period, none of them with a solver fault or declared
    diagnostics, whose class offers ``batch`` and accepts them (at least
    :data:`BATCH_MIN_FOLLOWERS`)."""
    out: list[_Batch] = []
    j, nf = 0, len(controllers)
    while j < nf:
        cls, period = type(controllers[j]), periods[j]
        end = j + 1
        while end < nf and type(controllers[end]) is cls and periods[end] == period:
            end += 1
        run = [m for m in members[j:end] if not (m[4] or m[5])]
        make = getattr(cls, "batch", None)
        if callable(make) and len(run) == end - j and end - j >= BATCH_MIN_FOLLOWERS:
            law = make(controllers[j:end], observations[j:end])
            if law is not None:
                out.append(_Batch(law, run, period))
                out[-1].whole = end - j == nf
        j = end
    return out


_Due = tuple[list[_Member], list[_Batch]]
"""The followers due at a step that step on their own, and the batches due."""


def _due_at(step: int, members: list[_Member], periods: list[int], batches: list[_Batch]) -> _Due:
    batched = {m[0] for b in batches for m in b.members}
    alone = [m for m, p in zip(members, periods, strict=True) if step % p == 0 and m[0] not in batched]
    return alone, [b for b in batches if step % b.period == 0]


def _sample_schedule(
    periods: list[int], members: list[_Member], batches: list[_Batch]
) -> tuple[int, list[_Due]] | None:
    """(cycle, what is due at each step of the cycle) for sample periods in steps; None if
    the cycle would exceed :data:`MAX_SCHEDULE_STEPS`."""
    cycle = math.lcm(*periods)
    if cycle > MAX_SCHEDULE_STEPS:
        return None
    return cycle, [_due_at(r, members, periods, batches) for r in range(cycle)]


def _fault_injectors(
    scenario: Scenario, controllers: list[Controller], time_s: np.ndarray
) -> list[tuple[Callable[[bool], Any], np.ndarray] | None]:
    """Per follower: how to tell its controller of a :class:`SolverFault` and the steps the
    faults cover (start ≤ t_k < end), or None for a follower without one. A controller with a
    solver has ``inject_solver_fault(active)``; one without it has nothing that could fail
    and never hears of the fault."""
    out: list[tuple[Callable[[bool], Any], np.ndarray] | None] = []
    for i, controller in enumerate(controllers, start=1):
        windows = [(f.start_s, f.end_s) for f in scenario.faults if isinstance(f, SolverFault) and f.vehicle == i]
        if not windows:
            out.append(None)
            continue
        inject = getattr(controller, "inject_solver_fault", None)
        if not callable(inject):  # a closed-form law: nothing that could fail
            out.append(None)
            continue
        active = np.zeros(time_s.shape, dtype=bool)
        for start, end in windows:
            active |= (time_s >= start) & (time_s < end)
        out.append((inject, active))
    return out


def _hears_predecessor_at_start(scenario: Scenario, ahead: list[int]) -> list[bool]:
    """For each follower: whether a V2V link from the vehicle ahead of it at the first step
    reaches it (a link of :attr:`~cacc_mpc.scenario.Scenario.v2v_links` that no
    ``link_channels`` override switches off)."""
    off = {(lc.sender, lc.receiver) for lc in scenario.link_channels if not lc.channel.enabled}
    links = set(scenario.v2v_links) - off
    return [(ahead[i], i) in links for i in range(1, len(ahead))]


class _Run:
    """The state of one run and its six phases (one method each, called once per step)."""

    def __init__(self, scenario: Scenario, streams: RandomStreams) -> None:
        self.scenario = scenario
        self.streams = streams
        self.dt = dt = scenario.step_s
        self.n_steps = n_steps = scenario.n_steps
        followers = scenario.followers
        self.nf = nf = len(followers)
        n = nf + 1
        self.time_s = np.arange(n_steps) * dt

        # the leader's trajectory, imposed exactly
        lead = scenario.leader
        lead_x, lead_v, lead_a = leader_trajectory(lead.profile, lead.initial_position_m, self.time_s, lead.lag_s)
        self.lead_x, self.lead_v, self.lead_a = lead_x.tolist(), lead_v.tolist(), lead_a.tolist()
        # its command: the acceleration itself (lag-free), or what a car's lower level follows
        lead_cmd = lead_a if lead.lag_s is None else leader_command_mps2(lead.profile, self.time_s, lead.lag_s)
        self.lead_cmd = lead_cmd.tolist()

        # the state (rows x, v, a, command; column 0 the leader): x, v, a and cmd are views
        self.length = np.array([lead.length_m] + [f.length_m for f in followers])
        self.length_list = self.length.tolist()
        self.state = np.empty((4, n))
        self.x, self.v, self.a, self.cmd = self.state
        self.x[0], self.v[0], self.a[0] = lead_x[0], lead_v[0], lead_a[0]
        for i, f in enumerate(followers, start=1):
            self.x[i] = self.x[i - 1] - self.length[i - 1] - f.initial_gap_m
            self.v[i] = f.initial_speed_mps
            self.a[i] = f.initial_accel_mps2
        self.cmd[:] = 0.0
        self.cmd[0] = lead_cmd[0]
        self.lists: list[list[float]] = self.state.tolist()
        self.lane = lane = Lane(
            steps_of(scenario.in_lane_from_s, dt, n_steps),
            steps_of(scenario.in_lane_until_s, dt, n_steps),
            n_steps,
            initial_positions_m(scenario),
        )
        self.ranges: list[float] = []
        self.rates: list[float] = []
        self.range_array = self.rate_array = np.empty(0)
        """The radar readings as arrays, when the run has batches (:meth:`sense`)."""

        self.plants = PlantGroups([f.plant for f in followers], dt, self.v[1:], self.a[1:])
        hears = _hears_predecessor_at_start(scenario, lane.ahead)
        self.controllers: list[Controller] = [
            f.controller.build(ControllerContext(i, f.length_m, f.plant.lag_s, dt, scenario.radar, hears[i - 1]))
            for i, f in enumerate(followers, 1)
        ]
        for c in self.controllers:
            c.reset()
        self.steps = [c.step for c in self.controllers]
        self.periods = [round(f.controller.sample_period_s / dt) for f in followers]
        self.observations = [Observation(set_speed_mps=f.set_speed_mps) for f in followers]
        self.held = [Command(float(f.initial_accel_mps2), Mode.SPEED) for f in followers]
        self.injectors = _fault_injectors(scenario, self.controllers, self.time_s)
        self.lies: list[list[LyingMessages]] = [
            [f for f in scenario.faults if isinstance(f, LyingMessages) and f.sender == s] for s in range(n)
        ]
        """Each vehicle's :class:`~cacc_mpc.faults.LyingMessages` faults (its broadcasts distorted)."""
        self.injected = [False] * nf
        self.network = V2VNetwork(
            scenario.channel,
            {(lc.sender, lc.receiver): lc.channel for lc in scenario.link_channels},
            n,
            n_steps,
            dt,
            streams,
            tuple(f for f in scenario.faults if isinstance(f, V2VOutage)),
            scenario.v2v_links,
            lane.ahead,
        )
        self.sensors = SensorSuite(
            scenario.radar, scenario.grip, scenario.road, n, n_steps, dt, streams, scenario.faults,
            scenario.in_lane_from_s, lane,
        )  # fmt: skip
        diagnostic_signals = [type(f.controller).diagnostic_signals for f in followers]
        self.recorder = Recorder(n, n_steps, diagnostic_signals, self.plants.signal_names)
        if self.sensors.constant:
            self.recorder.constant_grip = (self.sensors.mu.copy(), self.sensors.mu_estimate.copy())
        self.logs_more = [bool(names) for names in diagnostic_signals]
        self.members: list[_Member] = [
            (j, j + 1, self.observations[j], self.steps[j], self.injectors[j] is not None, self.logs_more[j])
            for j in range(nf)
        ]
        self.batches = _batches(self.controllers, self.observations, self.members, self.periods)
        self.batched = [False] * n
        """Whether vehicle i's held command came from its batch (then it is ``cmd[i]``, with no plan)."""
        self.schedule = _sample_schedule(self.periods, self.members, self.batches)
        self._targets = np.arange(nf)
        self.collisions: list[Collision] = []
        self.mode = [int(Mode.IMPOSED)] + [0] * nf
        self.status = [0] * n
        self._followers = (self.x[1:], self.v[1:], self.a[1:], self.cmd[1:])
        self.in_arrays = bool(self.batches)
        """Whether the gaps and the radar readings are worked out as arrays (for the batches;
        the followers that step on their own get them as floats)."""
        self._chain_gap_parts = (self.x[:-1], self.length[:-1], self.x[1:])
        self.gaps: list[float] | np.ndarray = self._gaps()
        self._mu = self.sensors.mu
        self._mu_followers = self._mu[1:]

    def _gaps(self) -> list[float] | np.ndarray:
        """True bumper gaps x_a − L_a − x_i of the followers to the vehicle a ahead of each in
        the lane (∞: none, or not in the lane), from the state as floats (an array when
        :attr:`in_arrays` and the lane is in the rows' order: the same operations)."""
        x, length, lane = self.lists[0], self.length_list, self.lane
        if lane.chain and self.in_arrays:
            front, front_length, behind = self._chain_gap_parts
            return front - front_length - behind
        if lane.chain:  # vehicle i behind i − 1 for every follower
            return [x[j] - length[j] - x[j + 1] for j in range(self.nf)]
        return [INF if a == NONE else x[a] - length[a] - x[i] for i, a in enumerate(lane.ahead[1:], start=1)]

    # 1. sense --------------------------------------------------------------------------
    def sense(self, k: int, t: float) -> None:
        """The grip under each car and every follower's radar reading, from the state and the
        true gaps the integration left (as floats)."""
        self.sensors.sense_grip(self.x, self.a, t)
        if self.in_arrays:
            self.range_array, self.rate_array = self.sensors.radar_arrays(k, self.gaps, self.v)
        else:
            self.ranges, self.rates = self.sensors.radar_all(k, cast(list[float], self.gaps), self.lists[1])

    # 2. deliver messages ------------------------------------------------------------------
    def deliver(self, k: int) -> None:
        self.network.deliver(k)

    # 3. control -------------------------------------------------------------------------
    def due(self, k: int) -> _Due:
        """The followers whose sample instant step ``k`` is: those that step on their own,
        and the batches."""
        if self.schedule is not None:
            cycle, due = self.schedule
            return due[k % cycle]
        return _due_at(k, self.members, self.periods, self.batches)

    def control(self, k: int, t: float) -> None:
        alone, batches = self.due(k)
        if batches:
            alone = self._control_batches(batches, t, alone)
        if alone:
            if self.in_arrays:
                self.ranges, self.rates = self.range_array.tolist(), self.rate_array.tolist()
            self._control_each(alone, k, t)

    def _control_batches(self, batches: list[_Batch], t: float, alone: list[_Member]) -> list[_Member]:
        """Step every due batch; the members of a batch that declined this instant join
        ``alone`` (returned) to step on their own."""
        ranges, rates = self.range_array, self.rate_array
        targets = self._targets if self.lane.chain else np.array(self.lane.ahead[1:])
        speeds = self._followers[1]
        cmd, mode, status, batched = self.cmd, self.mode, self.status, self.batched
        for batch in batches:
            lo, hi, vehicles = batch.lo, batch.hi, batch.vehicles
            if batch.whole:
                inputs = BatchInputs(t, speeds, ranges, rates, targets)
            else:
                inputs = BatchInputs(t, speeds[lo:hi], ranges[lo:hi], rates[lo:hi], targets[lo:hi])
            out = batch.law.step(inputs)
            if out is None:
                batched[vehicles] = batch.falses
                alone = sorted(alone + batch.members)
                continue
            accel, modes = out
            if not math.isfinite(np.add.reduce(accel)) and not np.isfinite(accel).all():  # one reduction if all finite
                m = int(np.flatnonzero(~np.isfinite(accel))[0])
                raise _nonfinite_command(self.scenario, lo + m + 1, t, Command(float(accel[m]), int(modes[m])))
            cmd[vehicles] = accel
            mode[vehicles] = modes.tolist()
            status[vehicles] = batch.zeros
            batched[vehicles] = batch.trues
        return alone

    def _control_each(self, due: list[_Member], k: int, t: float) -> None:
        """Each due follower's own ``step`` on its observation."""
        xl, vl, al, _ = self.lists
        ranges, rates = self.ranges, self.rates
        muh = self.sensors.mu_estimate_list()
        network, ahead = self.network, self.lane.ahead
        preceding, leading = network.preceding_inbox, network.leading_inbox
        platoon_leader = network.platoon_leader_inbox
        held, cmd, mode, status = self.held, self.cmd, self.mode, self.status
        isnan, isfinite = math.isnan, math.isfinite
        batched = self.batched
        for j, i, obs, step, faulted, logs_more in due:
            obs.time_s = t
            obs.position_m = xl[i]
            obs.speed_mps = vl[i]
            obs.accel_mps2 = al[i]
            obs.range_m = r = ranges[j]
            obs.range_rate_mps = rates[j]
            obs.target_id = -1 if isnan(r) else ahead[i]
            obs.preceding_msg = preceding[i]
            obs.leading_msg = leading[i]
            obs.platoon_leader_msg = platoon_leader[i]
            obs.mu_estimate = muh[i]
            if faulted:
                self._inject(j, k)
            command = step(obs)
            try:  # costs nothing until a controller returns something without a numeric accel_mps2
                if not isfinite(command.accel_mps2):
                    raise _nonfinite_command(self.scenario, i, t, command)
            except (AttributeError, TypeError):
                raise _broken_contract(self.scenario, i, t, self.controllers[j], command) from None
            held[j] = command
            batched[i] = False
            cmd[i] = command.accel_mps2
            mode[i] = command.mode
            status[i] = command.status
            try:
                more = command.iterations or command.diagnostics or logs_more or not isnan(command.solve_time_s)
            except TypeError:  # a solve time that is no number: the recorder names it below
                more = True
            if more:
                self._log(j, k, t, command)

    def _inject(self, j: int, k: int) -> None:
        """Tell follower ``j``'s solver that a :class:`SolverFault` starts or ends at step ``k``."""
        injector = self.injectors[j]
        if injector is None:
            return
        inject, active = injector
        now = bool(active[k])
        if now != self.injected[j]:
            inject(now)
            self.injected[j] = now

    def _log(self, j: int, k: int, t: float, command: Command) -> None:
        """Record solve time, iterations and diagnostics of ``command`` (a contract error if
        they do not fit: an iteration count beyond int32, diagnostics of the wrong shape)."""
        try:
            if not self.logs_more[j] and command.diagnostics:
                raise ValueError("diagnostics from a controller that declares none")
            self.recorder.controller_sample(j, k, command)
        except (TypeError, ValueError, OverflowError) as err:
            raise _broken_contract(self.scenario, j + 1, t, self.controllers[j], command) from err

    # 4. broadcast -----------------------------------------------------------------------
    def broadcast(self, k: int, t: float) -> None:
        """State, held command and plan of every connected vehicle whose broadcast instant it
        is (the leader's command: its acceleration if it is lag-free, what its lower level
        follows if it is a car, :func:`~cacc_mpc.leader.leader_command_mps2`; a vehicle is
        silent until it enters the lane and keeps sending after it has left it)."""
        senders = self.network.broadcasting(k)
        if senders:
            self.network.send_all(senders, self._messages(senders, k, t))

    def _messages(self, senders: list[int], k: int, t: float) -> list[V2VMessage | None]:
        """What each of ``senders`` broadcasts at step ``k`` (None: silent, not yet in the
        lane): the one place a message is built, with what the sender declares it may still
        do (:attr:`declared`: its braking limit on this road, within −μ̂ g where its
        controller's limit follows the grip, and its lag)."""
        xl, vl, al, cl = self.lists
        entry_step, batched, cmd, held = self.lane.entry_step, self.batched, self.cmd, self.held
        declared, length, lies = self.declared, self.length_list, self.lies
        muh: list[float] | None = None
        out: list[V2VMessage | None] = []
        for s in senders:
            if k < entry_step[s]:
                out.append(None)
                continue
            if s == 0:
                msg = V2VMessage(0, t, xl[0], vl[0], al[0], cl[0], length[0], None, NAN, declared[0][1])
            else:
                if batched[s]:
                    accel_cmd, plan = float(cmd[s]), None
                else:
                    command = held[s - 1]
                    accel_cmd, plan = command.accel_mps2, command.plan
                floor, lag, road_limited = declared[s]
                if road_limited:
                    if muh is None:
                        muh = self.sensors.mu_estimate_list()
                    limit = max(floor, -GRAVITY_MPS2 * muh[s])
                else:
                    limit = floor
                msg = V2VMessage(s, t, xl[s], vl[s], al[s], accel_cmd, length[s], plan, limit, lag)
            for lie in lies[s]:  # a LyingMessages fault of this sender
                if lie.start_s <= t < lie.end_s:
                    msg = lying_message(msg, lie)
            out.append(msg)
        return out

    @functools.cached_property
    def declared(self) -> list[tuple[float, float, bool]]:
        """(braking limit [m/s²], lag [s], limit within −μ̂ g) of every vehicle's messages
        (:func:`~cacc_mpc.scenario.declarations`)."""
        return declarations(self.scenario)

    # 5. record --------------------------------------------------------------------------
    def record(self, k: int, t: float) -> None:
        sensors = self.sensors
        try:  # a mode or status that is not a small integer fails here (int8 columns)
            self.recorder.sample(
                k, self.state, sensors.mu, sensors.mu_estimate, self.network.preceding_send_time_s, self.mode,
                self.status,
            )  # fmt: skip
        except (TypeError, ValueError, OverflowError) as err:
            j = next((j for j in range(self.nf) if not _valid_codes(self.held[j])), None)
            if j is None:
                raise
            raise _broken_contract(self.scenario, j + 1, t, self.controllers[j], self.held[j]) from err

    # 6. integrate -----------------------------------------------------------------------
    def integrate(self, k: int) -> bool:
        """Advance to step k + 1; False when the run stops there (a collision)."""
        x, v, a = self.x, self.v, self.a
        if self.sensors.mu is not self._mu:  # a road whose μ varies gives a new array each step
            self._mu = self.sensors.mu
            self._mu_followers = self._mu[1:]
        signals = self.plants.step(*self._followers, self._mu_followers)
        if signals:
            self.recorder.plant_sample(k, signals)
        x[0], v[0], a[0] = self.lead_x[k + 1], self.lead_v[k + 1], self.lead_a[k + 1]
        self.cmd[0] = self.lead_cmd[k + 1]
        self.lists = lists = self.state.tolist()
        lane = self.lane
        if lane.events and lane.update(k + 1, lists[0]):
            self.network.retarget(lane.ahead)
        self.gaps = gaps = self._gaps()
        lead_ahead = lane.ahead[0]
        if isinstance(gaps, np.ndarray):
            if np.minimum.reduce(gaps) > 0.0 and lead_ahead == NONE:  # a NaN gap fails the test
                return True
        elif min(gaps) > 0.0 and not math.isnan(sum(gaps)) and lead_ahead == NONE:  # min() may pass over a NaN
            return True
        # a collision, or a non-finite state
        if not (np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(a).all()):
            raise _nonfinite_state(self.scenario, x, v, a, (k + 1) * self.dt)
        ahead = lane.ahead
        hits = [(j + 1, ahead[j + 1]) for j, g in enumerate(gaps) if g <= 0.0]
        if lead_ahead != NONE and lists[0][lead_ahead] - self.length_list[lead_ahead] - lists[0][0] <= 0.0:
            hits.insert(0, (0, lead_ahead))  # the imposed leader drove into the car ahead of it
        if not hits:
            return True
        self.collisions += [Collision(float((k + 1) * self.dt), behind, front) for behind, front in hits]
        self.recorder.final_state(k + 1, self.state)
        return False

    def result(self, wall_start: float) -> Result:
        scenario, recorder = self.scenario, self.recorder
        _check_recorded_codes(scenario, recorder, self.controllers, self.dt)
        policy = [(NAN, NAN)] + [spacing_policy(f.controller) for f in scenario.followers]
        time_gap_s, standstill_gap_m = (np.array(column) for column in zip(*policy, strict=True))
        segments = self.lane.segments(recorder.last_step)
        arrays: dict[str, Any] = recorder.arrays(self.length, segments)
        dynamic: dict[str, Any] = (
            {} if self.lane.static and self.lane.chain else {"lane_segments": [list(s) for s in segments]}
        )
        spans = list(zip(scenario.in_lane_from_s, scenario.in_lane_until_s, strict=True))
        if any(a > 0.0 or math.isfinite(b) for a, b in spans):  # JSON has no ∞: None for "never leaves"
            dynamic["in_lane_s"] = [[a, b if math.isfinite(b) else None] for a, b in spans]
        return Result(
            scenario_name=scenario.name,
            time_s=self.time_s,
            mode=np.ascontiguousarray(recorder.mode),
            solver_status=np.ascontiguousarray(recorder.solver_status),
            iterations=recorder.iterations,
            msg_age_s=recorder.message_ages_s(self.time_s),
            diagnostics=recorder.diagnostics(),
            plant_signals=recorder.plant_signals(),
            vehicle_length_m=self.length,
            controller_names=("imposed", *tuple(f.controller.name for f in scenario.followers)),
            collisions=tuple(self.collisions),
            wall_time_s=time.perf_counter() - wall_start,
            time_gap_s=time_gap_s,
            standstill_gap_m=standstill_gap_m,
            metadata={
                "seed": self.streams.entropy,
                "step_s": self.dt,
                "time_gap_s": time_gap_s.tolist(),
                "standstill_gap_m": standstill_gap_m.tolist(),
                "plants": ["imposed", *(f.plant.name for f in scenario.followers)],
                "leader_lag_s": None if scenario.leader.lag_s is None else float(scenario.leader.lag_s),
                **dynamic,
            },
            **arrays,
        )


def simulate(
    scenario: Scenario,
    *,
    rng: np.random.Generator | None = None,
    progress: bool | TextIO = False,
    record_plans: bool = False,
) -> Result:
    """Run ``scenario`` and return its :class:`~cacc_mpc.result.Result`.

    ``rng`` replaces ``scenario.seed`` by its one draw ``rng.integers(2**63)`` (the root of
    every random stream, :mod:`cacc_mpc.streams`; recorded as ``metadata["seed"]``, so that
    ``replace(scenario, seed=result.metadata["seed"])`` repeats the run); ``progress=True`` (or a text
    stream) prints a progress bar to stderr (or that stream). A controller that returns a
    non-finite command, or a state that turns non-finite, stops the run with a
    :class:`~cacc_mpc.errors.SimulationError` naming the vehicle, the time and the controller.
    So does a controller that breaks the contract of :class:`~cacc_mpc.controllers.Command`:
    something else returned, an acceleration that is not a number, a mode, status or
    iteration count that is not an integer (a float is refused, not truncated: mode 2.999
    would be recorded as 2 and iterations −0.5 as 0) or does not fit its integer column,
    diagnostics of the wrong length
    (or a mapping without exactly the declared names); a mode or status that fits but is no
    :class:`~cacc_mpc.controllers.Mode` / :class:`~cacc_mpc.controllers.SolverStatus` code,
    or a negative iteration count, is found in the recorded columns after the run (one
    vectorised check instead of one per command) and reported with the time of its first
    sample.

    ``record_plans=True`` keeps every new plan a controller returns (an MPC's predicted
    accelerations, :class:`~cacc_mpc.channel.Plan`, the one it broadcasts over V2V) in
    ``Result.plans`` (vehicle → its plans in time order), for
    :func:`cacc_mpc.plotting.plot_mpc_plan`; off by default (an 8-car MPC run holds 24 000
    plans).
    """
    if not isinstance(record_plans, bool):
        raise ConfigTypeError(f"simulate(record_plans=...) must be a bool, got {record_plans!r}")
    if not isinstance(scenario, Scenario):
        raise ConfigTypeError(f"simulate() needs a Scenario, got {type(scenario).__name__}")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ConfigTypeError(f"simulate(rng=...) must be a numpy.random.Generator or None, got {rng!r}")
    if not isinstance(progress, bool) and not callable(getattr(progress, "write", None)):
        raise ConfigTypeError(f"simulate(progress=...) must be a bool or a text stream, got {progress!r}")
    if getattr(progress, "closed", False) is True:  # writing would raise ValueError mid-run
        raise ConfigError(f"simulate(progress=...) is a closed stream: {progress!r}")
    wall_start = time.perf_counter()
    run = _Run(scenario, RandomStreams(scenario.seed) if rng is None else RandomStreams.from_generator(rng))
    return run_loop(run, progress, wall_start, record_plans=record_plans)


def run_loop(run: _Run, progress: bool | TextIO, wall_start: float, *, record_plans: bool = False) -> Result:
    """Step ``run`` through its six phases to the end (or a collision) and return its result.

    The one loop of the package: :func:`simulate` runs it on a :class:`_Run`; a co-simulation
    backend (:mod:`cacc_mpc.cosim`) runs it on a subclass whose ``_gaps`` asks the other
    simulator who is ahead of each car and at what gap (every phase stays the same).
    ``record_plans``: as :func:`simulate` takes it."""
    scenario = run.scenario
    out: TextIO | None = (sys.stderr if progress is True else progress) or None
    every = max(1, run.n_steps // 50)
    sense, deliver, control, broadcast, record, integrate = (
        run.sense, run.deliver, run.control, run.broadcast, run.record, run.integrate,
    )  # fmt: skip
    dt, last = run.dt, run.n_steps - 1
    plans: dict[int, list[Plan]] = {}
    for k in range(run.n_steps):
        t = k * dt
        sense(k, t)
        deliver(k)
        control(k, t)
        if record_plans:
            _keep_new_plans(plans, run.held)
        broadcast(k, t)
        record(k, t)
        if out is not None and k % every == 0:
            _progress_bar(out, scenario.name, k, run.n_steps, t)
        if k == last or not integrate(k):
            break
    if out is not None:
        out.write("\n")
        out.flush()
    result = run.result(wall_start)
    result.plans = {i: tuple(p) for i, p in plans.items()}
    return result


def _keep_new_plans(plans: dict[int, list[Plan]], held: list[Command]) -> None:
    """Append each follower's held plan to ``plans`` (row → plans) when it is a new one."""
    for j, command in enumerate(held):
        plan = command.plan
        if plan is not None:
            kept = plans.setdefault(j + 1, [])
            if not kept or kept[-1] is not plan:
                kept.append(plan)
