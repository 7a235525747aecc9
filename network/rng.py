"""Counter-based random numbers (splitmix64), identical on every platform and process.

Every draw of the network is ``splitmix64`` of a per-link stream key (from the plan's seed and a
stable hash of the link's names, never Python's ``hash()``) and the step, so a decision is a pure
function of (seed, src, dst, send_step), whatever order steps are asked in.
"""

from __future__ import annotations

import hashlib


_M64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_C1 = 0xBF58476D1CE4E5B9
_C2 = 0x94D049BB133111EB
_ONE53 = 1 << 53


def mix64(z: int) -> int:
    """The splitmix64 output function (a bijection of 64-bit integers)."""
    z &= _M64
    z = ((z ^ (z >> 30)) * _C1) & _M64
    z = ((z ^ (z >> 27)) * _C2) & _M64
    return z ^ (z >> 31)


def draw64(key: int, index: int) -> int:
    """The ``index``-th output of the splitmix64 stream ``key``: 64 uniform bits."""
    return mix64(key + (index + 1) * _GOLDEN)


def stable_hash(*parts: str) -> int:
    """64-bit hash of strings, the same in every process (unlike ``hash()``)."""
    data = "\x00".join(parts).encode("utf-8")
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")


def rng_key(seed: int, *names: str) -> int:
    """Key of the random stream ``names`` (e.g. src, dst, "loss") under ``seed``."""
    return mix64(mix64(seed) ^ stable_hash(*names))


def threshold(p: float) -> int:
    """``(draw64 >> 11) < threshold(p)`` has probability ``p`` (to 2**-53)."""
    return round(p * _ONE53)
