"""Acoustic modems: bit rate, packet size, airtime, processing latency, source level, band.

A packet of the channel carries one gamma message: its payload is the value (an IEEE 754 double,
64 bits) and its send time (the send step as a 32-bit unsigned integer: at h = 0.1 s that is
13.6 years), 96 bits in all (``GAMMA_PAYLOAD_BITS``); the modem adds ``header_bits`` (preamble,
addresses, CRC; per preset below). The airtime is (header + payload) / bit rate.

Presets (``MODEMS``) are named after real modem classes and use their published figures:

- WHOI Micro-Modem: Freitag, Grund, Singh, Partan, Koski, Ball, "The WHOI Micro-Modem: an
  acoustic communications and navigation system for multiple platforms", Proc. IEEE OCEANS 2005
  (FH-FSK at 80 bit/s, coherent PSK up to 5400 bit/s, carrier 25 kHz, band ~5 kHz,
  source level ~190 dB re 1 uPa @ 1 m).
- Evologics S2C R 7/17 (EvoLogics GmbH product datasheet "S2C R 7/17 underwater acoustic
  modem": band 7-17 kHz, acoustic data rate up to 6.9 kbit/s, range up to 8 km).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

# value (float64) + send step (uint32): what a gamma message must carry over the water.
GAMMA_PAYLOAD_BITS = 64 + 32
MODULATIONS = ("fsk", "psk")


@dataclass(frozen=True)
class Modem:
    """A half-duplex acoustic modem.

    name; bit_rate (bit/s); header_bits, payload_bits (bits per packet); processing (s, from
    the end of a packet's arrival until the receiver's software has it); source_level (dB re
    1 uPa @ 1 m); carrier (kHz, the band's centre); bandwidth (kHz); modulation: "fsk"
    (non-coherent binary FSK) or "psk" (coherent BPSK/QPSK), for the bit error rate.
    """

    name: str
    bit_rate: float
    header_bits: int
    payload_bits: int = GAMMA_PAYLOAD_BITS
    processing: float = 0.0
    source_level: float = 185.0
    carrier: float = 25.0
    bandwidth: float = 5.0
    modulation: str = "fsk"

    def __post_init__(self) -> None:
        if not self.bit_rate > 0:
            raise ValueError(f"modem {self.name!r}: bit_rate must be > 0 bit/s, got {self.bit_rate}")
        if self.header_bits < 0 or self.payload_bits < 1:
            raise ValueError(f"modem {self.name!r}: header_bits >= 0 and payload_bits >= 1 needed")
        if self.processing < 0:
            raise ValueError(f"modem {self.name!r}: processing must be >= 0 s, got {self.processing}")
        if not (self.carrier > 0 and self.bandwidth > 0):
            raise ValueError(f"modem {self.name!r}: carrier and bandwidth must be > 0 kHz")
        if self.modulation not in MODULATIONS:
            raise ValueError(f"modem {self.name!r}: modulation must be one of {MODULATIONS}, got {self.modulation!r}")

    @property
    def bits(self) -> int:
        """Bits on the water per packet (header + payload)."""
        return self.header_bits + self.payload_bits

    @property
    def airtime(self) -> float:
        """Seconds one packet occupies the water at the transmitter (and at each receiver)."""
        return self.bits / self.bit_rate


MODEMS: Mapping[str, Modem] = MappingProxyType({
    # FH-FSK "rate 0" of the WHOI Micro-Modem: 80 bit/s, 25 kHz carrier, ~5 kHz band (Freitag et
    # al. 2005). Its data frame is 32 bytes = 256 bits: header 160 bits so that header + our 96
    # payload bits fill one frame. Source level 190 dB re 1 uPa @ 1 m (ibid., the standard
    # transducer and amplifier). Processing 0.5 s: the order of the decode latency reported for
    # FSK packets; not a datasheet figure, set your own modem's.
    "micromodem-fsk80": Modem("micromodem-fsk80", bit_rate=80.0, header_bits=160, processing=0.5,
                              source_level=190.0, carrier=25.0, bandwidth=5.0, modulation="fsk"),
    # PSK "rate 5" of the WHOI Micro-Modem: 5400 bit/s coherent PSK in the same band (Freitag et
    # al. 2005). Header: the same 160 bits (the PSK packet's own FSK header and probe are not
    # modelled: airtime is bits / rate). Processing 0.5 s (as above, not a datasheet figure).
    "micromodem-psk5400": Modem("micromodem-psk5400", bit_rate=5400.0, header_bits=160, processing=0.5,
                                source_level=190.0, carrier=25.0, bandwidth=5.0, modulation="psk"),
    # EvoLogics S2C R 7/17: band 7-17 kHz (carrier 12 kHz, bandwidth 10 kHz), up to 6.9 kbit/s,
    # range up to 8 km (EvoLogics datasheet). Header 160 bits (our choice, as above). Source level
    # 184 dB re 1 uPa @ 1 m: typical of this class, not on the datasheet; S2C (sweep-spread
    # carrier) is coherent: its BER is taken as that of coherent PSK (an approximation).
    "evologics-s2c": Modem("evologics-s2c", bit_rate=6900.0, header_bits=160, processing=0.1,
                           source_level=184.0, carrier=12.0, bandwidth=10.0, modulation="psk"),
})
