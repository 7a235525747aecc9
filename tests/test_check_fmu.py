"""`check_fmu` (cosim/check.py, behind `cpf check-fmu`) and the errors before a run: on our own
FMUs, on the C vehicle with and without a mapping, with an input mapped onto an output, on a
broken zip and on an FMU whose binaries are for another platform; plus an FMI 3.0 FMU and a
model-exchange FMU that goes NaN during the check's steps."""
from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
import pytest

from cosim.check import CheckReport, check_fmu, format_report, load_mapping
from cosim.fmi import check_causality, load_model, read_fmu
from cosim.fmi import instantiate as FmuInstance
from fmus.external.build_c import build_c_vehicle
from tests.test_fmu_kinds import build_decay, build_decay3

CONTRACT_INPUTS = ("force_x", "torque_x", "torque_y", "torque_z")
CONTRACT_OUTPUTS = ("x", "y", "z", "roll", "pitch", "yaw", "u", "v", "w", "p", "q", "r")
# The C vehicle's names for the contract variables (ENU / FLU, degrees: the conversions are
# cosim/mapping.py's business; check_fmu only needs the names).
C_MAPPING = {"force_x": "thrust", "torque_x": "tau_roll", "torque_y": "tau_pitch", "torque_z": "tau_yaw",
             "x": "pos_n", "y": "pos_e", "z": "pos_u", "roll": "phi_deg", "pitch": "theta_deg",
             "yaw": "psi_deg", "u": "vel_x", "v": "vel_y", "w": "vel_z", "p": "rate_x", "q": "rate_y",
             "r": "rate_z"}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("check_fmu")


@pytest.fixture(scope="module")
def c_vehicle(work) -> dict[str, Path]:
    return {kind: build_c_vehicle(work / "cvehicle", kind) for kind in ("cs", "me")}


def _variable(report: CheckReport, contract: str):
    return next(v for v in report.variables if v.contract == contract)


def _rewrite_zip(src: Path, dst: Path, rename=lambda name: name) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            zout.writestr(rename(item.filename), zin.read(item.filename))
    return dst


# -- our own FMUs ------------------------------------------------------------------------------

def test_check_our_auv_without_role_reads_its_outputs(fmu_paths, build_dir):
    report = check_fmu(fmu_paths["CpfAuv"], role=None, extract_dir=build_dir / "extracted")
    text = format_report(report)
    assert report.ok, text
    assert report.fmi_version == "2.0" and report.kinds == ("cs",) and report.kind == "cs"
    assert fmpy.platform in report.platforms and report.this_platform == fmpy.platform
    assert report.inputs == ("v_r",) and {"gamma", "x", "e_norm"} <= set(report.outputs)
    assert report.variables == ()                       # no role: no contract
    assert report.run.steps_done == report.run.steps == 10
    assert set(report.run.outputs) == set(report.outputs)
    assert "FMI        2.0, co-simulation" in text and text.endswith("PASS")


def test_check_our_dynamics_only_vehicle_meets_the_contract_as_it_is(fmu_paths, build_dir):
    if "CpfVehicle" not in fmu_paths:
        pytest.skip("CpfVehicle is not built by fmus/build.py here")
    report = check_fmu(fmu_paths["CpfVehicle"], extract_dir=build_dir / "extracted")
    assert report.ok, format_report(report)
    assert all(v.ok and v.variable == v.contract for v in report.variables)


# -- the C vehicle --------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["cs", "me"])
def test_c_vehicle_with_a_correct_mapping_passes(c_vehicle, work, kind):
    report = check_fmu(c_vehicle[kind], "vehicle", C_MAPPING, extract_dir=work / "x")
    text = format_report(report)
    assert report.ok, text
    assert report.kinds == (kind,) and report.run.kind == kind
    assert [v.contract for v in report.variables] == list(CONTRACT_INPUTS + CONTRACT_OUTPUTS)
    assert all(v.ok for v in report.variables)
    assert _variable(report, "yaw").variable == "psi_deg"
    assert set(report.run.outputs) == set(C_MAPPING[n] for n in CONTRACT_OUTPUTS)
    assert ("RK4 in the master" if kind == "me" else "doStep") in text
    assert "ok       force_x  -> thrust" in text and text.endswith("PASS")


