"""The distributed master's book of steps (cosim/engine/distributed.py drives it): which steps are
commanded, which node answered which, which rows are complete; no Zenoh, no processes."""
from __future__ import annotations

import time
from typing import Sequence

from cosim.grid import StepGrid

GONE_GRACE_S = 1.0   # s to wait for a vanished node's last reply (its error) before blaming the token


class Steps:
    """The distributed master's book of steps: commanded, answered by which node, complete.

    A failing node replies with its error and exits. The run then ends, but first keeps the rows
    of every step before the failing one (the other nodes' replies may still be on their way);
    a vanished node's last reply may arrive after the drop of its token, and then wins."""

    def __init__(self, grid: StepGrid, width: int, nodes: Sequence[str]):
        self.grid, self.width, self.nodes = grid, width, tuple(nodes)
        self.rows: dict[int, list[float]] = {}
        self.pending: dict[int, set[str]] = {}
        self.expect = {name: 0 for name in nodes}   # each node answers its steps in order
        self.issued = self.done = 0                 # next step to command / to record
        self.failure: Exception | None = None
        self.fail_step, self.fail_by = grid.n_steps + 1, 0.0

    def may_issue(self, n_steps: int, window: int, top_up: bool = False) -> bool:
        """Whether step `issued` may be commanded; with `top_up`, whether it is time to: once
        half the window is used (a command then covers many steps), or the window is small."""
        ahead = window - window // 2 if top_up and window >= 4 else window
        return self.failure is None and self.issued <= n_steps and self.issued < self.done + ahead

    def issue(self) -> None:
        k = self.issued
        self.rows[k] = [k * self.grid.step] + [0.0] * (self.width - 1)
        self.pending[k] = set(self.nodes)
        self.issued += 1

    def fail(self, failure: Exception, step: int | None = None) -> None:
        """A node's error (at `step`) replaces a vanished-node failure; the first error stays."""
        if step is not None and (self.failure is None or self.fail_step > self.grid.n_steps):
            self.failure, self.fail_step = failure, step
        elif self.failure is None:
            self.failure = failure
        else:
            return
        self.fail_by = time.monotonic() + GONE_GRACE_S

    def raise_if_over(self, at_end: bool = False) -> None:
        if self.failure is not None and (at_end or self.done >= self.fail_step or time.monotonic() > self.fail_by):
            raise self.failure

    def fill(self, name: str, step: int, values: Sequence[float], slots: Sequence[int]) -> None:
        self.expect[name] += 1
        row = self.rows[step]
        for j, v in zip(slots, values):
            row[j + 1] = v
        self.pending[step].discard(name)

    def complete(self) -> list[tuple[int, list[float]]]:
        """(step, row) of the rows every node has answered, in order, oldest first."""
        out = []
        while self.done in self.pending and not self.pending[self.done]:
            del self.pending[self.done]
            out.append((self.done, self.rows.pop(self.done)))
            self.done += 1
        return out
