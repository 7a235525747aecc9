"""The hand-written C vehicle FMU (fmus/external/cvehicle/cvehicle.c), built with gcc here as
Co-Simulation and as Model Exchange: standard FMI 2.0 (fmpy's validator), the physics its
documentation promises (checked against closed forms and against an independent NED/FRD
integration that uses the documented conversions), ME and CS agreeing, and errors that a
master can report (status fmi2Error plus a logger message).

Conventions of the FMU (see cvehicle.c): ENU inertial frame, body forward-port-up (FLU),
attitude as ZYX angles in degrees of R_ENU_FLU = Rz(psi) Ry(theta) Rx(phi); to NED/FRD:
roll = phi, pitch = -theta, yaw = 90 deg - psi.
"""
from __future__ import annotations

import math
import zipfile
from ctypes import POINTER, c_double
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu
from scipy.integrate import quad, solve_ivp
from scipy.optimize import fsolve

from fmus.external.build_c import MODEL_IDENTIFIERS, build_c_vehicle, variables
from fmus.physics import vehicle as ned

OUTPUTS = ("pos_e", "pos_n", "pos_u", "phi_deg", "theta_deg", "psi_deg",
           "vel_x", "vel_y", "vel_z", "rate_x", "rate_y", "rate_z")
# ME (CVode, rtol 1e-10) against CS (RK4, internal_step 0.01 s) over 60 s of a 3-D manoeuvre:
# measured max differences 1.0e-7 m, 2.4e-7 deg, 3.1e-9 m/s, 1.1e-9 rad/s.
ME_CS_TOL = {"pos": 1e-5, "deg": 1e-5, "vel": 1e-7, "rate": 1e-7}


def _py(f):
    """The plain-Python body of a (possibly numba-jitted) project function: no compile here."""
    return getattr(f, "py_func", f)


quat_to_rot_ned = _py(ned.quat_to_rot)
euler_to_quat_ned = _py(ned.euler_to_quat)
rot_to_euler_ned = _py(ned.rot_to_euler)


# ------------------------------------------------------------------------------------------
# fixtures
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("cvehicle")
    return {kind: build_c_vehicle(out, kind) for kind in ("cs", "me")}


@pytest.fixture(scope="session")
def unzipped(c_fmus, tmp_path_factory) -> dict[str, Path]:
    """Extracted once, into pytest's temp folder (fmpy would leave copies in /tmp)."""
    return {kind: Path(extract(str(p), unzipdir=str(tmp_path_factory.mktemp(f"x_{kind}"))))
            for kind, p in c_fmus.items()}


@pytest.fixture(scope="session")
def defaults() -> dict[str, float]:
    return {v.name: v.start for v in variables() if v.role in ("PARAM", "PARAM_CS")}


def simulate(unzipped, kind: str, start_values: dict, stop: float = 60.0, interval: float = 0.1,
             rtol: float = 1e-10):
    kwargs = dict(start_values=start_values, stop_time=stop, output_interval=interval, output=list(OUTPUTS))
    if kind == "me":
        kwargs.update(solver="CVode", relative_tolerance=rtol)
    return simulate_fmu(str(unzipped[kind]), **kwargs)


