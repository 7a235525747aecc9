"""The network of a run in simulation steps (pure, no Zenoh, no configuration files).

Time is an integer step counter k (t = k*h). The configuration layer (cosim/config/) turns the
seconds of a scenario's ``[network]`` table into whole steps once and builds a
:class:`NetworkPlan` from these types, so deciding a message never touches floats and a run's
deliveries do not depend on rounding. The keys of ``[network]`` are in docs/scenarios.md.

A message sent by ``src`` at step ``s`` on the directed link ``src -> dst`` is delivered at step
``s + d(s)`` or dropped, where ``d(s)`` is the link's delay at send time (constant, or piecewise
constant over time, plus a seeded jitter in whole steps). It is delivered iff

- the link *state* (:class:`LinkSchedule`: always up, periodic outage, explicit down intervals,
  a switching sequence of graphs, or all of them together) is up at the plan's *gate* step, and
- the per-message *loss* draw (:class:`LossModel`: Bernoulli or Gilbert-Elliott, seeded) passes.

The gate: ``gate="receive"`` (default; the paper's eqs (3.7)/(6.2)): gamma_j(t - tau) is used at
t iff the link is up at t, so the link is evaluated at the delivery step; ``gate="send"``: the
message must leave while the link is up, so the link is evaluated at the send step ``s``. With
zero delay both gates coincide.

Randomness is counter based (network/rng.py): a decision is a pure function of (seed, src, dst,
send_step) and the scenario, whatever order steps are asked in, so the emulator, the monolithic
reference and processes elsewhere agree. The two sequential pieces, the Gilbert-Elliott channel
state and first-in-first-out order under jitter, are computed step by step from step 0 and
memoized.

Nodes need not send every step: a :class:`SendSchedule` (period, offset) says at which steps a
node publishes. ``freshness_steps`` says how long a delivered message keeps its sender present
at the receiver.

The rooms: network/rng.py (splitmix64 streams), network/links.py (link state),
network/loss.py (loss models, jitter), network/plan.py (send schedules, links, deciders, the
plan). This module is the public import point for all of them.
"""

from __future__ import annotations

from .links import (AllUp, AlwaysUp, DownIntervals, GraphSwitching, LinkSchedule, PeriodicOutage,
                    SwitchedEdge, all_up, edge)
from .loss import BernoulliLoss, GilbertElliottLoss, Jitter, LossModel
from .plan import (EVERY_STEP, GATES, Decider, Gate, Link, NetworkPlan, SendSchedule, decide_link)
from .rng import draw64, mix64, rng_key, stable_hash, threshold

__all__ = [
    "AllUp", "AlwaysUp", "BernoulliLoss", "Decider", "DownIntervals", "EVERY_STEP", "GATES", "Gate",
    "GilbertElliottLoss", "GraphSwitching", "Jitter", "Link", "LinkSchedule", "LossModel",
    "NetworkPlan", "PeriodicOutage", "SendSchedule", "SwitchedEdge", "all_up", "decide_link",
    "draw64", "edge", "mix64", "rng_key", "stable_hash", "threshold",
]
