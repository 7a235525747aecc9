"""`cpf node`: host FMU instances of a distributed run and step them when the master says.

The node announces itself with a liveliness token, receives its share of the System and
the FMUs themselves from the master (so another host needs only cpf installed), joins the
network emulator through its station (one batch each way per step), then runs the ordinary Master loop one step per
command.  It exits by itself when the master's token goes away or no command comes in time.
"""
from __future__ import annotations

import base64
import json
import queue
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import zenoh

from network.auth import TAG_BYTES, Intrusions, JoinSecret, RunKey
from network.station import Port, Station
from network.schedule import SendSchedule
from network.trigger import SendGate
from network.zenoh_config import session_config

from .distributed import CMD, REPLY_HEAD, REPLY_ROWS, STOP, fmu_cache_path, key, signal_key, undeclare_all
from cosim.grid import StepGrid
from .master import Master, MasterOptions
from .system import Connection, InstanceSpec, Publication, RemoteGroup, Subscription, System


class _Ports:
    """The node's side of the network: its station batches this node's values of a step and
    receives what is due (`sent`: whose message left at the last exchange).  A step's batch is
    held until the node replies (see _command_loop) or must wait for the watermark: the master
    commands no step whose deliveries could depend on it, so a few steps go in one sample."""

    def __init__(self, station: Station, timeout: float):
        self.station, self.timeout = station, timeout
        self.sent = station.sent

    def exchange(self, step, values, positions=None, requests=None):
        self.station.send(step, values, positions, requests, hold=True)
        return self.station.receive(step, self.timeout)


class _LastRow:
    columns: list[str] = []

    def __init__(self) -> None:
        self.row: list[float] = []

    def append(self, row) -> None:
        self.row = row


def _system(spec: dict, fmus: Mapping[str, Path]) -> System:
    return System(
        tuple(InstanceSpec(i["name"], fmus[i["fmu"]], i["start"], i["feedthrough"],
                           None if i.get("feedthrough_outputs") is None else frozenset(i["feedthrough_outputs"]),
                           i.get("aliases", {}))
              for i in spec["instances"]),
        tuple(Connection(*c) for c in spec["connections"]),
        tuple(Publication(p["node"], p["instance"], p["variable"], tuple(tuple(q) for q in p["position"]),
                          None if p["request"] is None else tuple(p["request"]), p["request_boolean"],
                          None if p["sent"] is None else tuple(p["sent"]))
              for p in spec["publications"]),
        tuple(Subscription(s[0], s[1], tuple(tuple(t) for t in s[2]), s[3]) for s in spec["subscriptions"]),
        tuple(tuple(r) for r in spec["record"]),
        exports=tuple(RemoteGroup(i, t, tuple(v)) for i, t, v in spec["exports"]),
        imports=tuple(RemoteGroup(i, t, tuple(v)) for i, t, v in spec["imports"]),
        feedthrough_order=None if spec["feedthrough_order"] is None else tuple(spec["feedthrough_order"]))


class _Signals:
    """Outputs crossing between nodes, node to node through the master's session (the nodes
    are its Zenoh clients); a fetch waits for its step.  Signed with the run key; what fails,
    or repeats a step already fetched, is dropped and counted."""

    def __init__(self, session: zenoh.Session, run_id: str, system: System, timeout: float,
                 run_key: RunKey, intrusions: Intrusions):
        self.timeout = timeout
        self.before_wait: Callable[[], None] | None = None   # see _Replies
        self._got: dict[tuple[RemoteGroup, int], tuple[float, ...]] = {}
        self._fetched: dict[RemoteGroup, int] = {g: -1 for g in system.imports}
        self._arrived = threading.Condition()
        self._abort: str | None = None
        self._intrusions = intrusions
        self._entities = []
        self._signers = {g: run_key.signer(signal_key(run_id, g)) for g in system.exports}
        for group in system.exports:
            self._entities.append(session.declare_publisher(
                signal_key(run_id, group), congestion_control=zenoh.CongestionControl.BLOCK))
        self._pubs = dict(zip(system.exports, self._entities))
        for group in system.imports:
            self._entities.append(session.declare_subscriber(
                signal_key(run_id, group),
                lambda sample, g=group, o=run_key.opener(signal_key(run_id, group)): self._arrive(g, o, sample)))

    def _arrive(self, group: RemoteGroup, open_, sample) -> None:
        data = open_(sample.payload.to_bytes())
        if data is None:
            self._intrusions.drop(str(sample.key_expr), "missing or wrong tag")
            return
        (step,) = CMD.unpack_from(data)
        with self._arrived:
            if step <= self._fetched[group]:
                self._intrusions.drop(str(sample.key_expr), f"step {step} again (a replay)")
                return
            self._got[group, step] = struct.unpack_from(f"<{len(group.variables)}d", data, CMD.size)
            self._arrived.notify_all()

    def export(self, step: int, group: RemoteGroup, values) -> None:
        self._pubs[group].put(self._signers[group](CMD.pack(step) + struct.pack(f"<{len(values)}d", *values)))

    def fetch(self, step: int, group: RemoteGroup):
        if (group, step) not in self._got and self.before_wait is not None:
            self.before_wait()   # what this node holds goes out before it waits (see _Replies)
        with self._arrived:
            if not self._arrived.wait_for(lambda: (group, step) in self._got or self._abort, self.timeout):
                raise TimeoutError(f"no {group.instance} outputs ({', '.join(group.variables)}) of step {step} "
                                   f"from the node hosting it within {self.timeout} s")
            if self._abort:
                raise RuntimeError(f"waiting for {group.instance} outputs of step {step}: {self._abort}")
            self._fetched[group] = max(self._fetched[group], step)
            return self._got.pop((group, step))

    def abort(self, reason: str) -> None:
        """Wake a waiting fetch (from a Zenoh callback: the master is gone)."""
        with self._arrived:
            self._abort = reason
            self._arrived.notify_all()

    def close(self) -> None:
        undeclare_all(reversed(self._entities))



