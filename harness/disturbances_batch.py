"""The disturbances of harness.disturbances for B vehicles in lockstep (harness.core.batch's
BatchDisturbance): Warp kernels, one thread a vehicle, each adding its part into the (B, 9) effect.

Built by harness.disturbances (its types' `batch=` builders and `batch_disturbances`), from each
vehicle's single-vehicle disturbance object, built as the local executor builds it: the batch takes
its parameters from those objects (fan_gust's normalized direction, actuator_noise's allocation,
dryden's W20 and axes), and force_pulses' schedule from that object's own generator, so that the
batch flies the local executor's own pulses. This module imports only harness.core (it is the
disturbances part's companion: tests/unit/test_layers.py).

Time is t_s = clock[0] * plant_dt_s, in float64 on the device (the schedules' comparisons then
match the single flight's float64 times; float32 would move an edge by a step about once in a few
hundred). The geometry (fan_gust) is float32 from the float32 state; dryden's Gauss-Markov state
is float64 (its decay exp(-dt V / L) is within 1e-5 of 1 at 1 kHz at a few m/s, where float32
keeps about two digits of 1 - a).

Random streams (actuator_noise, process_noise, dryden) are drawn on the device, per vehicle and per
plant step: wp.rand_init(seed_b, clock[0]), seed_b a 32-bit word from the vehicle's own
SeedSequence for this disturbance (the child make_disturbances spawns: `device_seed`), so no two
vehicles share a stream, and a vehicle's stream is a function of its seed and the step alone
(reset() needs no reseeding; a captured graph draws afresh each replay). They are not numpy's
streams: the batch matches the local executor in distribution, not draw for draw. Warp's generator
keeps a 32-bit state, so across a large batch's flight some (vehicle, step) pairs land on the same
state by chance (for B vehicles and S steps about (B S)^2 / 2^33 pairs of a step's draws, e.g. a
0.2 % fraction of them at 1,000 vehicles x 20,000 steps): a coincidence of a hash, not a shared
stream.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import warp as wp

from harness.core.batch import AIR_VEL_W, EFFECT_COLS, FORCE_B, BatchBuildError, BatchDisturbance

wp.set_module_options({"enable_backward": False})

# The word a vehicle's device seed is drawn from: a key below the disturbance's SeedSequence, so
# that the device stream is independent of the numpy generator the same SeedSequence seeds.
DEVICE_STREAM_KEY = 0xD1
NEVER_S = 1.0e300  # a schedule's padding: an interval or pulse that never comes
N_EFFECT: int = EFFECT_COLS  # (the kernels read module ints as constants)
FORCE_COL: int = FORCE_B.start
AIR_COL: int = AIR_VEL_W.start


def device_seed(seq: np.random.SeedSequence) -> int:
    """The 32-bit seed (as int32) of a vehicle's device stream, from its disturbance's SeedSequence."""
    key = np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, DEVICE_STREAM_KEY))
    return int(key.generate_state(1, np.uint32).view(np.int32)[0])


@wp.func
def now_s(clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64):
    return wp.float64(clock[0]) * plant_dt_s


@wp.func
def add3(row: wp.array(dtype=float), col: int, v: wp.vec3):
    """A vehicle's effect row (effect[b]) += v at columns col..col + 2."""
    row[col + 0] = row[col + 0] + v[0]
    row[col + 1] = row[col + 1] + v[1]
    row[col + 2] = row[col + 2] + v[2]


@wp.kernel
def constant_kernel(
    clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64, has: wp.array(dtype=wp.int32),
    start_s: wp.array(dtype=wp.float64), row: wp.array2d(dtype=float), alive: wp.array(dtype=wp.int32),
    effect: wp.array2d(dtype=float),
):  # fmt: skip
    """wind, body_force: a constant row of the effect from start_s on."""
    b = wp.tid()
    if alive[b] == 0 or has[b] == 0 or now_s(clock, plant_dt_s) < start_s[b]:
        return
    for i in range(N_EFFECT):
        effect[b, i] = effect[b, i] + row[b, i]


