"""The whole emulated network in one process: the emulator and the stations of the plan's nodes.

The run's key (network/auth.py) is made here and shared with the stations directly; one
:class:`Intrusions` counter holds what the emulator and every station refused.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from contextlib import ExitStack
from types import TracebackType

import zenoh

from network.auth import Intrusions, RunKey
from network.emulator import Emulator
from network.schedule import NetworkPlan
from network.station import Port, Station, connect_all
from network.trigger import gate_for
from network.wire import MessageRecord
from network.zenoh_config import free_tcp_port, loopback_endpoint, peer_config


SESSION_LAYOUTS = ("shared", "per-port")
LOCAL_STATION = "local"   # the one station of the shared layout


class InProcessNetwork:
    """Emulator and one port per plan node in this process.

    The emulator's session listens on ``tcp/127.0.0.1:<free port>`` (attribute
    ``endpoint``), so any Zenoh peer (``cpf monitor``, a test in another process)
    can join the run's key space. ``sessions`` says where the ports are:

    - ``"shared"`` (default): one station (``local``) hosting every port, on the emulator's
      session. Zenoh routes a put to the session's own subscribers synchronously, so a step
      costs two samples, no loopback round trip and no wake-up of Zenoh's I/O threads;
      remote subscribers still get every sample over TCP.
    - ``"per-port"``: a station per port, each on a session of its own that connects to the
      emulator's: every message crosses TCP loopback twice, as between hosts.

    Both give the same deliveries and the same records (nothing here depends on
    timing). ``triggered``: the nodes whose law says when to send (network/trigger.py); their
    requests come with each :meth:`exchange`, and ``sent`` says which of them sent at the last. Samples not signed with the run's key (a stranger on the endpoint) are
    dropped and counted in ``intrusions``. Use as a context manager; everything is
    undeclared and closed on exit, also after errors.
    """

    def __init__(
        self,
        run_id: str,
        plan: NetworkPlan,
        on_record: Callable[[MessageRecord], None],
        freshness_steps: int | None = None,
        timeout: float = 10.0,
        sessions: str = "shared",
        triggered: frozenset[str] = frozenset(),
    ) -> None:
        if sessions not in SESSION_LAYOUTS:
            raise ValueError(f"sessions must be one of {SESSION_LAYOUTS}, got {sessions!r}")
        self.run_id = run_id
        self.sessions = sessions
        self.plan = plan
        self.timeout = timeout
        self.freshness_steps = plan.freshness_steps if freshness_steps is None else freshness_steps
        self.ports: dict[str, Port] = {}
        unknown = sorted(set(triggered) - set(plan.nodes))
        if unknown:
            raise ValueError(f"triggered nodes {unknown} are not nodes of the plan {plan.nodes}")
        self.triggered = frozenset(triggered)
        self.sent: dict[str, bool] = dict.fromkeys(sorted(self.triggered), False)
        self.key = RunKey.fresh()
        self.intrusions = Intrusions()
        self._stack = ExitStack()
        try:
            self.session, self.endpoint = self._open_listener()
            for name in plan.nodes:
                self.ports[name] = Port(name, plan.in_sources(name), plan.send_schedule(name),
                                        gate_for(plan, name) if name in self.triggered else None,
                                        self.freshness_steps)
            hosted = ({LOCAL_STATION: list(plan.nodes)} if sessions == "shared"
                      else {name: [name] for name in plan.nodes})
            self.emulator = Emulator(self.session, run_id, plan, hosted, on_record, key=self.key,
                                     intrusions=self.intrusions)
            self._stack.callback(self.emulator.close)
            self.stations: dict[str, Station] = {}
            for name, nodes in hosted.items():
                session = self.session
                if sessions == "per-port":
                    session = zenoh.open(peer_config(connect=[self.endpoint]))
                    self._stack.callback(session.close)
                station = Station(session, run_id, name, [self.ports[n] for n in nodes], plan.nodes,
                                  key=self.key, intrusions=self.intrusions)
                self._stack.callback(station.close)
                self.stations[name] = station
            self._names = frozenset(self.ports)
            self._stations = tuple(self.stations.values())
            connect_all(self.emulator, self._stations, timeout)
        except BaseException:
            self._stack.close()
            raise

    def _open_listener(self) -> tuple[zenoh.Session, str]:
        # free_tcp_port() can race with another process: retry on a fresh port.
        for attempt in range(3):
            endpoint = loopback_endpoint(free_tcp_port())
            try:
                session = zenoh.open(peer_config(listen=[endpoint]))
            except zenoh.ZError:
                if attempt == 2:
                    raise
                continue
            self._stack.callback(session.close)
            return session, endpoint
        raise AssertionError("unreachable")

    def exchange(self, step: int, values: Mapping[str, float],
                 positions: Mapping[str, tuple[float, float, float]] | None = None,
                 requests: Mapping[str, int] | None = None,
                 ) -> dict[str, dict[str, tuple[float, int]]]:
        """Send the value of ``step`` of every port that sends at ``step``, relay, and return
        ``{dst: {src: (value, send_step)}}``.

        ``values`` holds every port's value at every step (the caller need not know
        send schedules); a port whose schedule skips ``step`` does not send it.
        ``positions``: every port's (x, y, z) (NED m) at ``step``, for an acoustic channel.
        ``requests``: every triggered node's transmit code at ``step`` (0: no request).
        """
        if values.keys() != self._names:
            # Checked before sending: a partial step would desynchronise the senders.
            missing = sorted(set(self.ports) - set(values))
            extra = sorted(set(values) - set(self.ports))
            raise ValueError(f"exchange at step {step}: missing values for {missing}, unknown ports {extra}")
        if self.triggered and (requests is None or requests.keys() != self.triggered):
            raise ValueError(f"exchange at step {step}: a request is needed from every triggered node "
                             f"{sorted(self.triggered)}, got {sorted(requests or ())}")
        for station in self._stations:
            station.send(step, values, positions, requests)
        if self.triggered:
            for station in self._stations:
                self.sent.update(station.sent)
        timeout = self.timeout
        self.emulator.pump(until_step=step, timeout=timeout)
        if len(self._stations) == 1:
            return self._stations[0].receive(step, timeout)
        delivered: dict[str, dict[str, tuple[float, int]]] = {}
        for station in self._stations:
            delivered.update(station.receive(step, timeout))
        return delivered

    @property
    def published(self) -> int:
        """Messages the ports sent so far (one per node and send step, not per link)."""
        return sum(s.published for s in self.stations.values())

    def drain(self, last_step: int, timeout: float | None = None) -> None:
        """Process every message sent up to ``last_step``, so the log holds each of them
        (with a delay of d steps the receivers never needed the last d steps' messages)."""
        if last_step >= 0:
            self.emulator.pump(until_step=last_step + self.plan.min_delay_steps,
                               timeout=self.timeout if timeout is None else timeout)

    def close(self) -> None:
        """Undeclare everything and close every session (idempotent)."""
        self._stack.close()

    def __enter__(self) -> InProcessNetwork:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
