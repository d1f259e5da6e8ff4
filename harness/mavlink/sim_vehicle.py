"""`sampi sim-vehicle`: any plant of the registry served as a PX4 over MAVLink 2.

It speaks PX4's dialect the way PX4 SITL does on its offboard link: it sends to a client that
listens on `udpin://127.0.0.1:14540` (MAVSDK's usual address) and answers wherever the client
sends from. What it serves:

    HEARTBEAT (MAV_AUTOPILOT_PX4, quadrotor, PX4 custom modes, the armed flag), SYS_STATUS
    (present / enabled / health, the pre-arm bit), BATTERY_STATUS, ATTITUDE_QUATERNION, ATTITUDE,
    LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE, HOME_POSITION,
    ESTIMATOR_STATUS, ACTUATOR_OUTPUT_STATUS, SYSTEM_TIME, AUTOPILOT_VERSION; TIMESYNC and PING
    answers; MAV_CMD_SET/GET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE; the PARAM protocol (INT32
    bytewise, as PX4); COMMAND_LONG/INT with COMMAND_ACK for arm/disarm (400), DO_SET_MODE (176),
    land (21), takeoff (22); SET_ATTITUDE_TARGET (body rates + normalized thrust, type_mask 128).

PX4's offboard rules, as this vehicle applies them:
- OFFBOARD is accepted only after > 1 s of setpoints arriving above 2 Hz (gaps < 0.5 s).
- In OFFBOARD, COM_OF_LOSS_T without a valid setpoint triggers the COM_OBL_RC_ACT action
  (0 position, 1 altitude, 5 hold: hold here; 3 return, 4 land: land here; 6 terminate, 7 disarm).
- A setpoint with a NaN, a thrust outside [0, 1], a rate beyond 30 rad/s, an unsupported
  type_mask or another target system is rejected and counted (`stats`), never applied.
- The client that armed owns the session: while armed, setpoints and mode changes from another
  system id are rejected and counted. Land, hold and disarm are accepted from anyone (a safety
  operator must always be able to stop the vehicle); to take over, land and disarm first.

Time: `--realtime` steps the plant on the wall clock (best effort: when the machine cannot keep
up, the vehicle's clock runs slower than the wall's, and every message says the vehicle's time).
`--lockstep` advances simulated time one control period per accepted setpoint, so a run is paced
by the controller; when no setpoint came for `idle_s` of wall time (before the stream, after it,
or when the controller hangs) the clock runs on the wall again, so heartbeats, failsafes and
landings go on. The scenario's disturbances apply in both.

The ground: a disarmed vehicle rests on z = 0 with its motors stopped (it does not integrate). An
armed one is integrated with its motors (spinning up from rest through their lag) and every force
on it, and the ground holds it at z = 0, level, at its yaw: it lifts off when its own thrust and
the disturbances' forces carry it up (above LIFTOFF_M it is in the air: EXTENDED_SYS_STATE says
IN_AIR), and touches down when it comes back to z = 0. Internal modes (HOLD, TAKEOFF, LAND, the
failsafes) fly with the PX4-style PID of `controller.px4_pid` tuned on this vehicle.

Faults (`--fault NAME`, for `sampi preflight`): see FAULTS.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.px4_pid import PX4PIDConfig
from controller.registry import BuildContext, build_controller
from harness.core import CTBR, POS, QUAT, Array, Command, Controller, RefWindow, VehicleParams, quat_to_rot
from harness.flight import Flight, build
from harness.mavlink import frames
from harness.mavlink.link import (
    PARAM_INT32,
    PARAM_REAL32,
    Link,
    mav,
    mode_from_set_mode,
    param_from_wire,
    param_name,
    param_to_wire,
    parse_url,
    px4_custom_mode,
)
from harness.plants import plant_params
from harness.rig.state import Estimator, StateConfig, StateSource
from harness.scenario import Scenario
from harness.scenario_io import LoadedScenario, load_rig, load_vehicle
from harness.texttable import TextTable

DEFAULT_CONNECT = "udpin://127.0.0.1:14540"
HOME_LLA = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
MAX_RATE_RADPS = 30.0
LIFTOFF_M = 0.05  # the land detector's hysteresis: in the air above 5 cm, on the ground again at z = 0

FAULTS: dict[str, str] = {
    "low_battery": "battery at 15 % and 3.45 V per cell",
    "stale_position": "ODOMETRY / LOCAL_POSITION_NED / GLOBAL_POSITION_INT frozen (timestamps stop)",
    "slow_rate": "the state messages at no more than 20 Hz whatever is requested",
    "high_latency": "every message it sends leaves 150 ms late",
    "estimator_unhealthy": "SYS_STATUS: AHRS, position and pre-arm unhealthy; ESTIMATOR_STATUS ratios > 1",
    "bad_param": "COM_OF_LOSS_T = 10 s (offboard loss noticed far too late)",
    "armed": "boots armed",
    "geofence_off": "GF_ACTION = 0 and no geofence distances",
    "not_px4": "HEARTBEAT says ArduPilot (and parameters are encoded as ArduPilot does)",
    "failsafe_hold": "4 s after entering OFFBOARD a failsafe (as a low battery's) switches it to HOLD, unannounced",
}
LATENCY_FAULT_S = 0.15

# `sim-vehicle --estimate NAME`: the estimate's error. "gps": PX4 v1.16 SITL + SIH's EKF2 on its GPS,
# the estimator of the px4_sitl rig (fixtures/rigs/px4_sitl.yaml: measured from the SITL logs, its
# sources there), so that the sim-vehicle and a flight's rig draw the one measured error
def _gps_estimate() -> StateConfig:
    st = load_rig("px4_sitl").state
    return StateConfig(grid_s=st.grid_s, noise=st.noise, bias=st.bias, velocity=st.velocity)


ESTIMATE_PRESETS: dict[str, StateConfig] = {"truth": StateConfig(grid_s=0.008), "gps": _gps_estimate()}

S = mav  # MAVLink constants


def default_params(vp: VehicleParams) -> dict[str, tuple[float | int, int]]:
    """The parameters this vehicle serves: PX4 v1.16 names, the rig's recommended values, and the
    SIH_* vehicle parameters from the plant's vehicle file. name -> (value, MAV_PARAM_TYPE)."""
    f, i = PARAM_REAL32, PARAM_INT32
    ix, iy, iz = vp.inertia_kgm2
    arm_xy = vp.arm_length_m / math.sqrt(2.0)  # quad-X: rotor offset from each body axis
    try:
        mdl_fac = frames.thr_mdl_fac(vp)
    except ValueError:
        mdl_fac = 0.0
    return {
        "COM_OF_LOSS_T": (0.5, f),
        "COM_OBL_RC_ACT": (5, i),  # hold
        "COM_RCL_EXCEPT": (4, i),  # bit 2: offboard (no RC on the rig)
        "COM_DISARM_LAND": (2.0, f),
        "EKF2_EV_CTRL": (15, i),  # vision: horizontal + vertical position, velocity, yaw
        "EKF2_HGT_REF": (3, i),  # vision
        "MPC_THR_HOVER": (round(frames.hover_thrust_normalized(vp), 4), f),
        "THR_MDL_FAC": (round(mdl_fac, 4), f),
        "MPC_LAND_SPEED": (0.7, f),
        "MIS_TAKEOFF_ALT": (2.5, f),
        "GF_ACTION": (2, i),  # hold
        "GF_MAX_HOR_DIST": (10.0, f),
        "GF_MAX_VER_DIST": (5.0, f),
        "BAT1_N_CELLS": (4, i),
        "SYS_AUTOSTART": (1100, i),  # SIH quadrotor X
        "MAV_SYS_ID": (1, i),
        "SIH_MASS": (vp.mass_kg, f),
        "SIH_IXX": (ix, f),
        "SIH_IYY": (iy, f),
        "SIH_IZZ": (iz, f),
        "SIH_IXY": (0.0, f),
        "SIH_IXZ": (0.0, f),
        "SIH_IYZ": (0.0, f),
        "SIH_T_MAX": (vp.motor_thrust_max_n, f),
        "SIH_Q_MAX": (vp.torque_constant_m * vp.motor_thrust_max_n, f),
        "SIH_L_ROLL": (arm_xy, f),
        "SIH_L_PITCH": (arm_xy, f),
        "SIH_KDV": (float(np.mean(vp.drag_n_per_mps)), f),
        "SIH_KDW": (0.0, f),  # our plant has no rotational drag
        "SIH_T_TAU": (vp.motor_tau_s, f),
    }


