"""Quaternions (w, x, y, z; Hamilton product; q_WB maps body vectors to world vectors)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def quat_mul(a: Array, b: Array) -> Array:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_mul_rows(a: Array, b: Array) -> Array:
    """Hamilton products row by row: a and b (M, 4) or (4,) (broadcast) -> (M, 4)."""
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.column_stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])  # fmt: skip


def quat_to_rot(q: Array) -> Array:
    """R(q_WB) (3, 3): maps body vectors to world vectors."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_rot(r: Array) -> Array:
    """Unit quaternion (w, x, y, z) with w >= 0 from a rotation matrix (3, 3)."""
    r = np.asarray(r, dtype=float)
    return _quat_from_axes(r[None, :, 0], r[None, :, 1], r[None, :, 2])[0]


def quat_from_yaw(yaw_rad: float) -> Array:
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def attitude_from_acc(acc_w_mps2: Array, yaw_rad: Array | float, gravity_mps2: float) -> Array:
    """The attitudes q_WB (w, x, y, z) whose body z points along the specific force acc + g e3
    and whose heading is yaw_rad (differential flatness of Eq. 4). acc (3,) or (M, 3) and yaw
    scalar or (M,) give (4,) or (M, 4)."""
    acc = np.asarray(acc_w_mps2, dtype=float)
    single = acc.ndim == 1
    acc = np.atleast_2d(acc)
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (len(acc),))
    # (the fallbacks are built only where a row needs them: np.where over rows that all take its
    # first branch is that branch, and this runs at every guidance post)
    f = acc + np.array([0.0, 0.0, gravity_mps2])
    n = np.linalg.norm(f, axis=1, keepdims=True)
    z_b = f / np.maximum(n, 1e-12)
    if not (n > 1e-6).all():
        z_b = np.where(n > 1e-6, z_b, np.array([0.0, 0.0, 1.0]))
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    x_c = np.column_stack([cos_yaw, sin_yaw, np.zeros_like(yaw)])
    y_b = _cross(z_b, x_c)
    ny = np.linalg.norm(y_b, axis=1, keepdims=True)
    y_b = y_b / np.maximum(ny, 1e-12)
    if not (ny > 1e-6).all():
        y_b = np.where(ny > 1e-6, y_b, np.column_stack([-sin_yaw, cos_yaw, np.zeros_like(yaw)]))
    x_b = _cross(y_b, z_b)
    q = _quat_from_axes(x_b, y_b, z_b)
    return q[0] if single else q


def _cross(a: Array, b: Array) -> Array:
    """np.cross of (M, 3) rows, its operations (each product rounded, then the difference) without
    its axis handling (most of its time on three-vectors)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.column_stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _quat_from_axes(x_b: Array, y_b: Array, z_b: Array) -> Array:
    """(M, 4) unit quaternions, w >= 0, of the rotations with columns x_b, y_b, z_b (M, 3)."""
    r00, r10, r20 = x_b[:, 0], x_b[:, 1], x_b[:, 2]
    r01, r11, r21 = y_b[:, 0], y_b[:, 1], y_b[:, 2]
    r02, r12, r22 = z_b[:, 0], z_b[:, 1], z_b[:, 2]
    # Shepperd: build from the largest of (w, x, y, z)^2, chosen per row
    traces = [1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22]
    pick = np.argmax(np.stack(traces), axis=0)
    from_w = np.stack([traces[0], r21 - r12, r02 - r20, r10 - r01], axis=1)
    if (pick == 0).all():  # every row from w (near-level with |yaw| < 90 deg): that candidate alone
        q = from_w
    else:
        cands = np.stack(
            [
                from_w,
                np.stack([r21 - r12, traces[1], r01 + r10, r02 + r20], axis=1),
                np.stack([r02 - r20, r01 + r10, traces[2], r12 + r21], axis=1),
                np.stack([r10 - r01, r02 + r20, r12 + r21, traces[3]], axis=1),
            ]
        )  # (4, M, 4): candidate j is 4 q_j q
        q = cands[pick, np.arange(len(pick))]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, :1] < 0, -q, q)
