"""Packet success from geometry: a range model (UnetStack-like) and a physical one.

Both answer, for one reception of a packet of modem m at distance d (m): is it detected (does it
exist for the receiver at all), does it interfere with other receptions, its received level (dB
re 1 uPa, for capture), and its probability of being decoded when alone (noise only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .modem import Modem
from .propagation import bit_error_rate, noise_level_db, packet_error_rate, transmission_loss_db


@dataclass(frozen=True)
class RangeSuccess:
    """Decoded with probability ``p_success`` within ``comm_range`` (m); beyond it not decoded
    ("out-of-range"); a packet within ``interference_range`` (m) destroys receptions it overlaps
    at the receiver (a collision). ``detection_range`` (m): the receiver notices the packet
    (comm <= detection <= interference; nothing is ever delivered beyond detection, as nothing
    is beyond comm). The ranges and p_success are UnetStack's "basic" channel parameters.
    Received levels (for capture only): source level minus practical spreading and Thorp
    absorption, as in :class:`PhysicalSuccess`."""

    comm_range: float
    detection_range: float
    interference_range: float
    p_success: float = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.comm_range <= self.detection_range <= self.interference_range:
            raise ValueError("ranges must satisfy 0 < comm_range <= detection_range <= interference_range, got "
                             f"{self.comm_range}, {self.detection_range}, {self.interference_range}")
        if not 0.0 <= self.p_success <= 1.0:
            raise ValueError(f"p_success must be in [0, 1], got {self.p_success}")

    def decodable(self, distance: float, modem: Modem) -> bool:
        return distance <= self.comm_range

    def interferes(self, distance: float, modem: Modem) -> bool:
        return distance <= self.interference_range

    def level_db(self, distance: float, modem: Modem) -> float:
        return modem.source_level - transmission_loss_db(distance, modem.carrier)

    def noise_db(self, modem: Modem) -> float | None:
        return None   # no noise floor in the range model: capture compares packets only

    def p_decode(self, distance: float, modem: Modem) -> float:
        return self.p_success


@dataclass(frozen=True)
class PhysicalSuccess:
    """SNR = SL - TL(d, f) - NL(f, B); Eb/N0 = SNR + 10 log10(B / R); PER = 1 - (1 - BER)^bits.

    spreading: the k of TL (1.5, "practical spreading", Stojanovic 2007); shipping in [0, 1] and
    wind (m/s): the ambient-noise parameters of Coates 1990 (Stojanovic 2007 eq. 7).
    detection_ebn0_db: below this Eb/N0 (dB) the receiver does not detect the packet at all
    ("out-of-range"), and the packet does not interfere with others (0 dB: there the bit error
    rate is 0.3 for FSK, 0.08 for PSK, and a packet of a few hundred bits is lost anyway).
    """

    spreading: float = 1.5
    shipping: float = 0.5
    wind: float = 0.0
    detection_ebn0_db: float = 0.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.spreading <= 2.0:
            raise ValueError(f"spreading must be in [1, 2], got {self.spreading}")
        if not 0.0 <= self.shipping <= 1.0:
            raise ValueError(f"shipping must be in [0, 1], got {self.shipping}")
        if self.wind < 0.0:
            raise ValueError(f"wind must be >= 0 m/s, got {self.wind}")

    def noise_db(self, modem: Modem) -> float:
        return noise_level_db(modem.carrier, modem.bandwidth, self.shipping, self.wind)

    def level_db(self, distance: float, modem: Modem) -> float:
        return modem.source_level - transmission_loss_db(distance, modem.carrier, self.spreading)

    def snr_db(self, distance: float, modem: Modem) -> float:
        return self.level_db(distance, modem) - self.noise_db(modem)

    def ebn0_db(self, distance: float, modem: Modem) -> float:
        """Eb/N0 = SNR + 10 log10(B / R): the band's noise spread over the bit rate."""
        return self.snr_db(distance, modem) + 10.0 * math.log10(modem.bandwidth * 1000.0 / modem.bit_rate)

    def decodable(self, distance: float, modem: Modem) -> bool:
        return self.ebn0_db(distance, modem) >= self.detection_ebn0_db

    def interferes(self, distance: float, modem: Modem) -> bool:
        return self.decodable(distance, modem)

    def per(self, distance: float, modem: Modem) -> float:
        return packet_error_rate(bit_error_rate(self.ebn0_db(distance, modem), modem.modulation), modem.bits)

    def p_decode(self, distance: float, modem: Modem) -> float:
        return 1.0 - self.per(distance, modem)


SuccessModel = RangeSuccess | PhysicalSuccess
