"""The acoustic channel of a run: modem, packet success model, MAC, sound speed, capture, seed."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .mac import Aloha, Mac, Tdma
from .modem import Modem
from .propagation import SOUND_SPEED
from .success import PhysicalSuccess, RangeSuccess, SuccessModel

CAUSES = ("", "schedule", "loss", "out-of-range", "noise", "collision", "half-duplex")


@dataclass(frozen=True)
class AcousticChannel:
    """What decides a packet's fate besides the plan's links (see docs/channel.md).

    sound_speed (m/s); capture_db: None (two overlapping receptions at a receiver are both lost)
    or the SINR (dB) above which the stronger one survives; seed: of the MAC's backoffs and the
    success draws. ``step`` (s): the communication step h, given when the plan is built
    (:meth:`at_step`); the channel works in seconds, the emulator in steps.
    """

    modem: Modem
    success: SuccessModel
    mac: Mac
    sound_speed: float = SOUND_SPEED
    capture_db: float | None = None
    seed: int = 0
    step: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.modem, Modem):
            raise TypeError(f"modem must be a Modem, got {type(self.modem).__name__}")
        if not isinstance(self.success, (RangeSuccess, PhysicalSuccess)):
            raise TypeError(f"success must be RangeSuccess or PhysicalSuccess, got {type(self.success).__name__}")
        if not isinstance(self.mac, (Tdma, Aloha)):
            raise TypeError(f"mac must be Tdma or Aloha, got {type(self.mac).__name__}")
        if not self.sound_speed > 0:
            raise ValueError(f"sound_speed must be > 0 m/s, got {self.sound_speed}")
        if self.step is not None and not self.step > 0:
            raise ValueError(f"step must be > 0 s, got {self.step}")

    def at_step(self, step: float) -> AcousticChannel:
        """This channel on a grid of step ``step`` s."""
        return dataclasses.replace(self, step=float(step))

    def check_nodes(self, nodes: tuple[str, ...]) -> None:
        """Every TDMA slot owner is a node; each node's consecutive packets start at least one
        step apart (a packet carries one step's value; two in one step would carry the same)."""
        h = self.step
        if h is None:
            raise ValueError("the acoustic channel needs the communication step: AcousticChannel.at_step(h)")
        mac = self.mac
        if isinstance(mac, Tdma):
            unknown = sorted(mac.owners() - set(nodes))
            if unknown:
                raise ValueError(f"tdma slots owned by nodes not in the plan: {unknown}")
            for node in mac.owners():
                starts = sorted(s for o, s, _ in mac.slots if o == node)
                gaps = [b - a for a, b in zip(starts, starts[1:])] + [starts[0] + mac.frame - starts[-1]]
                if min(gaps) < h - 1e-9:
                    raise ValueError(f"tdma: node {node!r} has slots less than one step ({h} s) apart")
        elif mac.period - mac.backoff_max < h - 1e-9:
            raise ValueError(f"aloha: period - backoff_max must be >= the step {h} s, got "
                             f"{mac.period} - {mac.backoff_max}")
