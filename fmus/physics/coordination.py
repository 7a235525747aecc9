"""Decentralised coordination laws for one vehicle: the reference speed v_r_i.

Laws (paper numbering), with N_i the neighbours whose message is present now:
  5.1  v_r = v_L - k * sum_j (gamma_i - gamma_j)                      (K = k I)
  6.1  v_r = v_L - (k/|N_i|) * sum_j (gamma_i - gamma_j(t - tau))     (K = k D^-1); v_L if N_i = {}
  6.9  as 6.1 when N_i is not empty, v_L* = v_L / (1 + k tau) when it is.
Erratum: (6.9) is printed as v_L + k/|N_i| sum_j gamma_j(t) - gamma_j(t - tau); the form
consistent with the proof of Lemma 6.2 (and used here) is the one above.
The received gamma_j already carries its delay: the network delivers gamma_j(t - tau).
"""
from __future__ import annotations

from typing import Sequence

from .laws import LAWS, delayed_speed  # noqa: F401  (LAWS: read by the coordination FMU)


def reference_speed(law: int, gamma_i: float, gammas: Sequence[float], valid: Sequence[bool],
                    k: float, v_L: float, tau: float) -> float:
    total, count = 0.0, 0
    for g, ok in zip(gammas, valid):
        if ok:
            total += g - gamma_i
            count += 1
    if law == 51:
        return v_L + k * total
    if law in (61, 69):
        if count:
            return v_L + k * total / count
        return delayed_speed(v_L, k, tau) if law == 69 else v_L
    raise ValueError(f"law: expected one of {sorted(LAWS.values())} (eqs 5.1, 6.1, 6.9), got {law}")
