"""The link process an acoustic channel implies (network/acoustic), for the paper's analysis.

The paper's model is links up or down and a constant delay tau. A TDMA channel with every
link's range interval inside the range where packets always succeed is deterministic and
periodic: vehicle i's packet leaves at each of its slot starts t (carrying the value of step
s = floor(t / h)), arrives at j after r / c, occupies it for the airtime, is handed over
`processing` s later, on the first step D at or after that (and after the step holding the end
of the arrival). So link i -> j is up (its message present) on the steps [D, D + F) of every
frame (F: network.freshness in steps; a newer message replaces it), and the message's age when
used runs from (D - s) h, the delay at delivery, to (D - s + F - 1) h. That implied process is
what Theorems 5.2/5.3 and Lemmas 6.1/6.2 are evaluated on (theory.analysis).

The delay range of a link is over the range interval [r_min, r_max] the geometry gives
(cosim/channel_geometry.py: the desired paths at a common gamma, and the start positions).
Where packets succeed with a probability (the physical model's PER, p_success < 1, ranges
between comm_range and beyond) or collide at random (ALOHA's backoffs), the channel is random or
range-varying: the deterministic conditions do not apply; the implied process is then the
loss-free best case, and for ALOHA a pure-ALOHA estimate of the delivered fraction is given.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from network.acoustic import Aloha, RangeSuccess, Tdma
from network.acoustic.propagation import delivery_step

_EPS = 1e-9
SURE = 1.0 - 1e-9   # a success probability this close to 1 counts as certain


@dataclass(frozen=True)
class LinkDelay:
    """One directed link: its range interval, whether packets get through, the ages of its value."""
    src: str
    dst: str
    range_min: float | None        # m (None: the geometry is unknown)
    range_max: float | None
    success: str                   # "always", "never", "sometimes" (range-varying or random)
    p_min: float | None            # success probability at range_max and range_min
    p_max: float | None
    delay_min: float | None        # s, the age at delivery ((D - s) h), over the range interval
    delay_max: float | None
    age_at_use_max: float | None   # s, the oldest the value gets while held (freshness)
    slots: tuple[int, ...] = ()    # TDMA: the slots of the frame in which the link can be up
    age_mean: float | None = None  # s, the mean age at use over the up steps (every packet delivered)


@dataclass(frozen=True)
class SlotUse:
    owner: str
    start: float
    length: float
    links_up: tuple[tuple[str, str], ...]
    fits: bool                     # airtime + the longest propagation ends inside the slot


@dataclass(frozen=True)
class ChannelAnalysis:
    mac: str
    modem: str
    airtime: float
    processing: float
    sound_speed: float
    success_model: str
    deterministic: bool
    reason: str
    frame: float | None
    slots: tuple[SlotUse, ...]
    collision_free: bool | None
    collision_reason: str
    links: tuple[LinkDelay, ...]
    expected_delivered_fraction: float | None
    expected_note: str
    up: Mapping[tuple[str, str], np.ndarray] = field(repr=False, compare=False, default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        from dataclasses import asdict
        out = {k: v for k, v in asdict(self).items() if k != "up"}
        return out


def _p(success: Any, modem: Any, r: float) -> float:
    return success.p_decode(r, modem) if success.decodable(r, modem) else 0.0


def _success(success: Any, modem: Any, ranges: tuple[float, float] | None) -> tuple[str, float | None, float | None]:
    if ranges is None:
        return "sometimes", None, None
    lo, hi = _p(success, modem, ranges[1]), _p(success, modem, ranges[0])
    if lo >= SURE:
        return "always", lo, hi
    return ("never" if hi <= 1.0 - SURE else "sometimes"), lo, hi


def _deliver_step(t: float, r: float, ch: Any, h: float) -> tuple[int, int]:
    """(send step s, delivery step D) of a packet leaving at t over r m (receiver at rest)."""
    s = math.floor(t / h + _EPS)
    end = t + r / ch.sound_speed + ch.modem.airtime
    return s, delivery_step(end, ch.modem.processing, h)   # the emulator's rule


def _tx_times(mac: Any, node: str, seed: int, horizon: float) -> list[float]:
    out = []
    for t in mac.times(node, seed):
        if t >= horizon:
            break
        out.append(t)
    return out


def _link_ages(ch: Any, times: Sequence[float], ranges: tuple[float, float] | None, h: float,
               fresh: int) -> tuple[float | None, float | None, float | None]:
    if ranges is None or not times:
        return None, None, None
    ages = [(d - s) * h for t in times for r in ranges for s, d in (_deliver_step(t, r, ch, h),)]
    return min(ages), max(ages), max(ages) + (fresh - 1) * h


def _up_mask(ch: Any, times: Sequence[float], r: float, h: float, fresh: int, n_steps: int) -> np.ndarray:
    """Steps at which the link's latest message is present, every packet delivered at range r."""
    up = np.zeros(n_steps, dtype=bool)
    for t in times:
        _, d = _deliver_step(t, r, ch, h)
        up[min(d, n_steps):min(d + fresh, n_steps)] = True
    return up


