"""Zenoh session configuration: peer mode on explicit endpoints and nothing else.

A run must not talk to (or be disturbed by) anything it was not told about, so
scouting (multicast and gossip) is off and the default ``tcp/[::]:0`` listener
of a peer is replaced by exactly the endpoints given.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Sequence

import zenoh

LOOPBACK = "127.0.0.1"


def loopback_endpoint(port: int) -> str:
    """Zenoh endpoint ``tcp/127.0.0.1:<port>``."""
    return f"tcp/{LOOPBACK}:{port}"


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def peer_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A peer-mode config that listens on and connects to exactly the given endpoints."""
    return session_config("peer", listen, connect)


def session_config(mode: str, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> zenoh.Config:
    """A config of `mode` ("peer"; "client" for the nodes of a distributed run, so the master's
    peer session routes between them) on exactly the given endpoints."""
    cfg = zenoh.Config()
    settings = {
        "mode": mode,
        "listen/endpoints": list(listen),
        "connect/endpoints": list(connect),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        # Payloads are a few bytes: plain TCP, no shared-memory segments left in /dev/shm.
        "transport/shared_memory/enabled": False,
        "adminspace/enabled": False,
        # With the default (true) zenoh.open of a connecting peer now and then waited the
        # whole 500 ms scouting delay for "initial declarations" (measured, 1.10.2);
        # the hello/ack handshake in network.emulator gives that guarantee anyway.
        "open/return_conditions/declares": False,
    }
    for key, value in settings.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg
