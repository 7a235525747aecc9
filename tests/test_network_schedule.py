"""Link schedules, gates and the [network] config parser (pure, no Zenoh)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.config import NetworkConfigError, plan_from_config
from network.schedule import (
    AlwaysUp,
    Link,
    NetworkPlan,
    PeriodicOutage,
)

NODES = ("auv1", "auv2", "auv3")
H = 0.1


def paper_cfg(**overrides: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "topology": [["auv1", "auv2"], ["auv2", "auv3"]],
        "delay": 5.0,
        "gate": "receive",
        "outage": {"period": 10.0, "fraction_down": 0.75, "phase": 0.0},
    }
    cfg.update(overrides)
    return cfg


def up_count(period: int, down: int, phase: int, start: int, n: int) -> int:
    """Up steps in [start, start+n), by arithmetic on whole periods (independent of is_up)."""

    def up_before(x: int) -> int:  # up steps in [phase', phase' + x) for x >= 0
        return (x // period) * (period - down) + max(0, x % period - down)

    off = (start - phase) % period
    return up_before(off + n) - up_before(off)


# --- schedules -------------------------------------------------------------


def test_paper_outage_is_75_steps_down_then_25_up() -> None:
    plan = plan_from_config(paper_cfg(), NODES, H)
    schedule = plan.links[("auv1", "auv2")].schedule
    assert schedule == PeriodicOutage(period_steps=100, down_steps=75, phase_steps=0)
    one_period = [schedule.is_up(k) for k in range(100)]
    assert one_period == [False] * 75 + [True] * 25
    for k in range(-300, 300):  # periodic both ways, also before the phase
        assert schedule.is_up(k) == one_period[k % 100], k


def test_phase_shifts_the_down_window() -> None:
    s = PeriodicOutage(period_steps=100, down_steps=75, phase_steps=30)
    assert [s.is_up(k) for k in (4, 5, 29, 30, 104, 105, 129, 130, -71, -70)] == [
        False, True, True, False, False, True, True, False, True, False,
    ]


def test_fraction_zero_and_one() -> None:
    never_down = plan_from_config(paper_cfg(outage={"period": 10.0, "fraction_down": 0.0}), NODES, H)
    always_down = plan_from_config(paper_cfg(outage={"period": 10.0, "fraction_down": 1}), NODES, H)
    assert all(never_down.links[("auv1", "auv2")].schedule.is_up(k) for k in range(300))
    assert not any(always_down.links[("auv1", "auv2")].schedule.is_up(k) for k in range(300))


def test_schedule_invariants_are_checked() -> None:
    with pytest.raises(ValueError, match="period_steps"):
        PeriodicOutage(0, 0)
    with pytest.raises(ValueError, match="down_steps"):
        PeriodicOutage(10, 11)
    with pytest.raises(ValueError, match="delay_steps"):
        Link("a", "b", AlwaysUp(), -1)


# --- gates -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("gate", "delivered_mod_100"),
    [
        # receive: up at s+50, i.e. (s+50) % 100 >= 75  <=>  s % 100 in [25, 50)
        ("receive", range(25, 50)),
        # send: up at s  <=>  s % 100 in [75, 100)
        ("send", range(75, 100)),
    ],
)
def test_decide_gates_under_5s_delay(gate: str, delivered_mod_100: range) -> None:
    plan = plan_from_config(paper_cfg(gate=gate), NODES, H)
    assert plan.gate == gate
    for src, dst in plan.links:
        delivered = {s: plan.decide(src, dst, s) for s in range(300) if plan.decide(src, dst, s) is not None}
        expected = {s for s in range(300) if s % 100 in delivered_mod_100}
        assert set(delivered) == expected
        assert all(d == s + 50 for s, d in delivered.items())


def test_gates_coincide_without_delay() -> None:
    recv = plan_from_config(paper_cfg(delay=0.0, gate="receive"), NODES, H)
    send = plan_from_config(paper_cfg(delay=0.0, gate="send"), NODES, H)
    for s in range(-100, 300):
        assert recv.decide("auv2", "auv3", s) == send.decide("auv2", "auv3", s)


@settings(max_examples=300, deadline=None)
@given(
    period=st.integers(1, 60),
    data=st.data(),
    delay=st.integers(0, 120),
    gate=st.sampled_from(["receive", "send"]),
    h=st.sampled_from([0.1, 0.05, 0.2, 1.0, 0.01]),
    start=st.integers(-500, 500),
    n=st.integers(0, 400),
)
def test_delivered_count_equals_up_steps_at_gate(
    period: int, data: st.DataObject, delay: int, gate: str, h: float, start: int, n: int
) -> None:
    down = data.draw(st.integers(0, period), label="down")
    phase = data.draw(st.integers(-3 * period, 3 * period), label="phase")
    # Through the parser, in seconds: also checks that float seconds compile to these steps.
    cfg = {
        "topology": [["auv1", "auv2"]],
        "delay": delay * h,
        "gate": gate,
        "outage": {"period": period * h, "fraction_down": down / period, "phase": phase * h},
    }
    plan = plan_from_config(cfg, NODES, h)
    link = plan.links[("auv1", "auv2")]
    assert link.delay_steps == delay
    sends = range(start, start + n)
    deliveries = [plan.decide("auv1", "auv2", s) for s in sends]
    gate_start = start + delay if gate == "receive" else start
    assert sum(d is not None for d in deliveries) == up_count(period, down, phase, gate_start, n)
    assert all(d == s + delay for s, d in zip(sends, deliveries) if d is not None)


# --- plan ------------------------------------------------------------------


def test_plan_indexes() -> None:
    plan = plan_from_config(paper_cfg(), NODES, H)
    assert plan.nodes == NODES
    assert set(plan.links) == {("auv1", "auv2"), ("auv2", "auv1"), ("auv2", "auv3"), ("auv3", "auv2")}
    assert [l.dst for l in plan.out_links("auv2")] == ["auv1", "auv3"]
    assert plan.out_links("auv1") == (plan.links[("auv1", "auv2")],)
    assert plan.in_sources("auv2") == ("auv1", "auv3")
    assert plan.in_sources("auv3") == ("auv2",)
    assert plan.min_delay_steps == 50
    with pytest.raises(KeyError):
        plan.decide("auv1", "auv3", 0)


def test_plan_rejects_inconsistent_links() -> None:
    link = Link("a", "b", AlwaysUp(), 0)
    with pytest.raises(ValueError, match="does not match"):
        NetworkPlan(links={("b", "a"): link})
    with pytest.raises(ValueError, match="not in nodes"):
        NetworkPlan(links={("a", "b"): link}, nodes=("a",))
    with pytest.raises(ValueError, match="gate"):
        NetworkPlan(links={}, gate="sideways")  # type: ignore[arg-type]


def test_defaults_and_per_link_overrides() -> None:
    cfg = {
        "topology": [["auv1", "auv2"], ["auv2", "auv3"]],
        "delay": 5.0,
        "outage": {"period": 10.0, "fraction_down": 0.75},
        "links": [
            {"between": ["auv1", "auv2"], "delay": 2.0,
             "outage": {"period": 20.0, "fraction_down": 0.5, "phase": 1.0}},
            {"from": "auv3", "to": "auv2", "outage": "none"},
        ],
    }
    plan = plan_from_config(cfg, NODES, H)
    assert plan.gate == "receive"
    for key in (("auv1", "auv2"), ("auv2", "auv1")):
        assert plan.links[key].delay_steps == 20
        assert plan.links[key].schedule == PeriodicOutage(200, 100, 10)
    assert plan.links[("auv3", "auv2")] == Link("auv3", "auv2", AlwaysUp(), 50)
    assert plan.links[("auv2", "auv3")] == Link("auv2", "auv3", PeriodicOutage(100, 75, 0), 50)
    assert plan.min_delay_steps == 20

    bare = plan_from_config({"topology": [["auv1", "auv3"]]}, NODES, H)
    assert bare.links[("auv3", "auv1")] == Link("auv3", "auv1", AlwaysUp(), 0)
    assert bare.in_sources("auv2") == ()
    assert plan_from_config({"topology": []}, NODES, H).links == {}


# --- config errors -----------------------------------------------------------


def links_cfg(*entries: dict[str, Any]) -> dict[str, Any]:
    return paper_cfg(links=list(entries))


BAD_CONFIGS = [
    (paper_cfg(dealy=5.0), r"^network: unknown key\(s\) network\.dealy; did you mean delay\? \(allowed: delay, jitter, outage, "
     r"down, loss, topology, seed, gate, freshness, switching, send, links, channel\)$"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": 0.5, "phaze": 0}),
     r"^network\.outage: unknown key\(s\) network\.outage\.phaze; did you mean phase\? \(allowed: period, fraction_down, phase\)$"),
    (links_cfg({"between": ["auv1", "auv2"], "dely": 1.0}),
     r"^network\.links\[0\]: unknown key\(s\) network\.links\[0\]\.dely; did you mean delay\? \(allowed: delay, jitter, outage, "
     r"down, loss, between, from, to\)$"),
    (links_cfg({"between": ["auv1", "auv2"], "outage": {"period": 10.0, "fraction_down": 0.5, "x": 1}}),
     r"^network\.links\[0\]\.outage: unknown key\(s\) network\.links\[0\]\.outage\.x \(allowed: period, fraction_down, phase\)$"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": 1.5}),
     r"^network\.outage\.fraction_down: expected a number in \[0, 1\], got 1\.5$"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": -0.1}), r"^network\.outage\.fraction_down: expected a number in \[0, 1\]"),
    (paper_cfg(delay=0.25), r"^network\.delay: .*must be a multiple of the communication step h = 0\.1 s$"),
    (paper_cfg(outage={"period": 10.05, "fraction_down": 0.5}), r"^network\.outage\.period: .*must be a multiple of .*h = 0\.1"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": 0.5, "phase": 0.33}), r"^network\.outage\.phase: .*must be a multiple of .*h"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": 0.333}),
     r"^network\.outage\.fraction_down: down time fraction_down\*period = .*must be a multiple of .*h"),
    (links_cfg({"between": ["auv1", "auv2"], "delay": 0.15}), r"^network\.links\[0\]\.delay: .*multiple of .*h"),
    (paper_cfg(outage={"period": 0.0, "fraction_down": 0.5}), r"^network\.outage\.period: expected a number > 0 s, got 0\.0$"),
    (paper_cfg(outage={"period": -10, "fraction_down": 0.5}), r"^network\.outage\.period: expected a number > 0 s"),
    (links_cfg({"between": ["auv1", "auv2"], "outage": {"period": 0, "fraction_down": 0.5}}),
     r"^network\.links\[0\]\.outage\.period: expected a number > 0"),
    (paper_cfg(outage={"fraction_down": 0.5}), r"^network\.outage\.period: required key is missing$"),
    (paper_cfg(delay=-1.0), r"^network\.delay: expected a delay >= 0 s, got -1\.0$"),
    (links_cfg({"from": "auv1", "to": "auv2", "delay": -0.1}), r"^network\.links\[0\]\.delay: expected a delay >= 0 s"),
    (paper_cfg(delay="5"), r"^network\.delay: expected a finite number, got '5'$"),
    (paper_cfg(delay=True), r"^network\.delay: expected a finite number, got True$"),
    (paper_cfg(delay=float("nan")), r"^network\.delay: expected a finite number"),
    (paper_cfg(gate="both"), r"^network\.gate: expected one of receive, send, got 'both'$"),
    (paper_cfg(outage="never"), r'^network\.outage: expected a table or "none", got \'never\'$'),
    (paper_cfg(outage=[10.0, 0.5]), r"^network\.outage: expected a table"),
    (paper_cfg(topology=[["auv1", "auv9"]]), r"^network\.topology\[0\]\[1\]: unknown node 'auv9'; known nodes: auv1, auv2, auv3$"),
    (paper_cfg(topology=[["auv1", "auv2", "auv3"]]), r"^network\.topology\[0\]: expected a pair of node names"),
    (paper_cfg(topology=[["auv1", "auv1"]]), r"^network\.topology\[0\]: a link needs two distinct nodes"),
    (paper_cfg(topology="auv1-auv2"), r"^network\.topology: expected a list of node pairs"),
    (paper_cfg(topology=[["auv1", "auv2"], ["auv2", "auv1"]]), r"^network\.topology\[1\]: edge 'auv2'-'auv1' is listed twice$"),
    ({"delay": 1.0}, r"^network\.topology: required key is missing"),
    (links_cfg({"between": ["auv1", "auv3"]}), r"^network\.links\[0\]: 'auv1'-'auv3' is not an edge of network\.topology$"),
    (links_cfg({"from": "auv3", "to": "auv1"}), r"^network\.links\[0\]: 'auv3'-'auv1' is not an edge"),
    (links_cfg({"from": "auv1", "to": "auv7"}), r"^network\.links\[0\]\.to: unknown node 'auv7'"),
    (links_cfg({"between": ["auv1", "auv2"]}, {"between": ["auv2", "auv1"], "delay": 1.0}),
     r"^network\.links\[1\]: link 'auv2' -> 'auv1' is listed twice \(also in network\.links\[0\]\)$"),
    (links_cfg({"between": ["auv2", "auv3"]}, {"from": "auv3", "to": "auv2"}),
     r"^network\.links\[1\]: link 'auv3' -> 'auv2' is listed twice"),
    (links_cfg({"from": "auv1", "to": "auv2"}, {"from": "auv1", "to": "auv2"}),
     r"^network\.links\[1\]: link 'auv1' -> 'auv2' is listed twice"),
    (links_cfg({"between": ["auv1", "auv2"], "from": "auv1", "to": "auv2"}),
     r"^network\.links\[0\]: give either 'between' or both 'from' and 'to'$"),
    (links_cfg({"delay": 1.0}), r"^network\.links\[0\]: give either 'between' or both"),
    (links_cfg({"from": "auv1"}), r"^network\.links\[0\]\.to: required"),
    (paper_cfg(links={"between": ["auv1", "auv2"]}), r"^network\.links: expected a list of tables"),
    (links_cfg("auv1-auv2"), r"^network\.links\[0\]: expected a table"),  # type: ignore[arg-type]
]


@pytest.mark.parametrize(("cfg", "message"), BAD_CONFIGS)
def test_config_errors_name_the_key(cfg: dict[str, Any], message: str) -> None:
    with pytest.raises(NetworkConfigError, match=message):
        plan_from_config(cfg, NODES, H)


def test_config_error_is_a_value_error_and_prefix_is_configurable() -> None:
    assert issubclass(NetworkConfigError, ValueError)
    with pytest.raises(NetworkConfigError, match=r"^scenario\.net\.delay: expected a delay >= 0"):
        plan_from_config(paper_cfg(delay=-5.0), NODES, H, path="scenario.net")


def test_bad_step_is_rejected() -> None:
    for h in (0.0, -0.1, float("inf"), True):
        with pytest.raises(ValueError, match="communication step"):
            plan_from_config(paper_cfg(), NODES, h)  # type: ignore[arg-type]


# =============================================================================
# Schedules beyond the paper: down intervals, switching graphs, random loss,
# jitter, piecewise delays, send periods, freshness, seeds.

import math  # noqa: E402
import os  # noqa: E402
import random  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from network.schedule import (  # noqa: E402
    AllUp,
    BernoulliLoss,
    DownIntervals,
    GilbertElliottLoss,
    GraphSwitching,
    Jitter,
    SendSchedule,
    SwitchedEdge,
    decide_link,
    draw64,
    rng_key,
    stable_hash,
)

REPO = Path(__file__).resolve().parents[1]
TOPO3 = [["auv1", "auv2"], ["auv2", "auv3"], ["auv1", "auv3"]]


def one_link(**extra: Any) -> dict[str, Any]:
    return {"topology": [["auv1", "auv2"]], **extra}


def decisions(plan: NetworkPlan, src: str, dst: str, steps: range) -> list[int | None]:
    return [plan.decide(src, dst, s) for s in steps]


# --- explicit down intervals --------------------------------------------------


@st.composite
def disjoint_intervals(draw: st.DrawFn) -> list[tuple[int, int]]:
    """Sorted, non-overlapping half-open [a, b) step intervals (touching allowed)."""
    n = draw(st.integers(0, 6))
    t, out = 0, []
    for _ in range(n):
        t += draw(st.integers(0, 30))
        length = draw(st.integers(1, 40))
        out.append((t, t + length))
        t += length
    return out


@settings(max_examples=200, deadline=None)
@given(intervals=disjoint_intervals(), delay=st.integers(0, 30),
       gate=st.sampled_from(["receive", "send"]), h=st.sampled_from([0.1, 0.05, 1.0]))
def test_down_intervals_drop_exactly_inside(intervals: list[tuple[int, int]], delay: int, gate: str,
                                            h: float) -> None:
    cfg = one_link(delay=delay * h, gate=gate, down=[[a * h, b * h] for a, b in intervals])
    plan = plan_from_config(cfg, NODES, h)
    horizon = (intervals[-1][1] if intervals else 0) + delay + 10

    def down(k: int) -> bool:
        return any(a <= k < b for a, b in intervals)

    for s in range(-5, horizon):
        at = s + delay if gate == "receive" else s
        assert plan.decide("auv1", "auv2", s) == (None if down(at) else s + delay), s
        assert plan.links[("auv1", "auv2")].schedule.is_up(s) == (not down(s))


def test_down_intervals_are_half_open_and_per_link() -> None:
    cfg = {
        "topology": [["auv1", "auv2"], ["auv2", "auv3"]],
        "down": [[1.0, 2.0]],
        "links": [{"from": "auv3", "to": "auv2", "down": [[0.5, 0.7], [0.7, 0.8]]},
                  {"from": "auv2", "to": "auv3", "down": []}],
    }
    plan = plan_from_config(cfg, NODES, H)
    s12 = plan.links[("auv1", "auv2")].schedule
    assert s12 == DownIntervals(((10, 20),))
    assert [s12.is_up(k) for k in (9, 10, 19, 20)] == [True, False, False, True]
    assert plan.links[("auv3", "auv2")].schedule == DownIntervals(((5, 7), (7, 8)))
    assert plan.links[("auv2", "auv3")].schedule == AlwaysUp()


def test_down_intervals_and_outage_and_switching_combine() -> None:
    cfg = {
        "topology": [["auv1", "auv2"], ["auv2", "auv3"]],
        "outage": {"period": 1.0, "fraction_down": 0.3},
        "down": [[2.0, 3.5]],
        "switching": {"graphs": [[["auv1", "auv2"]], [["auv1", "auv2"], ["auv2", "auv3"]]],
                      "durations": [0.4, 0.6]},
    }
    plan = plan_from_config(cfg, NODES, H)
    for (a, b), link in plan.links.items():
        assert isinstance(link.schedule, AllUp)
        for k in range(-20, 100):
            outage_up = k % 10 >= 3
            down_up = not 20 <= k < 35
            graph = 0 if k % 10 < 4 else 1
            switch_up = {a, b} == {"auv1", "auv2"} or graph == 1
            assert link.schedule.is_up(k) == (outage_up and down_up and switch_up), (a, b, k)


# --- switching sequences of graphs ------------------------------------------------

EDGES3 = [("auv1", "auv2"), ("auv2", "auv3"), ("auv1", "auv3")]


@settings(max_examples=200, deadline=None)
@given(
    graphs=st.lists(st.lists(st.sampled_from(EDGES3), unique=True), min_size=1, max_size=5),
    data=st.data(),
    repeat=st.booleans(),
    gate=st.sampled_from(["receive", "send"]),
    delay=st.integers(0, 20),
)
def test_switching_follows_the_expanded_sequence(graphs: list[list[tuple[str, str]]], data: st.DataObject,
                                                 repeat: bool, gate: str, delay: int) -> None:
    durations = data.draw(st.lists(st.integers(1, 25), min_size=len(graphs), max_size=len(graphs)))
    cfg = {
        "topology": TOPO3, "delay": delay * H, "gate": gate,
        "switching": {"graphs": [[list(e) for e in g] for g in graphs],
                      "durations": [d * H for d in durations], "repeat": repeat},
    }
    plan = plan_from_config(cfg, NODES, H)
    timeline = [frozenset(frozenset(e) for e in g) for g, d in zip(graphs, durations) for _ in range(d)]

    def graph_at(k: int) -> frozenset[frozenset[str]]:
        if repeat:
            return timeline[k % len(timeline)]
        return timeline[min(max(k, 0), len(timeline) - 1)]

    for (a, b) in plan.links:
        for s in range(-len(timeline) - 3, 2 * len(timeline) + 3):
            at = s + delay if gate == "receive" else s
            up = frozenset((a, b)) in graph_at(at)
            assert plan.decide(a, b, s) == (s + delay if up else None), (a, b, s)
    assert plan.switching is not None
    assert plan.switching.cycle_steps == len(timeline)


def test_switching_writes_a_ucm_case_no_graph_connected() -> None:
    cfg = {"topology": [["auv1", "auv2"], ["auv2", "auv3"]],
           "switching": {"graphs": [[["auv1", "auv2"]], [["auv2", "auv3"]], []],
                         "durations": [2.0, 3.0, 1.0], "repeat": False}}
    plan = plan_from_config(cfg, NODES, H)
    sw = plan.switching
    assert sw == GraphSwitching(
        (frozenset({("auv1", "auv2")}), frozenset({("auv2", "auv3")}), frozenset()), (20, 30, 10), False)
    assert [sw.index(k) for k in (-1, 0, 19, 20, 49, 50, 59, 60, 10**6)] == [0, 0, 0, 1, 1, 2, 2, 2, 2]
    assert plan.links[("auv2", "auv1")].schedule == SwitchedEdge(sw, "auv2", "auv1")
    assert plan.decide("auv3", "auv2", 25) == 25 and plan.decide("auv3", "auv2", 15) is None
    assert plan.decide("auv1", "auv2", 10**6) is None  # the last (empty) graph holds


# --- random loss --------------------------------------------------------------------


def test_splitmix64_matches_the_reference_sequence() -> None:
    # splitmix64.c (Vigna), seed 1234567: the first outputs of next().
    assert [draw64(1234567, i) for i in range(5)] == [
        6457827717110365317, 3203168211198807973, 9817491932198370423,
        4593380528125082431, 16408922859458223821,
    ]
    assert stable_hash("auv1", "auv2") != stable_hash("auv2", "auv1")
    assert stable_hash("ab", "c") != stable_hash("a", "bc")


def test_bernoulli_loss_rate_within_5_sigma() -> None:
    n = 20000
    for p, seed in ((0.2, 0), (0.05, 7), (0.5, 123), (0.9, 2)):
        plan = plan_from_config(one_link(seed=seed, loss={"model": "bernoulli", "p": p}), NODES, H)
        for src, dst in plan.links:
            lost = sum(d is None for d in decisions(plan, src, dst, range(n)))
            sigma = math.sqrt(n * p * (1 - p))
            assert abs(lost - n * p) < 5 * sigma, (p, seed, src, dst, lost)
    for p, expect in ((0.0, 0), (1.0, n)):
        plan = plan_from_config(one_link(loss={"model": "bernoulli", "p": p}), NODES, H)
        assert sum(d is None for d in decisions(plan, "auv1", "auv2", range(n))) == expect


def test_bernoulli_draws_are_independent_of_neighbours() -> None:
    # Successive draws on a link and draws on the two directions are uncorrelated:
    # P(lost at s and lost at s+1) ~ p^2, P(lost on both directions at s) ~ p^2.
    n, p = 40000, 0.3
    plan = plan_from_config(one_link(seed=5, loss={"model": "bernoulli", "p": p}), NODES, H)
    ab = [d is None for d in decisions(plan, "auv1", "auv2", range(n))]
    ba = [d is None for d in decisions(plan, "auv2", "auv1", range(n))]
    sigma = math.sqrt(n * p * p * (1 - p * p))
    assert abs(sum(x and y for x, y in zip(ab, ab[1:])) - n * p * p) < 5 * sigma
    assert abs(sum(x and y for x, y in zip(ab, ba)) - n * p * p) < 5 * sigma


GE = {"model": "gilbert-elliott", "p_good_to_bad": 0.05, "p_bad_to_good": 0.3,
      "loss_good": 0.02, "loss_bad": 0.9}


def test_gilbert_elliott_stationary_loss_within_5_sigma() -> None:
    n = 100000
    gb, bg, lg, lb = GE["p_good_to_bad"], GE["p_bad_to_good"], GE["loss_good"], GE["loss_bad"]
    pi_b = gb / (gb + bg)
    mu = pi_b * lb + (1 - pi_b) * lg
    # Asymptotic variance of the mean of the loss indicators of a two-state chain:
    # Cov(X_0, X_k) = pi_b pi_g (lb - lg)^2 lam^k for k >= 1, lam = 1 - gb - bg.
    lam = 1 - gb - bg
    var = (mu * (1 - mu) + 2 * pi_b * (1 - pi_b) * (lb - lg) ** 2 * lam / (1 - lam)) / n
    for seed in (0, 1, 2):
        plan = plan_from_config(one_link(seed=seed, loss=GE), NODES, H)
        model = plan.links[("auv1", "auv2")].loss
        assert isinstance(model, GilbertElliottLoss)
        assert model.stationary_loss == pytest.approx(mu)
        rate = sum(d is None for d in decisions(plan, "auv1", "auv2", range(n))) / n
        assert abs(rate - mu) < 5 * math.sqrt(var), (seed, rate, mu)
        bad_share = sum(model.bad(k) for k in range(n)) / n
        var_b = pi_b * (1 - pi_b) * (1 + lam) / (1 - lam) / n
        assert abs(bad_share - pi_b) < 5 * math.sqrt(var_b), (seed, bad_share, pi_b)


def runs(flags: list[bool]) -> list[int]:
    out, n = [], 0
    for f in flags:
        if f:
            n += 1
        elif n:
            out.append(n)
            n = 0
    return out


def test_gilbert_elliott_mean_burst_length_is_one_over_p_bad_to_good() -> None:
    n = 100000
    for bg in (0.3, 0.1):
        loss = {"model": "gilbert-elliott", "p_good_to_bad": 0.05, "p_bad_to_good": bg,
                "loss_good": 0.0, "loss_bad": 1.0}
        plan = plan_from_config(one_link(seed=11, loss=loss), NODES, H)
        bursts = runs([d is None for d in decisions(plan, "auv1", "auv2", range(n))])
        # Burst lengths are geometric: mean 1/bg, standard deviation sqrt(1 - bg)/bg.
        mean, sd = sum(bursts) / len(bursts), math.sqrt(1 - bg) / bg
        assert abs(mean - 1 / bg) < 5 * sd / math.sqrt(len(bursts)), (bg, mean)
        assert plan.links[("auv1", "auv2")].loss.mean_burst_steps == pytest.approx(1 / bg)
    # Bursty, not Bernoulli: the same loss rate without memory has far shorter bursts.
    plan = plan_from_config(one_link(seed=11, loss={"model": "bernoulli", "p": 0.05 / 0.35}), NODES, H)
    bursts = runs([d is None for d in decisions(plan, "auv1", "auv2", range(n))])
    assert sum(bursts) / len(bursts) < 1.3


def test_loss_combines_with_the_link_state() -> None:
    cfg = one_link(delay=0.5, seed=3, outage={"period": 2.0, "fraction_down": 0.5},
                   loss={"model": "bernoulli", "p": 0.4})
    for gate in ("receive", "send"):
        plan = plan_from_config({**cfg, "gate": gate}, NODES, H)
        link = plan.links[("auv1", "auv2")]
        both = only_state = only_loss = 0
        for s in range(4000):
            up = link.schedule.is_up(s + 5 if gate == "receive" else s)
            lost = link.loss.lost(s)
            assert plan.decide("auv1", "auv2", s) == (s + 5 if up and not lost else None)
            both += up and not lost
            only_state += up and lost
            only_loss += (not up) and not lost
        assert both > 100 and only_state > 100 and only_loss > 100  # every case occurs


def test_gilbert_elliott_is_defined_from_step_0() -> None:
    plan = plan_from_config(one_link(loss=GE), NODES, H)
    with pytest.raises(ValueError, match="starts at step 0"):
        plan.decide("auv1", "auv2", -1)


# --- seeds: reproducible, different, independent of Python's hash -------------------

SEEDED = {
    "topology": TOPO3, "delay": 0.5, "seed": 0,
    "jitter": {"max": 1.0, "reorder": False},
    "loss": {"model": "bernoulli", "p": 0.3},
    "links": [{"between": ["auv1", "auv3"], "loss": GE, "jitter": {"max": 0.7, "reorder": True}}],
    "send": {"period": 0.2, "periods": {"auv3": 0.3}},
}


def decision_vector(cfg: dict[str, Any], n: int = 600) -> list[tuple[str, str, int | None]]:
    plan = plan_from_config(cfg, NODES, H)
    return [(a, b, plan.decide(a, b, s)) for (a, b) in sorted(plan.links) for s in range(n)]


def test_same_seed_same_decisions_other_seed_other_decisions() -> None:
    base = decision_vector(SEEDED)
    assert decision_vector(SEEDED) == base  # fresh plan objects, same answers
    for seed in (1, 2, 2**40, -1):
        other = decision_vector({**SEEDED, "seed": seed})
        for link in ({(a, b) for a, b, _ in base}):
            mine = [d for a, b, d in base if (a, b) == link]
            theirs = [d for a, b, d in other if (a, b) == link]
            assert mine != theirs, (seed, link)  # every link changes, not only some
    # The two directions of an edge and different edges draw different streams.
    by_link = {}
    for a, b, d in base:
        by_link.setdefault((a, b), []).append(d is None)
    assert by_link[("auv1", "auv2")] != by_link[("auv2", "auv1")]
    assert by_link[("auv1", "auv2")] != by_link[("auv2", "auv3")]


def test_paper_scenario_does_not_depend_on_the_seed() -> None:
    assert decision_vector(paper_cfg(seed=0), 1000) == decision_vector(paper_cfg(seed=12345), 1000)


def test_decisions_do_not_depend_on_python_hash_randomisation() -> None:
    script = (
        "import json, sys; sys.path.insert(0, sys.argv[1]);"
        "from tests.test_network_schedule import SEEDED, decision_vector;"
        "print(json.dumps(decision_vector(SEEDED, 300)))"
    )
    outs = []
    for hashseed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hashseed}
        done = subprocess.run([sys.executable, "-c", script, str(REPO)], capture_output=True, text=True,
                              env=env, timeout=60, cwd=REPO)
        assert done.returncode == 0, done.stderr
        outs.append(done.stdout)
    import json
    assert outs[0] == outs[1]
    assert [tuple(x) for x in json.loads(outs[0])] == decision_vector(SEEDED, 300)


@settings(max_examples=60, deadline=None)
@given(order_seed=st.integers(0, 2**32), seed=st.integers(-(2**63), 2**63 - 1),
       gate=st.sampled_from(["receive", "send"]))
def test_decisions_do_not_depend_on_query_order(order_seed: int, seed: int, gate: str) -> None:
    """Gilbert-Elliott chains and FIFO jitter are sequential inside: asking in any order,
    or only for some steps, gives the answers of a plan asked in order."""
    cfg = {**SEEDED, "seed": seed, "gate": gate, "outage": {"period": 1.0, "fraction_down": 0.2}}
    n = 300
    in_order = decision_vector(cfg, n)
    plan = plan_from_config(cfg, NODES, H)
    queries = [(a, b, s) for (a, b) in sorted(plan.links) for s in range(n)]
    rng = random.Random(order_seed)
    rng.shuffle(queries)
    answers = {(a, b, s): plan.decide(a, b, s) for a, b, s in queries}
    assert [(a, b, answers[(a, b, s)]) for (a, b) in sorted(plan.links) for s in range(n)] == in_order


# --- delays: jitter, FIFO, piecewise ----------------------------------------------


@settings(max_examples=150, deadline=None)
@given(delay=st.integers(0, 50), jmax=st.integers(0, 30), seed=st.integers(0, 1000),
       gate=st.sampled_from(["receive", "send"]), period=st.integers(1, 4), p=st.sampled_from([0.0, 0.3]))
def test_jitter_bounds_and_fifo(delay: int, jmax: int, seed: int, gate: str, period: int, p: float) -> None:
    common = one_link(delay=delay * H, seed=seed, gate=gate, send={"period": period * H},
                      outage={"period": 3.0, "fraction_down": 0.3}, loss={"model": "bernoulli", "p": p})
    free = plan_from_config({**common, "jitter": {"max": jmax * H, "reorder": True}}, NODES, H)
    fifo = plan_from_config({**common, "jitter": {"max": jmax * H, "reorder": False}}, NODES, H)
    link = free.links[("auv1", "auv2")]
    sends = list(free.send_schedule("auv1").steps(0, 600))
    prev = None  # latest delivery on the FIFO link so far
    reordered = False
    for s in sends:
        j = link.jitter.at(s)
        assert 0 <= j <= jmax
        raw = s + delay + j
        gate_step = raw if gate == "receive" else s
        ok_free = link.schedule.is_up(gate_step) and not link.loss.lost(s)
        assert free.decide("auv1", "auv2", s) == (raw if ok_free else None)
        # Brute force FIFO: never before the previous delivered message of this link.
        t = raw if prev is None else max(raw, prev)
        ok = link.schedule.is_up(t if gate == "receive" else s) and not link.loss.lost(s)
        got = fifo.decide("auv1", "auv2", s)
        assert got == (t if ok else None), s
        if got is not None:
            reordered |= prev is not None and raw < prev
            assert prev is None or got >= prev
            prev = got
    if jmax >= 5 and period == 1 and p == 0.0:
        assert reordered  # the FIFO rule really had work to do


def test_jitter_is_uniform_over_whole_steps() -> None:
    plan = plan_from_config(one_link(seed=9, jitter={"max": 0.4}), NODES, H)
    jit = plan.links[("auv1", "auv2")].jitter
    n = 50000
    counts = [0] * 5
    for s in range(n):
        counts[jit.at(s)] += 1
    sigma = math.sqrt(n * 0.2 * 0.8)
    assert all(abs(c - n / 5) < 5 * sigma for c in counts), counts


@st.composite
def delay_pieces(draw: st.DrawFn) -> list[tuple[int, int]]:
    n = draw(st.integers(1, 5))
    t, out = 0, []
    for i in range(n):
        t += 0 if i == 0 else draw(st.integers(1, 60))
        out.append((t, draw(st.integers(0, 40))))
    return out


@settings(max_examples=200, deadline=None)
@given(pieces=delay_pieces(), h=st.sampled_from([0.1, 0.05, 0.5]))
def test_piecewise_delay_by_send_time_exact_to_the_step(pieces: list[tuple[int, int]], h: float) -> None:
    plan = plan_from_config(one_link(delay=[[t * h, d * h] for t, d in pieces]), NODES, H if h == 0.1 else h)
    link = plan.links[("auv1", "auv2")]
    for s in range(-3, pieces[-1][0] + 50):
        d = [d for t, d in pieces if t <= max(s, 0)][-1]
        assert plan.decide("auv1", "auv2", s) == s + d, s
        assert link.delay_at(s) == d
    assert plan.min_delay_steps == min(d for _, d in pieces)
    assert plan.max_delay_steps == max(d for _, d in pieces)


def test_piecewise_delay_with_fifo_waits_for_the_old_messages() -> None:
    cfg = one_link(delay=[[0.0, 5.0], [300.0, 2.0]])
    exact = plan_from_config(cfg, NODES, H)
    fifo = plan_from_config({**cfg, "jitter": {"max": 0.0, "reorder": False}}, NODES, H)
    assert exact.decide("auv1", "auv2", 2999) == 3049 and exact.decide("auv1", "auv2", 3000) == 3020
    assert fifo.decide("auv1", "auv2", 2999) == 3049 and fifo.decide("auv1", "auv2", 3000) == 3049
    assert fifo.decide("auv1", "auv2", 3029) == 3049 and fifo.decide("auv1", "auv2", 3030) == 3050
    assert not exact.links[("auv1", "auv2")].fifo and fifo.links[("auv1", "auv2")].fifo


def test_fifo_counts_only_messages_that_were_sent() -> None:
    # auv1 sends every 3rd step; a message at a skipped step would not hold later ones back.
    cfg = one_link(seed=4, jitter={"max": 3.0}, send={"period": 0.3})
    plan = plan_from_config(cfg, NODES, H)
    link = plan.links[("auv1", "auv2")]
    prev = None
    for s in range(0, 3000, 3):
        raw = s + link.jitter.at(s)
        want = raw if prev is None else max(raw, prev)
        assert plan.decide("auv1", "auv2", s) == want
        prev = want
    # decide_link with every-step sending is another (also deterministic) answer.
    every = [decide_link(link, "receive", s) for s in range(0, 3000)]
    assert every != [plan.decide("auv1", "auv2", s) for s in range(0, 3000)]


# --- send schedules and freshness --------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(period=st.integers(1, 40), data=st.data(), start=st.integers(-100, 300), n=st.integers(0, 200))
def test_send_schedule(period: int, data: st.DataObject, start: int, n: int) -> None:
    offset = data.draw(st.integers(0, period - 1))
    sched = SendSchedule(period, offset)
    brute = [k for k in range(start, start + n) if k >= 0 and (k - offset) % period == 0]
    assert [k for k in range(start, start + n) if sched.sends(k)] == brute
    assert list(sched.steps(start, start + n)) == brute
    nxt = sched.next_send(start)
    assert nxt >= max(start, 0) and sched.sends(nxt)
    assert not any(sched.sends(k) for k in range(max(start, 0), nxt))


def test_send_config() -> None:
    cfg = paper_cfg(send={"period": 0.5, "offset": 0.1, "periods": {"auv2": 2.0}, "offsets": {"auv3": 0.4}})
    plan = plan_from_config(cfg, NODES, H)
    assert plan.send_schedule("auv1") == SendSchedule(5, 1)
    assert plan.send_schedule("auv2") == SendSchedule(20, 1)
    assert plan.send_schedule("auv3") == SendSchedule(5, 4)
    assert [k for k in range(12) if plan.sends("auv1", k)] == [1, 6, 11]
    default = plan_from_config(paper_cfg(), NODES, H)
    assert all(default.send_schedule(n) == SendSchedule(1, 0) for n in NODES)
    assert default.freshness_steps == 1 and default.seed == 0 and default.switching is None
    assert plan_from_config(paper_cfg(freshness=2.5), NODES, H).freshness_steps == 25


# --- validation of everything new ------------------------------------------------------

NEW_BAD_CONFIGS = [
    # down intervals
    (paper_cfg(down=[[1.0, 3.0], [2.0, 4.0]]),
     r"^network\.down: interval network\.down\[1\] = \[2\.0, 4\.0\] overlaps network\.down\[0\] = \[1\.0, 3\.0\]"),
    (paper_cfg(down=[[5.0, 6.0], [1.0, 2.0]]),
     r"^network\.down: interval network\.down\[1\] = \[1\.0, 2\.0\] is not sorted after network\.down\[0\] = \[5\.0, 6\.0\]"),
    (paper_cfg(down=[[1.0, 5.0], [2.0, 3.0]]), r"^network\.down: interval .*\[2\.0, 3\.0\] overlaps .*\[1\.0, 5\.0\]"),
    (links_cfg({"between": ["auv1", "auv2"], "down": [[0.0, 2.0], [1.0, 3.0]]}),
     r"^network\.links\[0\]\.down: interval network\.links\[0\]\.down\[1\] = \[1\.0, 3\.0\] overlaps"),
    (paper_cfg(down=[[2.0, 2.0]]), r"^network\.down\[0\]: expected start < end, got \[2\.0, 2\.0\]$"),
    (paper_cfg(down=[[-1.0, 2.0]]), r"^network\.down\[0\]\[0\]: expected a start time >= 0 s"),
    (paper_cfg(down=[[1.0, 2.05]]), r"^network\.down\[0\]\[1\]: end time 2\.05 s must be a multiple of .*h = 0\.1"),
    (paper_cfg(down=[1.0, 2.0]), r"^network\.down\[0\]: expected an interval \[start, end\]"),
    (paper_cfg(down="never"), r"^network\.down: expected a list of \[start, end\] intervals"),
    # switching
    (paper_cfg(switching={"graphs": [[["auv1", "auv3"]]], "durations": [1.0]}),
     r"^network\.switching\.graphs\[0\]\[0\]: 'auv1'-'auv3' is not an edge of network\.topology$"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv9"]]], "durations": [1.0]}),
     r"^network\.switching\.graphs\[0\]\[0\]\[1\]: unknown node 'auv9'"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv2"]], []], "durations": [1.0, 0.0]}),
     r"^network\.switching\.durations\[1\]: expected a duration > 0 s, got 0\.0$"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv2"]]], "durations": [-1.0]}),
     r"^network\.switching\.durations\[0\]: expected a duration > 0 s"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv2"]]], "durations": [0.25]}),
     r"^network\.switching\.durations\[0\]: duration 0\.25 s must be a multiple"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv2"]], []], "durations": [1.0]}),
     r"^network\.switching\.durations: expected 2 durations \(one per graph\), got 1$"),
    (paper_cfg(switching={"graphs": [], "durations": []}), r"^network\.switching\.graphs: expected at least one graph"),
    (paper_cfg(switching={"graphs": [[["auv1", "auv2"], ["auv2", "auv1"]]], "durations": [1.0]}),
     r"^network\.switching\.graphs\[0\]\[1\]: edge 'auv2'-'auv1' is listed twice"),
    (paper_cfg(switching={"graphs": [[]], "durations": [1.0], "repeat": "yes"}),
     r"^network\.switching\.repeat: expected true or false"),
    (paper_cfg(switching={"graphs": [[]], "durations": [1.0], "cycle": True}),
     r"^network\.switching: unknown key\(s\) network\.switching\.cycle \(allowed: graphs, durations, repeat\)$"),
    (paper_cfg(switching={"durations": [1.0]}), r"^network\.switching\.graphs: required key is missing"),
    # loss
    (paper_cfg(loss={"model": "bernoulli", "p": 1.2}),
     r"^network\.loss\.p: expected a probability in \[0, 1\], got 1\.2$"),
    (paper_cfg(loss={"model": "bernoulli", "p": -0.1}), r"^network\.loss\.p: expected a probability in \[0, 1\]"),
    (paper_cfg(loss={"model": "bernoulli"}), r"^network\.loss\.p: required key is missing"),
    (paper_cfg(loss={"model": "bernoulli", "p": 0.1, "q": 0.2}),
     r"^network\.loss: unknown key\(s\) network\.loss\.q \(allowed: model, p\)$"),
    (paper_cfg(loss={"model": "gilbert", "p": 0.1}),
     r"^network\.loss\.model: expected one of bernoulli, gilbert-elliott, got 'gilbert'$"),
    (paper_cfg(loss={"p": 0.1}), r"^network\.loss\.model: required key is missing"),
    (paper_cfg(loss={**GE, "p_good_to_bad": 1.5}),
     r"^network\.loss\.p_good_to_bad: expected a probability in \[0, 1\], got 1\.5$"),
    (paper_cfg(loss={**GE, "p_bad_to_good": -0.5}), r"^network\.loss\.p_bad_to_good: expected a probability"),
    (paper_cfg(loss={**GE, "loss_good": 2}), r"^network\.loss\.loss_good: expected a probability"),
    (paper_cfg(loss={**GE, "loss_bad": -1}), r"^network\.loss\.loss_bad: expected a probability"),
    (paper_cfg(loss={**GE, "p": 0.1}),
     r"^network\.loss: unknown key\(s\) network\.loss\.p \(allowed: model, p_good_to_bad, p_bad_to_good, loss_good, loss_bad\)$"),
    (links_cfg({"from": "auv2", "to": "auv1", "loss": {"model": "bernoulli", "p": 3}}),
     r"^network\.links\[0\]\.loss\.p: expected a probability"),
    (paper_cfg(loss="some"), r'^network\.loss: expected a table or "none"'),
    # jitter and delays
    (paper_cfg(jitter={"max": -0.1}), r"^network\.jitter\.max: expected a jitter >= 0 s, got -0\.1$"),
    (paper_cfg(jitter={"max": 0.15}), r"^network\.jitter\.max: jitter 0\.15 s must be a multiple"),
    (paper_cfg(jitter={"max": 1.0, "reorder": 1}), r"^network\.jitter\.reorder: expected true or false, got 1$"),
    (paper_cfg(jitter={"max": 1.0, "order": True}),
     r"^network\.jitter: unknown key\(s\) network\.jitter\.order; did you mean reorder\? \(allowed: max, reorder\)$"),
    (paper_cfg(jitter={"reorder": True}), r"^network\.jitter\.max: required key is missing"),
    (links_cfg({"between": ["auv1", "auv2"], "jitter": {"max": -1.0}}), r"^network\.links\[0\]\.jitter\.max: expected a jitter >= 0"),
    (paper_cfg(delay=[[0.0, 5.0], [300.0, -2.0]]), r"^network\.delay\[1\]\[1\]: expected a delay >= 0 s, got -2\.0$"),
    (paper_cfg(delay=[[1.0, 5.0]]), r"^network\.delay\[0\]\[0\]: the first delay must start at time 0\.0, got 1\.0$"),
    (paper_cfg(delay=[[0.0, 5.0], [300.0, 2.0], [200.0, 1.0]]), r"^network\.delay\[2\]\[0\]: times must increase"),
    (paper_cfg(delay=[[0.0, 5.0], [300.05, 2.0]]), r"^network\.delay\[1\]\[0\]: time 300\.05 s must be a multiple"),
    (paper_cfg(delay=[[0.0, 5.0], [300.0, 2.01]]), r"^network\.delay\[1\]\[1\]: delay 2\.01 s must be a multiple"),
    (paper_cfg(delay=[[0.0, 5.0, 1.0]]), r"^network\.delay\[0\]: expected a pair \[time, delay\]"),
    (paper_cfg(delay=[]), r"^network\.delay: expected a delay or a non-empty list"),
    (links_cfg({"between": ["auv1", "auv2"], "delay": [[0.0, -1.0]]}), r"^network\.links\[0\]\.delay\[0\]\[1\]: expected a delay >= 0"),
    # send schedules
    (paper_cfg(send={"period": 0.0}), r"^network\.send\.period: expected a period > 0 s, got 0\.0$"),
    (paper_cfg(send={"period": 0.25}), r"^network\.send\.period: period 0\.25 s must be a multiple"),
    (paper_cfg(send={"periods": {"auv9": 1.0}}), r"^network\.send\.periods\.auv9: unknown node 'auv9'; known nodes: auv1, auv2, auv3$"),
    (paper_cfg(send={"offsets": {"auv7": 0.1}}), r"^network\.send\.offsets\.auv7: unknown node 'auv7'"),
    (paper_cfg(send={"periods": {"auv2": -1.0}}), r"^network\.send\.periods\.auv2: expected a period > 0 s"),
    (paper_cfg(send={"period": 1.0, "offset": 1.0}),
     r"^network\.send\.offset: offset of 'auv1' \(10 steps\) must be smaller than its send period \(10 steps, network\.send\.period\)$"),
    (paper_cfg(send={"period": 1.0, "periods": {"auv2": 0.5}, "offset": 0.7}),
     r"^network\.send\.offset: offset of 'auv2' \(7 steps\) must be smaller .*network\.send\.periods\.auv2\)$"),
    (paper_cfg(send={"offset": -0.1}), r"^network\.send\.offset: expected an offset >= 0 s"),
    (paper_cfg(send={"rate": 1.0}), r"^network\.send: unknown key\(s\) network\.send\.rate \(allowed: period, periods, offset, offsets\)$"),
    (paper_cfg(send={"periods": [1.0]}), r"^network\.send\.periods: expected a table"),
    # freshness and seed
    (paper_cfg(freshness=0.0), r"^network\.freshness: expected a freshness window > 0 s, got 0\.0$"),
    (paper_cfg(freshness=-1.0), r"^network\.freshness: expected a freshness window > 0 s"),
    (paper_cfg(freshness=0.15), r"^network\.freshness: freshness window 0\.15 s must be a multiple"),
    (paper_cfg(seed=1.5), r"^network\.seed: expected an integer, got 1\.5$"),
    (paper_cfg(seed=True), r"^network\.seed: expected an integer, got True$"),
    (paper_cfg(seed="0"), r"^network\.seed: expected an integer"),
]


@pytest.mark.parametrize(("cfg", "message"), NEW_BAD_CONFIGS)
def test_new_config_errors_name_the_key(cfg: dict[str, Any], message: str) -> None:
    with pytest.raises(NetworkConfigError, match=message):
        plan_from_config(cfg, NODES, H)


def test_model_invariants_are_checked() -> None:
    with pytest.raises(ValueError, match="overlap"):
        DownIntervals(((0, 5), (4, 6)))
    with pytest.raises(ValueError, match="empty"):
        DownIntervals(((3, 3),))
    with pytest.raises(ValueError, match="durations"):
        GraphSwitching((frozenset(),), (0,))
    with pytest.raises(ValueError, match=r"p must be in \[0, 1\]"):
        BernoulliLoss(1.5)
    with pytest.raises(ValueError, match="loss_bad"):
        GilbertElliottLoss(0.1, 0.1, 0.0, 1.1)
    with pytest.raises(ValueError, match="max_steps"):
        Jitter(-1)
    with pytest.raises(ValueError, match="offset_steps"):
        SendSchedule(3, 3)
    with pytest.raises(ValueError, match="delay_changes"):
        Link("a", "b", AlwaysUp(), 5, delay_changes=((0, 2),))
    with pytest.raises(ValueError, match="freshness_steps"):
        NetworkPlan(links={}, freshness_steps=0)
    with pytest.raises(ValueError, match="send schedules for nodes not in nodes"):
        NetworkPlan(links={}, nodes=("a",), send={"b": SendSchedule()})
    assert rng_key(0, "a", "b", "loss") != rng_key(1, "a", "b", "loss")


def test_fifo_at_steps_that_are_not_send_steps() -> None:
    """A query at a step the node does not send at is answered as if it sent there: after the
    latest delivered sent message, without changing the answers of the sent ones."""
    cfg = one_link(seed=8, jitter={"max": 2.0}, send={"period": 0.5, "offset": 0.3})
    plan = plan_from_config(cfg, NODES, H)
    link = plan.links[("auv1", "auv2")]
    sent = {s: plan.decide("auv1", "auv2", s) for s in range(3, 2000, 5)}
    held_back = 0
    for s in range(-5, 2000):
        raw = s + link.jitter.at(s)
        before = [d for k, d in sent.items() if k < s and d is not None]
        want = max([raw, *before])
        if s in sent:
            assert sent[s] == want
        else:
            held_back += want > raw
        assert plan.decide("auv1", "auv2", s) == want, s
    assert held_back > 50
    assert {s: plan.decide("auv1", "auv2", s) for s in sent} == sent


def test_gilbert_elliott_starts_in_the_stationary_distribution() -> None:
    n = 4000
    pi_b = 0.05 / 0.35
    bad0 = sum(GilbertElliottLoss(0.05, 0.3, key=rng_key(0, str(i))).bad(0) for i in range(n))
    assert abs(bad0 - n * pi_b) < 5 * math.sqrt(n * pi_b * (1 - pi_b))