# message name -> default interval (s); PX4's onboard link sends about these
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 2.0, "BATTERY_STATUS": 1.0, "ATTITUDE_QUATERNION": 50.0, "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "GLOBAL_POSITION_INT": 10.0, "EXTENDED_SYS_STATE": 5.0,
    "HOME_POSITION": 0.5, "ESTIMATOR_STATUS": 1.0, "SYSTEM_TIME": 1.0,
    # sent only when asked for (SET_MESSAGE_INTERVAL), as PX4 v1.16 on its onboard link does
    "ACTUATOR_OUTPUT_STATUS": 0.0, "HIL_STATE_QUATERNION": 0.0, "CURRENT_MODE": 0.0, "GPS_GLOBAL_ORIGIN": 0.0,
}  # fmt: skip
STATE_STREAMS = ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT")
ESTIMATE_STREAMS = ("ODOMETRY", "LOCAL_POSITION_NED")  # EKF2's output: at most its rate (8 ms: 125 Hz)
EKF2_GRID_S = 0.008  # PX4 v1.16's EKF2 runs at 125 Hz and stamps its output with the sample time
NO_INTERVAL = ("HEARTBEAT",)  # PX4 answers SET_MESSAGE_INTERVAL for these with MAV_RESULT_FAILED
VISION_ALIGN_S = 1.0  # vision yaw fused this long before the heading estimate is stable (arming allowed)
PWM_MIN_US, PWM_MAX_US = 1000.0, 2000.0  # the raw outputs of ACTUATOR_OUTPUT_STATUS (PX4's default range)


@dataclass
class SimOptions:
    connect: str = DEFAULT_CONNECT  # where the client listens (the vehicle sends there)
    lockstep: bool = False
    fault: str | None = None
    system_id: int = 1
    component_id: int = 1  # MAV_COMP_ID_AUTOPILOT1
    idle_s: float = 1.0  # lockstep: wall time without a setpoint before the clock runs on the wall (long enough
    # that a loaded machine pausing the client for a few hundred ms does not read as a controller stall)
    mocap_out: str | None = None  # udpout://HOST:PORT: a simulated mocap stream of the true state
    mocap_rate_hz: float = 200.0
    mocap_latency_s: float = 0.0
    mocap_dropout: float = 0.0
    seed: int = 0
    # EKF2's estimate of the truth: on its 8 ms grid, with this error (harness.rig.state: the rig's
    # one estimator); `--estimate gps` gives it a GPS-like drifting error (ESTIMATE_PRESETS)
    estimate: StateConfig = field(default_factory=lambda: StateConfig(grid_s=EKF2_GRID_S))


@dataclass
class Event:
    t_s: float  # vehicle time
    wall_s: float  # time.monotonic()
    what: str


@dataclass
class _Setpoint:
    thrust_norm: float
    rate_frd_radps: Array
    t_us: int


@dataclass
class _Stream:
    interval_us: int  # <= 0: off
    next_us: int = 0


# AUTOPILOT_VERSION.uid of this vehicle: its flight/middleware/os_custom_version then carry 8-byte
# digests of the trajectory, the disturbances and the vehicle it flies, and uid2 its scenario's name
SIM_VEHICLE_UID = 0x5A4D5049


def served_parts(loaded: LoadedScenario) -> dict[str, Any]:
    """What a sim-vehicle of `loaded` flies, as plain data: the trajectory (the client's; the vehicle
    does not fly it), the disturbances and the plant's vehicle (its file with the mismatch applied)."""
    scn = loaded.scenario
    vp = plant_params(loaded.plant_vehicle or loaded.vehicle, scn.plant.mismatch)  # type: ignore[attr-defined]
    return {
        "trajectory": scn.trajectory.model_dump(mode="json"),
        "disturbances": [d.model_dump(mode="json") for d in scn.disturbances],
        "vehicle": {**vp.model_dump(mode="json"), "plant": scn.plant.model_dump(mode="json")},
    }


def digest8(obj: Any) -> list[int]:
    """The first 8 bytes of the SHA-256 of obj's canonical JSON."""
    import hashlib

    return list(hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).digest()[:8])


def default_loaded(vehicle: str | None = None) -> LoadedScenario:
    """A scenario for a bare `sim-vehicle`: the px4_like plant, still air, table1 (or `vehicle`)."""
    scn = Scenario.model_validate(
        {"name": "sim_vehicle", "duration_s": 1.0, "trajectory": {"type": "hover", "altitude_m": 1.0}}
    )
    v = load_vehicle(vehicle or "table1")
    return LoadedScenario(path=Path("sim-vehicle"), scenario=scn, vehicle=v)


