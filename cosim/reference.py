"""Monolithic reference run: the same physics functions, no FMI and no Zenoh.

It follows the master's step semantics exactly (gamma(t_k) published, messages due at t_k
delivered, v_r(t_k) from the law, RK4 over [t_k, t_k + h]), so its numbers must equal the
co-simulation's; it is also the baseline for the co-simulation overhead benchmark.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmus.physics import closed_loop as cl
from fmus.physics.coordination import LAWS, reference_speed
from fmus.physics.pf_controller import pf_control

from .scenario import Scenario


@dataclass(frozen=True)
class ReferenceResult:
    time: np.ndarray
    signals: dict[str, np.ndarray]   # "<vehicle>.<signal>" like results.csv


def run_reference(scn: Scenario) -> ReferenceResult:
    names = list(scn.vehicles)
    setups = {n: cl.auv_setup(scn.vehicles[n]) for n in names}
    ys = {n: s.y0.copy() for n, s in setups.items()}
    subs = {n: cl.sub_steps(scn.step, s.internal_step) for n, s in setups.items()}
    sources = {n: scn.plan.in_sources(n) for n in names}
    law = LAWS[scn.law]
    n_steps = int(round(scn.stop_time / scn.step))
    pending: dict[tuple[str, str], list[tuple[int, int, float]]] = {}
    newest: dict[tuple[str, str], tuple[int, int, float]] = {}   # (send, deliver, value)
    out = {f"{n}.{s}": np.empty(n_steps + 1) for n in names for s in ("gamma", "v_r", "e_norm", "x", "y", "z")}
    for k in range(n_steps + 1):
        gammas = {n: ys[n][cl.I_GAMMA] for n in names}
        for src in names:
            for link in scn.plan.out_links(src):
                deliver = scn.plan.decide(src, link.dst, k)
                if deliver is not None:
                    pending.setdefault((src, link.dst), []).append((deliver, k, gammas[src]))
        v_r = {}
        for dst in names:
            values, valid = [], []
            for src in sources[dst]:
                queue = pending.get((src, dst), [])
                due = [m for m in queue if m[0] <= k]
                if due:
                    pending[(src, dst)] = [m for m in queue if m[0] > k]
                    best = max(due, key=lambda m: m[1])
                    if (src, dst) not in newest or best[1] > newest[(src, dst)][0]:
                        newest[(src, dst)] = (best[1], best[0], best[2])
                got = newest.get((src, dst))
                fresh = got is not None and k - got[1] < 1
                values.append(got[2] if fresh else 0.0)
                valid.append(fresh)
            v_r[dst] = reference_speed(law, gammas[dst], values, valid, scn.k, scn.v_L, scn.tau)
        for n in names:
            y, s = ys[n], setups[n]
            _, _, _, e = pf_control(y[0:13], y[cl.I_GAMMA], s.vehicle, s.path, s.control)
            for key, value in (("gamma", y[cl.I_GAMMA]), ("v_r", v_r[n]), ("x", y[0]), ("y", y[1]), ("z", y[2]),
                               ("e_norm", math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2))):
                out[f"{n}.{key}"][k] = value
            if k < n_steps:
                n_sub, dt = subs[n]
                ys[n] = cl.closed_loop_step(y, v_r[n], dt, n_sub, s.pf_type, s.vehicle, s.vehicle, s.path, s.control)
    return ReferenceResult(np.arange(n_steps + 1) * scn.step, out)
