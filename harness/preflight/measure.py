"""What the checks judge, measured: over the link (`measure_link`, on an open VehicleLink: the
standalone `sampi preflight` opens one, the run's gate gets the backend's) and on this machine
(`measure_local`: the vehicle file, the scenario's trajectory, the controller's step, the disk).

Over the link, in one bounded window (`window_s` after the ODOMETRY interval is acknowledged):
the heartbeats, TIMESYNC and PING round trips at 10 Hz, the sequence numbers of every message
from the autopilot, SYS_STATUS, BATTERY_STATUS, ESTIMATOR_STATUS, EXTENDED_SYS_STATE, ODOMETRY
arrivals and their time_usec, the PX4 parameters (PARAM_REQUEST_READ, re-asked every 0.4 s),
AUTOPILOT_VERSION, and with --mocap the mocap input's rates.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from harness import feasibility
from harness.core import VEL, Array, VehicleParams, hover_state, percentiles
from harness.mavlink import frames
from harness.mavlink.backend import VehicleLink
from harness.mavlink.link import mav, param_from_wire, param_name
from harness.preflight.checks import RATIOS, LinkData, LocalData, deadline_budget_ms, step_window, time_again
from harness.preflight.limits import PreflightLimits
from harness.scenario_io import LoadedScenario
from harness.trajectories import ref_window

S = mav
PARAMS = (
    "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RCL_EXCEPT", "EKF2_EV_CTRL", "MPC_THR_HOVER", "THR_MDL_FAC",
    "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "BAT1_N_CELLS",
)  # fmt: skip
SNAPSHOT_PARAMS = ("EKF2_HGT_REF", "COM_DISARM_LAND", "MPC_LAND_SPEED", "SYS_AUTOSTART", "MAV_SYS_ID")
PING_PERIOD_S = 0.1
PARAM_RETRY_S = 0.4
SETTLE_S = 0.2  # after the ODOMETRY interval is acknowledged, before its rate is measured
OFFSET_M = np.array([0.02, -0.02, 0.01])  # the timed controller's state, off its reference


class _Tap:
    """A VehicleLink listener (the reader thread calls it for every message): keeps what the
    checks need from the autopilot `system_id`."""

    def __init__(self, system_id: int, own_system: int) -> None:
        self.system_id, self.own_system = system_id, own_system
        self.lock = threading.Lock()
        self.seq: dict[int, int] = {}
        self.received = 0
        self.lost = 0
        self.sys_status: dict[str, int] | None = None
        self.battery: dict[str, Any] | None = None
        self.estimator: dict[str, float] | None = None
        self.odometry: list[tuple[float, int]] = []
        self.timesync_sent: dict[int, float] = {}
        self.ping_sent: dict[int, float] = {}
        self.rtt_timesync_ms: list[float] = []
        self.rtt_ping_ms: list[float] = []
        self.params: dict[str, tuple[float, int]] = {}
        self.version: str | None = None
        self.capabilities = 0
        self.vehicle_type = -1

    def __call__(self, msg: Any, wall: float) -> None:
        if msg.get_srcSystem() != self.system_id:
            return
        name = msg.get_type()
        with self.lock:
            comp, seq = msg.get_srcComponent(), msg.get_seq()
            last = self.seq.get(comp)
            if last is not None:
                gap = (seq - last - 1) % 256
                self.lost += gap if gap < 128 else 0  # a big "gap" is a reordered or repeated packet
            self.seq[comp] = seq
            self.received += 1
            if name == "ODOMETRY":
                self.odometry.append((wall, int(msg.time_usec)))
            elif name == "HEARTBEAT":
                self.vehicle_type = int(msg.type)
            elif name == "SYS_STATUS":
                self.sys_status = {
                    "present": int(msg.onboard_control_sensors_present),
                    "enabled": int(msg.onboard_control_sensors_enabled),
                    "health": int(msg.onboard_control_sensors_health),
                    "voltage_mv": int(msg.voltage_battery), "remaining_pct": int(msg.battery_remaining),
                }  # fmt: skip
            elif name == "BATTERY_STATUS" and msg.id == 0:
                self.battery = {"cells_mv": [int(v) for v in msg.voltages], "remaining_pct": int(msg.battery_remaining)}
            elif name == "ESTIMATOR_STATUS":
                self.estimator = {"flags": float(msg.flags), **{r: float(getattr(msg, r)) for r in RATIOS}}
            elif name == "TIMESYNC" and msg.tc1 != 0:
                t0 = self.timesync_sent.pop(int(msg.ts1), None)
                if t0 is not None:
                    self.rtt_timesync_ms.append((wall - t0) * 1e3)
            elif name == "PING" and msg.target_system == self.own_system:
                t0 = self.ping_sent.pop(int(msg.seq), None)
                if t0 is not None:
                    self.rtt_ping_ms.append((wall - t0) * 1e3)
            elif name == "PARAM_VALUE":
                self.params[param_name(msg.param_id)] = (float(msg.param_value), int(msg.param_type))
            elif name == "AUTOPILOT_VERSION":
                v = int(msg.flight_sw_version)
                self.version = f"v{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}"
                self.capabilities = int(msg.capabilities)


def estimate_at_rest(vl: VehicleLink) -> tuple[float | None, str | None]:
    """|the vehicle's estimate - the mocap| (its own, before the mocap is merged in), else |estimate -
    ground truth| (HIL_STATE_QUATERNION; heights from here, the take-off point), else (None, None)."""
    est = vl.raw_estimate_pos
    if est is None:
        return None, None
    latest = vl.mocap.latest if vl.mocap is not None else None
    if latest is not None:
        return float(np.linalg.norm(est - latest[1])), "mocap"
    if vl.truth:
        truth = vl.truth[-1].x[:3].copy()
        if vl.takeoff_alt_m is None and vl.origin_lla is not None:  # the truth's z is from the origin's height
            truth[2] += vl.origin_lla[2] - vl.truth_lla[2]
        return float(np.linalg.norm(est - truth)), "truth"
    return None, None


def wait_heartbeat(vl: VehicleLink, timeout_s: float) -> bool:
    """Whether an autopilot's HEARTBEAT came within timeout_s."""
    deadline = time.monotonic() + timeout_s
    while vl.autopilot_id < 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    return vl.autopilot_id >= 0


