"""The V2V channel: periodic broadcasts, 5G latency and packet loss, per link.

Each vehicle broadcasts its state every ``broadcast_period_s`` (10 Hz CAM/BSM by default);
every receiver gets each message after its own random latency, or not at all.

Latency (paper, section "IPG CarMaker/Simulink Implementation"): mean, minimum, maximum and
standard deviation are given (values confidential); we draw a normal distribution truncated
to [min, max]. Defaults (ours; the paper's values are confidential): mean 20 ms, std 5 ms, min 5 ms, max 60 ms.

Packet loss, three models (``loss_model``):

- ``"delay"`` — the paper's: a uniform draw N > 1 − PL adds ``loss_delay_s`` on top of the
  latency (the message arrives late, as if the next repetition got through).
- ``"bernoulli"`` — each message is dropped independently with probability PL.
- ``"gilbert_elliott"`` — bursty loss: a two-state Markov chain per link, every message sent
  in the Bad state is lost and none in the Good state (Gilbert's model). The chain is
  parametrised by the stationary loss rate PL and the mean burst length L (in messages):
  p(Bad→Good) = 1/L, p(Good→Bad) = PL·p(Bad→Good)/(1 − PL).
- ``"none"`` — latency only.

Every message carries its sender and send time, so a receiver knows its age.

Random draws (common random numbers, :mod:`cacc_mpc.streams`): every link sender → receiver
has its own latency stream and its own loss stream, keyed by the seed and the link,
``(Stream.LINK_LATENCY, sender, receiver)`` and ``(Stream.LINK_LOSS, sender, receiver)``, and
every sender its own phase stream ``(Stream.BROADCAST_PHASE, sender)``. The k-th broadcast of
a link takes the k-th value of each of its streams: the latency is the truncated normal's
inverse CDF of one uniform (monotone, so a sweep over the latency moves every draw the same
way), the loss one uniform compared with the loss rate (Gilbert–Elliott: the k-th uniform
decides the state of message k from that of message k − 1, the first one the start in the
stationary distribution). A longer run, more vehicles, or another config on another link
changes no draw of a link; all are made before the run, one vectorised draw per stream.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

from .errors import ConfigError, check_range, check_whole_multiple
from .streams import RandomStreams, Stream
from .validation import BOOLEAN, Constraints, Instance, Integer, Interval, Options, OrNone, Settings

if TYPE_CHECKING:
    from .faults import LyingMessages, V2VOutage

LOSS_MODELS = ("none", "delay", "bernoulli", "gilbert_elliott")
TOPOLOGIES = ("two_predecessors", "predecessor", "predecessor_leader")
"""Who listens to whom (``ChannelConfig.topology``): every vehicle to the car ahead and the one
two ahead (the paper's CACC with Add-Ons reads both); to the car ahead only
(predecessor following); to the car ahead and the platoon's leader, vehicle 0
(predecessor–leader following, as Plexe's PATH CACC; Segata et al. 2014)."""
MAX_CHANNEL_TIME_S = 60.0
"""Upper bound [s] of every time of a :class:`ChannelConfig` (broadcast period, latencies,
loss delay). A V2V message a minute old carries nothing a controller can use: every law here
treats a message older than its ``max_message_age_s`` (at most a second or so) as missing;
3GPP TS 22.186 asks at most 100 ms of V2X latency, and a CAM is generated at least once a
second (ETSI EN 302 637-2), so 60 s is hundreds of times beyond any real channel while a
value such as 1e20 (a typo, an unconverted unit) is rejected instead of overflowing the
integer step counts it is turned into. Longer silences are outages (:class:`~cacc_mpc.faults.V2VOutage`)
or the ``"bernoulli"`` loss model."""


_STD_PER_MEAN = 0.25
_MIN_PER_MEAN = 0.25
_MAX_PER_MEAN = 3.0
"""The default latency distribution's std, minimum and maximum over its mean, 5/20, 5/20 and
60/20 (:meth:`ChannelConfig.with_latency` keeps them; written as exact binary fractions)."""
_CHANNEL_TIME = Interval(0.0, MAX_CHANNEL_TIME_S)
"""A time of a :class:`ChannelConfig` [s] in [0, :data:`MAX_CHANNEL_TIME_S`]."""


class Plan(NamedTuple):
    """A vehicle's predicted acceleration [m/s²] at ``start_time_s + k·step_s``, k = 0 … n−1.

    What a planning controller (the MPC) hands to the channel and a receiver reads back: it
    lives here, beside :class:`V2VMessage` that carries it, so that the channel needs nothing
    from the controllers (:mod:`cacc_mpc.controllers.prediction` re-exports it).
    """

    start_time_s: float
    """Absolute time [s] of the first sample: when the controller computed the plan."""
    step_s: float
    """Time between samples [s] (the planner's sample period)."""
    accel_mps2: tuple[float, ...]

    def sample(self, times_s: np.ndarray) -> np.ndarray:
        """The plan at absolute ``times_s`` [s]: linear between samples, held past both ends."""
        grid = self.start_time_s + self.step_s * sample_indices(len(self.accel_mps2))
        return np.interp(times_s, grid, self.accel_mps2)


@functools.lru_cache(maxsize=8)
def sample_indices(n: int) -> np.ndarray:
    """0, 1, … n − 1 (read-only, shared: every plan and preview of one horizon samples at the
    same indices, and a fresh ``np.arange`` per call costs more than the interpolation)."""
    indices = np.arange(n)
    indices.setflags(write=False)
    return indices


class V2VMessage(NamedTuple):
    """One broadcast: the sender's state at ``send_time_s``.

    Positions are of the front bumper [m]. ``plan`` is the sender's latest planned
    acceleration trajectory (an MPC's), copied unchanged from its controller with its own
    start time; a receiver shifts it by ``time − plan.start_time_s`` (see
    :mod:`cacc_mpc.controllers.prediction`).
    """

    sender: int
    send_time_s: float
    position_m: float
    speed_mps: float
    accel_mps2: float
    accel_cmd_mps2: float
    """The sender's desired acceleration (its controller's output) at send time."""
    length_m: float
    plan: Plan | None = None
    brake_limit_mps2: float = math.nan
    """The hardest acceleration [m/s², negative] the sender may command on this road (its
    controller's emergency floor within its brakes' limit); NaN: not declared. A receiver
    assumes the predecessor may brake at least this hard (SAE J3216 cooperation class B,
    "status-sharing": a vehicle shares what it may still do, not only what it does)."""
    decel_lag_s: float = math.nan
    """τ_p [s], the first-order lag through which the sender's deceleration builds up towards
    a command (ȧ = (u − a)/τ_p); NaN: not declared, a receiver then assumes a lag-free step
    (no credit). A receiver that credits it bounds the sender's acceleration from below by
    a(t) ≥ −b_p + (a_msg + b_p) e^{−(t − t_send)/τ_p}."""


def lying_message(msg: V2VMessage, lie: LyingMessages) -> V2VMessage:
    """``msg`` as a sender under the fault ``lie`` broadcasts it
    (:class:`~cacc_mpc.faults.LyingMessages`): its negative accelerations (now, commanded,
    planned) times ``braking_shown``, its declared lag and braking limit replaced where the
    fault gives one; position and speed unchanged."""
    shown = lie.braking_shown
    accel, cmd, plan = msg.accel_mps2, msg.accel_cmd_mps2, msg.plan
    if shown != 1.0:
        accel, cmd = (a * shown if a < 0.0 else a for a in (accel, cmd))
        if plan is not None:
            plan = plan._replace(accel_mps2=tuple(a * shown if a < 0.0 else a for a in plan.accel_mps2))
    lag = msg.decel_lag_s if lie.declared_lag_s is None else lie.declared_lag_s
    limit = msg.brake_limit_mps2 if lie.declared_brake_limit_mps2 is None else lie.declared_brake_limit_mps2
    return msg._replace(accel_mps2=accel, accel_cmd_mps2=cmd, plan=plan, decel_lag_s=lag, brake_limit_mps2=limit)


@dataclass(frozen=True)
class ChannelConfig(Settings):
    """Settings of one V2V link (every link of a scenario uses them, with its own draws).

    Latency: a normal distribution (``latency_mean_s``, ``latency_std_s``) truncated to
    [``latency_min_s``, ``latency_max_s``], one draw per message.

    Packet loss, ``loss_model`` (one of :data:`LOSS_MODELS`) with PL = ``loss_probability``:

    - ``"delay"`` (the default, the paper's): **nothing is dropped.** A message is "lost"
      when a uniform draw N > 1 − PL, and a lost message arrives ``loss_delay_s`` (None: one
      broadcast period, 0.1 s) later than its latency, as if its next repetition got
      through. A PL of 0.3 here means 30 % of the messages a period late, not 30 % dropped.
    - ``"bernoulli"``: each message is dropped for good, independently, with probability PL.
    - ``"gilbert_elliott"``: drops in bursts. A two-state Markov chain per link; every
      message sent in the Bad state is dropped and none in the Good state (Gilbert, "Capacity
      of a burst-noise channel", Bell Syst. Tech. J. 39, 1960; Elliott 1963 generalised the
      per-state loss rates to other values than 1 and 0). PL is the stationary loss rate and
      L = ``burst_mean_length`` the mean burst length in messages: p(Bad→Good) = 1/L,
      p(Good→Bad) = PL·p(Bad→Good)/(1 − PL).
    - ``"none"``: latency only, nothing late or dropped (``loss_probability`` is ignored).

    :meth:`arrival_times_s` gives each message's arrival time, ``inf`` for a dropped one.
    """

    enabled: bool = True
    """False: no V2V at all (the paper's configuration A, radar only). In a per-link override
    (:class:`LinkChannel`) False switches off that one link."""
    broadcast_period_s: float = 0.1
    """CAM/BSM period [s] (10 Hz, ETSI EN 302 637-2 high-rate CAM / SAE J2735 BSM)."""
    random_phase: bool = True
    """Each sender starts broadcasting at a random multiple of the plant step within one
    period, as unsynchronised transmitters do; False: all send at t = 0, P, 2P, …"""
    latency_mean_s: float = 0.020
    latency_std_s: float = 0.005
    latency_min_s: float = 0.005
    latency_max_s: float = 0.060
    loss_model: str = "delay"
    """How a lost message is treated, one of :data:`LOSS_MODELS` (the class docstring gives
    the models): ``"delay"``, the paper's, delays it by ``loss_delay_s`` and drops nothing;
    ``"bernoulli"`` and ``"gilbert_elliott"`` drop it; ``"none"`` loses nothing."""
    loss_probability: float = 0.01
    """PL: the probability that a message is lost (stationary rate for Gilbert–Elliott)."""
    loss_delay_s: float | None = None
    """Extra delay of a lost message in the ``"delay"`` model [s]; None: one broadcast period."""
    burst_mean_length: float = 2.0
    """Gilbert–Elliott mean burst length L in messages (≥ 1)."""
    topology: str = "two_predecessors"
    """Who listens to whom, one of :data:`TOPOLOGIES`; a message is taken as "from the car
    ahead" only when its sender is the receiver's radar target in the lane
    (:mod:`cacc_mpc.lane`), as a CACC associates V2V data with its radar track."""

    constraints: ClassVar[Constraints] = {
        "enabled": BOOLEAN,
        "broadcast_period_s": Interval(0.0, MAX_CHANNEL_TIME_S, low_open=True),
        "random_phase": BOOLEAN,
        "latency_mean_s": _CHANNEL_TIME,
        "latency_std_s": _CHANNEL_TIME,
        "latency_min_s": _CHANNEL_TIME,
        "latency_max_s": _CHANNEL_TIME,
        "loss_model": Options(LOSS_MODELS),
        "loss_probability": Interval(0.0, 1.0, high_open=True),
        "loss_delay_s": OrNone(_CHANNEL_TIME),
        "burst_mean_length": Interval(1.0, math.inf),
        "topology": Options(TOPOLOGIES),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        # min <= mean <= max with messages of their own (not the table's interval wording)
        lo, hi = float(self.latency_min_s), float(self.latency_max_s)
        if hi < lo:
            raise ConfigError(f"ChannelConfig.latency_max_s must be >= latency_min_s={lo}, got {self.latency_max_s!r}")
        if not lo <= self.latency_mean_s <= hi:
            raise ConfigError(
                f"ChannelConfig.latency_mean_s must lie in [latency_min_s, latency_max_s] = "
                f"[{lo}, {hi}], got {self.latency_mean_s!r}"
            )
        if self.loss_model == "gilbert_elliott":
            self._good_to_bad_probability()  # infeasible combinations fail here, not in a run

    def _good_to_bad_probability(self) -> float:
        """Gilbert–Elliott p(Good→Bad) = PL·p(Bad→Good)/(1 − PL), p(Bad→Good) = 1/L."""
        pl = self.loss_probability
        p_gb = pl / self.burst_mean_length / (1.0 - pl)
        if p_gb > 1.0:
            raise ConfigError(
                f"ChannelConfig: loss_probability={pl} with burst_mean_length="
                f"{self.burst_mean_length} needs p(Good→Bad) = {p_gb:.3g} > 1; "
                "use longer bursts or a lower loss rate"
            )
        return p_gb

    def with_latency(self, mean_s: float) -> ChannelConfig:
        """A copy with mean latency ``mean_s`` [s] and the rest of the latency distribution
        scaled with it in the default's proportions: std = min = mean·(5 ms / 20 ms) = mean/4
        and max = mean·(60 ms / 20 ms) = 3·mean (``with_latency(0.02)`` is the default 20 ± 5 ms
        in [5, 60] ms). Keeping the shape fixed makes a sweep over the mean latency a sweep of
        one variable: setting ``latency_mean_s`` alone moves the mean inside fixed bounds (and
        fails beyond the default maximum of 60 ms). Loss, broadcast period and phase are kept.
        ``mean_s`` must lie in [0, MAX_CHANNEL_TIME_S / 3] so that the maximum stays within
        :data:`MAX_CHANNEL_TIME_S`; a :class:`~cacc_mpc.errors.ConfigError` says so otherwise."""
        mean = check_range("ChannelConfig.with_latency mean_s", mean_s, 0.0, MAX_CHANNEL_TIME_S / _MAX_PER_MEAN)
        return dataclasses.replace(
            self,
            latency_mean_s=float(mean),
            latency_std_s=_STD_PER_MEAN * mean,
            latency_min_s=_MIN_PER_MEAN * mean,
            latency_max_s=_MAX_PER_MEAN * mean,
        )

    @property
    def effective_loss_delay_s(self) -> float:
        """The extra delay of a lost message in the ``"delay"`` model [s]."""
        return self.broadcast_period_s if self.loss_delay_s is None else self.loss_delay_s

    def draw_latencies_s(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` latencies [s] from the normal distribution truncated to [min, max].

        Drawn by inversion, ``mean + std·F⁻¹(u)`` with one uniform u per message and F the
        standard normal truncated to [a, b] = [(min − mean)/std, (max − mean)/std]: the first
        m latencies never depend on ``count`` (no rejection step, whatever scipy's sampler
        does), and the same uniforms under another latency setting give latencies in the
        same order (common random numbers). No draw is made when the latency is fixed."""
        if self.fixed_latency:
            return np.full(count, self.latency_mean_s)
        return self.latencies_s(rng.random(count))

    @property
    def fixed_latency(self) -> bool:
        """Whether every message takes ``latency_mean_s`` (no latency is drawn)."""
        return self.latency_std_s == 0.0 or self.latency_min_s == self.latency_max_s

    @property
    def latency_setting(self) -> tuple[float, float, float, float]:
        """(mean, std, min, max) [s]: what :meth:`latencies_s` depends on."""
        return self.latency_mean_s, self.latency_std_s, self.latency_min_s, self.latency_max_s

    def latencies_s(self, uniforms: np.ndarray) -> np.ndarray:
        """The latencies [s] of :meth:`draw_latencies_s` for its ``uniforms``, element by
        element (so one call serves the uniforms of many links of one :attr:`latency_setting`:
        scipy's per-call cost, not the elements, dominates for a run's few hundred messages
        a link)."""
        from scipy.stats import truncnorm  # 0.8 s of import: only where a latency is drawn

        a = (self.latency_min_s - self.latency_mean_s) / self.latency_std_s
        b = (self.latency_max_s - self.latency_mean_s) / self.latency_std_s
        latency = self.latency_mean_s + self.latency_std_s * truncnorm.ppf(uniforms, a, b)
        return np.clip(latency, self.latency_min_s, self.latency_max_s)  # rounding never leaves [min, max]

    def draw_losses(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` booleans, True where the message is lost (for any loss model but none).

        One uniform u_k per message, in order, whatever the model, so that the first m
        losses never depend on ``count``. The paper's and Bernoulli's: lost when
        u_k > 1 − PL. Gilbert–Elliott: message 0 is sent in the Bad state when u_0 < PL (the
        stationary distribution); message k in the Bad state when u_k ≥ p(Bad→Good) after a
        Bad message k − 1, or when u_k < p(Good→Bad) after a Good one."""
        pl = self.loss_probability
        if self.loss_model == "none" or pl == 0.0:
            return np.zeros(count, dtype=bool)
        u = rng.random(count)
        if self.loss_model in ("delay", "bernoulli"):
            # The paper: a uniform draw N is compared with 1 − PL; N > 1 − PL means loss.
            return u > 1.0 - pl
        # Gilbert–Elliott: every message sent in the Bad state is lost.
        if count == 0:
            return np.zeros(0, dtype=bool)
        stay_bad = (u >= 1.0 / self.burst_mean_length).tolist()
        go_bad = (u < self._good_to_bad_probability()).tolist()
        lost = [False] * count
        bad = bool(u[0] < pl)
        lost[0] = bad
        for k in range(1, count):
            bad = stay_bad[k] if bad else go_bad[k]
            lost[k] = bad
        return np.array(lost, dtype=bool)

    def arrival_times_s(
        self, send_times_s: np.ndarray, rng: np.random.Generator, loss_rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Arrival time of each message [s]; ``inf`` where the message is lost for good.

        Latencies are drawn from ``rng``, losses from ``loss_rng`` (None: ``rng`` too, after
        the latencies); a link of a run has one stream for each
        (:class:`DeliverySchedule`)."""
        latency_s = self.draw_latencies_s(len(send_times_s), rng)
        return self.arrivals_s(send_times_s, latency_s, rng if loss_rng is None else loss_rng)

    def arrivals_s(self, send_times_s: np.ndarray, latency_s: np.ndarray, loss_rng: np.random.Generator) -> np.ndarray:
        """:meth:`arrival_times_s` for latencies already drawn, the losses from ``loss_rng``."""
        arrival = send_times_s + latency_s
        lost = self.draw_losses(len(send_times_s), loss_rng)
        if self.loss_model == "delay":
            arrival[lost] += self.effective_loss_delay_s
        else:
            arrival[lost] = np.inf
        return arrival


@dataclass(frozen=True)
class LinkChannel(Settings):
    """Latency and loss of one link ``sender → receiver`` (vehicle indices, leader = 0),
    overriding the scenario's channel for that link; the broadcast period and phase stay the
    sender's (the scenario channel's). Which links exist depends on the topology and the lane
    (:func:`links_of`); the :class:`~cacc_mpc.scenario.Scenario` rejects an override of a link
    that does not exist.

    ``channel.enabled=False`` switches that one link off (nothing is delivered on it, e.g. a
    vehicle that hears only its predecessor), the natural reading of an override and the
    only way to cut a single link for a whole run. The opposite, overrides under a disabled
    scenario channel, is rejected by :class:`~cacc_mpc.scenario.Scenario`: a disabled scenario
    channel means no V2V at all (the paper's radar-only configuration), and an override
    that silently did nothing, or that brought V2V back under a channel declared off, would
    both surprise."""

    sender: int
    receiver: int
    channel: ChannelConfig

    constraints: ClassVar[Constraints] = {
        "sender": Integer(0),
        "receiver": Integer(0),
        "channel": Instance(ChannelConfig),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.receiver == self.sender:
            raise ConfigError(
                f"LinkChannel({self.sender} → {self.receiver}) is not a link: a vehicle does not send to itself"
            )


def links_of(topology: str, connected: tuple[bool, ...], rows_ordered: bool) -> list[tuple[int, int]]:
    """The V2V links (sender, receiver) of a run, vehicles by row (leader = 0).

    In a lane that keeps the rows' order all run (``rows_ordered``: nobody enters between
    others or leaves) the car ahead of vehicle i is i − 1 and the one two ahead i − 2, so
    the topology gives its links by rows: i − 1 → i, and i − 2 → i (``"two_predecessors"``)
    or 0 → i (``"predecessor_leader"``). Otherwise who is ahead is known only during the run
    (:mod:`cacc_mpc.lane`), and every connected vehicle sends to every other connected
    follower; a receiver then takes from them what its topology reads of its current car
    ahead, car two ahead and leader. Vehicles without V2V send and receive nothing.
    """
    n = len(connected)
    if not rows_ordered:
        return [(s, r) for r in range(1, n) for s in range(n) if s != r and connected[s] and connected[r]]
    links: list[tuple[int, int]] = []
    for r in range(1, n):
        second = r - 2 if topology == "two_predecessors" else 0 if topology == "predecessor_leader" else -1
        for s in (r - 1, second):
            if s >= 0 and (not links or links[-1] != (s, r)) and connected[s] and connected[r]:
                links.append((s, r))
    return links


class DeliverySchedule:
    """Which message reaches which receiver at which plant step, drawn once before a run.

    Senders broadcast at plant steps ``phase + k·period_steps`` (period and phase from
    ``config``). For every link (sender → receiver) the arrival step of each broadcast is
    drawn from the link's channel model (``link_configs[k]``, default ``config``), each link
    with its own latency and loss streams and each sender with its own phase stream
    (``rng``: the run's :class:`~cacc_mpc.streams.RandomStreams`, or a generator that stands
    for them through its one draw; none for a link whose channel is disabled: it delivers nothing);
    messages sent in one of the link's outage windows
    (``link_outages_s[k]``, [start, end) in seconds) are lost. The simulation loop then only
    walks a sorted array of (arrival step, link, broadcast).
    """

    def __init__(
        self,
        config: ChannelConfig,
        links: list[tuple[int, int]],
        n_vehicles: int,
        n_steps: int,
        step_s: float,
        rng: np.random.Generator | RandomStreams,
        link_configs: list[ChannelConfig] | None = None,
        link_outages_s: list[list[tuple[float, float]]] | None = None,
    ) -> None:
        self.links = links
        streams = RandomStreams.of(rng)
        if link_configs is None:
            link_configs = [config] * len(links)
        if links:
            period_steps = check_whole_multiple("ChannelConfig.broadcast_period_s", config.broadcast_period_s, step_s)
        else:  # nothing is sent, any period will do
            period_steps = 1
        self.period_steps = period_steps
        if config.random_phase:
            self.phase_steps = np.array(
                [streams.generator(Stream.BROADCAST_PHASE, v).integers(period_steps) for v in range(n_vehicles)],
                dtype=np.int64,
            )
        else:
            self.phase_steps = np.zeros(n_vehicles, dtype=int)
        arrival_steps: list[np.ndarray] = []
        link_ids: list[np.ndarray] = []
        bcast_ids: list[np.ndarray] = []
        sends = [np.arange(self.phase_steps[sender], n_steps, period_steps) for sender, _ in links]
        latencies = _link_latencies_s(links, link_configs, [len(steps) for steps in sends], streams)
        for link_id, (sender, receiver) in enumerate(links):
            send_steps = sends[link_id]
            link_config = link_configs[link_id]
            if link_config.enabled:
                loss_rng = streams.generator(Stream.LINK_LOSS, sender, receiver)
                arrival_s = link_config.arrivals_s(send_steps * step_s, latencies[link_id], loss_rng)
            else:  # a link switched off: nothing arrives (and nothing is drawn for it)
                arrival_s = np.full(len(send_steps), np.inf)
            for start_s, end_s in link_outages_s[link_id] if link_outages_s else ():
                send_s = send_steps * step_s
                arrival_s[(send_s >= start_s) & (send_s < end_s)] = np.inf
            ok = np.isfinite(arrival_s)
            # delivered at the first plant step at or after the arrival time, and at the
            # earliest one step after sending (the loop delivers before it broadcasts); the
            # step is compared with the run's end while still a float, so that no arrival
            # however late overflows the integer cast
            steps_f = np.maximum(np.ceil(arrival_s[ok] / step_s - 1e-9), send_steps[ok] + 1)
            keep = steps_f < n_steps
            steps = steps_f[keep].astype(np.int64)
            arrival_steps.append(steps)
            link_ids.append(np.full(int(keep.sum()), link_id, dtype=np.int64))
            bcast_ids.append(np.flatnonzero(ok)[keep])
        if arrival_steps:
            steps_all = np.concatenate(arrival_steps)
            order = np.argsort(steps_all, kind="stable")
            self.arrival_step = steps_all[order].tolist()
            self.link = np.concatenate(link_ids)[order].tolist()
            self.broadcast = np.concatenate(bcast_ids)[order].tolist()
        else:
            self.arrival_step, self.link, self.broadcast = [], [], []


def _link_latencies_s(
    links: list[tuple[int, int]], configs: list[ChannelConfig], counts: list[int], streams: RandomStreams
) -> list[np.ndarray]:
    """The latency [s] of each of ``counts[k]`` messages on every enabled link k (empty for
    a disabled one), each from the link's own stream (:meth:`ChannelConfig.draw_latencies_s`):
    the uniforms of all links of one latency setting go through one
    :meth:`ChannelConfig.latencies_s` call (the same values, element by element)."""
    out = [np.empty(0)] * len(links)
    groups: dict[tuple[float, float, float, float], list[tuple[int, np.ndarray]]] = {}
    for k, ((sender, receiver), config, count) in enumerate(zip(links, configs, counts, strict=True)):
        if not config.enabled:
            continue
        if config.fixed_latency:
            out[k] = np.full(count, config.latency_mean_s)
            continue
        uniforms = streams.generator(Stream.LINK_LATENCY, sender, receiver).random(count)
        groups.setdefault(config.latency_setting, []).append((k, uniforms))
    for members in groups.values():
        latency_s = configs[members[0][0]].latencies_s(np.concatenate([u for _, u in members]))
        ends = np.cumsum([len(u) for _, u in members]).tolist()
        for (k, _), start, end in zip(members, [0, *ends[:-1]], ends, strict=True):
            out[k] = latency_s[start:end]
    return out


class V2VNetwork:
    """The V2V traffic of one run: topology, inboxes, deliveries and broadcasts.

    ``links`` (default: :func:`links_of` for ``config.topology`` in a lane in the rows'
    order, all vehicles connected) are the pairs sender → receiver with a channel. Per link
    the newest message by send time is kept, so a late message never replaces a newer one.
    ``preceding_inbox[i]``, ``leading_inbox[i]`` and ``platoon_leader_inbox[i]`` are what
    vehicle i holds from the car directly ahead of it, from the car two ahead (topology
    ``"two_predecessors"``) and from the platoon's leader, vehicle 0 (``"predecessor_leader"``).

    ``ahead`` is the lane's :attr:`~cacc_mpc.lane.Lane.ahead` (default: the rows' order, the
    car ahead of i is i − 1), updated through :meth:`retarget` when a vehicle enters or leaves
    the lane: a message is the car ahead's only when its sender is the receiver's target now.
    The newest message from every sender is kept per receiver, and on a change of target the
    inboxes are refilled from those (a receiver whose new target sends nothing, a car without
    V2V, holds none).
    """

    def __init__(
        self,
        config: ChannelConfig,
        link_configs: dict[tuple[int, int], ChannelConfig],
        n_vehicles: int,
        n_steps: int,
        step_s: float,
        rng: np.random.Generator | RandomStreams,
        outages: tuple[V2VOutage, ...] = (),
        links: list[tuple[int, int]] | None = None,
        ahead: list[int] | None = None,
    ) -> None:
        if links is None:
            links = links_of(config.topology, (True,) * n_vehicles, True)
        if not config.enabled:
            links = []
        self.links = links
        self.topology = config.topology
        link_outages_s = [
            [(o.start_s, o.end_s) for o in outages if o.sender == s and o.receiver in (None, r)] for s, r in links
        ]
        schedule = DeliverySchedule(
            config,
            links,
            n_vehicles,
            n_steps,
            step_s,
            rng,
            [link_configs.get(link, config) for link in links],
            link_outages_s,
        )
        self._arrival_step, self._link_of, self._bcast_of = schedule.arrival_step, schedule.link, schedule.broadcast
        # a message is kept only until its last delivery (memory flat over long runs)
        count = np.zeros((n_vehicles, n_steps // schedule.period_steps + 2), dtype=np.int64)
        if links:
            sender_of = np.array([s for s, _ in links])[np.asarray(self._link_of, dtype=np.int64)]
            np.add.at(count, (sender_of, np.asarray(self._bcast_of, dtype=np.int64)), 1)
        self._deliveries_left: list[list[int]] = count.tolist()
        self._pending: list[list[V2VMessage | None]] = [[None] * len(row) for row in self._deliveries_left]
        """sender → broadcast number → the message until its last delivery (None: silent or done)."""
        self._n_sent = [0] * n_vehicles
        self._next = 0
        self._period = schedule.period_steps
        senders = sorted({s for s, _ in links})
        phase = schedule.phase_steps.tolist()
        # a sender broadcasts at the steps phase + m·period, phase < period: by residue
        self._senders_at = [[s for s in senders if phase[s] == r] for r in range(self._period)]
        self.preceding_inbox: list[V2VMessage | None] = [None] * n_vehicles
        self.leading_inbox: list[V2VMessage | None] = [None] * n_vehicles
        self.platoon_leader_inbox: list[V2VMessage | None] = [None] * n_vehicles
        self.preceding_send_time_s = np.full(n_vehicles, np.nan)
        """Send time [s] of each ``preceding_inbox`` message (NaN: none), for recording ages."""
        self._ahead = [-1, *range(n_vehicles - 1)] if ahead is None else ahead
        self._pair: dict[tuple[int, int], int] = {}
        """(sender, receiver) → its place in :attr:`_newest`."""
        self._place_of_link = [self._pair.setdefault(link, len(self._pair)) for link in links]
        self._newest: list[V2VMessage | None] = [None] * len(self._pair)
        """The newest message delivered from each sender to each receiver (by :attr:`_pair`)."""
        self.retarget(self._ahead)

    def _newest_from(self, sender: int, receiver: int) -> V2VMessage | None:
        """The newest message ``receiver`` has had from ``sender`` (None: none, or no link)."""
        place = self._pair.get((sender, receiver))
        return None if place is None else self._newest[place]

    def retarget(self, ahead: list[int]) -> None:
        """The cars ahead changed (``ahead[i]``: vehicle ahead of i, −1 none): refill the
        inboxes from the newest message of each receiver's new car ahead and car two ahead."""
        self._ahead = ahead
        newest, two = self._newest_from, self.topology == "two_predecessors"
        for r, front in enumerate(ahead):
            msg = newest(front, r) if front >= 0 else None
            self.preceding_inbox[r] = msg
            self.preceding_send_time_s[r] = math.nan if msg is None else msg.send_time_s
            second = ahead[front] if two and front >= 0 else -1
            self.leading_inbox[r] = newest(second, r) if second >= 0 else None

    def deliver(self, step: int) -> None:
        """Put every message whose arrival step has come into its receiver's inbox: each is
        kept as the newest of its link (a late one never replaces a newer one) and put in the
        inbox of the role its sender has for the receiver now (the car ahead, the car two
        ahead, the platoon's leader)."""
        arrival, nxt = self._arrival_step, self._next
        if nxt >= len(arrival) or arrival[nxt] > step:  # most steps: nothing arrives
            return
        end = bisect.bisect_right(arrival, step, nxt)  # the deliveries nxt ≤ m < end are due
        links, link_of, bcast_of, pending = self.links, self._link_of, self._bcast_of, self._pending
        deliveries_left, newest, place_of_link, ahead = (
            self._deliveries_left,
            self._newest,
            self._place_of_link,
            self._ahead,
        )
        preceding, send_time_s = self.preceding_inbox, self.preceding_send_time_s
        two, to_leader = self.topology == "two_predecessors", self.topology == "predecessor_leader"
        for m in range(nxt, end):
            link = link_of[m]
            sender, receiver = links[link]
            bcast = bcast_of[m]
            left = deliveries_left[sender]
            left[bcast] -= 1
            kept = pending[sender]
            msg = kept[bcast]
            if not left[bcast]:  # its last delivery: forget it
                kept[bcast] = None
            if msg is None:
                continue
            place = place_of_link[link]
            old = newest[place]
            if old is not None and msg.send_time_s <= old.send_time_s:
                continue
            newest[place] = msg
            front = ahead[receiver]
            if sender == front:
                preceding[receiver] = msg
                send_time_s[receiver] = msg.send_time_s
            elif two and front >= 0 and sender == ahead[front]:
                self.leading_inbox[receiver] = msg
            if to_leader and sender == 0:
                self.platoon_leader_inbox[receiver] = msg
        self._next = end

    def broadcasting(self, step: int) -> list[int]:
        """The senders whose broadcast instant ``step`` is."""
        return self._senders_at[step % self._period]

    def send(self, sender: int, message: V2VMessage | None) -> None:
        """Broadcast ``message`` (None: the sender is silent this period, e.g. not in the lane)."""
        self.send_all((sender,), (message,))

    def send_all(self, senders: Sequence[int], messages: Sequence[V2VMessage | None]) -> None:
        """Broadcast ``messages[m]`` of ``senders[m]`` for every m (as :meth:`send` each)."""
        n_sent, deliveries_left, pending = self._n_sent, self._deliveries_left, self._pending
        for sender, message in zip(senders, messages, strict=True):
            bcast = n_sent[sender]
            n_sent[sender] = bcast + 1
            if deliveries_left[sender][bcast]:
                pending[sender][bcast] = message

    def preceding_ages_s(self, time_s: float) -> list[float]:
        """Age [s] of the newest message each vehicle holds from the vehicle ahead (NaN: none)."""
        return [math.nan if m is None else time_s - m.send_time_s for m in self.preceding_inbox]
