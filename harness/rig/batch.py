"""SimRig for B vehicles in lockstep (harness.core.batch's BatchRig): the state part (rate, grid,
latency, jitter, dropout, noise, bias, finite-difference velocities), the command part (compute
time, latency, jitter, the rate low-pass), the inner loop (PX4's rate PID at its rate on the
filtered gyro), the battery and the motors, each vehicle with its own RigConfig and seed.

Random draws: every part's draws are a schedule (how many, and when, depends on the time only:
the state part draws at each sample and each message sent, the command part at each issue, the
inner loop at each plant step, the motors once), so they are drawn here, on the host, at build,
from each vehicle's own SimRig, the single flight's (its streams spawned from the run's seed, in
the single flight's order): a batch draws the local executor's own numbers. What the device gets
is tables over the flight: per control tick, which push of the truth the newest delivered message
samples and its noise; per plant step, which tick's command acts and when the inner loop's PID
runs (and the gyro noise where there is some). The truths pushed and the commands issued live in
ring buffers on the device, sized at build from each vehicle's worst delay (the batch's largest).

Device memory, per vehicle (n ticks, n x s plant steps, R and RC the rings): the state part's
tick tables 64 n bytes, the command part's step table 4 n s (4 n s more for the inner loop's
schedule, 12 n s more for gyro noise), the rings 52 R + 16 RC: a 20 s flight at 100/1000 Hz
under fixtures/rigs/paper.yaml is about 0.3 MB (`bytes_per_vehicle`).

Building costs a pass of each vehicle's state and command parts over the flight on the host (the
single flight's own code, without its plant): about 0.1-0.2 s per 20 s flight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from harness.core import CTBR, QUAT, RateGains, VehicleParams, allocation_matrix, lowpass_alpha
from harness.core.batch import CMD_COLS, STATE_COLS, BatchBuildError
from harness.rig import RigConfig, SimRig
from harness.rig import batch_wp as k
from harness.rig.state import Seen

# the state part's per-tick noise columns (batch_wp.OFF_*): pos (3), vel (3), the attitude's
# small rotation (w, x, y, z), rates (3), 1 / the age of the previous sample (finite differences)
OFF_COLS = 14


@dataclass
class Schedule:
    """One vehicle's rig over its flight, from its own SimRig: the device's tables and what its
    record needs (the parts' counters after each push, issue and plant step)."""

    rig: SimRig
    idx: np.ndarray  # (n, 2) int32: per tick, the newest message's push index (-1: the start state) and its
    # previous sample's (finite differences)
    off: np.ndarray  # (n, OFF_COLS) float64: per tick, that message's noise
    ring: int  # pushes of the truth the state part may reach back
    act_idx: np.ndarray  # (n s,) int32: per plant step, the tick whose command acts (-1: the hover)
    cmd_ring: int  # commands the command part may reach back
    run_dt: np.ndarray  # (n s,) float64: per plant step, the inner loop PID's dt where it runs (0: held)
    gyro_noise: np.ndarray | None  # (n s, 3): per plant step, the gyro's noise drawn (None: none)
    sent: np.ndarray  # (n s + 1,) the state part's messages sent after push j
    dropped: np.ndarray  # (n s + 1,)
    delays_us: list[int]  # each tick's issue-to-act delay
    runs: np.ndarray  # (n s,) the inner loop's runs after plant step j


def schedule(rig: SimRig, n_ticks: int, substeps: int, plant_dt_s: float, control_dt_s: float) -> Schedule:
    """Drive a fresh SimRig's parts over n_ticks ticks without a plant, at the single flight's
    times (harness.runner.fly: read at k dt, issue at k dt, command_at at the step's start, push
    at its end): a truth of zeros (the identity attitude) makes each sample its noise alone."""
    n_steps = n_ticks * substeps
    src, est = rig.source, rig.source.estimator
    fd = rig.cfg.state.velocity == "finite_difference"
    xz = np.zeros(STATE_COLS)
    xz[6] = 1.0
    sample_of: dict[int, tuple[int, int, float]] = {}  # id(sample) -> (push index, previous sample's, 1 / age)
    keep: list[Any] = []  # (the samples stay alive: ids are not reused)
    last: list[tuple[int, int]] = []  # (push index, stamp) of the newest sample

    def push(j: int, t_us: int) -> None:
        before = est.latest
        src.push(t_us, xz)
        if est.latest is not before and est.latest is not None:
            stamp, x = est.latest
            jp, inv_age = -1, 0.0
            if fd and last and stamp > last[-1][1]:
                jp, inv_age = last[-1][0], 1.0 / ((stamp - last[-1][1]) * 1e-6)
            sample_of[id(x)] = (j, jp, inv_age)
            keep.append(x)
            last[:] = [(j, stamp)]

    sent = np.zeros(n_steps + 1, dtype=np.int64)
    dropped = np.zeros(n_steps + 1, dtype=np.int64)
    push(0, 0)  # SimRig.reset
    src.read(0)
    if src.newest is None:  # SimRig.reset: the start state known (no sample of it: index -1)
        src.newest = Seen(0, 0, xz.copy())
    sent[0], dropped[0] = src.sent, src.dropped
    idx = np.full((n_ticks, 2), -1, dtype=np.int32)
    off = np.zeros((n_ticks, OFF_COLS))
    ring = 1
    path = rig.path
    dummy = CTBR(0.0, np.zeros(3))
    tick_us = np.zeros(n_ticks, dtype=np.int64)
    step_us = np.zeros(n_steps, dtype=np.int64)
    for kk in range(n_ticks):
        t = kk * control_dt_s
        tick_us[kk] = round(t * 1e6)
        s = src.read(int(tick_us[kk]))
        entry = None if s is None else sample_of.get(id(s.x))
        if s is not None and entry is not None:
            j, jp, inv_age = entry
            idx[kk] = (j, jp)
            off[kk, 0:3], off[kk, 3:6], off[kk, 6:10], off[kk, 10:13] = s.x[0:3], s.x[3:6], s.x[QUAT], s.x[10:13]
            off[kk, 13] = inv_age
            oldest = j if jp < 0 else min(j, jp)
            ring = max(ring, kk * substeps - oldest + 1)
        path.issue(int(tick_us[kk]), dummy)
        for jj in range(substeps):
            tj = t + jj * plant_dt_s
            n = kk * substeps + jj
            step_us[n] = round(tj * 1e6)
            push(n + 1, round((tj + plant_dt_s) * 1e6))
            sent[n + 1], dropped[n + 1] = src.sent, src.dropped
    delays = list(path.delays_us)
    act_us = tick_us + np.asarray(delays, dtype=np.int64)  # in order: CommandPath keeps them monotone
    act_idx = (np.searchsorted(act_us, step_us, side="right") - 1).astype(np.int32)
    step_tick = np.arange(n_steps) // substeps
    cmd_ring = int(max(1, (step_tick - act_idx)[act_idx >= 0].max(initial=0) + 1))
    run_dt = np.zeros(n_steps)
    runs = np.zeros(n_steps, dtype=np.int64)
    noise = None
    inner = rig.inner
    if inner is not None:
        inner.reset(np.zeros(3))
        for n in range(n_steps):  # InnerLoop.step's schedule (a CTBR each step: its PID runs on zeros here)
            before, last_us = inner.runs, inner._last_run_us
            inner.step(int(step_us[n]), dummy)
            if inner.runs > before:
                t_us = int(step_us[n])
                run_dt[n] = inner.period_us * 1e-6 if last_us is None else (t_us - last_us) * 1e-6
            runs[n] = inner.runs
        sigma = inner.cfg.gyro_noise_radps
        if sigma > 0:  # InnerLoop.filter's draws, one (3,) a plant step, in order
            noise = np.array([inner.rng.normal(0.0, sigma, 3) for _ in range(n_steps)])
    return Schedule(rig, idx, off, ring, act_idx, cmd_ring, run_dt, noise, sent, dropped, delays, runs)


class SimRigBatch:
    """B vehicles' SimRigs (harness.core.batch.BatchRig). Raises BatchBuildError."""

    def __init__(
        self, cfgs: list[RigConfig], params: list[VehicleParams], gains: list[RateGains], plant_dt_s: float,
        control_dt_s: float, seeds: list[int], n_ticks: list[int], cmd_kind: str, device: str,
    ) -> None:  # fmt: skip
        B = len(cfgs)
        if not (B == len(params) == len(gains) == len(seeds) == len(n_ticks)) or B == 0:
            raise BatchBuildError("rig: one config, vehicle, rate gains, seed and length a vehicle")
        inner = {c.inner_loop is not None for c in cfgs}
        if len(inner) > 1:
            raise BatchBuildError(f"rig: inner_loop must be in every vehicle's rig or in none (got {sorted(inner)})")
        if any(c.ideal for c in cfgs):
            raise BatchBuildError("rig: an ideal rig flies the batch's own loop (not a SimRig batch)")
        self.B, self.device = B, device
        self.plant_dt_s, self.control_dt_s = plant_dt_s, control_dt_s
        self.substeps = round(control_dt_s / plant_dt_s)
        self.ctbr = int(cmd_kind == "ctbr")
        self.inner = inner == {True}
        self.plant_cmd_kind = "wrench" if self.inner else cmd_kind
        self.scheds = [
            schedule(SimRig(c, p, g, plant_dt_s, control_dt_s, s), n, self.substeps, plant_dt_s, control_dt_s)
            for c, p, g, s, n in zip(cfgs, params, gains, seeds, n_ticks, strict=True)
        ]  # fmt: skip
        n_t = max(n_ticks)
        n_s = n_t * self.substeps
        R = max(sc.ring for sc in self.scheds)
        RC = max(sc.cmd_ring for sc in self.scheds)
        idx = np.full((B, n_t, 2), -1, dtype=np.int32)
        off = np.zeros((B, n_t, OFF_COLS), dtype=np.float32)
        act_idx = np.full((B, n_s + 1), -1, dtype=np.int32)
        run_dt = np.zeros((B, n_s + 1 if self.inner else 1), dtype=np.float32)
        noisy = any(sc.gyro_noise is not None for sc in self.scheds)
        gyro_noise = np.zeros((B, n_s if noisy else 1, 3), dtype=np.float32)
        for b, sc in enumerate(self.scheds):
            n = n_ticks[b]
            idx[b, :n], off[b, :n] = sc.idx, sc.off
            act_idx[b, : n * self.substeps] = sc.act_idx
            if self.inner:
                run_dt[b, : n * self.substeps] = sc.run_dt
            if sc.gyro_noise is not None:
                gyro_noise[b, : n * self.substeps] = sc.gyro_noise
        flags = np.array([[int(c.state.noise.att_rad > 0), int(c.state.velocity == "finite_difference")]
                          for c in cfgs], dtype=np.int32)  # fmt: skip
        lp = [-1.0 if c.command.rate_lowpass_hz is None else lowpass_alpha(control_dt_s, c.command.rate_lowpass_hz)
              for c in cfgs]  # fmt: skip
        acts = [actuation_of(sc.rig, p) for sc, p in zip(self.scheds, params, strict=True)]
        igs = [inner_gains_of(c, g, p, plant_dt_s) for c, g, p in zip(cfgs, gains, params, strict=True)]
        with wp.ScopedDevice(device):
            self.idx = wp.array(idx, dtype=wp.int32)
            self.off = wp.array(off, dtype=float)
            self.flags = wp.array(flags, dtype=wp.int32)
            self.act_idx = wp.array(act_idx, dtype=wp.int32)
            self.run_dt = wp.array(run_dt, dtype=float)
            self.gyro_noise = wp.array(gyro_noise, dtype=float)
            self.lp_alpha = wp.array(np.array(lp, dtype=np.float32), dtype=float)
            self.hover_n = wp.array(np.array([p.hover_thrust_n for p in params], dtype=np.float32), dtype=float)
            self.inner_on = wp.array(np.full(B, int(self.inner), dtype=np.int32), dtype=wp.int32)
            self.acting = wp.array(np.array([int(sc.rig.acting) for sc in self.scheds], dtype=np.int32),
                                   dtype=wp.int32)  # fmt: skip
            self.act = wp.array(acts, dtype=k.Actuation)
            self.gains = wp.array(igs, dtype=k.InnerGains)
            self.x0 = wp.zeros((B, STATE_COLS), dtype=float)
            self.ring = wp.zeros((B, R, STATE_COLS), dtype=float)
            self.cmd_ring = wp.zeros((B, RC, CMD_COLS), dtype=float)
            self.filt = wp.zeros(B, dtype=wp.vec3)
            self.has_filt = wp.zeros(B, dtype=wp.int32)
            self.integral = wp.zeros(B, dtype=wp.vec3)
            self.gyro_f = wp.zeros(B, dtype=wp.vec3)
            self.dgyro_f = wp.zeros(B, dtype=wp.vec3)
            self.torque = wp.zeros(B, dtype=wp.vec3)
            self.seen = wp.zeros((B, STATE_COLS), dtype=float)
            self.plant_cmd = wp.zeros((B, CMD_COLS), dtype=float)

    def arrays(self) -> list[Any]:
        return [getattr(self, n) for n in ("idx", "off", "flags", "act_idx", "run_dt", "gyro_noise", "lp_alpha",
                                          "hover_n", "inner_on", "acting", "act", "gains", "x0", "ring", "cmd_ring",
                                          "filt", "has_filt", "integral", "gyro_f", "dgyro_f", "torque", "seen",
                                          "plant_cmd")]  # fmt: skip

    def bytes_per_vehicle(self) -> int:
        return sum(int(a.capacity) for a in self.arrays()) // self.B

    def reset(self, state0: Any) -> None:
        """SimRig.reset of every vehicle at its row of state0 (B, 13): the start state pushed (ring
        slot 0), the gyro filters at its rates, the command path and the PID cleared."""
        x = np.asarray(state0, dtype=np.float32)
        if x.shape != (self.B, STATE_COLS):
            raise ValueError(f"state0 must be ({self.B}, {STATE_COLS}) (got {x.shape})")
        ring = np.zeros(self.ring.shape, dtype=np.float32)
        ring[:, 0] = x
        with wp.ScopedDevice(self.device):
            self.x0.assign(x)
            self.ring.assign(ring)
            self.gyro_f.assign(np.ascontiguousarray(x[:, 10:13]))
            for a in (self.cmd_ring, self.filt, self.has_filt, self.integral, self.dgyro_f, self.torque, self.seen,
                      self.plant_cmd):  # fmt: skip
                a.zero_()

    def read(self, tick: Any, alive: Any, rec: Any) -> None:
        wp.launch(k.read_kernel, dim=self.B, inputs=[tick, alive, self.x0, self.ring, self.idx, self.off, self.flags,
                                                     self.seen, rec], device=self.device)  # fmt: skip

    def issue(self, tick: Any, cmd: Any, alive: Any) -> None:
        wp.launch(k.issue_kernel, dim=self.B, inputs=[tick, alive, cmd, self.ctbr, self.lp_alpha, self.filt,
                                                      self.has_filt, self.cmd_ring], device=self.device)  # fmt: skip

    def before_step(self, clock: Any, motors_n: Any, alive: Any, effect: Any) -> None:
        wp.launch(k.before_step_kernel, dim=self.B,
                  inputs=[clock, alive, self.plant_dt_s, self.ctbr, self.act_idx, self.cmd_ring, self.hover_n,
                          self.inner_on, self.run_dt, self.gains, self.integral, self.gyro_f, self.dgyro_f,
                          self.torque, self.acting, self.act, motors_n, self.plant_cmd, effect],
                  device=self.device)  # fmt: skip

    def after_step(self, clock: Any, state: Any, alive: Any) -> None:
        wp.launch(k.after_step_kernel, dim=self.B,
                  inputs=[clock, alive, self.plant_dt_s, state, self.inner_on, self.gains, self.gyro_noise,
                          self.gyro_f, self.dgyro_f, self.ring], device=self.device)  # fmt: skip

    def info(self, b: int, ticks: int) -> dict[str, object]:
        """Vehicle b's SimRig.info() after `ticks` control ticks (its parts' counters then)."""
        sc = self.scheds[b]
        rig = sc.rig
        steps = ticks * self.substeps
        rig.source.sent, rig.source.dropped = int(sc.sent[steps]), int(sc.dropped[steps])
        rig.path.delays_us = sc.delays_us[:ticks]
        rig.path.issued = ticks
        if rig.inner is not None:
            flies = steps if self.ctbr else int((sc.act_idx[:steps] < 0).sum())  # a wrench passes: the PID rests
            rig.inner.runs = int(sc.runs[flies - 1]) if flies > 0 else 0
        return rig.info()


def actuation_of(rig: SimRig, params: VehicleParams) -> Any:
    """One vehicle's batch_wp.Actuation: its battery, its motors' factors, its allocation."""
    a = k.Actuation()
    a.sag, a.over_s = float(rig.cfg.battery.sag_frac), float(rig.cfg.battery.over_s)
    a.spread = wp.vec4(*(float(v) for v in rig.parts["motors"].spread))
    alloc = allocation_matrix(params)
    a.alloc_t, a.alloc_x, a.alloc_y, a.alloc_z = (wp.vec4(*(float(v) for v in row)) for row in alloc)
    return a


def inner_gains_of(cfg: RigConfig, gains: RateGains, params: VehicleParams, plant_dt_s: float) -> Any:
    """One vehicle's batch_wp.InnerGains: the plant's rate gains (RateController's), the gyro filters."""
    g = k.InnerGains()
    v = [wp.vec3(*(float(x) for x in t)) for t in (gains.p, gains.i, gains.d, gains.ff, gains.i_limit)]
    g.p, g.i, g.d, g.ff, g.i_limit = v
    g.inertia = wp.vec3(*(float(x) for x in params.inertia_kgm2))
    il = cfg.inner_loop
    g.a_gyro = float(lowpass_alpha(plant_dt_s, il.gyro_cutoff_hz)) if il is not None else 1.0
    g.a_dgyro = float(lowpass_alpha(plant_dt_s, il.dgyro_cutoff_hz)) if il is not None else 1.0
    return g


def build_batch_rig(
    cfgs: list[RigConfig], params: list[VehicleParams], gains: list[RateGains], plant_dt_s: float,
    control_dt_s: float, seeds: list[int], n_ticks: list[int], cmd_kind: str, device: str,
) -> SimRigBatch:  # fmt: skip
    """The batch's rig (B SimRigs): what harness.batch flies a non-ideal rig through."""
    return SimRigBatch(cfgs, params, gains, plant_dt_s, control_dt_s, seeds, n_ticks, cmd_kind, device)
