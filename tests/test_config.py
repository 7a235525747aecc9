"""The configuration layer (cosim/config/): strict types, one error format, the JSON Schema and
docs/scenarios.md kept in step with the models, and no numba behind loading a scenario."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.config.errors import ScenarioError, nearest
from fmus.contract import CONTRACT_NAMES
from cosim.config.scenario import read_scenario
from cosim.config.schema import schema, schema_text
from tests.conftest import ROOT

PAPER = (ROOT / "scenarios" / "paper-fig5.toml").read_text()
SCHEMA_FILE = ROOT / "docs" / "scenario.schema.json"
DOCS = ROOT / "docs" / "scenarios.md"


def _file(tmp_path: Path, text: str | bytes) -> Path:
    path = tmp_path / "s.toml"
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


@pytest.mark.parametrize("edit, words", [
    (lambda s: s.replace("stop_time = 1200.0", "stop_time = inf"), "run.stop_time: expected a finite number, got inf"),
    (lambda s: s.replace("v_L = 0.5", "v_L = nan"), "coordination.v_L: expected a finite number, got nan"),
    (lambda s: s.replace("k = 0.1 ", "k = true "), "coordination.k: expected a finite number, got True"),
    (lambda s: s.replace("step = 0.1", 'step = "0.1"'), "run.step: expected a finite number, got '0.1'"),
    (lambda s: s.replace("[run]", "[run]\nrecord = \"x\""), "run.record: expected a list of AUV output names"),
    (lambda s: s.replace("[run]", "[run]\nstepp = 1"), "run: unknown key(s) run.stepp; did you mean step?"),
    (lambda s: s.replace("fraction_down = 0.75", "fraction_down = nan"), "network.outage.fraction_down: expected a finite"),
])
def test_types_are_strict_and_numbers_finite(tmp_path, edit, words):
    path = _file(tmp_path, edit(PAPER))
    with pytest.raises(ScenarioError) as err:
        read_scenario(path)
    assert str(err.value).startswith(f"{path}: ") and words in str(err.value)


def test_an_int_is_a_float_and_every_shipped_scenario_reads(tmp_path):
    cfg, _ = read_scenario(_file(tmp_path, PAPER.replace("stop_time = 1200.0", "stop_time = 1200")))
    assert cfg.run.stop_time == 1200.0 and isinstance(cfg.run.stop_time, float)
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        read_scenario(path)


def test_models_are_frozen(tmp_path):
    cfg, _ = read_scenario(ROOT / "scenarios" / "paper-fig5.toml")
    with pytest.raises(Exception, match="frozen"):
        cfg.run.step = 1.0  # type: ignore[misc]


def test_a_non_utf8_file_is_named(tmp_path):
    path = _file(tmp_path, PAPER.encode() + "# caf\xe9\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=re.escape(f"{path}: not UTF-8 text")):
        read_scenario(path)


def test_non_utf8_scenario_exits_2_naming_the_file(cpf, tmp_path):
    path = _file(tmp_path, PAPER.encode() + "# caf\xe9\n".encode("latin-1"))
    run = cpf("run", str(path), out=tmp_path / "out")
    assert run.returncode == 2 and str(path) in run.stderr and "not UTF-8" in run.stderr


def test_nearest_names():
    assert nearest("stepp", ["step", "stop_time", "name"]) == ["step"]
    assert nearest("zzz", ["step"]) == []


def test_checked_in_schema_is_up_to_date(cpf):
    assert SCHEMA_FILE.read_text() == schema_text("scenario"), "regenerate: cpf schema > docs/scenario.schema.json"
    run = cpf("schema")
    assert run.returncode == 0 and json.loads(run.stdout) == schema("scenario")
    for name in ("mapping", "deployment"):
        assert json.loads(cpf("schema", name).stdout)["additionalProperties"] is False


def _schema_keys() -> set[str]:
    """Every key of the scenario format, as `table.key` (`[[network.links]]` entries: `network.links.key`)."""
    root = schema("scenario")
    defs = root["$defs"]

    def walk(node: dict, path: str, out: set[str]) -> None:
        if "$ref" in node:
            walk(defs[node["$ref"].split("/")[-1]], path, out)
        for key in ("anyOf", "oneOf", "allOf"):
            for sub in node.get(key, []):
                walk(sub, path, out)
        if node.get("type") == "array" and isinstance(node.get("items"), dict) and "$ref" in node["items"]:
            walk(node["items"], path, out)
        extra = node.get("additionalProperties")
        if isinstance(extra, dict) and "$ref" in extra:
            walk(extra, f"{path}.<name>", out)
        for name, sub in node.get("properties", {}).items():
            key = f"{path}.{name}" if path else name
            out.add(key)
            walk(sub, key, out)

    out: set[str] = set()
    walk(root, "", out)
    # One line documents what repeats: a mapping entry (<contract> is any name of
    # docs/vehicle-contract.md) and a link override's parts (the tables of [network]).
    contract = "|".join(CONTRACT_NAMES)
    out = {re.sub(rf"\.mapping\.({contract})(?=\.|$)", ".mapping.<contract>", k) for k in out}
    return {k for k in out if not re.match(r"network\.links\.(jitter|outage|loss)\.", k)}


def _documented_keys() -> set[str]:
    """Keys docs/scenarios.md names in its key lists: lines "- `key.path`, `other.key`: meaning"."""
    keys: set[str] = set()
    for line in DOCS.read_text().splitlines():
        if line.startswith("- `"):
            keys |= set(re.findall(r"`([^`]+)`", line.split(": ")[0]))
    return keys


def test_docs_document_every_key_of_the_schema_and_no_other():
    schema_keys = _schema_keys()
    documented = _documented_keys()
    assert sorted(schema_keys - documented) == [], "keys missing from docs/scenarios.md"
    assert sorted(documented - schema_keys) == [], "docs/scenarios.md names keys the schema lacks"


def test_importing_the_config_layer_does_not_import_numba():
    code = ("import sys; import cosim.scenario, cosim.check, cosim.config, cosim.mapping, fmus.contract; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
