"""Sound in the water: travel time to a moving receiver, transmission loss, ambient noise, errors.

Units: distances in m, times in s, frequencies in kHz, levels in dB (re 1 uPa, re 1 uPa^2/Hz for
spectral densities). Sources:

- Thorp's absorption (dB/km, f in kHz): W. H. Thorp, "Analytic description of the low-frequency
  attenuation coefficient", J. Acoust. Soc. Am. 42(1), 1967; in the form of L. Berkhovskikh and
  Y. Lysanov, "Fundamentals of Ocean Acoustics", Springer 1982, as used by M. Stojanovic, "On the
  relationship between capacity and distance in an underwater acoustic communication channel",
  ACM WUWNet 2006 / Mobile Comput. Commun. Rev. 11(4), 2007 (eq. 3).
- Transmission loss 10 log A(l, f) = k 10 log l + l 10 log a(f) (ibid. eq. 1-2), l re 1 m here.
- Ambient noise: turbulence, shipping (activity s in [0, 1]), wind (w in m/s), thermal, the
  empirical formulas of R. Coates, "Underwater Acoustic Systems", Wiley 1990, as given by
  Stojanovic 2007 (eq. 6-7).
- Bit error rates: non-coherent binary FSK 0.5 exp(-Eb/N0 / 2); coherent BPSK (and Gray QPSK,
  per bit) Q(sqrt(2 Eb/N0)): J. G. Proakis, "Digital Communications", 4th ed., McGraw-Hill 2001,
  sections 5.2 and 5.4.
"""

from __future__ import annotations

import math

SOUND_SPEED = 1500.0  # m/s, the usual nominal value (UnetStack's default too)

Vec = tuple[float, float, float]


def thorp_db_per_km(f_khz: float) -> float:
    """Thorp's absorption coefficient a(f), dB/km, f in kHz (about 1.19 dB/km at 10 kHz)."""
    f2 = f_khz * f_khz
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


def transmission_loss_db(distance_m: float, f_khz: float, spreading: float = 1.5) -> float:
    """k 10 log10(d / 1 m) + (d / 1000) a(f): spreading (k = 1 cylindrical, 2 spherical, 1.5
    practical) plus absorption; d below 1 m counts as 1 m (the source level's reference)."""
    d = max(distance_m, 1.0)
    return spreading * 10.0 * math.log10(d) + d / 1000.0 * thorp_db_per_km(f_khz)


def noise_psd_db(f_khz: float, shipping: float = 0.5, wind: float = 0.0) -> float:
    """Ambient noise power spectral density, dB re 1 uPa^2/Hz: the sum (in power) of turbulence,
    shipping, wind and thermal noise (Coates 1990 via Stojanovic 2007)."""
    lg = math.log10(f_khz)
    turbulence = 17.0 - 30.0 * lg
    ships = 40.0 + 20.0 * (shipping - 0.5) + 26.0 * lg - 60.0 * math.log10(f_khz + 0.03)
    waves = 50.0 + 7.5 * math.sqrt(wind) + 20.0 * lg - 40.0 * math.log10(f_khz + 0.4)
    thermal = -15.0 + 20.0 * lg
    return 10.0 * math.log10(sum(10.0 ** (x / 10.0) for x in (turbulence, ships, waves, thermal)))


def noise_level_db(f_khz: float, bandwidth_khz: float, shipping: float = 0.5, wind: float = 0.0) -> float:
    """Noise in the receiver's band: the density at the carrier times the bandwidth (in Hz), an
    approximation of the integral over the band that is close while the band is narrow against
    the carrier."""
    return noise_psd_db(f_khz, shipping, wind) + 10.0 * math.log10(bandwidth_khz * 1000.0)


def q_function(x: float) -> float:
    """Gaussian tail probability Q(x) = P(N(0, 1) > x)."""
    return 0.5 * math.erfc(x / math.sqrt(2.0))


def bit_error_rate(ebn0_db: float, modulation: str) -> float:
    """BER at Eb/N0 (dB): "fsk" non-coherent binary FSK, "psk" coherent BPSK/QPSK."""
    ebn0 = 10.0 ** (ebn0_db / 10.0)
    if modulation == "fsk":
        return 0.5 * math.exp(-ebn0 / 2.0)
    if modulation == "psk":
        return q_function(math.sqrt(2.0 * ebn0))
    raise ValueError(f"modulation must be 'fsk' or 'psk', got {modulation!r}")


def packet_error_rate(ber: float, bits: int) -> float:
    """1 - (1 - BER)^bits: independent bit errors, no coding."""
    return -math.expm1(bits * math.log1p(-ber)) if ber < 1.0 else 1.0


def arrival(p_tx: Vec, t_tx: float, p_rx: Vec, v_rx: Vec, t_ref: float, c: float) -> float:
    """Arrival time t_a >= t_tx of a wavefront sent from p_tx at t_tx at a receiver moving as
    p_rx + v_rx (t - t_ref): the root of |p_rx + v_rx (t_a - t_ref) - p_tx| = c (t_a - t_tx).

    With tau = t_a - t_tx and r0 = p_rx + v_rx (t_tx - t_ref) - p_tx (the receiver at t_tx):
    |r0 + v tau| = c tau, i.e. (c^2 - |v|^2) tau^2 - 2 (r0.v) tau - |r0|^2 = 0, whose root
    tau >= 0 is unique while |v| < c."""
    dt = t_tx - t_ref
    r0 = (p_rx[0] + v_rx[0] * dt - p_tx[0], p_rx[1] + v_rx[1] * dt - p_tx[1], p_rx[2] + v_rx[2] * dt - p_tx[2])
    rr = r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]
    if rr == 0.0:
        return t_tx
    rv = r0[0] * v_rx[0] + r0[1] * v_rx[1] + r0[2] * v_rx[2]
    a = c * c - (v_rx[0] * v_rx[0] + v_rx[1] * v_rx[1] + v_rx[2] * v_rx[2])
    if a <= 0.0:
        raise ValueError("a receiver at or above the speed of sound")
    # Stable root: tau = |r0|^2 / (sqrt(rv^2 + a rr) - rv) = (rv + sqrt(...)) / a.
    disc = math.sqrt(rv * rv + a * rr)
    tau = (rv + disc) / a if rv >= 0.0 else rr / (disc - rv)
    return t_tx + tau


def delivery_step(end: float, processing: float, h: float) -> int:
    """The step a reception ending at `end` (s) is delivered at: the first at or after end +
    processing, and strictly after the step holding end (never in its own send step); the
    emulator's rule and cpf theory's."""
    eps = 1e-9   # relative tolerance of the step grid (as the engine's)
    return max(math.ceil((end + processing) / h - eps), math.floor(end / h + eps) + 1)
