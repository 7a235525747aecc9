"""summary.json: the numbers a reader checks against the paper."""
from __future__ import annotations

import itertools
import math
from typing import Mapping, Sequence

import numpy as np

from fmus.laws import delayed_speed
from network.schedule import NetworkPlan
from theory.graphs import connected_fraction


def decay_rate(t: np.ndarray, err: np.ndarray, t_from: float, floor: float = 1e-9) -> float | None:
    """-slope of log|err| against t (least squares) for t >= t_from while |err| > floor."""
    mask = (t >= t_from) & (np.abs(err) > floor)
    if mask.sum() < 10:
        return None
    slope = np.polyfit(t[mask], np.log(np.abs(err[mask])), 1)[0]
    return float(-slope)


def summarize(columns: Sequence[str], rows: np.ndarray, vehicles: Sequence[str], *, k: float,
              v_L: float, tau: float, law: str, transient: float, plan: NetworkPlan, step: float,
              messages: Mapping[str, int], wall_time: float, steps: int, status: str,
              error: str | None = None) -> dict:
    col = {name: i for i, name in enumerate(columns)}
    t = rows[:, 0] if len(rows) else np.zeros(0)
    out: dict = {"status": status, "error": error, "steps": steps,
                 "simulated_time": float(t[-1]) if len(t) else 0.0,
                 "wall_time": wall_time, "vehicles": list(vehicles),
                 "law": law, "k": k, "v_L": v_L, "tau": tau,
                 "v_L_star": delayed_speed(v_L, k, tau), "messages": dict(messages)}
    if not len(t):
        return out
    gamma = {v: rows[:, col[f"{v}.gamma"]] for v in vehicles if f"{v}.gamma" in col}
    final: dict = {}
    for a, b in itertools.combinations(gamma, 2):
        final[f"{a}-{b}"] = float(gamma[a][-1] - gamma[b][-1])
    out["final_coordination_errors"] = final
    out["max_final_coordination_error"] = max((abs(v) for v in final.values()), default=0.0)
    out["final_gamma_dot"] = {v: float(rows[-1, col[f"{v}.gamma_dot"]]) for v in vehicles
                              if f"{v}.gamma_dot" in col}
    after = t >= transient
    out["transient"] = transient
    out["max_pf_error_after_transient"] = {v: float(rows[after, col[f"{v}.e_norm"]].max())
                                           for v in vehicles if f"{v}.e_norm" in col and after.any()}
    n_steps = len(t) - 1
    # The theory's graph sequence and edge rule (an edge needs both directions up), so this
    # is the connected fraction of theory.json for a run that completed.
    frac = connected_fraction(plan, list(vehicles), max(n_steps, 1), step)
    out["graph_connected_fraction"] = frac
    first = next(iter(gamma), None)
    out["coordination_decay"] = {
        "measured_rate": {f"{first}-{b}": decay_rate(t, gamma[first] - gamma[b], transient)
                          for b in gamma if b != first},
        # On the paper's path graph with every link switching together, gamma_13 obeys
        # gamma_13' = -k gamma_13 while links are up and is frozen while they are down:
        # its mean decay rate is exactly k times the connected fraction (docs/theory.md,
        # "The decay of gamma_13 during outages").
        "predicted_mean_rate": k * frac,
    }
    out["final_time"] = float(t[-1])
    if any(math.isnan(x) for x in rows[-1]):
        out["status"] = "failed" if status == "completed" else status
    return out
