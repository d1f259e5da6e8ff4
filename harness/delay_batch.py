"""controller.delay.DelayCompensated for B vehicles (a BatchController around another): each
controller decides on the state its command will meet. The state read (state_delay_s old) is
predicted through the controllers' model to the time the command acts (command_delay_s after the
tick) with the commands still in flight, each from the time it acts (the rig's low-pass applied,
as the vehicle flies them), and the inner controller gets that state and the reference window
command_delay_s later (controller.delay.shifted's linear rule, on the rows it reads).

Here in the orchestration and not in controller/: the model is the core dynamics' RK4 with the
rate-loop torque held over each step (controller.delay._step), and its Warp form is the batched
px4_like's own `rk4` / `deriv` (harness.plants.batch_wp: Eq. (8) with linear drag, the
renormalized quaternion), composed here with the controllers' vehicle as its Px4Body; a controller
module may not import a plant's. Times (which command acts when, the spans) are computed in float64
on the device, as the single flight computes them; the states in float32."""

# mypy: ignore-errors
# (Warp's annotations are Warp's type system: as harness.plants.batch_wp; the host class is typed)

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from controller.delay import PREDICT_STEP_S
from harness.core import VehicleParams
from harness.core.batch import CMD_COLS, REF_COLS, STATE_COLS, BatchController
from harness.plants import batch_wp as pk
from harness.rig import batch_wp as rk

wp.set_module_options({"enable_backward": False})  # forward only: nothing differentiates the model

PREDICT_STEP = wp.constant(wp.float64(PREDICT_STEP_S))


@wp.func
def model_step(x: pk.vec13, h: float, thrust: float, c: wp.vec3, ctbr: int, gain: wp.vec3, body: pk.Px4Body):
    """DelayCompensated._step: tau = J K_w (omega_cmd - omega) for a CTBR (c the rates), the
    torque c for a wrench, held over one RK4 step h of the core dynamics (still air)."""
    tau = c
    if ctbr != 0:
        tau = wp.cw_mul(wp.cw_mul(body.inertia, gain), c - wp.vec3(x[10], x[11], x[12]))
    z = wp.vec3(0.0)
    return pk.rk4(x, wp.vec4(thrust, tau[0], tau[1], tau[2]), z, z, z, h, body)


@wp.kernel
def predict_kernel(
    tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), seen: wp.array2d(dtype=float),
    control_dt: wp.float64, state_delay: wp.array(dtype=wp.float64), command_delay: wp.array(dtype=wp.float64),
    hist: wp.array3d(dtype=float), hover_n: wp.array(dtype=float), ctbr: int, gain: wp.array(dtype=wp.vec3),
    body: wp.array(dtype=pk.Px4Body), x_pred: wp.array2d(dtype=float),
):  # fmt: skip
    """DelayCompensated.predict at tick k: from t0 = t - state_delay to t1 = t + command_delay, the
    command acting at t0 (the newest issued acting by then, the hover CTBR before any), then each
    issued acting in (t0, t1) from its time; spans in RK4 steps of at most PREDICT_STEP_S. hist
    (B, M, 4): the commands flown of ticks k - M .. k - 1 (slot tick % M), each acting at
    tick dt + command_delay."""
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    M = hist.shape[1]
    t = wp.float64(k) * control_dt
    t0 = t - state_delay[b]
    t1 = t + command_delay[b]
    x = pk.vec13()
    for i in range(13):
        x[i] = seen[b, i]
    thr = hover_n[b]
    c = wp.vec3(0.0)
    kind = int(1)  # noqa: UP018, RUF046  (a loop-carried int)
    for m in range(M):
        ki = k - M + m
        if ki >= 0 and wp.float64(ki) * control_dt + command_delay[b] <= t0:
            s = ki % M
            thr = hist[b, s, 0]
            c = wp.vec3(hist[b, s, 1], hist[b, s, 2], hist[b, s, 3])
            kind = ctbr
    tc = t0
    for m in range(M + 1):
        until = t1
        change = int(0)  # noqa: UP018, RUF046
        ki = k - M + m
        if m < M:
            if ki < 0:
                continue
            act = wp.float64(ki) * control_dt + command_delay[b]
            if act <= t0 or act >= t1:
                continue
            until = act
            change = 1
        span = until - tc
        n = int(0)  # noqa: UP018, RUF046
        if span > wp.float64(0.0):
            n = wp.max(1, int(wp.ceil(span / PREDICT_STEP - wp.float64(1e-9))))
            h = float(span / wp.float64(n))
            for _ in range(n):
                x = model_step(x, h, thr, c, kind, gain[b], body[b])
        tc = until
        if change != 0:
            s = ki % M
            thr = hist[b, s, 0]
            c = wp.vec3(hist[b, s, 1], hist[b, s, 2], hist[b, s, 3])
            kind = ctbr
    for i in range(13):
        x_pred[b, i] = x[i]


