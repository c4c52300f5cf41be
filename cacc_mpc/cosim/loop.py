"""The co-simulation loop: our platoon driven by our harness inside a SUMO network.

Our controllers, plants, sensors and 5G channel drive the platoon's vehicles; SUMO drives
everyone else (its car-following and lane-change models). The loop is the harness's own
(:func:`cacc_mpc.simulation.run_loop`, the six phases of :mod:`cacc_mpc.simulation`); what
changes is where the answer to "who is ahead of each car, at what gap" comes from
(:meth:`_CoRun._gaps`). At every plant step k → k + 1 (Δt = ``scenario.step_s``):

1. our plants integrate to t_{k+1} (phase 6 of the harness);
2. each of our vehicles is placed at its realised position x_{k+1} (front bumper, along the
   platoon's lane) with ``vehicle.moveToXY``: SUMO moves a vehicle so controlled to that
   point in its next step instead of by its own model, so its position is ours exactly;
3. SUMO steps once (Δt, ballistic update, ``--step-method.ballistic``): its own vehicles
   react to the state of t_k, as ours do;
4. each of our vehicles gets its realised speed and acceleration (``setPreviousSpeed``):
   SUMO would otherwise take the mean speed over the step, Δx/Δt, and the acceleration of
   that — and SUMO's drivers behind our cars read these;
5. SUMO reports the vehicle ahead of each of our followers and the gap to it
   (``vehicle.getLeader``, which returns the bumper gap *minus the follower's minGap*: the
   minGap is added back). A vehicle of the platoon ahead is that row; a SUMO vehicle is a
   target with no V2V (its own target id, ``n + m`` for the m-th such vehicle seen, so a
   cut-in changes the controller's target as in the harness).

Speed mode 0 (no SUMO safety check clips a remote-controlled car) and lane-change mode 0
keep SUMO out of our cars' control; ``insertionChecks="none"`` lets SUMO insert a platoon at
gaps its own drivers would never accept (else SUMO skips such a vehicle without a word; the
loop checks that every one of ours is in after the first step, and that none leaves).

SUMO's clock runs one step ahead of ours (it inserts at its first step, 0 → Δt, without
moving): SUMO time t + Δt is our t. Positions: SUMO lane position = x + ``offset_m``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..errors import ConfigError, ConfigTypeError, SimulationError, check_nonnegative, check_positive
from ..lane import NONE
from ..leader import leader_trajectory
from ..result import Result
from ..scenario import Scenario, initial_positions_m
from ..simulation import _Run, run_loop
from ..streams import RandomStreams, Stream
from .backend import close, first_line, load_libsumo, start
from .network import Network, OnRamp, RingRoad, StraightRoad, build_network
from .traffic import HumanTraffic, traffic_xml

OUR_DECEL_MPS2 = 12.0
"""decel and emergencyDecel of our vehicles' SUMO types [m/s²]: above any braking of ours, so
that SUMO never limits a car we move (speed mode 0 and ``moveToXY`` bypass it anyway)."""
OUR_MIN_GAP_M = 2.5
"""minGap of our vehicles' SUMO types [m] (SUMO's default; getLeader's offset, added back)."""
UPSTREAM_M = 200.0
"""Road before the platoon's last car at t = 0 [m] (room for SUMO traffic behind it)."""
DOWNSTREAM_M = 300.0
"""Road after the leader's last position [m] (a straight road is made this much longer)."""


class CosimError(SimulationError):
    """The co-simulation stopped early (SUMO failed, a vehicle vanished): ``partial`` is the
    result up to the last complete step, marked ``metadata["incomplete"]`` with the reason."""

    def __init__(self, message: str, partial: Result | None = None) -> None:
        super().__init__(message)
        self.partial = partial


