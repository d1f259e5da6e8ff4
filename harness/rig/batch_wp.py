"""Warp kernels of the batched rig (harness.rig.batch): SimRig's parts for B vehicles, thread b is
vehicle b; a vehicle whose alive[b] is 0 is left alone.

The random draws of every part are a schedule (they depend on the time only, never on the state),
so harness.rig.batch draws them on the host at build from each vehicle's own SimRig (the single
flight's own numpy streams, in the single flight's order) and hands the kernels tables:

    read_kernel        the state part at a control tick (and into the records): the newest message
                       delivered, as the push index j of the truth it samples (its ring slot), its noise (additive on
                       position, velocity and rates; a small rotation on the attitude) and, for
                       finite-difference velocities, the previous sample's index and 1 / its age
    issue_kernel       the command part at a tick: the rate low-pass, the command into its ring
    before_step_kernel each plant step: the command acting (the table's index into the ring; the
                       hover before the first acts), the inner loop's rate PID at its schedule
                       (harness.core.rate_pid_wp's law, the torque held between runs), the
                       battery's and motors' wrench added to the effect
    after_step_kernel  after each plant step: the inner loop's gyro filters (the filtered rates
                       are what the state part samples), the truth into the ring

Everything is float32 on the device (SimRig runs float64: tests/unit/test_rig_batch.py states the
tolerances); the plant step's time, where a kernel needs it, is read from the device clock.
"""

# mypy: ignore-errors
# (Warp's annotations are Warp's type system: as harness.plants.batch_wp)

from __future__ import annotations

import warp as wp

from harness.core.rate_pid_wp import rate_pid_law

wp.config.log_level = wp.LOG_ERROR
wp.init()
wp.set_module_options({"enable_backward": False})

# the state part's per-tick noise columns (harness.rig.batch.OFF_*)
OFF_POS = wp.constant(0)
OFF_VEL = wp.constant(3)
OFF_QUAT = wp.constant(6)
OFF_RATE = wp.constant(10)
OFF_FD = wp.constant(13)


@wp.struct
class InnerGains:
    """One vehicle's inner-loop rate PID (RateGains per axis; inertia J) and gyro filters."""

    p: wp.vec3
    i: wp.vec3
    d: wp.vec3
    ff: wp.vec3
    i_limit: wp.vec3
    inertia: wp.vec3
    a_gyro: float
    a_dgyro: float


@wp.struct
class Actuation:
    """One vehicle's battery (sag_frac over over_s) and motor factors, and its allocation's rows."""

    sag: float
    over_s: float
    spread: wp.vec4
    alloc_t: wp.vec4
    alloc_x: wp.vec4
    alloc_y: wp.vec4
    alloc_z: wp.vec4


@wp.func
def sample(
    k: int, b: int, j: int, ring: wp.array3d(dtype=float),
    idx: wp.array3d(dtype=wp.int32), off: wp.array3d(dtype=float), flags: wp.array2d(dtype=wp.int32),
    seen: wp.array2d(dtype=float),
):  # fmt: skip
    """Vehicle b's seen state at tick k: push j of the truth (ring slot j % R) with its noise."""
    R = ring.shape[1]
    s = j % R
    for i in range(3):
        seen[b, i] = ring[b, s, i] + off[b, k, OFF_POS + i]
        seen[b, 10 + i] = ring[b, s, 10 + i] + off[b, k, OFF_RATE + i]
    if flags[b, 1] != 0:  # (x_j + n_j - x_jp - n_jp) / age: the truth's part here, the noise's in off
        jp = idx[b, k, 1]
        for i in range(3):
            v = off[b, k, OFF_VEL + i]
            if jp >= 0:
                v = v + (ring[b, s, i] - ring[b, jp % R, i]) * off[b, k, OFF_FD]
            seen[b, 3 + i] = v
    else:
        for i in range(3):
            seen[b, 3 + i] = ring[b, s, 3 + i] + off[b, k, OFF_VEL + i]
    q = wp.vec4(ring[b, s, 6], ring[b, s, 7], ring[b, s, 8], ring[b, s, 9])
    if flags[b, 0] != 0:  # quat_mul(q, r) normalized, r the noise's small rotation (w, x, y, z)
        rw = off[b, k, OFF_QUAT]
        rx = off[b, k, OFF_QUAT + 1]
        ry = off[b, k, OFF_QUAT + 2]
        rz = off[b, k, OFF_QUAT + 3]
        m = wp.vec4(
            q[0] * rw - q[1] * rx - q[2] * ry - q[3] * rz,
            q[0] * rx + q[1] * rw + q[2] * rz - q[3] * ry,
            q[0] * ry - q[1] * rz + q[2] * rw + q[3] * rx,
            q[0] * rz + q[1] * ry - q[2] * rx + q[3] * rw,
        )
        q = m / wp.length(m)
    for i in range(4):
        seen[b, 6 + i] = q[i]


