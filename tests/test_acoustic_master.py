"""The master's side of the channel, on fake instances (tests/test_master_order.py's): the
positions go to the network with the values, read in the same batched read; a subscription's
age input gets (k - send_step) h for a present message and 0 otherwise; without positions the
network is called as before (exchange(step, values))."""
from __future__ import annotations

import pytest

from cosim.engine.system import Publication, Subscription, System
from tests.test_master_order import H, make_master, spec


class DelayedNetwork:
    """n1's value of step s reaches n2 at steps s + 3 .. (only every 4th send step is delivered),
    and records the positions it is given."""

    def __init__(self, log: list):
        self.log, self.positions, self.calls = log, [], 0

    def exchange(self, step, values, positions=None):
        self.calls += 1
        self.positions.append(positions)
        s = step - 3
        if s >= 0 and s % 4 == 0:
            return {"n2": {"n1": (values["n1"] * 0 + 100.0 + s, s)}}
        return {"n2": {}}


def system(age: bool, position: bool) -> System:
    slot = ("n1", "net", "net_valid", "net_age") if age else ("n1", "net", "net_valid")
    pos = (("a", "y"), ("a", "x"), ("b", "y")) if position else ()
    return System(
        instances=(spec("a", kind="integrator", x0=2.0), spec("b", ft=True, kind="gain", gain=3.0)),
        publications=(Publication("n1", "a", "y", pos),),
        subscriptions=(Subscription("n2", "b", (slot,)),),
        record=(("a", "y"), ("b", "y")))


def test_age_input_is_k_minus_send_step_times_h_and_zero_when_absent():
    master, fakes, rows, log = make_master(system(age=True, position=True), 2.0, DelayedNetwork)
    master.setup()
    master.run()
    sets = [e[2] for e in log if e[0] == "set" and e[1] == "b"]
    assert len(sets) == 21
    for k, inputs in enumerate(sets):
        present = k >= 3 and (k - 3) % 4 == 0
        assert inputs["net_age"] == pytest.approx(3 * H if present else 0.0, abs=0)
        assert inputs["net"] == (100.0 + k - 3 if present else 0.0)
    net = master.network
    # Positions: (a.y, a.x, b.y) of the step, from the read at the start of the step (b.y: its
    # previous feed-through value, b being a feed-through instance read after its inputs).
    assert net.positions == [{"n1": (2.0, 2.0, 0.0)}] * 21   # a has no input: y = x = x0


def test_no_age_and_no_position_keeps_the_old_call():
    class OldNetwork:
        def __init__(self, log):
            self.calls = 0

        def exchange(self, step, values):   # the schedule models' signature: no positions
            self.calls += 1
            return {"n2": {"n1": (1.0, step)}}
    master, fakes, rows, log = make_master(system(age=False, position=False), 0.5, OldNetwork)
    master.setup()
    master.run()
    sets = [e[2] for e in log if e[0] == "set" and e[1] == "b"]
    assert all(set(s) == {"net"} for s in sets) and master.network.calls == 6


def test_a_position_needs_three_pairs_and_slots_three_or_four_fields():
    with pytest.raises(ValueError, match="3"):
        Publication("n1", "a", "y", (("a", "x"),))
    with pytest.raises(ValueError, match="slot"):
        Subscription("n2", "b", (("n1", "net"),))
