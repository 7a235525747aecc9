"""The AUV split along the vehicle contract: CpfVehicle (dynamics only) + CpfPathFollower
(the appendix's PF controller) against the composite CpfAuv, through our master.

The paper's auv1 (scenarios/paper-fig5.toml) with v_r = 1/3 held (the consensus speed
v_L* of the paper run), no network.  The only difference between split and composite is
where the controller is evaluated: inside every RK4 stage (composite) or once per
communication step, its forces held over the step (split, zero-order hold).  Measured
(Type II, 200 s; D = max over the run of |p_split - p_composite|, reached at t ~ 0.8 s in
the start transient, the vehicle 9 m off its path):

    h = 0.1 s    split diverges within 1 s (state not finite); composite fine
    h = 0.05 s   bounded, but a limit cycle: |e| ends at 0.70 m instead of 0.35 m
    h = 0.02 s   D = 3.87e-2 m, max |d e_norm| = 2.93e-2 m
    h = 0.01 s   D = 1.58e-2 m, max |d e_norm| = 1.08e-2 m
    h = 0.005 s  D = 7.13e-3 m, max |d e_norm| = 4.55e-3 m   (not run here: runtime)

Why: the roll loop closes as J_xx z2' = -k_z z2, k_z / J_xx = 10 / 0.2474 = 40 1/s; sampled
with a hold it becomes z2_{k+1} ~ (1 - 40 h) z2_k, unstable for h > 0.05 s, oscillating
for h > 0.025 s.  h = 0.02 s (pole 0.2) is the largest round step that is well inside the
stable range and divides the paper's 2.5 s outage edges and 5 s delay; it is the step the
split needs (the composite runs at 0.1 s).  D(h) fits a h + b h^2 with a = 1.27 m/s,
b = 31 m/s^2 (from h = 0.005, 0.01; it predicts D(0.02) = 3.78e-2 against 3.87e-2
measured): first order, with the second-order part still visible at 40 h = 0.8, so
D(2h)/D(h) = 2 (a + 2bh) / (a + bh) = 2.4 for h = 0.01 (2.45 measured; -> 2 as h -> 0).
The difference dies out with the transient (|dp| < 3e-6 m after 100 s, 2e-9 m after 200 s):
on the helix the closed loop settles to a trim with constant body-frame forces, which a
hold reproduces exactly.  gamma is the same in both (Type II: gamma' = v_r).
Type I keeps an O(h) steady bias instead (test_type_i_split_is_first_order_in_h).
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.fmi import FmuError, load_model
from cosim.engine.master import Master, MasterOptions
from cosim.engine.system import Connection, InstanceSpec, System
from fmus.physics import environment as ENV
from fmus.physics import params as P
from fmus.physics import split
from tests.conftest import ROOT

STOP = 200.0          # s
TRANSIENT = 100.0     # s: "after the transient"
V_R = 1.0 / 3.0       # 1/s, held (v_L* of the paper run)
H_FINE, H_COARSE = 0.01, 0.02
SPLIT_NAMES = ("CpfVehicle", "CpfPathFollower")

VEHICLE_ONLY = {"init_roll", "init_pitch", "init_yaw", "init_u", "init_v", "init_w", "init_p", "init_q", "init_r"}
VEHICLE_NAMES = ({s.name for s in P.VEHICLE_PARAMS} | {n for n, _, _ in split.VEHICLE_INITIAL_PARAMS}
                 | {"internal_step"})

# Controller model mismatch: M and J (rigid body and added) +20 %, quadratic damping -30 %.
MASS_NAMES = ("mass", "X_udot", "Y_vdot", "Z_wdot", "Ixx", "Iyy", "Izz", "K_pdot", "M_qdot", "N_rdot")
DAMPING_NAMES = ("X_uu", "Y_vv", "Z_ww", "K_pp", "M_qq", "N_rr")
MISMATCH = {**{n: 1.2 for n in MASS_NAMES}, **{n: 0.7 for n in DAMPING_NAMES}}


def auv1_parameters() -> dict:
    """auv1 of the paper scenario, as CpfAuv parameters (what cosim.scenario merges)."""
    raw = tomllib.loads((ROOT / "scenarios" / "paper-fig5.toml").read_text())
    return {"v_L": raw["coordination"]["v_L"], **raw["vehicle_defaults"], **raw["vehicles"]["auv1"]}


class _Rows:
    """The master's recorder interface, in memory."""

    def __init__(self):
        self.rows: list[list[float]] = []

    def append(self, row) -> None:
        self.rows.append(list(row))


