"""Common random numbers: one random stream per source of randomness of a run.

Every random quantity of a run comes from its own ``numpy.random.Generator``, keyed by the
root entropy (the scenario's seed) and by what the quantity belongs to::

    SeedSequence(entropy=seed, spawn_key=(stream, *identity))  →  PCG64  →  Generator

with ``stream`` one of :class:`Stream` and ``identity`` the link (sender, receiver) or the
vehicle (leader = 0). The latency of link 1 → 2, its losses, each sender's broadcast phase,
each radar's range noise, range-rate noise and dropouts are so many independent streams,
each drawn from its start, one value per broadcast or per plant step, so that the first m
values of a stream never depend on how many are drawn.

Why: studies compare settings (a platoon of 8 against one of 20, 170 s against 200 s, one
link's channel against another's). With one generator drawn in sequence every such change
moved every draw after it, so a difference between two runs mixed the effect of the setting
with a new realisation of the noise. With one stream per source, a run with more vehicles,
more time or another config on some link has exactly the same draws everywhere else: the
comparison is paired (common random numbers; Law, *Simulation Modeling and Analysis*,
ch. 11), and its variance is that of the effect, not of two independent realisations.

The streams are as stable as numpy's: ``SeedSequence`` and ``PCG64`` are bit-stable across
numpy versions (NEP 19); the distributions drawn from them (``normal``, ``random``) are
numpy's and may change with a major numpy release.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from .errors import ConfigTypeError, check_int

ROOT_ENTROPY_BOUND = 2**63
"""An explicit generator stands for the root entropy ``rng.integers(ROOT_ENTROPY_BOUND)``,
its one draw (:meth:`RandomStreams.from_generator`)."""


class Stream(IntEnum):
    """The first element of a stream's key: which quantity it draws (never renumber one:
    the numbers are part of every seeded realisation)."""

    LINK_LATENCY = 1
    """Latency of each broadcast on link (sender, receiver): one uniform per broadcast."""
    LINK_LOSS = 2
    """Loss of each broadcast on link (sender, receiver): one uniform per broadcast."""
    BROADCAST_PHASE = 3
    """The sender's broadcast phase (sender): one integer."""
    RADAR_RANGE_NOISE = 4
    """Range noise of the radar of (vehicle): one normal per plant step."""
    RADAR_RANGE_RATE_NOISE = 5
    """Range-rate noise of the radar of (vehicle): one normal per plant step."""
    RADAR_DROPOUT = 6
    """Dropouts of the radar of (vehicle): one uniform per plant step."""
    SUMO_SEED = 7
    """SUMO's own ``--seed`` in a co-simulation (no identity): one integer
    (:func:`cacc_mpc.cosim.loop.draw_sumo_seed`); SUMO draws its drivers' imperfection, speed factors
    and flow departures from it."""


class RandomStreams:
    """The root of a run's random streams: ``generator(stream, *identity)`` is the stream
    of one quantity of one link or vehicle, the same for the same root and key whatever
    else the run draws."""

    def __init__(self, entropy: int) -> None:
        self.entropy = check_int("RandomStreams.entropy", entropy, 0)

    @classmethod
    def from_generator(cls, rng: np.random.Generator) -> RandomStreams:
        """The streams an explicit generator stands for: its one draw
        ``rng.integers(2**63)`` is the root entropy (so ``simulate(sc, rng=g)`` is
        ``simulate(sc)`` with ``seed`` that draw, and reproducible from it)."""
        if not isinstance(rng, np.random.Generator):
            raise ConfigTypeError(f"random streams need a numpy.random.Generator or RandomStreams, got {rng!r}")
        return cls(int(rng.integers(ROOT_ENTROPY_BOUND)))

    @classmethod
    def of(cls, source: RandomStreams | np.random.Generator) -> RandomStreams:
        """``source`` itself, or the streams a generator stands for (:meth:`from_generator`)."""
        return source if isinstance(source, RandomStreams) else cls.from_generator(source)

    def generator(self, stream: Stream, *identity: int) -> np.random.Generator:
        """The generator of ``stream`` for the link or vehicle ``identity``."""
        key = (int(stream), *(int(i) for i in identity))
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.entropy, spawn_key=key)))

    def __repr__(self) -> str:
        return f"RandomStreams(entropy={self.entropy})"