def test_mapping_file_with_inline_tables_and_frame(c_vehicle, work, tmp_path):
    lines = ["[mapping]", 'frame = "ENU-FLU"']
    for contract, var in C_MAPPING.items():
        lines.append(f'{contract} = {{ var = "{var}", unit = "deg" }}' if var.endswith("_deg")
                     else f'{contract} = "{var}"')
    lines += ["", "[start]", "psi0_deg = 45.0", "thrust = 3.0"]
    path = tmp_path / "cvehicle-map.toml"
    path.write_text("\n".join(lines) + "\n")
    mapping, start = load_mapping(path)
    assert mapping == C_MAPPING and start == {"psi0_deg": 45.0, "thrust": 3.0}
    report = check_fmu(c_vehicle["cs"], "vehicle", mapping, extract_dir=work / "x", start=start)
    assert report.ok, format_report(report)
    # zero inputs for the check: thrust from [start] is overridden, the heading is kept
    assert report.run.outputs["psi_deg"] == pytest.approx(45.0) and report.run.outputs["vel_x"] == 0.0


def test_mapping_file_errors_name_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[mappin]\nx = "pos_n"\n')
    with pytest.raises(ValueError, match=r"bad\.toml: unknown key\(s\) mappin; did you mean mapping"):
        load_mapping(bad)
    bad.write_text('[start]\nm = 1.0\n')
    with pytest.raises(ValueError, match=r"bad\.toml: expected one \[mapping\] table"):
        load_mapping(bad)
    bad.write_text("[mapping]\nx = 3\n")
    with pytest.raises(ValueError, match=r"bad\.toml: mapping\.x: expected a variable name"):
        load_mapping(bad)
    bad.write_text("[map]\nyaww = \"psi\"\n")   # the older table name, the same checks
    with pytest.raises(ValueError, match=r"bad\.toml: map: unknown key\(s\) map\.yaww; did you mean yaw\?"):
        load_mapping(bad)
    bad.write_text('[mapping]\nyaw = { var = "psi", unit = "grad" }\n')
    with pytest.raises(ValueError, match=r"bad\.toml: mapping\.yaw\.unit: expected one of rad, deg"):
        load_mapping(bad)
    bad.write_text("[map\n")
    with pytest.raises(ValueError, match=r"bad\.toml: not valid TOML"):
        load_mapping(bad)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_mapping(tmp_path / "nope.toml")


def test_c_vehicle_without_mapping_lists_every_missing_variable_with_nearest_names(c_vehicle, work):
    report = check_fmu(c_vehicle["cs"], "vehicle", None, extract_dir=work / "x")
    text = format_report(report)
    assert not report.ok
    assert [v.contract for v in report.variables if not v.found] == list(CONTRACT_INPUTS + CONTRACT_OUTPUTS)
    nearest = {v.contract: v.nearest for v in report.variables}
    # the right candidate is on offer for each (by name, description or difflib), causality-aware
    for contract, var in C_MAPPING.items():
        assert var in nearest[contract], (contract, nearest[contract])
    assert nearest["torque_x"][0] == "tau_roll" and nearest["x"][0] == "pos_n" and nearest["yaw"][0] == "psi_deg"
    assert all(n in report.inputs for n in nearest["force_x"])          # inputs offered for inputs
    assert "MISSING  torque_x" in text and "nearest: tau_roll" in text
    assert "contract variables missing: force_x, torque_x" in text and "FAIL (16 problems)" in text
    assert report.run is not None and report.run.ok                     # it does load and step


