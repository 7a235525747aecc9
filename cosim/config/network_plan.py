"""[network] (seconds, cosim/config/network.py) -> network.schedule.NetworkPlan (steps)."""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from pydantic import ValidationError

from network.schedule import (AlwaysUp, BernoulliLoss, DownIntervals, GilbertElliottLoss, GraphSwitching, Jitter, Link,
                              LinkSchedule, LossModel, NetworkPlan, PeriodicOutage, SendSchedule,
                              SwitchedEdge, all_up, edge, rng_key)

from . import checks
from .channel_plan import channel_at_step
from .errors import ConfigError, NetworkConfigError, from_validation
from .network import Bernoulli, LinkParts, Network, Outage, Send, Switching

LossFactory = Callable[[int], LossModel]


@dataclass(frozen=True)
class _LinkSpec:
    """Settings of one directed link, in steps."""
    outage: LinkSchedule = AlwaysUp()
    down: LinkSchedule = AlwaysUp()
    delay: tuple[int, tuple[tuple[int, int], ...]] = (0, ())
    jitter: tuple[int, bool] | None = None
    loss: LossFactory | None = None


def plan_from_config(cfg: Mapping[str, Any], nodes: Sequence[str], step: float, *,
                     path: str = "network") -> NetworkPlan:
    """Validate the ``[network]`` table ``cfg`` and compile it into a NetworkPlan.

    ``nodes`` are the names the topology may use, ``step`` the communication step h in s and
    ``path`` the table's key path in error messages (NetworkConfigError)."""
    try:
        model = Network.model_validate(cfg)
    except ValidationError as exc:
        raise from_validation(exc, path, NetworkConfigError) from None
    return build_plan(model, nodes, step, path=path)


def build_plan(cfg: Network, nodes: Sequence[str], step: float, *, path: str = "network") -> NetworkPlan:
    """The NetworkPlan of a validated [network] table: seconds to steps, names to nodes."""
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not 0 < step < math.inf:
        raise ValueError(f"communication step h must be a finite number > 0, got {step!r}")
    try:
        return _build(cfg, tuple(nodes), float(step), path)
    except ConfigError as exc:
        raise NetworkConfigError(exc.path, exc.what) from None


def _build(cfg: Network, nodes: tuple[str, ...], step: float, path: str) -> NetworkPlan:
    edges: list[tuple[str, str]] = []
    seen: set[frozenset[str]] = set()
    for i, item in enumerate(cfg.topology):
        a, b = checks.pair(item, nodes, f"{path}.topology[{i}]")
        if frozenset((a, b)) in seen:
            raise ConfigError(f"{path}.topology[{i}]", f"edge {a!r}-{b!r} is listed twice")
        seen.add(frozenset((a, b)))
        edges.append((a, b))
    freshness = (checks.time_steps(cfg.freshness, step, f"{path}.freshness", "freshness window", positive=True)
                 if cfg.freshness is not None else 1)
    default = _parts(cfg, _LinkSpec(), step, path)
    switching = (_switching(cfg.switching, nodes, seen, step, f"{path}.switching", f"{path}.topology")
                 if cfg.switching is not None else None)
    send = _send(cfg.send, nodes, step, f"{path}.send") if cfg.send is not None else {}
    directed = {key: default for a, b in edges for key in ((a, b), (b, a))}
    overridden: dict[tuple[str, str], str] = {}
    for i, entry in enumerate(cfg.links):
        lpath = f"{path}.links[{i}]"
        keys = _override_keys(entry, nodes, lpath)
        if keys[0] not in directed:
            raise ConfigError(lpath, f"{keys[0][0]!r}-{keys[0][1]!r} is not an edge of {path}.topology")
        for key in keys:
            if key in overridden:
                raise ConfigError(lpath, f"link {key[0]!r} -> {key[1]!r} is listed twice (also in {overridden[key]})")
            overridden[key] = lpath
            directed[key] = _parts(entry, directed[key], step, lpath)
    links: dict[tuple[str, str], Link] = {}
    for (a, b), spec in directed.items():
        parts = [spec.outage, spec.down] + ([SwitchedEdge(switching, a, b)] if switching is not None else [])
        jitter = (Jitter(spec.jitter[0], spec.jitter[1], rng_key(cfg.seed, a, b, "jitter"))
                  if spec.jitter is not None else None)
        loss = spec.loss(rng_key(cfg.seed, a, b, "loss")) if spec.loss is not None else None
        links[(a, b)] = Link(a, b, all_up(parts), spec.delay[0], loss, jitter, spec.delay[1])
    if cfg.channel is None:   # the schedule models alone (the plan as before the channel)
        return NetworkPlan(links=links, gate=cfg.gate, nodes=nodes, send=send, freshness_steps=freshness,
                           seed=cfg.seed, switching=switching)
    return NetworkPlan(links=links, gate=cfg.gate, nodes=nodes, send=send, freshness_steps=freshness,
                       seed=cfg.seed, switching=switching, channel=channel_at_step(cfg, nodes, step, path))