def _mean_age(ch: Any, times: Sequence[float], r: float, h: float, fresh: int, n_steps: int) -> float | None:
    """Mean of (k - s) h over the steps k at which the latest delivered message (send step s) is held."""
    age = np.full(n_steps, np.nan)
    for t in times:
        s, d = _deliver_step(t, r, ch, h)
        k = np.arange(min(d, n_steps), min(d + fresh, n_steps))
        age[k] = (k - s) * h
    held = age[~np.isnan(age)]
    return float(held.mean()) if held.size else None


def _tdma_slots(ch: Any, links: Mapping[tuple[str, str], LinkDelay], longest: float | None) -> tuple[
        tuple[SlotUse, ...], bool | None, str]:
    mac, air, c = ch.mac, ch.modem.airtime, ch.sound_speed
    ordered = sorted(mac.slots, key=lambda s: s[1])
    uses, bad = [], []
    for i, (owner, start, length) in enumerate(ordered):
        nxt = ordered[(i + 1) % len(ordered)][1] + (mac.frame if i + 1 == len(ordered) else 0.0)
        need = air + (longest or 0.0) / c
        fits = longest is not None and nxt - start >= need - _EPS
        if not fits:
            bad.append(f"{owner}'s slot at {start:g} s: the next starts {nxt - start:g} s later, a packet needs "
                       f"{need:g} s (airtime {air:g} s + {longest if longest is not None else float('nan'):g} m / c)")
        ups = tuple(k for k, lk in links.items() if k[0] == owner and lk.success != "never")
        uses.append(SlotUse(owner, start, length, ups, fits))
    if longest is None:
        return tuple(uses), None, "the geometry is unknown: collision-freedom not checked"
    if bad:
        return tuple(uses), False, "packets can overlap at a receiver: " + "; ".join(bad)
    return tuple(uses), True, (f"every packet ends at every receiver (up to {longest:g} m away) before the "
                               "next slot starts: no collisions, no half-duplex losses")


def _aloha_estimate(ch: Any, nodes: Sequence[str], links: Mapping[tuple[str, str], LinkDelay],
                    ranges: Mapping[tuple[str, str], tuple[float, float]] | None) -> tuple[float | None, str]:
    """Pure ALOHA: two packets overlap at a receiver iff their starts differ by less than the
    airtime T (propagation differences neglected); the backoffs U b differ by a triangular
    variable on (-b, b), so q = P(|U1 - U2| b < T) = 1 - (1 - T/b)^2 (q = 1 for b <= T). A packet
    i -> j survives when no other node within interference range of j (nor j itself: half-duplex)
    overlaps it: (1 - q)^m, times its success probability."""
    mac, air = ch.mac, ch.modem.airtime
    b = mac.backoff_max
    q = 1.0 if b <= air else 1.0 - (1.0 - air / b) ** 2
    if ranges is None:
        return None, "the geometry is unknown"
    fractions = []
    for (i, j), lk in links.items():
        others = [m for m in nodes if m not in (i, j) and _interferes(ch, ranges.get(_key(m, j)))]
        p = 0.0 if lk.p_min is None else 0.5 * (lk.p_min + lk.p_max)
        fractions.append(p * (1.0 - q) ** (len(others) + 1))
    note = (f"pure-ALOHA estimate: a packet overlaps another node's (or the receiver's own) with "
            f"q = 1 - (1 - T/b)^2 = {q:.4g} (T = {air:g} s airtime, b = {b:g} s backoff), survives (1 - q)^m "
            f"for m overlapping candidates, times its success probability; mean over the links")
    return (float(np.mean(fractions)) if fractions else None), note


