"""Transmission loss, ambient noise, bit and packet error rates, airtime, arrival: against values
worked out by hand from the published formulas (network/acoustic/propagation.py cites them)."""
from __future__ import annotations

import math

import pytest

from network.acoustic import MODEMS, Modem, PhysicalSuccess, RangeSuccess, Tdma
from network.acoustic.propagation import (arrival, bit_error_rate, noise_level_db, noise_psd_db,
                                          packet_error_rate, thorp_db_per_km, transmission_loss_db)


def test_thorp_absorption_by_hand():
    # a(10 kHz) = 0.11*100/101 + 44*100/4200 + 2.75e-4*100 + 0.003
    #           = 0.10891 + 1.04762 + 0.0275 + 0.003 = 1.18703 dB/km  (the usual "about 1.2 dB/km")
    assert thorp_db_per_km(10.0) == pytest.approx(1.18703, abs=1e-5)
    # a(25 kHz) = 0.11*625/626 + 44*625/4725 + 2.75e-4*625 + 0.003 = 0.10982 + 5.82011 + 0.171875 + 0.003
    assert thorp_db_per_km(25.0) == pytest.approx(6.10481, abs=1e-5)
    assert thorp_db_per_km(1.0) == pytest.approx(0.055 + 44 / 4101 + 2.75e-4 + 0.003, abs=1e-9)


def test_transmission_loss_by_hand():
    # 1.5 * 10 log10(1000) + 1 km * 1.18703 = 45 + 1.18703
    assert transmission_loss_db(1000.0, 10.0) == pytest.approx(46.18703, abs=1e-5)
    # spherical, 2 km at 25 kHz: 20 log10(2000) + 2 * 6.10481 = 66.0206 + 12.2096
    assert transmission_loss_db(2000.0, 25.0, spreading=2.0) == pytest.approx(78.23022, abs=1e-4)
    assert transmission_loss_db(0.2, 10.0) == transmission_loss_db(1.0, 10.0)   # re 1 m


def test_ambient_noise_by_hand():
    # f = 10 kHz, s = 0.5, w = 0: turbulence 17 - 30 = -13; shipping 40 + 26 - 60 log10(10.03) = 5.92205;
    # wind 50 + 20 - 40 log10(10.4) = 29.31876; thermal -15 + 20 = 5: power sum 10 log10(
    # 0.050119 + 3.90923 + 855.16 + 3.16228) = 29.3547 dB re 1 uPa^2/Hz
    assert noise_psd_db(10.0, 0.5, 0.0) == pytest.approx(29.3547, abs=1e-3)
    # wind 10 m/s adds 7.5 sqrt(10) = 23.717 dB to the wind term: it dominates
    assert noise_psd_db(10.0, 0.5, 10.0) == pytest.approx(29.31876 + 23.71708, abs=0.01)
    # shipping 1.0 adds 10 dB to the shipping term (below the wind term at 10 kHz: small effect)
    assert noise_psd_db(10.0, 1.0, 0.0) > noise_psd_db(10.0, 0.0, 0.0)
    # In a 5 kHz band: + 10 log10(5000) = 36.9897
    assert noise_level_db(10.0, 5.0) == pytest.approx(29.3547 + 36.9897, abs=1e-3)


def test_bit_and_packet_error_rates_by_hand():
    # non-coherent FSK at Eb/N0 = 10 dB: 0.5 exp(-10 / 2) = 3.3690e-3
    assert bit_error_rate(10.0, "fsk") == pytest.approx(0.5 * math.exp(-5.0), rel=1e-12)
    # coherent PSK at 7 dB: Eb/N0 = 5.01187, Q(sqrt(10.0237)) = Q(3.16603) = 7.7267e-4
    assert bit_error_rate(7.0, "psk") == pytest.approx(7.7267e-4, rel=1e-3)
    assert bit_error_rate(0.0, "psk") == pytest.approx(0.0786496, rel=1e-5)   # Q(sqrt 2)
    # PER over 256 bits at BER 3.3690e-3: 1 - exp(256 ln(1 - 3.3690e-3)) = 1 - exp(-0.86392) = 0.57849
    assert packet_error_rate(0.5 * math.exp(-5.0), 256) == pytest.approx(0.57849, abs=1e-4)
    assert packet_error_rate(0.0, 256) == 0.0 and packet_error_rate(1.0, 8) == 1.0


