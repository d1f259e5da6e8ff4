"""The 13-state layout. World frame ENU (z up), body frame FLU::

    x = [p_W (3), v_W (3), q_WB (4: w, x, y, z), omega_B (3)]

Input u = [f_T, tau_B] (nu = 4), or [f_T, omega_cmd_B] for the CTBR samplers.
"""

from __future__ import annotations

import numpy as np

from harness.core.rotations import Array, quat_from_yaw

NX = 13
NU = 4
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATE = slice(10, 13)
STATE_NAMES = (
    "x_m", "y_m", "z_m",
    "vx_mps", "vy_mps", "vz_mps",
    "qw", "qx", "qy", "qz",
    "wx_radps", "wy_radps", "wz_radps",
)  # fmt: skip


def hover_state(pos_w_m: Array, yaw_rad: float = 0.0) -> Array:
    """A state at rest at pos_w_m, level, with the given yaw. Shape (nx,)."""
    x = np.zeros(NX)
    x[POS] = pos_w_m
    x[QUAT] = quat_from_yaw(yaw_rad)
    return x