def _override_keys(entry: Any, nodes: Sequence[str], lpath: str) -> list[tuple[str, str]]:
    given = entry.model_fields_set
    has_between, has_dir = "between" in given, bool({"from_", "to"} & given)
    if has_between == has_dir:
        raise ConfigError(lpath, "give either 'between' or both 'from' and 'to'")
    if has_between:
        a, b = checks.pair(entry.between, nodes, f"{lpath}.between")
        return [(a, b), (b, a)]
    for field, key in (("from_", "from"), ("to", "to")):
        if field not in given:
            raise ConfigError(f"{lpath}.{key}", "required with the other of 'from'/'to'")
    a, b = checks.node(entry.from_, nodes, f"{lpath}.from"), checks.node(entry.to, nodes, f"{lpath}.to")
    if a == b:
        raise ConfigError(lpath, f"a link needs two distinct nodes, got {a!r} twice")
    return [(a, b)]


def _parts(parts: LinkParts, base: _LinkSpec, step: float, path: str) -> _LinkSpec:
    """``base`` with the parts that ``parts`` gives (each checked where it is written)."""
    given, new = parts.model_fields_set, {}
    if "delay" in given:
        d = parts.delay
        new["delay"] = (checks.delay_pieces(d, step, f"{path}.delay") if isinstance(d, tuple)
                        else (checks.time_steps(d, step, f"{path}.delay", "delay"), ()))
    if "jitter" in given:
        j = parts.jitter
        new["jitter"] = None if j == "none" else (
            checks.time_steps(j.max, step, f"{path}.jitter.max", "jitter"), j.reorder)
    if "outage" in given:
        new["outage"] = AlwaysUp() if parts.outage == "none" else _outage(parts.outage, step, f"{path}.outage")
    if "down" in given:
        iv = checks.intervals(parts.down, step, f"{path}.down")
        new["down"] = DownIntervals(iv) if iv else AlwaysUp()
    if "loss" in given:
        new["loss"] = None if parts.loss == "none" else _loss(parts.loss, f"{path}.loss")
    return replace(base, **new)


def _outage(o: Outage, step: float, path: str) -> LinkSchedule:
    if not o.period > 0:
        raise ConfigError(f"{path}.period", f"expected a number > 0 s, got {o.period!r}")
    checks.probability(o.fraction_down, f"{path}.fraction_down", "a number")
    period = checks.steps(o.period, step, f"{path}.period", "period")
    down = checks.steps(o.fraction_down * o.period, step, f"{path}.fraction_down",
                        "down time fraction_down*period =")
    phase = checks.steps(o.phase, step, f"{path}.phase", "phase")
    return PeriodicOutage(period, down, phase) if down else AlwaysUp()


def _loss(loss: Any, path: str) -> LossFactory:
    """Checked loss settings; the model of one link is ``factory(rng key of the link)``."""
    if isinstance(loss, Bernoulli):
        p = checks.probability(loss.p, f"{path}.p")
        return lambda key: BernoulliLoss(p, key)
    gb, bg, lg, lb = (checks.probability(getattr(loss, k), f"{path}.{k}")
                      for k in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"))
    return lambda key: GilbertElliottLoss(gb, bg, lg, lb, key)


def _switching(sw: Switching, nodes: Sequence[str], edges: set[frozenset[str]], step: float,
               path: str, topo_path: str) -> GraphSwitching:
    if not sw.graphs:
        raise ConfigError(f"{path}.graphs", "expected at least one graph")
    graphs: list[frozenset[tuple[str, str]]] = []
    for g, graph in enumerate(sw.graphs):
        chosen: set[tuple[str, str]] = set()
        for e, item in enumerate(graph):
            epath = f"{path}.graphs[{g}][{e}]"
            a, b = checks.pair(item, nodes, epath)
            if frozenset((a, b)) not in edges:
                raise ConfigError(epath, f"{a!r}-{b!r} is not an edge of {topo_path}")
            if edge(a, b) in chosen:
                raise ConfigError(epath, f"edge {a!r}-{b!r} is listed twice in this graph")
            chosen.add(edge(a, b))
        graphs.append(frozenset(chosen))
    if len(sw.durations) != len(graphs):
        raise ConfigError(f"{path}.durations", f"expected {len(graphs)} durations (one per graph), "
                                               f"got {len(sw.durations)}")
    durations = tuple(checks.time_steps(d, step, f"{path}.durations[{i}]", "duration", positive=True)
                      for i, d in enumerate(sw.durations))
    return GraphSwitching(tuple(graphs), durations, sw.repeat)


def _send(send: Send, nodes: Sequence[str], step: float, path: str) -> dict[str, SendSchedule]:
    period_path, offset_path = f"{path}.period", f"{path}.offset"
    period = (checks.time_steps(send.period, step, period_path, "period", positive=True)
              if send.period is not None else 1)
    offset = checks.time_steps(send.offset, step, offset_path, "offset") if send.offset is not None else 0
    per_node: dict[str, dict[str, tuple[int, str]]] = {}
    for key, what, table in (("periods", "period", send.periods), ("offsets", "offset", send.offsets)):
        for name, seconds in (table or {}).items():
            npath = f"{path}.{key}.{name}"
            checks.node(name, nodes, npath)
            n = checks.time_steps(seconds, step, npath, what, positive=(what == "period"))
            per_node.setdefault(name, {})[what] = (n, npath)
    out: dict[str, SendSchedule] = {}
    for n in nodes:
        p, p_path = per_node.get(n, {}).get("period", (period, period_path))
        o, o_path = per_node.get(n, {}).get("offset", (offset, offset_path))
        if not o < p:
            raise ConfigError(o_path, f"offset of {n!r} ({o} steps) must be smaller than its send period "
                                      f"({p} steps, {p_path})")
        out[n] = SendSchedule(p, o)
    return out
