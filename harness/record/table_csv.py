"""trajectory.csv: one row a control tick.

The state the plant flew (position, velocity, quaternion w x y z, body rates FLU), the reference,
and the command: the collective thrust, the commanded body rates (FLU, rad/s) of a CTBR command
or the commanded torques (FLU, N m) of a wrench command; the other kind's columns are empty.
Columns are only ever appended, so a reader by name (or by the old positions) keeps working.
"""

from __future__ import annotations

import csv
from pathlib import Path

from harness.core import POS, QUAT, RATE, VEL
from harness.flightlog import FlightLog

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "vx_mps", "vy_mps", "vz_mps",
    "qw", "qx", "qy", "qz", "thrust_n", "m1_n", "m2_n", "m3_n", "m4_n",
    "wx_radps", "wy_radps", "wz_radps", "wx_cmd_radps", "wy_cmd_radps", "wz_cmd_radps",
    "tx_cmd_nm", "ty_cmd_nm", "tz_cmd_nm",
)  # fmt: skip


def write_csv(path: Path, log: FlightLog) -> None:
    rates = log.command_kind == "ctbr"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for i in range(len(log.t_s)):
            s = log.state[i]
            row = [
                log.t_s[i],
                *s[POS],
                *log.ref_pos_w_m[i],
                *s[VEL],
                *s[QUAT],
                log.thrust_cmd_n[i],
                *log.motor_thrusts_n[i],
                *s[RATE],
            ]
            cmd = [f"{v:.6g}" for v in log.body_cmd[i]]
            w.writerow([f"{v:.6g}" for v in row] + (cmd + [""] * 3 if rates else [""] * 3 + cmd))
