"""The [network] table of a scenario, in seconds as written (cosim/config/network_plan.py makes
steps of it and builds the network.schedule.NetworkPlan). Keys: docs/scenarios.md."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .types import Bool, Finite, Integer, Table, Text, by_key, either, or_none, shaped_list, shaped_table

NodePair = shaped_list(Text, "a pair of node names", 2)
Edges = shaped_list(NodePair, "a list of node pairs")
Interval = shaped_list(Finite, "an interval [start, end] in s", 2)
DelayPiece = shaped_list(Finite, "a pair [time, delay] in s", 2)
Delay = either(Finite, shaped_list(DelayPiece, "a delay or a non-empty list of [time, delay] pairs",
                                   non_empty=True))
Down = shaped_list(Interval, "a list of [start, end] intervals in s")


class Outage(Table):
    """Down for fraction_down * period from phase + n * period, up for the rest."""
    period: Finite = Field(description="s, length of one outage cycle")
    fraction_down: Finite = Field(description="share of each period the link is down, in [0, 1]")
    phase: Finite = Field(0.0, description="s, start of the first down window")


class Jitter(Table):
    max: Finite = Field(description="s, extra delay uniform in whole steps [0, max]")
    reorder: Bool = Field(False, description="false: first in, first out on the link")


class Bernoulli(Table):
    model: Literal["bernoulli"]
    p: Finite = Field(description="probability that a message is lost")


class GilbertElliott(Table):
    model: Literal["gilbert-elliott"]
    p_good_to_bad: Finite = Field(description="per-step probability good -> bad")
    p_bad_to_good: Finite = Field(description="per-step probability bad -> good")
    loss_good: Finite = Field(0.0, description="loss probability in the good state")
    loss_bad: Finite = Field(1.0, description="loss probability in the bad state")


Loss = by_key("model", {"bernoulli": Bernoulli, "gilbert-elliott": GilbertElliott})


class Switching(Table):
    """Whole graphs in turn (every link follows the graph in force)."""
    graphs: shaped_list(Edges, "a list of graphs (lists of node pairs)")  # type: ignore[valid-type]
    durations: shaped_list(Finite, "a list of durations in s")  # type: ignore[valid-type]
    repeat: Bool = Field(True, description="false: the last graph holds")


class Send(Table):
    """When nodes publish (default: every step)."""
    period: Finite | None = Field(None, description="s, every node's send period (default h)")
    periods: shaped_table(Finite, "a table node = period in s") = None  # type: ignore[valid-type]
    offset: Finite | None = Field(None, description="s, in [0, period)")
    offsets: shaped_table(Finite, "a table node = offset in s") = None  # type: ignore[valid-type]


class LinkParts(Table):
    """What a link may set: the defaults of every link, or one link's overrides."""
    delay: Delay = Field(None, description="s; or [[0.0, d0], [t1, d1], ...] by send time")  # type: ignore[valid-type]
    jitter: or_none(Jitter) = None  # type: ignore[valid-type]
    outage: or_none(Outage) = None  # type: ignore[valid-type]
    down: Down = Field(None, description="half-open [t0, t1) intervals, sorted, disjoint")  # type: ignore[valid-type]
    loss: Loss = None  # type: ignore[valid-type]


class LinkOverride(LinkParts):
    """[[network.links]]: one edge (between) or one direction (from, to)."""
    between: NodePair = None  # type: ignore[valid-type]
    from_: Text | None = Field(None, alias="from")
    to: Text | None = None


class Network(LinkParts):
    topology: Edges = Field(description="undirected edges; two directed links each")  # type: ignore[valid-type]
    seed: Integer = Field(0, description="seeds every random draw")
    gate: Literal["receive", "send"] = Field("receive", description="link state at delivery or send time")
    freshness: Finite | None = Field(None, description="s a delivered message keeps its sender present")
    switching: Switching | None = None
    send: Send | None = None
    links: shaped_list(Annotated[LinkOverride, Field()], "a list of tables") = ()  # type: ignore[valid-type]
