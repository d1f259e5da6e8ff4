"""`sampi run SCENARIO --backend mavlink --connect URL`: the scenario flown on a PX4 over the wire.

The same build() and the same runner: `VehiclePlant` looks like a plant to `harness.runner.fly`
(it sends the command and returns the measured state), so the controllers, gates, FlightLog and
records are the ones of an in-process run.

    MAVSDK (native 4.x)  connection (raw:// over our socket), autopilot type, health, parameters,
                         arming, hold and land
    pymavlink            the SET_ATTITUDE_TARGET stream (type_mask 128: body rates and normalized
                         thrust, attitude ignored), DO_SET_MODE to OFFBOARD, SET_MESSAGE_INTERVAL
                         and the state at rate (ODOMETRY; ATTITUDE_QUATERNION, LOCAL_POSITION_NED)

One socket: pymavlink owns it and hands every byte to MAVSDK (MAVSDK's raw:// connection), so a
serial port or a UDP port serves both. Offboard is entered with DO_SET_MODE from the stream's own
link, not with MAVSDK's Offboard plugin: that plugin re-sends its last setpoint at 20 Hz by
itself, which would interleave a stale command with the 100 Hz stream (PX4 applies the newest
message) and, in lockstep, advance the vehicle's clock. So a hung controller here means no
setpoints at all: PX4's COM_OF_LOSS_T failsafe stands behind our own watchdog.

Time: each control tick waits for the first state whose vehicle time (ODOMETRY.time_usec) is at
least one control period after the previous tick's, so the flight is paced and logged in the
vehicle's clock (a lockstep SITL runs as fast as the loop; a real vehicle in real time).

The watchdog (its own thread, in the vehicle's time) aborts on: a controller stall (no new
command within `stall_periods` control periods), link loss (nothing received for
`link_timeout_s`), the vehicle leaving OFFBOARD or disarming, our geofence (PX4's GF_MAX_* with a
margin). Gate breaches (max error, tilt, floor) end the flight in the runner. Every end (the
scenario completed, a breach, an abort, Ctrl-C, SIGTERM) commands hold, then land, and waits for
the landing; the logs and report are written in every case.
"""

from __future__ import annotations

import _thread
import contextlib
import gc
import json
import math
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from harness.core import CTBR, NX, POS, QUAT, Array, Command, Controller, Effect, ExitStatus, VehicleParams
from harness.flightlog import FlightLog
from harness.mavlink import frames
from harness.mavlink.link import Link, LinkError, Url, mav, param_name, parse_url, px4_mode_name
from harness.texttable import TextTable
from harness.trajectories import ref_window