def _open_client(config: zenoh.Config, connect: Sequence[str], wait: float, say) -> zenoh.Session | None:
    """A client session opens only once the master's session answers: retry up to `wait` s, so
    nodes may be started before the master."""
    deadline = time.monotonic() + wait
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if time.monotonic() > deadline:
                say(f"cannot reach the master at {', '.join(connect) or 'the configured endpoints'} "
                    f"within {wait} s ({exc}): exiting")
                return None
            time.sleep(0.2)


@dataclass(frozen=True)
class NodeOptions:
    """`cpf node`: which run to serve and how long to wait; the CLI reads its defaults here."""
    connect: tuple[str, ...]                # the master's endpoint(s)
    run_id: str
    name: str                               # node name, as the master's placement says (node1..)
    build_dir: Path                         # received FMUs are cached and unpacked under it
    listen: tuple[str, ...] = ()
    wait: float = 60.0                      # s to wait for the master (to open, to set up, to command)
    zenoh_config: Path | None = None        # a Zenoh config file (TLS, authentication, ACL)


def _client_config(options: NodeOptions) -> zenoh.Config:
    """A Zenoh client of the master's session, which routes between nodes."""
    if options.zenoh_config is None:
        return session_config("client", listen=options.listen, connect=options.connect)
    config = zenoh.Config.from_file(str(options.zenoh_config))
    for endpoint_key, values in (("connect/endpoints", options.connect), ("listen/endpoints", options.listen)):
        if values:
            config.insert_json5(endpoint_key, json.dumps(list(values)))
    config.insert_json5("mode", json.dumps("client"))   # the master routes for its clients
    return config


class _Guard:
    """The node's end of the run key (network/auth.py): it answers the master's join query
    with its key-exchange value, opens the run key from the first set-up sealed for it,
    then lets through only the master's signed commands, each step once, and signs what
    the node sends.  Called from Zenoh callbacks."""

    def __init__(self, base: str):
        self.base = base
        self.secret = JoinSecret()
        self.key: RunKey | None = None
        self.intrusions = Intrusions()
        self._open_cmd = None
        self._last_cmd = -1

    def answer(self, query) -> None:
        query.reply(self.base + "/join", self.secret.public)

    def setup(self, sample) -> bytes | None:
        """The set-up payload if it is the first one sealed for this node, else None."""
        data, where = sample.payload.to_bytes(), self.base + "/setup"
        if self.key is not None:
            self.intrusions.drop(where, "a second set-up")
            return None
        try:
            run_key = self.secret.open(json.loads(data[:-TAG_BYTES])["join"])
        except (ValueError, KeyError, TypeError):
            run_key = None
        payload = None if run_key is None else run_key.open(where, data)
        if payload is None:
            self.intrusions.drop(where, "a set-up not sealed for this node")
            return None
        self._open_cmd, self.key = run_key.opener(self.base + "/cmd"), run_key
        return payload

    def command(self, sample) -> bytes | None:
        """A command of the master's (run through step k), or None (unsigned, or not beyond the
        step already commanded)."""
        where = self.base + "/cmd"
        data = None if self._open_cmd is None else self._open_cmd(sample.payload.to_bytes())
        if data is None or len(data) != CMD.size:
            self.intrusions.drop(where, "missing or wrong tag")
            return None
        (k,) = CMD.unpack(data)
        if k != STOP and k <= self._last_cmd:
            self.intrusions.drop(where, f"step {k} again (a replay)")
            return None
        self._last_cmd = max(self._last_cmd, k)
        return data

    def sign(self, kind: str, payload: bytes) -> bytes:
        """``payload`` with its tag, to put on ``<base>/<kind>``."""
        assert self.key is not None
        return self.key.sign(f"{self.base}/{kind}", payload)


