"""Per-message loss (Bernoulli, Gilbert-Elliott) and delay jitter, seeded and counter based."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from .rng import _C1, _C2, _GOLDEN, _M64, draw64, mix64, threshold

@runtime_checkable
class LossModel(Protocol):
    """Random loss of the message sent at a step on one link (add new kinds by implementing this)."""

    def lost(self, step: int) -> bool: ...


def _probability_ok(name: str, p: float) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {p!r}")


@dataclass(frozen=True)
class BernoulliLoss:
    """Each message is lost with probability ``p``, independently (stream ``key``)."""

    p: float
    key: int = 0
    _t: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _probability_ok("p", self.p)
        object.__setattr__(self, "_t", threshold(self.p))

    def lost(self, step: int) -> bool:
        # draw64 inlined: this is the per-message hot path.
        z = (self.key + (step + 1) * _GOLDEN) & _M64
        z = ((z ^ (z >> 30)) * _C1) & _M64
        z = ((z ^ (z >> 27)) * _C2) & _M64
        return ((z ^ (z >> 31)) >> 11) < self._t


@dataclass(frozen=True)
class GilbertElliottLoss:
    """Two-state Markov channel, one transition per step; loss probability by state.

    The state at step 0 is drawn from the stationary distribution, then for
    k >= 1: good -> bad with ``p_good_to_bad``, bad -> good with ``p_bad_to_good``.
    The message sent at step k is lost with ``loss_bad`` or ``loss_good``. The
    chain is generated sequentially from step 0 and memoized, so any order of
    queries gives the same answers. Defined for steps >= 0.
    """

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    key: int = 0
    _states: bytearray = field(init=False, repr=False, compare=False)
    _k: tuple[int, int, int, int, int, int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            _probability_ok(name, getattr(self, name))
        object.__setattr__(self, "_states", bytearray())
        object.__setattr__(self, "_k", (
            mix64(self.key ^ 0x5354415445),  # "STATE"
            mix64(self.key ^ 0x4C4F5353),    # "LOSS"
            threshold(self.p_good_to_bad),
            threshold(self.p_bad_to_good),
            threshold(self.stationary_bad),
            threshold(self.loss_good),
            threshold(self.loss_bad),
        ))

    @property
    def stationary_bad(self) -> float:
        """Long-run share of steps in the bad state (0 if the chain never leaves good)."""
        total = self.p_good_to_bad + self.p_bad_to_good
        return self.p_good_to_bad / total if total > 0 else 0.0

    @property
    def stationary_loss(self) -> float:
        """Long-run loss rate: pi_bad * loss_bad + pi_good * loss_good."""
        pb = self.stationary_bad
        return pb * self.loss_bad + (1.0 - pb) * self.loss_good

    @property
    def mean_burst_steps(self) -> float:
        """Mean stay in the bad state, 1 / p_bad_to_good steps."""
        return math.inf if self.p_bad_to_good == 0 else 1.0 / self.p_bad_to_good

    def _extend(self, step: int) -> None:
        states = self._states
        k_state, _, t_gb, t_bg, t_init, _, _ = self._k
        n = len(states)
        if n == 0:
            states.append((draw64(k_state, 0) >> 11) < t_init)
            n = 1
        bad = states[-1]
        append = states.append
        for i in range(n, step + 1):
            u = draw64(k_state, i) >> 11
            bad = (u >= t_bg) if bad else (u < t_gb)
            append(bad)

    def bad(self, step: int) -> bool:
        """True if the channel is in the bad state at ``step``."""
        if step < 0:
            raise ValueError(f"the Gilbert-Elliott chain starts at step 0, asked for step {step}")
        if step >= len(self._states):
            self._extend(step)
        return self._states[step] == 1

    def lost(self, step: int) -> bool:
        k = self._k
        return (draw64(k[1], step) >> 11) < (k[6] if self.bad(step) else k[5])


@dataclass(frozen=True)
class Jitter:
    """Extra delay, uniform in whole steps ``[0, max_steps]`` per message (stream ``key``).

    ``reorder=False``: a message never overtakes an earlier one on its link.
    """

    max_steps: int
    reorder: bool = False
    key: int = 0

    def __post_init__(self) -> None:
        if self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {self.max_steps}")

    def at(self, step: int) -> int:
        """Jitter of the message sent at ``step``, in steps."""
        return ((draw64(self.key, step) >> 11) * (self.max_steps + 1)) >> 53