S = mav
TYPE_MASK_RATES_THRUST = 128  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class BackendError(Exception):
    """The vehicle cannot be flown (nothing was flown): exit 2, or `exit_code` (1: refused by the
    preflight checks)."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class VehicleAbort(Exception):
    """The watchdog or a geofence ended the flight."""


@dataclass
class BackendOptions:
    connect: str = "udpin://127.0.0.1:14540"
    mocap: str | None = None  # udpin://HOST:PORT of a mocap stream (JSON samples, see harness.mavlink.mocap)
    mocap_forward_hz: float = 50.0
    heartbeat_timeout_s: float = 5.0
    command_timeout_s: float = 2.0
    link_timeout_s: float = 1.0
    # our stall limit in the vehicle's time: a tick's state comes at most one control period plus
    # one estimator step (PX4: 8 ms) after the last, its step has the control period (10 ms), so
    # 50 ms is a controller that missed about three deadlines in a row; it must stay below PX4's
    # COM_OF_LOSS_T (0.5 s: PX4's own failsafe stands behind it) and at most 100 ms
    stall_s: float = 0.05
    state_rate_hz: float = 250.0  # ODOMETRY asked for at this rate: PX4 sends it at its EKF2's (124-125 Hz)
    truth_rate_hz: float = 50.0  # HIL_STATE_QUATERNION (SITL's ground truth) asked for at this rate
    mode_rate_hz: float = 20.0  # CURRENT_MODE asked for at this rate (HEARTBEAT stays at 1 Hz)
    mocap_pos_std_m: float = 0.001  # the mocap's pose noise, sent as ODOMETRY's pose covariance
    mocap_att_std_rad: float = 0.005
    converge_timeout_s: float = 20.0  # with mocap, before arming: how long the estimate may take to agree
    converge_m: float = 0.1  # ... within this distance of the mocap
    land_timeout_s: float = 30.0
    approach_speed_mps: float = 0.5
    settle_s: float = 2.0
    prestream_s: float = 1.2  # PX4 enters OFFBOARD after > 1 s of setpoints above 2 Hz
    geofence_margin_m: float = 0.5
    hang_s: float = 1.0  # after an abort, interrupt a controller that has not returned
    echo: Any = None  # fn(line): what the run says as it goes (a note before arming)


@dataclass
class _State:
    t_us: int = -1
    x: Array = field(default_factory=lambda: np.full(NX, np.nan))
    wall: float = 0.0


@dataclass
class _Truth:
    """A ground-truth sample (HIL_STATE_QUATERNION): the vehicle time of the newest estimate when
    it arrived (SITL stamps it 0), its arrival, and the state in the local ENU frame."""

    t_us: int
    wall: float
    x: Array


class VehicleLink:
    """The connection: our socket, MAVSDK on top, a reader thread keeping the latest state."""

    def __init__(self, opt: BackendOptions) -> None:
        self.opt = opt
        try:
            url = parse_url(opt.connect)
        except LinkError as e:
            raise BackendError(f"--connect {e}") from None
        from mavsdk import ComponentType, Configuration, Mavsdk

        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.system_id = int(cfg.system_id)
        try:
            self.link = Link(url, self.system_id, 191)
        except LinkError as e:
            raise BackendError(f"--connect {e}") from None
        self.url = url
        self.mavsdk = Mavsdk(cfg)
        self.mavsdk.add_any_connection("raw://")
        self._raw_sub = self.mavsdk.subscribe_raw_bytes_to_be_sent(self.link.write)
        self.cond = threading.Condition()
        self.state = _State()
        self.att_rates_frd = np.zeros(3)
        self.motors_norm = np.full(4, np.nan)
        self.motors_raw: str | None = None  # how ACTUATOR_OUTPUT_STATUS read: "pwm_us" or "normalized"
        self.truth: list[_Truth] = []  # HIL_STATE_QUATERNION (SITL's ground truth), when the vehicle sends it
        self.truth_lla = (math.nan, math.nan, math.nan)  # the newest truth's geodetic position
        self.raw_estimate_pos: Array | None = None  # ODOMETRY's position before the mocap is merged in
        self.origin_lla: tuple[float, float, float] | None = None  # GPS_GLOBAL_ORIGIN (deg, deg, m)
        self._origin_from_truth = False
        self.takeoff_alt_m: float | None = None  # the truth's altitude at arming: z = 0 there
        self.local_frame = "ned"  # "mocap_frd" when PX4's frame is the mocap's (vision yaw fused)
        self.mode_changes: list[tuple[float, str, str]] = []  # (wall, mode, from which message)
        self.mode = "UNKNOWN"
        self.armed = False
        self.autopilot_id = -1
        self.target = (1, 1)
        self.landed_state = 0
        self.last_rx_wall = time.monotonic()
        self.heartbeat_walls: list[float] = []
        self.statustexts: list[tuple[float, str]] = []
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self.rx: dict[str, int] = {}
        self.state_times_us: list[int] = []
        self.mocap: MocapInput | None = None
        self.autopilot_version: Any = None
        self.listeners: list[Any] = []  # fn(msg, wall) for every message, on the reader thread (preflight)
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, name="mavlink-reader", daemon=True)
        self._reader.start()
        self.system: Any = None

    def connect(self) -> None:
        """Wait for a PX4 autopilot; raises BackendError (no heartbeat, not PX4)."""
        system = self.mavsdk.first_autopilot(self.opt.heartbeat_timeout_s)
        if system is None:
            wait = self.opt.heartbeat_timeout_s
            raise BackendError(f"no heartbeat from an autopilot at {self.url} within {wait:g} s")
        from mavsdk import Autopilot

        deadline = time.monotonic() + 2.0
        while self.autopilot_id < 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        mavsdk_says = system.autopilot_type()
        if self.autopilot_id != S.MAV_AUTOPILOT_PX4 or mavsdk_says not in (Autopilot.PX4, Autopilot.UNKNOWN):
            raise BackendError(
                f"the autopilot at {self.url} is not PX4 (HEARTBEAT autopilot {self.autopilot_id}); "
                "the MAVLink backend speaks PX4's offboard protocol only"
            )
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self.system = system
        self.telemetry = Telemetry(system)
        self.action = Action(system)
        self.param = Param(system)

    def _read(self) -> None:
        while not self._stop.is_set():
            data = self.link.recv_bytes(0.005)
            if not data:
                continue
            with contextlib.suppress(Exception):
                self.mavsdk.pass_received_raw_bytes(data)
            for msg in self.link.parse(data):
                self._on(msg)

    def _on(self, msg: Any) -> None:
        name = msg.get_type()
        now = time.monotonic()
        self.last_rx_wall = now
        self.rx[name] = self.rx.get(name, 0) + 1
        for fn in self.listeners:
            fn(msg, now)
        if name == "HEARTBEAT":
            if msg.type in (S.MAV_TYPE_GCS,) or msg.autopilot == S.MAV_AUTOPILOT_INVALID:
                return
            self.autopilot_id = int(msg.autopilot)
            self.target = (msg.get_srcSystem(), msg.get_srcComponent())
            self._set_mode(px4_mode_name(msg.custom_mode), "HEARTBEAT", now)
            self.armed = bool(msg.base_mode & S.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_walls.append(now)
        elif name == "CURRENT_MODE":
            self._set_mode(px4_mode_name(msg.custom_mode), "CURRENT_MODE", now)
        elif name == "ODOMETRY":
            body = msg.child_frame_id == S.MAV_FRAME_BODY_FRD
            x = frames.state_from_odometry(
                np.array([msg.x, msg.y, msg.z]), np.array(msg.q), np.array([msg.vx, msg.vy, msg.vz]), body,
                np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]), local=self.local_frame,
            )  # fmt: skip
            self.raw_estimate_pos = x[POS].copy()
            if self.mocap is not None:
                x = self.mocap.merge(x)
            with self.cond:
                if msg.time_usec > self.state.t_us:
                    self.state = _State(int(msg.time_usec), x, now)
                    self.state_times_us.append(int(msg.time_usec))
                self.cond.notify_all()
        elif name == "HIL_STATE_QUATERNION":
            self._on_truth(msg, now)
        elif name == "GPS_GLOBAL_ORIGIN":
            if self.origin_lla is None or self._origin_from_truth:  # the estimator's origin: once
                self.origin_lla = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                self._origin_from_truth = False
                self.truth.clear()  # (samples placed from a stand-in origin: before arming, not judged)
        elif name == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif name == "ACTUATOR_OUTPUT_STATUS":
            raw = np.array(msg.actuator[:4], dtype=float)
            self.motors_raw, self.motors_norm = frames.motor_outputs_normalized(raw)
        elif name == "COMMAND_ACK":
            with self.cond:
                self.acks[int(msg.command)] = int(msg.result)
                self.cond.notify_all()
        elif name == "STATUSTEXT":
            self.statustexts.append((now, str(msg.text)))
        elif name == "AUTOPILOT_VERSION":
            with self.cond:
                self.autopilot_version = msg
                self.cond.notify_all()
        elif name == "PARAM_VALUE":
            self.params[param_name(msg.param_id)] = float(msg.param_value)

    def _set_mode(self, mode: str, source: str, wall: float) -> None:
        if mode != self.mode:
            self.mode_changes.append((wall, mode, source))
        self.mode = mode

    def _on_truth(self, msg: Any, wall: float) -> None:
        """HIL_STATE_QUATERNION -> the local ENU truth: horizontally from the estimator's origin
        (GPS_GLOBAL_ORIGIN; before it came, from the first sample), in height from the take-off point
        (the truth's altitude at arming); stamped with the newest estimate's vehicle time."""
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        self.truth_lla = (lat, lon, alt)
        if self.origin_lla is None:  # no GPS_GLOBAL_ORIGIN (yet): the first sample stands in
            self.origin_lla = (lat, lon, alt)
            self._origin_from_truth = True
        ground = self.takeoff_alt_m if self.takeoff_alt_m is not None else self.origin_lla[2]
        x = frames.state_from_hil_state(
            (lat, lon, alt), self.origin_lla, ground, np.array(msg.attitude_quaternion),
            np.array([msg.vx, msg.vy, msg.vz]) * 0.01, np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
        )  # fmt: skip
        self.truth.append(_Truth(self.state.t_us, wall, x))

    # --- commands over our own link ---------------------------------------------------------

    def command(self, command: int, *params: float, timeout_s: float | None = None) -> int:
        """COMMAND_LONG with up to three tries; the COMMAND_ACK result (-1: no answer)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        timeout = timeout_s if timeout_s is not None else self.opt.command_timeout_s
        for attempt in range(3):
            with self.cond:
                self.acks.pop(command, None)
            self.link.send(self.link.mav.command_long_encode(*self.target, command, attempt, *p))
            deadline = time.monotonic() + timeout / 3
            with self.cond:
                while command not in self.acks:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self.cond.wait(left)
                if command in self.acks:
                    return self.acks[command]
        return -1

    def set_interval(self, msg_id: int, rate_hz: float) -> bool:
        return self.command(S.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz) == S.MAV_RESULT_ACCEPTED

    def send_setpoint(self, cmd: Command, params: VehicleParams, t_us: int) -> None:
        """SET_ATTITUDE_TARGET; its time_boot_ms is the tick's slot on the vehicle's clock, t_us (PX4
        does not read it; sim-vehicle's lockstep advances to the next slot's state by it)."""
        if not isinstance(cmd, CTBR):
            raise VehicleAbort("the MAVLink backend flies CTBR commands only (this controller gave a wrench)")
        thrust = frames.thrust_to_normalized(float(cmd.thrust_n), params)
        rates = np.clip(frames.flu_to_frd(np.asarray(cmd.rate_b_radps, dtype=float)), -29.0, 29.0)
        msg = self.link.mav.set_attitude_target_encode(
            (t_us // 1000) & 0xFFFFFFFF, *self.target, TYPE_MASK_RATES_THRUST, [1.0, 0.0, 0.0, 0.0], *rates, thrust
        )
        self.link.send(msg)

    def wait_state(self, after_us: int, timeout_s: float) -> _State:
        """The first state with vehicle time >= after_us; raises VehicleAbort on silence."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while self.state.t_us < after_us:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise VehicleAbort(f"link lost: no vehicle state for {timeout_s:g} s")
                self.cond.wait(left)
            return self.state

    def read_params(self, names: list[str]) -> dict[str, float]:
        """Each parameter through MAVSDK's Param plugin; raises BackendError on a timeout."""
        from mavsdk.plugins.param import ParamError

        out: dict[str, float] = {}
        for n in names:
            try:
                try:
                    out[n] = float(self.param.get_param_float(n))
                except ParamError as e:
                    if "WRONG_TYPE" not in str(e) and "TYPE_MISMATCH" not in str(e):
                        raise
                    out[n] = float(self.param.get_param_int(n))
            except ParamError as e:
                raise BackendError(f"parameter {n}: {e.result.name.lower()} reading it from the vehicle") from None
        return out

    def served_scenario(self, timeout_s: float = 1.0) -> tuple[str, dict[str, list[int]]] | None:
        """A sampi sim-vehicle's scenario name and the digests of what it flies (AUTOPILOT_VERSION,
        asked for when MAVSDK has not yet had it); None for any other autopilot (a PX4)."""
        if self.autopilot_version is None:
            self.command(S.MAV_CMD_REQUEST_MESSAGE, S.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=timeout_s)
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while self.autopilot_version is None and time.monotonic() < deadline:
                self.cond.wait(max(0.0, deadline - time.monotonic()))
        from harness.mavlink.sim_vehicle import SIM_VEHICLE_UID

        av = self.autopilot_version
        if av is None or int(av.uid) != SIM_VEHICLE_UID:
            return None
        name = bytes(av.uid2).rstrip(b"\0").decode(errors="replace")
        digests = {"trajectory": list(av.flight_custom_version), "disturbances": list(av.middleware_custom_version),
                   "vehicle": list(av.os_custom_version)}  # fmt: skip
        return name, digests

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=1.0)
        if self.mocap is not None:
            self.mocap.close()
        with contextlib.suppress(Exception):
            self.mavsdk.destroy()
        self.link.close()


def mocap_url(url: str) -> Url:
    """--mocap's udpin://HOST:PORT, checked before anything connects (BackendError, exit 2)."""
    scheme = url.split("://", 1)[0] if "://" in url else None
    if scheme is not None and scheme not in ("udpin", "udp"):
        raise BackendError(f"--mocap {url}: expected udpin://HOST:PORT, the UDP port this machine listens on for "
                           f"the mocap stream (got the scheme {scheme!r})")  # fmt: skip
    try:
        return parse_url(url)
    except LinkError as e:
        raise BackendError(f"--mocap {url}: {str(e).removeprefix(f'{url!r}: ')}") from None


class MocapInput:
    """A motion-capture stream (JSON datagrams {"t_us", "pos_m", "q_wb"} in the mocap's ENU-like
    world frame) on udpin://HOST:PORT: its pose replaces the vehicle's in the controller's state
    (velocity and rates stay the vehicle's), and it is forwarded to PX4 as ODOMETRY in
    MAV_FRAME_LOCAL_FRD, decimated to `forward_hz` (30-50 Hz), as VISION (PX4 v1.16 routes MOCAP to
    a topic EKF2 does not read) with the pose's variances on the covariance's diagonal (PX4 reads
    the diagonal element by element: zeros would say a perfect pose)."""

    def __init__(
        self, url: str, link: Link, target: tuple[int, int], forward_hz: float, pos_std_m: float = 0.001,
        att_std_rad: float = 0.005,
    ) -> None:
        u = mocap_url(url)
        if not 30.0 <= forward_hz <= 50.0:
            raise BackendError(f"mocap forward rate {forward_hz} Hz: must be within 30-50 Hz")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((u.host, u.port))
        except OSError as e:
            raise BackendError(f"--mocap {url}: cannot listen: {e.strerror or e}") from None
        self.sock.settimeout(0.01)
        self.link, self.target = link, target
        self.period_s = 1.0 / forward_hz
        self.pose_covariance = pose_covariance(pos_std_m, att_std_rad)
        self.latest: tuple[float, Array, Array] | None = None  # (wall, pos, q)
        self.received = 0
        self.forwarded = 0
        self.forward_delay_s: list[float] = []
        self._next = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            t_rx = time.monotonic()
            try:
                d = json.loads(data)
                pos, q = np.asarray(d["pos_m"], dtype=float), np.asarray(d["q_wb"], dtype=float)
                t_us = int(d["t_us"])
            except (ValueError, KeyError, TypeError):
                continue
            if pos.shape != (3,) or q.shape != (4,) or not (np.isfinite(pos).all() and np.isfinite(q).all()):
                continue
            self.received += 1
            self.latest = (t_rx, pos, q / np.linalg.norm(q))
            if t_rx >= self._next:
                self._next = max(self._next + self.period_s, t_rx - self.period_s)
                p_frd, q_frd = frames.mocap_to_local_frd(pos, q)
                nan21 = [math.nan] + [0.0] * 20  # no velocity: unknown
                msg = self.link.mav.odometry_encode(
                    t_us, S.MAV_FRAME_LOCAL_FRD, S.MAV_FRAME_BODY_FRD, *p_frd, q_frd, math.nan, math.nan, math.nan,
                    math.nan, math.nan, math.nan, self.pose_covariance, nan21, 0, S.MAV_ESTIMATOR_TYPE_VISION, 100,
                )  # fmt: skip
                self.link.send(msg)
                self.forwarded += 1
                self.forward_delay_s.append(time.monotonic() - t_rx)

    def merge(self, x: Array) -> Array:
        latest = self.latest
        if latest is None or time.monotonic() - latest[0] > 0.1:
            return x
        x = x.copy()
        x[POS], x[QUAT] = latest[1], latest[2]
        return x

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()


# ODOMETRY's covariances: the upper triangle of a 6x6, row-major; the diagonal's places
COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)


