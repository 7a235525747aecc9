"""theory.delivered: the graph of neighbours present from a run's deliveries, against the receive
rule of network.station.Port stated step by step (newest delivered by send step, fresh for
`freshness` steps), the edge rule of theory.graphs, and streaming in blocks."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from network.wire import MessageRecord
from theory.delivered import DeliveredConnectivity
from theory.graphs import is_connected

NODES = ("a", "b", "c", "d")
LINKS = [("a", "b"), ("b", "a"), ("b", "c"), ("c", "b"), ("c", "d"), ("d", "c"), ("a", "d")]   # a->d one way


def _records(rng, n_steps: int, p_loss: float, max_delay: int) -> list[MessageRecord]:
    out = []
    for s in range(n_steps + 1):
        for src, dst in LINKS:   # one message per link and send step, in send order
            if rng.random() < p_loss:
                out.append(MessageRecord(s, src, dst, 0.0, False, None))
            else:
                out.append(MessageRecord(s, src, dst, 0.0, True, s + int(rng.integers(1, max_delay + 1))))
    return out


def _by_the_rule(records, n_steps: int, fresh: int) -> float:
    """The receive rule, step by step: present iff the newest delivered (by send) is fresh."""
    connected = 0
    index = {n: i for i, n in enumerate(NODES)}
    for k in range(n_steps):
        present = set()
        for link in LINKS:
            got = [(r.send_step, r.deliver_step) for r in records
                   if (r.src, r.dst) == link and r.delivered and r.deliver_step <= k]
            if got and k - max(got)[1] < fresh:
                present.add(link)
        edges = [(index[i], index[j]) for i, j in itertools.combinations(NODES, 2)
                 if (i, j) in present and (j, i) in present]   # both directions: THE edge rule
        connected += is_connected(len(NODES), edges)
    return connected / n_steps


@pytest.mark.parametrize("seed, p_loss, max_delay, fresh", [(1, 0.2, 1, 1), (2, 0.3, 6, 3), (3, 0.6, 12, 4),
                                                             (4, 0.0, 3, 1), (5, 0.9, 2, 10)])
@pytest.mark.parametrize("block", [1, 7, 10_000])
def test_fraction_is_the_receive_rule_step_by_step(seed, p_loss, max_delay, fresh, block):
    n = 120
    records = _records(np.random.default_rng(seed), n, p_loss, max_delay)   # delays vary: out of order
    graph = DeliveredConnectivity(NODES, LINKS, n, fresh)
    for i in range(0, len(records), block):
        graph(records[i: i + block])
    assert graph.fraction(n) == pytest.approx(_by_the_rule(records, n, fresh), abs=1e-15)


def test_an_older_message_delivered_later_does_not_make_its_sender_present():
    # b -> a: send 0 arrives at 10, send 1 arrives at 4; a -> b always fresh
    records = [MessageRecord(0, "b", "a", 0.0, True, 10), MessageRecord(1, "b", "a", 0.0, True, 4)]
    records += [MessageRecord(s, "a", "b", 0.0, True, s) for s in range(2, 12)]
    records.sort(key=lambda r: r.send_step)
    graph = DeliveredConnectivity(("a", "b"), [("a", "b"), ("b", "a")], 12, 2)
    graph(records)
    # present on [4, 6) only (send 1 from 4; send 0 at 10 is older): steps 4 and 5 of 12
    assert graph.fraction(12) == pytest.approx(2 / 12)


def test_a_one_way_link_is_no_edge_and_records_must_come_in_send_order():
    graph = DeliveredConnectivity(("a", "b"), [("a", "b")], 10, 100)
    graph([MessageRecord(0, "a", "b", 0.0, True, 1)])
    assert graph.fraction(10) == 0.0
    with pytest.raises(ValueError, match="send order"):
        graph([MessageRecord(5, "a", "b", 0.0, True, 6), MessageRecord(4, "a", "b", 0.0, True, 6)])


def test_memory_holds_the_records_in_flight_only():
    graph = DeliveredConnectivity(("a", "b"), [("a", "b"), ("b", "a")], 100_000, 1)
    for s in range(100_000):
        graph([MessageRecord(s, "a", "b", 0.0, True, s + 3), MessageRecord(s, "b", "a", 0.0, True, s + 3)])
    assert max(len(p.intervals) for p in graph._links.values()) <= 2
    assert graph.fraction(100_000) == pytest.approx((100_000 - 3) / 100_000)
