"""The vehicle interface contract (docs/vehicle-contract.md) and the coordination FMU's law codes.

Plain data, no numba and no physics: loading a scenario or checking an FMU imports this, not
fmus/physics. Frames: inertial {I} North-East-Down, body {B} forward-starboard-down; SI units.
"""
from __future__ import annotations

# The contract's variables, in order (name, doc [unit]).
CONTRACT_INPUTS = (
    ("force_x", "surge force along body x (the paper's u1) [N]"),
    ("torque_x", "moment about body x, roll (u2) [N m]"),
    ("torque_y", "moment about body y, pitch [N m]"),
    ("torque_z", "moment about body z, yaw [N m]"),
)
CONTRACT_OUTPUTS = (
    ("x", "north position of the centre of mass (NED) [m]"),
    ("y", "east position (NED) [m]"), ("z", "down position (NED) [m]"),
    ("roll", "roll angle, ZYX Euler angles body -> NED [rad]"),
    ("pitch", "pitch angle (ZYX) [rad]"), ("yaw", "yaw angle (ZYX) [rad]"),
    ("u", "surge velocity, relative to {I} in {B} [m/s]"), ("v", "sway velocity [m/s]"),
    ("w", "heave velocity [m/s]"), ("p", "roll rate, relative to {I} in {B} [rad/s]"),
    ("q", "pitch rate [rad/s]"), ("r", "yaw rate [rad/s]"),
)
CONTRACT_INPUT_NAMES = tuple(n for n, _ in CONTRACT_INPUTS)
CONTRACT_OUTPUT_NAMES = tuple(n for n, _ in CONTRACT_OUTPUTS)
CONTRACT_NAMES = CONTRACT_INPUT_NAMES + CONTRACT_OUTPUT_NAMES
# name -> SI unit, read from the docs above.
CONTRACT_UNITS = {n: doc[doc.rindex("[") + 1:-1] for n, doc in CONTRACT_INPUTS + CONTRACT_OUTPUTS}

# The coordination FMU's `law` parameter: scenario name (equation of the paper) -> FMU code.
from .laws import LAWS as COORDINATION_LAWS  # noqa: E402  (one definition: fmus/physics/laws.py)