@dataclass
class CosimResult:
    """A co-simulation's outputs: our :class:`~cacc_mpc.result.Result` (gaps as SUMO reported
    them), SUMO's floating-car-data file (``fcd_path``: open it in sumo-gui or sumolib),
    the SUMO vehicles seen ahead of ours and the CPU seconds spent inside SUMO."""

    result: Result
    fcd_path: Path | None
    sumo_gap_m: np.ndarray
    """The gap SUMO reported from each follower to the vehicle ahead of it [m], vehicle ×
    step (row 0, the imposed leader, NaN; ∞: nothing within the look-ahead)."""
    foreign_targets: dict[str, int] = field(default_factory=dict)
    sumo_cpu_s: float = math.nan
    workdir: Path | None = None
    """Where SUMO's files are (None: a temporary folder, removed)."""


SUMO_SEED_BOUND = 2**31 - 1
"""SUMO's ``--seed`` is a non-negative C int: drawn below this bound."""


def sumo_id(i: int) -> str:
    """SUMO's id of row ``i`` of the platoon (0: the leader)."""
    return f"p{i}"


def placed_id(j: int) -> str:
    """SUMO's id of the ``j``-th human driver placed in the platoon's lane (``placed_humans``)."""
    return f"s{j}"


def draw_sumo_seed(seed: int) -> int:
    """SUMO's ``--seed`` of a run of seed ``seed``: one draw of our stream
    :attr:`~cacc_mpc.streams.Stream.SUMO_SEED` (so SUMO's traffic is as reproducible as our
    channel and radar, and independent of them)."""
    return int(RandomStreams(seed).generator(Stream.SUMO_SEED).integers(SUMO_SEED_BOUND))


class _CoRun(_Run):
    """The harness's run whose "who is ahead" is SUMO's answer (module docstring)."""

    def __init__(self, scenario: Scenario, streams: RandomStreams, session: _Session) -> None:
        self.session = session
        self.foreign: dict[str, int] = {}
        self.foreign_speed: dict[int, float] = {}
        self.sumo_gaps: list[list[float]] = []
        self.failure: str | None = None
        super().__init__(scenario, streams)

    # who is ahead: SUMO ----------------------------------------------------------------
    def _gaps(self) -> list[float]:
        s = self.session
        if self.sumo_gaps:  # after phase 6: our realised state into SUMO, one SUMO step
            s.push_and_step(self.lists)
        gaps, ahead, speeds = s.leaders(self.foreign)
        self.foreign_speed = speeds
        lane = self.lane
        lane_ahead = [NONE, *ahead]
        if lane.take_ahead(lane_ahead):
            if hasattr(self, "network"):  # V2V: only our vehicles send (a SUMO car is heard by nobody)
                self.network.retarget([a if a < len(lane_ahead) else NONE for a in lane_ahead])
        self.sumo_gaps.append(gaps)
        return gaps

    def sense(self, k: int, t: float) -> None:
        if not self.foreign_speed or all(a <= self.nf for a in self.lane.ahead):
            super().sense(k, t)
            return
        # a SUMO car ahead of one of ours: the radar measures it (its speed from SUMO)
        sensors, v = self.sensors, self.lists[1]
        sensors.sense_grip(self.x, self.a, t)
        ranges, rates = [], []
        for j, (g, a) in enumerate(zip(self.gaps, self.lane.ahead[1:], strict=True)):
            if a == NONE:
                ranges.append(math.nan)
                rates.append(math.nan)
                continue
            front_speed = v[a] if a <= self.nf else self.foreign_speed[a]
            # target row j (the row ahead, in the lane all run): SUMO has already said who is there
            r, rate = sensors.radar(k, j, g, front_speed - v[j + 1], j)
            ranges.append(r)
            rates.append(rate)
        self.ranges, self.rates = ranges, rates
        if self.in_arrays:  # the batched laws read the readings as arrays (simulation._Run.sense)
            self.range_array, self.rate_array = np.array(ranges), np.array(rates)

    def integrate(self, k: int) -> bool:
        try:
            return super().integrate(k)
        except _SumoFailure as err:
            self.failure = f"{err} at t = {(k + 1) * self.dt:.2f} s"
            self.recorder.final_state(k + 1, self.state)
            return False


class _SumoFailure(Exception):
    """SUMO failed or lost one of our vehicles mid-run (the run stops, its result is kept)."""


