"""px4_like for B vehicles in lockstep (harness.core.batch's BatchPlant): PX4LikePlant.step's
rate PID, mixer, lagged motors and RK4 rigid body with linear drag on the air-relative velocity,
in float32 Warp kernels (harness.plants.batch_wp), each vehicle with its own VehicleParams and
RateGains. Also the host side both batched plants share (the front ends' arrays, the memory, the
copy in at reset). Imports Warp: the registry names `build_batch` lazily (harness.plants)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import warp as wp

from harness.core import VehicleParams
from harness.core.batch import CMD_COLS, EFFECT_COLS, STATE_COLS, BatchBuildError
from harness.core.rate_pid import RateGains
from harness.plants import batch_wp as k
from harness.plants.px4_like import Mixer, PX4LikeConfig


def vec3(x: Iterable[float]) -> Any:
    return wp.vec3(*(float(v) for v in x))


def vec4(x: Iterable[float]) -> Any:
    return wp.vec4(*(float(v) for v in x))


def front_end_of(gains: RateGains, params: VehicleParams) -> Any:
    """One vehicle's batch_wp.FrontEnd: px4_like's RateController and Mixer parameters."""
    inv = Mixer(params).alloc_inv
    fe = k.FrontEnd()
    fe.p, fe.i, fe.d, fe.ff, fe.i_limit = (vec3(g) for g in (gains.p, gains.i, gains.d, gains.ff, gains.i_limit))
    fe.inertia = vec3(params.inertia_kgm2)
    fe.mix_t, fe.mix_x, fe.mix_y, fe.mix_z = (vec4(inv[:, c]) for c in range(4))
    fe.t_min = float(params.motor_thrust_min_n)
    fe.t_max = float(params.motor_thrust_max_n)
    return fe


class FrontEnds:
    """B vehicles' PX4 front ends on the device (batch_wp.px4_front_end's FrontEndState), built once."""

    def __init__(self, gains: list[RateGains], params: list[VehicleParams], device: str) -> None:
        n = len(params)
        fes = [front_end_of(g, p) for g, p in zip(gains, params, strict=True)]
        self.par = wp.array(fes, dtype=k.FrontEnd, device=device)
        self.integral = wp.zeros(n, dtype=wp.vec3, device=device)
        self.prev_rate = wp.zeros(n, dtype=wp.vec3, device=device)
        self.has_prev = wp.zeros(n, dtype=wp.int32, device=device)
        self.state = k.FrontEndState()
        self.state.par = self.par
        self.state.integral = self.integral
        self.state.prev_rate = self.prev_rate
        self.state.has_prev = self.has_prev

    def arrays(self) -> list[Any]:
        return [self.par, self.integral, self.prev_rate, self.has_prev]

    def reset(self) -> None:
        """Every rate loop cleared (RateController.reset)."""
        self.integral.zero_()
        self.prev_rate.zero_()
        self.has_prev.zero_()


def bytes_per_vehicle(arrays: list[Any], n: int) -> int:
    """The device bytes of a batched plant's arrays, per vehicle (each array's allocation / B)."""
    return sum(int(a.capacity) for a in arrays) // n


def host_rows(x: Any, n: int, cols: int, what: str) -> np.ndarray:
    """x as an (n, cols) float64 array (ValueError naming `what` for another shape)."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n, cols):
        raise ValueError(f"{what}: expected shape ({n}, {cols}) (got {a.shape})")
    return a


def check_batch(name: str, configs: list[Any], params: list[VehicleParams]) -> None:
    if not configs or len(configs) != len(params):
        raise BatchBuildError(f"plant {name}: {len(configs)} configs for {len(params)} vehicles")
    for i, c in enumerate(configs):
        if c.type != name:
            raise BatchBuildError(f"plant {name}: configs[{i}].type is {c.type!r}, not {name!r}")


def check_step(name: str, n: int, cmd: Any, cmd_kind: str, effect: Any, alive: Any) -> int:
    """The kernel's command kind (batch_wp.CMD_KINDS) after checking the step's arrays' shapes."""
    if cmd_kind not in k.CMD_KINDS:
        raise ValueError(f"plant {name}: cmd_kind must be one of {sorted(k.CMD_KINDS)} (got {cmd_kind!r})")
    for what, a, shape in (("cmd", cmd, (n, CMD_COLS)), ("effect", effect, (n, EFFECT_COLS)), ("alive", alive, (n,))):
        if tuple(a.shape) != shape:
            raise ValueError(f"plant {name}: {what} must have shape {shape} (got {tuple(a.shape)})")
    return k.CMD_KINDS[cmd_kind]