def pose_covariance(pos_std_m: float, att_std_rad: float) -> list[float]:
    """ODOMETRY.pose_covariance (21,) with these variances on its diagonal (x, y, z, roll, pitch, yaw)."""
    cov = [0.0] * 21
    for i, j in enumerate(COVARIANCE_DIAGONAL):
        cov[j] = (pos_std_m if i < 3 else att_std_rad) ** 2
    return cov


class _Approach:
    """Min-jerk from the take-off point to the scenario's start, then a hold (a Trajectory)."""

    def __init__(self, p0: Array, p1: Array, yaw_rad: float, duration_s: float) -> None:
        self.p0, self.p1, self.yaw, self.T = p0, p1, yaw_rad, duration_s

    def pos_vel_acc(self, t_s: float) -> tuple[Array, Array, Array]:
        s = min(max(t_s / self.T, 0.0), 1.0)
        d = self.p1 - self.p0
        pos = self.p0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
        vel = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / self.T
        acc = d * (60 * s - 180 * s**2 + 120 * s**3) / self.T**2
        return pos, vel, acc

    def yaw_rad(self, t_s: float) -> float:
        return self.yaw


class VehiclePlant:
    """The vehicle as the runner's plant. reset(x0) flies to x0 with the scenario's controller
    (arming and OFFBOARD come before); each control tick's first step() sends the command, its last
    waits for the next tick's state. Raises VehicleAbort when the watchdog or our geofence fired.

    Ticks: tick k of the scenario is the first new state at or after t0 + k control periods of
    vehicle time (PX4 stamps its states on EKF2's 8 ms grid: ticks 8 or 16 ms apart, 10 ms on
    average, so a 12 s scenario lasts 12 s of vehicle time); VehicleRig tells the runner that time.
    `state` is the truth where the vehicle sends one (SITL's HIL_STATE_QUATERNION), else its
    estimate; `estimate` is what the controller reads (ODOMETRY, the mocap's pose merged in)."""

    name = "mavlink"

    def __init__(
        self, vl: VehicleLink, params: VehicleParams, control_hz: int, plant_hz: int, opt: BackendOptions,
        max_start_error_m: float = math.inf,
    ) -> None:
        self.vl, self.params, self.opt = vl, params, opt
        self.max_start_error_m = max_start_error_m
        self.start_missed = False
        self.control_us = round(1e6 / control_hz)
        self.substeps = plant_hz // control_hz
        self.controller: Controller | None = None
        self._k = 0
        self._tick = _State()
        self.abort_reason: str | None = None
        self.abort_t_s: float | None = None
        self.last_sp_state_us = -1
        self.setpoints_sent = 0
        self.stale_refused = 0  # sends refused: no new state since the last (never a command on a stale state)
        self.t0_us = 0
        self.tick_us: list[int] = []
        self.tick_wall: list[float] = []
        self.approach_s = 0.0
        self.start_error_m = math.nan
        self.geofence: tuple[float, float] | None = None  # (horizontal, vertical) m, with the margin
        self.events: list[dict[str, object]] = []
        self.watching = False
        self._keep: tuple[threading.Event, threading.Thread] | None = None
        self._send_lock = threading.Lock()

    @property
    def state(self) -> Array:
        """The newest truth, where the vehicle sends one and it is fresh (TRUTH_MAX_GAP_S), else the estimate."""
        truth = self.vl.truth
        if truth and self._tick.t_us - truth[-1].t_us <= TRUTH_MAX_GAP_S * 1e6:
            return truth[-1].x.copy()
        return self._tick.x.copy()

    @property
    def estimate(self) -> Array:
        return self._tick.x.copy()

    @property
    def motor_thrusts_n(self) -> Array:
        return np.asarray(self.params.thrust_from_command(self.vl.motors_norm), dtype=float)

    def info(self) -> dict[str, object]:
        return {"type": self.name, "connect": str(self.vl.url), "mocap": self.opt.mocap}

    def event(self, what: str) -> None:
        t = self._tick.t_us * 1e-6 if self._tick.t_us >= 0 else None
        self.events.append({"vehicle_t_s": t, "wall": round(time.monotonic(), 3), "what": what})

    def abort(self, reason: str) -> None:
        with self._send_lock:  # a send that checked for an abort goes out before it, never after
            if self.abort_reason is not None:
                return
            self.abort_reason = reason
            self.abort_t_s = self.vl.state.t_us * 1e-6
        self.event(f"abort: {reason}")

    def _send(self, cmd: Command, tick: _State, slot_us: int | None = None) -> bool:
        """Send cmd computed on tick's state, for the tick's slot slot_us on the vehicle's clock (the
        state's own time when not given): never with an abort pending, never twice on one state."""
        with self._send_lock:
            if self.abort_reason is not None:
                return False
            if tick.t_us <= self.last_sp_state_us:
                self.stale_refused += 1
                return False
            self.vl.send_setpoint(cmd, self.params, tick.t_us if slot_us is None else slot_us)
            self.last_sp_state_us = tick.t_us
            self.setpoints_sent += 1
            return True

    def _next_tick(self, target_us: int) -> None:
        """The first state newer than this tick's and at or after target_us (vehicle time)."""
        timeout = self.opt.link_timeout_s + self.opt.hang_s
        self._tick = self.vl.wait_state(max(target_us, self._tick.t_us + 1), timeout)

    def keep_alive(self, cmd: Command) -> None:
        """Send cmd on every new state from another thread until stop_keep_alive(): the stream stays
        alive through the setup (arming, OFFBOARD, the runner's start) whatever the main thread does."""
        self.stop_keep_alive()
        stop = threading.Event()

        def run() -> None:
            tick = self.vl.wait_state(0, self.opt.link_timeout_s + self.opt.hang_s)
            while not stop.is_set():
                self._tick = tick
                self._send(cmd, tick)
                with contextlib.suppress(VehicleAbort):
                    tick = self.vl.wait_state(tick.t_us + 1, 0.05)

        thread = threading.Thread(target=run, name="setpoint-keepalive", daemon=True)
        self._keep = (stop, thread)
        thread.start()

    def stop_keep_alive(self) -> None:
        if self._keep is not None:
            stop, thread = self._keep
            stop.set()
            thread.join(timeout=1.0)
            self._keep = None

    def wait_vehicle_s(self, duration_s: float) -> None:
        """Wait duration_s of vehicle time (the keep-alive streams meanwhile)."""
        start = self.vl.wait_state(0, self.opt.link_timeout_s + self.opt.hang_s).t_us
        self.vl.wait_state(start + round(duration_s * 1e6), duration_s * 20 + self.opt.link_timeout_s)

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        """Fly from where the vehicle is to state's position (the scenario's start) and settle (the
        motors are the vehicle's own: motor_thrusts_n is not used)."""
        assert self.controller is not None
        ctrl = self.controller
        self.stop_keep_alive()
        # the first state the keep-alive has not answered (in lockstep its setpoint brings it)
        self._tick = self.vl.wait_state(self.last_sp_state_us + 1, self.opt.link_timeout_s + self.opt.hang_s)
        tick = self._tick
        p0, p1 = tick.x[POS].copy(), np.asarray(state[POS], dtype=float)
        from harness.core.rotations import quat_to_rot

        r = quat_to_rot(state[QUAT])
        yaw = math.atan2(r[1, 0], r[0, 0])
        duration = max(2.0, float(np.linalg.norm(p1 - p0)) / self.opt.approach_speed_mps)
        traj = _Approach(p0, p1, yaw, duration)
        ctrl.reset(0.0, tick.x)
        t_start = tick.t_us
        self.event(f"approach {p0.round(2).tolist()} -> {p1.round(2).tolist()} in {duration:.1f} s")
        k = 0
        while True:
            self._check()
            t = (self._tick.t_us - t_start) * 1e-6
            if t >= duration + self.opt.settle_s:
                break
            ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
            self._send(ctrl.update(t, self._tick.x, ref), self._tick, t_start + k * self.control_us)
            k += 1
            self._next_tick(t_start + k * self.control_us)
        self.approach_s = (self._tick.t_us - t_start) * 1e-6
        self.start_error_m = float(np.linalg.norm(self._tick.x[POS] - p1))
        self.t0_us = self._tick.t_us
        if not self.start_error_m <= self.max_start_error_m:  # NaN too: no state, no start
            self.start_missed = True
            why = (f"{self.start_error_m:.3f} m from it after the {self.approach_s:.1f} s approach "
                   f"(limits.max_start_error_m {self.max_start_error_m:g} m)")  # fmt: skip
            self.event(f"the scenario is not flown: {why}")
            raise VehicleAbort(why)
        self.event(f"scenario starts, {self.start_error_m:.3f} m from its start point")

    def _check(self) -> None:
        if self.abort_reason is not None:
            raise VehicleAbort(self.abort_reason)
        if self.geofence is not None:
            x = self._tick.x
            h, v = self.geofence
            if (h > 0 and np.linalg.norm(x[:2]) > h) or (v > 0 and x[2] > v):
                self.abort(f"geofence: at {x[POS].round(2).tolist()} (limits {h:g} m horizontal, {v:g} m up)")
                raise VehicleAbort(self.abort_reason)

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        k, tick = self._k % self.substeps, self._k // self.substeps
        self._k += 1
        if k == 0:
            self._check()
            self.tick_us.append(self._tick.t_us)
            self.tick_wall.append(self._tick.wall)
            self._send(command, self._tick, self.t0_us + tick * self.control_us)
        if k == self.substeps - 1:
            self._next_tick(self.t0_us + (tick + 1) * self.control_us)
            self._check()


