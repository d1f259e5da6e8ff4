"""Many vehicles in lockstep: the layout every batched part shares (plants, disturbances, the rig,
controllers and the batch loop of harness.batch). No Warp here: the parts import it themselves.

B vehicles fly one batch; row b of every array is vehicle b (run b of the suite's group). All
arrays are Warp arrays on the batch's one device, float32 unless named otherwise; the frames and
units are harness.core's (world ENU, body FLU, SI):

    state      (B, 13)  float32  the plant's state, harness.core.state's layout
                                 [pos_w_m (3), vel_w_mps (3), quat_wb (w, x, y, z), rate_b_radps (3)]
    motors_n   (B, 4)   float32  motor thrusts, N
    cmd        (B, 4)   float32  [thrust_n, x, y, z]: body rates (rad/s) for CTBR, torques (N m) for
                                 a wrench (one kind per batch: the controllers' type is the batch's)
    effect     (B, 9)   float32  what the disturbances do now: [force_b_n (3), torque_b_nm (3),
                                 air_vel_w_mps (3)] (zeroed, then each disturbance adds its part,
                                 as harness.disturbances.Combined sums them)
    alive      (B,)     int32    1 while the vehicle flies; 0 once it has left the batch (crashed,
                                 diverged, finished): every kernel leaves a dead vehicle's rows alone
    clock      (1,)     int32    plant steps taken since t = 0 (t_s = clock * plant_dt_s); on the
                                 device so that a captured CUDA graph replays without host values
    tick       (1,)     int32    control ticks taken (t_s = tick * control_dt_s)
    ref        (B, T, 10) float32 each vehicle's reference tabulated every control period from
                                 t = 0 over the flight and the longest horizon after it:
                                 [pos_w_m (3), vel_w_mps (3), acc_w_mps2 (3), yaw_rad]

Every batched part allocates its buffers once (at build) and its step only launches kernels, so
that the batch loop can capture one control step as a CUDA graph and replay it. Per-vehicle
parameters (mass, gains, wind speed...) are arrays of B rows; what fixes a shape (K, N, L) must be
equal across the batch, and `batch_key` (each role's) says what that is.

A role's registry entry names its batched builder (`Entry.batch`); the signatures are
`BatchBuilder` below. A builder that cannot batch what it is given raises BatchBuildError naming
the field and the value.
"""

from __future__ import annotations

from typing import Any, Protocol

STATE_COLS = 13
CMD_COLS = 4
EFFECT_COLS = 9
REF_COLS = 10
# effect columns
FORCE_B = slice(0, 3)
TORQUE_B = slice(3, 6)
AIR_VEL_W = slice(6, 9)
# ref columns
REF_POS = slice(0, 3)
REF_VEL = slice(3, 6)
REF_ACC = slice(6, 9)
REF_YAW = 9


class BatchBuildError(Exception):
    """What cannot fly in this batch, naming the part, the field and the value."""


class BatchPlant(Protocol):
    """B plants. `state` / `motors_n` are the device arrays above (the loop reads them)."""

    name: str
    state: Any  # wp.array2d(dtype=float32), (B, 13)
    motors_n: Any  # wp.array2d(dtype=float32), (B, 4)

    def reset(self, state0: Any, motor_thrusts_n: Any | None = None) -> None:
        """state0 (B, 13) numpy: copy in (host -> device, before the flight, not captured)."""

    def step(self, dt_s: float, cmd: Any, cmd_kind: str, effect: Any, alive: Any) -> None:
        """One plant step of every living vehicle: launches only (capturable)."""

    def info(self) -> list[dict[str, object]]:
        """Each vehicle's plant info (as Plant.info())."""


class BatchDisturbance(Protocol):
    """One disturbance type for B vehicles (a vehicle without it has zero parameters)."""

    def reset(self) -> None:
        """Back to t = 0 (the random streams reseeded from each vehicle's seed)."""

    def add(self, clock: Any, plant_dt_s: float, state: Any, alive: Any, effect: Any) -> None:
        """Add this disturbance's part of the effect at t = clock * plant_dt_s: launches only."""


class BatchController(Protocol):
    """B controllers of one type. `ref_steps` / `ref_dt_s` as Controller's."""

    name: str
    ref_steps: int
    ref_dt_s: float
    cmd_kind: str  # "ctbr" or "wrench"

    def reset(self, state0: Any) -> None:
        """state0 (B, 13) numpy; before the flight (not captured)."""

    def update(self, tick: Any, state: Any, ref: Any, alive: Any, cmd: Any) -> None:
        """Write each living vehicle's command for control tick `tick` into cmd (B, 4): launches only."""

    def info(self) -> list[dict[str, object]]:
        """Each vehicle's controller info (as Controller.info())."""


class BatchRig(Protocol):
    """B vehicles' rigs (harness.rig.SimRig's parts), between the plants' truth and the
    controllers, both ways. The loop calls, each control tick: read (after the check), the
    controller on `seen`, issue; each plant step: before_step (after the disturbances
    added their effect), the plant on `plant_cmd` as `plant_cmd_kind`, the clock, after_step."""

    seen: Any  # wp.array2d(dtype=float32), (B, 13): the state each controller reads at this tick
    plant_cmd: Any  # wp.array2d(dtype=float32), (B, 4): what each plant flies in this step
    plant_cmd_kind: str  # "ctbr" or "wrench" (an inner loop turns rates into torques)

    def reset(self, state0: Any) -> None:
        """state0 (B, 13) numpy: every rig at its start (host -> device, not captured)."""

    def read(self, tick: Any, alive: Any, rec: Any) -> None:
        """seen: the state each living vehicle's controller reads at control tick `tick`, also into the
        records' chunk rec (C, B, 13), row tick % C: launches only."""

    def issue(self, tick: Any, cmd: Any, alive: Any) -> None:
        """The controllers' commands cmd (B, 4) at this tick: launches only."""

    def before_step(self, clock: Any, motors_n: Any, alive: Any, effect: Any) -> None:
        """The plant step from `clock`: plant_cmd, and the rig's wrench added to effect: launches only."""

    def after_step(self, clock: Any, state: Any, alive: Any) -> None:
        """The plants' truth after the step (clock already advanced): launches only."""

    def info(self, b: int, ticks: int) -> dict[str, object]:
        """Vehicle b's rig record (as Rig.info()) after `ticks` control ticks."""
