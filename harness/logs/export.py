"""A sampi run folder as a ULog with PX4's topic names, so that PX4's tools (pyulog's ulog_info,
Flight Review, PlotJuggler) open it and `sampi log` reads it back.

| topic | from trajectory.csv |
|---|---|
| vehicle_local_position | x, y, z, vx, vy, vz (NED) |
| vehicle_attitude | q (NED <- FRD) |
| vehicle_angular_velocity | the body rates (FRD): the file's columns, else derived from the attitude |
| vehicle_rates_setpoint | the commanded rates (FRD) and thrust_body, where the file has commanded rates |
| vehicle_thrust_setpoint | thrust_n normalized with the vehicle's thrust map, along -z of FRD |
| actuator_motors | m1_n..m4_n normalized with the thrust map |
| trajectory_setpoint | the reference position (NED); the rest NaN (PX4: not set) |
| vehicle_status | OFFBOARD and armed at the first row, hold and disarmed one control period after the last |

Every row at its own time (t_s + T0_US); one message a topic a row.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.core import VehicleParams
from harness.logs import LogError
from harness.logs.series import NAV_OFFBOARD, LogSeries
from harness.logs.ulog_writer import ULogWriter
from harness.mavlink import frames

T0_US = 1_000_000  # the first row's timestamp: one second after the log's start
NAV_HOLD, ARMING_STANDBY, ARMING_ARMED = 4, 1, 2


@dataclass
class Exported:
    path: Path
    rows: int
    topics: list[str]
    left_out: dict[str, str]  # topic -> why it is not in the file


def export_series(series: LogSeries, vehicle: VehicleParams, out: Path, scenario: str = "") -> Exported:
    """Write the run's series to `out` as a ULog. Commands and motors are normalized with
    `vehicle`'s thrust map (PX4's 0..1; beyond it they are clipped)."""
    if series.kind != "run":
        raise LogError(f"{series.source}: only a sampi run folder is exported")
    t = series.pos_w_m.t_s
    n = len(t)
    t_us = T0_US + np.round(t * 1e6).astype(np.int64)
    dt_us = int(np.median(np.diff(t_us))) if n > 1 else 10_000
    w = ULogWriter(start_us=0)
    w.info("sys_name", "sampi")
    w.info("ver_hw", "SAMPI_SIM")
    w.info("sys_os_name", "sampi")
    commit = ((series.run_summary.get("provenance") or {}) if isinstance(series.run_summary, dict) else {})
    if isinstance(commit, dict) and commit.get("git_commit"):
        w.info("ver_sw", str(commit["git_commit"]))
    w.info("sampi_source", series.source)
    if scenario:
        w.info("sampi_scenario", scenario)
    w.info("sampi_vehicle", vehicle.name)
    w.param("MAV_TYPE", 2)
    w.param("MPC_THR_HOVER", float(frames.hover_thrust_normalized(vehicle)))
    with contextlib.suppress(ValueError):  # a thrust map PX4 cannot express: no THR_MDL_FAC
        w.param("THR_MDL_FAC", float(frames.thr_mdl_fac(vehicle)))
    left: dict[str, str] = {}
    x = series.pos_w_m.v
    v = series.vel_w_mps.v
    q = series.q_wb.v
    p_ned, v_ned = frames.enu_to_ned(x), frames.enu_to_ned(v)
    q_ned = frames.quats_enu_flu_to_ned_frd(q)
    lp = w.topic("vehicle_local_position", [
        ("uint64_t", "timestamp_sample"), ("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"),
        ("float", "vy"), ("float", "vz"), ("float", "heading"), ("bool", "xy_valid"), ("bool", "z_valid"),
        ("bool", "v_xy_valid"), ("bool", "v_z_valid"),
    ])  # fmt: skip
    heading = np.array([frames.euler_from_quat(qi)[2] for qi in q_ned])
    w.add_rows(lp, t_us, {"timestamp_sample": t_us, "x": p_ned[:, 0], "y": p_ned[:, 1], "z": p_ned[:, 2],
                          "vx": v_ned[:, 0], "vy": v_ned[:, 1], "vz": v_ned[:, 2], "heading": heading,
                          "xy_valid": 1, "z_valid": 1, "v_xy_valid": 1, "v_z_valid": 1})  # fmt: skip
    att = w.topic("vehicle_attitude", [("uint64_t", "timestamp_sample"), ("float[4]", "q")])
    w.add_rows(att, t_us, {"timestamp_sample": t_us, "q": q_ned})
    if series.rate_b_radps is not None:
        av = w.topic("vehicle_angular_velocity", [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")])
        w.add_rows(av, t_us, {"timestamp_sample": t_us, "xyz": frames.flu_to_frd(series.rate_b_radps.v)})
    thrust_norm = np.array([frames.thrust_to_normalized(float(f), vehicle) for f in series.thrust_sp_n.v[:, 0]]) \
        if series.thrust_sp_n is not None else np.full(n, np.nan)  # fmt: skip
    thrust_body = np.zeros((n, 3))
    thrust_body[:, 2] = frames.thrust_body_frd_from_collective(thrust_norm)
    ts = w.topic("vehicle_thrust_setpoint", [("uint64_t", "timestamp_sample"), ("float[3]", "xyz")])
    w.add_rows(ts, t_us, {"timestamp_sample": t_us, "xyz": thrust_body})
    if series.rate_sp_b_radps is not None:
        rs = w.topic("vehicle_rates_setpoint", [("float", "roll"), ("float", "pitch"), ("float", "yaw"),
                                                ("float[3]", "thrust_body")])  # fmt: skip
        r = frames.flu_to_frd(series.rate_sp_b_radps.v)
        w.add_rows(rs, t_us, {"roll": r[:, 0], "pitch": r[:, 1], "yaw": r[:, 2], "thrust_body": thrust_body})
    else:
        left["vehicle_rates_setpoint"] = f"{series.missing.get('rate setpoint', 'no commanded rates')} (not in the run)"
    if series.motors_n is not None:
        motors = np.full((n, 12), np.nan)
        motors[:, :4] = vehicle.command_from_thrust(series.motors_n.v)
        am = w.topic("actuator_motors", [("uint64_t", "timestamp_sample"), ("float[12]", "control"),
                                         ("uint16_t", "reversible_flags")])  # fmt: skip
        w.add_rows(am, t_us, {"timestamp_sample": t_us, "control": motors})
    else:
        left["actuator_motors"] = "the run has no motor thrusts"
    if series.pos_sp_w_m is not None:
        nan3 = np.full((n, 3), np.nan)
        tsp = w.topic("trajectory_setpoint", [
            ("float[3]", "position"), ("float[3]", "velocity"), ("float[3]", "acceleration"), ("float[3]", "jerk"),
            ("float", "yaw"), ("float", "yawspeed"),
        ])  # fmt: skip
        w.add_rows(tsp, t_us, {"position": frames.enu_to_ned(series.pos_sp_w_m.v), "velocity": nan3,
                               "acceleration": nan3, "jerk": nan3, "yaw": np.nan, "yawspeed": np.nan})  # fmt: skip
    else:
        left["trajectory_setpoint"] = "the run has no reference columns"
    vs = w.topic("vehicle_status", [("uint8_t", "nav_state"), ("uint8_t", "arming_state"), ("uint8_t", "vehicle_type")])
    end_us = int(t_us[-1]) + dt_us
    w.add_rows(vs, np.array([t_us[0], end_us]), {"nav_state": [NAV_OFFBOARD, NAV_HOLD],
                                                  "arming_state": [ARMING_ARMED, ARMING_STANDBY],
                                                  "vehicle_type": 1})  # fmt: skip
    w.log(int(t_us[0]), f"sampi: {scenario or series.source} exported, vehicle {vehicle.name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        w.write(out)
    except OSError as e:
        raise LogError(f"--out {out}: cannot write it: {e.strerror or e}") from None
    return Exported(out, n, [tp.name for tp in w.topics], left)