@dataclass
class _Hosted:
    """What the set-up built: the node's Master, its station and its node-to-node signals."""
    station: Station | None = None
    signals: _Signals | None = None
    master: Master | None = None
    grid: StepGrid | None = None

    def close(self) -> None:
        if self.master is not None:
            self.master.close()
        if self.signals is not None:
            self.signals.close()
        if self.station is not None:
            self.station.close()


class _Inbox:
    """Zenoh callbacks into one queue: the node sleeps in queue.get until the master speaks or
    leaves (no polling: nodes share the cores with the master)."""

    def __init__(self, run_id: str, wait: float, say, hosted: _Hosted) -> None:
        self.run_id, self.wait, self.say, self.hosted = run_id, wait, say, hosted
        self._events: queue.SimpleQueue = queue.SimpleQueue()  # (kind, payload)

    def put(self, kind: str, data: bytes | None) -> None:
        """A payload the guard let through (None: dropped there)."""
        if data is not None:
            self._events.put((kind, data))

    def on_master(self, sample) -> None:
        gone = sample.kind == zenoh.SampleKind.DELETE
        self._events.put(("gone", b"") if gone else ("alive", b""))
        signals = self.hosted.signals
        if gone and signals is not None:   # a step may be waiting for another node
            signals.abort("the master is gone")

    def next(self, kinds: tuple[str, ...], what: str) -> bytes | None:
        """The next payload of one of `kinds`; None when the master is gone or silent too long."""
        while True:
            try:
                kind, payload = self._events.get(timeout=self.wait)
            except queue.Empty:
                self.say(f"no {what} from a master of run '{self.run_id}' within {self.wait} s: exiting")
                return None
            if kind == "gone":
                self.say("the master is gone: exiting")
                return None
            if kind in kinds:
                return payload


def _set_up(hosted: _Hosted, session: zenoh.Session, spec: dict, options: NodeOptions, guard: _Guard) -> None:
    """Build this node's share of the System from the master's set-up message, join the network
    and set the FMUs up; fills `hosted` as it goes, so a failure closes what was built."""
    build_dir = options.build_dir
    fmus = {fname: fmu_cache_path(build_dir, fname, base64.b64decode(blob)) for fname, blob in spec["fmus"].items()}
    system = _system(spec["system"], fmus)
    ports = []
    for node, sources in spec["sources"].items():
        schedule = SendSchedule(*spec["send"][node])
        gate = None
        if node in spec["triggered"]:   # its law says when: at its schedule's steps, or its MAC's
            chances = spec["triggered"][node]
            gate = SendGate(schedule.sends if chances is None else frozenset(chances).__contains__)
        ports.append(Port(node, sources, schedule, gate, spec["freshness_steps"]))
    if ports:   # a node hosting no publication has no station
        hosted.station = Station(session, options.run_id, options.name, ports, spec["nodes"],
                                 key=guard.key, intrusions=guard.intrusions)
        hosted.station.handshake(timeout=options.wait)
    hosted.grid = StepGrid(spec["step"], spec["n_steps"])   # the master's grid, as built once there
    master_options = MasterOptions(step=hosted.grid.step, stop_time=spec["stop_time"],
                                   extract_dir=Path(build_dir) / "extracted", progress=False)
    if system.exports or system.imports:
        hosted.signals = _Signals(session, options.run_id, system, spec["step_timeout"], guard.key, guard.intrusions)
    network = None if hosted.station is None else _Ports(hosted.station, spec["step_timeout"])
    hosted.master = Master(system, master_options, network, _LastRow(),
                           signals=hosted.signals)
    hosted.master.setup()