def run(system: System, h: float, stop: float, models, extract: Path) -> dict[str, np.ndarray]:
    rows = _Rows()
    master = Master(system, MasterOptions(step=h, stop_time=stop, extract_dir=extract, progress=False),
                    None, rows, models)  # no publications: the network is never asked
    try:
        master.setup()
        master.run()
    finally:
        master.close()
    data = np.array(rows.rows)
    columns = ["time"] + [f"{i}.{v}" for i, v in system.record]
    return {c: data[:, j] for j, c in enumerate(columns)}


def composite_system(fmu: Path, values: dict) -> System:
    return System((InstanceSpec("auv", fmu, {**values, "v_r": V_R}),),
                  record=tuple(("auv", v) for v in ("x", "y", "z", "gamma", "e_norm", "eta")))


def split_system(fmus: dict[str, Path], values: dict, model: dict | None = None) -> System:
    """CpfVehicle + CpfPathFollower, connected name to name (contract outputs <-> inputs)."""
    vehicle = {k: v for k, v in values.items() if k in VEHICLE_NAMES}
    controller = {k: v for k, v in values.items() if k not in VEHICLE_ONLY}
    controller.update(model or {})
    conns = ([Connection("vehicle", n, "pf", n) for n in split.CONTRACT_OUTPUT_NAMES]
             + [Connection("pf", n, "vehicle", n) for n in split.CONTRACT_INPUT_NAMES])
    return System((InstanceSpec("vehicle", fmus["CpfVehicle"], vehicle),
                   InstanceSpec("pf", fmus["CpfPathFollower"], {**controller, "v_r": V_R}, feedthrough=True)),
                  tuple(conns),
                  record=(("vehicle", "x"), ("vehicle", "y"), ("vehicle", "z"), ("pf", "gamma"),
                          ("pf", "e_norm"), ("pf", "eta"), ("pf", "force_x")))


def mismatched_model() -> dict:
    return {s.name: s.default * MISMATCH[s.name] for s in P.VEHICLE_PARAMS if s.name in MISMATCH}


@pytest.fixture(scope="module")
def env(fmu_paths, build_dir):
    extract = Path(build_dir) / "extracted"
    models = {fmu_paths[n]: load_model(fmu_paths[n], extract) for n in ("CpfAuv", *SPLIT_NAMES)}
    return fmu_paths, models, extract


@pytest.fixture(scope="module")
def runs(env):
    fmus, models, extract = env
    values = auv1_parameters()
    out = {}
    for h in (H_COARSE, H_FINE):
        out["composite", h] = run(composite_system(fmus["CpfAuv"], values), h, STOP, models, extract)
        out["split", h] = run(split_system(fmus, values), h, STOP, models, extract)
    out["mismatch", H_COARSE] = run(split_system(fmus, values, mismatched_model()), H_COARSE, STOP, models, extract)
    return out


def _position(cols, inst):
    return np.stack([cols[f"{inst}.x"], cols[f"{inst}.y"], cols[f"{inst}.z"]], axis=1)


# -- the FMUs are standard and say what the contract says ----------------------------------

@pytest.mark.parametrize("name", SPLIT_NAMES)
def test_fmpy_validate_finds_no_problems(fmu_paths, name):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu_paths[name])) == []


def test_variables_are_the_contract(fmu_paths):
    from fmpy import read_model_description
    contract_in, contract_out = set(split.CONTRACT_INPUT_NAMES), set(split.CONTRACT_OUTPUT_NAMES)
    vehicle_params = {s.name for s in P.VEHICLE_PARAMS}

    def by(name):
        md = read_model_description(str(fmu_paths[name]), validate=True)
        assert md.coSimulation.modelIdentifier == name
        variables = {v.name: v for v in md.modelVariables}
        assert all(v.type == "Real" and v.variability == "continuous"
                   for v in md.modelVariables if v.causality in ("input", "output"))
        assert all(v.initial == "exact" for v in md.modelVariables if v.causality == "output")
        return lambda c: {n for n, v in variables.items() if v.causality == c}

    veh = by("CpfVehicle")
    assert veh("input") == contract_in and veh("output") == contract_out | {"current_n", "current_e"}
    current = {s.name for s in ENV.CURRENT_PARAMS} | {"current_seed"}
    assert veh("parameter") == VEHICLE_NAMES | current
    pf = by("CpfPathFollower")
    assert pf("input") == contract_out | {"v_r"}
    assert pf("output") == contract_in | {"gamma", "gamma_dot", "eta", "e_x", "e_y", "e_z", "e_norm",
                                          "x_nav", "y_nav", "z_nav", "cross_track", "path_leg"}
    assert pf("parameter") == (vehicle_params | {s.name for s in P.PATH_PARAMS} | {s.name for s in P.CONTROL_PARAMS}
                               | {"pf_type", "init_gamma", "init_gamma_closest", "init_x", "init_y", "init_z",
                                  "init_eta", "internal_step"} | {n for n, _, _, _ in P.PATH_CHOICES}
                               | {s.name for s in ENV.NAV_PARAMS} | {"nav_seed"})