def test_input_mapped_onto_an_output_is_an_error(c_vehicle, work):
    mapping = dict(C_MAPPING, force_x="pos_e")
    report = check_fmu(c_vehicle["me"], "vehicle", mapping, extract_dir=work / "x")
    text = format_report(report)
    assert not report.ok
    bad = _variable(report, "force_x")
    assert bad.found and not bad.ok and bad.causality == "output"
    assert bad.problem == "'pos_e' is an output, the contract needs an input"
    assert [v.contract for v in report.variables if not v.ok] == ["force_x"]
    assert "WRONG    force_x  -> pos_e" in text and "FAIL (1 problem)" in text
    # the helper behind it, for the scenario layer: a ValueError that names the file
    model = read_fmu(c_vehicle["me"])
    with pytest.raises(ValueError) as err:
        check_causality(model, "pos_e", "input")
    assert str(err.value) == f"{c_vehicle['me']}: variable 'pos_e' is an output, expected an input"
    assert check_causality(model, "thrust", "input").value_reference == 1
    with pytest.raises(ValueError, match=r"no variable 'tau_rol'; nearest: tau_roll"):
        check_causality(model, "tau_rol", "input")


def test_mapping_errors_unknown_contract_name_and_two_inputs_on_one_variable(c_vehicle, work):
    mapping = {k: v for k, v in C_MAPPING.items() if k != "torque_x"}
    mapping.update(torque_xx="tau_roll", torque_y="tau_yaw")
    report = check_fmu(c_vehicle["cs"], "vehicle", mapping, extract_dir=work / "x")
    assert not report.ok
    assert any("'torque_xx' is not a contract variable; did you mean torque_x" in e for e in report.errors)
    assert any("torque_y, torque_z all map onto 'tau_yaw'" in e for e in report.errors)


def test_missing_variable_in_an_instance_names_nearest(c_vehicle, work):
    model = load_model(c_vehicle["cs"], work / "x")
    inst = FmuInstance(model, "ext")
    try:
        with pytest.raises(KeyError, match=r"'ext' \(CVehicleCS.fmu\) has no variable 'thrus'; nearest: thrust"):
            inst.real_setter(["thrus"])
    finally:
        inst.close()


# -- files that are not usable --------------------------------------------------------------

