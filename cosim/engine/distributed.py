"""Distributed runs: FMU instances hosted by `cpf node` processes, driven over Zenoh.

The master keeps the schedule, the network emulator and the results; each node runs the
ordinary Master loop (cosim/engine/master.py) on its share of the System, one macro step per
command.  The gamma messages travel node -> emulator -> node over Zenoh exactly as in a
single process, so a distributed run gives the same numbers, value for value.

Key space of a run (besides the emulator's cpf/<run_id>/net/**):
  cpf/<run_id>/alive/<node>/<zid>, cpf/<run_id>/alive/master   liveliness tokens (zid: the
        node's Zenoh session id, which the master learns from the replier of the join query)
  cpf/<run_id>/node/<node>/join     node's queryable: its Diffie-Hellman public value
  cpf/<run_id>/node/<node>/setup    master -> node  JSON: instances, FMUs (base64), plan, and the
                                                    run key sealed for that public value
  cpf/<run_id>/node/<node>/ready    node -> master  empty: FMUs initialised, ports joined
  cpf/<run_id>/node/<node>/cmd      master -> node  <q k: run every step through k (-1: stop)
  cpf/<run_id>/node/<node>/reply    node -> master  <qqq first step, status, n, then the doubles
                                                    of n rows (status 0: steps first, first + 1,
                                                    ...) or a UTF-8 error message (status 1)
  cpf/<run_id>/node/<node>/left     node -> master  JSON: what the node dropped (after stop)
  cpf/<run_id>/sig/<instance>/<state|through>  node -> nodes  <q step, then doubles: outputs of
        an instance that feed instances on other nodes (RemoteGroup)
Every payload but the join reply ends with the tag of network/auth.py under the run's key, which
only the master and the nodes it set up hold; a sample that fails it, or repeats a step, is
dropped and counted (summary.json "intrusions"). Liveliness tokens carry no tag; each names the
node's session, so once a node has joined only its own session's token stands for it: a
stranger's token for it (another session, or no session id) is counted, not believed, and a node
that has not joined is waited for, not declared gone. A stranger can still stop a run by faking
the master's departure, not change its numbers.
The nodes are Zenoh clients of the master's (peer) session, which routes node-to-node samples
for them (peers would not route for each other with gossip off).
One exchange per node and communication step, not one per variable (and one network sample each way:
the node's station batches its vehicles' messages, network/station.py).  Commands run up to a
window ahead of the last step every node answered (see DistributedMaster._run), topped up once
half of it is used, so a command covers many steps; a node answers its steps in order, up to
REPLY_ROWS rows a reply (and always at the last step commanded, so the master never waits for a
row a node holds).
"""
from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import queue
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import zenoh

from network.trigger import opportunity_steps
from network.auth import Intrusions, RunKey, seal
from network.emulator import Emulator
from network.wire import MessageRecord
from network.schedule import NetworkPlan
from network.zenoh_config import free_tcp_port, loopback_endpoint, session_config

from cosim.grid import StepGrid

from .steps import GONE_GRACE_S, Steps
from .system import RemoteGroup, System, feedthrough_order

CMD = struct.Struct("<q")
REPLY_HEAD = struct.Struct("<qqq")   # first step, status (0 rows, 1 an error), rows
STOP = -1
REPLY_ROWS = 8   # rows a node gathers into one reply (a quarter of the default window)


class NodeFailure(RuntimeError):
    """A node died, did not answer in time, or reported an error."""


def key(run_id: str, *parts: str) -> str:
    return "/".join(("cpf", run_id, *parts))


def undeclare_all(entities) -> None:
    """Undeclare Zenoh publishers, subscribers and tokens at shutdown, each whatever the others
    do (a session already closed by a failure must not hide the original error)."""
    for entity in entities:
        try:
            entity.undeclare()
        except Exception:
            pass


def signal_key(run_id: str, group: RemoteGroup) -> str:
    """Outputs crossing nodes: published by the exporting node, routed by the master's session
    to the importing ones (the nodes are its Zenoh clients)."""
    return key(run_id, "sig", group.instance, "through" if group.through else "state")


