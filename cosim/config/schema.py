"""JSON Schema of the configuration files, generated from the models (`cpf schema`).

TOML has no null: an optional key is simply absent, so nullable types are shown without null.
docs/scenario.schema.json is this output for the scenario format (tests keep it up to date).
"""
from __future__ import annotations

import json
from typing import Any

from pydantic.json_schema import GenerateJsonSchema

from .deployment import Deployment
from .mapping import MappingTable
from .scenario import ScenarioFile


class _TomlSchema(GenerateJsonSchema):
    def nullable_schema(self, schema: Any) -> Any:
        return self.generate_inner(schema["schema"])

    def default_schema(self, schema: Any) -> Any:
        out = super().default_schema(schema)
        if out.get("default", 0) is None:
            out.pop("default")
        return out


MODELS = {"scenario": ScenarioFile, "mapping": MappingTable, "deployment": Deployment}


def schema(file: str = "scenario") -> dict[str, Any]:
    out = MODELS[file].model_json_schema(schema_generator=_TomlSchema, mode="validation")
    out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return out


def schema_text(file: str = "scenario") -> str:
    return json.dumps(schema(file), indent=2, sort_keys=True) + "\n"