@wp.kernel
def fan_kernel(
    clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64, has: wp.array(dtype=wp.int32),
    start_s: wp.array(dtype=wp.float64), on_from_s: wp.array2d(dtype=wp.float64),
    on_to_s: wp.array2d(dtype=wp.float64), pos_w_m: wp.array(dtype=wp.vec3), dir_w: wp.array(dtype=wp.vec3),
    outlet_mps: wp.array(dtype=float), core_m: wp.array(dtype=float), spread_rad: wp.array(dtype=float),
    state: wp.array2d(dtype=float), alive: wp.array(dtype=wp.int32), effect: wp.array2d(dtype=float),
):  # fmt: skip
    """fan_gust (FanGust.effect): the jet's air velocity at the vehicle while the fan blows."""
    b = wp.tid()
    t = now_s(clock, plant_dt_s)
    if alive[b] == 0 or has[b] == 0 or t < start_s[b]:
        return
    blowing = wp.int32(0)
    for j in range(on_from_s.shape[1]):
        if on_from_s[b, j] <= t and t < on_to_s[b, j]:
            blowing = wp.int32(1)
    if blowing == 0:
        return
    d = dir_w[b]
    rel = wp.vec3(state[b, 0], state[b, 1], state[b, 2]) - pos_w_m[b]
    s = wp.dot(rel, d)
    if s <= 0.0:
        return
    theta = wp.atan2(wp.length(rel - s * d), s)
    axial = wp.min(1.0, core_m[b] / s)
    r = theta / spread_rad[b]
    add3(effect[b], AIR_COL, outlet_mps[b] * axial * wp.exp(-0.5 * r * r) * d)


@wp.kernel
def pulses_kernel(
    clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64, has: wp.array(dtype=wp.int32),
    starts_s: wp.array2d(dtype=wp.float64), count: wp.array(dtype=wp.int32), width_s: wp.array(dtype=wp.float64),
    force_b_n: wp.array(dtype=wp.vec3), alive: wp.array(dtype=wp.int32), effect: wp.array2d(dtype=float),
):  # fmt: skip
    """force_pulses: the force while t is in [start, start + width) of a pulse of the vehicle's
    sorted schedule (a binary search: the last start <= t)."""
    b = wp.tid()
    if alive[b] == 0 or has[b] == 0:
        return
    t = now_s(clock, plant_dt_s)
    lo = wp.int32(0)
    hi = count[b]
    while lo < hi:
        mid = (lo + hi) // 2
        if starts_s[b, mid] <= t:
            lo = mid + 1
        else:
            hi = mid
    if lo > 0 and t < starts_s[b, lo - 1] + width_s[b]:
        add3(effect[b], FORCE_COL, force_b_n[b])


@wp.kernel
def gaussian_wrench_kernel(
    clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64, has: wp.array(dtype=wp.int32),
    start_s: wp.array(dtype=wp.float64), seed: wp.array(dtype=wp.int32), scale: wp.array(dtype=wp.spatial_matrix),
    alive: wp.array(dtype=wp.int32), effect: wp.array2d(dtype=float),
):  # fmt: skip
    """actuator_noise, process_noise: [force_b_n, torque_b_nm] = scale_b z, z ~ N(0, I_6) drawn
    afresh every plant step from the vehicle's stream."""
    b = wp.tid()
    if alive[b] == 0 or has[b] == 0 or now_s(clock, plant_dt_s) < start_s[b]:
        return
    rng = wp.rand_init(seed[b], clock[0])
    z0 = wp.randn(rng)
    z1 = wp.randn(rng)
    z2 = wp.randn(rng)
    z3 = wp.randn(rng)
    z4 = wp.randn(rng)
    z5 = wp.randn(rng)
    w = scale[b] * wp.spatial_vector(z0, z1, z2, z3, z4, z5)
    for i in range(6):
        effect[b, i] = effect[b, i] + w[i]


@wp.func
def dryden_sigma(h_ft: wp.float64, w20_mps: wp.float64):
    """Dryden.scales' sigma (u, v, w), m/s, at h_ft (clipped)."""
    k = wp.float64(0.177) + wp.float64(0.000823) * h_ft
    sig_w = wp.float64(0.1) * w20_mps
    sig_u = sig_w / wp.pow(k, wp.float64(0.4))
    return wp.vec3d(sig_u, sig_u, sig_w)


@wp.func
def dryden_length(h_ft: wp.float64):
    """Dryden.scales' lengths of the correlation times (u, v, w), m, at h_ft (clipped)."""
    k = wp.float64(0.177) + wp.float64(0.000823) * h_ft
    l_u = h_ft / wp.pow(k, wp.float64(1.2)) * wp.float64(0.3048)
    return wp.vec3d(l_u, l_u / wp.float64(2.0), h_ft * wp.float64(0.3048) / wp.float64(2.0))


