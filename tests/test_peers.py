"""The paper fleet's six FMUs in two other masters, libcosim and Ecos, wired directly (links
always up) and as an exported SSP package: the same gamma, gamma_dot and e_norm as `cpf run`
of the equivalent scenario (no delay, no outage, run.coupling = "jacobi"), to 1e-9.

What differs, and why (docs/other-masters.md): row 0 of gamma_dot (the hosts' initialisation sets v_r before they sample; our master samples the AUV first), and
Ecos's v_r (read after the step's inputs are set: one step ahead of ours, which is read when
the AUVs take it).
"""
from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.peers.direct import equivalent_overrides

pytestmark = pytest.mark.slow
# The other masters run when installed (the test extra installs them; CI does).
MASTERS = [m for m, module in (("libcosim", "libcosimpy"), ("ecos", "ecospy")) if importlib.util.find_spec(module)]
ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-fig5.toml"
STOP = ("--set", "run.stop_time=100.0")
VEHICLES = ("auv1", "auv2", "auv3")
COMPARED = [f"{v}.{var}" for v in VEHICLES for var in ("gamma", "gamma_dot", "e_norm")]


def overrides() -> list[str]:
    raw = tomllib.loads(SCENARIO.read_text())
    return [arg for o in equivalent_overrides(raw) for arg in ("--set", o)]