@wp.kernel
def read_kernel(
    tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), x0: wp.array2d(dtype=float),
    ring: wp.array3d(dtype=float), idx: wp.array3d(dtype=wp.int32), off: wp.array3d(dtype=float),
    flags: wp.array2d(dtype=wp.int32), seen: wp.array2d(dtype=float), rec: wp.array3d(dtype=float),
):  # fmt: skip
    """StateSource.read at tick k: seen[b] = the newest delivered sample of the truth (idx[b, k] =
    [j, jp]: its push index, -1 for the start state before any message, and the previous sample's
    for finite differences) with its noise. flags[b] = [attitude noise, finite-difference velocity].
    Also into the records' chunk rec (C, B, 13), row k % C (the FlightLog's seen_state)."""
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    j = idx[b, k, 0]
    if j < 0:  # before the first message: the start state, known
        for i in range(13):
            seen[b, i] = x0[b, i]
    else:
        sample(k, b, j, ring, idx, off, flags, seen)
    r = k % rec.shape[0]
    for i in range(13):
        rec[r, b, i] = seen[b, i]


@wp.kernel
def issue_kernel(
    tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), cmd: wp.array2d(dtype=float), ctbr: int,
    lp_alpha: wp.array(dtype=float), filt: wp.array(dtype=wp.vec3), has_filt: wp.array(dtype=wp.int32),
    cmd_ring: wp.array3d(dtype=float),
):  # fmt: skip
    """CommandPath.issue at tick k: the body rates low-passed (lp_alpha[b] < 0: no low-pass; a
    CTBR only), the command into ring slot k % RC (when it acts is the host's schedule)."""
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    s = k % cmd_ring.shape[1]
    c = wp.vec3(cmd[b, 1], cmd[b, 2], cmd[b, 3])
    a = lp_alpha[b]
    if ctbr != 0 and a >= 0.0:
        if has_filt[b] != 0:
            f = filt[b]
            c = f + a * (c - f)
        filt[b] = c
        has_filt[b] = 1
    cmd_ring[b, s, 0] = cmd[b, 0]
    for i in range(3):
        cmd_ring[b, s, 1 + i] = c[i]