@wp.kernel
def dryden_kernel(
    clock: wp.array(dtype=wp.int32), plant_dt_s: wp.float64, has: wp.array(dtype=wp.int32),
    start_s: wp.array(dtype=wp.float64), seed: wp.array(dtype=wp.int32), mean_w_mps: wp.array(dtype=wp.vec3d),
    axes: wp.array(dtype=wp.mat33d), w20_mps: wp.array(dtype=wp.float64), xi: wp.array(dtype=wp.vec3d),
    last: wp.array(dtype=wp.int32), state: wp.array2d(dtype=float), alive: wp.array(dtype=wp.int32),
    effect: wp.array2d(dtype=float),
):  # fmt: skip
    """dryden (Dryden.effect): at the first step the turbulence xi (u, v, w) is drawn from its
    stationary distribution; at each later step it decays by a = exp(-dt V / L) and takes
    sigma sqrt(1 - a^2) of fresh noise (V the airspeed, L the scale lengths at the height); the
    air velocity mean + axes xi from start_s on."""
    b = wp.tid()
    if alive[b] == 0 or has[b] == 0:
        return
    k = clock[0]
    h_ft = wp.clamp(wp.float64(state[b, 2]) / wp.float64(0.3048), wp.float64(10.0), wp.float64(1000.0))
    sigma = dryden_sigma(h_ft, w20_mps[b])
    rng = wp.rand_init(seed[b], k)
    n0 = wp.float64(wp.randn(rng))
    n1 = wp.float64(wp.randn(rng))
    n2 = wp.float64(wp.randn(rng))
    x = xi[b]
    if last[b] < 0:
        x = wp.vec3d(sigma[0] * n0, sigma[1] * n1, sigma[2] * n2)
        last[b] = k
    elif k > last[b]:
        length = dryden_length(h_ft)
        vel = wp.vec3d(wp.float64(state[b, 3]), wp.float64(state[b, 4]), wp.float64(state[b, 5]))
        airspeed = wp.length(vel - mean_w_mps[b] - axes[b] * x)
        dt = wp.float64(k - last[b]) * plant_dt_s
        a0 = wp.exp(-dt * airspeed / length[0])
        a1 = wp.exp(-dt * airspeed / length[1])
        a2 = wp.exp(-dt * airspeed / length[2])
        one = wp.float64(1.0)
        x = wp.vec3d(
            a0 * x[0] + sigma[0] * wp.sqrt(one - a0 * a0) * n0,
            a1 * x[1] + sigma[1] * wp.sqrt(one - a1 * a1) * n1,
            a2 * x[2] + sigma[2] * wp.sqrt(one - a2 * a2) * n2,
        )
        last[b] = k
    xi[b] = x
    if now_s(clock, plant_dt_s) < start_s[b]:
        return
    air = mean_w_mps[b] + axes[b] * x
    add3(effect[b], AIR_COL, wp.vec3(float(air[0]), float(air[1]), float(air[2])))


class _Slot:
    """What every batched disturbance keeps: its B rows, the vehicles that have it (a vehicle
    whose config is None gets nothing added), when it starts, and one kernel's inputs."""

    kernel: Any = None
    reads_state = False  # whether the kernel takes the plant state (before alive and effect)

    def __init__(self, configs: Sequence[Any], device: str) -> None:
        self.device = device
        self.n = len(configs)
        self.has = wp.array([int(c is not None) for c in configs], dtype=wp.int32, device=device)
        self.start_s = wp.array([0.0 if c is None else c.start_s for c in configs], dtype=wp.float64, device=device)
        self.inputs: list[Any] = []  # the kernel's own arguments, after (clock, plant_dt_s, has)

    def reset(self) -> None:
        """Back to t = 0: nothing to do (the streams are functions of seed and step)."""

    def add(self, clock: Any, plant_dt_s: float, state: Any, alive: Any, effect: Any) -> None:
        """Add this disturbance's part into effect (B, 9) at t = clock[0] * plant_dt_s: one launch."""
        tail = [state, alive, effect] if self.reads_state else [alive, effect]
        wp.launch(self.kernel, dim=self.n, inputs=[clock, float(plant_dt_s), self.has, *self.inputs, *tail],
                  device=self.device)  # fmt: skip

    def vec3s(self, rows: Sequence[Any]) -> Any:
        return wp.array(np.asarray(rows, dtype=np.float32).reshape(self.n, 3), dtype=wp.vec3, device=self.device)

    def floats(self, values: Sequence[float], dtype: Any = wp.float32) -> Any:
        return wp.array(np.asarray(values, dtype=np.float64), dtype=dtype, device=self.device)