class SimVehicle:
    """The plant of `loaded` (its vehicle, mismatch and disturbances) behind a PX4 MAVLink face."""

    def __init__(self, loaded: LoadedScenario, options: SimOptions | None = None) -> None:
        self.opt = options or SimOptions()
        if self.opt.fault is not None and self.opt.fault not in FAULTS:
            raise ValueError(f"unknown fault {self.opt.fault!r} (known: {', '.join(FAULTS)})")
        scn = loaded.scenario
        self.vp = plant_params(loaded.plant_vehicle or loaded.vehicle, scn.plant.mismatch)  # type: ignore[attr-defined]
        self.control_us = round(1e6 / scn.rates.control_hz)
        self.plant_us = round(1e6 / scn.rates.plant_hz)
        self.autopilot: Controller = build_controller(
            PX4PIDConfig(), BuildContext(params=self.vp, control_dt_s=self.control_us * 1e-6, device="cpu", seed=0)
        )
        self.flight: Flight = build(loaded, controller=self.autopilot)
        # what this vehicle flies, told to a client in AUTOPILOT_VERSION (harness.mavlink.backend
        # refuses a scenario whose disturbances or vehicle are not these)
        self.scenario_name = scn.name
        self.served_digests = {k: digest8(v) for k, v in served_parts(loaded).items()}
        self.plant = self.flight.plant
        self.dist = self.flight.disturbances
        self.fault = self.opt.fault
        self.params = default_params(self.vp)
        self._apply_param_faults()
        url = parse_url(self.opt.connect)
        if url.scheme == "udpin":  # the client listens there: we send to it, as PX4 SITL does
            url = type(url)("udpout", url.host, url.port)
        self.link = Link(url, self.opt.system_id, self.opt.component_id)
        self.stats: Counter[str] = Counter()
        self.events: list[Event] = []
        self.rx: Counter[str] = Counter()  # messages received, by name
        self.mocap_rx: list[tuple[float, Any]] = []  # (wall, ODOMETRY) forwarded mocap
        self.t_us = 0
        self.armed = self.fault == "armed"
        self.owner: int | None = None
        self.mode = "HOLD"
        self.on_ground = True
        self.flown = False
        self.landed_since_us: int | None = 0
        self.failsafe = False
        self.geofence_breached = False
        self._sp: _Setpoint | None = None
        self._sp_sender: int | None = None
        self._stream_start_us: int | None = None
        self._mode_t0_us = 0
        self._hold_pos = np.zeros(3)
        self._hold_yaw = 0.0
        self._takeoff_alt = 0.0
        self._cmd: Command = CTBR(0.0, np.zeros(3))
        self._ground_yaw = 0.0
        x0 = np.zeros(13)
        x0[QUAT] = (1.0, 0.0, 0.0, 0.0)
        self.plant.reset(x0, np.zeros(4))  # on the ground, motors stopped
        self._ground_state = x0
        self._stale: tuple[int, Array] | None = None
        self.streams = {name: _Stream(round(1e6 / hz) if hz > 0 else -1) for name, hz in DEFAULT_RATES_HZ.items()}
        self._delayed: deque[tuple[float, bytes]] = deque()
        self._last_lockstep_wall = -1e9
        self._anchor = (time.monotonic(), 0)
        self._statustext_last: dict[str, float] = {}
        self._rng = np.random.default_rng(self.opt.seed)
        self.estimator = Estimator(self.opt.estimate, np.random.default_rng([self.opt.seed, 1]))
        self._vision: tuple[int, Array, Array] | None = None  # (vehicle time, pos, q) of the newest VISION pose
        self._vision_since_us: int | None = None  # when the vision stream (re)started
        self._offboard_failsafe = False  # in HOLD for lost offboard signal: back to OFFBOARD when it returns
        self._mocap_sock: socket.socket | None = None
        self._mocap_addr: tuple[str, int] | None = None
        # the mocap stream is the rig's state part (harness.rig.state): the true pose sampled at its
        # rate, late by its latency, dropped with its probability: the same code as a flight's rig
        self._mocap = StateSource(
            StateConfig(rate_hz=self.opt.mocap_rate_hz, latency_s=self.opt.mocap_latency_s,
                        dropout=min(self.opt.mocap_dropout, 0.999)),
            np.random.default_rng([self.opt.seed, 2]), self.plant_us,
        )  # fmt: skip
        self._mocap_sent_stamp = -1
        if self.opt.mocap_out:
            mu = parse_url(self.opt.mocap_out)
            self._mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._mocap_addr = (socket.gethostbyname(mu.host), mu.port)
        self.battery_pct = 15.0 if self.fault == "low_battery" else 95.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.wall_start = time.monotonic()

    # --- running ----------------------------------------------------------------------------

    def start(self) -> SimVehicle:
        """Serve in a background thread (tests); `stop()` ends it."""
        self._thread = threading.Thread(target=self.serve, name="sim-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.link.close()
        if self._mocap_sock is not None:
            self._mocap_sock.close()

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve(self, max_wall_s: float | None = None) -> None:
        """The loop: receive, handle, advance the clock, send what is due. Returns on stop() or
        after max_wall_s."""
        wall0 = time.monotonic()
        self._anchor = (wall0, self.t_us)
        self._emit_due(force=True)
        while not self._stop.is_set():
            now = time.monotonic()
            if max_wall_s is not None and now - wall0 > max_wall_s:
                break
            data = self.link.recv_bytes(0.001)
            while data:
                for msg in self.link.parse(data):
                    self._handle(msg)
                data = self.link.recv_bytes(0.0)
            self._flush_delayed()
            now = time.monotonic()
            if not self.opt.lockstep or now - self._last_lockstep_wall > self.opt.idle_s:
                a_wall, a_us = self._anchor
                target = a_us + int((now - a_wall) * 1e6)
                n = (target - self.t_us) // self.plant_us
                if n > 50:  # cannot keep up: let the vehicle's clock fall behind the wall's
                    self.stats["realtime_overruns"] += 1
                    self._anchor = (now, self.t_us + 50 * self.plant_us)
                    n = 50
                for _ in range(max(0, n)):
                    self._plant_step()
                self._emit_due()

    # --- time and physics -------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    def state(self) -> Array:
        return self.plant.state

    def _advance_control_period(self, slot_us: int = 0) -> None:
        """Lockstep: one control period, then on to the first estimator sample stamped a control
        period after the setpoint's slot (its time_boot_ms, the client's tick on this clock; 0: not
        said), so that a client ticking on the first new state of each slot always has its next."""
        for _ in range(self.control_us // self.plant_us):
            self._plant_step()
        target = slot_us + self.control_us
        if 0 < slot_us <= self.t_us:
            for _ in range(self.control_us // self.plant_us):  # at most one more period
                latest = self.estimator.latest
                if latest is None or latest[0] >= target:
                    break
                self._plant_step()
        self._emit_due()
        now = time.monotonic()
        self._last_lockstep_wall = now
        self._anchor = (now, self.t_us)

    def _plant_step(self) -> None:
        """One plant step with the ground: a disarmed vehicle on the ground does not move; an armed
        one is integrated with its motors, whatever they give (its own thrust, the disturbances'
        forces), and the ground holds it at z = 0, level, at its yaw, with the motors as they are
        (the plant's reset with its own motor thrusts). It lifts off when the net force carries it
        above LIFTOFF_M; it touches down when it reaches z = 0."""
        if self.t_us % self.control_us == 0:
            self._control_tick()
        if self.on_ground and not self.armed:
            self.t_us += self.plant_us
            self.estimator.push(self.t_us, self.plant.state)
            self._mocap_tick()
            return
        dt = self.plant_us * 1e-6
        x = self.plant.state
        self.plant.step(dt, self._cmd, self.dist.effect(self.t_s, x))
        self.t_us += self.plant_us
        x = self.plant.state
        if not np.all(np.isfinite(x)):
            self._event("the simulation diverged: reset on the ground, disarmed")
            self.armed = False  # (before the touchdown: the motors stop, not the diverged ones kept)
            self._touchdown(np.zeros(3), 0.0)
        elif x[2] <= 0.0:
            if not self.on_ground:
                r = quat_to_rot(x[QUAT])
                self._touchdown(x[POS], math.atan2(r[1, 0], r[0, 0]))
            self.plant.reset(self._ground_state, self.plant.motor_thrusts_n)
        elif self.on_ground and x[2] > LIFTOFF_M:
            self.on_ground = False
            self.flown = True
            self.landed_since_us = None
            self._event("liftoff")
        self.estimator.push(self.t_us, self.plant.state)
        self._mocap_tick()

    def _touchdown(self, pos: Array, yaw: float) -> None:
        """On the ground at pos's x, y and this yaw: the rest state the ground holds."""
        g = np.zeros(13)
        g[0], g[1] = pos[0], pos[1]
        g[QUAT] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self._ground_state = g
        self.on_ground = True
        self.landed_since_us = self.t_us
        self.plant.reset(g, self.plant.motor_thrusts_n if self.armed else np.zeros(4))
        self._event("touchdown")

    def _control_tick(self) -> None:
        """Once per control period: failsafes, the mode's command, battery, auto-disarm."""
        p = self.param
        if self.fault == "failsafe_hold" and self.mode == "OFFBOARD" and self.t_us - self._mode_t0_us >= 4_000_000:
            self._failsafe(5, "battery low")
        if self.mode == "OFFBOARD" and self.armed:
            last = self._sp.t_us if self._sp is not None else -(10**12)
            if self.t_us - last > p("COM_OF_LOSS_T") * 1e6:
                self._failsafe(int(p("COM_OBL_RC_ACT")), "no offboard signal")
        if self.armed and not self.on_ground and not self.geofence_breached:
            x = self.plant.state
            hor, ver = float(np.linalg.norm(x[:2])), float(x[2])
            h_max, v_max = p("GF_MAX_HOR_DIST"), p("GF_MAX_VER_DIST")
            if (h_max > 0 and hor > h_max) or (v_max > 0 and ver > v_max):
                self.geofence_breached = True
                self._geofence_action(int(p("GF_ACTION")))
        landed_us = self.landed_since_us
        if self.armed and self.on_ground and self.flown and landed_us is not None:  # noqa: SIM102
            if self.t_us - landed_us > p("COM_DISARM_LAND") * 1e6:
                self._disarm("auto-disarmed after landing")
        if self.fault != "low_battery" and self.armed:
            self.battery_pct = max(50.0, self.battery_pct - 0.02 * self.control_us * 1e-6)
        self._cmd = self._mode_command()

    def _mode_command(self) -> Command:
        if not self.armed:
            return CTBR(0.0, np.zeros(3))
        if self.mode == "OFFBOARD":
            sp = self._sp
            if sp is None:
                return CTBR(0.0, np.zeros(3))
            return CTBR(frames.normalized_to_thrust(sp.thrust_norm, self.vp), frames.frd_to_flu(sp.rate_frd_radps))
        x = self.state()
        if self.on_ground and self.mode != "TAKEOFF":
            return CTBR(0.0, np.zeros(3))
        pos = self._hold_pos.copy()
        vel = np.zeros(3)
        t_mode = (self.t_us - self._mode_t0_us) * 1e-6
        if self.mode == "LAND":
            speed = self.param("MPC_LAND_SPEED")
            pos[2] = max(self._hold_pos[2] - speed * t_mode, -0.5)
            vel[2] = -speed
        elif self.mode == "TAKEOFF":
            pos[2] = min(self._hold_pos[2] + 1.0 * t_mode, self._takeoff_alt)
            vel[2] = 1.0 if pos[2] < self._takeoff_alt else 0.0
            if pos[2] >= self._takeoff_alt and abs(x[2] - self._takeoff_alt) < 0.1:
                self._set_mode("HOLD")
        r = quat_to_rot(x[QUAT])
        yaw = math.atan2(r[1, 0], r[0, 0])
        ref = RefWindow(
            t_s=np.array([self.t_s]),
            pos_w_m=pos[None, :],
            vel_w_mps=vel[None, :],
            acc_w_mps2=np.zeros((1, 3)),
            yaw_rad=np.array([self._hold_yaw if self.mode != "TAKEOFF" or not self.on_ground else yaw]),
        )
        return self.autopilot.update(self.t_s, x, ref)

    def _set_mode(self, mode: str, announce: bool = True) -> None:
        """Enter mode. A commanded change is announced at once (a HEARTBEAT, as PX4 answers a
        DO_SET_MODE); a failsafe's (announce False) only in the next HEARTBEAT (1 Hz) and the
        CURRENT_MODE stream, when asked for."""
        if mode == self.mode:
            return
        x = self.state()
        self._hold_pos = x[POS].copy()
        r = quat_to_rot(x[QUAT])
        self._hold_yaw = math.atan2(r[1, 0], r[0, 0])
        self._mode_t0_us = self.t_us
        self.autopilot.reset(self.t_s, x)
        self._event(f"mode {self.mode} -> {mode}")
        self.mode = mode
        if announce:
            self._emit("HEARTBEAT")

    def _failsafe(self, action: int, why: str) -> None:
        self.failsafe = True
        self.stats["failsafes"] += 1
        if action in (6, 7):
            self._disarm(f"failsafe ({why}): {'terminate' if action == 6 else 'disarm'}")
            self._set_mode("HOLD", announce=False)
        elif action in (3, 4):
            self._set_mode("LAND", announce=False)
        else:
            self._set_mode("HOLD", announce=False)
            # PX4 v1.16's failsafe returns to the intended mode when its condition clears: a setpoint
            # arriving again puts it back in OFFBOARD by itself (the real-PX4 trial saw this)
            self._offboard_failsafe = why == "no offboard signal"
        self._statustext(S.MAV_SEVERITY_CRITICAL, f"Failsafe: {why}, activating {self.mode}")

    def _geofence_action(self, action: int) -> None:
        self.stats["geofence_breaches"] += 1
        self._statustext(S.MAV_SEVERITY_CRITICAL, "Geofence violated")
        if action == 2:
            self._set_mode("HOLD")
        elif action in (3, 5):
            self._set_mode("LAND")
        elif action == 4:
            self._disarm("geofence: terminate")

    def _disarm(self, why: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.owner = None
        self._offboard_failsafe = False
        if self.on_ground:  # the motors stop
            self.plant.reset(self._ground_state, np.zeros(4))
        self._event(f"disarmed: {why}")
        if self.mode == "OFFBOARD":
            self._set_mode("HOLD")
        self._emit("HEARTBEAT")

    def _event(self, what: str) -> None:
        self.events.append(Event(self.t_s, time.monotonic(), what))

    def param(self, name: str) -> float:
        return float(self.params[name][0])

    def _apply_param_faults(self) -> None:
        if self.fault == "bad_param":
            self.params["COM_OF_LOSS_T"] = (10.0, PARAM_REAL32)
        if self.fault == "geofence_off":
            self.params["GF_ACTION"] = (0, PARAM_INT32)
            self.params["GF_MAX_HOR_DIST"] = (0.0, PARAM_REAL32)
            self.params["GF_MAX_VER_DIST"] = (0.0, PARAM_REAL32)

    # --- the simulated motion-capture stream --------------------------------------------------

    def _mocap_tick(self) -> None:
        if self._mocap_sock is None or self._mocap_addr is None:
            return
        self._mocap.push(self.t_us, self.state())
        seen = self._mocap.read(self.t_us)
        if seen is None or seen.stamp_us <= self._mocap_sent_stamp:
            return
        self._mocap_sent_stamp = seen.stamp_us
        sample = {"t_us": seen.stamp_us, "pos_m": seen.x[POS].tolist(), "q_wb": seen.x[QUAT].tolist()}
        with contextlib.suppress(OSError):
            self._mocap_sock.sendto(json.dumps(sample).encode(), self._mocap_addr)

    # --- receiving ------------------------------------------------------------------------------

    def _handle(self, msg: Any) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            self.stats["bad_data"] += 1
            return
        self.rx[name] += 1
        handler = getattr(self, f"_on_{name.lower()}", None)
        if handler is not None:
            handler(msg)

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._send(
            self.link.mav.command_ack_encode(
                command, result, 0, 0, target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent()
            )
        )

    def _on_command_long(self, msg: Any) -> None:
        if msg.target_system not in (0, self.opt.system_id):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._ack(msg, msg.command, self._command(msg, msg.command, p))

    def _on_command_int(self, msg: Any) -> None:
        if msg.target_system not in (0, self.opt.system_id):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._ack(msg, msg.command, self._command(msg, msg.command, p))

    def _foreign(self, msg: Any) -> bool:
        return self.armed and self.owner is not None and msg.get_srcSystem() != self.owner

    def _command(self, msg: Any, cmd: int, p: tuple[float, ...]) -> int:
        ok, denied, unsupported = S.MAV_RESULT_ACCEPTED, S.MAV_RESULT_DENIED, S.MAV_RESULT_UNSUPPORTED
        if cmd == S.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self.armed:
                    if self._foreign(msg):
                        self.stats["foreign_commands"] += 1
                        return denied
                    return ok
                why = self._prearm_ok()
                if why is not None:
                    self._statustext(S.MAV_SEVERITY_CRITICAL, why)
                    return denied
                self.armed = True
                self.owner = msg.get_srcSystem()
                self.flown = False
                self.failsafe = False
                self.geofence_breached = False
                self._event(f"armed by system {self.owner}")
                self._emit("HEARTBEAT")
                return ok
            force = abs(p[1] - 21196) < 0.5
            if not self.on_ground and not force:
                return denied
            self._disarm(f"commanded by system {msg.get_srcSystem()}")
            return ok
        if cmd == S.MAV_CMD_DO_SET_MODE:
            if int(p[0]) & S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 0:
                return unsupported
            mode = mode_from_set_mode(int(p[1]), int(p[2]))
            if mode is None:
                return unsupported
            if mode == "OFFBOARD":
                if self._foreign(msg):
                    self.stats["foreign_commands"] += 1
                    return denied
                if not self._offboard_signal_ok():
                    self._statustext(S.MAV_SEVERITY_WARNING, "Switching to Offboard is currently not available")
                    return S.MAV_RESULT_TEMPORARILY_REJECTED
                self.failsafe = False
            elif mode in ("LAND", "RTL"):
                mode = "LAND"
            elif mode == "TAKEOFF":
                return self._command(msg, S.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, math.nan))
            elif mode not in ("HOLD", "POSCTL", "ALTCTL"):
                return unsupported
            elif self._foreign(msg) and self.mode == "OFFBOARD" and mode != "HOLD":
                self.stats["foreign_commands"] += 1
                return denied
            self._offboard_failsafe = False
            self._set_mode(mode)
            return ok
        if cmd == S.MAV_CMD_NAV_LAND:
            self._offboard_failsafe = False
            if self.armed and not self.on_ground:
                self._set_mode("LAND")
            return ok
        if cmd == S.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return denied
            if self._foreign(msg):
                self.stats["foreign_commands"] += 1
                return denied
            alt = self.param("MIS_TAKEOFF_ALT")
            if math.isfinite(p[6]) and p[6] > HOME_LLA[2]:
                alt = p[6] - HOME_LLA[2]
            self._takeoff_alt = self.state()[2] + alt
            self._set_mode("TAKEOFF")
            return ok
        if cmd == S.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1])
        if cmd == S.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = self._msg_name(int(p[0]))
            if name is None:
                return unsupported
            self._send(self.link.mav.message_interval_encode(int(p[0]), max(self.streams[name].interval_us, -1)))
            return ok
        if cmd == S.MAV_CMD_REQUEST_MESSAGE:
            name = self._msg_name(int(p[0])) or {148: "AUTOPILOT_VERSION"}.get(int(p[0]))
            if name is None:
                return unsupported
            self._emit(name)
            return ok
        if cmd == S.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._emit("AUTOPILOT_VERSION")
            return ok
        return unsupported

    def _msg_name(self, msg_id: int) -> str | None:
        cls = mav.mavlink_map.get(msg_id)
        name = getattr(cls, "msgname", None)
        return name if name in self.streams else None

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        name = self._msg_name(msg_id)
        if name is None:
            return S.MAV_RESULT_UNSUPPORTED
        if name in NO_INTERVAL:
            return S.MAV_RESULT_FAILED
        st = self.streams[name]
        default = DEFAULT_RATES_HZ[name]
        if interval_us < 0:
            st.interval_us = -1
        elif interval_us == 0:
            st.interval_us = round(1e6 / default) if default > 0 else -1
        else:
            st.interval_us = max(int(interval_us), self.plant_us)
        if name in ESTIMATE_STREAMS and st.interval_us > 0:  # no faster than EKF2 makes them
            st.interval_us = max(st.interval_us, round(EKF2_GRID_S * 1e6))
        if self.fault == "slow_rate" and name in STATE_STREAMS and st.interval_us > 0:
            st.interval_us = max(st.interval_us, 50_000)
        st.next_us = self.t_us
        return S.MAV_RESULT_ACCEPTED

    def _offboard_signal_ok(self) -> bool:
        sp = self._sp
        if sp is None or self._stream_start_us is None:
            return False
        return self.t_us - sp.t_us < 500_000 and sp.t_us - self._stream_start_us > 1_000_000

    def _on_set_attitude_target(self, msg: Any) -> None:
        src = msg.get_srcSystem()
        if msg.target_system != self.opt.system_id:
            self._reject("target", f"setpoint for system {msg.target_system}, this is {self.opt.system_id}")
            return
        if self._foreign(msg):
            self._reject("foreign", f"setpoint from system {src} while system {self.owner} flies")
            return
        mask = int(msg.type_mask)
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
        values = [*rates, msg.thrust] + ([] if mask & 128 else list(msg.q))
        if not all(math.isfinite(v) for v in values):
            self._reject("nan", "setpoint with a non-finite value")
            return
        if mask & 128 == 0 or mask & 0b1000111:
            self._reject("type_mask", f"type_mask {mask}: only body rates + thrust (128) are supported")
            return
        if not 0.0 <= msg.thrust <= 1.0 or np.abs(rates).max() > MAX_RATE_RADPS:
            self._reject("range", f"setpoint out of range (thrust {msg.thrust:.3f}, rates {rates.round(2).tolist()})")
            return
        self.stats["setpoints_accepted"] += 1
        if self.armed and self.flown and self.mode != "OFFBOARD":
            self.stats["setpoints_outside_offboard"] += 1  # after a failsafe: a client that has not noticed
        prev = self._sp
        if prev is None or self._sp_sender != src or self.t_us - prev.t_us >= 500_000:
            self._stream_start_us = self.t_us
        self._sp_sender = src
        self._sp = _Setpoint(float(msg.thrust), rates, self.t_us)
        if self._offboard_failsafe and self.armed and self.mode == "HOLD":
            self._offboard_failsafe = False
            self.failsafe = False
            self._event("offboard signal back: the failsafe returns to OFFBOARD")
            self._set_mode("OFFBOARD", announce=False)
        if self.mode == "OFFBOARD" and self.armed:
            self._cmd = self._mode_command()
        if self.opt.lockstep:
            self._advance_control_period(int(msg.time_boot_ms) * 1000)

    def _reject(self, kind: str, text: str) -> None:
        self.stats[f"setpoints_rejected_{kind}"] += 1
        self._statustext(S.MAV_SEVERITY_WARNING, f"Offboard: {text}", key=kind)

    def _on_param_request_list(self, msg: Any) -> None:
        if msg.target_system not in (0, self.opt.system_id):
            return
        for idx, name in enumerate(self.params):
            self._send_param(name, idx)

    def _on_param_request_read(self, msg: Any) -> None:
        if msg.target_system not in (0, self.opt.system_id):
            return
        names = list(self.params)
        name = param_name(msg.param_id)
        if msg.param_index >= 0 and msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self.params:
            self._send_param(name, names.index(name))

    def _on_param_set(self, msg: Any) -> None:
        if msg.target_system not in (0, self.opt.system_id):
            return
        name = param_name(msg.param_id)
        if name not in self.params:
            return  # PX4 stays silent on an unknown name; the client times out
        _, ptype = self.params[name]
        value = param_from_wire(msg.param_value, ptype, bytewise=self.fault != "not_px4")
        if isinstance(value, float) and not math.isfinite(value):
            value = self.params[name][0]
        self.params[name] = (value, ptype)
        self._send_param(name, list(self.params).index(name))

    def _send_param(self, name: str, index: int) -> None:
        value, ptype = self.params[name]
        wire = param_to_wire(value, ptype, bytewise=self.fault != "not_px4")
        self._send(self.link.mav.param_value_encode(name.encode(), wire, ptype, len(self.params), index))

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            self._send(self.link.mav.timesync_encode(self.t_us * 1000 + 1, msg.ts1))

    def _on_ping(self, msg: Any) -> None:
        if msg.target_system == 0:
            self._send(self.link.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_odometry(self, msg: Any) -> None:
        """External pose input, routed as PX4 v1.16 routes it: VISION (and VIO) to EKF2, which fuses
        its position (and, with EKF2_EV_CTRL's yaw bit, takes its frame); MOCAP to a topic EKF2 does
        not read (counted, not fused). Pose variances of zero are counted (PX4 copies the diagonal
        element by element: zero says a perfect pose)."""
        self.mocap_rx.append((time.monotonic(), msg))
        if msg.estimator_type not in (S.MAV_ESTIMATOR_TYPE_VISION, S.MAV_ESTIMATOR_TYPE_VIO):
            self.stats["external_odometry_not_fused"] += 1
            return
        cov = list(msg.pose_covariance)
        if not math.isnan(cov[0]) and min(cov[j] for j in (0, 6, 11, 15, 18, 20)) <= 0.0:
            self.stats["vision_zero_variance"] += 1
        if msg.frame_id == S.MAV_FRAME_LOCAL_FRD:
            pos, q = frames.mocap_from_local_frd(np.array([msg.x, msg.y, msg.z]), np.array(msg.q))
        else:
            x = frames.state_from_px4(np.array([msg.x, msg.y, msg.z]), np.zeros(3), np.array(msg.q), np.zeros(3))
            pos, q = x[POS], x[QUAT]
        if self._vision is None or self.t_us - self._vision[0] >= 500_000:
            self._vision_since_us = self.t_us
        self._vision = (self.t_us, pos, q)
        self.stats["vision_fused"] += 1

    # --- sending ----------------------------------------------------------------------------

    def _send(self, msg: Any) -> None:
        if self.fault == "high_latency":
            with self.link._lock:
                raw = msg.pack(self.link.mav)
            self._delayed.append((time.monotonic() + LATENCY_FAULT_S, raw))
            return
        self.link.send(msg)

    def _flush_delayed(self) -> None:
        now = time.monotonic()
        while self._delayed and self._delayed[0][0] <= now:
            self.link.write(self._delayed.popleft()[1])

    def _statustext(self, severity: int, text: str, key: str | None = None) -> None:
        k = key or text
        now = time.monotonic()
        if now - self._statustext_last.get(k, -1e9) < 1.0:
            return
        self._statustext_last[k] = now
        self._send(self.link.mav.statustext_encode(severity, text[:50].encode()))

    def _emit_due(self, force: bool = False) -> None:
        for name, st in self.streams.items():
            if st.interval_us <= 0:
                continue
            if force or self.t_us >= st.next_us:
                self._emit(name)
                st.next_us += st.interval_us
                if st.next_us <= self.t_us:
                    st.next_us = self.t_us + st.interval_us

    def _prearm_ok(self) -> str | None:
        """None, or why arming is denied (PX4's STATUSTEXT)."""
        if self.fault == "estimator_unhealthy":
            return "Arming denied: pre-arm checks failed"
        if self._vision_frame() and self._vision_since_us is not None and (
            self.t_us - self._vision_since_us < VISION_ALIGN_S * 1e6
        ):
            return "Preflight Fail: heading estimate not stable"
        return None

    def _landed_state(self) -> int:
        if self.on_ground:
            return S.MAV_LANDED_STATE_ON_GROUND
        if self.mode == "LAND":
            return S.MAV_LANDED_STATE_LANDING
        if self.mode == "TAKEOFF":
            return S.MAV_LANDED_STATE_TAKEOFF
        return S.MAV_LANDED_STATE_IN_AIR

    def _vision_fused(self) -> bool:
        """EKF2 fuses the vision pose: VISION odometry received within the last 0.5 s with
        EKF2_EV_CTRL's horizontal position bit (1) set."""
        v = self._vision
        return v is not None and self.t_us - v[0] < 500_000 and int(self.param("EKF2_EV_CTRL")) & 1 == 1

    def _vision_frame(self) -> bool:
        """EKF2 fuses the vision yaw (EKF2_EV_CTRL bit 3): its local frame is the vision's."""
        return self._vision_fused() and int(self.param("EKF2_EV_CTRL")) & 8 == 8

    def _estimate(self, name: str) -> tuple[int, Array]:
        """(stamp_us, state) of the estimate a state message reports: EKF2's on its grid (the
        estimator of harness.rig.state), the vision pose where it is fused, frozen under
        stale_position."""
        if self.fault == "stale_position" and name in ("ODOMETRY", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            if self._stale is None:
                self._stale = (self.t_us, self.state())
            return self._stale
        latest = self.estimator.latest
        stamp, x = latest if latest is not None else (self.t_us, self.state())
        if self._vision_fused():
            assert self._vision is not None
            x = x.copy()
            x[POS], x[QUAT] = self._vision[1], self._vision[2]
        return stamp, x

    def _px4_state(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """(pos, vel, q, rate) in PX4's local frame: NED, or the vision's FRD when its yaw is fused."""
        return frames.state_to_local_frd(x) if self._vision_frame() else frames.state_to_px4(x)

    def _emit(self, name: str) -> None:  # one branch per message, in one place
        m = self.link.mav
        t_us = self.t_us
        ms = (t_us // 1000) & 0xFFFFFFFF
        if name == "HEARTBEAT":
            base = S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | S.MAV_MODE_FLAG_STABILIZE_ENABLED
            if self.armed:
                base |= S.MAV_MODE_FLAG_SAFETY_ARMED
            if self.mode in ("OFFBOARD", "HOLD", "LAND", "TAKEOFF", "RTL", "POSCTL"):
                base |= S.MAV_MODE_FLAG_GUIDED_ENABLED
            if self.mode in ("HOLD", "LAND", "TAKEOFF", "RTL"):
                base |= S.MAV_MODE_FLAG_AUTO_ENABLED
            status = S.MAV_STATE_ACTIVE if self.armed else S.MAV_STATE_STANDBY
            if self.failsafe:
                status = S.MAV_STATE_CRITICAL
            autopilot = S.MAV_AUTOPILOT_ARDUPILOTMEGA if self.fault == "not_px4" else S.MAV_AUTOPILOT_PX4
            self._send(m.heartbeat_encode(S.MAV_TYPE_QUADROTOR, autopilot, base, px4_custom_mode(self.mode), status))
        elif name == "SYS_STATUS":
            present = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | S.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | S.MAV_SYS_STATUS_SENSOR_GPS
                       | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                       | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY
                       | S.MAV_SYS_STATUS_PREARM_CHECK | S.MAV_SYS_STATUS_GEOFENCE)  # fmt: skip
            health = present
            if self.fault == "estimator_unhealthy":
                health &= ~(S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_PREARM_CHECK)
            if self.fault == "low_battery":
                health &= ~S.MAV_SYS_STATUS_SENSOR_BATTERY
            mv = int(self._cell_v() * self.param("BAT1_N_CELLS") * 1000)
            pct = int(self.battery_pct)
            self._send(m.sys_status_encode(present, present, health, 250, mv, -1, pct, 0, 0, 0, 0, 0, 0))
        elif name == "BATTERY_STATUS":
            n = int(self.param("BAT1_N_CELLS"))
            cells = [int(self._cell_v() * 1000)] * n + [65535] * (10 - n)
            self._send(m.battery_status_encode(0, S.MAV_BATTERY_FUNCTION_ALL, S.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                                               -1, -1, -1, int(self.battery_pct)))  # fmt: skip
        elif name in ("ATTITUDE_QUATERNION", "ATTITUDE"):
            x = self.state()
            _, _, q, w = frames.state_to_px4(x)
            if name == "ATTITUDE":
                roll, pitch, yaw = frames.euler_from_quat(q)
                self._send(m.attitude_encode(ms, roll, pitch, yaw, *w))
            else:
                self._send(m.attitude_quaternion_encode(ms, *q, *w))
        elif name in ("LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT"):
            te, x = self._estimate(name)
            p, v, q, w = self._px4_state(x)
            if name == "LOCAL_POSITION_NED":
                self._send(m.local_position_ned_encode((te // 1000) & 0xFFFFFFFF, *p, *v))
            elif name == "ODOMETRY":  # as PX4 v1.16: the velocity in the local frame (child_frame_id LOCAL_NED)
                cov = [math.nan] + [0.0] * 20
                self._send(m.odometry_encode(te, S.MAV_FRAME_LOCAL_NED, S.MAV_FRAME_LOCAL_NED, *p, q, *v, *w, cov,
                                             cov, 0, S.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100))  # fmt: skip
            else:
                lat, lon, alt = frames.ned_to_geodetic(p, *HOME_LLA)
                hdg = int(math.degrees(frames.euler_from_quat(q)[2]) % 360 * 100)
                self._send(m.global_position_int_encode((te // 1000) & 0xFFFFFFFF, int(lat * 1e7), int(lon * 1e7),
                                                        int(alt * 1000), int(-p[2] * 1000), *(int(c * 100) for c in v),
                                                        hdg))  # fmt: skip
        elif name == "EXTENDED_SYS_STATE":
            self._send(m.extended_sys_state_encode(S.MAV_VTOL_STATE_UNDEFINED, self._landed_state()))
        elif name == "HOME_POSITION":
            lat, lon, alt = HOME_LLA
            self._send(m.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0.0, 0.0, 0.0,
                                              [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us))  # fmt: skip
        elif name == "ESTIMATOR_STATUS":
            good = (S.ESTIMATOR_ATTITUDE | S.ESTIMATOR_VELOCITY_HORIZ | S.ESTIMATOR_VELOCITY_VERT
                    | S.ESTIMATOR_POS_HORIZ_REL | S.ESTIMATOR_POS_HORIZ_ABS | S.ESTIMATOR_POS_VERT_ABS
                    | S.ESTIMATOR_PRED_POS_HORIZ_REL | S.ESTIMATOR_PRED_POS_HORIZ_ABS)  # fmt: skip
            bad = self.fault == "estimator_unhealthy"
            ratio = 1.5 if bad else 0.1
            flags = (S.ESTIMATOR_ATTITUDE | S.ESTIMATOR_ACCEL_ERROR) if bad else good
            self._send(m.estimator_status_encode(t_us, flags, ratio, ratio, ratio, ratio, 0.0, 0.0, 0.01, 0.01))
        elif name == "ACTUATOR_OUTPUT_STATUS":
            motors = self.vp.command_from_thrust(self.plant.motor_thrusts_n) if self.armed else np.zeros(4)
            pwm = PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * motors  # raw outputs, as PX4 sends them
            self._send(m.actuator_output_status_encode(t_us, 4, [*(float(u) for u in pwm), *([0.0] * 28)]))
        elif name == "HIL_STATE_QUATERNION":  # SITL's ground truth: time_usec 0, integers as PX4 scales them
            x = self.plant.state
            pn, vn, q, w = frames.state_to_px4(x)
            lat, lon, alt = frames.ned_to_geodetic(pn, *HOME_LLA)
            self._send(m.hil_state_quaternion_encode(0, q, *w, round(lat * 1e7), round(lon * 1e7),
                                                     round(alt * 1000), *(round(c * 100) for c in vn),
                                                     0, 0, 0, 0, 0))  # fmt: skip
        elif name == "CURRENT_MODE":
            intended = "OFFBOARD" if self._offboard_failsafe else self.mode
            self._send(m.current_mode_encode(0, px4_custom_mode(self.mode), px4_custom_mode(intended)))
        elif name == "GPS_GLOBAL_ORIGIN":
            lat, lon, alt = HOME_LLA
            self._send(m.gps_global_origin_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), t_us))
        elif name == "SYSTEM_TIME":
            self._send(m.system_time_encode(int(time.time() * 1e6), ms))
        elif name == "AUTOPILOT_VERSION":
            caps = (S.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | S.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | S.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | S.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | S.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)  # fmt: skip
            version = (1 << 24) | (16 << 16) | (0 << 8) | 255  # v1.16.0 release
            d = self.served_digests
            uid2 = list(self.scenario_name.encode()[:18].ljust(18, b"\0"))
            self._send(m.autopilot_version_encode(caps, version, 0, 0, 0, d["trajectory"], d["disturbances"],
                                                  d["vehicle"], 0, 0, SIM_VEHICLE_UID, uid2))  # fmt: skip

    def _cell_v(self) -> float:
        if self.fault == "low_battery":
            return 3.45
        return 3.5 + 0.7 * self.battery_pct / 100.0

    def summary(self) -> dict[str, Any]:
        """What happened: counters, events, the messages received (for --stats and tests)."""
        return {
            "vehicle_time_s": self.t_s,
            "wall_s": time.monotonic() - self.wall_start,
            "armed": self.armed,
            "mode": self.mode,
            "fault": self.fault,
            "stats": dict(self.stats),
            "received": dict(self.rx),
            "mocap_odometry_received": len(self.mocap_rx),
            "events": [{"t_s": round(e.t_s, 4), "what": e.what} for e in self.events],
        }



def serve_command(
    connect: str,
    lockstep: bool,
    scenario: Path | None,
    vehicle: str | None,
    fault: str | None,
    duration_s: float | None,
    stats_file: Path | None,
    mocap_out: str | None = None,
    mocap_rate_hz: float = 200.0,
    mocap_latency_s: float = 0.0,
    mocap_dropout: float = 0.0,
    echo: Callable[[str], None] | None = None,
) -> tuple[int, list[str | TextTable]]:
    """`sampi sim-vehicle`: serve until Ctrl-C / SIGTERM / duration_s; (exit code, lines: the
    counters as a table). echo(line) says, before it serves, where it sends and that it waits."""
    import signal

    from harness.mavlink.link import LinkError
    from harness.scenario_io import ScenarioError, load_scenario

    try:
        loaded = load_scenario(scenario) if scenario is not None else default_loaded()
        if vehicle is not None:
            loaded = loaded.model_copy(update={"plant_vehicle": load_vehicle(vehicle)})
        opt = SimOptions(
            connect=connect, lockstep=lockstep, fault=fault, mocap_out=mocap_out, mocap_rate_hz=mocap_rate_hz,
            mocap_latency_s=mocap_latency_s, mocap_dropout=mocap_dropout, seed=loaded.scenario.seed,
        )  # fmt: skip
        sim = SimVehicle(loaded, opt)
    except ScenarioError as e:
        return 2, [f"error: {m}" for m in e.messages]
    except LinkError as e:
        return 2, [f"error: --connect {e}"]
    except ValueError as e:
        return 2, [f"error: --fault: {e}"]

    def stop(signum: int, frame: Any) -> None:
        sim._stop.set()

    old = signal.signal(signal.SIGTERM, stop)
    if echo is not None:
        echo(serving_line(sim, loaded, connect, duration_s))
    try:
        sim.serve(max_wall_s=duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        sim.link.close()
    summary = sim.summary()
    if stats_file is not None:
        stats_file.write_text(json.dumps(summary, indent=2) + "\n")
    rows = [[name, str(n)] for name, n in sorted(summary["stats"].items())]
    rows += [["messages received", str(sum(summary["received"].values()))], ["events", str(len(summary["events"]))]]
    title = f"sim-vehicle: {summary['vehicle_time_s']:.1f} s vehicle time in {summary['wall_s']:.1f} s wall time"
    lines: list[str | TextTable] = [TextTable(title, ("counter", "count"), rows)]
    if not summary["stats"].get("setpoints_accepted"):
        lines.append("no setpoint was accepted (no client flew it)")
    return 0, lines


def serving_line(sim: SimVehicle, loaded: LoadedScenario, connect: str, duration_s: float | None) -> str:
    """What `sampi sim-vehicle` says before it serves: what it flies, where it sends, that it waits."""
    url = sim.link.url
    vehicle = loaded.plant_vehicle or loaded.vehicle
    clock = "lockstep: its clock waits for setpoints" if sim.opt.lockstep else "realtime: its clock runs on the wall"
    until = f"for {duration_s:g} s" if duration_s is not None else "until Ctrl-C or SIGTERM"
    to = f"sends to {url.host}:{url.port}" if url.scheme == "udpout" else f"on {url.scheme}://{url.host}:{url.port}"
    return (f"sim-vehicle: {sim.plant.name} plant, vehicle {vehicle.name}, as PX4 system {sim.opt.system_id}; {to} "
            f"(the client listens there: --connect {connect}); waiting for a client, {until} ({clock})")
