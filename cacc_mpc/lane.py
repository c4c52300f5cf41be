"""The lane: who is in it, in which order, and who is ahead of whom at each step.

Every vehicle of a run (row 0 the leader, rows 1 … n − 1 the followers) is in the lane over
one interval of plant steps, ``entry ≤ k < exit`` (:attr:`Scenario.in_lane_from_s
<cacc_mpc.scenario.Scenario.in_lane_from_s>` and :attr:`~cacc_mpc.scenario.Scenario.in_lane_until_s`;
a car that cuts in enters late, one that changes lanes leaves early, a car from an on-ramp
enters between two others). Outside it the vehicle is in another lane: it gives no radar
echo to the cars of this lane, sees none of them, and can neither hit nor be hit.

**Who is ahead.** Among the vehicles in the lane at step k, ordered by front-bumper position
x (largest first), the vehicle ahead of i is the one just before it; the first has none
(−1). The order only changes when the membership does: two vehicles in the lane cannot pass
each other without their gap reaching 0, and a gap ≤ 0 is a collision that ends the run
(:mod:`cacc_mpc.simulation`). So the map ``ahead`` is recomputed only at the steps where a
vehicle enters or leaves (:meth:`Lane.update`), by sorting the members by position, and is
constant in between: a run is a few *segments* of constant ``ahead``, which the recorder
uses to write ``gap_m`` to each vehicle's actual target (:meth:`Lane.segments`).

The answers are used by the radar (its target), the loop's gaps and collision check, the
observation's ``target_id`` and the recorded ``gap_m``/``range_rate_mps``/``ttc_inv_1ps``;
V2V keeps its own topology (who sends to whom, :mod:`cacc_mpc.channel`) and routes a
message as "from the vehicle ahead" only when its sender is the receiver's target here.

Nothing here depends on a controller or a plant; a co-simulation backend can answer the
same queries from its own road network.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

NONE = -1
"""``ahead`` of a vehicle with no vehicle ahead of it in the lane (or not in the lane)."""


def steps_of(times_s: Sequence[float], step_s: float, n_steps: int) -> list[int]:
    """The first plant step at or after each time (a time at or after the run's end: ``n_steps``,
    never within the run); robust to times of any size (no overflow of the step count)."""
    return [math.ceil(min(t / step_s, n_steps) - 1e-9) if math.isfinite(t) else n_steps for t in times_s]


class Lane:
    """Membership and order of one lane over a run (module docstring).

    ``entry_step[i]`` and ``exit_step[i]`` bound the steps vehicle i is in the lane
    (``entry ≤ k < exit``); ``exit_step[i] = n_steps`` for a vehicle that never leaves.
    ``initial_positions_m`` orders the vehicles at step 0 (rows need not be in lane order).
    """

    def __init__(
        self, entry_step: Sequence[int], exit_step: Sequence[int], n_steps: int, initial_positions_m: Sequence[float]
    ) -> None:
        n = len(entry_step)
        if len(exit_step) != n or len(initial_positions_m) != n:
            raise ValueError("entry_step, exit_step and initial_positions_m need one value per vehicle")
        self.n_vehicles = n
        self.n_steps = n_steps
        self.entry_step = [int(s) for s in entry_step]
        self.exit_step = [min(int(s), n_steps) for s in exit_step]
        self.events: list[int] = sorted({s for s in (*self.entry_step, *self.exit_step) if 0 < s < n_steps})
        """The steps at which a vehicle enters or leaves (the order is recomputed there)."""
        self._next_event = 0
        self.ahead: list[int] = []
        """The vehicle ahead of each vehicle now (:data:`NONE`: none, or not in the lane)."""
        self.chain = False
        """Whether :attr:`ahead` is now the rows' order, vehicle i behind i − 1 for every
        follower (the loop's fast path: every gap is x_{i−1} − L_{i−1} − x_i)."""
        self._segments: list[tuple[int, list[int]]] = []
        self._order(0, initial_positions_m)

    @classmethod
    def of_rows(cls, n_vehicles: int, n_steps: int) -> Lane:
        """Every vehicle in the lane all run, in the rows' order."""
        return cls([0] * n_vehicles, [n_steps] * n_vehicles, n_steps, [-float(i) for i in range(n_vehicles)])

    @property
    def static(self) -> bool:
        """Whether no vehicle enters or leaves during the run (the order never changes)."""
        return not self.events

    def in_lane(self, vehicle: int, step: int) -> bool:
        """Whether ``vehicle`` is in the lane at ``step`` (seen, heard as the car ahead, hittable)."""
        return self.entry_step[vehicle] <= step < self.exit_step[vehicle]

    def members(self, step: int) -> list[int]:
        """The vehicles in the lane at ``step``, in row order."""
        return [i for i in range(self.n_vehicles) if self.in_lane(i, step)]

    def ahead_of(self, vehicle: int) -> int:
        """The vehicle ahead of ``vehicle`` now, :data:`NONE` if none (the last :meth:`update`)."""
        return self.ahead[vehicle]

    def update(self, step: int, positions_m: Sequence[float]) -> bool:
        """Recompute :attr:`ahead` if ``step`` is a lane event (a vehicle enters or leaves),
        ordering the members by ``positions_m``; True when it changed."""
        events = self.events
        if self._next_event >= len(events) or events[self._next_event] != step:
            return False
        self._next_event += 1
        before = self.ahead
        self._order(step, positions_m)
        return self.ahead != before

    def take_ahead(self, ahead: list[int]) -> bool:
        """Take :attr:`ahead` from another simulator that answers who is ahead of whom (a
        co-simulation, :mod:`cacc_mpc.cosim`: rows beyond this lane's vehicles are that
        simulator's own); True when it changed. The segments are not recorded."""
        if ahead == self.ahead:
            return False
        self.ahead = list(ahead)
        self.chain = self.ahead[1:] == list(range(self.n_vehicles - 1))
        return True

    def _order(self, step: int, positions_m: Sequence[float]) -> None:
        members = sorted(self.members(step), key=lambda i: (-positions_m[i], i))
        ahead = [NONE] * self.n_vehicles
        for front, behind in itertools.pairwise(members):
            ahead[behind] = front
        self.ahead = ahead
        self.chain = ahead[1:] == list(range(self.n_vehicles - 1))
        if self._segments and self._segments[-1][0] == step:
            self._segments[-1] = (step, ahead)
        else:
            self._segments.append((step, ahead))

    def segments(self, last_step: int) -> list[tuple[int, int, list[int]]]:
        """(first step, end step, ahead) of each stretch of constant :attr:`ahead` so far,
        up to and including ``last_step``."""
        out = []
        for k, (start, ahead) in enumerate(self._segments):
            end = self._segments[k + 1][0] if k + 1 < len(self._segments) else self.n_steps
            end = min(end, last_step + 1)
            if start < end:
                out.append((start, end, ahead))
        return out