class BatchConstant(_Slot):
    """wind (its air velocity) and body_force (its force and torque): a constant effect row."""

    kernel = constant_kernel

    def __init__(self, configs: Sequence[Any], rows: Sequence[Any], device: str) -> None:
        super().__init__(configs, device)
        table = np.zeros((self.n, EFFECT_COLS), dtype=np.float32)
        for b, row in enumerate(rows):
            if row is not None:
                table[b] = row
        self.inputs = [self.start_s, wp.array(table, dtype=wp.float32, device=device)]


class BatchFanGust(_Slot):
    """fan_gust: each vehicle's fan (its position, normalized direction, jet) and schedule (the
    on_s intervals, padded with never; left out: always)."""

    kernel = fan_kernel
    reads_state = True

    def __init__(self, configs: Sequence[Any], singles: Sequence[Any], device: str) -> None:
        super().__init__(configs, device)
        windows = [[(-NEVER_S, NEVER_S)] if c is None or c.on_s is None else list(c.on_s) for c in configs]
        m = max(len(w) for w in windows)
        on = np.full((self.n, m, 2), NEVER_S)
        for b, w in enumerate(windows):
            on[b, : len(w)] = w

        def field(get: Callable[[Any], Any], empty: Any) -> list[Any]:
            return [empty if s is None else get(s) for s in singles]

        self.inputs = [
            self.start_s,
            wp.array(np.ascontiguousarray(on[:, :, 0]), dtype=wp.float64, device=device),
            wp.array(np.ascontiguousarray(on[:, :, 1]), dtype=wp.float64, device=device),
            self.vec3s(field(lambda s: s.pos_w_m, (0.0, 0.0, 0.0))),
            self.vec3s(field(lambda s: s.dir_w, (1.0, 0.0, 0.0))),
            self.floats(field(lambda s: s.cfg.outlet_speed_mps, 0.0)),
            self.floats(field(lambda s: s.cfg.core_length_m, 1.0)),
            self.floats(field(lambda s: s.cfg.spread_rad, 1.0)),
        ]


class BatchForcePulses(_Slot):
    """force_pulses: each vehicle's pulse start times drawn at build from its single-vehicle
    ForcePulses (its generator, its draws in its order: the local executor's pulses), up to its
    end_s or the flight's duration_s."""

    kernel = pulses_kernel

    def __init__(self, configs: Sequence[Any], singles: Sequence[Any], duration_s: float | None, device: str) -> None:
        super().__init__(configs, device)
        schedules: list[list[float]] = []
        for cfg, single in zip(configs, singles, strict=True):
            schedules.append([] if cfg is None else pulse_starts(single, duration_s))
        p = max(1, *(len(s) for s in schedules))
        starts = np.full((self.n, p), NEVER_S)
        for b, s in enumerate(schedules):
            starts[b, : len(s)] = s
        self.inputs = [
            wp.array(starts, dtype=wp.float64, device=device),
            wp.array([len(s) for s in schedules], dtype=wp.int32, device=device),
            self.floats([0.0 if c is None else c.width_s for c in configs], wp.float64),
            self.vec3s([(0.0, 0.0, 0.0) if c is None else c.force_b_n for c in configs]),
        ]


def pulse_starts(single: Any, duration_s: float | None) -> list[float]:
    """A ForcePulses' pulse start times before its end_s (and before duration_s), drawn by its own
    effect(): each call just past a pulse's end draws the next gap, as the flight reaching it does."""
    stops = [s for s in (single.cfg.end_s, duration_s) if s is not None]
    if not stops:
        raise BatchBuildError(
            "disturbance force_pulses: end_s is left out and no duration_s was given: the batch draws each "
            "vehicle's pulse times at build (batch_disturbances(..., duration_s=...))"
        )
    stop, zero = min(stops), np.zeros(13)
    out: list[float] = []
    while single.next_start_s < stop:
        out.append(float(single.next_start_s))
        single.effect(single.next_start_s + single.cfg.width_s, zero)  # past it: the next is drawn
    return out


