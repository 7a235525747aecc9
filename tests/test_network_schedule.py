"""Link schedules, gates and the [network] config parser (pure, no Zenoh)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from network.schedule import (
    AlwaysUp,
    Link,
    NetworkConfigError,
    NetworkPlan,
    PeriodicOutage,
    plan_from_config,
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
    (paper_cfg(dealy=5.0), r"^network: unknown key\(s\) 'dealy'; allowed: topology, delay, gate, outage, links$"),
    (paper_cfg(outage={"period": 10.0, "fraction_down": 0.5, "phaze": 0}),
     r"^network\.outage: unknown key\(s\) 'phaze'; allowed: period, fraction_down, phase$"),
    (links_cfg({"between": ["auv1", "auv2"], "dely": 1.0}),
     r"^network\.links\[0\]: unknown key\(s\) 'dely'; allowed: between, from, to, delay, outage$"),
    (links_cfg({"between": ["auv1", "auv2"], "outage": {"period": 10.0, "fraction_down": 0.5, "x": 1}}),
     r"^network\.links\[0\]\.outage: unknown key\(s\) 'x'"),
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
