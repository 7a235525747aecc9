"""[network.channel] (validated, cosim/config/network.py) -> network.acoustic.AcousticChannel.

Every value is checked where it is written (the error names its key): the modem preset (with
"did you mean"), the ranges, the MAC's tables, TDMA slot owners (vehicles of the scenario),
slots inside the frame, disjoint, and long enough for one packet.  The channel works in seconds
of simulation time (no whole-step rounding here: deliveries land on the first step at or after
their arrival, in the emulator).  Its seed is network.seed.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import MISSING, asdict, fields
from typing import Any

from . import checks
from .errors import ConfigError, did_you_mean
from .network import AlohaTable, Channel, ModemTable, Network, RangeTable, TdmaTable

# Keys of [network] the channel replaces (its delays and send times come from the physics; a
# link's loss model still applies on top, cause "loss").
REPLACED_BY_CHANNEL = ("delay", "jitter", "send")


def acoustic():
    """network.acoustic, imported when a scenario has a channel."""
    from network import acoustic as module
    return module


def build_channel(cfg: Network, nodes: Sequence[str], path: str) -> Any:
    """The AcousticChannel of ``cfg.channel`` (``path``: the [network] table's key path)."""
    ch, cpath = cfg.channel, f"{path}.channel"
    _no_replaced_keys(cfg, path)
    ac = acoustic()
    modem = _modem(ch.modem, ac, f"{cpath}.modem")
    c = _positive(ch.sound_speed, f"{cpath}.sound_speed", "a sound speed")
    success = _success(ch, ac, cpath)
    mac = _mac(ch, ac, modem, success, nodes, c, cpath)
    capture = ch.capture_db
    return ac.AcousticChannel(modem, success, mac, sound_speed=c, capture_db=capture, seed=cfg.seed)


def channel_at_step(cfg: Network, nodes: Sequence[str], step: float, path: str) -> Any:
    """The channel on the run's grid; the MAC's per-node spacing checked against the step."""
    channel = build_channel(cfg, nodes, path).at_step(step)
    mac, cpath = channel.mac, f"{path}.channel.{cfg.channel.mac}"
    if isinstance(mac, acoustic().Aloha) and mac.period - mac.backoff_max < step - 1e-9:
        raise ConfigError(f"{cpath}.backoff_max", f"period - backoff_max must be at least one step "
                                                  f"({step!r} s): a packet carries one step's value")
    try:
        channel.check_nodes(tuple(nodes))
    except ValueError as exc:
        raise ConfigError(cpath, str(exc)) from None
    return channel


def _no_replaced_keys(cfg: Network, path: str) -> None:
    for key in REPLACED_BY_CHANNEL:
        if key in cfg.model_fields_set:
            raise ConfigError(f"{path}.{key}", f"not with {path}.channel: the channel decides {key}")
    for i, link in enumerate(cfg.links):
        for key in ("delay", "jitter"):
            if key in link.model_fields_set:
                raise ConfigError(f"{path}.links[{i}].{key}", f"not with {path}.channel: the channel decides {key}")


def _positive(x: float, path: str, what: str) -> float:
    if not (x > 0 and math.isfinite(x)):
        raise ConfigError(path, f"expected {what} > 0, got {x!r}")
    return float(x)


def _modem(spec: str | ModemTable, ac: Any, path: str) -> Any:
    presets = ac.MODEMS
    if isinstance(spec, str):
        return _preset(spec, presets, path)
    given = {f: getattr(spec, f) for f in spec.model_fields_set if f != "preset"}
    if spec.preset is not None:
        base = asdict(_preset(spec.preset, presets, f"{path}.preset"))
    else:
        base = {"name": "custom"}
        missing = [f.name for f in fields(ac.Modem) if f.name not in given and f.name not in base
                   and f.default is MISSING]
        if missing:
            raise ConfigError(f"{path}.{missing[0]}", f"missing: a modem table needs {', '.join(missing)} "
                                                      f"(or preset = one of {', '.join(presets)})")
    values = {**base, **given}
    _check_modem(values, path)
    return ac.Modem(**values)


def _preset(name: str, presets: Any, path: str) -> Any:
    if name not in presets:
        raise ConfigError(path, f"unknown modem {name!r}{did_you_mean(name, presets)} "
                                f"(presets: {', '.join(presets)})")
    return presets[name]


def _check_modem(m: dict[str, Any], path: str) -> None:
    for key in ("bit_rate", "carrier", "bandwidth"):
        if key in m:
            _positive(m[key], f"{path}.{key}", "a number")
    if "payload_bits" in m and not m["payload_bits"] > 0:
        raise ConfigError(f"{path}.payload_bits", f"expected a number of bits > 0, got {m['payload_bits']!r}")
    if not m["header_bits"] >= 0:
        raise ConfigError(f"{path}.header_bits", f"expected a number of bits >= 0, got {m['header_bits']!r}")
    if "processing" in m and not m["processing"] >= 0:
        raise ConfigError(f"{path}.processing", f"expected a time >= 0 s, got {m['processing']!r}")


def _success(ch: Channel, ac: Any, path: str) -> Any:
    if ch.range is not None and ch.physical is not None:
        raise ConfigError(f"{path}.physical", f"give one success model: {path}.range or {path}.physical")
    if ch.range is not None:
        return _range(ch.range, ac, f"{path}.range")
    p = ch.physical
    if p is None:
        return ac.PhysicalSuccess()
    rpath = f"{path}.physical"
    if not 1.0 <= p.spreading <= 2.0:
        raise ConfigError(f"{rpath}.spreading", f"expected a spreading exponent in [1, 2], got {p.spreading!r}")
    checks.probability(p.shipping, f"{rpath}.shipping", "a shipping activity")
    if not p.wind >= 0:
        raise ConfigError(f"{rpath}.wind", f"expected a wind speed >= 0 m/s, got {p.wind!r}")
    return ac.PhysicalSuccess(spreading=p.spreading, shipping=p.shipping, wind=p.wind)


def _range(r: RangeTable, ac: Any, path: str) -> Any:
    comm = _positive(r.comm_range, f"{path}.comm_range", "a range in m")
    det = _positive(r.detection_range, f"{path}.detection_range", "a range in m")
    inter = _positive(r.interference_range, f"{path}.interference_range", "a range in m")
    if not comm <= det:
        raise ConfigError(f"{path}.detection_range", f"must be >= comm_range = {comm!r} m, got {det!r}")
    if not det <= inter:
        raise ConfigError(f"{path}.interference_range", f"must be >= detection_range = {det!r} m, got {inter!r}")
    p = checks.probability(r.p_success, f"{path}.p_success")
    return ac.RangeSuccess(comm, det, inter, p)


def _mac(ch: Channel, ac: Any, modem: Any, success: Any, nodes: Sequence[str], c: float, path: str) -> Any:
    other = "aloha" if ch.mac == "tdma" else "tdma"
    if getattr(ch, other) is not None:
        raise ConfigError(f"{path}.{other}", f"mac = {ch.mac!r}: no [{path}.{other}] table")
    if ch.mac == "aloha":
        if ch.aloha is None:
            raise ConfigError(f"{path}.aloha", "missing: mac = 'aloha' needs period (s)")
        return _aloha(ch.aloha, ac, f"{path}.aloha")
    return _tdma(ch.tdma or TdmaTable(), ac, modem, success, nodes, c, f"{path}.tdma")


def _aloha(a: AlohaTable, ac: Any, path: str) -> Any:
    period = _positive(a.period, f"{path}.period", "a period in s")
    if not 0 <= a.backoff_max < period:
        raise ConfigError(f"{path}.backoff_max", f"expected a time in [0, period = {period!r}) s, "
                                                 f"got {a.backoff_max!r}")
    return ac.Aloha(period, a.backoff_max)


def _tdma(t: TdmaTable, ac: Any, modem: Any, success: Any, nodes: Sequence[str], c: float, path: str) -> Any:
    if not t.guard >= 0:
        raise ConfigError(f"{path}.guard", f"expected a time >= 0 s, got {t.guard!r}")
    if t.slots is not None:
        if t.frame is None:
            raise ConfigError(f"{path}.frame", "missing: given slots need their frame length (s)")
        frame = _positive(t.frame, f"{path}.frame", "a frame length in s")
        return ac.Tdma(frame, _slots(t.slots, frame, modem, nodes, f"{path}.slots"), t.guard)
    if t.frame is not None:   # round robin over a given frame: equal slots in vehicle order
        frame = _positive(t.frame, f"{path}.frame", "a frame length in s")
        n = len(nodes)
        slots = tuple((v, i * frame / n, frame / n) for i, v in enumerate(nodes))
        if slots and frame / n < modem.airtime:
            raise ConfigError(f"{path}.frame", f"{n} slots of {frame / n:.6g} s cannot carry one packet "
                                               f"({modem.airtime:.6g} s of airtime)")
        return ac.Tdma(frame, slots, t.guard)
    max_range = t.max_range
    if max_range is None:
        if not isinstance(success, ac.RangeSuccess):
            raise ConfigError(f"{path}.max_range", "missing: the round-robin frame of the physical model needs "
                                                   "the range its slots must cover (m), or give frame")
        max_range = success.interference_range
    _positive(max_range, f"{path}.max_range", "a range in m")
    return ac.Tdma.round_robin(tuple(nodes), modem, max_range, t.guard, c)


def _slots(slots: Sequence[Any], frame: float, modem: Any, nodes: Sequence[str],
           path: str) -> tuple[tuple[str, float, float], ...]:
    out: list[tuple[str, float, float]] = []
    for i, s in enumerate(slots):
        spath = f"{path}[{i}]"
        if s.owner not in nodes:
            raise ConfigError(f"{spath}.owner", f"{s.owner!r} is not a vehicle{did_you_mean(s.owner, nodes)} "
                                                f"(vehicles: {', '.join(nodes)})")
        if not 0 <= s.start < frame:
            raise ConfigError(f"{spath}.start", f"expected a time in [0, frame = {frame!r}) s, got {s.start!r}")
        _positive(s.length, f"{spath}.length", "a slot length in s")
        if s.start + s.length > frame + 1e-9:
            raise ConfigError(f"{spath}.length", f"the slot ends at {s.start + s.length!r} s, after the frame "
                                                 f"({frame!r} s)")
        if s.length < modem.airtime:
            raise ConfigError(f"{spath}.length", f"{s.length!r} s cannot carry one packet ({modem.airtime:.6g} s "
                                                 "of airtime)")
        out.append((s.owner, float(s.start), float(s.length)))
    ordered = sorted(range(len(out)), key=lambda i: out[i][1])
    for a, b in zip(ordered, ordered[1:]):
        if out[b][1] < out[a][1] + out[a][2] - 1e-9:
            raise ConfigError(f"{path}[{b}].start", f"slot {b} overlaps slot {a} ({out[a][0]}: "
                                                    f"{out[a][1]!r} s + {out[a][2]!r} s)")
    return tuple(out)