class _Session:
    """One SUMO instance holding our vehicles (rows 0 … n − 1) and the traffic around them."""

    def __init__(self, libsumo: Any, path: Any, offset_m: float, n: int, lookahead_m: float) -> None:
        self.ls = libsumo
        self.path = path
        self.offset_m = offset_m
        self.n = n
        self.ids = [sumo_id(i) for i in range(n)]
        self.lookahead_m = lookahead_m
        self.step_hook: Callable[[Any], None] | None = None
        self.cpu_s = 0.0
        self.moves_pending = False
        self._v: list[float] = []
        self._a: list[float] = []

    def insert(self, speeds: list[float], accels: list[float]) -> None:
        ls = self.ls
        ls.simulationStep()
        present = set(ls.vehicle.getIDList())
        missing = [i for i, sid in enumerate(self.ids) if sid not in present]
        if missing:
            raise SimulationError(
                f"SUMO did not insert vehicle(s) {missing} of the platoon at t = 0 (SUMO skips a vehicle it cannot "
                "place without a word: check the road's length and the platoon's lane)"
            )
        for sid, v, a in zip(self.ids, speeds, accels, strict=True):
            ls.vehicle.setSpeedMode(sid, 0)
            ls.vehicle.setLaneChangeMode(sid, 0)
            ls.vehicle.setPreviousSpeed(sid, v, a)
        self.min_gap_m = [float(ls.vehicle.getMinGap(sid)) for sid in self.ids]

    def push_and_step(self, lists: list[list[float]]) -> None:
        x, v, a = lists[0], lists[1], lists[2]
        ls, offset, xy = self.ls, self.offset_m, self.path.xy
        started = time.process_time()
        try:
            if self.step_hook is not None:
                self.step_hook(ls)
            move, set_speed = ls.vehicle.moveToXY, ls.vehicle.setPreviousSpeed
            for sid, xi in zip(self.ids, x, strict=True):
                px, py = xy(xi + offset)
                self.moves_pending = True
                move(sid, "", -1, px, py, 90.0, 1)
            ls.simulationStep()
            self.moves_pending = False
            for sid, vi, ai in zip(self.ids, v, a, strict=True):
                set_speed(sid, vi, ai)
        except Exception as err:
            raise _SumoFailure(f"SUMO failed: {first_line(err)}") from None
        finally:
            self.cpu_s += time.process_time() - started

    def leaders(self, foreign: dict[str, int]) -> tuple[list[float], list[int], dict[int, float]]:
        """Per follower (rows 1 …): the gap to the vehicle ahead [m] (∞: none within the
        look-ahead), who it is (a row, n + m for a SUMO vehicle, NONE) and the SUMO vehicles'
        speeds."""
        ls, n, index = self.ls, self.n, self._index
        gaps: list[float] = []
        ahead: list[int] = []
        speeds: dict[int, float] = {}
        started = time.process_time()
        try:
            get_leader = ls.vehicle.getLeader
            for i in range(1, n):
                found = get_leader(self.ids[i], self.lookahead_m)
                if not found or not found[0]:
                    gaps.append(math.inf)
                    ahead.append(NONE)
                    continue
                who, gap = found
                row = index.get(who)
                if row is None:
                    row = foreign.setdefault(who, n + len(foreign))
                    speeds[row] = float(ls.vehicle.getSpeed(who))
                gaps.append(gap + self.min_gap_m[i])
                ahead.append(row)
        except Exception as err:
            raise _SumoFailure(f"SUMO lost vehicle(s) of the platoon ({first_line(err)})") from None
        finally:
            self.cpu_s += time.process_time() - started
        return gaps, ahead, speeds

    @property
    def _index(self) -> dict[str, int]:
        return {sid: i for i, sid in enumerate(self.ids)}