class _Replies:
    """The rows a node has computed and not yet sent: sent every REPLY_ROWS rows, at the last step
    commanded, and before the node waits for anything (another node's outputs, the watermark),
    so a row it holds never keeps the master waiting, nor is lost when another node fails.  The
    station's held batches go first: a reply follows the batches of its steps on the same
    session, so the master's emulator has every batch of the steps it records."""

    def __init__(self, reply, guard: _Guard, station: Station | None):
        self._reply, self._guard, self._station = reply, guard, station
        self._values: list[float] = []   # the rows' values (a node may record no column)
        self.first = self.next = 0       # the steps [first, next) held

    def add(self, row: Sequence[float]) -> None:
        self._values += row
        self.next += 1

    def flush(self) -> None:
        if self._station is not None:
            self._station.flush()
        if self.next > self.first:
            self._reply.put(self._guard.sign("reply", REPLY_HEAD.pack(self.first, 0, self.next - self.first)
                                             + struct.pack(f"<{len(self._values)}d", *self._values)))
            self._values, self.first = [], self.next

    def error(self, step: int, message: str) -> None:
        self.flush()   # the rows before it still count
        self._reply.put(self._guard.sign("reply", REPLY_HEAD.pack(step, 1, 0) + message.encode()))


def _command_loop(inbox: _Inbox, hosted: _Hosted, reply, say, guard: _Guard, session: zenoh.Session) -> int:
    """Step when the master says (every step through the one commanded), reply with the recorded
    rows (signed, see _Replies); returns the exit code."""
    master, grid = hosted.master, hosted.grid
    replies = _Replies(reply, guard, hosted.station)
    if hosted.station is not None:
        hosted.station.before_wait = replies.flush
    if hosted.signals is not None:
        hosted.signals.before_wait = replies.flush
    while True:
        payload = inbox.next(("cmd",), "command")
        if payload is None:
            return 3
        (through,) = CMD.unpack(payload)
        if through == STOP:   # say what was dropped here (summary.json counts it)
            report = json.dumps(guard.intrusions.to_json()).encode()
            session.put(guard.base + "/left", guard.sign("left", report),
                        congestion_control=zenoh.CongestionControl.BLOCK)
            return 0
        while replies.next <= through:
            k = replies.next
            try:
                if not 0 <= k <= grid.n_steps:
                    raise ValueError(f"step {k} is outside the run's grid 0..{grid.n_steps}")
                master.step_once(k)
                if master.terminated is not None:   # a distributed run does not end early (yet): a failure
                    raise master.terminated
            except Exception as exc:  # the FMU's error, with its name, time and log
                replies.error(k, str(exc))
                say(f"failed at step {k}: {exc}")
                return 1
            replies.add(master.recorder.row[1:])
            if replies.next > through or replies.next - replies.first >= REPLY_ROWS:
                replies.flush()


def serve(options: NodeOptions) -> int:
    """Run one node until the master stops it; returns a process exit code."""
    run_id, name = options.run_id, options.name

    def say(text: str) -> None:
        print(f"cpf node {name}: {text}", file=sys.stderr, flush=True)

    session = _open_client(_client_config(options), options.connect, options.wait, say)
    if session is None:
        return 3
    with session:
        base = key(run_id, "node", name)
        hosted = _Hosted()
        inbox = _Inbox(run_id, options.wait, say, hosted)
        guard = _Guard(base)
        # Undeclared in finally.
        join = session.declare_queryable(base + "/join", guard.answer)
        setup_sub = session.declare_subscriber(base + "/setup", lambda s: inbox.put("setup", guard.setup(s)))
        cmd_sub = session.declare_subscriber(base + "/cmd", lambda s: inbox.put("cmd", guard.command(s)))
        reply = session.declare_publisher(base + "/reply", congestion_control=zenoh.CongestionControl.BLOCK)
        ready = session.declare_publisher(base + "/ready", congestion_control=zenoh.CongestionControl.BLOCK)
        master_alive = session.liveliness().declare_subscriber(
            key(run_id, "alive", "master"), history=True, handler=inbox.on_master)
        # The session id in the key: the master believes only the token of the session that joined.
        token = session.liveliness().declare_token(key(run_id, "alive", name, str(session.zid())))
        try:
            payload = inbox.next(("setup",), "set-up")
            if payload is None:
                return 3
            spec = json.loads(payload)
            try:
                _set_up(hosted, session, spec, options, guard)
            except Exception as exc:
                failure = f"{type(exc).__name__}: {exc}".encode()
                ready.put(guard.sign("ready", failure))
                say(f"set-up failed: {exc}")
                return 1
            ready.put(guard.sign("ready", b""))
            return _command_loop(inbox, hosted, reply, say, guard, session)
        finally:
            hosted.close()
            undeclare_all((token, master_alive, setup_sub, cmd_sub, join, reply, ready))