def _command(vl: VehicleLink, command: int, *p: float) -> None:
    """COMMAND_LONG without waiting for its answer."""
    args = [*p, *([0.0] * (7 - len(p)))]
    vl.link.send(vl.link.mav.command_long_encode(*vl.target, command, 0, *args))


def measure_link(vl: VehicleLink, lim: PreflightLimits, state_rate_hz: float, connect: str) -> LinkData:
    """The window over the link (at most about window_s + 3 s). The vehicle must have sent a
    heartbeat (`wait_heartbeat`)."""
    sysid, own = vl.target[0], vl.link.source_system
    tap = _Tap(sysid, own)
    vl.listeners.append(tap)
    try:
        names = list(PARAMS + SNAPSHOT_PARAMS)

        def ask_params() -> None:
            for n in names:
                if n not in tap.params:
                    vl.link.send(vl.link.mav.param_request_read_encode(*vl.target, n.encode(), -1))

        ask_params()
        for msg_id in (S.MAVLINK_MSG_ID_AUTOPILOT_VERSION, S.MAVLINK_MSG_ID_SYS_STATUS,
                       S.MAVLINK_MSG_ID_BATTERY_STATUS, S.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                       S.MAVLINK_MSG_ID_ESTIMATOR_STATUS):  # fmt: skip
            _command(vl, S.MAV_CMD_REQUEST_MESSAGE, msg_id)
        _command(vl, S.MAV_CMD_REQUEST_MESSAGE, S.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        _command(vl, S.MAV_CMD_SET_MESSAGE_INTERVAL, S.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 2e4)  # SITL's truth
        result = vl.command(S.MAV_CMD_SET_MESSAGE_INTERVAL, S.MAVLINK_MSG_ID_ODOMETRY, 1e6 / state_rate_hz)
        _command(vl, S.MAV_CMD_SET_MESSAGE_INTERVAL, S.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 2e5)  # 5 Hz
        t_rate0 = time.monotonic() + SETTLE_S
        t_rate1 = t_rate0 + lim.window_s
        mocap0 = mocap1 = None
        k, next_ping, next_params = 0, 0.0, time.monotonic() + PARAM_RETRY_S
        hard_end = t_rate1 + 1.5
        while True:
            now = time.monotonic()
            if mocap0 is None and now >= t_rate0:
                mocap0 = _mocap_counts(vl)
            if mocap1 is None and now >= t_rate1:
                mocap1 = _mocap_counts(vl)
            complete = len(vl.heartbeat_walls) >= 2 and all(n in tap.params for n in PARAMS)
            if now >= t_rate1 and (complete or now >= hard_end):
                break
            if now >= next_ping and now < t_rate1:
                k += 1
                with tap.lock:
                    ts1 = time.monotonic_ns()
                    tap.timesync_sent[ts1] = time.monotonic()
                    tap.ping_sent[k & 0xFFFFFFFF] = time.monotonic()
                vl.link.send(vl.link.mav.timesync_encode(0, ts1))
                vl.link.send(vl.link.mav.ping_encode(int(time.time() * 1e6), k & 0xFFFFFFFF, 0, 0))
                next_ping = now + PING_PERIOD_S
            if now >= next_params:
                ask_params()
                next_params = now + PARAM_RETRY_S
            time.sleep(0.005)
        end = time.monotonic()
    finally:
        vl.listeners.remove(tap)
    with tap.lock:
        odo = [(w, t) for w, t in tap.odometry if t_rate0 <= w <= t_rate1]
        bytewise = vl.autopilot_id == S.MAV_AUTOPILOT_PX4
        params = {n: param_from_wire(v, t, bytewise=bytewise) for n, (v, t) in tap.params.items()}
        data = LinkData(
            connect=connect, autopilot=vl.autopilot_id, vehicle_type=tap.vehicle_type, system_id=sysid,
            armed=vl.armed, mode=vl.mode, heartbeat_walls=list(vl.heartbeat_walls), end_wall=end,
            landed_state=vl.landed_state if vl.rx.get("EXTENDED_SYS_STATE") else None,
            sys_status=tap.sys_status, battery=tap.battery, estimator=tap.estimator,
            state_requested_hz=state_rate_hz, state_accepted=result == S.MAV_RESULT_ACCEPTED,
            state_walls=[w for w, _ in odo], state_times_us=[t for _, t in odo], rate_window=(t_rate0, t_rate1),
            rtt_timesync_ms=list(tap.rtt_timesync_ms), rtt_ping_ms=list(tap.rtt_ping_ms),
            seq_received=tap.received, seq_lost=tap.lost, params=params, params_bytewise=bytewise,
            version=tap.version,
        )  # fmt: skip
    data.estimate_offset_m, data.estimate_against = estimate_at_rest(vl)
    if mocap0 is not None and mocap1 is not None and vl.mocap is not None:
        span = max(mocap1[3] - mocap0[3], 1e-9)
        data.mocap = {
            "received_hz": (mocap1[0] - mocap0[0]) / span, "forwarded_hz": (mocap1[1] - mocap0[1]) / span,
            "forward_delay_s": list(vl.mocap.forward_delay_s[mocap0[2] : mocap1[2]]), "received": vl.mocap.received,
        }  # fmt: skip
    return data


def _mocap_counts(vl: VehicleLink) -> tuple[int, int, int, float] | None:
    """(received, forwarded, delays recorded, now) of the mocap input, if there is one."""
    m = vl.mocap
    if m is None:
        return None
    return m.received, m.forwarded, len(m.forward_delay_s), time.monotonic()


# --- this machine ------------------------------------------------------------------------------------


def disk_free_mib(path: Path) -> float | None:
    existing = next((p for p in (path, *path.resolve().parents) if p.exists()), None)
    if existing is None:
        return None
    try:
        return shutil.disk_usage(existing).free / 2**20
    except OSError:
        return None


def measure_local(
    loaded: LoadedScenario | None,
    scenario_file: str | None,
    vehicle: VehicleParams,
    device: str,
    lim: PreflightLimits,
    disk_path: Path,
    mocap_used: bool,
) -> LocalData:
    loc = LocalData(scenario=scenario_file, vehicle=vehicle.model_dump(), device=device, mocap=mocap_used,
                    disk_path=str(disk_path), disk_free_mib=disk_free_mib(disk_path))  # fmt: skip
    try:
        loc.hover_predicted = frames.hover_thrust_normalized(vehicle)
        loc.thr_mdl_fac_predicted = frames.thr_mdl_fac(vehicle)
    except ValueError as e:
        loc.thrust_map_error = str(e)
    if loaded is None:
        return loc
    scn = loaded.scenario
    ref = feasibility.reference_samples(scn.trajectory, scn.duration_s)
    need = feasibility.thrust_need(vehicle, ref, feasibility.steady_wind_w_mps(list(scn.disturbances)))
    loc.thrust_needed_n = need.needed_n
    loc.thrust_available_n = need.available_n
    loc.extent_m = (float(np.linalg.norm(ref.pos_w_m[:, :2], axis=1).max()), float(ref.pos_w_m[:, 2].max()))
    loc.control_period_ms = 1e3 / scn.rates.control_hz
    time_controller(loaded, device, lim, loc)
    return loc


def time_controller(loaded: LoadedScenario, device: str, lim: PreflightLimits, loc: LocalData) -> None:
    """The scenario's controller, built as a flight builds it, stepped along its trajectory (the
    state on the reference, 3 cm off, level): 30 warm-up steps, then lim.deadline_steps timed, and
    as many again when only their p99 is over the budget (checks.time_again). A realtime
    guidance runs in its own process meanwhile, the steps paced at the control rate on the wall
    clock (as in flight), once the process has published a plan."""
    from harness.flight import FlightBuildError, build

    try:
        flight = build(loaded, device=device)
    except FlightBuildError as e:
        loc.scenario_error = str(e)
        return
    ctrl: Any = flight.controller
    loc.controller = ctrl.name
    dt = flight.control_dt_s
    traj = flight.trajectory

    def state(t_s: float) -> Array:
        pos, vel, _ = traj.pos_vel_acc(t_s)
        x = hover_state(pos + OFFSET_M, traj.yaw_rad(t_s))
        x[VEL] = vel
        return x

    x = state(0.0)
    guidance = getattr(ctrl, "guidance", None)
    realtime = bool(getattr(ctrl, "realtime", False))
    try:
        ctrl.reset(0.0, x)
        wall0 = time.monotonic()
        k = 0
        if realtime and guidance is not None:
            grace = float(guidance.cfg.startup_grace_s)
            while guidance.stats.used == 0 and time.monotonic() - wall0 < grace:
                time.sleep(max(0.0, wall0 + k * dt - time.monotonic()))
                ctrl.update(k * dt, state(k * dt), ref_window(traj, k * dt, ctrl.ref_steps, ctrl.ref_dt_s))
                k += 1
            if guidance.stats.used == 0:
                loc.guidance = {"mode": "realtime", "rate_hz": guidance.cfg.rate_hz,
                                "error": f"the guidance process published no plan within {grace:g} s"}  # fmt: skip
                return
        start_s = time.monotonic() - wall0
        warmup = 30
        solves0, solve_n0, wall_t0 = 0, 0, time.monotonic()
        paced0 = time.monotonic() - k * dt

        def timed(first: int, n: int) -> list[float]:
            nonlocal solves0, solve_n0, wall_t0
            times: list[float] = []
            for j in range(first, first + n):
                t = (k + j) * dt
                if realtime:
                    time.sleep(max(0.0, paced0 + t - time.monotonic()))
                ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
                x = state(t)
                t0 = time.perf_counter()
                ctrl.update(t, x, ref)
                if j >= warmup:
                    times.append((time.perf_counter() - t0) * 1e3)
                if j == warmup - 1 and guidance is not None:  # the solves after the warm-up
                    solves0, solve_n0, wall_t0 = guidance.stats.solves, len(guidance.stats.solve_ms), time.monotonic()
            return times

        loc.step_ms = step_window(timed(0, warmup + lim.deadline_steps))
        if time_again(loc.step_ms, deadline_budget_ms(lim, 1e3 * dt)):  # only the p99 failed: time once more
            loc.step_ms_again = step_window(timed(warmup + lim.deadline_steps, lim.deadline_steps))
        if guidance is not None:
            functions = guidance.summary()["functions"]  # the simtime worker's answers counted first
            st = guidance.stats
            span = max(time.monotonic() - wall_t0, 1e-9)
            loc.guidance = {
                "mode": st.mode, "rate_hz": st.rate_hz, "start_s": start_s,
                "solves_per_s": (st.solves - solves0) / span if realtime else math.nan,
                "solve_ms": percentiles(st.solve_ms[solve_n0:], (50, 99)), "failures": st.failures,
                "restarts": st.restarts, "functions": functions,
            }  # fmt: skip
    finally:
        with contextlib.suppress(Exception):
            ctrl.close()


TWIN_MAX_S = 10.0  # the twin flight flies the scenario, cut to this (a scenario under 5 s: all of it)


def twin_rig(link: Any, loc: LocalData, base: Any = None) -> dict[str, Any]:
    """The scenario's rig (`base`, a RigConfig; None: ideal) with this vehicle's measured loop in
    place of its numbers (a RigConfig's data): the state at the ODOMETRY rate measured, on its
    stamps' grid, half the median round trip late; the command half the round trip late after the
    controller's measured step median; the delay compensation as the scenario's rig says (on by
    default), as the flight over MAVLink then compensates these same delays (the twin flies the
    controller the vehicle will fly). Each measured number says so."""
    rtt = link.rtt_timesync_ms or link.rtt_ping_ms
    one_way_s = float(np.median(rtt)) / 2e3 if rtt else 0.0
    walls = np.asarray(link.state_walls, dtype=float)
    w0, w1 = link.rate_window
    rate = (len(walls) - 1) / (w1 - w0) if len(walls) > 1 and w1 > w0 else 0.0
    stamps = np.diff(np.unique(np.asarray(link.state_times_us, dtype=np.int64)))
    grid_s = float(np.gcd.reduce(stamps)) * 1e-6 if stamps.size else 0.0
    grid_s = grid_s if 0.001 <= grid_s <= 0.05 else 0.0  # a grid is a few ms (PX4's EKF2: 8 ms)
    compute_s = float(loc.step_ms["median"]) * 1e-3 if loc.step_ms else 0.0
    where = "measured by sampi preflight"
    rig: dict[str, Any] = base.model_dump() if base is not None else {}
    compensation = base.compensation if base is not None else None  # as the flight's (backend.vehicle_compensation)
    rig.update({"name": "twin", "description": "this vehicle's loop, as sampi preflight measured it",
                "compensation": compensation, "connection": None})  # fmt: skip
    rig["state"] = {**rig.get("state", {}), "rate_hz": round(rate, 1), "latency_s": round(one_way_s, 5),
                    "grid_s": round(grid_s, 4), "max_rate_hz": 0.0, "jitter_s": 0.0}  # fmt: skip
    rig["command"] = {**rig.get("command", {}), "compute_s": round(compute_s, 5), "latency_s": round(one_way_s, 5),
                      "jitter_s": 0.0}  # fmt: skip
    rig["sources"] = {**rig.get("sources", {}), "state.rate_hz": f"{where}: the ODOMETRY rate",
                      "state.latency_s": f"{where}: half the round trip",
                      "state.grid_s": f"{where}: the grid of ODOMETRY's stamps",
                      "command.compute_s": f"{where}: the controller's step median",
                      "command.latency_s": f"{where}: half the round trip"}  # fmt: skip
    return rig


def twin_flight(loaded: LoadedScenario, link: Any, loc: LocalData) -> None:
    """The scenario flown in simulation behind this vehicle's measured loop (twin_rig), for
    TWIN_MAX_S at most (the whole scenario when shorter), judged by its gates: loc.twin."""
    from harness.flight import FlightBuildError, build
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.rig import RigConfig
    from harness.rig import RigConfig as _Rig
    from harness.runner import fly
    from harness.scenario_io import ScenarioError, apply_overrides

    scn = loaded.scenario
    rig = twin_rig(link, loc, scn.rig if isinstance(scn.rig, _Rig) else None)
    try:
        cut, _ = apply_overrides(loaded, duration_s=min(scn.duration_s, TWIN_MAX_S))
    except ScenarioError as e:
        loc.twin = {"error": "; ".join(e.messages), "rig": rig}
        return
    cut = cut.model_copy(update={"scenario": cut.scenario.model_copy(update={"rig": RigConfig.model_validate(rig)})})
    try:
        log = fly(build(cut, device=loc.device))
    except FlightBuildError as e:
        loc.twin = {"error": str(e), "rig": rig}
        return
    metrics = compute_metrics(log)
    verdict = judge(metrics, cut.scenario.gates_for())
    failed = [f"{g.name} {g.value if isinstance(g.value, str) else f'{g.value:.4f}'} (limit {g.limit})"
              for g in verdict.gates if not g.passed]  # fmt: skip
    loc.twin = {"rig": rig, "duration_s": cut.scenario.duration_s, "passed": verdict.passed, "verdict": verdict.word,
                "mae_m": metrics.mae_m, "exit": log.exit_status.name.lower(), "failed": failed,
                "gate_set": verdict.gate_set}  # fmt: skip

