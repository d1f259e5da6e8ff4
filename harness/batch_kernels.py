"""The batch loop's own kernels (harness.batch): the crash/finish check, the records, the clocks.

Shapes: B vehicles; state (B, 13), ref (B, T, 10), cmd (B, 4), motors (B, 4), rec (C, B, 27) for a
chunk of C ticks. The check mirrors harness.runner.check_crash / resting_on_floor row for row.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: nothing differentiates the loop

# exit codes (harness.batch.EXIT_CODES)
COMPLETED = wp.constant(1)
DIVERGED = wp.constant(2)
GROUND = wp.constant(3)
TILT = wp.constant(4)
FLY_AWAY = wp.constant(5)
GROUNDED = wp.constant(6)
GROUND_CONTACT_M = wp.constant(0.02)  # harness.runner's
REF_AIRBORNE_M = wp.constant(0.2)


@wp.func
def finite_state(state: wp.array2d(dtype=float), b: int) -> bool:
    for i in range(13):
        if not wp.isfinite(state[b, i]):
            return False
    return True


@wp.kernel
def check_kernel(
    tick: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=float),
    ref: wp.array3d(dtype=float),
    limits: wp.array2d(dtype=float),  # (B, 4): floor_m, cos(max_tilt) - 1e-12, max_error_m, grounded ticks
    n_ticks: wp.array(dtype=wp.int32),
    alive: wp.array(dtype=wp.int32),
    exit_code: wp.array(dtype=wp.int32),
    exit_tick: wp.array(dtype=wp.int32),
    resting: wp.array(dtype=wp.int32),
):
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    finite = finite_state(state, b)
    if k >= n_ticks[b]:  # flown to the end: only divergence is judged on the final state
        alive[b] = 0
        exit_tick[b] = k
        if finite:
            exit_code[b] = COMPLETED
        else:
            exit_code[b] = DIVERGED
        return
    code = int(0)  # a loop-carried int
    floor = limits[b, 0]
    pz = state[b, 2]
    if not finite:
        code = DIVERGED
    elif pz <= floor:
        code = GROUND
    else:
        qx = state[b, 7]
        qy = state[b, 8]
        body_z_up = 1.0 - 2.0 * (qx * qx + qy * qy)
        dx = state[b, 0] - ref[b, k, 0]
        dy = state[b, 1] - ref[b, k, 1]
        dz = pz - ref[b, k, 2]
        if body_z_up < limits[b, 1]:
            code = TILT
        elif wp.sqrt(dx * dx + dy * dy + dz * dz) > limits[b, 2]:
            code = FLY_AWAY
    if code == 0:
        if pz - floor < GROUND_CONTACT_M and ref[b, k, 2] - floor > REF_AIRBORNE_M:
            resting[b] = resting[b] + 1
        else:
            resting[b] = 0
        if float(resting[b]) >= limits[b, 3]:
            code = GROUNDED
    if code != 0:
        alive[b] = 0
        exit_code[b] = code
        exit_tick[b] = k


@wp.kernel
def record_kernel(
    tick: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=float),
    ref: wp.array3d(dtype=float),
    cmd: wp.array2d(dtype=float),
    motors: wp.array2d(dtype=float),
    alive: wp.array(dtype=wp.int32),
    rec: wp.array3d(dtype=float),
):
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    r = k % rec.shape[0]
    for i in range(13):
        rec[r, b, i] = state[b, i]
    for i in range(3):
        rec[r, b, 13 + i] = ref[b, k, i]
        rec[r, b, 16 + i] = ref[b, k, 3 + i]
    for i in range(4):
        rec[r, b, 19 + i] = cmd[b, i]
        rec[r, b, 23 + i] = motors[b, i]


@wp.kernel
def zero_kernel(a: wp.array2d(dtype=float)):
    b = wp.tid()
    for i in range(a.shape[1]):
        a[b, i] = 0.0


@wp.kernel
def clock_kernel(clock: wp.array(dtype=wp.int32), n: int):
    clock[0] = clock[0] + n