class VehicleRig:
    """A vehicle's own rig: the controller reads the vehicle's estimate, in the vehicle's time; the
    command goes as it is (the plant sends it: what stands between is the real rig's)."""

    ideal = False

    def __init__(self, plant: VehiclePlant) -> None:
        self.plant = plant

    def reset(self, x0: Array) -> None:
        pass

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        return (self.plant._tick.t_us - self.plant.t0_us) * 1e-6

    def seen(self, t_s: float, plant: Any, x_true: Array) -> Array:
        return self.plant.estimate

    def issue(self, t_s: float, cmd: Command) -> None:
        pass

    def command_at(self, t_s: float, cmd: Command, plant: Any) -> Command:
        return cmd

    def effect(self, t_s: float, plant: Any) -> Effect | None:
        return None

    def after_step(self, t_s: float, plant: Any) -> None:
        pass

    def info(self) -> dict[str, object]:
        return {"name": "vehicle", "state": "the vehicle's estimate (ODOMETRY)", "time": "the vehicle's"}


class Watchdog:
    """Our offboard safety, in the vehicle's time: stall, link loss, OFFBOARD lost, disarmed."""

    def __init__(self, vl: VehicleLink, plant: VehiclePlant, opt: BackendOptions) -> None:
        self.vl, self.plant, self.opt = vl, plant, opt
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)
        self.fired_wall: float | None = None
        self.stall_us = round(opt.stall_s * 1e6)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        main_done = False
        while not self._stop.wait(0.002):
            reason = None
            now = time.monotonic()
            t_vehicle = self.vl.state.t_us
            last = self.plant.last_sp_state_us
            if last >= 0 and t_vehicle - last > self.stall_us:
                reason = f"controller stall: no new command for {(t_vehicle - last) / 1e3:.0f} ms of vehicle time"
            elif now - self.vl.last_rx_wall > self.opt.link_timeout_s:
                reason = f"link lost: nothing received for {now - self.vl.last_rx_wall:.2f} s"
            elif self.vl.mode != "OFFBOARD":
                reason = f"the vehicle left OFFBOARD (now {self.vl.mode})"
            elif not self.vl.armed:
                reason = "the vehicle disarmed"
            if reason is not None and self.fired_wall is None:
                self.fired_wall = now
                self.plant.abort(reason)
                threading.Thread(target=hold_then_nothing, args=(self.vl,), daemon=True).start()
            if self.fired_wall is not None and not main_done and now - self.fired_wall > self.opt.hang_s:
                main_done = True
                if self.plant.watching:  # the controller has not returned: interrupt it
                    self.plant.event("the controller did not return after the abort: interrupting it")
                    _thread.interrupt_main()


