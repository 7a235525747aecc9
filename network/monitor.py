"""Watch a run's network traffic live: a plain Zenoh subscriber on cpf/<run_id>/net/**.

Any Zenoh client can do the same; this one decodes the payloads (network/wire.py
documents the key space: the emulator's rx batches to each station carry the deliveries
and the watermark) and prints per-link counts, or every message with `raw`. Node names
come from the emulator's roster (a queryable); without an answer they are shown as ``#i``.
It stops by itself when the run ends (no traffic for `idle` seconds) or after `duration`.
"""
from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, TextIO

import zenoh

from .auth import TAG_BYTES
from .wire import key_roster, rx_entries
from .zenoh_config import peer_config


@dataclass
class Traffic:
    delivered: Counter = field(default_factory=Counter)   # (src, dst) -> messages
    last_value: dict = field(default_factory=dict)        # (src, dst) -> (send_step, value)
    watermark: int = -1

    @property
    def total(self) -> int:
        return sum(self.delivered.values())


def roster(session: zenoh.Session, run_id: str, timeout: float = 2.0) -> list[str] | None:
    """The run's node names in plan order, from the emulator's roster queryable (None: no answer)."""
    for reply in session.get(key_roster(run_id), timeout=timeout):
        if reply.ok is not None:
            try:
                nodes = json.loads(reply.ok.payload.to_bytes())["nodes"]
            except (ValueError, KeyError, TypeError):
                continue
            if isinstance(nodes, list) and all(isinstance(n, str) for n in nodes):
                return nodes
    return None


def watch(endpoint: str, run_id: str, *, idle: float = 5.0, duration: float | None = None,
          every: float = 1.0, out: TextIO | None = None, raw: bool = False,
          connect_timeout: float = 10.0) -> Traffic:
    """Subscribe to the run at `endpoint` and report; returns what was seen."""
    traffic = Traffic()
    prefix = f"cpf/{run_id}/net/"
    write: Callable[[str], None] = (lambda text: (out.write(text + "\n"), out.flush())) if out else (lambda text: None)
    with zenoh.open(peer_config(connect=[endpoint])) as session:
        sub = session.declare_subscriber(prefix + "**", zenoh.handlers.FifoChannel(65536))
        nodes = roster(session, run_id, timeout=min(connect_timeout, 2.0))
        name = (lambda i: nodes[i] if i < len(nodes) else f"#{i}") if nodes else (lambda i: f"#{i}")
        try:
            start = last_seen = last_report = time.monotonic()
            while True:
                sample = sub.try_recv()
                now = time.monotonic()
                if sample is None:
                    if traffic.total == 0 and traffic.watermark < 0 and now - start > connect_timeout:
                        raise TimeoutError(f"no traffic from run {run_id!r} at {endpoint} within {connect_timeout} s")
                    if traffic.total and now - last_seen > idle:
                        break
                    if duration is not None and now - start > duration:
                        break
                    time.sleep(0.002)
                else:
                    last_seen = now
                    key = str(sample.key_expr)[len(prefix):]
                    parts = key.split("/")
                    data = sample.payload.to_bytes()
                    if parts[0] == "rx" and len(parts) == 2 and len(data) >= TAG_BYTES:
                        try:   # the run's tag follows; a monitor without the key cannot check it
                            watermark, entries = rx_entries(data[:-TAG_BYTES])
                        except ValueError:
                            continue
                        traffic.watermark = max(traffic.watermark, watermark)
                        for dst, src, send, deliver, value in entries:
                            link = (name(src), name(dst))
                            traffic.delivered[link] += 1
                            traffic.last_value[link] = (send, value)
                            if raw:
                                write(f"{link[0]} -> {link[1]}  sent step {send}  due step {deliver}  gamma {value!r}")
                if not raw and now - last_report >= every and traffic.total:
                    last_report = now
                    links = "  ".join(f"{s}->{d} {n}" for (s, d), n in sorted(traffic.delivered.items()))
                    write(f"watermark step {traffic.watermark}  delivered {traffic.total}  {links}")
        finally:
            sub.undeclare()
    write(f"done: {traffic.total} messages delivered, last watermark step {traffic.watermark}")
    return traffic
