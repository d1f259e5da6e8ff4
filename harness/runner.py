"""The sim-time loop: owns the clock, steps the plant, calls the controller, records the flight.

    plant tick    plant_hz    plant.step(dt, command, disturbance effect)
    control tick  control_hz  controller.update(t, state, ref window) -> command; record

A run is a pure function of (scenario, seed, code): simulated time is the truth; controller step
times are measured on the wall clock and recorded, but never change the outcome. Ctrl-C and
SIGTERM end the flight early and keep what was flown (INTERRUPTED / TERMINATED).
"""

from __future__ import annotations

import contextlib
import gc
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from harness.core import CTBR, NX, POS, QUAT, Array, Controller, ExitStatus, Plant, hover_state, quat_to_rot
from harness.flight import Flight, build
from harness.flightlog import FlightLog
from harness.scenario import Limits
from harness.scenario_io import LoadedScenario
from harness.trajectories import ref_window


class Terminated(BaseException):
    """SIGTERM arrived during a flight (raised in the loop by the handler)."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """While flying, SIGTERM raises Terminated in the main thread (so the log is kept)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


# Resting on the ground: within GROUND_CONTACT_M of the floor while the reference is more than
# REF_AIRBORNE_M above it, for GROUNDED_S in a row (a vehicle whose ground holds it at the floor, as
# sim-vehicle's and a real one's do, never goes below it; 2 cm is above a mocap's noise, 0.2 s is 20
# ticks at 100 Hz, long enough that a bounce off the floor is not read as resting on it).
GROUND_CONTACT_M = 0.02
REF_AIRBORNE_M = 0.2
GROUNDED_S = 0.2


def check_crash(state: Array, ref_pos_w_m: Array, limits: Limits) -> ExitStatus | None:
    """The crash (or divergence) reason for this state, or None. Pure. At the floor is a crash:
    a ground that holds the vehicle stops it there."""
    if not np.all(np.isfinite(state)):
        return ExitStatus.DIVERGED
    if state[2] <= limits.floor_m:
        return ExitStatus.GROUND
    body_z_up = quat_to_rot(state[QUAT])[2, 2]  # cos(tilt)
    if body_z_up < np.cos(limits.max_tilt_rad) - 1e-12:
        return ExitStatus.TILT
    if np.linalg.norm(state[POS] - ref_pos_w_m) > limits.max_error_m:
        return ExitStatus.FLY_AWAY
    return None


def resting_on_floor(state: Array, ref_pos_w_m: Array, limits: Limits) -> bool:
    """On the floor (within GROUND_CONTACT_M) while the reference is in the air. Pure."""
    return bool(state[2] - limits.floor_m < GROUND_CONTACT_M and ref_pos_w_m[2] - limits.floor_m > REF_AIRBORNE_M)