def hold_then_nothing(vl: VehicleLink) -> None:
    """Command hold now (the end of the run lands)."""
    with contextlib.suppress(Exception):
        vl.action.hold()


def land_and_wait(vl: VehicleLink, plant: VehiclePlant, timeout_s: float) -> str:
    """Hold, then land, then wait for the vehicle to report it is on the ground. Never raises."""
    from mavsdk.plugins.action import ActionError

    notes = []
    for name in ("hold", "land"):
        try:
            getattr(vl.action, name)()
        except ActionError as e:
            notes.append(f"{name}: {e.result.name.lower()}")
        except Exception as e:  # the link may be gone
            notes.append(f"{name}: {e}")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if vl.landed_state == S.MAV_LANDED_STATE_ON_GROUND:
            plant.event("landed")
            return "landed" + (f" ({'; '.join(notes)})" if notes else "")
        time.sleep(0.05)
    plant.event("not landed within the timeout")
    return f"not on the ground after {timeout_s:g} s" + (f" ({'; '.join(notes)})" if notes else "")


PARAMS_READ = [
    "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RCL_EXCEPT", "EKF2_EV_CTRL", "MPC_THR_HOVER", "THR_MDL_FAC",
    "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST",
]  # fmt: skip


@dataclass
class MavlinkRun:
    """What the backend adds to the run's summary."""

    log: FlightLog | None
    backend: dict[str, Any]
    exit_code: int | None = None  # set when nothing was flown


def fly_mavlink(
    loaded: Any, opt: BackendOptions, device: str = "cpu", preflight_gate: Any = None, controller: Any = None
) -> MavlinkRun:
    """Connect, check, arm, enter OFFBOARD, fly the scenario with the runner, land. Raises
    BackendError when nothing was flown. `preflight_gate(vl) -> None` may raise BackendError;
    `controller` replaces the scenario's (tests)."""
    from harness.flight import FlightBuildError, build
    from harness.runner import fly

    scn = loaded.scenario
    vl = VehicleLink(opt)
    try:
        vl.connect()
        sim_note = check_sim_vehicle(vl, loaded)
        params = vl.read_params(PARAMS_READ)
        loss_s = params.get("COM_OF_LOSS_T", math.inf)
        if not (0 < opt.stall_s <= 0.1 and opt.stall_s < loss_s):
            raise BackendError(f"the stall limit {opt.stall_s:g} s must be at most 0.1 s and below the vehicle's "
                               f"COM_OF_LOSS_T ({loss_s:g} s)")  # fmt: skip
        asked = ask_streams(vl, opt, scn.rates.control_hz)
        if opt.mocap:
            vl.mocap = MocapInput(opt.mocap, vl.link, vl.target, opt.mocap_forward_hz, opt.mocap_pos_std_m,
                                  opt.mocap_att_std_rad)  # fmt: skip
            if int(params.get("EKF2_EV_CTRL", 0)) & EV_CTRL_YAW:
                vl.local_frame = "mocap_frd"
        if preflight_gate is not None:
            preflight_gate(vl)
            ask_streams(vl, opt, scn.rates.control_hz)  # the pre-flight measured at its own rates: the flight's again
        vp = loaded.plant_vehicle or loaded.vehicle
        plant = VehiclePlant(vl, vp, scn.rates.control_hz, scn.rates.plant_hz, opt, scn.limits.max_start_error_m)
        h, v = params.get("GF_MAX_HOR_DIST", 0.0), params.get("GF_MAX_VER_DIST", 0.0)
        plant.geofence = (max(h - opt.geofence_margin_m, 0.0) if h > 0 else 0.0,
                          max(v - opt.geofence_margin_m, 0.0) if v > 0 else 0.0)  # fmt: skip
        try:
            flight = build(loaded, device=device, plant=plant, controller=controller, rig=VehicleRig(plant))
        except FlightBuildError as e:
            raise BackendError(str(e)) from None
        measured = preflight_gate.measured_rig() if preflight_gate is not None else None
        flight.controller, backend_comp = vehicle_compensation(flight.controller, loaded, measured)
        plant.controller = flight.controller
        backend: dict[str, Any] = {"connect": str(vl.url), "params": params, "mocap": opt.mocap,
                                   "local_frame": vl.local_frame, "asked": asked}  # fmt: skip
        if sim_note is not None:
            backend["sim_vehicle"] = sim_note
        backend["delay_compensation"] = backend_comp
        return _fly(vl, plant, flight, fly, backend)
    finally:
        vl.close()


