"""The constants of the paper's theorems: PF constants (Assumption 2.2), Lemma 4.1,
Theorem 5.3's (brief connectivity losses), section 5.1's (UCM) and the section-5 example.

docs/theory.md explains every formula and where the paper's printed numbers disagree with
its own formulas (this module follows the formulas, as derived in the paper's proofs).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


# ---------------------------------------------------------------------------
# PF constants (Assumption 2.2)


@dataclass(frozen=True)
class PFConstants:
    """Constants of Assumption 2.2 for every PF closed loop:
    alpha_1 ||zeta||^2 <= W <= alpha_1_upper ||zeta||^2, W' <= -lambda_1 W + rho_1 |v_r~|^2 + ...

    The defaults are the section-5 numerical example's (lambda_1 = alpha_1 = sqrt 6,
    rho_1 = 1/24; it gives no upper alpha_1, taken = alpha_1).  For the AUV of section 7 the
    constants are not known analytically: conditions that need them (Type I: (5.16), the
    small-gain part of Theorem 5.3 (a)) are then evaluated with these assumed values and
    flagged so.  Type II coordination results (Theorem 5.2 Type II, Theorem 5.3 (b),
    Lemmas 6.1/6.2) do not depend on them and hold for any values.
    """

    lambda_1: float = math.sqrt(6.0)
    alpha_1: float = math.sqrt(6.0)
    alpha_1_upper: float = math.sqrt(6.0)
    rho_1: float = 1.0 / 24.0

    def __post_init__(self) -> None:
        for name in ("lambda_1", "alpha_1", "alpha_1_upper", "rho_1"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PF constant {name} must be a finite number > 0, got {value!r}")
        if self.alpha_1_upper < self.alpha_1:
            raise ValueError("alpha_1_upper must be >= alpha_1")


# ---------------------------------------------------------------------------
# Lemma 4.1 and Theorem 5.3 (BCL)


def lemma_4_1_lambda_0(lambda_1: float, lambda_2: float, rho_1: float, rho_2: float,
                       alpha_1: float, alpha_2: float) -> float | None:
    """(4.4): the common rate of V = V1 + a V2 (None unless the small gain (4.5) holds)."""
    if not (lambda_1 > 0 and lambda_2 > 0 and rho_1 * rho_2 < alpha_1 * alpha_2 * lambda_1 * lambda_2):
        return None
    s = 0.5 * (lambda_1 + lambda_2)
    return s - math.sqrt(s * s - lambda_1 * lambda_2 + rho_1 * rho_2 / (alpha_1 * alpha_2))


@dataclass(frozen=True)
class BCLConstants:
    """Every number of Theorem 5.3 that does not depend on alpha.

    lambda_2: the theorem's k_m lambda_m - k_M l sqrt(2n) / k_m.  In the proof
      (5.18) lambda_2 = 2 lambda_m k_m - lambda2~; for Type I, with the optimal
      theta_1 = lambda_2 / 2, that is the same number; for Type II (theta_1 = 0) it is
      lambda_2_II = 2 lambda_m k_m - 2 k_M l sqrt(2n) / k_m = 2 lambda_2, the one
      condition (b) and the Type II rate need.
    lambda_3 = lambda_2 + lambda2~ = 2 k_m lambda_m for both types.
    k_g: k_m lambda_2^2 / (n^2 k_M^3), the maximum over theta_1 in the proof (reproduces the
      printed 4/36 and 1/36); k_g_printed: the theorem's k_m lambda_m^2 / (n^2 k_M^3).
    lambda_0: the theorem's formula with k_g (None if the small gain fails or lambda_2 <= 0).
    alpha_max_I = lambda_0 / lambda_3, alpha_max_II = lambda_2_II / lambda_3.
    """

    n: int
    k_m: float
    k_M: float
    lambda_m: float
    lipschitz: float
    lhs_5_17: float
    rhs_5_17: float
    lambda_2: float
    lambda_2_II: float
    lambda_2_tilde_I: float
    lambda_2_tilde_II: float
    lambda_3: float
    theta_1: float
    k_g: float
    k_g_printed: float
    small_gain_lhs: float
    rho_1_limit: float
    lambda_0_tilde: float
    lambda_0: float | None
    alpha_max_I: float | None
    alpha_max_II: float


def bcl_constants(*, n: int, k_m: float, k_M: float, lambda_m: float, lipschitz: float,
                  pf: PFConstants) -> BCLConstants:
    """Theorem 5.3's constants (see :class:`BCLConstants`)."""
    l, r2n = lipschitz, math.sqrt(2 * n)
    lam2 = k_m * lambda_m - k_M * l * r2n / k_m
    lam2_II = 2 * lambda_m * k_m - 2 * k_M * l * r2n / k_m
    theta = 0.5 * lam2
    lam3 = 2 * k_m * lambda_m
    k_g = k_m * lam2 ** 2 / (n ** 2 * k_M ** 3) if lam2 > 0 else 0.0
    sg = pf.rho_1 / (pf.alpha_1 * pf.lambda_1)
    lam0_t = 0.5 * (pf.lambda_1 + lam2)
    lam0 = None
    if lam2 > 0 and sg < k_g:
        lam0 = lam0_t - math.sqrt(lam0_t ** 2 - pf.lambda_1 * lam2 * (1 - pf.rho_1 / (k_g * pf.alpha_1 * pf.lambda_1)))
    return BCLConstants(
        n=n, k_m=k_m, k_M=k_M, lambda_m=lambda_m, lipschitz=l,
        lhs_5_17=k_m ** 2 / k_M, rhs_5_17=l * r2n / lambda_m,
        lambda_2=lam2, lambda_2_II=lam2_II,
        lambda_2_tilde_I=2 * k_M * l * r2n / k_m + 2 * theta, lambda_2_tilde_II=2 * k_M * l * r2n / k_m,
        lambda_3=lam3, theta_1=theta,
        k_g=k_g, k_g_printed=k_m * lambda_m ** 2 / (n ** 2 * k_M ** 3),
        small_gain_lhs=sg, rho_1_limit=k_g * pf.alpha_1 * pf.lambda_1,
        lambda_0_tilde=lam0_t, lambda_0=lam0,
        alpha_max_I=None if lam0 is None else lam0 / lam3,
        alpha_max_II=lam2_II / lam3,
    )


