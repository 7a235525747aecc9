"""The coordination law with age compensation: gamma_j + v_L* age_j (v_L* = v_L / (1 + k tau)),
against values computed by hand; with it off, the paper's law."""
from __future__ import annotations

import pytest

from fmus.physics.coordination import compensated, reference_speed

K, V_L, TAU = 0.1, 0.5, 5.0
V_STAR = V_L / (1 + K * TAU)   # 1/3


def test_compensated_values():
    assert compensated([1.0, 2.0], [3.0, 0.0], 0.5) == [2.5, 2.0]


@pytest.mark.parametrize("law", [51, 61, 69])
def test_zero_ages_change_nothing(law):
    args = (law, 10.0, [12.0, 7.0], [True, True], K, V_L, TAU)
    assert reference_speed(*args, ages=[0.0, 0.0]) == reference_speed(*args)


def test_law_69_with_ages_by_hand():
    # gamma_1 = 12 aged 6 s, gamma_2 = 7 aged 3 s; own gamma 10.
    # compensated: 12 + 6/3 = 14, 7 + 3/3 = 8; v_r = 0.5 + 0.1 * ((14 - 10) + (8 - 10)) / 2 = 0.6
    v = reference_speed(69, 10.0, [12.0, 7.0], [True, True], K, V_L, TAU, ages=[6.0, 3.0])
    assert v == pytest.approx(0.6, rel=1e-15)
    # without compensation: 0.5 + 0.1 * (2 - 3) / 2 = 0.45
    assert reference_speed(69, 10.0, [12.0, 7.0], [True, True], K, V_L, TAU) == pytest.approx(0.45, rel=1e-15)


def test_law_51_with_ages_by_hand():
    # K = k I, summed: 0.5 + 0.1 * ((12 + 2 - 10) + (7 + 1 - 10)) = 0.7
    v = reference_speed(51, 10.0, [12.0, 7.0], [True, True], K, V_L, TAU, ages=[6.0, 3.0])
    assert v == pytest.approx(0.7, rel=1e-15)


def test_tau_zero_uses_v_L():
    # v_L* = v_L when tau = 0: 12 + 0.5 * 4 = 14; v_r = 0.5 + 0.1 * (14 - 10) = 0.9
    v = reference_speed(61, 10.0, [12.0], [True], K, V_L, 0.0, ages=[4.0])
    assert v == pytest.approx(0.9, rel=1e-15)


def test_absent_messages_ignored_and_empty_neighbourhood():
    # slot 2 absent (its age is irrelevant); slot 1: 12 + 6/3 = 14 -> 0.5 + 0.1 * 4 = 0.9
    v = reference_speed(69, 10.0, [12.0, 7.0], [True, False], K, V_L, TAU, ages=[6.0, 99.0])
    assert v == pytest.approx(0.9, rel=1e-15)
    assert reference_speed(69, 10.0, [12.0], [False], K, V_L, TAU, ages=[6.0]) == pytest.approx(V_STAR)


def test_group_speed_under_a_constant_age():
    """Agreement at speed s with every message a s old: gamma_j(t - a) = gamma_i - s a, compensated
    gamma_i + (v_L* - s) a, so v_r = v_L + k (v_L* - s) a; the fixed point v_r = s is
    s = (v_L + k v_L* a) / (1 + k a) (docs/theory.md): v_L* without compensation's v_L / (1 + k a)."""
    a, t = TAU, 100.0
    s_fix = (V_L + K * V_STAR * a) / (1 + K * a)
    assert s_fix == pytest.approx(V_L * (1 + 2 * K * TAU) / (1 + K * TAU) ** 2)   # 4/9
    gammas = [s_fix * (t - a)] * 2
    v = reference_speed(69, s_fix * t, gammas, [True, True], K, V_L, TAU, ages=[a, a])
    assert v == pytest.approx(s_fix, rel=1e-12)
    # without compensation the fixed point is v_L* itself
    v0 = reference_speed(69, V_STAR * t, [V_STAR * (t - a)] * 2, [True, True], K, V_L, TAU)
    assert v0 == pytest.approx(V_STAR, rel=1e-12)
