"""Results written as the run goes, flushed often, so a failed run keeps what it computed.

results.csv: `time`, then one column per recorded signal `<instance>.<variable>`.
network.csv: one row per message and directed link.
Floats are written with repr(): the shortest text that reads back to the same double,
so two runs can be compared value for value.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence, TextIO

import numpy as np

NETWORK_HEADER = "send_time,src,dst,value,status,delivery_time\n"


class _FlushingWriter:
    def __init__(self, path: Path, header: str, flush_seconds: float):
        self._file: TextIO = open(path, "w", encoding="utf-8", newline="")
        self._file.write(header)
        self._flush_seconds = flush_seconds
        self._last_flush = time.monotonic()

    def write(self, line: str) -> None:
        self._file.write(line)
        now = time.monotonic()
        if now - self._last_flush > self._flush_seconds:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


class ResultsRecorder:
    """results.csv on disk plus the same rows in memory (for the summary)."""

    def __init__(self, path: Path, columns: Sequence[str], capacity: int, flush_seconds: float = 0.5):
        self.columns = ["time", *columns]
        self._writer = _FlushingWriter(path, ",".join(self.columns) + "\n", flush_seconds)
        self._rows = np.empty((max(capacity, 1), len(self.columns)))
        self.count = 0

    def append(self, row: Sequence[float]) -> None:
        if self.count == len(self._rows):  # more rows than planned: grow, never drop
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        self._rows[self.count] = row
        self.count += 1
        self._writer.write(",".join(map(repr, row)) + "\n")

    @property
    def rows(self) -> np.ndarray:
        return self._rows[: self.count]

    def close(self) -> None:
        self._writer.close()


class NetworkLog:
    """network.csv; counts messages for the summary."""

    def __init__(self, path: Path, step: float, flush_seconds: float = 0.5):
        self._writer = _FlushingWriter(path, NETWORK_HEADER, flush_seconds)
        self._step = step
        self.sent = 0
        self.delivered = 0
        self.dropped = 0

    def __call__(self, record) -> None:  # network.emulator.MessageRecord
        h = self._step
        self.sent += 1
        if record.delivered:
            self.delivered += 1
            status, when = "delivered", repr(record.deliver_step * h)
        else:
            self.dropped += 1
            status, when = "dropped", ""
        self._writer.write(f"{record.send_step * h!r},{record.src},{record.dst},{record.value!r},{status},{when}\n")

    def close(self) -> None:
        self._writer.close()