def test_broken_zip_is_an_error_naming_the_file(c_vehicle, work, tmp_path):
    data = c_vehicle["cs"].read_bytes()
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(data[: len(data) // 2])
    report = check_fmu(broken, "vehicle", C_MAPPING, extract_dir=work / "x")
    assert not report.ok and report.fmi_version is None and report.run is None
    assert report.errors == (f"{broken}: not a valid FMU (not a zip archive: File is not a zip file)",)
    assert format_report(report).endswith("FAIL (1 problem)")
    with pytest.raises(ValueError, match=r"broken\.fmu: not a valid FMU"):
        load_model(broken, work / "x")
    text_file = tmp_path / "notes.fmu"
    text_file.write_text("not an FMU\n")
    assert "notes.fmu: not a valid FMU" in check_fmu(text_file, extract_dir=work / "x").errors[0]
    empty_zip = tmp_path / "empty.fmu"
    zipfile.ZipFile(empty_zip, "w").close()
    assert check_fmu(empty_zip, extract_dir=work / "x").errors == (
        f"{empty_zip}: not a valid FMU (no modelDescription.xml in the archive)",)


def test_no_binary_for_this_platform_lists_the_platforms_it_has(c_vehicle, work, tmp_path):
    other = _rewrite_zip(c_vehicle["cs"], tmp_path / "CVehicleCS.fmu",
                         lambda n: n.replace(f"binaries/{fmpy.platform}/", "binaries/win64/"))
    report = check_fmu(other, "vehicle", C_MAPPING, extract_dir=work / "x")
    text = format_report(report)
    assert not report.ok and report.run is None
    assert report.platforms == ("win64",)
    assert all(v.ok for v in report.variables)          # the model description is still checked
    (error,) = report.errors
    assert error.startswith(f"{other}: no binary for this platform ({fmpy.platform}: "
                            f"binaries/{fmpy.platform}/CVehicleCS.so is missing)")
    assert error.endswith("binaries present for: win64")
    assert "platforms  win64 (this machine: linux64)  <- no binary for this machine" in text
    with pytest.raises(ValueError, match="no binary for this platform.*binaries present for: win64"):
        load_model(other, work / "x")                   # and the master refuses it before the run


def test_wrong_kind_forced_is_an_error(c_vehicle, work):
    report = check_fmu(c_vehicle["me"], "vehicle", C_MAPPING, extract_dir=work / "x", kind="cs")
    assert not report.ok and report.run is None
    assert report.errors == (f"{c_vehicle['me']}: asked for co-simulation, but this FMI 2.0 FMU provides "
                             "only model exchange",)


# -- other kinds ----------------------------------------------------------------------------

def test_check_fmi3_co_simulation_fmu(work):
    fmu = build_decay3(work / "decay3")
    report = check_fmu(fmu, role=None, extract_dir=work / "x")
    assert report.ok, format_report(report)
    assert report.fmi_version == "3.0" and report.platforms == (fmpy.platform_tuple,)
    assert report.this_platform == fmpy.platform_tuple
    assert report.run.outputs == {"x": pytest.approx(0.36787944117144233, abs=1e-12)}


def test_check_model_exchange_fmu_that_goes_nan_fails_with_time_and_state(work):
    fmu = build_decay(work / "decay")
    ok = check_fmu(fmu, role=None, extract_dir=work / "x", kind="me")
    assert ok.ok and ok.kinds == ("cs", "me") and ok.run.kind == "me"
    report = check_fmu(fmu, role=None, extract_dir=work / "x", kind="me", start={"t_nan": 0.2537})
    assert not report.ok and report.run.steps_done == 2
    assert ("FMU instance 'check' at t = 0.2 s: state is not finite after the RK4 sub-step from "
            "t = 0.25 s to 0.26 s: x = nan") in report.run.error
    default = check_fmu(fmu, role=None, extract_dir=work / "x")
    assert default.run.kind == "cs" and "checked as co-simulation" in format_report(default)


def test_output_declared_to_depend_on_an_input_is_a_warning(c_vehicle, work, tmp_path):
    """The C vehicle's outputs depend on its states only (no warning); a copy whose
    ModelStructure says vel_x depends on thrust at the same instant gets a warning that the
    master reads vehicle outputs before the step's forces (a one-step lag on that path)."""
    import re
    clean = check_fmu(c_vehicle["cs"], "vehicle", C_MAPPING, extract_dir=work / "x")
    assert clean.ok and not clean.warnings
    with zipfile.ZipFile(c_vehicle["cs"]) as zin:
        xml = zin.read("modelDescription.xml").decode()
        members = {i.filename: zin.read(i.filename) for i in zin.infolist()}
    index = {name: i for i, name in re.findall(r'<!-- (\d+) --><ScalarVariable name="([^"]+)"', xml)}
    xml = re.sub(rf'(<Unknown index="{index["vel_x"]}" dependencies=")([^"]*)"',
                 lambda m: f'{m.group(1)}{(m.group(2) + " " + index["thrust"]).strip()}"', xml, count=1)
    coupled = tmp_path / "CVehicleCS.fmu"
    with zipfile.ZipFile(coupled, "w", zipfile.ZIP_DEFLATED) as zout:
        for name, data in members.items():
            zout.writestr(name, xml.encode() if name == "modelDescription.xml" else data)
    assert read_fmu(coupled).direct_inputs == {"vel_x": ("thrust",)}
    report = check_fmu(coupled, "vehicle", C_MAPPING, extract_dir=work / "x")
    (warning,) = report.warnings
    assert warning.startswith("u ('vel_x') depends directly on input(s) thrust (ModelStructure)")
    assert report.ok and "warning    u ('vel_x')" in format_report(report)   # a warning, not a failure