# ---------------------------------------------------------------------------
# Theorem 5.2 (UCM)


@dataclass(frozen=True)
class UCMConstants:
    """Numbers of section 5.1 / Theorem 5.2.

    alpha_bar = 1 - tau_D / (T + 2 tau_D) and T0_bar = T + tau_D: the bounds on the brief
    instabilities of (5.7); lambda_alpha = (1 - alpha_bar) k_m lambda_bar_m (5.9) is the
    |gamma_tilde| rate of (5.10) (V rate 2 lambda_alpha); c = exp(2 lambda_alpha T0_bar),
    c1 = sqrt(c k_M / k_m); lambda_alpha_bar = lambda_alpha - c1 l sqrt(2n) (5.11).
    l_max_5_15 = 1 / ((T + tau_D) sqrt(2n) e) (for k_m = k_M; in general l sqrt(k_M/k_m)
    must be below it).  max_lambda_bar_0: the best lambda_alpha_bar any gain scaling gives
    (proof of (5.15)); None (unbounded) for l = 0.  rho_bar_1 = sqrt(rho_1 n^2 k_M^2 /
    (lambda_1 alpha_1)) is the gain of Lemma 5.1 in (5.16); lambda_bar_1 = alpha_1 lambda_1 /
    (2 alpha_1_upper) the PF rate of (5.6).  ispS_constant = 2 v_M c1 sqrt(n) / lambda_alpha.
    """

    T: float
    tau_D: float | None
    alpha_bar: float
    T0_bar: float
    lambda_alpha: float
    c: float
    c1: float
    lambda_alpha_bar: float
    l_max_5_15: float
    max_lambda_bar_0: float | None
    rho_bar_1: float
    lambda_bar_1: float
    ispS_constant: float


