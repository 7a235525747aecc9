"""One explicit choice of driver per loaded model: `instantiate(model, name, options)`."""
from __future__ import annotations

from .description import kind_label
from .fmi2 import Fmi2CoSimulation, Fmi2ModelExchange
from .fmi3 import Fmi3CoSimulation
from .instance import FmuInstance, InstanceBase
from .integrators import IntegratorOptions
from .loading import ModelInfo

# (FMI major version, kind) -> the driver class.
DRIVERS: dict[tuple[int, str], type[InstanceBase]] = {
    (2, "cs"): Fmi2CoSimulation, (2, "me"): Fmi2ModelExchange, (3, "cs"): Fmi3CoSimulation}


def instantiate(model: ModelInfo, name: str, options: IntegratorOptions | None = None) -> FmuInstance:
    """An instance of `model` named `name`, driven as `model.kind` of its FMI version
    (options: how a model-exchange instance is integrated; ignored for co-simulation)."""
    driver = DRIVERS.get((model.fmi_major, model.kind))
    if driver is None:
        raise ValueError(f"{model.path}: FMI {model.fmi_version} {kind_label(model.kind)} is not supported")
    return driver(model, name, options)