def placement_round_robin(vehicles: Sequence[str], n_nodes: int) -> dict[str, list[str]]:
    """Vehicle i on node (i mod n): deployment entries, as a deployment file would give them."""
    nodes: dict[str, list[str]] = {f"node{j + 1}": [] for j in range(n_nodes)}
    for i, vehicle in enumerate(vehicles):
        nodes[f"node{i % n_nodes + 1}"].append(vehicle)
    return {n: v for n, v in nodes.items() if v}


def place_instances(entries: Mapping[str, Sequence[str]], vehicles: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    """Deployment entries -> the FMU instances on each node: a vehicle brings those of its
    instances that no node names on its own (so `auv3_vehicle` can live apart)."""
    named = {name for hosted in entries.values() for name in hosted if name not in vehicles}
    placement: dict[str, list[str]] = {}
    for node, hosted in entries.items():
        for name in hosted:
            mine = [i for i in vehicles[name] if i not in named] if name in vehicles else [name]
            placement.setdefault(node, []).extend(mine)
    return {node: hosted for node, hosted in placement.items() if hosted}


def split_system(system: System, placement: Mapping[str, Sequence[str]]) -> dict[str, System]:
    """The part of `system` each node hosts: its instances, the connections into them (from
    anywhere), and the outputs that cross between nodes, one group per instance and kind
    (state / feed-through), the same group on the exporting and every importing node."""
    node_of = {i: n for n, hosted in placement.items() for i in hosted}
    unplaced = [s.name for s in system.instances if s.name not in node_of]
    if unplaced:
        raise ValueError(f"instance(s) {', '.join(unplaced)} are on no node")
    for p in system.publications:   # one network port per vehicle: it sends and receives
        for sub in system.subscriptions:
            if sub.node == p.node and node_of[sub.instance] != node_of[p.instance]:
                raise ValueError(f"{p.instance} (sends {p.node}'s {p.variable}) and {sub.instance} (receives "
                                 f"{p.node}'s messages) must be on one node: {node_of[p.instance]} / "
                                 f"{node_of[sub.instance]}")
    for p in system.publications:   # the position is read where the value is
        away = [i for i, _ in p.position if node_of.get(i) != node_of[p.instance]]
        if away:
            raise ValueError(f"{p.node}'s position outputs ({', '.join(sorted(set(away)))}) must be on the node "
                             f"of {p.instance}, {node_of[p.instance]}")
    specs = {s.name: s for s in system.instances}
    crossing = [c for c in system.connections if node_of[c.src] != node_of[c.dst]]
    variables: dict[tuple[str, bool], set[str]] = {}
    for c in crossing:
        variables.setdefault((c.src, specs[c.src].passes_through(c.src_var)), set()).add(c.src_var)
    groups = {key: RemoteGroup(key[0], key[1], tuple(sorted(v))) for key, v in sorted(variables.items())}
    order = tuple(feedthrough_order(system))
    parts = {}
    for node, hosted in placement.items():
        here = set(hosted)
        imported = {(c.src, specs[c.src].passes_through(c.src_var)) for c in crossing if c.dst in here}
        parts[node] = System(
            tuple(s for s in system.instances if s.name in here),
            tuple(c for c in system.connections if c.dst in here),
            tuple(p for p in system.publications if p.instance in here),
            tuple(s for s in system.subscriptions if s.instance in here),
            tuple(r for r in system.record if r[0] in here),
            exports=tuple(g for key, g in groups.items() if key[0] in here),
            imports=tuple(g for key, g in groups.items() if key in imported),
            feedthrough_order=order)
    return parts


def fmu_wire_names(paths: Iterable[Path]) -> dict[Path, str]:
    """The file name each FMU travels under: its own, or <stem>-<sha256 prefix><suffix> where
    two different FMUs share a name (two vendors' vehicle.fmu)."""
    distinct = sorted({Path(p).resolve() for p in paths})
    digest = {p: hashlib.sha256(p.read_bytes()).hexdigest()[:12] for p in distinct}
    shared = {p.name for p in distinct if len({digest[q] for q in distinct if q.name == p.name}) > 1}
    return {p: f"{p.stem}-{digest[p]}{p.suffix}" if p.name in shared else p.name for p in distinct}


def system_to_json(system: System, wire_names: Mapping[Path, str]) -> dict:
    return {"instances": [{"name": s.name, "fmu": wire_names[Path(s.fmu).resolve()], "start": dict(s.start),
                           "feedthrough": s.feedthrough,
                           "feedthrough_outputs": None if s.feedthrough_outputs is None else sorted(s.feedthrough_outputs),
                           "aliases": dict(s.aliases)}
                          for s in system.instances],
            "connections": [[c.src, c.src_var, c.dst, c.dst_var, c.scale, c.offset] for c in system.connections],
            "publications": [{"node": p.node, "instance": p.instance, "variable": p.variable,
                              "position": [list(q) for q in p.position],
                              "request": None if p.request is None else list(p.request),
                              "request_boolean": p.request_boolean, "sent": None if p.sent is None else list(p.sent)}
                             for p in system.publications],
            "subscriptions": [[s.node, s.instance, [list(t) for t in s.slots], s.age_scale]
                              for s in system.subscriptions],
            "record": [list(r) for r in system.record],
            "exports": [[g.instance, g.through, list(g.variables)] for g in system.exports],
            "imports": [[g.instance, g.through, list(g.variables)] for g in system.imports],
            "feedthrough_order": None if system.feedthrough_order is None else list(system.feedthrough_order)}


@dataclass(frozen=True)
class DistributedOptions:
    """How to reach the nodes and how long to wait for them: `cpf run --distributed` reads its
    defaults from here (docs/design.md).  Where the instances live comes parsed, as the
    placement DistributedMaster takes (the application reads a deployment file)."""
    nodes: int                                # vehicles round-robin over node1..nodeN (unless a deployment)
    spawn_local: bool = True                  # start the nodes here, else wait for them
    listen: str | None = None                 # master endpoint; default tcp/127.0.0.1:<free port>
    step_timeout: float = 10.0                # s of wall time a node may take for one step
    join_timeout: float = 60.0                # s to wait for every node to announce itself and get ready
    zenoh_config: Path | None = None          # a Zenoh config file (TLS, authentication, ACL)
    window: int = 32                          # steps commanded ahead of the last complete one (1 = every step)


def _master_session(options: DistributedOptions) -> tuple[zenoh.Session, str]:
    """The master's Zenoh session listening on its endpoint: a peer, which routes between its
    client nodes; a user's config file keeps its own mode."""
    endpoint = options.listen or loopback_endpoint(free_tcp_port())
    if options.zenoh_config is not None:
        config = zenoh.Config.from_file(str(options.zenoh_config))
        config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    else:
        config = session_config("peer", listen=[endpoint])
    return zenoh.open(config), endpoint


class _NodeLink:
    """Publishers to one node; its replies land in the master's event queue.

    Callbacks (not polling) so that waiting costs no CPU: with 2 cores, four processes
    that poll slow each other down.  They are undeclared in close(), always.  What the node
    sends is checked against the run key there; what fails is dropped and counted."""

    def __init__(self, session: zenoh.Session, run_id: str, name: str, events: queue.SimpleQueue,
                 run_key: RunKey, intrusions: Intrusions):
        self.name = name
        self.cmd_key, self.setup_key = key(run_id, "node", name, "cmd"), key(run_id, "node", name, "setup")
        self.join_key = key(run_id, "node", name, "join")
        self.sign_cmd = run_key.signer(self.cmd_key)
        self.cmd = session.declare_publisher(self.cmd_key, congestion_control=zenoh.CongestionControl.BLOCK)
        self.setup = session.declare_publisher(self.setup_key, congestion_control=zenoh.CongestionControl.BLOCK)
        self.subs = [session.declare_subscriber(key(run_id, "node", name, kind),
                                                self._checked(kind, run_key.opener(key(run_id, "node", name, kind)),
                                                              intrusions, events))
                     for kind in ("reply", "ready", "left")]

    def _checked(self, kind: str, open_, intrusions: Intrusions, events: queue.SimpleQueue):

        def on_sample(sample) -> None:
            data = open_(sample.payload.to_bytes())
            if data is not None:
                events.put((kind, self.name, data))
            else:
                intrusions.drop(str(sample.key_expr), f"a {kind} that is not from node '{self.name}' of the run")
        return on_sample

    def put_cmd(self, step: int) -> None:
        self.cmd.put(self.sign_cmd(CMD.pack(step)))

    def close(self) -> None:
        undeclare_all((self.cmd, self.setup, *self.subs))


class DistributedMaster:
    """The driver of a distributed run (cosim.engine.driver.Driver): opens the master's
    session and the network emulator, starts or awaits the nodes, drives them over the step
    grid and pumps the emulator while it waits."""

    def __init__(self, run_id: str, system: System, placement: Mapping[str, Sequence[str]], plan: NetworkPlan,
                 on_record: Callable[[MessageRecord], None], recorder, grid: StepGrid, options: DistributedOptions,
                 *, build_dir: Path, progress: bool = False, freshness_steps: int = 1):
        self.run_id, self.system, self.plan, self.grid = run_id, system, plan, grid
        self.recorder, self.options, self.progress = recorder, options, progress
        self.build_dir = Path(build_dir)
        self.placement = {n: list(i) for n, i in placement.items()}
        self.freshness_steps = freshness_steps
        self._wire_names = fmu_wire_names(s.fmu for s in system.instances)
        self.n_steps = grid.n_steps
        # Steps commanded ahead: capped at the minimum delay (see _run).
        self.window = max(1, min(options.window, plan.min_delay_steps))
        self.steps_done = 0
        self.terminated = None   # a node reports an FMU's end of the simulation as a failure (for now)
        self.last_exchanged = -1
        self._stop_requested = False
        self._alive: set[str] = set()             # nodes whose token stands (see _token_event)
        self._tokens: dict[str, set[str]] = {}    # node -> session ids holding a token of its name
        self._zid: dict[str, str] = {}            # node -> the session that answered its join query
        self._left: set[str] = set()              # nodes whose leaving report (their drops) arrived
        self._gone_at: dict[str, float] = {}      # monotonic time a node's token dropped
        self._closing = self._closed = False
        self._running = False   # in the stepping loop, which handles a node's vanishing itself
        self._procs: list[subprocess.Popen] = []
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._parts = split_system(system, self.placement)   # bad placement: before any session
        self.key, self.intrusions = RunKey.fresh(), Intrusions()   # handed to the nodes that join
        self.session, self.endpoint = _master_session(options)
        try:
            # A station per node hosting publications: its process's one batch each way per step.
            stations = {n: [p.node for p in part.publications] for n, part in self._parts.items() if part.publications}
            self.emulator = Emulator(self.session, run_id, plan, stations, on_record, key=self.key,
                                     intrusions=self.intrusions)
        except BaseException:
            self.session.close()
            raise
        try:
            self._declare()
        except BaseException:
            self.emulator.close()
            self.session.close()
            raise
        # With zero delay a node waits for the emulator within a step: pump often then.
        self._poll = 0.0002 if plan.min_delay_steps == 0 else 0.005
        self._columns = {n: [f"{i}.{v}" for i, v in part.record] for n, part in self._parts.items()}
        global_columns = [f"{i}.{v}" for i, v in system.record]
        position = {c: j for j, c in enumerate(global_columns)}
        self._slots = {n: [position[c] for c in cols] for n, cols in self._columns.items()}

    def _declare(self) -> None:
        events, session, run_id = self._events, self.session, self.run_id
        base = key(run_id, "alive") + "/"

        def on_token(sample) -> None:   # alive/<node>/<zid>; anything else is a stranger's
            name, _, zid = str(sample.key_expr).removeprefix(base).partition("/")
            events.put(("token-" if sample.kind == zenoh.SampleKind.DELETE else "token+", name, zid.encode()))
        self._liveliness = session.liveliness().declare_subscriber(key(run_id, "alive", "**"), history=True,
                                                                  handler=on_token)
        self._token = session.liveliness().declare_token(key(run_id, "alive", "master"))
        self._links = {n: _NodeLink(session, run_id, n, events, self.key, self.intrusions) for n in self.placement}

    def describe(self) -> Mapping[str, object]:
        return {"instances": self.placement, "window": self.window}

    def setup(self) -> None:
        """Start the nodes here (or say how to start them), then join them."""
        if self.options.spawn_local:
            self._procs = spawn_nodes(list(self.placement), self.endpoint, self.run_id, self.build_dir,
                                      self.options.zenoh_config)
        else:
            where = self.endpoint.replace("0.0.0.0", "<this host>").replace("[::]", "<this host>")
            print(f"cpf run: waiting up to {self.options.join_timeout:g} s for node(s) {', '.join(self.placement)} "
                  f"of run '{self.run_id}'; start each with: cpf node --connect {where} --run-id {self.run_id} "
                  "--name NODE", file=sys.stderr, flush=True)
        self.join()

    def request_stop(self) -> None:
        self._stop_requested = True

    def _event(self, timeout: float):
        """Next event (kind, node, payload), or None after `timeout` s; tracks liveliness."""
        try:
            kind, name, payload = self._events.get(timeout=timeout)
        except queue.Empty:
            return None
        if kind in ("token+", "token-"):
            kind = self._token_event(kind == "token+", name, payload.decode())
        if kind == "alive":
            self._alive.add(name)
        elif kind == "left":   # what the node dropped, reported as it stops
            self._left.add(name)
            try:
                self.intrusions.merge(json.loads(payload)["keys"])
            except (ValueError, KeyError, TypeError):
                pass
        elif kind == "gone":
            self._alive.discard(name)
            self._gone_at.setdefault(name, time.monotonic())
            if name in self._links and not self._closing and not self._running:
                raise self._gone(name)
        return kind, name, payload

    def _token_event(self, declared: bool, name: str, zid: str) -> str:
        """A liveliness token of a node's name came or went: "alive", "gone" (the node's own
        token dropped), "stranger" (another session's, counted) or "" (nothing follows).  Before
        a node joins, any session's token of its name makes it worth a join query, and a drop
        only means waiting on; after, only the token of the session that joined counts."""
        if name not in self._links:
            return ""   # the master's own token, or a name the run does not have
        tokens = self._tokens.setdefault(name, set())
        (tokens.add if declared else tokens.discard)(zid)
        joined = self._zid.get(name)
        if not zid or (joined is not None and zid != joined):
            if declared:
                self.intrusions.drop(key(self.run_id, "alive", name),
                                     f"a liveliness token of node '{name}' from an unknown Zenoh session "
                                     f"({zid or 'no session id in its key'}"
                                     + (f"; node '{name}' joined from session {joined})" if joined else ")"))
            return "stranger"
        if declared:
            return "alive"
        if joined is None:   # not joined yet: not gone, maybe not there yet
            if not tokens - {""}:
                self._alive.discard(name)
            return ""
        return "gone"

    def _gone(self, name: str) -> NodeFailure:
        return NodeFailure(f"node '{name}' is gone (the liveliness token of its Zenoh session {self._zid[name]} "
                           f"dropped) at t = {self.grid.time(self.steps_done):.6g} s (step {self.steps_done})")

    def join(self) -> None:
        """Wait for every node, send each its share, wait until all are initialised."""
        deadline = time.monotonic() + self.options.join_timeout
        while not set(self._links) <= self._alive:
            if self._stop_requested:
                raise KeyboardInterrupt("interrupted while waiting for the nodes")
            if time.monotonic() > deadline:
                missing = sorted(set(self._links) - self._alive)
                raise NodeFailure(f"node(s) {', '.join(missing)} did not join run '{self.run_id}' "
                                  f"within {self.options.join_timeout} s")
            self._event(0.05)
        blobs = {wire: base64.b64encode(path.read_bytes()).decode() for path, wire in self._wire_names.items()}
        for name, link in self._links.items():
            part = self._parts[name]
            used = {self._wire_names[Path(s.fmu).resolve()] for s in part.instances}
            setup = json.dumps({
                "join": seal(self.key, self._node_public(link, deadline)),
                "system": system_to_json(part, self._wire_names), "fmus": {f: blobs[f] for f in used},
                "step": self.grid.step, "n_steps": self.grid.n_steps, "stop_time": self.grid.stop_time,
                "nodes": list(self.plan.nodes), "sources": {p.node: list(self.plan.in_sources(p.node))
                                                            for p in part.publications},
                "freshness_steps": self.freshness_steps, "step_timeout": self.options.step_timeout,
                "send": {p.node: [self.plan.send_schedule(p.node).period_steps,
                                  self.plan.send_schedule(p.node).offset_steps] for p in part.publications},
                # Triggered nodes' opportunities: their send schedule, or their MAC's start steps.
                "triggered": {p.node: opportunity_steps(self.plan, p.node, self.grid.n_steps)
                              for p in part.publications if p.request is not None},
            }).encode()
            link.setup.put(self.key.sign(link.setup_key, setup))
        ready: set[str] = set()
        while ready != set(self._links):
            if self._stop_requested:
                raise KeyboardInterrupt("interrupted while the nodes set up")
            self.emulator.serve_handshake()  # the nodes' ports say hello meanwhile
            event = self._event(0.002)
            if event is not None and event[0] == "ready":
                if event[2]:
                    raise NodeFailure(f"node '{event[1]}' failed during set-up: {event[2].decode()}")
                ready.add(event[1])
            if time.monotonic() > deadline:
                raise NodeFailure(f"node(s) {', '.join(sorted(set(self._links) - ready))} not ready "
                                  f"within {self.options.join_timeout} s")

    def _node_public(self, link: _NodeLink, deadline: float) -> bytes:
        """The node's key-exchange value, from its queryable, and the Zenoh session it answers
        from (the one whose liveliness token stands for the node from now on); two different
        answers mean a second session claims the node's name.  No answer yet (a stranger's token
        made the node look present): ask again until the join deadline."""
        while True:
            replies = self.session.get(link.join_key, target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE,
                                       timeout=max(0.5, min(10.0, deadline - time.monotonic())))
            answers = {(r.ok.payload.to_bytes(), None if r.replier_id is None else str(r.replier_id.zid))
                       for r in replies if r.ok is not None}
            if answers or time.monotonic() > deadline or self._stop_requested:
                break
            self._event(0.05)   # no queryable of that name yet: the node may still be starting
        if len(answers) != 1:
            raise NodeFailure(f"node '{link.name}' of run '{self.run_id}': {len(answers)} sessions answered "
                              "its join query (one expected; another session may be claiming its name)")
        public, zid = answers.pop()
        if zid is not None:
            self._zid[link.name] = zid
            for other in self._tokens.get(link.name, set()) - {zid, ""}:   # told apart only now
                self.intrusions.drop(key(self.run_id, "alive", link.name),
                                     f"a liveliness token of node '{link.name}' from an unknown Zenoh session "
                                     f"({other}; node '{link.name}' joined from session {zid})")
            if zid not in self._tokens.get(link.name, set()):
                self._alive.discard(link.name)   # only a stranger's token made it look present
        return public

    def run(self) -> int:
        progress = None
        if self.progress:
            from tqdm import tqdm
            progress = tqdm(total=self.n_steps, unit="step", mininterval=0.5, leave=False)
        try:
            return self._run(progress)
        finally:
            if progress is not None:
                progress.close()
            try:  # every sent message into network.csv, but never mask the real error
                self.emulator.pump(until_step=self.last_exchanged + self.plan.min_delay_steps, timeout=2.0)
            except Exception:
                pass

    def _run(self, progress) -> int:
        """Command up to `window` steps ahead and record each step once every node answered it.

        Nodes are coupled only through the emulator, whose watermark holds a node back until
        every delivery due at its step is published, and through outputs crossing nodes, which
        a node waits for by step; so a node that runs ahead computes the same numbers, and
        overlapping the round trips with the nodes' work is safe.  The window
        is capped at the network's minimum delay: within it a node never waits for the
        emulator (with zero delay every step waits for all, as in strict lockstep)."""
        steps = Steps(self.grid, len(self.recorder.columns), list(self._links))
        deadline = time.monotonic() + self.options.step_timeout
        self._running = True
        while steps.done <= self.n_steps:
            steps.raise_if_over()
            if self._stop_requested:
                raise KeyboardInterrupt(f"interrupted at t = {steps.done * self.grid.step:.6g} s (step {steps.done})")
            self.emulator.pump()   # before commanding: the nodes find the newest watermark
            if steps.may_issue(self.n_steps, self.window, top_up=True):
                while steps.may_issue(self.n_steps, self.window):
                    steps.issue()
                for link in self._links.values():
                    link.put_cmd(steps.issued - 1)   # every step through it
            event = self._event(self._poll)
            if event is not None and event[0] == "gone" and event[1] in self._links:
                steps.fail(self._gone(event[1]))   # its error reply may still follow
                continue
            if event is None or event[0] != "reply":
                if steps.failure is None and time.monotonic() > deadline:
                    raise NodeFailure(f"node(s) {', '.join(sorted(steps.pending[steps.done]))} did not answer "
                                      f"step {steps.done} (t = {steps.done * self.grid.step:.6g} s) within "
                                      f"{self.options.step_timeout} s")
                continue
            if self._reply(steps, event[1], event[2]):
                for k, row in steps.complete():
                    self._record(k, row, progress)
                deadline = time.monotonic() + self.options.step_timeout
        steps.raise_if_over(at_end=True)
        return self.steps_done

    def _reply(self, steps: Steps, name: str, data: bytes) -> bool:
        """Take one node's answer (one or more rows, or its error); True when it filled rows."""
        step, status, n = REPLY_HEAD.unpack_from(data)
        if step < steps.expect[name]:   # signed, so a copy of an answer already counted
            self.intrusions.drop(key(self.run_id, "node", name, "reply"),
                                 f"step {step} again after step {steps.expect[name] - 1} (a replay)")
            return False
        if status != 0:
            steps.fail(NodeFailure(f"node '{name}' failed at t = {step * self.grid.step:.6g} s: "
                                   f"{data[REPLY_HEAD.size:].decode('utf-8', 'replace')}"), step)
            return False
        if step != steps.expect[name]:
            raise NodeFailure(f"node '{name}' answered step {step}, expected step {steps.expect[name]}")
        slots = self._slots[name]
        if n < 1 or len(data) != REPLY_HEAD.size + 8 * n * len(slots) or step + n > steps.issued:
            raise NodeFailure(f"node '{name}' answered {n} row(s) from step {step} in {len(data)} bytes: expected "
                              f"rows of {len(slots)} values for steps it was commanded (through {steps.issued - 1})")
        values = struct.unpack_from(f"<{n * len(slots)}d", data, REPLY_HEAD.size)
        for i in range(n):
            if step + i >= steps.fail_step:   # after the failing step: not recorded
                break
            steps.fill(name, step + i, values[i * len(slots):(i + 1) * len(slots)], slots)
        return True

    def _record(self, k: int, row: list[float], progress) -> None:
        self.recorder.append(row)
        self.last_exchanged = k
        self.steps_done = k if k == self.n_steps else k + 1
        if progress is not None and k % 100 == 0:
            progress.update(min(100, self.n_steps - progress.n))

    def _still_leaving(self) -> bool:
        """Some node has neither sent its leaving report nor been gone for GONE_GRACE_S (Zenoh may
        deliver the drop of its token before the report, which counts what it dropped)."""
        now = time.monotonic()
        return any(n not in self._left and (n in self._alive or now - self._gone_at.get(n, -math.inf) < GONE_GRACE_S)
                   for n in self._links)

    def close(self, grace: float = 5.0) -> None:
        """Stop every node, give them `grace` s to leave (their tokens drop), undeclare, close
        the emulator and reap the nodes started here; idempotent."""
        if self._closed:
            return
        self._closed = self._closing = True
        try:
            for link in self._links.values():
                try:
                    link.put_cmd(STOP)
                except Exception:
                    pass
            deadline = time.monotonic() + grace
            while self._still_leaving() and time.monotonic() < deadline:
                self._event(0.01)
            for link in self._links.values():
                link.close()
            undeclare_all((self._liveliness, self._token))
            self.emulator.close()
        finally:
            reap(self._procs)
            self.session.close()


def spawn_nodes(names: Sequence[str], endpoint: str, run_id: str, build_dir: Path,
                zenoh_config: Path | None = None) -> list[subprocess.Popen]:
    """Start `cpf node` processes on this machine (their output goes to our stderr)."""
    procs = []
    for name in names:
        cmd = [sys.executable, "-m", "cosim.cli", "--build-dir", str(build_dir), "node",
               "--connect", endpoint, "--run-id", run_id, "--name", name]
        if zenoh_config is not None:
            cmd += ["--zenoh-config", str(zenoh_config)]
        procs.append(subprocess.Popen(cmd, stdin=subprocess.DEVNULL))
    return procs


def reap(procs: Sequence[subprocess.Popen], grace: float = 5.0) -> None:
    """No stray processes: wait a little, then terminate, then kill."""
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def fmu_cache_path(build_dir: Path, name: str, blob: bytes) -> Path:
    digest = hashlib.sha256(blob).hexdigest()[:16]
    path = Path(build_dir) / "received" / f"{Path(name).stem}-{digest}" / name
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        # A temporary name of its own: nodes on one host share the cache and race to fill it.
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        with os.fdopen(fd, "wb") as file:
            file.write(blob)
        os.replace(tmp, path)   # atomic; the same content whoever wins
    return path