EV_CTRL_YAW = 8  # EKF2_EV_CTRL bit 3: fuse the vision yaw (PX4's local frame becomes the vision's)


def vehicle_compensation(ctrl: Any, loaded: Any, measured: dict[str, Any] | None) -> tuple[Any, dict[str, Any]]:
    """The controller of a flight over MAVLink, delay-compensated as a simulated rig's would be
    (controller.delay): the loop's delays are the pre-flight's measured ones (the twin flight's rig,
    which flies this same controller), else the scenario's rig's; `rig.compensation: false` turns
    it off. The controller's t is the state's stamp, so the whole delay, from the stamp to the
    command acting, is predicted over. Returns (controller, the record)."""
    from controller.delay import DelayCompensated
    from harness.core import RateLoop, lowpass_alpha
    from harness.rig import RigConfig

    scn = loaded.scenario
    base = scn.rig if isinstance(scn.rig, RigConfig) else None
    rig = RigConfig.model_validate(measured) if measured is not None else base
    if rig is None or not rig.compensates():
        return ctrl, {"on": False, "why": "no delay known" if rig is None or not rig.has_delay else "rig.compensation"}
    state_s, command_s = rig.nominal_delay_s
    alpha = lowpass_alpha(1.0 / scn.rates.control_hz, rig.command.rate_lowpass_hz)
    rate_gain = getattr(scn.controller, "rate_gain", RateLoop().rate_gain)
    wrapped = DelayCompensated(ctrl, loaded.vehicle, 0.0, state_s + command_s, rate_gain, alpha)
    return wrapped, {"on": True, "from": "pre-flight's measurement" if measured is not None else f"rig {rig.name}",
                     "delay_s": state_s + command_s}  # fmt: skip


def ask_streams(vl: VehicleLink, opt: BackendOptions, control_hz: float) -> dict[str, bool]:
    """The flight's streams at their rates (BackendError where a state stream is refused); of what
    only some vehicles send, whether each was accepted. The estimator's origin first: the truth is
    placed in its frame."""
    origin = vl.command(S.MAV_CMD_REQUEST_MESSAGE, S.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, timeout_s=0.5)
    streams = {"ODOMETRY": (S.MAVLINK_MSG_ID_ODOMETRY, opt.state_rate_hz),
               "ATTITUDE_QUATERNION": (S.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, control_hz),
               "LOCAL_POSITION_NED": (S.MAVLINK_MSG_ID_LOCAL_POSITION_NED, control_hz)}  # fmt: skip
    for name, (mid, hz) in streams.items():
        if not vl.set_interval(mid, hz):
            raise BackendError(f"the vehicle refused SET_MESSAGE_INTERVAL for {name}")
    vl.set_interval(S.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0)
    return {
        "GPS_GLOBAL_ORIGIN": origin == S.MAV_RESULT_ACCEPTED,
        "CURRENT_MODE": vl.set_interval(S.MAVLINK_MSG_ID_CURRENT_MODE, opt.mode_rate_hz),
        "HIL_STATE_QUATERNION": vl.set_interval(S.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, opt.truth_rate_hz),
        "ACTUATOR_OUTPUT_STATUS": vl.set_interval(S.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 10.0),
    }


def check_sim_vehicle(vl: VehicleLink, loaded: Any) -> dict[str, Any] | None:
    """Against a sampi sim-vehicle: what it flies against this scenario. Other disturbances or
    another vehicle are refused (BackendError, exit 2: the flight would not be the scenario's);
    another trajectory only is noted (the vehicle does not fly the trajectory) and printed now.
    None for any other autopilot."""
    served = vl.served_scenario()
    if served is None:
        return None
    from harness.mavlink.sim_vehicle import digest8, served_parts

    name, theirs = served
    differ = [part for part, value in served_parts(loaded).items() if digest8(value) != theirs.get(part)]
    scn = loaded.scenario
    note = {"scenario": name, "differs_in": differ}
    serious = [d for d in differ if d != "trajectory"]
    if serious:
        raise BackendError(
            f"the sim-vehicle at {vl.url} flies scenario {name!r} with other {' and '.join(serious)} than "
            f"{scn.name!r}: the flight would not be this scenario's; start it as "
            f"sampi sim-vehicle --scenario {loaded.path}"
        )
    if differ and vl.opt.echo is not None:
        vl.opt.echo(f"note: the sim-vehicle flies scenario {name!r}, with another trajectory than {scn.name!r} "
                    "(the same disturbances and vehicle: the vehicle does not fly the trajectory)")  # fmt: skip
    return note


def _warm_up(ctrl: Controller, x: Array) -> float:
    """One update on the vehicle's state before arming (kernels built, graphs captured, solvers
    made: the first update's cost is paid here, not as a stall in OFFBOARD); its wall time, ms."""
    traj = _Approach(x[POS].copy(), x[POS].copy(), 0.0, 1.0)
    t0 = time.perf_counter()
    ctrl.reset(0.0, x)
    ctrl.update(0.0, x, ref_window(traj, 0.0, ctrl.ref_steps, ctrl.ref_dt_s))
    return (time.perf_counter() - t0) * 1e3


def _wait_converged(vl: VehicleLink, plant: VehiclePlant, opt: BackendOptions) -> None:
    """With mocap, before arming: wait until the vehicle's own estimate (ODOMETRY before the mocap
    is merged) stays within converge_m of the mocap for 1 s; raises BackendError after
    converge_timeout_s (PX4 refuses to arm before its heading estimate is stable)."""
    assert vl.mocap is not None
    deadline = time.monotonic() + opt.converge_timeout_s
    since: float | None = None
    diff = math.nan
    while time.monotonic() < deadline:
        latest, est = vl.mocap.latest, vl.raw_estimate_pos
        if latest is not None and est is not None:
            diff = float(np.linalg.norm(est - latest[1]))
            now = time.monotonic()
            since = (since or now) if diff < opt.converge_m else None
            if since is not None and now - since >= 1.0:
                plant.event(f"estimate converged to the mocap ({diff:.3f} m)")
                return
        time.sleep(0.02)
    raise BackendError(
        f"the vehicle's estimate did not converge to the mocap within {opt.converge_timeout_s:g} s (last difference "
        f"{diff:.2f} m, limit {opt.converge_m:g} m): check EKF2_EV_CTRL and the mocap's frame"
    )