class LoggedFmu:
    """An fmpy FMU2Slave / FMU2Model with its own logger callback that keeps every message.

    No fmpy.logging.addLoggerProxy here: that proxy keeps ONE process-wide Python logger (a
    static in fmpy's logging library; the last registration wins for every FMU in the
    process, fmpy's default printer included). The C vehicle hands the logger a fully
    formatted message ('%' escaped as '%%') with no variadic arguments, so a plain ctypes
    callback sees the whole text."""

    def __init__(self, unzipdir: Path, kind: str, name: str = "vehicle3"):
        md = read_model_description(str(unzipdir))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU2Slave if kind == "cs" else FMU2Model
        self.fmu = cls(guid=md.guid, unzipDirectory=str(unzipdir),
                       modelIdentifier=MODEL_IDENTIFIERS[kind], instanceName=name)
        self.messages: list[tuple[str, int, str, str]] = []

        def logger(env, instance, status, category, message):
            self.messages.append((instance.decode(), status, category.decode(),
                                  message.decode().replace("%%", "%")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb = cb  # keep the ctypes callbacks alive
        self.fmu.instantiate(callbacks=cb)

    def set(self, **values: float) -> None:
        self.fmu.setReal([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def init(self, **values: float) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.set(**values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def errors(self) -> list[str]:
        return [m for (_, status, _, m) in self.messages if status >= 3]

    def close(self) -> None:
        self.fmu.freeInstance()


@pytest.fixture
def logged(unzipped):
    made = []

    def make(kind: str, name: str = "vehicle3") -> LoggedFmu:
        f = LoggedFmu(unzipped[kind], kind, name)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()


# ------------------------------------------------------------------------------------------
# closed forms
# ------------------------------------------------------------------------------------------

def riccati(mass: float, d_lin: float, d_quad: float, force: float):
    """m x' = F - d_l x - d_q x|x|, x(0) = 0: steady value and x(t) in closed form."""
    sign, f = (1.0, force) if force >= 0 else (-1.0, -force)
    a = (-d_lin + math.sqrt(d_lin ** 2 + 4 * d_quad * f)) / (2 * d_quad)   # root > 0
    b = (-d_lin - math.sqrt(d_lin ** 2 + 4 * d_quad * f)) / (2 * d_quad)   # root < 0
    k = d_quad * (a - b) / mass

    def x(t):
        e = np.exp(-k * np.asarray(t))
        return sign * a * (1 - e) / (1 - (a / b) * e)

    return sign * a, x


def wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def rot_enu_flu(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi), angles in radians (the FMU's documented convention)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    Rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    Ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    Rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return Rz @ Ry @ Rx


# ------------------------------------------------------------------------------------------
# standard conformance and the interface
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["cs", "me"])
def test_fmpy_validate_finds_no_problems(c_fmus, kind):
    assert validate_fmu(str(c_fmus[kind])) == []


def test_build_is_skipped_when_current_and_redone_when_stale(c_fmus):
    import os
    fmu = c_fmus["cs"]
    stamp = fmu.stat().st_mtime_ns
    assert build_c_vehicle(fmu.parent, "cs") == fmu and fmu.stat().st_mtime_ns == stamp
    os.utime(fmu, (0, 0))                      # older than the sources: rebuilt
    assert build_c_vehicle(fmu.parent, "cs") == fmu and fmu.stat().st_mtime_ns > stamp
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as zf:
        assert sorted(zf.namelist()) == ["binaries/linux64/CVehicleCS.so", "modelDescription.xml"]


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_interface_names_units_and_kind(c_fmus, kind):
    md = read_model_description(str(c_fmus[kind]))
    assert md.fmiVersion == "2.0"
    assert (md.coSimulation is not None) == (kind == "cs")
    assert (md.modelExchange is not None) == (kind == "me")
    by = {v.name: v for v in md.modelVariables}
    expected = {"thrust": ("input", "N"), "tau_roll": ("input", "N.m"), "tau_pitch": ("input", "N.m"),
                "tau_yaw": ("input", "N.m"),
                **{n: ("output", "m") for n in ("pos_e", "pos_n", "pos_u")},
                **{n: ("output", "deg") for n in ("phi_deg", "theta_deg", "psi_deg")},
                **{n: ("output", "m/s") for n in ("vel_x", "vel_y", "vel_z")},
                **{n: ("output", "rad/s") for n in ("rate_x", "rate_y", "rate_z")}}
    for name, (causality, unit) in expected.items():
        assert (by[name].causality, by[name].unit) == (causality, unit), name
    assert sorted(v.name for v in md.modelVariables if v.causality in ("input", "output")) == sorted(expected)
    assert ("internal_step" in by) == (kind == "cs")
    if kind == "me":
        assert md.numberOfContinuousStates == 13 and md.numberOfEventIndicators == 0
        assert [d.variable.derivative.name for d in md.derivatives] == [
            "pos_e", "pos_n", "pos_u", "quat_w", "quat_x", "quat_y", "quat_z",
            "vel_x", "vel_y", "vel_z", "rate_x", "rate_y", "rate_z"]
    # no direct feed-through: a master may evaluate the vehicle before its controller
    if kind == "cs":
        assert all(u.dependencies == [] for u in md.outputs)
    assert "East-North-Up" in md.description and "yaw = 90 deg - psi" in md.description


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_start_values_in_xml_match_the_c_code(logged, kind):
    """The XML is generated from the C table; read every start value back through its value
    reference, and the initial outputs from the initial-condition parameters."""
    f = logged(kind)
    settable = [v for v in f.md.modelVariables if v.start is not None]
    assert len(settable) >= 38
    assert f.fmu.getReal([v.valueReference for v in settable]) == [float(v.start) for v in settable]
    f.init(pos_e0=1.0, pos_n0=-2.0, pos_u0=-3.0, phi0_deg=10.0, theta0_deg=-20.0, psi0_deg=135.0,
           vel_x0=0.5, vel_y0=0.1, vel_z0=-0.2, rate_x0=0.01, rate_y0=0.02, rate_z0=0.03)
    got = f.get(*OUTPUTS)
    assert got == pytest.approx([1.0, -2.0, -3.0, 10.0, -20.0, 135.0, 0.5, 0.1, -0.2, 0.01, 0.02, 0.03], abs=1e-12)


# ------------------------------------------------------------------------------------------
# physics
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["cs", "me"])
def test_surge_under_constant_thrust_matches_the_closed_form(unzipped, defaults, kind):
    """Heading psi = 90 deg (North in ENU): the vehicle moves North only. Steady surge solves
    dl_x u + dq_x u|u| = thrust; u(t) and the distance travelled follow the Riccati solution."""
    p, thrust = defaults, 10.0
    u_ss, u = riccati(p["m"] + p["ma_x"], p["dl_x"], p["dq_x"], thrust)
    assert u_ss == pytest.approx(1.7071, abs=1e-3)  # the documented number
    r = simulate(unzipped, kind, {"thrust": thrust, "psi0_deg": 90.0})
    t = r["time"]
    assert t[-1] == pytest.approx(60.0)
    assert r["vel_x"][-1] == pytest.approx(u_ss, rel=1e-9)
    assert np.max(np.abs(r["vel_x"] - u(t))) < 1e-7
    assert r["pos_n"][-1] == pytest.approx(quad(u, 0.0, 60.0, epsabs=1e-12)[0], abs=1e-6)
    assert np.max(np.abs(r["pos_e"])) < 1e-9 and np.max(np.abs(r["pos_u"])) < 1e-12
    assert np.all(r["psi_deg"] == pytest.approx(90.0, abs=1e-9))
    for name in ("vel_y", "vel_z", "rate_x", "rate_y", "rate_z", "phi_deg", "theta_deg"):
        assert np.max(np.abs(r[name])) < 1e-9, name


@pytest.mark.parametrize("kind", ["cs", "me"])
@pytest.mark.parametrize("tau", [0.5, -0.5])
def test_yaw_torque_gives_the_analytic_yaw_rate(unzipped, defaults, kind, tau):
    """tau_yaw > 0 turns to port (counter-clockwise from above, psi grows): steady rate solves
    dl_rz r + dq_rz r|r| = tau_yaw, and psi(t) - psi0 = integral of r(t)."""
    p = defaults
    r_ss, rate = riccati(p["I_z"] + p["ia_z"], p["dl_rz"], p["dq_rz"], tau)
    res = simulate(unzipped, kind, {"tau_yaw": tau, "psi0_deg": 30.0})
    t = res["time"]
    assert res["rate_z"][-1] == pytest.approx(r_ss, rel=1e-9)
    assert np.sign(res["rate_z"][-1]) == np.sign(tau)
    assert np.max(np.abs(res["rate_z"] - rate(t))) < 1e-7
    psi = 30.0 + np.degrees([quad(rate, 0.0, ti, epsabs=1e-12)[0] for ti in t[::50]])
    assert np.max(np.abs(wrap_deg(res["psi_deg"][::50] - psi))) < 1e-5
    for name in ("pos_e", "pos_n", "pos_u", "vel_x", "phi_deg", "theta_deg"):
        assert np.max(np.abs(res[name])) < 1e-9, name


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_turning_circle_in_enu(unzipped, defaults, kind):
    """Thrust plus yaw torque: after the transient, (u, v, r) is the steady state of the coupled
    surge-sway equations (Coriolis -omega x M nu) and the ENU track is a circle of radius
    |V| / r, turning counter-clockwise, whose centre p + (1/r) z x V does not move."""
    p, thrust, tau = defaults, 10.0, 0.5
    mx, my = p["m"] + p["ma_x"], p["m"] + p["ma_y"]
    r_ss, _ = riccati(p["I_z"] + p["ia_z"], p["dl_rz"], p["dq_rz"], tau)

    def balance(z):
        u, v = z
        return [r_ss * my * v - p["dl_x"] * u - p["dq_x"] * u * abs(u) + thrust,
                -r_ss * mx * u - p["dl_y"] * v - p["dq_y"] * v * abs(v)]

    u_ss, v_ss = fsolve(balance, [1.5, -0.1], xtol=1e-14)
    res = simulate(unzipped, kind, {"thrust": thrust, "tau_yaw": tau})
    assert res["vel_x"][-1] == pytest.approx(u_ss, rel=1e-8)
    assert res["vel_y"][-1] == pytest.approx(v_ss, rel=1e-7)
    assert v_ss < 0  # side-slips outwards (to starboard) in a port turn
    assert res["rate_z"][-1] == pytest.approx(r_ss, rel=1e-9)

    late = res["time"] >= 40.0
    psi = np.radians(res["psi_deg"][late])
    ve = np.cos(psi) * res["vel_x"][late] - np.sin(psi) * res["vel_y"][late]
    vn = np.sin(psi) * res["vel_x"][late] + np.cos(psi) * res["vel_y"][late]
    ce = res["pos_e"][late] - vn / r_ss
    cn = res["pos_n"][late] + ve / r_ss
    assert np.ptp(ce) < 1e-5 and np.ptp(cn) < 1e-5
    radius = np.hypot(res["pos_e"][late] - ce.mean(), res["pos_n"][late] - cn.mean())
    assert radius == pytest.approx(math.hypot(u_ss, v_ss) / r_ss, rel=1e-6)
    # counter-clockwise: the bearing from the centre grows
    bearing = np.unwrap(np.arctan2(res["pos_n"][late] - cn.mean(), res["pos_e"][late] - ce.mean()))
    assert np.all(np.diff(bearing) > 0)


MANOEUVRE = {"thrust": 8.0, "tau_roll": 0.02, "tau_pitch": -0.3, "tau_yaw": 0.4,
             "pos_e0": 5.0, "pos_n0": -3.0, "pos_u0": -10.0,
             "phi0_deg": 5.0, "theta0_deg": -10.0, "psi0_deg": 160.0,
             "vel_x0": 1.0, "vel_y0": 0.05, "vel_z0": -0.05, "rate_x0": 0.1, "rate_y0": -0.05, "rate_z0": 0.1}


def test_enu_velocity_is_the_body_velocity_rotated_by_the_reported_angles(unzipped):
    """d/dt (pos_e, pos_n, pos_u) = Rz(psi) Ry(theta) Rx(phi) (vel_x, vel_y, vel_z), with the
    reported angles: checked by central differences on a fine output grid (3-D manoeuvre)."""
    res = simulate(unzipped, "cs", MANOEUVRE, stop=20.0, interval=0.001)
    t = res["time"]
    pos = np.column_stack([res["pos_e"], res["pos_n"], res["pos_u"]])
    dpos = (pos[2:] - pos[:-2]) / (t[2:] - t[:-2])[:, None]
    worst = 0.0
    for i in range(1, len(t) - 1, 97):
        R = rot_enu_flu(*np.radians([res["phi_deg"][i], res["theta_deg"][i], res["psi_deg"][i]]))
        v = R @ np.array([res["vel_x"][i], res["vel_y"][i], res["vel_z"][i]])
        worst = max(worst, float(np.max(np.abs(v - dpos[i - 1]))))
    assert worst < 1e-5
    assert np.ptp(res["theta_deg"]) > 20 and np.ptp(res["phi_deg"]) > 5  # really 3-D


def _ned_frd_reference(p: dict, sv: dict, t_eval: np.ndarray) -> dict[str, np.ndarray]:
    """The same vehicle written in NED / body FRD with the project's NED quaternion helpers,
    fed through the documented conversions; returns the FMU's variables converted back."""
    M = np.array([p["m"] + p["ma_x"], p["m"] + p["ma_y"], p["m"] + p["ma_z"]])
    J = np.array([p["I_x"] + p["ia_x"], p["I_y"] + p["ia_y"], p["I_z"] + p["ia_z"]])
    dl = np.array([p["dl_x"], p["dl_y"], p["dl_z"]])
    dq = np.array([p["dq_x"], p["dq_y"], p["dq_z"]])
    dlr = np.array([p["dl_rx"], p["dl_ry"], p["dl_rz"]])
    dqr = np.array([p["dq_rx"], p["dq_ry"], p["dq_rz"]])
    force = np.array([sv["thrust"], 0.0, 0.0])                                # X
    torque = np.array([sv["tau_roll"], -sv["tau_pitch"], -sv["tau_yaw"]])     # K, M, N
    q0 = euler_to_quat_ned(math.radians(sv["phi0_deg"]), -math.radians(sv["theta0_deg"]),
                           math.radians(90.0 - sv["psi0_deg"]))
    x0 = np.concatenate([[sv["pos_n0"], sv["pos_e0"], -sv["pos_u0"]], q0,
                         [sv["vel_x0"], -sv["vel_y0"], -sv["vel_z0"]],
                         [sv["rate_x0"], -sv["rate_y0"], -sv["rate_z0"]]])

    def f(_, x):
        q, nu, om = x[3:7], x[7:10], x[10:13]
        R = quat_to_rot_ned(q / np.linalg.norm(q))
        w, a, b, c = q
        dqt = 0.5 * np.array([-a * om[0] - b * om[1] - c * om[2], w * om[0] + b * om[2] - c * om[1],
                              w * om[1] + c * om[0] - a * om[2], w * om[2] + a * om[1] - b * om[0]])
        dnu = (-np.cross(om, M * nu) - (dl + dq * np.abs(nu)) * nu + force) / M
        dom = (-np.cross(om, J * om) - (dlr + dqr * np.abs(om)) * om + torque) / J
        return np.concatenate([R @ nu, dqt, dnu, dom])

    sol = solve_ivp(f, (0.0, t_eval[-1]), x0, t_eval=t_eval, method="DOP853", rtol=1e-11, atol=1e-11)
    assert sol.success
    x = sol.y
    angles = np.array([rot_to_euler_ned(quat_to_rot_ned(x[3:7, k] / np.linalg.norm(x[3:7, k])))
                       for k in range(x.shape[1])])
    roll, pitch, yaw = np.degrees(angles.T)
    return {"pos_e": x[1], "pos_n": x[0], "pos_u": -x[2],
            "phi_deg": roll, "theta_deg": -pitch, "psi_deg": wrap_deg(90.0 - yaw),
            "vel_x": x[7], "vel_y": -x[8], "vel_z": -x[9],
            "rate_x": x[10], "rate_y": -x[11], "rate_z": -x[12]}


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_documented_ned_frd_conversions_reproduce_the_fmu(unzipped, defaults, kind):
    """What the mapping layer will do: convert the inputs and initial conditions to NED/FRD,
    integrate there, convert back with north = pos_n, down = -pos_u, roll = phi,
    pitch = -theta, yaw = 90 deg - psi, (u, v, w) = (vel_x, -vel_y, -vel_z), (p, q, r) =
    (rate_x, -rate_y, -rate_z), (X, K, M, N) = (thrust, tau_roll, -tau_pitch, -tau_yaw)."""
    res = simulate(unzipped, kind, MANOEUVRE, stop=30.0, interval=0.5)
    ref = _ned_frd_reference(defaults, MANOEUVRE, res["time"])
    for name in OUTPUTS:
        diff = res[name] - ref[name]
        if name.endswith("_deg"):
            diff = wrap_deg(diff)
        assert np.max(np.abs(diff)) < 1e-5, name


def test_model_exchange_and_co_simulation_agree(unzipped):
    """Same source, two kinds: CVode (rtol 1e-10) on the ME FMU against RK4 with 0.01 s
    internal steps in the CS FMU, 60 s of a 3-D manoeuvre, every output every 0.1 s."""
    cs = simulate(unzipped, "cs", MANOEUVRE)
    me = simulate(unzipped, "me", MANOEUVRE)
    assert np.array_equal(cs["time"], me["time"])
    worst = {}
    for name in OUTPUTS:
        diff = cs[name] - me[name]
        if name.endswith("_deg"):
            diff = wrap_deg(diff)
        worst[name] = float(np.max(np.abs(diff)))
    print("ME vs CS max |difference|:", {k: f"{v:.1e}" for k, v in worst.items()})
    for name, d in worst.items():
        group = "pos" if name.startswith("pos") else "deg" if name.endswith("deg") else name.split("_")[0]
        assert d < ME_CS_TOL[group], (name, d)
    # fmpy's fixed-step Euler on the ME FMU (fmpy steps from output point to output point, so
    # the output interval is the step): first order, measured 1.5e-3 m at h = 1e-3 s
    # (7.3e-4 m at 5e-4 s)
    eu = simulate_fmu(str(unzipped["me"]), start_values=MANOEUVRE, stop_time=60.0, solver="Euler",
                      step_size=1e-3, output_interval=1e-3, output=list(OUTPUTS))
    assert np.allclose(eu["time"][::100], cs["time"], atol=1e-9)
    for name in ("pos_e", "pos_n", "pos_u"):
        assert np.max(np.abs(eu[name][::100] - cs[name])) < 3e-3, name


def test_co_simulation_lands_on_the_communication_point(logged):
    """Steps that are not multiples of internal_step land exactly at t + h and give the same
    trajectory (RK4 sub-steps of h/ceil(h/internal_step))."""
    a, b = logged("cs", "a"), logged("cs", "b")
    a.init(thrust=10.0, tau_yaw=0.3, internal_step=0.01)
    b.init(thrust=10.0, tau_yaw=0.3, internal_step=0.01)
    for k in range(300):                      # h = 1/30 s: 4 sub-steps of 1/120 s
        a.fmu.doStep(k / 30.0, 1.0 / 30.0)
    for k in range(100):                      # h = 0.1 s: 10 sub-steps of 0.01 s
        b.fmu.doStep(k / 10.0, 0.1)
    assert a.get(*OUTPUTS) == pytest.approx(b.get(*OUTPUTS), abs=1e-8)
    with pytest.raises(FMICallException):     # the master's clock must agree with the FMU's
        a.fmu.doStep(9.5, 0.1)
    assert "does not match the FMU time 10" in a.errors()[-1]


# ------------------------------------------------------------------------------------------
# errors a master must be able to report
# ------------------------------------------------------------------------------------------

def test_infinite_thrust_makes_do_step_fail_with_a_message(logged):
    f = logged("cs", "auv_c")
    f.init(thrust=10.0)
    for k in range(10):
        f.fmu.doStep(k * 0.1, 0.1)
    good = f.get(*OUTPUTS)
    f.set(thrust=math.inf)
    with pytest.raises(FMICallException) as err:
        f.fmu.doStep(1.0, 0.1)
    assert err.value.function == "fmi2DoStep" and err.value.status == 3
    (msg,) = f.errors()
    assert msg.startswith("fmi2DoStep: non-finite state at t = 1.01 s")
    assert "vel_x = " in msg and "input thrust = inf" in msg and "State kept at t = 1 s" in msg
    assert f.messages[-1][0] == "auv_c" and f.messages[-1][2] == "logStatusError"
    # the state of the last good internal step is kept, and the FMU refuses to go on
    assert f.get(*OUTPUTS) == good
    with pytest.raises(FMICallException):
        f.fmu.doStep(1.0, 0.1)
    assert "error state" in f.errors()[-1]


def test_zero_surge_mass_fails_at_the_first_step(logged, defaults):
    f = logged("cs")
    f.init(m=1.0, ma_x=-1.0, thrust=5.0)   # m + ma_x = 0; the FMU only warns at initialisation
    assert any(s == 1 and "m + ma_x = 0 (must be > 0)" in m for (_, s, _, m) in f.messages)
    with pytest.raises(FMICallException):
        f.fmu.doStep(0.0, 0.1)
    assert "non-finite state at t = 0.01 s" in f.errors()[-1]
    assert "m + ma_x = 0 (must be > 0)" in f.errors()[-1]


def test_model_exchange_reports_non_finite_derivatives(logged):
    f = logged("me")
    f.init(thrust=math.nan)
    f.fmu.enterContinuousTimeMode()
    f.fmu.setTime(2.5)
    x, dx = np.zeros(13), np.zeros(13)
    px, pdx = x.ctypes.data_as(POINTER(c_double)), dx.ctypes.data_as(POINTER(c_double))
    with pytest.raises(FMICallException) as err:
        f.fmu.getDerivatives(pdx, 13)
    assert err.value.function == "fmi2GetDerivatives"
    assert f.errors()[-1].startswith("fmi2GetDerivatives: non-finite derivative at t = 2.5 s: der(vel_x) = nan.")
    f.set(thrust=1.0)
    f.fmu.getDerivatives(pdx, 13)
    assert np.all(np.isfinite(dx)) and dx[7] == pytest.approx(1.0 / (18.0 + 0.81))
    f.fmu.getContinuousStates(px, 13)
    x[8] = math.inf
    f.fmu.setContinuousStates(px, 13)
    with pytest.raises(FMICallException):
        f.fmu.getDerivatives(pdx, 13)
    assert "non-finite state at t = 2.5 s: vel_y = inf" in f.errors()[-1]


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_bad_value_references_and_illegal_sets_are_errors(logged, kind):
    f = logged(kind)
    with pytest.raises(FMICallException):
        f.fmu.getReal([999])
    assert f.errors()[-1] == "fmi2GetReal: unknown value reference 999"
    with pytest.raises(FMICallException):
        f.fmu.setReal([f.vr["pos_e"]], [1.0])
    assert "pos_e (vr 10) is an output or local variable and cannot be set" in f.errors()[-1]
    with pytest.raises(FMICallException):
        f.fmu.getInteger([0])
    with pytest.raises(FMICallException):
        f.fmu.getBoolean([1])
    f.init()
    with pytest.raises(FMICallException):
        f.set(m=20.0)
    assert "parameter m (vr 100) is fixed" in f.errors()[-1]
    other = 40 if kind == "cs" else 134  # der(pos_e) exists only in ME, internal_step only in CS
    with pytest.raises(FMICallException):
        f.fmu.getReal([other])
    f.set(thrust=3.0)                     # inputs stay settable
    assert f.get("thrust") == [3.0]


def test_reset_restores_the_start_values(logged):
    f = logged("cs")
    f.init(thrust=10.0, psi0_deg=45.0)
    for k in range(20):
        f.fmu.doStep(k * 0.1, 0.1)
    f.fmu.reset()
    f.init()
    assert f.get("thrust", "psi_deg", "pos_e", "vel_x") == [0.0, 0.0, 0.0, 0.0]