def table(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


@pytest.fixture(scope="module")
def ours(cpf, tmp_path_factory) -> dict[str, np.ndarray]:
    out = tmp_path_factory.mktemp("ours")
    run = cpf("run", str(SCENARIO), *STOP, *overrides(), "--no-plots", out=out)
    assert run.returncode == 0, run.stderr
    return run.results()


@pytest.fixture(scope="module")
def package(cpf, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ssp") / "paper.ssp"
    run = cpf("export-ssp", str(SCENARIO), "--out", str(path), *STOP)
    assert run.returncode == 0, run.stderr
    assert "direct connections" in run.stderr
    return path


def peer(master: str, source: Path, out: Path, build_dir: Path, *extra: str) -> dict[str, np.ndarray]:
    proc = subprocess.run([sys.executable, "-m", "cosim.peers", master, str(source), "--out", str(out),
                           "--build-dir", str(build_dir), *extra], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return table(out)


@pytest.mark.parametrize("master", MASTERS)
@pytest.mark.parametrize("wiring", ["direct", "ssp"])
def test_the_paper_fleet_in_another_master_flies_as_cpf_run_does(master, wiring, ours, package, build_dir,
                                                                 tmp_path) -> None:
    if wiring == "direct":
        theirs = peer(master, SCENARIO, tmp_path / "r.csv", build_dir, *STOP)
    else:
        theirs = peer(master, package, tmp_path / "r.csv", build_dir, "--step", "0.1")
    assert len(theirs["time"]) == len(ours["time"]) == 1001
    np.testing.assert_array_equal(theirs["time"], ours["time"])
    for name in COMPARED:
        first = 1 if name.endswith("gamma_dot") else 0
        np.testing.assert_allclose(theirs[name][first:], ours[name][first:], rtol=0, atol=1e-9, err_msg=name)
    for v in VEHICLES:   # the hosts' initialisation set v_r = f(gamma(0)) before their first sample
        assert theirs[f"{v}.gamma_dot"][0] == pytest.approx(ours[f"{v}_coord.v_r"][0], abs=1e-12)
    for v in VEHICLES:
        v_r, ours_v_r = theirs[f"{v}_coord.v_r"], ours[f"{v}_coord.v_r"]
        if master == "libcosim":
            np.testing.assert_allclose(v_r[1:], ours_v_r[1:], rtol=0, atol=1e-9)
        else:   # Ecos samples v_r after setting the step's gammas: the value our AUVs take a step later
            np.testing.assert_allclose(v_r[:-1], ours_v_r[1:], rtol=0, atol=1e-9)
    # and the fleet coordinates: the gammas' spread shrinks (consensus, links always up)
    spread = np.ptp([theirs[f"{v}.gamma"] for v in VEHICLES], axis=0)
    assert spread[-1] < 0.1 * spread[0]


def test_the_exported_ssd_is_valid_ssp_1_0(package) -> None:
    from lxml import etree
    import fmpy
    schemas = Path(fmpy.__file__).parent / "ssp" / "schema"
    ssd_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureDescription.xsd")))
    ssv_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureParameterValues.xsd")))
    with zipfile.ZipFile(package) as z:
        names = set(z.namelist())
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
    assert ssd_schema.validate(ssd), ssd_schema.error_log
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    sets = ssd.findall(".//ssv:ParameterSet", ns)
    assert len(sets) == 6
    for pset in sets:   # inline sets are only checked laxly by the SSD schema: check them on their own
        assert ssv_schema.validate(etree.ElementTree(pset)), ssv_schema.error_log
    components = ssd.findall(".//ssd:Component", ns)
    assert sorted(c.get("name") for c in components) == sorted([*VEHICLES, *(f"{v}_coord" for v in VEHICLES)])
    assert {c.get("source") for c in components} <= names == {"SystemStructure.ssd", "resources/CpfAuv.fmu",
                                                             "resources/CpfCoordination.fmu"}
    links = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.findall(".//ssd:Connection", ns)}
    assert ("auv2", "gamma", "auv1_coord", "nbr1_gamma") in links and ("auv1_coord", "v_r", "auv1", "v_r") in links
    assert len(links) == 10   # 3 x (gamma -> own law, v_r -> vehicle) + the 4 directed neighbour links
    assert "direct connections" in ssd.find("ssd:System", ns).get("description")


def test_export_ssp_of_a_bad_scenario_is_exit_2_and_writes_nothing(cpf, tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text().replace("[coordination]", "[coordination]\nspeeed = 1.0"))
    out = tmp_path / "x.ssp"
    run = cpf("export-ssp", str(bad), "--out", str(out))
    assert run.returncode == 2 and "speeed" in run.stderr and str(bad) in run.stderr
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def _repackage(package: Path, out: Path, ssd: bytes | None = None, drop: str | None = None) -> Path:
    with zipfile.ZipFile(package) as src, zipfile.ZipFile(out, "w") as dst:
        for name in src.namelist():
            if name == drop:
                continue
            dst.writestr(name, ssd if (name == "SystemStructure.ssd" and ssd is not None) else src.read(name))
    return out


@pytest.mark.parametrize("case, element, what", [
    ("malformed", "SystemStructure.ssd", "not well-formed XML"),
    ("missing fmu", "ssd:Component 'auv1_coord'", "'resources/CpfCoordination.fmu' is not in the package"),
    ("unknown connector", "ssd:Connection auv2.gamma -> auv1_coord.nbr1_gama", "'nbr1_gama' is not a variable"),
    ("unknown element", "ssd:Connection auv9.gamma -> auv1_coord.nbr1_gamma", "no element named 'auv9'"),
])
@pytest.mark.skipif("libcosim" not in MASTERS, reason="needs libcosimpy")
def test_a_bad_ssp_is_exit_2_naming_the_file_and_element(case, element, what, package, build_dir, tmp_path) -> None:
    ssd = zipfile.ZipFile(package).read("SystemStructure.ssd")
    bad = tmp_path / "bad.ssp"
    if case == "malformed":
        _repackage(package, bad, ssd[:-40])
    elif case == "missing fmu":
        _repackage(package, bad, drop="resources/CpfCoordination.fmu")
    elif case == "unknown connector":
        _repackage(package, bad, ssd.replace(b'endElement="auv1_coord" endConnector="nbr1_gamma"',
                                             b'endElement="auv1_coord" endConnector="nbr1_gama"'))
    else:
        _repackage(package, bad, ssd.replace(b'startElement="auv2" startConnector="gamma" endElement="auv1_coord"',
                                             b'startElement="auv9" startConnector="gamma" endElement="auv1_coord"'))
    out = tmp_path / "r.csv"
    proc = subprocess.run([sys.executable, "-m", "cosim.peers", "libcosim", str(bad), "--step", "0.1",
                           "--out", str(out), "--build-dir", str(build_dir)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f"{bad}: {element}: " in proc.stderr and what in proc.stderr, proc.stderr
    assert not out.exists()