@wp.kernel
def shift_ref_kernel(
    tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32), ref: wp.array3d(dtype=float),
    lead: wp.array(dtype=float), steps: int, stride: int, ref_dt: float, out: wp.array3d(dtype=float),
):  # fmt: skip
    """controller.delay.shifted on the rows the inner controller reads at tick k (k + i stride,
    i = 0..steps, clamped to the table): one point (steps 0) moves along its velocity,
    pos + lead vel; a window is linear between its points (the last segment beyond its end)."""
    b, i = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    last = ref.shape[1] - 1
    r = wp.min(k + i * stride, last)
    a = lead[b]
    if steps < 1:
        for c in range(3):
            out[b, r, c] = ref[b, r, c] + a * ref[b, r, 3 + c]
        for c in range(3, REF_COLS):
            out[b, r, c] = ref[b, r, c]
        return
    q = wp.min(i + int(wp.floor(a / ref_dt)), steps - 1)
    r0 = wp.min(k + q * stride, last)
    r1 = wp.min(k + (q + 1) * stride, last)
    w = float(i - q) + a / ref_dt
    for c in range(REF_COLS):
        out[b, r, c] = ref[b, r0, c] + w * (ref[b, r1, c] - ref[b, r0, c])


def model_body(params: VehicleParams) -> Any:
    """The controllers' vehicle as a batch_wp.Px4Body (what deriv reads: mass, gravity, inertia, drag)."""
    pb = pk.Px4Body()
    pb.mass, pb.gravity = float(params.mass_kg), float(params.gravity_mps2)
    pb.inertia = wp.vec3(*(float(v) for v in params.inertia_kgm2))
    pb.drag = wp.vec3(*(float(v) for v in params.drag_n_per_mps))
    return pb


class DelayCompensatedBatch:
    """B DelayCompensated around one BatchController (harness.core.batch.BatchController)."""

    def __init__(
        self, inner: BatchController, params: list[VehicleParams], state_delay_s: list[float],
        command_delay_s: list[float], rate_gain: list[tuple[float, float, float]], rate_lowpass_alpha: list[float],
        control_dt_s: float, n_rows: int, device: str,
    ) -> None:  # fmt: skip
        self.inner, self.device = inner, device
        self.B = B = len(params)
        self.name, self.ref_steps, self.ref_dt_s = inner.name, inner.ref_steps, inner.ref_dt_s
        self.cmd_kind = inner.cmd_kind
        self.state_delay_s, self.command_delay_s = list(state_delay_s), list(command_delay_s)
        self.control_dt_s = control_dt_s
        self.ctbr = int(self.cmd_kind == "ctbr")
        self.stride = max(1, round(self.ref_dt_s / control_dt_s)) if self.ref_steps >= 1 else 1
        # the commands a prediction reaches back: those acting in (t0, t1) and the one acting at t0
        span = max(s + c for s, c in zip(state_delay_s, command_delay_s, strict=True))
        M = int(np.ceil(span / control_dt_s)) + 2
        lp = [-1.0 if a >= 1.0 else float(a) for a in rate_lowpass_alpha]
        with wp.ScopedDevice(device):
            self.sd = wp.array(np.asarray(state_delay_s, dtype=np.float64), dtype=wp.float64)
            self.cd = wp.array(np.asarray(command_delay_s, dtype=np.float64), dtype=wp.float64)
            self.lead = wp.array(np.asarray(command_delay_s, dtype=np.float32), dtype=float)
            self.gain = wp.array(np.asarray(rate_gain, dtype=np.float32), dtype=wp.vec3)
            self.body = wp.array([model_body(p) for p in params], dtype=pk.Px4Body)
            self.hover_n = wp.array(np.array([p.hover_thrust_n for p in params], dtype=np.float32), dtype=float)
            self.lp_alpha = wp.array(np.array(lp, dtype=np.float32), dtype=float)
            self.hist = wp.zeros((B, M, CMD_COLS), dtype=float)
            self.filt = wp.zeros(B, dtype=wp.vec3)
            self.has_filt = wp.zeros(B, dtype=wp.int32)
            self.x_pred = wp.zeros((B, STATE_COLS), dtype=float)
            self.ref_shifted = wp.zeros((B, n_rows, REF_COLS), dtype=float)

    def reset(self, state0: Any) -> None:
        for a in (self.hist, self.filt, self.has_filt, self.x_pred, self.ref_shifted):
            a.zero_()
        self.inner.reset(state0)

    def update(self, tick: Any, state: Any, ref: Any, alive: Any, cmd: Any) -> None:
        """DelayCompensated.update: predict, the inner controller on the prediction and the shifted
        reference, the command flown (low-passed as the rig sends it) into the history: launches only."""
        d, B = self.device, self.B
        wp.launch(predict_kernel, dim=B, inputs=[tick, alive, state, float(self.control_dt_s), self.sd, self.cd,
                                                 self.hist, self.hover_n, self.ctbr, self.gain, self.body,
                                                 self.x_pred], device=d)  # fmt: skip
        wp.launch(shift_ref_kernel, dim=(B, self.ref_steps + 1),
                  inputs=[tick, alive, ref, self.lead, self.ref_steps, self.stride, float(self.ref_dt_s),
                          self.ref_shifted], device=d)  # fmt: skip
        self.inner.update(tick, self.x_pred, self.ref_shifted, alive, cmd)
        wp.launch(rk.issue_kernel, dim=B, inputs=[tick, alive, cmd, self.ctbr, self.lp_alpha, self.filt,
                                                  self.has_filt, self.hist], device=d)  # fmt: skip

    def info(self) -> list[dict[str, object]]:
        return [
            {**i, "delay_compensation": {"state_delay_s": s, "command_delay_s": c}}
            for i, s, c in zip(self.inner.info(), self.state_delay_s, self.command_delay_s, strict=True)
        ]
