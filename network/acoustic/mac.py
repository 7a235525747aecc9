"""Medium access: when each node transmits, in seconds of simulation time.

Both MACs are fixed in advance (they do not listen to the channel), so every transmission time
is a pure function of the MAC, the node and the seed: the emulator knows them before the data.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from network.rng import draw64, rng_key

from .modem import Modem
from .propagation import SOUND_SPEED

_ONE53 = float(1 << 53)


@dataclass(frozen=True)
class Tdma:
    """A TDMA frame of ``frame`` s; ``slots``: (owner, start s in the frame, length s); the owner
    starts one packet at each of its slots' starts, every frame. ``guard`` (s): the time a slot
    keeps free after the packet's airtime and the longest propagation (documents the frame;
    :meth:`round_robin` builds slots with it). Slots may not overlap and must fit the frame."""

    frame: float
    slots: tuple[tuple[str, float, float], ...]
    guard: float = 0.0

    def __post_init__(self) -> None:
        slots = tuple((str(o), float(s), float(n)) for o, s, n in self.slots)
        object.__setattr__(self, "slots", slots)
        if not self.frame > 0:
            raise ValueError(f"tdma frame must be > 0 s, got {self.frame}")
        if self.guard < 0:
            raise ValueError(f"tdma guard must be >= 0 s, got {self.guard}")
        end = 0.0
        for owner, start, length in sorted(slots, key=lambda s: s[1]):
            if length <= 0 or start < end - 1e-12 or start + length > self.frame + 1e-9:
                raise ValueError(f"tdma slot ({owner!r}, {start}, {length}): slots must have a length > 0, "
                                 f"not overlap and fit the {self.frame} s frame")
            end = start + length

    @classmethod
    def round_robin(cls, nodes: Sequence[str], modem: Modem, max_range: float, guard: float = 0.0,
                    sound_speed: float = SOUND_SPEED) -> Tdma:
        """One slot per node in order, each airtime + max_range / c + guard long: a packet ends
        at every receiver within max_range before the next slot starts, so no two overlap."""
        slot = modem.airtime + max_range / sound_speed + guard
        return cls(slot * len(nodes), tuple((n, i * slot, slot) for i, n in enumerate(nodes)), guard)

    def owners(self) -> frozenset[str]:
        return frozenset(o for o, _, _ in self.slots)

    def times(self, node: str, seed: int = 0) -> Iterator[float]:
        """Start times of ``node``'s transmissions, increasing."""
        starts = sorted(s for o, s, _ in self.slots if o == node)
        if not starts:
            return
        for n in itertools.count():
            base = n * self.frame
            for s in starts:
                yield base + s


@dataclass(frozen=True)
class Aloha:
    """Every node starts a packet at m * period + U_m * backoff_max (m = 0, 1, ...), U_m uniform
    in [0, 1) drawn per (seed, node, m): pure ALOHA with a random backoff."""

    period: float
    backoff_max: float = 0.0

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ValueError(f"aloha period must be > 0 s, got {self.period}")
        if not 0.0 <= self.backoff_max < self.period:
            raise ValueError(f"aloha backoff_max must be in [0, period), got {self.backoff_max}")

    def times(self, node: str, seed: int = 0) -> Iterator[float]:
        key = rng_key(seed, node, "aloha")
        for m in itertools.count():
            u = (draw64(key, m) >> 11) / _ONE53 if self.backoff_max else 0.0
            yield m * self.period + u * self.backoff_max


Mac = Tdma | Aloha
