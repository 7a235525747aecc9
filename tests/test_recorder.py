"""The streaming recorder: repr's text block by block, decimation, Parquet, bounded memory, and the
streaming summary against the whole-table fit."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.engine.csvformat import format_rows, format_rows_repr
from cosim.engine.recorder import ResultsRecorder
from cosim.summary import SeriesStats, decay_rate

RNG = np.random.default_rng(20240611)


def _samples() -> list[np.ndarray]:
    bits = RNG.integers(0, 2**64, size=100_000, dtype=np.uint64).view(np.float64)
    magnitudes = (RNG.random(200_000) - 0.5) * 10.0 ** RNG.integers(-14, 18, 200_000)
    edges = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-4, -1e-4, np.nextafter(1e-4, 0), 1e9, -1e9,
                      np.nextafter(1e9, 0), 999999999.0, 1e16, 1e-5, 5e-324, 2.2250738585072014e-308,
                      1.7976931348623157e308, 0.1, 0.5, 1.0, -1.0, 0.30000000000000004, 1 / 3, 2.0 ** 52])
    return [bits, magnitudes, np.round(magnitudes), magnitudes * 1e-6, np.arange(0, 1200.05, 0.1),
            np.tile(edges, 5)]


@pytest.mark.parametrize("i", range(6))
def test_block_text_is_repr_of_every_float(i):
    values = _samples()[i]
    rows = values[: len(values) // 10 * 10].reshape(-1, 10)
    assert format_rows(rows) == format_rows_repr(rows)


def _rows(n: int, width: int = 6) -> np.ndarray:
    rows = RNG.normal(size=(n, width)) * 10.0 ** RNG.integers(-6, 6, size=(n, width))
    rows[:, 0] = np.arange(n) * 0.1
    rows[::17, 2] = 0.0            # integral values and tiny ones, as real runs have
    return rows


def _record(tmp_path, rows, flush_seconds=0.5, **kwargs) -> ResultsRecorder:
    names = [f"v{j}.x" for j in range(1, rows.shape[1])]
    recorder = ResultsRecorder(tmp_path / "results.csv", names, flush_seconds=flush_seconds, **kwargs)
    for row in rows.tolist():
        recorder.append(row)
    recorder.close()
    return recorder


@pytest.mark.parametrize("flush_seconds", [0.5, 0.0])   # 0: a timed flush after every row
def test_csv_is_the_row_by_row_repr_text(tmp_path, flush_seconds):
    rows = _rows(2500)
    recorder = _record(tmp_path, rows, flush_seconds, block_rows=1000)
    expected = ",".join(recorder.columns) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist())
    assert (tmp_path / "results.csv").read_text() == expected
    assert np.array_equal(recorder.rows, rows) and recorder.count == 2500


@pytest.mark.parametrize("n, every", [(2500, 7), (2500, 1), (2501, 10), (1, 5), (11, 5)])
def test_decimation_keeps_every_nth_row_and_the_last(tmp_path, n, every):
    rows = _rows(n)
    _record(tmp_path, rows, 0.0, every=every, block_rows=300)
    kept = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    expected = sorted({*range(0, n, every), n - 1})
    assert np.array_equal(kept, rows[expected])


def test_parquet_round_trip_equals_the_csv(tmp_path):
    rows = _rows(3000)
    recorder = _record(tmp_path, rows, every=4, formats=("csv", "parquet"), block_rows=512)
    table = pq.read_table(tmp_path / "results.parquet")
    assert table.column_names == recorder.columns
    from_parquet = np.column_stack([table.column(c).to_numpy() for c in table.column_names])
    from_csv = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    assert from_parquet.shape == (751, 6) and np.array_equal(from_parquet, from_csv)
    assert np.array_equal(from_parquet, rows[[*range(0, 3000, 4), 2999]])   # 2999 % 4 == 3: the last is extra


def test_parquet_only_writes_no_csv(tmp_path):
    _record(tmp_path, _rows(10), formats=("parquet",))
    assert not (tmp_path / "results.csv").exists() and pq.read_table(tmp_path / "results.parquet").num_rows == 10


def _peak_while_recording(tmp_path, n: int, width: int = 300) -> tuple[int, int]:
    row = RNG.random(width).tolist()
    recorder = ResultsRecorder(tmp_path / f"r{n}.csv", [f"c{j}" for j in range(width - 1)], keep=(),
                               observers=[SeriesStats(["time", *(f"a{j}.gamma" for j in range(width - 1))],
                                                      [f"a{j}" for j in range(width - 1)], 0.0).update])
    tracemalloc.start()
    for _ in range(n):
        recorder.append(row)
    recorder.close()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak, recorder.nbytes


def test_memory_does_not_grow_with_the_rows(tmp_path):
    """10x the rows, the same memory: a block, its text and the summary's chunk of 1024 rows (the
    table of 20000 rows of 300 columns alone would be 48 MB)."""
    small, small_bytes = _peak_while_recording(tmp_path, 2000)
    large, large_bytes = _peak_while_recording(tmp_path, 20000)
    assert small_bytes == large_bytes
    assert large < 1.2 * small + 200_000 and large < 30e6


def test_keep_all_columns_grows_as_before(tmp_path):
    recorder = _record(tmp_path, _rows(5000), block_rows=100)
    assert recorder.nbytes > 5000 * 6 * 8


def _decaying(n: int = 5000, vehicles: int = 4) -> tuple[list[str], np.ndarray, list[str]]:
    t = np.arange(n) * 0.1
    names = [f"auv{i}" for i in range(vehicles)]
    gammas = [0.5 * t + (i + 1) * np.exp(-0.03 * (i + 1) * t) * (1 + 0.01 * np.sin(t)) for i in range(vehicles)]
    gammas[2] = gammas[0] + 1e-12 * np.ones_like(t)   # below the floor: no fit (None)
    e = [np.abs(np.sin(0.01 * t + i)) for i in range(vehicles)]
    columns = ["time", *(f"{v}.gamma" for v in names), *(f"{v}.e_norm" for v in names)]
    return columns, np.column_stack([t, *gammas, *e]), names


def test_streaming_fit_equals_the_whole_table_fit_and_ignores_block_boundaries():
    columns, rows, names = _decaying()
    whole = SeriesStats(columns, names, transient=50.0)
    whole.update(rows)
    pieces = SeriesStats(columns, names, transient=50.0)
    cuts = np.sort(RNG.choice(np.arange(1, len(rows)), 40, replace=False))
    for part in np.split(rows, cuts):
        pieces.update(part)
    rates = whole.decay_rates()
    assert rates == pieces.decay_rates()          # bit for bit, however the rows came
    t = rows[:, 0]
    for b in (1, 3):
        expected = decay_rate(t, rows[:, 1] - rows[:, 1 + b], 50.0)
        assert rates[f"auv0-auv{b}"] == pytest.approx(expected, rel=1e-10)
    assert rates["auv0-auv2"] is None
    after = t >= 50.0
    assert np.array_equal(whole.pf_max, rows[after][:, 5:].max(axis=0))


def _messages(n: int, channel: bool) -> list:
    from network.wire import MessageRecord
    values = _samples()[0][:n]          # every bit pattern: nan, inf, subnormals, huge, tiny
    out = []
    for i in range(n):
        delivered = bool(RNG.random() < 0.6)
        physics = (float(RNG.random() * 10.0 ** RNG.integers(-5, 4)), RNG.random() * 3000.0, float("nan"), 0.192) \
            if channel else ()
        if channel and i % 7 == 0:
            physics = (float("nan"),) * 4
        out.append(MessageRecord(int(RNG.integers(0, 10**7)), f"auv{i % 5}", f"n-{i % 3}", float(values[i]),
                                 delivered, int(RNG.integers(0, 10**7)) if delivered else None,
                                 "" if delivered or not channel else "collision", *physics))
    return out


@pytest.mark.parametrize("channel", [False, True])
@pytest.mark.parametrize("n, block", [(5000, 4096), (10, 4096), (300, 64), (0, 16)])
def test_network_log_blocks_are_the_line_by_line_text(tmp_path, channel, n, block):
    from cosim.engine.recorder import CHANNEL_HEADER, NETWORK_HEADER, NetworkLog, network_line
    records = _messages(n, channel)
    log = NetworkLog(tmp_path / "network.csv", 0.1, channel=channel, block=block)
    for r in records:
        log(r)
    assert log.sent == n and log.delivered == sum(r.delivered for r in records)   # mid-run: held ones too
    log.close()
    expected = (CHANNEL_HEADER if channel else NETWORK_HEADER) + "".join(network_line(r, 0.1, channel) for r in records)
    assert (tmp_path / "network.csv").read_text() == expected
    assert log.dropped == n - log.delivered
    if channel:
        assert log.causes == ({"": log.delivered, "collision": log.dropped} if n else {})
