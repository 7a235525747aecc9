"""Who may speak in a run: a per-run secret, the tag every sample carries, what is refused.

Zenoh does not say who published a sample: ``Sample.source_info`` is None unless the
publisher sets it, and then it holds whatever the publisher chose (eclipse-zenoh 1.10.2),
so it proves nothing.  Instead every payload of a run ends with a tag: keyed BLAKE2b
(16 bytes) of its key expression and payload under a random 32-byte secret of the run
(:class:`RunKey`).  In the payload, not in a Zenoh attachment: an attachment costs about
0.35 us more per sample and hop in zenoh-python 1.10.2 (measured).  Whoever built the run holds the secret (the in-process
network shares it with its ports directly; a distributed master hands it to each node
that joins, sealed by a Diffie-Hellman exchange, :func:`seal` / :class:`JoinSecret`, so
a listener on the key space never sees it).  A sample without a valid tag is dropped and
counted (:class:`Intrusions`), never acted on.  Payloads carry their step, and each
receiver expects steps in order, so a replayed genuine sample is dropped as well.

The tag is computed from a BLAKE2b state prepared per key expression (the key block and
the key expression hashed once), so a message costs one state copy and one short update
to sign and the same to check (about 0.4 us each in CPython).
"""

from __future__ import annotations

import hashlib
import secrets
import sys
import threading
from collections import Counter
from collections.abc import Callable, Mapping
from hmac import compare_digest

TAG_BYTES = 16
SECRET_BYTES = 32
_PERSON = b"cpf-run-tag"

# RFC 7919, appendix A.1: the ffdhe2048 group (a safe prime, generator 2).
FFDHE2048_P = int(
    "FFFFFFFFFFFFFFFFADF85458A2BB4A9AAFDC5620273D3CF1D8B9C583CE2D3695"
    "A9E13641146433FBCC939DCE249B3EF97D2FE363630C75D8F681B202AEC4617A"
    "D3DF1ED5D5FD65612433F51F5F066ED0856365553DED1AF3B557135E7F57C935"
    "984F0C70E0E68B77E2A689DAF3EFE8721DF158A136ADE73530ACCA4F483A797A"
    "BC0AB182B324FB61D108A94BB2C8E3FBB96ADAB760D7F4681D4F42A3DE394DF4"
    "AE56EDE76372BB190B07A7C8EE0A6D709E02FCE1CDF7E2ECC03404CD28342F61"
    "9172FE9CE98583FF8E4F1232EEF28183C3FE3B1B4C6FAD733BB5FCBC2EC22005"
    "C58EF1837D1683B2C6F34A26C1B2EFFA886B423861285C97FFFFFFFFFFFFFFFF", 16)
_DH_BYTES = 256
_DH_EXPONENT_BITS = 256   # 128-bit security against the 2048-bit group's discrete log


class RunKey:
    """The secret of one run; makes signers and openers for key expressions."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if len(secret) != SECRET_BYTES:
            raise ValueError(f"a run key is {SECRET_BYTES} bytes, got {len(secret)}")
        self._secret = bytes(secret)

    @classmethod
    def fresh(cls) -> RunKey:
        return cls(secrets.token_bytes(SECRET_BYTES))

    @property
    def secret(self) -> bytes:
        return self._secret

    def __repr__(self) -> str:  # never print the secret
        return "RunKey(<secret>)"

    def _state(self, key_expr: str):
        state = hashlib.blake2b(key=self._secret, digest_size=TAG_BYTES, person=_PERSON)
        state.update(key_expr.encode() + b"\0")
        return state

    def signer(self, key_expr: str) -> Callable[[bytes], bytes]:
        """payload -> payload followed by its tag on ``key_expr`` (what is put)."""
        base = self._state(key_expr)

        def sign(payload: bytes) -> bytes:
            state = base.copy()
            state.update(payload)
            return payload + state.digest()

        return sign

    def opener(self, key_expr: str) -> Callable[[bytes], bytes | None]:
        """a received sample's bytes -> its payload if the tag is right, else None."""
        base = self._state(key_expr)

        def open_(data: bytes) -> bytes | None:
            payload = data[:-TAG_BYTES]
            state = base.copy()
            state.update(payload)
            return payload if len(data) >= TAG_BYTES and compare_digest(state.digest(), data[-TAG_BYTES:]) else None

        return open_

    def sign(self, key_expr: str, payload: bytes) -> bytes:
        return self.signer(key_expr)(payload)

    def open(self, key_expr: str, data: bytes) -> bytes | None:
        return self.opener(key_expr)(data)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Intrusions:
    """Samples refused, counted per key expression; the first on each key is said on stderr.

    Thread-safe: the distributed protocol checks samples in Zenoh callbacks."""

    def __init__(self, say: Callable[[str], None] | None = None) -> None:
        self._keys: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._say = _say if say is None else say

    def drop(self, key_expr: str, why: str) -> None:
        with self._lock:
            self._keys[key_expr] += 1
            first = self._keys[key_expr] == 1
        if first:
            self._say(f"cpf: dropped a sample on {key_expr}: {why} (further ones on this key are "
                      "only counted, in summary.json)")

    def merge(self, keys: Mapping[str, int]) -> None:
        """Add counts reported by another participant (a node)."""
        with self._lock:
            for key_expr, n in keys.items():
                self._keys[str(key_expr)] += int(n)

    @property
    def dropped(self) -> int:
        with self._lock:
            return sum(self._keys.values())

    @property
    def keys(self) -> dict[str, int]:
        with self._lock:
            return dict(sorted(self._keys.items()))

    def to_json(self) -> dict:
        keys = self.keys
        return {"dropped": sum(keys.values()), "keys": keys}


def _pad(shared: int, node_public: bytes, master_public: bytes) -> bytes:
    state = hashlib.blake2b(digest_size=SECRET_BYTES, person=b"cpf-run-join")
    state.update(shared.to_bytes(_DH_BYTES, "big") + node_public + master_public)
    return state.digest()


def _public_int(data: bytes) -> int:
    value = int.from_bytes(data, "big")
    if len(data) != _DH_BYTES or not 1 < value < FFDHE2048_P - 1:
        raise ValueError("not a public value of the ffdhe2048 group")
    return value


class JoinSecret:
    """A joining node's half of the key exchange: publish ``public``, then :meth:`open` the
    master's answer to get the run key."""

    def __init__(self) -> None:
        self._x = secrets.randbits(_DH_EXPONENT_BITS) | 1 << (_DH_EXPONENT_BITS - 1)
        self.public = pow(2, self._x, FFDHE2048_P).to_bytes(_DH_BYTES, "big")

    def open(self, sealed: Mapping[str, str]) -> RunKey:
        master_public = bytes.fromhex(sealed["public"])
        shared = pow(_public_int(master_public), self._x, FFDHE2048_P)
        pad = _pad(shared, self.public, master_public)
        return RunKey(bytes(a ^ b for a, b in zip(bytes.fromhex(sealed["key"]), pad, strict=True)))


def seal(key: RunKey, node_public: bytes) -> dict[str, str]:
    """The master's answer to a node's public value: the run key only that node can open."""
    y = secrets.randbits(_DH_EXPONENT_BITS) | 1 << (_DH_EXPONENT_BITS - 1)
    master_public = pow(2, y, FFDHE2048_P).to_bytes(_DH_BYTES, "big")
    pad = _pad(pow(_public_int(node_public), y, FFDHE2048_P), node_public, master_public)
    return {"public": master_public.hex(), "key": bytes(a ^ b for a, b in zip(key.secret, pad)).hex()}
