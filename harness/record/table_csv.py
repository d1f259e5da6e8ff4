"""trajectory.csv: one row a control tick."""

from __future__ import annotations

import csv
from pathlib import Path

from harness.core import POS, QUAT, VEL
from harness.flightlog import FlightLog

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "vx_mps", "vy_mps", "vz_mps",
    "qw", "qx", "qy", "qz", "thrust_n", "m1_n", "m2_n", "m3_n", "m4_n",
)  # fmt: skip


def write_csv(path: Path, log: FlightLog) -> None:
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
            ]
            w.writerow([f"{v:.6g}" for v in row])