def _key(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a < b else (b, a)


def _interferes(ch: Any, r: tuple[float, float] | None) -> bool:
    return r is None or ch.success.interferes(r[0], ch.modem)


def analyze_channel(channel: Any, links: Sequence[tuple[str, str]], nodes: Sequence[str], n_steps: int,
                    step: float, freshness_steps: int, seed: int,
                    ranges: Mapping[tuple[str, str], tuple[float, float]] | None) -> ChannelAnalysis:
    """The link process of ``channel`` on the directed ``links`` over [0, n_steps h).

    ``ranges``: per unordered pair (names sorted) the range interval (m) the geometry gives."""
    ch, h, horizon = channel, step, n_steps * step
    times = {v: _tx_times(ch.mac, v, seed, horizon) for v in nodes}
    per_link: dict[tuple[str, str], LinkDelay] = {}
    up: dict[tuple[str, str], np.ndarray] = {}
    for a, b in links:
        r = None if ranges is None else ranges.get(_key(a, b))
        kind, p_lo, p_hi = _success(ch.success, ch.modem, r)
        d_lo, d_hi, held = _link_ages(ch, times[a], r, h, freshness_steps)
        slots = ()
        if isinstance(ch.mac, Tdma):
            ordered = sorted(ch.mac.slots, key=lambda s: s[1])
            slots = tuple(i for i, s in enumerate(ordered) if s[0] == a) if kind != "never" else ()
        per_link[(a, b)] = LinkDelay(a, b, None if r is None else r[0], None if r is None else r[1], kind,
                                     p_lo, p_hi, d_lo, d_hi, held, slots)
        rr = 0.0 if r is None else r[1]
        up[(a, b)] = (_up_mask(ch, times[a], rr, h, freshness_steps, n_steps) if kind != "never"
                      else np.zeros(n_steps, dtype=bool))
        if d_lo is not None and kind != "never":
            per_link[(a, b)] = replace(per_link[(a, b)], age_mean=_mean_age(ch, times[a], rr, h, freshness_steps,
                                                                           n_steps))
    longest = None if ranges is None else max((r[1] for r in ranges.values()), default=0.0)
    model = "range" if isinstance(ch.success, RangeSuccess) else "physical"
    random_links = [f"{a}->{b}" for (a, b), lk in per_link.items() if lk.success == "sometimes"]
    if isinstance(ch.mac, Aloha):
        frac, note = _aloha_estimate(ch, nodes, per_link, ranges)
        why = ("ALOHA: the packet times carry a seeded random backoff and packets collide when they overlap "
               "at a receiver, so whether a link is up at a step is random: the paper's deterministic "
               "conditions (BCL alpha/T0, UCM, a constant delay) do not apply; the analysis below is the "
               "collision-free best case") if ch.mac.backoff_max > 0 else (
               "ALOHA without backoff: every node starts its packets at the same times, so every reception "
               "overlaps another (or the receiver's own packet): nothing is delivered unless the propagation "
               "differences exceed the airtime; the analysis below is the collision-free best case")
        return ChannelAnalysis("aloha", ch.modem.name, ch.modem.airtime, ch.modem.processing, ch.sound_speed,
                               model, False, why, None, (), False, "ALOHA does not avoid collisions",
                               tuple(per_link.values()), frac, note, up)
    slots, free, free_why = _tdma_slots(ch, per_link, longest)
    if ranges is None:
        why = "the geometry is unknown (a path without a range interval): the deterministic conditions are not checked"
    elif random_links:
        why = (f"link(s) {', '.join(random_links)} succeed only with a probability over their range interval "
               f"({'p_success < 1 or ranges beyond comm_range' if model == 'range' else 'the PER is not 0'}): "
               "the link process is random or range-varying, the deterministic conditions do not apply; "
               "the analysis below is the loss-free best case")
    elif not free:
        why = "the TDMA frame lets packets overlap: " + free_why
    else:
        why = ("TDMA, every link within the range where packets succeed, no overlaps: the link process is "
               f"deterministic and periodic with the frame ({ch.mac.frame:g} s)")
    det = ranges is not None and not random_links and bool(free)
    expected, note = (_tdma_expected(per_link) if not det else (1.0, "deterministic: every packet arrives"))
    return ChannelAnalysis("tdma", ch.modem.name, ch.modem.airtime, ch.modem.processing, ch.sound_speed, model,
                           det, why, ch.mac.frame, slots, free, free_why, tuple(per_link.values()), expected, note, up)


def _tdma_expected(links: Mapping[tuple[str, str], LinkDelay]) -> tuple[float | None, str]:
    ps = [0.5 * (lk.p_min + lk.p_max) for lk in links.values() if lk.p_min is not None]
    if not ps or len(ps) < len(links):
        return None, "no estimate: the geometry is unknown"
    return float(np.mean(ps)), ("mean over the links of the success probability at the ends of the range "
                                "interval (a rough estimate: the time spent at each range is not weighed)")


@dataclass(frozen=True)
class _Mask:
    """A link schedule from a precomputed up mask (steps beyond it: down)."""
    mask: np.ndarray

    def is_up(self, k: int) -> bool:
        return bool(self.mask[k]) if 0 <= k < self.mask.size else False


@dataclass(frozen=True)
class _ImpliedLink:
    schedule: _Mask
    delay_steps: int


@dataclass(frozen=True)
class ImpliedPlan:
    """What theory.graphs reads of a plan (links, nodes, gate), for the channel's link process."""
    links: Mapping[tuple[str, str], _ImpliedLink]
    nodes: tuple[str, ...]
    gate: str


def implied_plan(plan: Any, nodes: Sequence[str], n_steps: int, step: float,
                 ranges: Mapping[tuple[str, str], tuple[float, float]] | None) -> tuple[
                     ChannelAnalysis, ImpliedPlan, tuple[float, ...]]:
    """The channel's analysis, the plan of its link process (the plan's own link schedules
    still gate) and the delays the theorems read (each link's youngest and oldest age at use)."""
    keys = [key for key in plan.links if set(key) <= set(nodes)]
    chan = analyze_channel(plan.channel, keys, tuple(nodes), n_steps, step, plan.freshness_steps, plan.seed, ranges)
    links = {}
    for key in keys:
        own = plan.links[key].schedule
        gate = np.fromiter((bool(own.is_up(k)) for k in range(n_steps)), bool, n_steps)
        lk = next(x for x in chan.links if (x.src, x.dst) == key)
        links[key] = _ImpliedLink(_Mask(chan.up[key] & gate),
                                  0 if lk.delay_max is None else round(lk.delay_max / step))
    delays = tuple(d for lk in chan.links for d in (lk.delay_min, lk.age_at_use_max) if d is not None)
    return chan, ImpliedPlan(links, tuple(nodes), plan.gate), delays


def channel_notes(chan: ChannelAnalysis | None) -> tuple[str, ...]:
    if chan is None:
        return ()
    notes = [f"acoustic channel ({chan.mac}, {chan.modem}): {chan.reason}"]
    if chan.deterministic:
        notes.append("the delays of the theorems are the ages of the values when used, from the delay at "
                     "delivery to the oldest while held (freshness): a time-varying delay, where section 6 "
                     "assumes a constant tau")
    return tuple(notes)
