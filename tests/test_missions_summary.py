"""summary.json's mission numbers from a synthesized table (fast: no FMU)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.summary import SeriesStats

COLUMNS = ["time", "a.gamma", "a.cross_track", "a.x", "a.y", "a.x_nav", "a.y_nav", "b.gamma", "b.cross_track"]


def _rows() -> np.ndarray:
    t = np.arange(0.0, 100.0, 0.5)
    a_ct = 5.0 * np.exp(-t / 5.0) + 0.1 * np.sin(t)        # after t = 50: |ct| <= 0.1 + 5 e^-10
    b_ct = -0.2 + 0 * t
    return np.column_stack([t, t, a_ct, t, 0 * t, t + 3.0, 4.0 + 0 * t, t - 0.6, b_ct])


def test_mission_numbers_after_the_transient():
    rows = _rows()
    stats = SeriesStats(COLUMNS, ["a", "b"], transient=50.0)
    for block in np.array_split(rows, 7):   # streamed in blocks, as the recorder hands them over
        stats.update(block)
    m = stats.mission.to_json()
    after = rows[:, 0] >= 50.0
    assert m["max_cross_track_after_transient"]["a"] == pytest.approx(np.abs(rows[after, 2]).max())
    assert m["max_cross_track_after_transient"]["b"] == pytest.approx(0.2)
    assert m["max_along_spread_after_transient"] == pytest.approx(0.6)
    # each vehicle 0.3 m of gamma from the mean; b also 0.2 m off its path
    assert m["max_formation_error_after_transient"] == pytest.approx(math.hypot(0.3, 0.2))
    assert m["navigation_error_rms"] == {"a": pytest.approx(5.0)}   # (3, 4) m off all along
    assert list(m["navigation_error_rms"]) == ["a"]


def test_no_mission_numbers_without_mission_columns():
    stats = SeriesStats(["time", "a.gamma", "b.gamma"], ["a", "b"], 50.0)
    stats.update(_rows()[:, [0, 1, 7]])
    assert stats.mission.to_json() == {} and stats.decay_rates()