@wp.kernel
def before_step_kernel(
    clock: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), plant_dt: float, ctbr: int,
    act_idx: wp.array2d(dtype=wp.int32), cmd_ring: wp.array3d(dtype=float), hover_n: wp.array(dtype=float),
    inner_on: wp.array(dtype=wp.int32), run_dt: wp.array2d(dtype=float), gains: wp.array(dtype=InnerGains),
    integral: wp.array(dtype=wp.vec3), gyro_f: wp.array(dtype=wp.vec3), dgyro_f: wp.array(dtype=wp.vec3),
    torque: wp.array(dtype=wp.vec3), acting: wp.array(dtype=wp.int32), act: wp.array(dtype=Actuation),
    motors_n: wp.array2d(dtype=float), plant_cmd: wp.array2d(dtype=float), effect: wp.array2d(dtype=float),
):  # fmt: skip
    """SimRig.command_at and SimRig.effect for the plant step from clock j: the command acting
    (act_idx[b, j]: its tick, -1 the hover CTBR), through the inner loop where there is one (the
    PID run where run_dt[b, j] > 0 with that dt, on the filtered gyro and its filtered derivative;
    its torque held), into plant_cmd; the actuation's wrench alloc @ ((k - 1) T) added to effect."""
    b = wp.tid()
    if alive[b] == 0:
        return
    j = clock[0]
    ia = act_idx[b, j]
    thrust = hover_n[b]
    c = wp.vec3(0.0)
    is_ctbr = 1
    if ia >= 0:
        s = ia % cmd_ring.shape[1]
        thrust = cmd_ring[b, s, 0]
        c = wp.vec3(cmd_ring[b, s, 1], cmd_ring[b, s, 2], cmd_ring[b, s, 3])
        is_ctbr = ctbr
    if inner_on[b] != 0 and is_ctbr != 0:  # InnerLoop.step: a CTBR becomes the thrust and the PID's torque
        dt = run_dt[b, j]
        if dt > 0.0:
            g = gains[b]
            tau, integ = rate_pid_law(c, gyro_f[b], dgyro_f[b], dt, g.p, g.i, g.d, g.ff, g.i_limit, g.inertia,
                                      integral[b])  # fmt: skip
            torque[b] = tau
            integral[b] = integ
        c = torque[b]
    plant_cmd[b, 0] = thrust
    for i in range(3):
        plant_cmd[b, 1 + i] = c[i]
    if acting[b] != 0:
        a = act[b]
        t = float(j) * plant_dt
        kb = 1.0 - a.sag * wp.min(t / a.over_s, 1.0)
        d = wp.vec4()
        for m in range(4):
            d[m] = (kb * a.spread[m] - 1.0) * motors_n[b, m]
        effect[b, 2] = effect[b, 2] + wp.dot(a.alloc_t, d)
        effect[b, 3] = effect[b, 3] + wp.dot(a.alloc_x, d)
        effect[b, 4] = effect[b, 4] + wp.dot(a.alloc_y, d)
        effect[b, 5] = effect[b, 5] + wp.dot(a.alloc_z, d)


@wp.kernel
def after_step_kernel(
    clock: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), plant_dt: float, state: wp.array2d(dtype=float),
    inner_on: wp.array(dtype=wp.int32), gains: wp.array(dtype=InnerGains), gyro_noise: wp.array3d(dtype=float),
    gyro_f: wp.array(dtype=wp.vec3), dgyro_f: wp.array(dtype=wp.vec3), ring: wp.array3d(dtype=float),
):  # fmt: skip
    """SimRig.after_step at clock j (the step just taken): the inner loop's gyro path on the rates
    reached (InnerLoop.filter: plus the step's drawn noise, gyro_noise[b, j - 1] where the table has
    rows), then the truth (its rates the filtered gyro's, where there is an inner loop) into ring
    slot j % R for the state part."""
    b = wp.tid()
    if alive[b] == 0:
        return
    j = clock[0]
    s = j % ring.shape[1]
    for i in range(13):
        ring[b, s, i] = state[b, i]
    if inner_on[b] != 0:
        g = gains[b]
        w = wp.vec3(state[b, 10], state[b, 11], state[b, 12])
        n = wp.min(j - 1, gyro_noise.shape[1] - 1)
        w = w + wp.vec3(gyro_noise[b, n, 0], gyro_noise[b, n, 1], gyro_noise[b, n, 2])
        prev = gyro_f[b]
        f = prev + g.a_gyro * (w - prev)
        gyro_f[b] = f
        dgyro_f[b] = dgyro_f[b] + g.a_dgyro * ((f - prev) / plant_dt - dgyro_f[b])
        for i in range(3):
            ring[b, s, 10 + i] = f[i]