def _routes_xml(
    scenario: Scenario,
    network: StraightRoad | OnRamp,
    offset_m: float,
    traffic: HumanTraffic | None,
    placed_humans: Sequence[tuple[float, float]] = (),
) -> str:
    path = network.platoon_path()
    x0 = initial_positions_m(scenario)
    lead = scenario.leader
    vehicles = [(lead.length_m, scenario.leader.profile)] + [(f.length_m, None) for f in scenario.followers]
    v0 = [float(leader_trajectory(lead.profile, lead.initial_position_m, np.zeros(1))[1][0])]
    v0 += [float(f.initial_speed_mps) for f in scenario.followers]
    lines = ["<routes>"]
    # SUMO's drivers behind one of ours expect it to brake at its apparentDecel (Krauss's safe
    # speed takes the leader's; default: decel, here OUR_DECEL_MPS2 so that SUMO never limits ours):
    # they are told it brakes as one of them does, so they follow it as they follow each other
    apparent = f' apparentDecel="{traffic.decel_mps2!r}"' if traffic is not None else ""
    for i, (length, _) in enumerate(vehicles):
        colour = "1,0,0" if i == 0 else "0,0.4,1"
        lines.append(
            f'  <vType id="{sumo_id(i)}" length="{length!r}" minGap="{OUR_MIN_GAP_M!r}" maxSpeed="100" '
            f'accel="10" decel="{OUR_DECEL_MPS2!r}" emergencyDecel="{OUR_DECEL_MPS2!r}"{apparent} speedFactor="1" '
            f'sigma="0" color="{colour}"/>'
        )
    lines.append(f'  <route id="platoon" edges="{" ".join(path.edges)}"/>')
    if traffic is not None:
        lines += traffic_xml(traffic, network)
    for i, (xi, vi) in enumerate(zip(x0, v0, strict=True)):
        sid = sumo_id(i)
        lines.append(
            f'  <vehicle id="{sid}" type="{sid}" route="platoon" depart="0" departLane="{path.lane_index[0]}" '
            f'departPos="{xi + offset_m!r}" departSpeed="{vi!r}" insertionChecks="none"/>'
        )
    for j, (xj, vj) in enumerate(placed_humans):  # SUMO's drivers placed among ours, as ours are
        lines.append(
            f'  <vehicle id="{placed_id(j)}" type="human" route="platoon" depart="0" departLane="{path.lane_index[0]}" '
            f'departPos="{xj + offset_m!r}" departSpeed="{vj!r}" insertionChecks="none"/>'
        )
    lines.append("</routes>")
    # SUMO wants the vehicles sorted by departure time: flows (depart 0 too) before ours is fine
    return "\n".join(lines) + "\n"


def _check_placed(
    placed_humans: Sequence[tuple[float, float]], traffic: HumanTraffic | None
) -> list[tuple[float, float]]:
    """``placed_humans`` as (x, v) floats, checked: finite positions, speeds ≥ 0, and a
    ``traffic`` whose driver type they take."""
    placed = []
    for j, item in enumerate(placed_humans):
        try:
            x, v = (float(item[0]), float(item[1]))
        except (TypeError, ValueError, IndexError):
            raise ConfigError(f"cosimulate(placed_humans[{j}]) must be (x_m, speed_mps), got {item!r}") from None
        if not math.isfinite(x) or not math.isfinite(v) or v < 0.0:
            raise ConfigError(f"cosimulate(placed_humans[{j}]) needs a finite x_m and a speed_mps >= 0, got {item!r}")
        placed.append((x, v))
    if placed and traffic is None:
        raise ConfigError("cosimulate(placed_humans=...) needs traffic=HumanTraffic(...): the drivers take its type")
    return placed


def _check_scenario(scenario: Scenario) -> None:
    if any(math.isfinite(f.in_lane_until_s) or f.in_lane_from_s > 0 for f in scenario.followers) or (
        scenario.leader.visible_from_s > 0 or math.isfinite(scenario.leader.in_lane_until_s)
    ):
        raise ConfigError(
            f"cosimulate: scenario {scenario.name!r} has cars entering or leaving the lane; in a co-simulation SUMO's "
            "traffic does that (use a scenario whose platoon stays in its lane all run)"
        )


