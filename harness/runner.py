"""The sim-time loop: owns the clock, steps the plant, calls the controller, records the flight.

    plant tick    plant_hz    plant.step(dt, command, disturbance wrench)
    control tick  control_hz  controller.update(t, state, ref window) -> command; record

A run is a pure function of (scenario, seed, code): simulated time is the truth; controller step
times are measured on the wall clock and recorded, but never change the outcome.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from controller.registry import BuildContext, build_controller
from harness.disturbances import make_disturbances
from harness.interfaces import CTBR, Controller, Plant
from harness.model import NX, POS, QUAT, Array, hover_state, quat_to_rot
from harness.plants import make_plant
from harness.scenario import Limits, LoadedScenario
from harness.trajectories import make_trajectory, ref_window


class ExitStatus(Enum):
    """How a flight ended; the value is the message shown to the user."""

    COMPLETE = "completed the scenario"
    GROUND = "hit the ground"
    TILT = "tilted beyond the tilt limit"
    FLY_AWAY = "position error beyond the bound"
    NON_FINITE = "state became non-finite"
    INTERRUPTED = "interrupted by the user"
    CONTROLLER_ERROR = "the controller raised an error"

    @property
    def crashed(self) -> bool:
        return self in (ExitStatus.GROUND, ExitStatus.TILT, ExitStatus.FLY_AWAY, ExitStatus.NON_FINITE)


def check_crash(state: Array, ref_pos_w_m: Array, limits: Limits) -> ExitStatus | None:
    """The crash reason for this state, or None. Pure."""
    if not np.all(np.isfinite(state)):
        return ExitStatus.NON_FINITE
    if state[2] < limits.floor_m:
        return ExitStatus.GROUND
    body_z_up = quat_to_rot(state[QUAT])[2, 2]  # cos(tilt)
    if body_z_up < np.cos(limits.max_tilt_rad) - 1e-12:
        return ExitStatus.TILT
    if np.linalg.norm(state[POS] - ref_pos_w_m) > limits.max_error_m:
        return ExitStatus.FLY_AWAY
    return None


@dataclass
class FlightLog:
    """The recorded flight at the control rate; T rows. Everything downstream reads this.

    state (T, nx); ref_pos_w_m, ref_vel_w_mps (T, 3); thrust_cmd_n (T,); body_cmd (T, 3) is
    rates (rad/s) for CTBR or torques (N m) for a wrench, named by command_kind; motor_thrusts_n
    (T, 4); step_ms (T,) the controller's wall time; telemetry: name -> (T,).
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
    exit_status: ExitStatus = ExitStatus.COMPLETE
    exit_t_s: float = 0.0
    error: str = ""

    @property
    def pos_w_m(self) -> Array:
        return self.state[:, POS]

    @property
    def duration_s(self) -> float:
        return float(len(self.t_s) * self.control_dt_s)


def run_scenario(
    loaded: LoadedScenario,
    device: str = "cpu",
    on_progress: Callable[[float], None] | None = None,
    controller: Controller | None = None,
    plant: Plant | None = None,
) -> FlightLog:
    """Fly the scenario in simulated time and return its log (also when it crashes or is
    interrupted: Ctrl-C ends the flight early with ExitStatus.INTERRUPTED)."""
    scn = loaded.scenario
    params = loaded.vehicle
    control_dt = 1.0 / scn.rates.control_hz
    substeps = scn.rates.plant_hz // scn.rates.control_hz
    plant_dt = 1.0 / scn.rates.plant_hz
    n_ticks = round(scn.duration_s * scn.rates.control_hz)

    traj = make_trajectory(scn.trajectory)
    dist = make_disturbances(list(scn.disturbances), params, scn.seed)
    plant = plant or make_plant(scn.plant, params)
    ctrl = controller or build_controller(
        scn.controller, BuildContext(params=params, control_dt_s=control_dt, device=device, seed=scn.seed)
    )

    pos0, _, _ = traj.pos_vel_acc(0.0)
    x0 = hover_state(pos0, traj.yaw_rad(0.0))
    plant.reset(x0)
    ctrl.reset(0.0, x0)

    t_log = np.zeros(n_ticks)
    state_log = np.zeros((n_ticks, NX))
    ref_pos = np.zeros((n_ticks, 3))
    ref_vel = np.zeros((n_ticks, 3))
    thrust = np.zeros(n_ticks)
    body = np.zeros((n_ticks, 3))
    motors = np.zeros((n_ticks, 4))
    step_ms = np.zeros(n_ticks)
    telemetry: dict[str, Array] = {}
    kind = "ctbr"
    status = ExitStatus.COMPLETE
    error = ""
    k = 0
    wall0 = time.monotonic()
    try:
        for k in range(n_ticks):
            t = k * control_dt
            if ctrl.realtime:  # pace simulated time to the wall clock for realtime guidance
                time.sleep(max(0.0, wall0 + t - time.monotonic()))
            x = plant.state
            ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
            crash = check_crash(x, ref.pos_w_m[0], scn.limits)
            if crash is not None:
                status = crash
                break
            t0 = time.perf_counter()
            cmd = ctrl.update(t, x, ref)
            step_ms[k] = (time.perf_counter() - t0) * 1e3
            t_log[k] = t
            state_log[k] = x
            ref_pos[k] = ref.pos_w_m[0]
            ref_vel[k] = ref.vel_w_mps[0]
            thrust[k] = cmd.thrust_n
            if isinstance(cmd, CTBR):
                body[k] = cmd.rate_b_radps
                kind = "ctbr"
            else:
                body[k] = cmd.torque_b_nm
                kind = "wrench"
            motors[k] = plant.motor_thrusts_n
            for name, value in ctrl.telemetry().items():
                telemetry.setdefault(name, np.full(n_ticks, np.nan))[k] = value
            for j in range(substeps):
                tj = t + j * plant_dt
                plant.step(plant_dt, cmd, dist.wrench(tj, plant.state))
            if on_progress is not None:
                on_progress(t + control_dt)
        else:
            k = n_ticks
    except KeyboardInterrupt:
        status = ExitStatus.INTERRUPTED
    except Exception as e:  # the log so far is kept and written; the error is reported
        status = ExitStatus.CONTROLLER_ERROR
        error = f"{type(e).__name__}: {e}"
    finally:
        info = ctrl.info()
        ctrl.close()
    n = k
    return FlightLog(
        scenario=scn.name,
        controller=ctrl.name,
        plant=plant.name,
        seed=scn.seed,
        control_dt_s=control_dt,
        t_s=t_log[:n],
        state=state_log[:n],
        ref_pos_w_m=ref_pos[:n],
        ref_vel_w_mps=ref_vel[:n],
        thrust_cmd_n=thrust[:n],
        body_cmd=body[:n],
        command_kind=kind,
        motor_thrusts_n=motors[:n],
        step_ms=step_ms[:n],
        telemetry={name: v[:n] for name, v in telemetry.items()},
        controller_info=info,
        exit_status=status,
        exit_t_s=n * control_dt,
        error=error,
    )
