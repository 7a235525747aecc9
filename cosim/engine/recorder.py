"""Results written as the run goes, in blocks, so memory stays bounded and a failed run keeps what
it computed.

results.csv: `time`, then one column per recorded signal `<instance>.<variable>`.
network.csv: one row per message and directed link.
Floats are written as repr() writes them: the shortest text that reads back to the same double,
so two runs can be compared value for value (and results.csv stays byte-identical however it is
produced).

The hot path (`ResultsRecorder.append`) only copies a row into a preallocated block; a block is
formatted at once when it is full or when `flush_seconds` have passed (cosim/engine/csvformat.py:
repr's text, four times faster than repr per float), handed to the observers (the streaming
summary) and, for Parquet, written as a row group.  `every` keeps rows k % every == 0 and the last
row on disk; observers always see every row.
"""
from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Callable, Sequence, TextIO

import numpy as np

from .csvformat import format_rows, joined, pa, pc, repr_texts

NETWORK_HEADER = "send_time,src,dst,value,status,delivery_time\n"
# With an acoustic channel (network/acoustic/): why a message was lost, and its physics.
CHANNEL_HEADER = "send_time,src,dst,value,status,delivery_time,cause,tx_time,distance,delay,airtime\n"
# With event-triggered senders (network/trigger.py): one more column, why the message was sent.
REASON_COLUMN = ",reason"
FORMATS = ("csv", "parquet")
BLOCK_VALUES = 1 << 17   # values per block (1 MiB): the unit of formatting and of a Parquet row group

Observer = Callable[[np.ndarray], None]   # gets each block of rows (every row, in order, read-only)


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

    def flush(self) -> None:
        self._file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


class _ParquetSink:
    """results.parquet: one float64 column per recorded signal, a row group per block."""

    def __init__(self, path: Path, columns: Sequence[str]):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self._pa = pa
        self._schema = pa.schema([(c, pa.float64()) for c in columns])
        self._writer = pq.ParquetWriter(path, self._schema)

    def write(self, rows: np.ndarray) -> None:
        if len(rows):
            arrays = [self._pa.array(rows[:, j]) for j in range(rows.shape[1])]
            self._writer.write_table(self._pa.Table.from_arrays(arrays, schema=self._schema))

    def close(self) -> None:
        self._writer.close()