def test_physical_success_end_to_end_by_hand():
    modem = MODEMS["micromodem-fsk80"]
    phys = PhysicalSuccess(spreading=1.5, shipping=0.5, wind=0.0)
    d = 3000.0
    tl = 15.0 * math.log10(d) + 3.0 * thorp_db_per_km(25.0)
    nl = noise_psd_db(25.0, 0.5, 0.0) + 10 * math.log10(5000.0)
    snr = 190.0 - tl - nl
    assert phys.snr_db(d, modem) == pytest.approx(snr, abs=1e-9)
    ebn0 = snr + 10 * math.log10(5000.0 / 80.0)
    per = 1 - (1 - 0.5 * math.exp(-(10 ** (ebn0 / 10)) / 2)) ** 256
    assert phys.per(d, modem) == pytest.approx(per, rel=1e-9)
    assert phys.per(500.0, modem) < 1e-6 < phys.per(20000.0, modem)   # grows with range


def test_modem_airtime_and_presets():
    assert MODEMS["micromodem-fsk80"].airtime == pytest.approx(256 / 80)
    assert MODEMS["micromodem-psk5400"].airtime == pytest.approx(256 / 5400)
    assert MODEMS["evologics-s2c"].bit_rate == 6900.0
    assert set(MODEMS) == {"micromodem-fsk80", "micromodem-psk5400", "evologics-s2c"}
    assert Modem("m", 100.0, header_bits=4, payload_bits=96).airtime == 1.0
    with pytest.raises(ValueError):
        Modem("m", 0.0, 1)
    with pytest.raises(ValueError):
        RangeSuccess(200.0, 100.0, 300.0)


def test_round_robin_slots_fit_airtime_propagation_and_guard():
    modem = MODEMS["micromodem-fsk80"]
    mac = Tdma.round_robin(("a", "b", "c"), modem, 3000.0, guard=0.5)
    slot = 3.2 + 2.0 + 0.5
    assert mac.frame == pytest.approx(3 * slot)
    assert [s[:2] for s in mac.slots] == [("a", 0.0), ("b", slot), ("c", 2 * slot)]
    times = mac.times("b")
    assert [next(times) for _ in range(3)] == pytest.approx([slot, slot + 3 * slot, slot + 6 * slot])
    with pytest.raises(ValueError):
        Tdma(4.0, (("a", 0.0, 3.0), ("b", 2.0, 1.0)))


def test_arrival_at_a_moving_receiver_solves_the_light_cone():
    # Receiver 1500 m ahead moving away at 3 m/s along x: c tau = 1500 + 3 tau -> tau = 1500 / 1497
    t = arrival((0.0, 0.0, 0.0), 2.0, (1500.0, 0.0, 0.0), (3.0, 0.0, 0.0), 2.0, 1500.0)
    assert t - 2.0 == pytest.approx(1500.0 / 1497.0, rel=1e-12)
    # Moving across: c^2 tau^2 = 1500^2 + (3 tau)^2
    t = arrival((0.0, 0.0, 0.0), 0.0, (1500.0, 0.0, 0.0), (0.0, 3.0, 0.0), 0.0, 1500.0)
    assert t == pytest.approx(1500.0 / math.sqrt(1500.0 ** 2 - 9.0), rel=1e-12)
    # Reference time before the start: the receiver has moved 10 s at 3 m/s towards us
    t = arrival((0.0, 0.0, 0.0), 10.0, (1530.0, 0.0, 0.0), (-3.0, 0.0, 0.0), 0.0, 1500.0)
    assert t - 10.0 == pytest.approx(1500.0 / 1503.0, rel=1e-12)