def ucm_constants(*, n: int, k_m: float, k_M: float, lambda_bar_m: float, T: float,
                  tau_D: float | None, lipschitz: float, pf: PFConstants, v_max: float) -> UCMConstants:
    """Section 5.1's constants.  tau_D = None means p never switches: then the graph is
    constant, (5.7) has no instabilities (alpha_bar = 0, T0_bar = 0, c = 1)."""
    l, r2n = lipschitz, math.sqrt(2 * n)
    if tau_D is None:
        alpha_bar, T0_bar = 0.0, 0.0
    else:
        alpha_bar, T0_bar = 1.0 - tau_D / (T + 2 * tau_D), T + tau_D
    lam_a = (1.0 - alpha_bar) * k_m * lambda_bar_m
    c = math.exp(2 * lam_a * T0_bar)
    c1 = math.sqrt(c * k_M / k_m)
    l_max = math.inf if T0_bar == 0 else 1.0 / (T0_bar * r2n * math.e)
    if l == 0:
        best = None
    elif T0_bar == 0:
        best = None  # c1 does not grow with the gains: lambda_alpha_bar is unbounded
    else:
        arg = math.sqrt(k_m / k_M) / (math.e * l * r2n * T0_bar)
        best = math.log(arg) / T0_bar
    return UCMConstants(
        T=T, tau_D=tau_D, alpha_bar=alpha_bar, T0_bar=T0_bar, lambda_alpha=lam_a, c=c, c1=c1,
        lambda_alpha_bar=lam_a - c1 * l * r2n, l_max_5_15=l_max, max_lambda_bar_0=best,
        rho_bar_1=math.sqrt(pf.rho_1 * n ** 2 * k_M ** 2 / (pf.lambda_1 * pf.alpha_1)),
        lambda_bar_1=pf.alpha_1 * pf.lambda_1 / (2 * pf.alpha_1_upper),
        ispS_constant=2 * v_max * c1 * math.sqrt(n) / lam_a if lam_a > 0 else math.inf,
    )


# ---------------------------------------------------------------------------
# The section-5 numerical example


def section5_example(lipschitz: float) -> dict[str, Any]:
    """Every number of the example closing section 5, from the formulas.

    n = 3, K = 2 sqrt(6) I, lambda_m = 1 (the path 1-2-3), lambda_1 = alpha_1 = sqrt 6,
    rho_1 = 1/24; l = 0 (constant v_L) or l = 1 (v_L = 2 + sin gamma).  Values in units of
    sqrt 6 carry the suffix ``_over_sqrt6``.  ``printed`` holds what the paper prints.
    """
    s6 = math.sqrt(6.0)
    pf = PFConstants(lambda_1=s6, alpha_1=s6, alpha_1_upper=s6, rho_1=1.0 / 24.0)
    bc = bcl_constants(n=3, k_m=2 * s6, k_M=2 * s6, lambda_m=1.0, lipschitz=lipschitz, pf=pf)
    printed = {
        0.0: {"lambda_2_over_sqrt6": 2.0, "k_g": 4 / 36, "lambda_0_tilde_over_sqrt6": 1.5,
              "rho_1_limit": 4 / 6, "lambda_0_over_sqrt6": 0.54, "alpha_max_I": 0.135,
              "alpha_max_II": 1.0},
        1.0: {"lambda_2_over_sqrt6": 1.0, "k_g": 1 / 36, "lambda_0_tilde_over_sqrt6": 1.0,
              "rho_1_limit": 1 / 6, "lambda_0_over_sqrt6": 0.5, "alpha_max_I": 0.125,
              "alpha_max_II": 0.5},
    }.get(float(lipschitz))
    return {
        "lipschitz": lipschitz,
        "condition_5_17": bc.lhs_5_17 > bc.rhs_5_17,
        "lambda_2_over_sqrt6": bc.lambda_2 / s6,
        "lambda_2_II_over_sqrt6": bc.lambda_2_II / s6,
        "k_g": bc.k_g,
        "k_g_printed_formula": bc.k_g_printed,
        "lambda_0_tilde_over_sqrt6": bc.lambda_0_tilde / s6,
        "rho_1_limit": bc.rho_1_limit,
        "lambda_0_over_sqrt6": None if bc.lambda_0 is None else bc.lambda_0 / s6,
        "alpha_max_I": bc.alpha_max_I,
        "alpha_max_II": bc.alpha_max_II,
        "constants": asdict(bc),
        "printed": printed,
    }
