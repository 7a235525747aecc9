"""A foreign Zenoh session on a running run's endpoint: it forges samples on the run's key
space (without a tag, or with a random one) and replays every genuine sample it sees (tag
and all).  Used by tests/test_strangers.py
and tests/test_network_zenoh.py."""
from __future__ import annotations

import json
import os
import struct
import threading
import time
from pathlib import Path

import zenoh

from network.zenoh_config import session_config

# The wire of network/wire.py, written out here as a stranger would: a tx batch of three nodes
# that send every opportunity (code 255), an rx batch (watermark, then dst, src, send, deliver,
# value entries), a node command (run through step k) and reply (first step, status, rows).
TX_BATCH, RX_HEAD, RX_ENTRY = (struct.Struct(f) for f in ("<qBBBddd", "<q", "<HHqqd"))
CMD, REPLY_HEAD = struct.Struct("<q"), struct.Struct("<qqq")
FORGED_GAMMA = 1.0e6
# The stations a run may have: the in-process run's one, a distributed run's node, a port's own.
STATIONS = ("local", "node1", "auv2")


def forged_samples(run_id: str, k: int, node: str = "node1") -> list[tuple[str, bytes]]:
    """(key, payload) of one round of forgeries at step k: gamma for the coordination laws (a
    batch toward the emulator and one toward each station, with a watermark far ahead),
    handshakes, commands, replies, a set-up."""
    base = f"cpf/{run_id}"
    fake_tag = os.urandom(16)
    tx = TX_BATCH.pack(k, 255, 255, 255, FORGED_GAMMA, FORGED_GAMMA, FORGED_GAMMA)
    rx = RX_HEAD.pack(10**9) + RX_ENTRY.pack(1, 0, k, k, FORGED_GAMMA)
    forged = [(f"{base}/net/tx/intruder", tx)]
    for station in STATIONS:
        forged += [
            (f"{base}/net/tx/{station}", tx),
            (f"{base}/net/tx/{station}", TX_BATCH.pack(k + 1, *tx[8:11], FORGED_GAMMA, 0.0, 0.0) + fake_tag),
            (f"{base}/net/rx/{station}", rx + fake_tag),
            (f"{base}/net/hello/{station}", b""),
            (f"{base}/net/ack/{station}", fake_tag),
        ]
    return forged + [
        (f"{base}/node/{node}/cmd", CMD.pack(k + 5) + fake_tag),
        (f"{base}/node/{node}/reply", REPLY_HEAD.pack(k, 1, 0) + b"forged failure"),
        (f"{base}/node/{node}/ready", b"forged set-up failure"),
        (f"{base}/node/{node}/setup", json.dumps({"join": {"public": os.urandom(256).hex(),
                                                           "key": os.urandom(32).hex()}}).encode() + fake_tag),
        (f"{base}/sig/auv3_vehicle/state", CMD.pack(k) + struct.pack("<d", FORGED_GAMMA) + fake_tag),
    ]


class Stranger:
    """Forges and replays on `cpf/<run_id>/**` from its own session until stop()."""

    def __init__(self, endpoint: str, run_id: str, mode: str = "peer", replay: bool = True,
                 period: float = 0.002):
        self.run_id, self.period, self.replay = run_id, period, replay
        self.session = zenoh.open(session_config(mode, connect=[endpoint]))
        self.sub = self.session.declare_subscriber(f"cpf/{run_id}/**", zenoh.handlers.FifoChannel(1 << 16))
        self.forged = 0
        self.replayed = 0
        self._seen: set[tuple[str, bytes]] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> Stranger:
        self._thread.start()
        return self

    def put(self, key: str, payload: bytes) -> None:
        self._seen.add((key, payload))   # our own samples come back: never replay them
        self.session.put(key, payload)

    def replay_seen(self) -> None:
        """Republish, once, every sample seen so far that we did not send."""
        while (sample := self.sub.try_recv()) is not None:
            item = (str(sample.key_expr), sample.payload.to_bytes())
            if item not in self._seen:
                self.put(*item)
                self.replayed += 1

    def _loop(self) -> None:
        k = 0
        while not self._stop.is_set():
            for item in forged_samples(self.run_id, k):
                self.put(*item)
                self.forged += 1
            if self.replay:
                self.replay_seen()
            k += 1
            time.sleep(self.period)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        self.sub.undeclare()
        self.session.close()


def wait_for_run(out: Path, timeout: float = 300.0) -> dict:
    """run.json of a run being started, once it names its Zenoh endpoint."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            meta = json.loads((out / "run.json").read_text())
            if "zenoh_endpoint" in meta:
                return meta
        except (OSError, ValueError):
            pass
        time.sleep(0.01)
    raise TimeoutError(f"no run.json with an endpoint in {out}")