def _body(params: VehicleParams) -> Any:
    alloc = Mixer(params).alloc
    pb = k.Px4Body()
    pb.mass = float(params.mass_kg)
    pb.gravity = float(params.gravity_mps2)
    pb.inertia = vec3(params.inertia_kgm2)
    pb.drag = vec3(params.drag_n_per_mps)
    pb.alloc_t, pb.alloc_x, pb.alloc_y, pb.alloc_z = (vec4(alloc[r]) for r in range(4))
    pb.c2, pb.c1, pb.c0 = (float(c) for c in params.thrust_map)
    pb.t_min = float(params.motor_thrust_min_n)
    pb.t_max = float(params.motor_thrust_max_n)
    pb.motor_tau = float(params.motor_tau_s)
    return pb


class BatchPlantBase:
    """What both batched plants share: the vehicles, the front ends, state (B, 13), motors_n
    (B, 4), the actuators' state `act` ((B,) vec4: px4_like's motor commands, rotorpy's rotor
    speeds), the vehicles' `body` struct array and the step kernel (each class's `kernel`)."""

    name = ""
    kernel: Any = None

    def __init__(self, configs: list[Any], params: list[VehicleParams], device: str) -> None:
        check_batch(self.name, configs, params)
        self.n = len(params)
        self.device = str(wp.get_device(device))
        self.configs = configs
        self.params = params
        self.front = FrontEnds([c.rate_gains for c in configs], params, self.device)
        self.state = wp.zeros((self.n, STATE_COLS), dtype=wp.float32, device=self.device)
        self.motors_n = wp.zeros((self.n, 4), dtype=wp.float32, device=self.device)
        self.act = wp.zeros(self.n, dtype=wp.vec4, device=self.device)
        self.body: Any = None  # the subclass's struct array

    def arrays(self) -> list[Any]:
        """Every device array the plant holds (its memory)."""
        return [self.state, self.motors_n, self.act, self.body, *self.front.arrays()]

    def _copy_in(self, state0: Any, act: np.ndarray, motors_n: np.ndarray) -> None:
        """Before a flight (host -> device, not captured): the state, the actuators, the motor
        thrusts, the rate loops cleared."""
        self.state.assign(host_rows(state0, self.n, STATE_COLS, "state0").astype(np.float32))
        self.act.assign(act.astype(np.float32))
        self.motors_n.assign(motors_n.astype(np.float32))
        self.front.reset()

    def step(self, dt_s: float, cmd: Any, cmd_kind: str, effect: Any, alive: Any) -> None:
        """One plant step dt_s of every living vehicle: cmd (B, 4) of kind "ctbr" or "wrench",
        effect (B, 9), alive (B,) int32 (launches only)."""
        kind = check_step(self.name, self.n, cmd, cmd_kind, effect, alive)
        wp.launch(
            self.kernel, dim=self.n, device=self.device,
            inputs=[float(dt_s), kind, cmd, effect, alive, self.front.state, self.body, self.state, self.act,
                    self.motors_n],
        )  # fmt: skip

    def info(self) -> list[dict[str, object]]:
        per = bytes_per_vehicle(self.arrays(), self.n)
        step = f"warp float32 ({self.device})"
        return [
            {"type": self.name, "vehicle": p.name, **self._info(b), "step": step, "bytes_per_vehicle": per}
            for b, p in enumerate(self.params)
        ]

    def _info(self, b: int) -> dict[str, object]:
        """Vehicle b's plant-specific info."""
        return {}


class PX4LikeBatch(BatchPlantBase):
    """B px4_like plants on one Warp device: `state` (B, 13) and `motors_n` (B, 4) as
    harness.core.batch says; `act` holds each vehicle's normalized motor commands (after the
    lag), `front` its rate loop."""

    name = "px4_like"
    kernel = k.plant_step_kernel

    def __init__(self, configs: list[PX4LikeConfig], params: list[VehicleParams], device: str) -> None:
        super().__init__(configs, params, device)
        self.body = wp.array([_body(p) for p in params], dtype=k.Px4Body, device=self.device)

    def reset(self, state0: Any, motor_thrusts_n: Any | None = None) -> None:
        """PX4LikePlant.reset of every vehicle: state0 (B, 13), the motors at motor_thrusts_n
        (B, 4), N (default: each vehicle's hover thrust / 4), the rate loops cleared."""
        if motor_thrusts_n is None:
            thrusts = np.array([np.full(4, p.hover_thrust_n / 4.0) for p in self.params])
        else:
            thrusts = host_rows(motor_thrusts_n, self.n, 4, "motor_thrusts_n")
        u = np.array([p.command_from_thrust(t) for p, t in zip(self.params, thrusts, strict=True)])
        f = np.array([p.thrust_from_command(c) for p, c in zip(self.params, u, strict=True)])
        self._copy_in(state0, u, f)


def build_batch(configs: list[PX4LikeConfig], params: list[VehicleParams], device: str) -> PX4LikeBatch:
    """The registry's batched builder (harness.core.batch's plant signature)."""
    return PX4LikeBatch(configs, params, device)