class ResultsRecorder:
    """results.csv (and/or results.parquet beside it) written in blocks.

    `every`: keep rows k % every == 0 and the last row on disk.  `keep`: the columns also held in
    memory for `rows` (None: all, for short runs and tests; they grow with the run, so a long run
    passes () and streams what it needs through `observers`, which see every block).
    `capacity`: the number of rows expected (sizes the in-memory columns; more rows still fit).
    """

    def __init__(self, path: Path, columns: Sequence[str], capacity: int = 0, flush_seconds: float = 0.5, *,
                 every: int = 1, formats: Sequence[str] = ("csv",), keep: Sequence[str] | None = None,
                 observers: Sequence[Observer] = (), block_rows: int | None = None):
        if every < 1:
            raise ValueError(f"record every {every} rows: must be >= 1")
        unknown = set(formats) - set(FORMATS)
        if unknown or not formats:
            raise ValueError(f"results formats {list(formats)}: choose from {', '.join(FORMATS)}")
        self.columns = ["time", *columns]
        width = len(self.columns)
        self.every, self.count = every, 0
        self._flush_seconds, self._last_write = flush_seconds, time.monotonic()
        self._block = np.empty((block_rows or min(1024, max(16, BLOCK_VALUES // width)), width))
        self._filled = 0        # rows in the block
        self._written = 0       # of those, rows already on disk (a timed flush writes part of a block)
        self._last: np.ndarray | None = None
        self._observers = list(observers)
        path = Path(path)
        self._csv = _FlushingWriter(path, ",".join(self.columns) + "\n", flush_seconds) if "csv" in formats else None
        self._parquet = _ParquetSink(path.with_suffix(".parquet"), self.columns) if "parquet" in formats else None
        index = {c: i for i, c in enumerate(self.columns)}
        missing = [c for c in keep or () if c not in index]
        if missing:
            raise ValueError(f"keep: {', '.join(missing)} not among the recorded columns")
        self.kept_columns = list(self.columns) if keep is None else list(dict.fromkeys(keep))
        self._keep_idx = np.array([index[c] for c in self.kept_columns], dtype=int)
        self._kept = np.empty((max(capacity, 1) if self.kept_columns else 0, len(self._keep_idx)))
        self._kept_rows = 0
        self._closed = False

    def append(self, row: Sequence[float]) -> None:
        self._block[self._filled] = row
        self._filled += 1
        self.count += 1
        if self._filled == len(self._block):
            self._end_block()
        elif time.monotonic() - self._last_write > self._flush_seconds:
            self._write(self._filled)

    @property
    def rows(self) -> np.ndarray:
        """The kept columns (`kept_columns`) of every row so far."""
        if not len(self._keep_idx):
            return np.empty((self.count, 0))
        self._hand_over_partial()
        return self._kept[: self.count]

    @property
    def last_row(self) -> np.ndarray | None:
        if self._filled:
            return self._block[self._filled - 1].copy()
        return None if self._last is None else self._last.copy()

    @property
    def nbytes(self) -> int:
        """Bytes held for the rows: the block plus the kept columns."""
        return self._block.nbytes + self._kept.nbytes

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            last_index = self.count - 1
            last = self.last_row
            self._end_block()
            if last is not None and last_index % self.every:   # the last row, also when decimated
                self._emit(last[None, :])
        finally:
            if self._csv is not None:
                self._csv.close()
            if self._parquet is not None:
                self._parquet.close()

    # -- blocks -------------------------------------------------------------------------
    def _write(self, upto: int) -> None:
        """Rows [written, upto) of the block to CSV (decimated); Parquet waits for the block."""
        first = self.count - self._filled + self._written    # global index of the first one
        rows = self._block[self._written: upto]
        self._written = upto
        self._last_write = time.monotonic()
        if self._csv is not None and len(rows):
            picked = _decimated(rows, first, self.every)
            if len(picked):
                self._csv.write(format_rows(picked))

    def _end_block(self) -> None:
        """The block is done (full, or the run ended): written, observed, kept; then reused."""
        if not self._filled:
            return
        self._write(self._filled)
        block = self._block[: self._filled]
        first = self.count - self._filled
        if self._parquet is not None:
            self._parquet.write(_decimated(block, first, self.every))
        block.flags.writeable = False
        try:
            for observe in self._observers:
                observe(block)
        finally:
            block.flags.writeable = True
        self._keep(block, first)
        self._last = block[-1].copy()
        self._filled = self._written = 0

    def _emit(self, rows: np.ndarray) -> None:
        if self._csv is not None:
            self._csv.write(format_rows(rows))
        if self._parquet is not None:
            self._parquet.write(rows)

    def _keep(self, block: np.ndarray, first: int) -> None:
        skip = self._kept_rows - first        # rows `rows` already handed over mid-block
        if skip > 0:
            block, first = block[skip:], self._kept_rows
        if not len(block) or not len(self._keep_idx):
            return
        need = first + len(block)
        if need > len(self._kept):   # more rows than planned: grow, never drop
            grown = np.empty((max(need, 2 * len(self._kept)), self._kept.shape[1]))
            grown[: first] = self._kept[: first]
            self._kept = grown
        self._kept[first: need] = block[:, self._keep_idx]
        self._kept_rows = need

    def _hand_over_partial(self) -> None:
        """`rows` asked for mid-block: copy the block's rows so far into the kept columns."""
        if self._filled:
            self._keep(self._block[: self._filled], self.count - self._filled)


def _decimated(rows: np.ndarray, first: int, every: int) -> np.ndarray:
    """The rows whose global index k (first, first + 1, ...) has k % every == 0."""
    if every == 1:
        return rows
    start = (-first) % every
    return rows[start::every]


class NetworkLog:
    """network.csv; counts messages for the summary.

    With an acoustic channel: five more columns, cause, tx_time, distance, delay, airtime (s, s,
    m, s, s; empty when nan), after the schedule models' six, which keep their meaning, and the
    counts per cause in `causes`. `channel`: True / False, or None (default): from the first
    record (a channel's records carry their tx_time), the header written then (or at close).

    Records are held and written in blocks (`block` records, or every `flush_seconds`), each
    block formatted column by column (the text repr() gives, as results.csv): a record costs
    about a quarter of a line formatted on its own.  `observers` get each block after it is
    written (theory.delivered.DeliveredConnectivity).  `reasons`: a last column, why each message
    was sent ("trigger", "heartbeat", "request"; "" from a sender that sends every opportunity),
    for a run with event-triggered senders. `messages_by_sender` counts each sender's messages
    (once, not per link) by reason, and with a channel their airtime."""

    def __init__(self, path: Path, step: float, flush_seconds: float = 0.5, *, channel: bool | None = None,
                 block: int = 4096, observers: Sequence[Callable[[list], None]] = (), reasons: bool = False):
        self._path, self._flush_seconds = Path(path), flush_seconds
        self._writer: _FlushingWriter | None = None
        self._step = step
        self._channel = channel
        self._block = block
        self._observers = list(observers)   # each block of records, in send-step order
        self._held: list = []
        self._last_write = time.monotonic()
        self._sent = self._delivered = 0
        self._causes: Counter[str] = Counter()
        self._reasons = reasons
        self._messages: dict[str, set] = {}   # src -> its messages (send step, tx time): a channel's
        # The schedule models' records come in (send step, sender) order, a message's links together:
        # the last message counted is all the memory that counting them once needs.
        self._last_message: tuple[str, int] = ("", -1)
        self._check = 64   # held records at which to look at the clock next
        self._why: Counter[tuple[str, str]] = Counter()   # (src, reason) -> messages
        self._airtime: Counter[str] = Counter()   # src -> s on the air (an acoustic channel's)
        if channel is not None:
            self._open(channel)

    def _open(self, channel: bool) -> _FlushingWriter:
        self._channel = channel
        header = CHANNEL_HEADER if channel else NETWORK_HEADER
        if self._reasons:
            header = header[:-1] + REASON_COLUMN + "\n"
        self._writer = _FlushingWriter(self._path, header, self._flush_seconds)
        return self._writer

    def __call__(self, record) -> None:  # network.emulator.MessageRecord
        held = self._held
        held.append(record)
        if len(held) >= self._check:   # once in 64 records: a block full, or time to flush
            self._check += 64
            if len(held) >= self._block or time.monotonic() - self._last_write > self._flush_seconds:
                self._write_held()

    def extend(self, records: Sequence) -> None:
        """Records in order, many at once (what the emulator hands over per step)."""
        held = self._held
        held.extend(records)
        if len(held) >= self._check:
            self._check = len(held) + 64
            if len(held) >= self._block or time.monotonic() - self._last_write > self._flush_seconds:
                self._write_held()

    @property
    def sent(self) -> int:
        self._write_held()
        return self._sent

    @property
    def delivered(self) -> int:
        self._write_held()
        return self._delivered

    @property
    def dropped(self) -> int:
        return self.sent - self._delivered

    @property
    def causes(self) -> dict[str, int]:
        """Messages per cause (an acoustic channel's; "" = delivered)."""
        self._write_held()
        return dict(self._causes)

    @property
    def messages_by_sender(self) -> dict[str, dict[str, int]]:
        """{src: {reason: messages}}, a message counted once, not per link ("every-opportunity":
        a sender without a trigger)."""
        self._write_held()
        out: dict[str, dict[str, int]] = {}
        for (src, reason), n in sorted(self._why.items()):
            out.setdefault(src, {})[reason or "every-opportunity"] = n
        return out

    @property
    def airtime_by_sender(self) -> dict[str, float]:
        """{src: s its messages spent on the air} (an acoustic channel's; empty otherwise)."""
        self._write_held()
        return dict(sorted(self._airtime.items()))

    def _write_held(self) -> None:
        held, self._held = self._held, []
        self._check = 64
        self._last_write = time.monotonic()
        if not held:
            return
        writer = self._writer or self._open(held[0].tx_time == held[0].tx_time)   # not nan: a channel's
        self._sent += len(held)
        self._delivered += sum(r.delivered for r in held)
        if self._channel:
            self._causes.update(r.cause for r in held)
        why = self._why
        if self._channel:
            messages, airtime = self._messages, self._airtime
            for r in held:   # one message reaches every out-link: count it once
                sent = messages.get(r.src)
                if sent is None:
                    sent = messages[r.src] = set()
                key = (r.send_step, r.tx_time)
                if key not in sent:
                    sent.add(key)
                    why[(r.src, r.reason)] += 1
                    airtime[r.src] += r.airtime
        else:
            last_src, last_step = self._last_message
            for r in held:   # a message's links are consecutive records: count it once
                if r.send_step != last_step or r.src != last_src:
                    last_src, last_step = r.src, r.send_step
                    why[(last_src, r.reason)] += 1
            self._last_message = (last_src, last_step)
        writer.write(network_lines(held, self._step, bool(self._channel), self._reasons))
        writer.flush()
        for observe in self._observers:
            observe(held)

    def close(self) -> None:
        try:
            self._write_held()
        finally:
            writer = self._writer or self._open(bool(self._channel))
            writer.close()


def network_lines(records: Sequence, h: float, channel: bool, reasons: bool = False) -> str:
    """network.csv's lines of `records` (MessageRecords), as network_line writes each one."""
    if not channel:
        return _schedule_lines(records, h, reasons)
    if pa is None or len(records) < 16:
        return "".join(network_line(r, h, channel, reasons) for r in records)
    send_step, src, dst, value, delivered, deliver_step, cause, *physics, reason = zip(*records)
    ok = pa.array(delivered, pa.bool_())
    when = np.array(deliver_step, dtype=float) * h      # None (dropped) -> nan, written ""
    columns = [repr_texts(np.array(send_step, dtype=float) * h), pa.array(src, pa.string()),
               pa.array(dst, pa.string()), repr_texts(np.array(value, dtype=float)),
               pc.if_else(ok, "delivered", "dropped"), _texts_or_empty(when)]
    if channel:
        columns += [pa.array(cause, pa.string()), *(_texts_or_empty(np.array(x, dtype=float)) for x in physics)]
    if reasons:
        columns.append(pa.array(reason, pa.string()))
    return joined(pc.binary_join_element_wise(pc.binary_join_element_wise(*columns, ","), "", "\n"))


def _schedule_lines(records: Sequence, h: float, reasons: bool) -> str:
    """network_line's text for a schedule model's records, each distinct time and value formatted
    once: a block's records share their steps, and a message's records (its links, consecutive)
    share one value object.  Caching by identity is exact (repr(-0.0) differs from repr(0.0), so
    equal values are not enough); about 0.4 us a record against 2 us column by column."""
    times: dict[int, str] = {}
    lines = []
    last_value, value_text = None, ""
    for r in records:
        send_step, value = r.send_step, r.value
        when = times.get(send_step)
        if when is None:
            when = times[send_step] = repr(send_step * h)
        if value is not last_value:
            last_value, value_text = value, repr(value)
        if r.delivered:
            due = times.get(r.deliver_step)
            if due is None:
                due = times[r.deliver_step] = repr(r.deliver_step * h)
            line = f"{when},{r.src},{r.dst},{value_text},delivered,{due}"
        else:
            line = f"{when},{r.src},{r.dst},{value_text},dropped,"
        lines.append(f"{line},{r.reason}\n" if reasons else line + "\n")
    return "".join(lines)


def network_line(record, h: float, channel: bool, reasons: bool = False) -> str:
    """The definition of a network.csv line: repr of the times and the value."""
    if record.delivered:
        status, when = "delivered", repr(record.deliver_step * h)
    else:
        status, when = "dropped", ""
    line = f"{record.send_step * h!r},{record.src},{record.dst},{record.value!r},{status},{when}"
    if channel:
        extra = ",".join("" if x != x else repr(x) for x in
                         (record.tx_time, record.distance, record.delay, record.airtime))
        line = f"{line},{record.cause},{extra}"
    if reasons:
        line = f"{line},{record.reason}"
    return line + "\n"


def _texts_or_empty(values: np.ndarray):
    """repr texts, "" where nan."""
    missing = np.isnan(values)
    if not missing.any():
        return repr_texts(values)
    return pc.if_else(pa.array(missing), "", repr_texts(np.where(missing, 0.0, values)))