def fly(
    flight: Flight,
    on_progress: Callable[[float], None] | None = None,
    on_tick: Callable[[float, Array, Array], None] | None = None,
) -> FlightLog:
    """Fly in simulated time and return the log (also when it crashes, diverges, raises or is
    interrupted). on_tick(t_s, state, ref_pos_w_m) is called after each recorded control tick
    (the live view)."""
    scn = flight.scenario
    plant, ctrl, dist, traj, rig = flight.plant, flight.controller, flight.disturbances, flight.trajectory, flight.rig
    control_dt = 1.0 / scn.rates.control_hz
    substeps = scn.rates.plant_hz // scn.rates.control_hz
    plant_dt = 1.0 / scn.rates.plant_hz
    n_ticks = round(scn.duration_s * scn.rates.control_hz)

    t_log = np.zeros(n_ticks)
    state_log = np.zeros((n_ticks, NX))
    ref_pos = np.zeros((n_ticks, 3))
    ref_vel = np.zeros((n_ticks, 3))
    thrust = np.zeros(n_ticks)
    body = np.zeros((n_ticks, 3))
    motors = np.zeros((n_ticks, 4))
    step_ms = np.zeros(n_ticks)
    seen_log = None if rig.ideal else np.zeros((n_ticks, NX))
    tick_late_ms = np.zeros(n_ticks) if ctrl.realtime else None
    telemetry: dict[str, Array] = {}
    kind = "ctbr"
    status = ExitStatus.COMPLETED
    error = ""
    k = 0
    resting_ticks, grounded_ticks = 0, max(1, round(GROUNDED_S * scn.rates.control_hz))
    try:
        # a diverging state overflows on its way to inf/nan: that is reported as DIVERGED, not as
        # a screen of numpy warnings
        with sigterm_raises(), np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            pos0, _, _ = traj.pos_vel_acc(0.0)

            x0 = hover_state(pos0, traj.yaw_rad(0.0))
            # what exists now (modules, models, graphs) is never collected: the collector's full
            # passes then scan only what the flight allocates (a realtime tick stays short). A
            # vehicle over MAVLink was collected and frozen before it armed (harness.mavlink.backend):
            # this pass, in OFFBOARD with the keep-alive streaming, then only scans what came since
            gc.collect()
            gc.freeze()
            plant.reset(x0)
            rig.reset(x0)
            ctrl.reset(0.0, x0)
            wall0 = time.monotonic()
            for k in range(n_ticks):
                t = rig.tick_time_s(k, k * control_dt)
                if tick_late_ms is not None:  # pace simulated time to the wall clock for realtime guidance
                    time.sleep(max(0.0, wall0 + t - time.monotonic()))
                    tick_late_ms[k] = (time.monotonic() - wall0 - t) * 1e3
                x = plant.state
                ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
                crash = check_crash(x, ref.pos_w_m[0], scn.limits)
                resting_ticks = resting_ticks + 1 if resting_on_floor(x, ref.pos_w_m[0], scn.limits) else 0
                if crash is None and resting_ticks >= grounded_ticks:
                    crash = ExitStatus.GROUNDED
                if crash is not None:
                    status = crash
                    break
                x_seen = x if seen_log is None else rig.seen(t, plant, x)
                t0 = time.perf_counter()
                cmd = ctrl.update(t, x_seen, ref)
                step_ms[k] = (time.perf_counter() - t0) * 1e3
                t_log[k] = t
                state_log[k] = x
                if seen_log is not None:
                    seen_log[k] = x_seen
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
                    column = telemetry.get(name)
                    if column is None:  # (setdefault would build its default, a whole column, every tick)
                        column = telemetry[name] = np.full(n_ticks, np.nan)
                    column[k] = value
                if on_tick is not None:
                    on_tick(t, x, ref_pos[k])
                if seen_log is None:  # the ideal rig: the command acts at once (bit for bit the loop before it)
                    for j in range(substeps):
                        tj = t + j * plant_dt
                        plant.step(plant_dt, cmd, dist.effect(tj, plant.state))
                else:
                    rig.issue(t, cmd)
                    for j in range(substeps):
                        tj = t + j * plant_dt
                        effect, extra = dist.effect(tj, plant.state), rig.effect(tj, plant)
                        effect = effect if extra is None else effect + extra
                        plant.step(plant_dt, rig.command_at(tj, cmd, plant), effect)
                        rig.after_step(tj + plant_dt, plant)
                if on_progress is not None:
                    on_progress(t + control_dt)
            else:
                k = n_ticks
                final = check_crash(plant.state, traj.pos_vel_acc(n_ticks * control_dt)[0], scn.limits)
                if final is ExitStatus.DIVERGED:
                    status = final
    except KeyboardInterrupt:
        status = ExitStatus.INTERRUPTED
    except Terminated:
        status = ExitStatus.TERMINATED
    except Exception as e:  # the log so far is kept and written; the error is reported
        status = ExitStatus.CONTROLLER_ERROR
        error = f"{type(e).__name__}: {e}"
    finally:
        gc.unfreeze()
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
        plant_info=dict(flight.plant_info),
        exit_status=status,
        exit_t_s=n * control_dt,
        error=error,
        planned_s=scn.duration_s,
        realtime=tick_late_ms is not None,
        tick_late_ms=None if tick_late_ms is None else tick_late_ms[:n],
        seen_state=None if seen_log is None else seen_log[:n],
        rig_info=rig.info(),
        constraints=scn.constraints,
    )


def run_scenario(
    loaded: LoadedScenario,
    device: str = "cpu",
    on_progress: Callable[[float], None] | None = None,
    controller: Controller | None = None,
    plant: Plant | None = None,
) -> FlightLog:
    """build() then fly(): the scenario flown in simulated time."""
    return fly(build(loaded, device, controller, plant), on_progress)