def _px4_says(vl: VehicleLink, since_wall: float) -> str:
    """The vehicle's STATUSTEXTs since since_wall, joined (PX4's reason for a refusal)."""
    texts = [t for w, t in vl.statustexts if w >= since_wall]
    return "; ".join(dict.fromkeys(texts))


def _fly(vl: VehicleLink, plant: VehiclePlant, flight: Any, fly: Any, backend: dict[str, Any]) -> MavlinkRun:
    """Before arming: the collection, the controller's first update, the mocap's convergence. Then
    arm, keep the setpoint stream alive (idle) through the setup, OFFBOARD, the watchdog, fly."""
    from mavsdk.plugins.action import ActionError

    opt = plant.opt
    gc.collect()  # what exists now is never collected again (the runner's own pass is then short)
    gc.freeze()
    try:
        x0 = vl.wait_state(0, opt.link_timeout_s + opt.hang_s).x
        plant.event(f"controller warmed up ({_warm_up(flight.controller, x0):.0f} ms)")
        if vl.mocap is not None:
            _wait_converged(vl, plant, opt)
        asked_at = time.monotonic()
        try:
            vl.action.arm()
        except ActionError as e:
            time.sleep(0.3)  # PX4's STATUSTEXT with the reason follows the ACK
            says = _px4_says(vl, asked_at - 0.5)
            raise BackendError(f"the vehicle refused to arm: {e.result.name.lower()}"
                               + (f" (the vehicle says: {says})" if says else "")) from None  # fmt: skip
    except (BackendError, VehicleAbort) as e:
        gc.unfreeze()
        flight.controller.close()
        raise BackendError(str(e)) from None
    plant.event("armed")
    if vl.truth:
        vl.takeoff_alt_m = vl.truth_lla[2]
    idle = CTBR(0.0, np.zeros(3))
    watchdog = Watchdog(vl, plant, opt)
    try:
        plant.keep_alive(idle)
        plant.wait_vehicle_s(opt.prestream_s)
        result = vl.command(S.MAV_CMD_DO_SET_MODE, S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        if result != S.MAV_RESULT_ACCEPTED:
            raise BackendError(f"the vehicle refused OFFBOARD (COMMAND_ACK result {result})")
        plant.event("offboard")
        deadline = time.monotonic() + opt.command_timeout_s
        while vl.mode != "OFFBOARD" and time.monotonic() < deadline:
            time.sleep(0.005)
        if vl.mode != "OFFBOARD":
            raise BackendError("the vehicle accepted OFFBOARD but its heartbeat never showed it")
    except (BackendError, VehicleAbort, KeyboardInterrupt) as e:
        plant.stop_keep_alive()
        with contextlib.suppress(Exception):
            vl.action.disarm()
        gc.unfreeze()
        flight.controller.close()
        if isinstance(e, KeyboardInterrupt):
            return MavlinkRun(None, backend, exit_code=130)
        raise BackendError(str(e)) from None
    watchdog.start()
    plant.watching = True
    try:
        log = fly(flight)
    except KeyboardInterrupt:  # the watchdog's interrupt landed outside the runner's own handler
        log = None
    finally:
        plant.stop_keep_alive()
        plant.watching = False
        watchdog.stop()
        gc.unfreeze()
    backend["landing"] = land_and_wait(vl, plant, opt.land_timeout_s)
    if log is None:
        raise BackendError("the flight was interrupted before the runner could record it")
    last_tick_s = plant.tick_us[-1] * 1e-6 if plant.tick_us else -math.inf
    after_the_flight = (
        log.exit_status is ExitStatus.COMPLETED and plant.abort_t_s is not None
        and plant.abort_t_s > last_tick_s + opt.stall_s
    )  # the runner closing the controller after its last tick: no setpoint was due  # fmt: skip
    if after_the_flight:
        plant.event(f"(the watchdog's '{plant.abort_reason}' came after the last tick: not the flight's)")
    if plant.start_missed:
        log.exit_status = ExitStatus.NO_START
        log.error = log.error.removeprefix("VehicleAbort: ")
    elif plant.abort_reason is not None and not after_the_flight and log.exit_status in (
        ExitStatus.CONTROLLER_ERROR, ExitStatus.INTERRUPTED, ExitStatus.COMPLETED
    ):
        log.exit_status = ExitStatus.ABORTED
        log.error = plant.abort_reason
    n = len(log.t_s)
    ticks = np.asarray(plant.tick_us[:n], dtype=float)
    if len(ticks) == n and n:
        log.telemetry["vehicle_t_s"] = ticks * 1e-6
        log.telemetry["tick_lag_ms"] = log.t_s * 1e3 - np.arange(n) * log.control_dt_s * 1e3
    backend["judged"] = _judge_on_truth(log, vl, ticks)
    backend["judged_on"] = backend["judged"]["on"] + (
        f" ({backend['judged']['why']})" if "why" in backend["judged"] else "")
    backend.update(
        {
            "setpoints_sent": plant.setpoints_sent,
            "stale_refused": plant.stale_refused,
            "approach_s": plant.approach_s,
            "start_error_m": plant.start_error_m,
            "abort": plant.abort_reason,
            "events": plant.events,
            "statustexts": [t for _, t in vl.statustexts][-50:],
            "vehicle_t0_s": plant.t0_us * 1e-6,
            "came": {name: vl.rx.get(name, 0) for name in backend.get("asked", {})},
            "motors": vl.motors_raw or "not sent by the vehicle (m1..m4 NaN)",
            "mode_changes": [{"wall": round(w, 3), "mode": m, "from": src} for w, m, src in vl.mode_changes][-30:],
        }
    )
    return MavlinkRun(log, backend)


TRUTH_MAX_GAP_S = 0.1  # a truth older than this at a tick (about 5 missed HIL_STATE_QUATERNION) is not used


def truth_resolution_m(lat_deg: float) -> tuple[float, float]:
    """(north, east) of one step of HIL_STATE_QUATERNION's 1e-7 degree: 11.1 mm, and 7.5 mm at 47 deg N."""
    step = math.radians(1e-7) * frames.EARTH_RADIUS_M
    return step, step * math.cos(math.radians(lat_deg))


def _judge_on_truth(log: FlightLog, vl: VehicleLink, ticks_us: Array) -> dict[str, Any]:
    """Where the vehicle sent a ground truth for the whole flight: log.state becomes the truth at
    each tick (linear in the truth samples' vehicle times, each the newest estimate's stamp at its
    arrival: up to one estimator step early; quaternions sign-aligned before), log.seen_state keeps
    what the controller read. A flight with a gap in its truth longer than TRUTH_MAX_GAP_S is judged on
    the estimate, and says so. Returns what was judged: {on, resolution_m, ...}."""
    truth = list(vl.truth)  # (the reader thread appends to it)
    if log.seen_state is None:
        log.seen_state = log.state.copy()
    estimate = {"on": "the vehicle's estimate (ODOMETRY)"}
    if len(truth) < 2 or not len(ticks_us):
        log.state = log.seen_state.copy()  # (the runner's crash checks read the newest truth, if any)
        return {**estimate, "why": "the vehicle sent no ground truth"}
    t = np.array([s.t_us for s in truth], dtype=float)
    keep = np.concatenate([[True], np.diff(t) > 0])  # one sample per vehicle time
    t, xs = t[keep], np.array([s.x for s in truth])[keep]
    span = t[(t >= ticks_us[0] - TRUTH_MAX_GAP_S * 1e6) & (t <= ticks_us[-1] + TRUTH_MAX_GAP_S * 1e6)]
    gaps = np.diff(np.concatenate([[ticks_us[0]], span, [ticks_us[-1]]])) if span.size else np.array([np.inf])
    if gaps.max() > TRUTH_MAX_GAP_S * 1e6:
        log.state = log.seen_state.copy()
        return {**estimate, "why": f"the ground truth has a {gaps.max() * 1e-6:.2f} s gap in the flight "
                                   f"(at most {TRUTH_MAX_GAP_S:g} s)"}  # fmt: skip
    q = xs[:, 6:10]
    for k in range(1, len(q)):  # q and -q are one attitude: interpolate along the short way
        if float(q[k] @ q[k - 1]) < 0.0:
            q[k] = -q[k]
    state = np.empty_like(log.state)
    for c in range(state.shape[1]):
        state[:, c] = np.interp(ticks_us, t, xs[:, c])
    qi = state[:, 6:10]
    state[:, 6:10] = qi / np.linalg.norm(qi, axis=1, keepdims=True)
    log.state = state
    err = np.linalg.norm(log.seen_state[:, :3] - state[:, :3], axis=1)
    log.telemetry["estimate_error_m"] = err
    north, east = truth_resolution_m(vl.truth_lla[0] if math.isfinite(vl.truth_lla[0]) else 0.0)
    return {"on": "the ground truth (HIL_STATE_QUATERNION)", "samples": len(t),
            "estimate_error_median_m": float(np.median(err)), "resolution_m": [north, east]}  # fmt: skip


def _fine_gates(metrics: Any, gates: Any, judged: dict[str, Any], log: FlightLog) -> tuple[Any, list[str]]:
    """Gates finer than the truth's resolution cannot be judged on the truth alone (a vehicle 5 mm
    off reads 0 mm): they judge the worse of the truth and the estimate. Returns (metrics, names)."""
    from dataclasses import replace

    from harness.metrics import compute_metrics

    res = judged.get("resolution_m")
    if not res or log.seen_state is None:
        return metrics, []
    limits = {"mae_m": gates.gates.mae_m_max, "rmse_m": gates.gates.rmse_m_max,
              "max_error_m": gates.gates.max_error_m_max}  # fmt: skip
    fine = [name for name, lim in limits.items() if lim is not None and lim < max(res)]
    if not fine:
        return metrics, []
    from harness.flightlog import FlightLog as _Log

    on_estimate = compute_metrics(_Log(**{**log.__dict__, "state": log.seen_state}))
    worse = {name: max(getattr(metrics, name), getattr(on_estimate, name)) for name in fine}
    return replace(metrics, **worse), fine


class PreflightGate(Protocol):
    """What the run asks of a preflight (harness.preflight.RunGate): check the connected vehicle
    before arming, raising BackendError(exit_code=1) to refuse; then leave its record in the run
    folder (preflight.md, preflight.json) and return the block for summary.json."""

    def __call__(self, vl: VehicleLink) -> None: ...

    def measured_rig(self) -> dict[str, Any] | None:
        """The rig of the vehicle's loop as measured (the twin flight's), or None."""
        ...

    def write(self, out_dir: Path) -> dict[str, Any]: ...


def quiet_mavsdk(into: list[str]) -> None:
    """MAVSDK's own log goes to `into` (warnings and errors only), not to the console."""
    from mavsdk import LogLevel, log_subscribe

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        if level >= LogLevel.WARN:
            into.append(f"{level.name.lower()}: {message}")
        return True

    log_subscribe(handler)


def run_command(
    loaded: Any,
    overrides: list[dict[str, Any]],
    scenario_file: str,
    out_dir: Any,
    device: str,
    connect: str,
    mocap: str | None,
    argv: list[str],
    preflight_gate: PreflightGate | None = None,
    echo: Any = None,
) -> tuple[int, list[str | TextTable]]:
    """`sampi run --backend mavlink`: fly, judge, write; returns (exit code, lines to print: the
    gate table is the one the in-process run prints, Verdict.table).
    Nothing is written when nothing was flown (exit 2). A preflight that refuses (exit 1) leaves
    its preflight.md / preflight.json in out_dir and nothing else."""
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.provenance import provenance
    from harness.record import summary_dict, write_all

    mavsdk_log: list[str] = []
    quiet_mavsdk(mavsdk_log)
    opt = BackendOptions(connect=connect, mocap=mocap, echo=echo)
    try:
        if mocap is not None:
            mocap_url(mocap)  # before the link is opened
        run = fly_mavlink(loaded, opt, device=device, preflight_gate=preflight_gate)
    except BackendError as e:
        if preflight_gate is not None and e.exit_code != 2:
            preflight_gate.write(out_dir)
            return e.exit_code, [f"error: {e}", f"wrote {out_dir}/ (preflight.md, preflight.json)"]
        return e.exit_code, [f"error: {e}"]
    if run.log is None:
        return run.exit_code or 1, ["interrupted before the flight; the vehicle was disarmed"]
    log = run.log
    scn = loaded.scenario
    metrics = compute_metrics(log)
    metrics, fine = _fine_gates(metrics, scn.gates_for(), run.backend.get("judged", {}), log)
    if fine:
        run.backend["judged_on"] += (f"; {', '.join(fine)} finer than the truth's resolution "
                                     f"({', '.join(f'{r * 1e3:.1f}' for r in run.backend['judged']['resolution_m'])} "
                                     "mm): judged on the worse of the truth and the estimate")  # fmt: skip
    verdict = judge(metrics, scn.gates_for())
    run.backend["mavsdk_log"] = mavsdk_log[-50:]
    extra = {
        "scenario_file": scenario_file, "device": device, "backend": "mavlink", "mavlink": run.backend,
        "provenance": provenance(argv, overrides),
    }  # fmt: skip
    if preflight_gate is not None:
        extra["preflight"] = preflight_gate.write(out_dir)
    summary = summary_dict(log, metrics, verdict, scn.duration_s, extra=extra)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_all(out_dir, log, summary)
    lines: list[str | TextTable] = [verdict.table(scn.name)]
    lines.append(f"{summary['exit_message']}; MAE {metrics.mae_m:.4f} m over {metrics.flown_s:.2f} s (vehicle time)")
    lines.append(f"judged on {run.backend.get('judged_on')}")
    lines.append(f"landing: {run.backend.get('landing')}")
    lines.append(f"verdict: {verdict.word}")
    lines.append(f"wrote {out_dir}/")
    return verdict.exit_code, lines
