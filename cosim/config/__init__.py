"""The declarative configuration layer: scenario, network, mapping and deployment files.

pydantic v2 models (strict scalars, unknown keys rejected, frozen) say what a file may contain;
small pure functions (cosim/config/checks.py) check the domain (whole steps, node names,
interval order, probabilities); cosim/config/errors.py formats every error the same way:
the file, the key path, what was expected, and the nearest names.
"""
from .errors import (ConfigError, DeploymentError, MappingError, NetworkConfigError, ScenarioError,
                     nearest)
from .network_plan import build_plan, plan_from_config

__all__ = ["ConfigError", "DeploymentError", "MappingError", "NetworkConfigError", "ScenarioError",
           "build_plan", "nearest", "plan_from_config"]