# -- split vs composite ----------------------------------------------------------------------

def test_split_equals_composite_up_to_the_sampling_effect(runs):
    report = {}
    for h in (H_COARSE, H_FINE):
        c, s = runs["composite", h], runs["split", h]
        t = c["time"]
        assert len(t) == len(s["time"]) == round(STOP / h) + 1
        dp = np.linalg.norm(_position(c, "auv") - _position(s, "vehicle"), axis=1)
        de = np.abs(c["auv.e_norm"] - s["pf.e_norm"])
        late = t >= TRANSIENT
        report[h] = dict(D=float(dp.max()), t_D=float(t[dp.argmax()]), E=float(de.max()), D_late=float(dp[late].max()),
                         E_late=float(de[late].max()), gamma=float(np.abs(c["auv.gamma"] - s["pf.gamma"]).max()), e_end=(float(c["auv.e_norm"][-1]), float(s["pf.e_norm"][-1])))
        # Type II: gamma(t) = gamma(0) + v_r t in both, the sampled controller changes nothing there.
        assert report[h]["gamma"] < 1e-9
        assert s["pf.eta"].max() == 0.0
        assert report[h]["t_D"] < 5.0           # the difference is made in the start transient...
        assert report[h]["D_late"] < 1e-4      # ...and dies out with it (measured 2.4e-6 / 1.1e-6 m)
        assert report[h]["E_late"] < 1e-6      # (measured 1.5e-9 / 9.4e-10 m)
    print("\nsplit vs composite:", {h: {k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in r.items()}
                                    for h, r in report.items()})
    coarse, fine = report[H_COARSE], report[H_FINE]
    # Measured 3.87e-2 / 1.58e-2 m (position) and 2.93e-2 / 1.08e-2 m (|e|): a few cm in a 9 m transient.
    assert coarse["D"] < 0.05 and fine["D"] < 0.02
    assert coarse["E"] < 0.04 and fine["E"] < 0.015
    # First order in h (with a visible h^2 part, see the module docstring): halving h divides the
    # difference by 2.45 (position) and 2.72 (|e|); a second-order effect would give 4.
    for key in ("D", "E"):
        assert 2.0 < coarse[key] / fine[key] < 3.0, (key, coarse[key] / fine[key])


def test_split_at_the_composite_step_is_unstable(env):
    """h = 0.1 s, fine for the composite, is beyond 2 J_xx / k_z = 0.05 s for the sampled controller."""
    fmus, models, extract = env
    with pytest.raises(FmuError, match="not finite"):
        run(split_system(fmus, auv1_parameters()), 0.1, 5.0, models, extract)


def test_type_i_split_is_first_order_in_h(env):
    """Type I: eta' = -alpha3 - k_eta eta, integrated by the controller over the step with the
    vehicle state held.  Unlike Type II the sampling effect does not die out: the steady state
    has eta = -alpha3 / k_eta != 0 (the PF law drives the vehicle at v_L = 0.5 and the target
    follows it: composite gamma_dot = v_r + eta = 0.4927 for v_r = 1/3), and alpha3 evaluated on
    a held vehicle state while gamma moves is biased by O(h).  Measured at 30 s (settled since
    ~15 s): eta 0.15930 composite, 0.15262 split (h = 0.02), d eta = 6.68e-3 (h = 0.02),
    3.19e-3 (h = 0.01); so gamma drifts apart linearly in time, d gamma(30 s) = 0.913, 0.442."""
    fmus, models, extract = env
    values, stop, d_eta, d_gamma = {**auv1_parameters(), "pf_type": 1}, 30.0, {}, {}
    for h in (H_COARSE, H_FINE):
        c = run(composite_system(fmus["CpfAuv"], values), h, stop, models, extract)
        s = run(split_system(fmus, values), h, stop, models, extract)
        assert np.abs(s["pf.eta"]).max() > 0.1  # Type I is really on
        settled = c["time"] >= 20.0
        assert np.ptp(c["auv.eta"][settled]) < 1e-3 and np.ptp(s["pf.eta"][settled]) < 1e-3
        d_eta[h] = abs(c["auv.eta"][-1] - s["pf.eta"][-1])
        d_gamma[h] = abs(c["auv.gamma"][-1] - s["pf.gamma"][-1])
        print(f"\nType I, h = {h}: eta(30 s) {c['auv.eta'][-1]:.5f} / {s['pf.eta'][-1]:.5f}, "
              f"|d gamma(30 s)| = {d_gamma[h]:.3g}, |e| {c['auv.e_norm'][-1]:.4f} / {s['pf.e_norm'][-1]:.4f}")
    assert d_eta[H_COARSE] < 0.01 and d_gamma[H_COARSE] < 1.2
    assert 1.8 < d_eta[H_COARSE] / d_eta[H_FINE] < 2.3      # first order: measured 2.09
    assert 1.8 < d_gamma[H_COARSE] / d_gamma[H_FINE] < 2.3  # measured 2.07


