"""The recorded flight: everything downstream (metrics, gates, records, suites) reads this."""

from __future__ import annotations

from dataclasses import dataclass, field

from harness.core import POS, Array, Constraints, ExitStatus


@dataclass
class FlightLog:
    """The recorded flight at the control rate; T rows.

    state (T, nx) is the truth the metrics judge (the plant's; over MAVLink the vehicle's ground truth
    where it sends one, else its estimate); seen_state (T, nx), when not None, what the controller
    read instead (late, noisy: the rig's); ref_pos_w_m, ref_vel_w_mps (T, 3); thrust_cmd_n (T,); body_cmd (T, 3) is
    rates (rad/s) for CTBR or torques (N m) for a wrench, named by command_kind; motor_thrusts_n
    (T, 4); step_ms (T,) the controller's wall time; telemetry: name -> (T,).
    A realtime flight also has tick_late_ms (T,).
    """

    scenario: str
    controller: str
    plant: str
    seed: int
    control_dt_s: float
    t_s: Array
    state: Array
    ref_pos_w_m: Array
    ref_vel_w_mps: Array
    thrust_cmd_n: Array
    body_cmd: Array
    command_kind: str
    motor_thrusts_n: Array
    step_ms: Array
    telemetry: dict[str, Array] = field(default_factory=dict)
    controller_info: dict[str, object] = field(default_factory=dict)
    plant_info: dict[str, object] = field(default_factory=dict)
    exit_status: ExitStatus = ExitStatus.COMPLETED
    exit_t_s: float = 0.0
    error: str = ""
    planned_s: float = 0.0  # the scenario's duration
    realtime: bool = False  # paced to the wall clock (realtime guidance)
    tick_late_ms: Array | None = None  # realtime: (T,) how late each tick started after its wall-clock slot
    seen_state: Array | None = None  # (T, nx): what the controller read, where the rig made it other than `state`
    rig_info: dict[str, object] = field(default_factory=dict)  # the rig's record (harness.rig)
    constraints: Constraints = field(default_factory=Constraints)  # the scenario's (harness.metrics.violations)

    @property
    def pos_w_m(self) -> Array:
        return self.state[:, POS]

    @property
    def duration_s(self) -> float:
        return float(len(self.t_s) * self.control_dt_s)