class BatchGaussianWrench(_Slot):
    """actuator_noise and process_noise: a wrench scale_b z, z ~ N(0, I_6), every plant step."""

    kernel = gaussian_wrench_kernel

    def __init__(self, configs: Sequence[Any], scales: Sequence[Any], seeds: Sequence[int], device: str) -> None:
        super().__init__(configs, device)
        table = np.zeros((self.n, 6, 6), dtype=np.float32)
        for b, s in enumerate(scales):
            if s is not None:
                table[b] = s
        self.inputs = [
            self.start_s,
            wp.array(np.asarray(seeds, dtype=np.int32), dtype=wp.int32, device=device),
            wp.array(table, dtype=wp.spatial_matrix, device=device),
        ]


class BatchDryden(_Slot):
    """dryden: each vehicle's mean wind, (u, v, w) axes and W20, and its turbulence state xi with
    the step it was last advanced at (-1: not yet drawn)."""

    kernel = dryden_kernel
    reads_state = True

    def __init__(self, configs: Sequence[Any], singles: Sequence[Any], seeds: Sequence[int], device: str) -> None:
        super().__init__(configs, device)
        mean = np.zeros((self.n, 3))
        axes = np.tile(np.eye(3), (self.n, 1, 1))
        w20 = np.zeros(self.n)
        for b, s in enumerate(singles):
            if s is not None:
                mean[b], axes[b], w20[b] = s.mean, s.axes, s.w20_mps
        self.xi = wp.zeros(self.n, dtype=wp.vec3d, device=device)
        self.last = wp.full(self.n, -1, dtype=wp.int32, device=device)
        self.inputs = [
            self.start_s,
            wp.array(np.asarray(seeds, dtype=np.int32), dtype=wp.int32, device=device),
            wp.array(mean, dtype=wp.vec3d, device=device),
            wp.array(axes, dtype=wp.mat33d, device=device),
            wp.array(w20, dtype=wp.float64, device=device),
            self.xi,
            self.last,
        ]

    def reset(self) -> None:
        """Back to t = 0: the next step draws xi from the stationary distribution again."""
        self.xi.zero_()
        self.last.fill_(-1)


def _scale_actuator(single: Any) -> Any:
    """actuator_noise: force z = (A n)_0, torque = (A n)_1..3, n = std z_0..3 (A the allocation)."""
    s = np.zeros((6, 6))
    s[2, :4] = single.std_n * single.alloc[0]
    s[3:6, :4] = single.std_n * single.alloc[1:4]
    return s


def _scale_process(single: Any) -> Any:
    return np.diag([single.cfg.force_std_n] * 3 + [single.cfg.torque_std_nm] * 3)


def build(
    kind: str, configs: Sequence[Any], singles: Sequence[Any], seqs: Sequence[np.random.SeedSequence], device: str,
    duration_s: float | None = None,
) -> BatchDisturbance:  # fmt: skip
    """The batched `kind` for B vehicles: configs[b] / singles[b] (its single-vehicle object, built
    with np.random.default_rng(seqs[b])) None where vehicle b lacks it."""
    if kind in ("wind", "body_force"):
        rows = [None if s is None else _constant_row(kind, s) for s in singles]
        return BatchConstant(configs, rows, device)
    if kind == "fan_gust":
        return BatchFanGust(configs, singles, device)
    if kind == "force_pulses":
        return BatchForcePulses(configs, singles, duration_s, device)
    seeds = [device_seed(q) for q in seqs]
    if kind in ("actuator_noise", "process_noise"):
        scale = _scale_actuator if kind == "actuator_noise" else _scale_process
        return BatchGaussianWrench(configs, [None if s is None else scale(s) for s in singles], seeds, device)
    if kind == "dryden":
        return BatchDryden(configs, singles, seeds, device)
    raise BatchBuildError(f"disturbance {kind!r} has no batched kernel")


def _constant_row(kind: str, single: Any) -> Any:
    row = np.zeros(EFFECT_COLS)
    if kind == "wind":
        row[6:9] = single.vel_w_mps
    else:
        row[0:3], row[3:6] = single.force, single.torque
    return row
