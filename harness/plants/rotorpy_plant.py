"""The RotorPy plant: RotorPy's multirotor dynamics and aerodynamics behind our PX4-style rate loop
and mixer (`plant: {type: rotorpy}`; the `rotorpy` extra).

    CTBR (or a wrench) -> RateController (PX4 rate PID, px4_like's) -> Mixer (quad-X, PX4's
    desaturation) -> motor thrusts T_i -> rotor speed commands w_i = sqrt(T_i / k_eta), clipped to
    [rotor_speed_min, rotor_speed_max] -> RotorPy's state derivative, integrated with RK4

What RotorPy 3.0.0 models (rotorpy/vehicles/multirotor.py, `Multirotor._s_dot_fn` and
`compute_body_wrench`), all on the air-relative velocity R^T (v - v_air) plus omega x r_i at
each hub, v_air being the disturbances' Effect.air_vel_w_mps:

- rotor-speed dynamics: a first-order lag on each rotor speed (tau_m = the vehicle's motor_tau_s);
- thrust k_eta w^2 and yaw moment k_m w^2 a rotor, along body z;
- rotor drag (H-force) -w k_d v_hub in the rotor plane, and induced inflow -w k_z v_hub,z along
  the axis (thrust lost in a climb): RotorPy writes both as one matrix diag(k_d, k_d, k_z);
- translational lift: + k_h (u_hub^2 + v_hub^2) on each rotor's thrust;
- blade flapping: a moment -k_flap w (v_hub x e_z) a rotor;
- parasitic drag: -|v_b| diag(c_Dx, c_Dy, c_Dz) v_b at the centre of mass.

Not modelled by RotorPy: ground effect, vortex ring state, rotor inertia (no gyroscopic torque,
no yaw torque from rotor acceleration), thrust tilt from flapping (flapping is a moment only),
the dependence of the coefficients on air density. RotorPy's own `Multirotor.step` integrates
with scipy's solve_ivp (RK45, adaptive): about 1.3 ms a 1 kHz step here. This plant integrates
RotorPy's state derivative with a fixed-step RK4, the rotor speed command held over the step,
renormalizing the quaternion as RotorPy does; the derivative calls RotorPy's body wrench (all the
aerodynamics) and writes the rigid body out (`RotorPyPlant.derivative`, held equal to RotorPy's
`_s_dot_fn` by a test), since scipy's Rotation alone cost a quarter of the step
(`sampi bench plants` times it).

Frames: RotorPy's world is z-up and its body frame has thrust along +z with x forward, as ours
(ENU/FLU): no conversion but the quaternion order, [x, y, z, w] in RotorPy, [w, x, y, z] here.
The external wrench of a disturbance (Effect.force_b_n, torque_b_nm) is added to RotorPy's
derivative, since RotorPy has no input for it.

`aero: full` uses every coefficient of the params file; `aero: rotor_drag` keeps only the rotor
drag and induced inflow (derived from the vehicle's linear drag, or the file's k_d / k_z), the
configuration that should agree with the controllers' model (tests/integration/test_plants_agree.py).
The vehicle mismatch reaches RotorPy through the plant's vehicle (mass, inertia, motor time
constant, maximum thrust and so k_eta, linear drag and so the derived k_d, k_z); `mismatch.drag`
also scales the file's explicit drag coefficients (k_d, k_z when given, c_D) and `mismatch.thrust`
the translational lift.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from harness.core import (
    ROTOR_SPIN,
    Array,
    Command,
    Effect,
    StrictModel,
    Vec3,
    VehicleParams,
    rotor_positions_b_m,
)
from harness.plants.base import PlantBuildError, PlantConfigBase, load_yaml_model, model_file
from harness.plants.px4_like import RateFrontEnd, RateGains


class RotorPyParams(StrictModel):
    """What a RotorPy params file (fixtures/rotorpy/*.yaml) adds to the vehicle: the numbers Table I
    does not give. Every coefficient must be >= 0 and the rotor speed limits ordered."""

    rotor_speed_max_radps: float = Field(gt=0, description="k_eta = motor_thrust_max_n / this^2")
    rotor_speed_min_radps: float = Field(0.0, ge=0)
    k_d: float | None = Field(None, ge=0, description="rotor drag; None: drag_x / (4 w_hover)")
    k_z: float | None = Field(None, ge=0, description="induced inflow; None: drag_z / (4 w_hover)")
    k_h: float = Field(0.0, ge=0, description="translational lift, N/(m/s)^2 a rotor")
    k_flap: float = Field(0.0, ge=0, description="flapping moment, N m/(rad/s m/s) a rotor")
    c_d_n_per_mps2: Vec3 = Field((0.0, 0.0, 0.0), description="parasitic drag, body x, y, z")

    @field_validator("c_d_n_per_mps2")
    @classmethod
    def _nonnegative(cls, v: Vec3) -> Vec3:
        if min(v) < 0:
            raise ValueError("parasitic drag coefficients must be >= 0")
        return v

    @model_validator(mode="after")
    def _ordered(self) -> RotorPyParams:
        if not self.rotor_speed_min_radps < self.rotor_speed_max_radps:
            raise ValueError(
                f"rotor_speed_min_radps ({self.rotor_speed_min_radps}) must be below rotor_speed_max_radps "
                f"({self.rotor_speed_max_radps})"
            )
        return self


class RotorPyConfig(PlantConfigBase):
    """RotorPy's aerodynamics behind the PX4-style rate loop and mixer."""

    type: Literal["rotorpy"] = "rotorpy"
    params: str = Field("table1", description="fixtures/rotorpy/<name>.yaml or a .yaml path")
    aero: Literal["full", "rotor_drag"] = Field(
        "full", description="full: every RotorPy term; rotor_drag: rotor drag and induced inflow only"
    )
    rate_gains: RateGains = Field(default_factory=RateGains)

    model_files: ClassVar[dict[str, tuple[str, str]]] = {"params": ("rotorpy", ".yaml")}


def rotorpy_quad_params(params: VehicleParams, rp: RotorPyParams, aero: str, drag_scale: float,
                        thrust_scale: float) -> dict[str, Any]:  # fmt: skip
    """RotorPy's quad_params dict for the plant's vehicle (see fixtures/rotorpy/table1.yaml)."""
    w_max = rp.rotor_speed_max_radps
    k_eta = params.motor_thrust_max_n / w_max**2
    w_hover = math.sqrt(params.hover_thrust_n / (4.0 * k_eta))
    if w_hover >= w_max:
        raise ValueError(f"the vehicle cannot hover: hover needs {w_hover:.0f} rad/s > rotor_speed_max_radps")
    dx, _, dz = params.drag_n_per_mps
    k_d = dx / (4.0 * w_hover) if rp.k_d is None else rp.k_d * drag_scale
    k_z = dz / (4.0 * w_hover) if rp.k_z is None else rp.k_z * drag_scale
    full = aero == "full"
    c_d = [c * drag_scale if full else 0.0 for c in rp.c_d_n_per_mps2]
    pos = rotor_positions_b_m(params)
    jx, jy, jz = params.inertia_kgm2
    return {
        "mass": params.mass_kg, "Ixx": jx, "Iyy": jy, "Izz": jz, "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {f"r{i + 1}": pos[i].copy() for i in range(4)},
        "rotor_directions": -ROTOR_SPIN,
        "c_Dx": c_d[0], "c_Dy": c_d[1], "c_Dz": c_d[2],
        "k_eta": k_eta, "k_m": params.torque_constant_m * k_eta,
        "k_d": k_d, "k_z": k_z,
        "k_h": rp.k_h * thrust_scale if full else 0.0,
        "k_flap": rp.k_flap if full else 0.0,
        "tau_m": params.motor_tau_s,
        "rotor_speed_min": rp.rotor_speed_min_radps, "rotor_speed_max": w_max,
        "motor_noise_std": 0.0,
    }  # fmt: skip


class RotorPyPlant:
    """RotorPy's multirotor behind the rate loop and mixer; state in, state out in our 13-state."""

    name = "rotorpy"

    def __init__(self, params: VehicleParams, config: RotorPyConfig | None = None) -> None:
        from rotorpy.vehicles.multirotor import Multirotor  # the `rotorpy` extra (ImportError: make_plant says so)

        self.params = params
        self.config = config or RotorPyConfig()
        self.params_path = model_file(self.config.params, "rotorpy", ".yaml")
        rp = load_yaml_model(self.params_path, RotorPyParams, "params")
        m = self.config.mismatch
        try:
            self.quad_params = rotorpy_quad_params(params, rp, self.config.aero, m.drag, m.thrust)
        except ValueError as e:
            raise PlantBuildError(f"{self.params_path}: {e}") from None
        self.vehicle = Multirotor(self.quad_params, control_abstraction="cmd_motor_speeds", aero=True)
        self.k_eta = float(self.quad_params["k_eta"])
        self.w_min = float(self.quad_params["rotor_speed_min"])
        self.w_max = float(self.quad_params["rotor_speed_max"])
        self.w_hover = math.sqrt(params.hover_thrust_n / (4.0 * self.k_eta))
        self._inertia_diag = tuple(float(j) for j in params.inertia_kgm2)
        self.front = RateFrontEnd(self.config.rate_gains, params)
        self._s = np.zeros(20)  # RotorPy's layout: x, v, q (x, y, z, w), w, wind, rotor speeds
        self._s[9] = 1.0

    @property
    def state(self) -> Array:
        s = self._s
        return np.concatenate([s[0:6], s[9:10], s[6:9], s[10:13]])

    @property
    def rotor_speeds_radps(self) -> Array:
        return self._s[16:20].copy()

    @property
    def motor_thrusts_n(self) -> Array:
        return self.k_eta * self._s[16:20] ** 2

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        """Start at `state` (13-state) with the rotors at the speeds of motor_thrusts_n (4,), N
        (default: the hover speed)."""
        x = np.asarray(state, dtype=float)
        s = np.zeros(20)
        s[0:6] = x[0:6]
        s[6:9], s[9] = x[7:10], x[6]
        s[10:13] = x[10:13]
        if motor_thrusts_n is None:
            s[16:20] = self.w_hover
        else:
            s[16:20] = np.sqrt(np.maximum(np.asarray(motor_thrusts_n, dtype=float), 0.0) / self.k_eta)
        self._s = s
        self.front.reset()

    def info(self) -> dict[str, object]:
        q = self.quad_params
        keys = ("k_eta", "k_m", "k_d", "k_z", "k_h", "k_flap", "c_Dx", "c_Dy", "c_Dz", "rotor_speed_max")
        return {
            "type": self.name, "vehicle": self.params.name, "params_file": str(self.params_path),
            "aero": self.config.aero, "hover_rotor_speed_radps": round(self.w_hover, 3),
            "rotorpy": {k: float(q[k]) for k in keys},
        }  # fmt: skip

    def derivative(self, s: Array, w_cmd: Array, force_b_n: Array | None = None,
                   torque_b_nm: Array | None = None) -> Array:  # fmt: skip
        """d/dt of RotorPy's 20-state under held rotor speed commands: RotorPy's body wrench
        (`compute_body_wrench`: thrust, yaw moments and every aerodynamic term, on the air-relative
        velocity), RotorPy's rotor-speed lag, and the rigid body written out here (the same
        equations as RotorPy's `_s_dot_fn`, whose scipy Rotation costs a quarter of the step;
        tests/unit/test_rotorpy_plant.py holds them equal), plus the disturbances' body wrench."""
        v = self.vehicle
        qx, qy, qz, qw = float(s[6]), float(s[7]), float(s[8]), float(s[9])
        n = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        x, y, z, w = qx * n, qy * n, qz * n, qw * n  # R_WB of the unit quaternion, as scipy's Rotation
        r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
        r10, r11, r12 = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
        r20, r21, r22 = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
        ax, ay, az = float(s[3] - s[13]), float(s[4] - s[14]), float(s[5] - s[15])
        air_b = np.array(
            [r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az, r02 * ax + r12 * ay + r22 * az]
        )  # R^T (v - v_air)
        rate = s[10:13]
        rotor = s[16:20]
        f_b, m_b = v.compute_body_wrench(rate, rotor, air_b)
        if force_b_n is not None:
            f_b = f_b + force_b_n
        if torque_b_nm is not None:
            m_b = m_b + torque_b_nm
        fx, fy, fz = float(f_b[0]), float(f_b[1]), float(f_b[2])
        wx, wy, wz = float(rate[0]), float(rate[1]), float(rate[2])
        jx, jy, jz = self._inertia_diag
        m = v.mass
        out = np.empty(20)
        out[0:3] = s[3:6]
        out[3] = (r00 * fx + r01 * fy + r02 * fz) / m
        out[4] = (r10 * fx + r11 * fy + r12 * fz) / m
        out[5] = (r20 * fx + r21 * fy + r22 * fz) / m - v.g
        out[6] = 0.5 * (qw * wx - qz * wy + qy * wz)
        out[7] = 0.5 * (qz * wx + qw * wy - qx * wz)
        out[8] = 0.5 * (-qy * wx + qx * wy + qw * wz)
        out[9] = 0.5 * (-qx * wx - qy * wy - qz * wz)
        # J w' = M - w x (J w), J diagonal (the vehicle's principal inertias)
        out[10] = (float(m_b[0]) - (wy * jz * wz - wz * jy * wy)) / jx
        out[11] = (float(m_b[1]) - (wz * jx * wx - wx * jz * wz)) / jy
        out[12] = (float(m_b[2]) - (wx * jy * wy - wy * jx * wx)) / jz
        out[13:16] = 0.0
        out[16:20] = (w_cmd - rotor) / v.tau_m
        return out

    def rotor_speed_command(self, command: Command, dt_s: float) -> Array:
        """The rate loop and mixer: the command -> four rotor speed commands (4,), rad/s."""
        thrusts = self.front.motor_thrusts(command, self._s[10:13], dt_s)
        return np.clip(np.sqrt(np.maximum(thrusts, 0.0) / self.k_eta), self.w_min, self.w_max)

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        w_cmd = self.rotor_speed_command(command, dt_s)
        s = self._s
        s[13:16] = effect.air_vel_w_mps
        f_b, tau_b = effect.force_b_n, effect.torque_b_nm

        def f(y: Array) -> Array:
            return self.derivative(y, w_cmd, f_b, tau_b)

        k1 = f(s)
        k2 = f(s + 0.5 * dt_s * k1)
        k3 = f(s + 0.5 * dt_s * k2)
        k4 = f(s + dt_s * k3)
        s = s + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        s[6:10] /= np.linalg.norm(s[6:10])
        s[16:20] = np.clip(s[16:20], self.w_min, self.w_max)
        self._s = s