# -- controller model mismatch: ISS ------------------------------------------------------------

def test_model_mismatch_grows_the_error_ball_but_it_stays_bounded(runs):
    matched, off = runs["split", H_COARSE], runs["mismatch", H_COARSE]
    t = off["time"]
    late = t >= TRANSIENT
    e_matched, e_off = matched["pf.e_norm"][late], off["pf.e_norm"][late]
    last, before = t >= STOP - 50.0, (t >= STOP - 100.0) & (t < STOP - 50.0)
    print(f"\nPF error ball after {TRANSIENT:.0f} s: matched {e_matched.max():.4f} m, "
          f"M, J +20 % / damping -30 % {e_off.min():.4f}..{e_off.max():.4f} m")
    assert np.all(np.isfinite(off["pf.e_norm"]))
    assert e_off.min() > e_matched.max() + 0.05   # measured 0.4152 against 0.3458 m
    assert e_off.max() < 2.0                      # bounded (ISS)
    # not growing: the last 50 s stay within the 50 s before them
    assert off["pf.e_norm"][last].max() <= off["pf.e_norm"][before].max() + 1e-4
    # Mechanism: the ball is set by the model's M in the design (phi = nu - v_L a + k_e M^-1 e - delta
    # ~ 0 gives e ~ M (delta + ...) / k_e), so it scales with the model mass (x 1.2007 measured);
    # the un-cancelled damping adds < 1 mm at 0.1 m/s.
    assert e_off.mean() / e_matched.mean() == pytest.approx(1.2, rel=0.01)


class _QueueSignals:
    """The Signals of two parts in two threads of this process (cpf node uses Zenoh)."""

    def __init__(self):
        import queue
        self._queues: dict = {}
        self._make = queue.Queue

    def _queue(self, group):
        return self._queues.setdefault(group, self._make())

    def export(self, step, group, values):
        self._queue(group).put((step, list(values)))

    def fetch(self, step, group):
        got_step, values = self._queue(group).get(timeout=10.0)
        assert got_step == step
        return values


def test_vehicle_and_follower_in_two_parts_equal_the_whole(env):
    """The vehicle FMU in one part, its path follower in another (as on two `cpf node`s, e.g.
    a licence-bound vehicle on its own host): the parts exchange the contract signals each step
    and give the whole System's numbers exactly.  The vehicle's state outputs go out before the
    follower needs them; the forces come back before the vehicle's inputs are set."""
    import threading

    from cosim.engine.distributed import split_system as split_parts
    fmus, models, extract = env
    h, stop = 0.02, 10.0
    whole = split_system(fmus, auv1_parameters())
    expected = run(whole, h, stop, models, extract)
    parts = split_parts(whole, {"a": ["vehicle"], "b": ["pf"]})
    assert [g.instance for g in parts["a"].exports] == ["vehicle"] and not parts["a"].exports[0].through
    assert [(g.instance, g.through) for g in parts["b"].exports] == [("pf", True)]
    signals, rows, events, errors = _QueueSignals(), {}, {"a": [], "b": []}, []

    def host(name):
        rows[name] = _Rows()
        options = MasterOptions(step=h, stop_time=stop, extract_dir=extract, progress=False,
                                trace=lambda e, i, k: events[name].append((e, i)) if k == 3 else None)
        master = Master(parts[name], options, None, rows[name], models, signals=signals)
        try:
            master.setup()
            master.run()
        except BaseException as exc:  # reported by the main thread
            errors.append(exc)
        finally:
            master.close()

    threads = [threading.Thread(target=host, args=(n,)) for n in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    assert events["a"] == [("read", "vehicle"), ("export", "vehicle"), ("import", "pf"), ("set", "vehicle"),
                           ("step", "vehicle")]
    assert events["b"] == [("import", "vehicle"), ("set", "pf"), ("read", "pf"), ("export", "pf"), ("step", "pf")]
    a, b = np.array(rows["a"].rows), np.array(rows["b"].rows)
    for j, (inst, var) in enumerate(parts["a"].record):
        assert np.array_equal(a[:, j + 1], expected[f"{inst}.{var}"]), var
    for j, (inst, var) in enumerate(parts["b"].record):
        assert np.array_equal(b[:, j + 1], expected[f"{inst}.{var}"]), var
