"""Fuzzing FMU files: the C vehicle FMU (fmus/external) with a malformed modelDescription.xml, a
wrong GUID, a missing binary, a binary that does not load, a damaged archive.

`cpf check-fmu` (cosim.check.check_fmu) never raises: its report says FAIL with each problem on
one line. A scenario that flies the FMU as a vehicle is rejected before the run, with one
ScenarioError naming the scenario, the key (vehicles.auv3.vehicle) and the FMU file; or, for a
harmless change, it loads. Slow: gcc builds the FMU, the scenario needs our FMUs' descriptions.
"""
from __future__ import annotations

import re
import tomllib
import zipfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cosim.config.errors import ConfigError
from tests.conftest import BUILD_DIR, ROOT
from tests.test_fuzz_mutations import assert_one_message, dumps, fuzz_settings
from tests.test_fuzz_scenario import catalog  # noqa: F401  (the fixture)

pytestmark = pytest.mark.slow
XML = "modelDescription.xml"
ATTRIBUTES = (b"guid", b"fmiVersion", b"modelIdentifier", b"valueReference", b"causality", b"name",
              b"variability", b"start")


@pytest.fixture(scope="module")
def c_vehicle() -> Path:
    from fmus.external.build_c import build_c_vehicle
    return Path(build_c_vehicle(BUILD_DIR / "external", "cs"))


def _xml_edits(draw, xml: bytes):
    how = draw(st.sampled_from(["truncate", "drop_attribute", "junk_attribute", "not_utf8", "guid",
                                "duplicate_variable", "unknown_element"]))
    if how == "truncate":
        at = draw(st.integers(0, len(xml) - 1))
        return how, xml[:at]
    if how in ("drop_attribute", "junk_attribute"):
        attr = draw(st.sampled_from(ATTRIBUTES))
        hits = [m.span() for m in re.finditer(rb'\s' + attr + rb'="[^"]*"', xml)]
        a, b = hits[draw(st.integers(0, len(hits) - 1))]
        junk = draw(st.sampled_from([b"", b"x", b"-1", b"1e999", b"nan", b"&amp;<"])) if how == "junk_attribute" else None
        return f"{how} {attr.decode()}", xml[:a] + (b"" if junk is None else b" " + attr + b'="' + junk + b'"') + xml[b:]
    if how == "not_utf8":
        at = xml.index(b'description="') + len(b'description="')
        return how, xml[:at] + b"\xe9" + xml[at:]
    if how == "guid":
        return how, re.sub(rb'guid="[^"]*"', b'guid="{00000000-0000-0000-0000-000000000000}"', xml, count=1)
    if how == "duplicate_variable":
        m = re.search(rb"<ScalarVariable.*?</ScalarVariable>", xml, re.S)
        return how, xml[:m.end()] + m.group(0) + xml[m.end():]
    return how, xml.replace(b"<ModelVariables>", b"<ModelVariables><Bogus/>", 1)


@st.composite
def fmu_mutations(draw, original: Path):
    """(what was done, {member: bytes or None to drop} or raw bytes of the whole file)."""
    with zipfile.ZipFile(original) as z:
        members = {n: z.read(n) for n in z.namelist()}
    binary = next(n for n in members if n.startswith("binaries/"))
    where = draw(st.sampled_from(["xml", "xml", "xml", "binary", "archive"]))
    if where == "xml":
        what, xml = _xml_edits(draw, members[XML])
        return what, {**members, XML: xml}
    if where == "binary":
        how = draw(st.sampled_from(["drop", "garbage", "truncate"]))
        data = {"drop": None, "garbage": b"\x7fELF" + b"\0" * 60,
                "truncate": members[binary][:draw(st.integers(0, len(members[binary]) - 1))]}[how]
        return f"binary {how}", {**members, binary: data}
    how = draw(st.sampled_from(["empty", "not_a_zip", "truncated_zip", "no_xml"]))
    if how == "no_xml":
        return how, {**members, XML: None}
    raw = original.read_bytes()
    return how, {"empty": b"", "not_a_zip": b"PK\x03\x04 not really",
                 "truncated_zip": raw[:draw(st.integers(1, len(raw) - 1))]}[how]


def _write(path: Path, content) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
        return path
    with zipfile.ZipFile(path, "w") as z:
        for name, data in content.items():
            if data is not None:
                z.writestr(name, data)
    return path


def _scenario_flying(fmu: Path, folder: Path) -> Path:
    doc = tomllib.loads((ROOT / "scenarios" / "mixed-fleet.toml").read_text())
    doc["vehicles"]["auv3"]["vehicle"] = str(fmu)
    path = folder / "flies-it.toml"
    path.write_text(dumps(doc))
    return path


@given(data=st.data())
@fuzz_settings(60)
def test_mutated_fmus_fail_the_check_and_are_rejected_by_a_scenario(c_vehicle, catalog, tmp_path_factory,  # noqa: F811
                                                                    fuzz_counts, data):
    from cosim.check import check_fmu, format_report
    from cosim.scenario import load_scenario
    what, content = data.draw(fmu_mutations(c_vehicle), label="mutation")
    folder = tmp_path_factory.mktemp("fmu")
    fmu = _write(folder / "vehicle.fmu", content)
    report = check_fmu(fmu, role=None, extract_dir=folder / "x")
    text = format_report(report)
    assert all("\n" not in p for p in report.problems), text
    scenario = _scenario_flying(fmu, folder)
    try:
        load_scenario(scenario, catalog)
    except ConfigError as exc:
        msg = assert_one_message(exc, scenario)
        assert "vehicles.auv3" in msg and str(fmu) in msg, msg
        fuzz_counts.add("FMU files", "rejected")
        return
    # Accepted: a change the FMU does not mind (a duplicated description); the check agrees.
    assert report.ok, f"{what}: a scenario accepts an FMU that fails the check:\n{text}"
    fuzz_counts.add("FMU files", "loaded")


@pytest.mark.parametrize("what", ["guid", "binary garbage", "binary drop"])
def test_the_known_fmu_cases(c_vehicle, catalog, tmp_path, what):  # noqa: F811
    from cosim.scenario import load_scenario
    with zipfile.ZipFile(c_vehicle) as z:
        members = {n: z.read(n) for n in z.namelist()}
    binary = next(n for n in members if n.startswith("binaries/"))
    if what == "guid":
        members[XML] = re.sub(rb'guid="[^"]*"', b'guid="{0}"', members[XML])
    else:
        members[binary] = None if what == "binary drop" else b"\x7fELF" + b"\0" * 60
    fmu = _write(tmp_path / "vehicle.fmu", members)
    scenario = _scenario_flying(fmu, tmp_path)
    with pytest.raises(ConfigError) as err:
        load_scenario(scenario, catalog)
    msg = assert_one_message(err.value, scenario)
    words = {"guid": "GUID '{0}' does not match", "binary garbage": "shared library failed",
             "binary drop": "no binary for this platform"}[what]
    assert f"vehicles.auv3.vehicle: {fmu}: " in msg and words in msg, msg
