"""`cpf theory` on an acoustic channel against hand-computed figures (theory/channel.py)."""
from __future__ import annotations

import math

import pytest

from cosim.config.network_plan import plan_from_config
from cosim.config.scenario import read_scenario
from theory import analyze, format_report

NODES = ("auv1", "auv2", "auv3")
H, N = 0.1, 12000
NEAR = {("auv1", "auv2"): (5.0, 7.0), ("auv1", "auv3"): (10.0, 14.0), ("auv2", "auv3"): (5.0, 7.0)}


def _network(name: str) -> dict:
    _, raw = read_scenario(f"scenarios/{name}.toml")
    return raw["network"]


def _analyze(network: dict, ranges=NEAR, law="6.9", tau=9.75):
    plan = plan_from_config(network, NODES, H)
    return analyze(plan, list(NODES), N, H, k=0.1, v_L=0.5, tau=tau, law=law, pf_types=[2, 2, 2],
                   channel_ranges=ranges)


def test_paper_tdma_by_hand():
    r = _analyze(_network("paper-tdma"))
    c = r.channel
    assert c.deterministic and c.collision_free and c.mac == "tdma" and c.frame == 12.0
    assert [(s.owner, s.start, s.links_up) for s in c.slots] == [
        ("auv1", 0.0, (("auv1", "auv2"),)), ("auv2", 4.0, (("auv2", "auv1"), ("auv2", "auv3"))),
        ("auv3", 8.0, (("auv3", "auv2"),))]
    # A packet leaves at its slot start (on a step: age 0 at transmission), 3.2 s airtime
    # (256 bits at 80 bit/s), 5-7 m / 1500 m/s, 0.5 s processing: 3.7033-3.7047 s -> step 38.
    for lk in c.links:
        assert lk.success == "always"
        assert (lk.delay_min, lk.delay_max) == (pytest.approx(3.8), pytest.approx(3.8))
        assert lk.age_at_use_max == pytest.approx(3.8 + 11.9)   # held for the 120 steps of a frame
        # held from 3.8 to 15.7 s each frame: mean 9.75 s (the scenario's tau), less a little for
        # the last window, which the horizon cuts short
        assert 9.7 < lk.age_mean < 9.75
    # Every edge is up (both directions) from auv3's first delivery, 8 + 3.8 s: disconnected for
    # the first 118 steps only; Definition 3.1: alpha = 118/12000, T0 = 11.8 s (that window).
    assert r.bcl.alpha == pytest.approx(118 / N, abs=1e-15)
    assert r.bcl.T0 == pytest.approx(11.8)
    assert r.coordination.link_delays == (pytest.approx(3.8), pytest.approx(15.7))
    lemma = r.lemma_6_2
    assert not lemma.holds and not lemma.conditions["homogeneous_delay"].holds
    assert r.to_json()["channel"]["deterministic"] is True
    text = format_report(r)
    assert "DETERMINISTIC" in text and "delay at delivery 3.8-3.8 s" in text


def test_slot_off_the_grid_adds_the_value_age():
    net = _network("paper-tdma")
    net["channel"]["tdma"]["slots"][1] = {"owner": "auv2", "start": 4.05, "length": 3.95}
    c = _analyze(net).channel
    lk = next(x for x in c.links if x.src == "auv2")
    # tx at 4.05 s carries the value of step 40 (age 0.05 s); arrival 4.05 + 3.2 + 0.5 + ~0.004 =
    # 7.754 s -> step 78: 3.8 s after step 40
    assert (lk.delay_min, lk.delay_max) == (pytest.approx(3.8), pytest.approx(3.8))


def test_a_too_short_frame_is_not_collision_free():
    net = _network("paper-tdma")
    net["channel"]["tdma"]["slots"] = [{"owner": v, "start": 3.3 * i, "length": 3.3} for i, v in enumerate(NODES)]
    far = {k: (900.0, 1000.0) for k in NEAR}   # 3.2 s + 1000 m / c = 3.87 s > 3.3 s
    c = _analyze(net, ranges=far).channel
    assert c.collision_free is False and not c.deterministic and "overlap" in c.collision_reason


def test_aloha_is_random_with_the_pure_aloha_estimate():
    r = _analyze(_network("paper-aloha"), tau=17.9)
    c = r.channel
    assert not c.deterministic and "do not apply" in c.reason
    q = 1 - (1 - 3.2 / 16.0) ** 2        # two uniform backoffs on [0, 16) s closer than 3.2 s
    assert c.expected_delivered_fraction == pytest.approx((1 - q) ** 2)   # one other node + half-duplex
    assert "NOT DETERMINISTIC" in format_report(r)


def test_range_varying_links():
    net = _network("paper-tdma")
    net["channel"].pop("physical")
    net["channel"]["range"] = {"comm_range": 120.0, "detection_range": 150.0, "interference_range": 300.0}
    ranges = {("auv1", "auv2"): (5.0, 200.0), ("auv1", "auv3"): (5.0, 250.0), ("auv2", "auv3"): (130.0, 140.0)}
    c = _analyze(net, ranges=ranges).channel
    kinds = {(lk.src, lk.dst): lk.success for lk in c.links}
    assert kinds == {("auv1", "auv2"): "sometimes", ("auv2", "auv1"): "sometimes",
                     ("auv2", "auv3"): "never", ("auv3", "auv2"): "never"}
    assert not c.deterministic and "range-varying" in c.reason
    assert [s.links_up for s in c.slots][1] == (("auv2", "auv1"),)


def test_without_geometry_nothing_is_claimed():
    c = _analyze(_network("paper-tdma"), ranges=None).channel
    assert not c.deterministic and "geometry is unknown" in c.reason


def test_geometry_of_the_paper_fleet():
    """cosim/channel_geometry.py: the helices of z0 -10, -5, 0 m at a common gamma are 5 and
    10 m apart; the start positions (5, -10, -5), (5, -15, 0), (5, -20, 5) are sqrt(50) apart."""
    from types import SimpleNamespace

    from cosim.channel_geometry import link_ranges
    cfg, _ = read_scenario("scenarios/paper-tdma.toml")
    common = dict(cfg.vehicle_defaults)
    vehicles = {n: {**common, **t.parameters} for n, t in cfg.vehicles.items()}
    r = link_ranges(SimpleNamespace(vehicles=vehicles, v_L=0.5, stop_time=1200.0))
    assert r[("auv1", "auv2")] == (pytest.approx(5.0), pytest.approx(math.sqrt(50)))
    assert r[("auv1", "auv3")] == (pytest.approx(10.0), pytest.approx(math.sqrt(200)))
