"""run.rrd: the flight as a rerun recording."""

from __future__ import annotations

from pathlib import Path

from harness.core import QUAT
from harness.flightlog import FlightLog
from harness.metrics import position_error_m


def write_rrd(path: Path, log: FlightLog) -> None:
    """A rerun recording on the `sim_time` timeline: reference and flown paths, the pose,
    the position error, the collective thrust and the motor thrusts."""
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream("sampi", recording_id=f"{log.scenario}-{log.controller}-{log.seed}")
    rec.save(str(path))
    try:
        times = [rr.TimeColumn("sim_time", duration=log.t_s)]
        rec.log("world/reference", rr.LineStrips3D([log.ref_pos_w_m], colors=[[80, 160, 255]]), static=True)
        if len(log.t_s):
            rec.log("world/flown", rr.LineStrips3D([log.pos_w_m], colors=[[255, 90, 60]]), static=True)
            q = log.state[:, QUAT]
            rec.send_columns(
                "world/vehicle",
                indexes=times,
                columns=rr.Transform3D.columns(
                    translation=log.pos_w_m, quaternion=np.column_stack([q[:, 1:], q[:, :1]])
                ),
            )
            rec.send_columns(
                "world/vehicle/position",
                indexes=times,
                columns=rr.Points3D.columns(positions=np.zeros((len(log.t_s), 3))),
            )
            rec.send_columns("world/ref_point", indexes=times, columns=rr.Points3D.columns(positions=log.ref_pos_w_m))
            rec.send_columns("plots/error_m", indexes=times, columns=rr.Scalars.columns(scalars=position_error_m(log)))
            rec.send_columns("plots/thrust_n", indexes=times, columns=rr.Scalars.columns(scalars=log.thrust_cmd_n))
            for i in range(4):
                rec.send_columns(
                    f"plots/motors/m{i + 1}_n",
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=log.motor_thrusts_n[:, i]),
                )
            for name, values in log.telemetry.items():
                rec.send_columns(f"plots/telemetry/{name}", indexes=times, columns=rr.Scalars.columns(scalars=values))
        rec.flush()
    finally:
        rec.disconnect()