def prepare_network(
    scenario: Scenario, network: Network, upstream_m: float, other_rears_m: Sequence[float] = ()
) -> tuple[StraightRoad | OnRamp, float]:
    """The network sized for ``scenario`` (a straight road as long as the run needs) and the
    offset x → SUMO lane position [m]; a road too short is a :class:`ConfigError`.
    ``other_rears_m``: rear bumpers [m] of other vehicles placed in the platoon's lane at t = 0."""
    x0 = initial_positions_m(scenario)
    lengths = [scenario.leader.length_m] + [f.length_m for f in scenario.followers]
    rear = min([x - length for x, length in zip(x0, lengths, strict=True)] + list(other_rears_m))
    offset = math.ceil(upstream_m - rear)
    times = np.arange(scenario.n_steps) * scenario.step_s
    lead_x = leader_trajectory(scenario.leader.profile, scenario.leader.initial_position_m, times)[0]
    needed = float(lead_x.max()) + offset + DOWNSTREAM_M
    if isinstance(network, StraightRoad):
        if network.length_m < needed:
            network = dataclasses.replace(network, length_m=float(math.ceil(needed)))
    elif isinstance(network, OnRamp):
        if network.length_m < needed:
            raise ConfigError(
                f"OnRamp.length_m = {network.length_m} is too short for {scenario.name!r}: the leader reaches "
                f"{needed:.0f} m (make it longer or the run shorter)"
            )
    else:
        raise ConfigTypeError(
            f"cosimulate(network=...) drives the platoon on a StraightRoad or an OnRamp, got {type(network).__name__}"
        )
    return network, float(offset)


