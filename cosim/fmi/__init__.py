"""The FMI layer: a narrow layer over fmpy for FMI 2.0 co-simulation and model exchange and
FMI 3.0 co-simulation.

- description: what an FMU declares (`read_fmu`, no extraction), variable look-ups and messages;
- loading: the kind to run, the binary check, extraction once per content (`load_model`);
- instance: the `FmuInstance` protocol the master drives, errors with the FMU's log (log);
- fmi2, fmi3: the drivers; `instantiate(model, name, options)` picks one (factory);
- integrators: RK4 and Dormand-Prince 5(4) with events for model exchange, on any `OdeSystem`.

Kind choice: an FMU that has both kinds runs as co-simulation unless `load_model(..., kind=
"me")` asks otherwise; a forced kind the FMU lacks is an error that names the file.
"""
from .description import (KIND_NAMES, FmuDescription, Variable, check_causality, kind_label,
                          missing_variable_message, nearest_names, read_fmu)
from .factory import instantiate
from .instance import FmuError, FmuInstance, FmuTerminated
from .integrators import INTEGRATOR_KEYS, INTERNAL_STEP, IntegratorOptions
from .loading import SUPPORTED, ModelInfo, check_binary, choose_kind, load_model

__all__ = ["KIND_NAMES", "SUPPORTED", "INTEGRATOR_KEYS", "INTERNAL_STEP", "FmuDescription", "FmuError",
           "FmuInstance", "FmuTerminated", "IntegratorOptions", "ModelInfo", "Variable", "check_binary", "check_causality",
           "choose_kind", "instantiate", "kind_label", "load_model", "missing_variable_message",
           "nearest_names", "read_fmu"]
