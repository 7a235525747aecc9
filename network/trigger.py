"""Event-triggered sending: a node sends only when its coordination law asks, at its network's
next opportunity to send.

An *opportunity* is a step at which the node's network lets it send: a step of its send schedule
(every step, or a send period), or with an acoustic channel a step in which its MAC starts a
packet (a TDMA slot, an ALOHA chance after its backoff: network/acoustic/mac.py). A *request* is
the law's ``transmit`` output at a step: 0 no, else a reason code.  A request waits (is latched)
until the next opportunity, which sends the newest value with the request's reason; an opportunity
without a request stays silent: the TDMA slot unused, the ALOHA chance let go, the schedule step
with nothing to carry.  A node whose law has no ``transmit`` output has no gate and sends at
every opportunity, as before.

Pure: no Zenoh, no wall clock; the station (network/station.py) and the acoustic channel's engine see
the same opportunities, since both derive them from the plan.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator

# transmit's codes -> network.csv's reason; 0 is "no request" (a silent opportunity).
REASONS = {1: "trigger", 2: "heartbeat", 3: "request"}
REQUEST = 3            # a Boolean transmit output that is true
SILENT = 0
_EPS = 1e-9            # as network/acoustic/engine.py: a start on a step boundary belongs to that step


def reason_name(code: int) -> str:
    """network.csv's word for a reason code (``""``: sent every opportunity, no gate); a code
    we do not know is a plain request."""
    return REASONS.get(code, "request") if code else ""


class SendGate:
    """Latches a node's requests until its next opportunity (call :meth:`offer` every step, in order)."""

    def __init__(self, opportunity: Callable[[int], bool]) -> None:
        self._opportunity = opportunity
        self._pending = SILENT
        self.sent = 0              # messages that left

    def offer(self, step: int, request: int) -> int:
        """The reason code sent at ``step`` (SILENT: nothing leaves at this step)."""
        if request and (not self._pending or request < self._pending):   # a trigger outranks a heartbeat
            self._pending = int(request)
        if not self._opportunity(step) or not self._pending:
            return SILENT
        code, self._pending = self._pending, SILENT
        self.sent += 1
        return code


def step_of(t: float, h: float) -> int:
    """The step a time falls in (a start at k h, within rounding, belongs to step k)."""
    return math.floor(t / h + _EPS)


def mac_opportunities(times: Iterator[float], h: float) -> Callable[[int], bool]:
    """Steps with a MAC start, from the MAC's increasing start times; asked in increasing order."""
    state = {"next": next(times, None)}

    def opportunity(step: int) -> bool:
        t = state["next"]
        found = False
        while t is not None and step_of(t, h) <= step:
            found = found or step_of(t, h) == step
            t = next(times, None)
        state["next"] = t
        return found
    return opportunity


def gate_for(plan, node: str) -> SendGate:
    """``node``'s gate on ``plan`` (a network.plan.NetworkPlan): its MAC's starts with an acoustic
    channel, else its send schedule's steps."""
    channel = plan.channel
    if channel is not None:
        return SendGate(mac_opportunities(channel.mac.times(node, channel.seed), channel.step))
    return SendGate(plan.send_schedule(node).sends)


def opportunity_steps(plan, node: str, n_steps: int) -> list[int] | None:
    """For a process elsewhere: ``node``'s MAC start steps in [0, n_steps] with an acoustic channel;
    None without one (its send schedule, which it has, says)."""
    if plan.channel is None:
        return None
    opportunity = gate_for(plan, node)._opportunity
    return [k for k in range(n_steps + 1) if opportunity(k)]