def cosimulate(
    scenario: Scenario,
    network: Network | None = None,
    *,
    traffic: HumanTraffic | None = None,
    workdir: str | Path | None = None,
    fcd: bool = True,
    fcd_period_s: float = 0.1,
    progress: bool | TextIO = False,
    upstream_m: float = UPSTREAM_M,
    sumo_seed: int | None = None,
    step_hook: Callable[[Any], None] | None = None,
    placed_humans: Sequence[tuple[float, float]] = (),
) -> CosimResult:
    """Run ``scenario``'s platoon inside SUMO on ``network`` (default: a one-lane straight
    road) with ``traffic`` around it (None: our vehicles only) and return a
    :class:`CosimResult`.

    ``workdir`` keeps SUMO's files (network, routes, FCD output; default a temporary folder,
    removed unless ``fcd``; FCD every ``fcd_period_s``: at 10 ms steps every step would
    write ~1.7 MB a simulated second for 200 cars); ``sumo_seed`` is SUMO's ``--seed`` (default:
    :func:`draw_sumo_seed` of ``scenario.seed``, so that the same scenario gives the same traffic).
    ``step_hook(libsumo)`` runs before each SUMO step (for studies that act on SUMO's vehicles
    or record them; tests use it to make SUMO fail). ``placed_humans``: SUMO drivers of
    ``traffic``'s type placed in the platoon's lane at t = 0, each (front-bumper position x [m]
    in the scenario's coordinates, speed [m/s]), SUMO ids :func:`placed_id` (a mixed stream:
    our cars among SUMO's, :mod:`cacc_mpc.cosim.study`). A SUMO that fails or loses one of our vehicles mid-run raises
    :class:`CosimError` with the partial result (``metadata["incomplete"]``).
    """
    if not isinstance(scenario, Scenario):
        raise ConfigTypeError(f"cosimulate() needs a Scenario, got {type(scenario).__name__}")
    network = StraightRoad() if network is None else network
    if not isinstance(network, StraightRoad | OnRamp | RingRoad):
        raise ConfigTypeError(f"cosimulate(network=...) must be a StraightRoad, OnRamp or RingRoad, got {network!r}")
    if traffic is not None and not isinstance(traffic, HumanTraffic):
        raise ConfigTypeError(f"cosimulate(traffic=...) must be a HumanTraffic or None, got {traffic!r}")
    check_nonnegative("cosimulate(upstream_m)", upstream_m)
    check_positive("cosimulate(fcd_period_s)", fcd_period_s)
    _check_scenario(scenario)
    placed = _check_placed(placed_humans, traffic)
    human_length_m = traffic.length_m if traffic is not None else 0.0
    road, offset = prepare_network(scenario, network, upstream_m, [x - human_length_m for x, _ in placed])
    libsumo = load_libsumo()
    folder: Path | None
    if workdir is None:
        folder = Path(tempfile.mkdtemp(prefix="cacc_cosim_"))
    else:
        folder = Path(workdir)
        folder.mkdir(parents=True, exist_ok=True)
    net_file = build_network(road, folder)
    routes = folder / "routes.rou.xml"
    routes.write_text(_routes_xml(scenario, road, offset, traffic, placed))
    seed = draw_sumo_seed(scenario.seed) if sumo_seed is None else sumo_seed
    fcd_path = folder / "fcd.xml" if fcd else None
    arguments = [
        "--net-file", str(net_file), "--route-files", str(routes),
        "--step-length", repr(scenario.step_s), "--step-method.ballistic", "true",
        "--seed", str(seed), "--no-step-log", "true", "--no-warnings", "true",
        "--collision.action", "warn", "--error-log", str(folder / "sumo_errors.log"),
    ]  # fmt: skip
    if fcd_path is not None:
        arguments += [
            "--fcd-output", str(fcd_path), "--fcd-output.acceleration", "true",
            "--device.fcd.period", repr(fcd_period_s),
        ]  # fmt: skip
    start(libsumo, arguments)
    n = len(scenario.followers) + 1
    session = _Session(libsumo, road.platoon_path(), offset, n, max(scenario.radar.range_m, 1.0) + 50.0)
    wall_start = time.perf_counter()
    run: _CoRun | None = None
    try:
        lead = scenario.leader
        v0 = [float(leader_trajectory(lead.profile, lead.initial_position_m, np.zeros(1))[1][0])]
        a0 = [float(leader_trajectory(lead.profile, lead.initial_position_m, np.zeros(1))[2][0])]
        session.insert(
            v0 + [float(f.initial_speed_mps) for f in scenario.followers],
            a0 + [float(f.initial_accel_mps2) for f in scenario.followers],
        )
        session.step_hook = step_hook
        run = _CoRun(scenario, RandomStreams(scenario.seed), session)
        result = run_loop(run, progress, wall_start)
    finally:
        if session.moves_pending:
            # a move ordered but not stepped stays in libsumo's list of remote-controlled
            # vehicles past close() and crashes the next start: let SUMO take it first
            with contextlib.suppress(Exception):
                libsumo.simulationStep()
        close(libsumo)
        if workdir is None and not fcd:
            shutil.rmtree(folder, ignore_errors=True)
            folder = None
    result = _with_sumo_gaps(result, run)
    out = CosimResult(
        result, fcd_path, _sumo_gap_rows(run, result.time_s.size), dict(run.foreign), session.cpu_s, folder
    )
    if run.failure is not None:
        marked = dataclasses.replace(result, metadata={**result.metadata, "incomplete": run.failure})
        out.result = marked
        raise CosimError(f"co-simulation of {scenario.name!r} stopped: {run.failure}", marked)
    return out


def _sumo_gap_rows(run: _CoRun, n_steps: int) -> np.ndarray:
    gap = np.full((run.nf + 1, n_steps), math.nan)
    sumo = np.array(run.sumo_gaps[:n_steps]).T
    gap[1:, : sumo.shape[1]] = sumo
    return gap


def _with_sumo_gaps(result: Result, run: _CoRun) -> Result:
    """``result`` with the gap SUMO reported when a SUMO vehicle was ever ahead of one of ours
    (the recorder's gap is to the row ahead; its range rate and TTC⁻¹ stay to the row ahead
    too), and SUMO's facts in the metadata."""
    metadata = {**result.metadata, "cosim": {"sumo_targets": sorted(run.foreign), "offset_m": run.session.offset_m}}
    if not run.foreign:
        return dataclasses.replace(result, metadata=metadata)
    return dataclasses.replace(result, gap_m=_sumo_gap_rows(run, result.time_s.size), metadata=metadata)
