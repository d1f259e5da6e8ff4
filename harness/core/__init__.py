"""The shared core: the vocabulary every part of sampi speaks.

State layout, rotations, vehicle parameters, the dynamics (one rate-loop law, one drag law, one
first-order filter), command and reference types, the role Protocols, config bases, the registry
mechanism and the exit status. It imports nothing else of the project and knows no file paths of
the repository (tests/unit/test_layers.py holds that).
"""

from harness.core.config import ControllerConfigBase, RateLoop, StrictModel, TrackingCost, Vec3, Vec4
from harness.core.constraints import CONSTRAINT_NAMES, Constraints, barrier_lines, barrier_terms
from harness.core.dynamics import drag_force_b, dynamics, lag_alpha, lowpass_alpha, rate_loop_torque, rk4_step
from harness.core.protocols import Controller, Disturbance, Plant, Trajectory
from harness.core.rate_pid import RateController, RateGains
from harness.core.registry import Entry, Registry
from harness.core.rotations import (
    Array,
    attitude_from_acc,
    quat_from_rot,
    quat_from_yaw,
    quat_mul,
    quat_mul_rows,
    quat_to_rot,
)
from harness.core.state import NU, NX, POS, QUAT, RATE, STATE_NAMES, VEL, hover_state
from harness.core.stats import percentiles
from harness.core.status import ExitStatus
from harness.core.types import CTBR, Command, Effect, RefWindow, Wrench
from harness.core.vehicle import (
    ROTOR_DIRS_XY,
    ROTOR_SPIN,
    VehicleParams,
    allocation_matrix,
    parse_vehicle_file,
    rotor_positions_b_m,
)

__all__ = [
    "CONSTRAINT_NAMES",
    "CTBR",
    "NU",
    "NX",
    "POS",
    "QUAT",
    "RATE",
    "ROTOR_DIRS_XY",
    "ROTOR_SPIN",
    "STATE_NAMES",
    "VEL",
    "Array",
    "Command",
    "Constraints",
    "Controller",
    "ControllerConfigBase",
    "Disturbance",
    "Effect",
    "Entry",
    "ExitStatus",
    "Plant",
    "RateController",
    "RateGains",
    "RateLoop",
    "RefWindow",
    "Registry",
    "StrictModel",
    "TrackingCost",
    "Trajectory",
    "Vec3",
    "Vec4",
    "VehicleParams",
    "Wrench",
    "allocation_matrix",
    "attitude_from_acc",
    "barrier_lines",
    "barrier_terms",
    "drag_force_b",
    "dynamics",
    "hover_state",
    "lag_alpha",
    "lowpass_alpha",
    "parse_vehicle_file",
    "percentiles",
    "quat_from_rot",
    "quat_from_yaw",
    "quat_mul",
    "quat_mul_rows",
    "quat_to_rot",
    "rate_loop_torque",
    "rk4_step",
    "rotor_positions_b_m",
]  # fmt: skip
