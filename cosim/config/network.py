"""The [network] table of a scenario, in seconds as written (cosim/config/network_plan.py makes
steps of it and builds the network.schedule.NetworkPlan). Keys: docs/scenarios.md."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from .errors import TAG
from .types import Bool, Finite, Integer, Table, Text, _tagged, by_key, either, or_none, shaped_list, shaped_table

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


class ModemTable(Table):
    """A modem of one's own: the fields of network.acoustic.Modem, or a preset with some changed."""
    preset: Text | None = Field(None, description="start from this preset's figures")
    name: Text | None = Field(None, description="a label (default: the preset's name, or 'custom')")
    bit_rate: Finite | None = Field(None, description="bit/s")
    header_bits: Integer | None = Field(None, description="bits of header per packet")
    payload_bits: Integer | None = Field(None, description="bits of the gamma message")
    processing: Finite | None = Field(None, description="s of modem processing latency")
    source_level: Finite | None = Field(None, description="dB re 1 uPa @ 1 m")
    carrier: Finite | None = Field(None, description="kHz, carrier frequency")
    bandwidth: Finite | None = Field(None, description="kHz")
    modulation: Literal["fsk", "psk"] | None = None


either_modem = _tagged(lambda v: TAG + ("table" if isinstance(v, (dict, BaseModel)) else "name"),
                       {"table": ModemTable, "name": Text})


class TdmaSlot(Table):
    owner: Text = Field(description="the vehicle that sends in this slot")
    start: Finite = Field(description="s from the start of the frame")
    length: Finite = Field(description="s")


class TdmaTable(Table):
    """A TDMA frame: given slots, or round robin (every vehicle one slot, in vehicle order)."""
    frame: Finite | None = Field(None, description="s; default: a round-robin frame long enough "
                                                   "for airtime + propagation over max_range + guard")
    guard: Finite = Field(0.0, description="s of guard time per slot")
    max_range: Finite | None = Field(None, description="m the round-robin slots must cover "
                                                       "(default: the range model's interference range)")
    slots: shaped_list(Annotated[TdmaSlot, Field()], "a list of slot tables") = None  # type: ignore[valid-type]


class AlohaTable(Table):
    period: Finite = Field(description="s between a node's packets")
    backoff_max: Finite = Field(0.0, description="s, a seeded uniform backoff in [0, backoff_max] per packet")


class RangeTable(Table):
    comm_range: Finite = Field(description="m within which a packet succeeds with p_success")
    detection_range: Finite = Field(description="m beyond which nothing is received")
    interference_range: Finite = Field(description="m within which a packet interferes with others")
    p_success: Finite = Field(1.0, description="success probability inside comm_range")


class PhysicalTable(Table):
    spreading: Finite = Field(1.5, description="spreading exponent (1 cylindrical, 2 spherical)")
    shipping: Finite = Field(0.5, description="shipping activity in [0, 1] of the ambient noise")
    wind: Finite = Field(0.0, description="m/s wind speed of the ambient noise")


class Channel(Table):
    """[network.channel]: an acoustic channel (network/acoustic) instead of fixed delays."""
    modem: either_modem = Field(description="a preset name or a [network.channel.modem] table")  # type: ignore[valid-type]
    sound_speed: Finite = Field(1500.0, description="m/s")
    mac: Literal["tdma", "aloha"] = Field(description="medium access")
    tdma: TdmaTable | None = None
    aloha: AlohaTable | None = None
    range: RangeTable | None = Field(None, description="the range success model")
    physical: PhysicalTable | None = Field(None, description="the physical success model (default)")
    capture_db: Finite | None = Field(None, description="dB of SINR above which the stronger of two "
                                                        "overlapping packets survives (none: both lost)")


class Network(LinkParts):
    topology: Edges = Field(description="undirected edges; two directed links each")  # type: ignore[valid-type]
    seed: Integer = Field(0, description="seeds every random draw")
    gate: Literal["receive", "send"] = Field("receive", description="link state at delivery or send time")
    freshness: Finite | None = Field(None, description="s a delivered message keeps its sender present")
    switching: Switching | None = None
    send: Send | None = None
    links: shaped_list(Annotated[LinkOverride, Field()], "a list of tables") = ()  # type: ignore[valid-type]
    channel: Channel | None = None
