"""rotorpy for B vehicles in lockstep (harness.core.batch's BatchPlant): RotorPyPlant.step ported
to float32 Warp (harness.plants.batch_wp.plant_step_kernel on RotorPyBody): the same PX4 front
end as px4_like's batch (batch_wp.px4_front_end), rotor speed commands sqrt(T_i / k_eta), and RK4 of
RotorPy's state derivative (rotor-speed lag, thrust and yaw moments, rotor drag and induced
inflow, translational lift, blade flapping, parasitic drag, on the air-relative velocity;
batch_wp.rotorpy_wrench is Multirotor.compute_body_wrench). Each vehicle has its own vehicle,
params file, aero setting and rate gains (rotorpy_plant.rotorpy_quad_params, as the single
plant). RotorPy itself is not needed: only its equations are here. Imports Warp: the registry
names `build_batch` lazily (harness.plants)."""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from harness.core import VehicleParams
from harness.plants import batch_wp as k
from harness.plants.base import PlantBuildError, load_yaml_model, model_file
from harness.plants.px4_like_batch import BatchPlantBase, host_rows, vec3, vec4
from harness.plants.rotorpy_plant import RotorPyConfig, RotorPyParams, rotorpy_quad_params

ROTORPY_GRAVITY_MPS2 = 9.81  # RotorPy's Multirotor.g (a constant there, not the vehicle's gravity)
INFO_KEYS = ("k_eta", "k_m", "k_d", "k_z", "k_h", "k_flap", "c_Dx", "c_Dy", "c_Dz", "rotor_speed_max")


def _body(q: dict[str, Any]) -> Any:
    pos = np.array([q["rotor_pos"][f"r{i + 1}"] for i in range(4)], dtype=float)  # (4, 3), body FLU
    rb = k.RotorPyBody()
    rb.mass = float(q["mass"])
    rb.gravity = ROTORPY_GRAVITY_MPS2
    rb.inertia = vec3((q["Ixx"], q["Iyy"], q["Izz"]))
    rb.rotor_x, rb.rotor_y, rb.rotor_z = (vec4(pos[:, j]) for j in range(3))
    rb.rotor_dir = vec4(q["rotor_directions"])
    rb.c_d = vec3((q["c_Dx"], q["c_Dy"], q["c_Dz"]))
    rb.k_eta, rb.k_m, rb.k_d, rb.k_z = (float(q[n]) for n in ("k_eta", "k_m", "k_d", "k_z"))
    rb.k_h, rb.k_flap, rb.tau_m = (float(q[n]) for n in ("k_h", "k_flap", "tau_m"))
    rb.w_min = float(q["rotor_speed_min"])
    rb.w_max = float(q["rotor_speed_max"])
    return rb


class RotorPyBatch(BatchPlantBase):
    """B rotorpy plants on one Warp device: `state` (B, 13) and `motors_n` (B, 4, the rotors'
    thrusts k_eta w^2) as harness.core.batch says; `act` holds each vehicle's rotor speeds
    (rad/s), `front` its rate loop."""

    name = "rotorpy"
    kernel = k.plant_step_kernel

    def __init__(self, configs: list[RotorPyConfig], params: list[VehicleParams], device: str) -> None:
        super().__init__(configs, params, device)
        self.params_paths = []
        self.quad_params: list[dict[str, Any]] = []
        for i, (c, p) in enumerate(zip(configs, params, strict=True)):
            path = model_file(c.params, "rotorpy", ".yaml")
            rp = load_yaml_model(path, RotorPyParams, "params")
            try:
                self.quad_params.append(rotorpy_quad_params(p, rp, c.aero, c.mismatch.drag, c.mismatch.thrust))
            except ValueError as e:
                raise PlantBuildError(f"{path}: vehicle {i} ({p.name}): {e}") from None
            self.params_paths.append(path)
        self.k_eta = np.array([q["k_eta"] for q in self.quad_params])
        self.w_hover = np.sqrt(np.array([p.hover_thrust_n for p in params]) / (4.0 * self.k_eta))
        self.body = wp.array([_body(q) for q in self.quad_params], dtype=k.RotorPyBody, device=self.device)

    def reset(self, state0: Any, motor_thrusts_n: Any | None = None) -> None:
        """RotorPyPlant.reset of every vehicle: state0 (B, 13), the rotors at the speeds of
        motor_thrusts_n (B, 4), N (default: each vehicle's hover speed), the rate loops cleared."""
        k_eta = self.k_eta[:, None]
        if motor_thrusts_n is None:
            w = np.repeat(self.w_hover[:, None], 4, axis=1)
        else:
            w = np.sqrt(np.maximum(host_rows(motor_thrusts_n, self.n, 4, "motor_thrusts_n"), 0.0) / k_eta)
        self._copy_in(state0, w, k_eta * w**2)

    def _info(self, b: int) -> dict[str, object]:
        q = self.quad_params[b]
        return {
            "params_file": str(self.params_paths[b]), "aero": self.configs[b].aero,
            "hover_rotor_speed_radps": round(float(self.w_hover[b]), 3),
            "rotorpy": {n: float(q[n]) for n in INFO_KEYS},
        }  # fmt: skip


def build_batch(configs: list[RotorPyConfig], params: list[VehicleParams], device: str) -> RotorPyBatch:
    """The registry's batched builder (harness.core.batch's plant signature)."""
    return RotorPyBatch(configs, params, device)
