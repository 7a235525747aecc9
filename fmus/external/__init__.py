"""Vehicle FMUs that play third parties: not made with pythonfmu, with their own names, units
and frames, for the mapping layer and its tests.

cvehicle/cvehicle.c is a hand-written FMI 2.0 C FMU of a small torpedo AUV in ENU / body
forward-port-up with attitude in degrees; `build_c.build_c_vehicle(out_dir, "cs" | "me")`
compiles it with gcc as Co-Simulation (CVehicleCS.fmu) or Model Exchange (CVehicleME.fmu).
"""
from .build_c import MODEL_IDENTIFIERS, build_c_vehicle

__all__ = ["MODEL_IDENTIFIERS", "build_c_vehicle"]
