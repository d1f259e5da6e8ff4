"""The JSBSim plant: the Table I quadrotor as a JSBSim aircraft (fixtures/jsbsim/table1_quad.xml)
behind our PX4-style rate loop and mixer (`plant: {type: jsbsim}`; the `sim` extra, x86_64 wheels
only: the vehicle install never needs it).

    CTBR (or a wrench) -> RateController (px4_like's) -> Mixer -> motor setpoints -> the first-order
    motor lag and thrust map of px4_like (Table I: tau 0.033 s, T = c2 t^2 + c1 t + c0) -> four
    external forces at the rotor hubs and four yaw moments (torque_constant_m T_i) -> JSBSim's
    6-DOF, stepped at the runner's rate (1 kHz), with its atmosphere

What JSBSim does here: the rigid body (its own integrators: rectangular Euler for the rotational
rate and attitude, Adams-Bashforth 2 for the translational rate and 3 for the position, JSBSim's
defaults; JSBSim integrates first in each run(), with the forces of the run before, so a force set
in one step acts from the next: 1 ms later than in px4_like), the moments of the rotor forces from
their lever arms, the steady wind (the disturbances' air velocity, written to
atmosphere/wind-*-fps every step) and JSBSim's own
turbulence (`turbulence: {model: milspec | tustin, severity | wind_speed_20ft_mps}`: the
MIL-F-8785C Dryden forms, seeded by `turbulence.seed`), and the body drag of the aircraft file
(Table I's linear drag on JSBSim's air-relative body velocity, so wind and turbulence act through
it). JSBSim's Dryden turbulence scales with the airspeed (Taylor's frozen field): with no airspeed
it gives none, so it is flown together with a wind. Its rotational turbulence (p/q/r-turb) only
reaches aerodynamic terms that use the aero rates, which this vehicle's drag does not.

Frames: JSBSim is NED / FRD inside. Every conversion lives in this module: the world ENU position
and velocity come from JSBSim's ECEF ones on a non-rotating sphere (the aircraft file's planet,
whose surface gravity is the vehicle's), started at latitude 0, longitude 0, where ENU = (ECEF y,
ECEF z, ECEF x - R); the attitude is R_ENU<-FLU = A Tec2b^T F with A that ECEF -> ENU map and
F = diag(1, -1, -1) (FRD <-> FLU); forces and moments go to JSBSim as F x (FLU); the ENU air
velocity goes to JSBSim as the NED wind (v_e, v_n, -v_u) -> (north, east, down) = (v_n, v_e, -v_u).
Units: JSBSim's feet, pounds-force and slugs are converted here too.

The flown vehicle (the plant's vehicle with its mismatch) is written into a copy of the aircraft
file before JSBSim loads it: mass, inertia and the planet's GM (gravity); its drag is set through
the file's sampi/drag-*-n_per_mps properties; its motors live in this module.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from harness.core import (
    ROTOR_SPIN,
    Array,
    Command,
    Effect,
    StrictModel,
    VehicleParams,
    lag_alpha,
    quat_from_rot,
    quat_to_rot,
)
from harness.plants.base import PlantBuildError, PlantConfigBase, model_file
from harness.plants.px4_like import RateFrontEnd, RateGains

FT_M = 0.3048  # metres a foot
N_PER_LBF = 4.4482216152605
NM_PER_LBFFT = N_PER_LBF * FT_M
F_FRD_FLU = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD (its own inverse)
A_ENU_ECEF = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # at latitude 0, longitude 0
M_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # (n, e, d) = (y, x, -z), its own inverse
KT_MPS = 0.514444
# MIL-F-8785C (Fig. 11): the wind speed at 20 ft of light, moderate and severe turbulence, and
# JSBSim's index of the probability of exceedance that goes with each (it sets the high-altitude
# amplitude; 0 would switch turbulence off).
SEVERITY = {"light": (15 * KT_MPS, 3), "moderate": (30 * KT_MPS, 4), "severe": (45 * KT_MPS, 6)}
TURB_TYPE = {"milspec": 3, "tustin": 4}
ROTORS = ("rotor1", "rotor2", "rotor3", "rotor4")


def _r_ned_frd(phi: float, theta: float, psi: float) -> Array:
    """R_NED<-FRD (3, 3) of JSBSim's Euler angles (z-y-x: psi, theta, phi) against the local frame."""
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def _r_ecef_ned(lat: float, lon: float) -> Array:
    """R_ECEF<-NED (3, 3) of the local frame at a geocentric latitude and longitude (a sphere)."""
    cl, sl, co, so = math.cos(lat), math.sin(lat), math.cos(lon), math.sin(lon)
    return np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])


class Turbulence(StrictModel):
    """JSBSim's Dryden turbulence (MIL-F-8785C). Give the severity, the wind speed at 20 ft, or both
    (the speed then sets the low-altitude amplitude, the severity the high-altitude one)."""

    model: Literal["milspec", "tustin"] = Field("tustin", description="JSBSim turb-type 3 (Milspec) or 4 (Tustin)")
    severity: Literal["light", "moderate", "severe"] | None = None
    wind_speed_20ft_mps: float | None = Field(None, ge=0, description="W20 of MIL-F-8785C (sigma_w = 0.1 W20)")
    seed: int = Field(0, ge=0, description="JSBSim's turbulence random seed (atmosphere/randomseed)")

    @model_validator(mode="after")
    def _given(self) -> Turbulence:
        if self.severity is None and self.wind_speed_20ft_mps is None:
            raise ValueError("give severity (light, moderate, severe) or wind_speed_20ft_mps")
        return self

    def w20_mps(self) -> float:
        if self.wind_speed_20ft_mps is not None:
            return self.wind_speed_20ft_mps
        return SEVERITY[self.severity or "light"][0]

    def poe_index(self) -> int:
        return SEVERITY[self.severity or "light"][1]


class JSBSimConfig(PlantConfigBase):
    """The Table I quadrotor in JSBSim, behind the PX4-style rate loop and mixer."""

    type: Literal["jsbsim"] = "jsbsim"
    aircraft: str = Field("table1_quad", description="fixtures/jsbsim/<name>.xml or a .xml path")
    turbulence: Turbulence | None = None
    rate_gains: RateGains = Field(default_factory=RateGains)

    model_files: ClassVar[dict[str, tuple[str, str]]] = {"aircraft": ("jsbsim", ".xml")}

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        t = self.turbulence
        return {("turbulence", "wind_speed_20ft_mps"): t.wind_speed_20ft_mps} if t and t.wind_speed_20ft_mps else {}


def prepare_aircraft(path: Path, params: VehicleParams) -> tuple[Any, dict[str, Any]]:
    """Parse and check an aircraft file, and write the flown vehicle's mass, inertia and gravity
    into it. Returns the tree and what was written; raises PlantBuildError naming the file."""
    if not path.is_file():
        raise PlantBuildError(f"plant.aircraft: no such file {path}")
    try:
        tree = ET.parse(path)
    except ET.ParseError as e:
        line = e.position[0] if e.position else 1
        raise PlantBuildError(f"{path}:{line}: plant.aircraft: not well-formed XML: {e}") from None
    except OSError as e:
        raise PlantBuildError(f"{path}: plant.aircraft: cannot read it: {e.strerror or e}") from None
    root = tree.getroot()
    if root.tag != "fdm_config":
        raise PlantBuildError(f"{path}: plant.aircraft: the root element is <{root.tag}>, not a JSBSim <fdm_config>")
    missing = []
    mb = root.find("mass_balance")
    for tag in ("ixx", "iyy", "izz", "emptywt"):
        if mb is None or mb.find(tag) is None:
            missing.append(f"mass_balance/{tag}")
    ext = root.find("external_reactions")
    forces = {e.get("name") for e in ext.findall("force")} if ext is not None else set()
    moments = {e.get("name") for e in ext.findall("moment")} if ext is not None else set()
    missing += [f"external_reactions/force[@name='{n}']" for n in (*ROTORS, "disturbance") if n not in forces]
    missing += [f"external_reactions/moment[@name='{n}_yaw']" for n in ROTORS if f"{n}_yaw" not in moments]
    if "disturbance_moment" not in moments:
        missing.append("external_reactions/moment[@name='disturbance_moment']")
    props = {(e.text or "").strip() for e in root.iter("property") if e.get("value") is not None}
    drag = [f"sampi/drag-{a}-n_per_mps" for a in "xyz"]
    missing += [f"the aerodynamics property {d}" for d in drag if d not in props]
    if missing:
        raise PlantBuildError(f"{path}: plant.aircraft: the file lacks {', '.join(missing)}")
    assert mb is not None
    jx, jy, jz = params.inertia_kgm2
    written: dict[str, Any] = {"mass_kg": params.mass_kg, "inertia_kgm2": [jx, jy, jz]}
    written["gravity_mps2"] = params.gravity_mps2
    for tag, value, unit in (
        ("ixx", jx, "KG*M2"), ("iyy", jy, "KG*M2"), ("izz", jz, "KG*M2"), ("emptywt", params.mass_kg, "KG")
    ):  # fmt: skip
        el = mb.find(tag)
        assert el is not None
        el.text, el.attrib["unit"] = f" {value!r} ", unit
    for tag in ("ixy", "ixz", "iyz"):  # the harness's vehicles have principal axes along the body axes
        el = mb.find(tag)
        if el is not None:
            el.text = " 0 "
    planet = root.find("planet")
    if planet is None:
        raise PlantBuildError(f"{path}: plant.aircraft: the file lacks <planet> (see fixtures/jsbsim/table1_quad.xml)")
    radius = planet.find("equatorial_radius")
    gm = planet.find("GM")
    if radius is None or gm is None or radius.get("unit") != "M":
        raise PlantBuildError(f'{path}: plant.aircraft: <planet> needs <equatorial_radius unit="M"> and <GM>')
    try:
        r_m = float(radius.text or "")
    except ValueError:
        raise PlantBuildError(f"{path}: plant.aircraft: planet/equatorial_radius is not a number") from None
    gm.text, gm.attrib["unit"] = f" {params.gravity_mps2 * r_m * r_m / FT_M**3!r} ", "FT3/SEC2"
    written["planet_radius_m"] = r_m
    return tree, written


class _Log:
    """Collects JSBSim's warnings and errors (instead of its console), to name them on failure."""

    def __init__(self, jsbsim: Any) -> None:
        outer = self

        class Logger(jsbsim.FGLogger):  # type: ignore[misc, name-defined]
            def __init__(self) -> None:
                super().__init__()
                self.level = 0
                self.parts: list[str] = []

            def set_level(self, level: Any) -> None:
                self.level = int(level)
                self.parts = []

            def file_location(self, filename: str, line: int) -> None:
                self.parts.append(f"{filename}:{line}: ")

            def message(self, message: str) -> None:
                self.parts.append(message)

            def format(self, format: Any) -> None:
                pass

            def flush(self) -> None:
                if self.level >= int(jsbsim.LogLevel.ERROR):
                    outer.errors.append("".join(self.parts).strip())

        self.errors: list[str] = []
        self.logger = Logger()


class JSBSimPlant:
    """JSBSim's 6-DOF behind the rate loop and mixer; state in, state out in our 13-state (ENU/FLU)."""

    name = "jsbsim"

    def __init__(self, params: VehicleParams, config: JSBSimConfig | None = None) -> None:
        import jsbsim  # the `sim` extra (ImportError: make_plant names it)

        self.params = params
        self.config = config or JSBSimConfig()
        self.aircraft_path = model_file(self.config.aircraft, "jsbsim", ".xml")
        tree, self.written = prepare_aircraft(self.aircraft_path, params)
        log = _Log(jsbsim)
        jsbsim.set_logger(log.logger)
        jsbsim.FGJSBBase().debug_lvl = 0
        self.fdm = jsbsim.FGFDMExec(None)
        stem = self.aircraft_path.stem
        with tempfile.TemporaryDirectory(prefix="sampi-jsbsim-") as tmp:
            tree.write(Path(tmp) / f"{stem}.xml", encoding="utf-8", xml_declaration=True)
            try:
                ok = self.fdm.load_model_with_paths(stem, tmp, tmp, tmp, False)
            except Exception as e:  # JSBSim raises its own errors for malformed models
                log.errors.append(str(e))
                ok = False
        if not ok:
            why = "; ".join(e for e in log.errors if e) or "JSBSim could not load it"
            raise PlantBuildError(f"{self.aircraft_path}: plant.aircraft: JSBSim refused the aircraft: {why}")
        self.jsbsim_version = str(jsbsim.__version__)
        pm = self.fdm.get_property_manager()

        def node(name: str) -> Any:
            n = pm.get_node(name, True)
            assert n is not None
            return n

        self._rotor = [node(f"external_reactions/{r}/magnitude") for r in ROTORS]
        self._yaw = [node(f"external_reactions/{r}_yaw/magnitude-lbsft") for r in ROTORS]
        self._wind = [node(f"atmosphere/wind-{a}-fps") for a in ("north", "east", "down")]
        self._dist_f = [node(f"external_reactions/disturbance/{a}") for a in "xyz"]
        self._dist_m = [node(f"external_reactions/disturbance_moment/{a}") for a in "lmn"]
        self._ecef = [node(f"position/ecef-{a}-ft") for a in "xyz"]
        self._ecef_vel = [node(f"velocities/ecef-{a}-fps") for a in "xyz"]
        self._pqr = [node(f"velocities/{a}-rad_sec") for a in "pqr"]
        self._att = [node(f"attitude/{a}-rad") for a in ("phi", "theta", "psi")]
        self._att += [node("position/lat-gc-rad"), node("position/long-gc-rad")]
        node("external_reactions/disturbance/magnitude").set_double_value(1.0)
        node("external_reactions/disturbance_moment/magnitude-lbsft").set_double_value(1.0)
        for axis, d in zip("xyz", params.drag_n_per_mps, strict=True):
            self.fdm[f"sampi/drag-{axis}-n_per_mps"] = d
        self.front = RateFrontEnd(self.config.rate_gains, params)
        self._yaw_per_n = ROTOR_SPIN * params.torque_constant_m / NM_PER_LBFFT  # FRD z moment, lbf ft per N
        self._motor_cmd = np.zeros(4)
        self._dt = 0.0
        self._p0 = np.zeros(3)
        self._ecef0 = np.zeros(3)
        self._x = np.zeros(13)

    # --- frames ------------------------------------------------------------------------------------

    def _read_state(self) -> Array:
        ecef = np.array([n.get_double_value() for n in self._ecef]) * FT_M
        vel = np.array([n.get_double_value() for n in self._ecef_vel]) * FT_M
        phi, theta, psi, lat, lon = (n.get_double_value() for n in self._att)
        r_wb = A_ENU_ECEF @ _r_ecef_ned(lat, lon) @ _r_ned_frd(phi, theta, psi) @ F_FRD_FLU
        x = np.empty(13)
        x[0:3] = self._p0 + A_ENU_ECEF @ (ecef - self._ecef0)
        x[3:6] = A_ENU_ECEF @ vel
        x[6:10] = quat_from_rot(r_wb)
        x[10:13] = F_FRD_FLU @ np.array([n.get_double_value() for n in self._pqr])
        return x

    def _set_forces(self, thrusts_n: Array, effect: Effect) -> None:
        for n, t in zip(self._rotor, thrusts_n, strict=True):
            n.set_double_value(float(t) / N_PER_LBF)
        for n, m in zip(self._yaw, self._yaw_per_n * thrusts_n, strict=True):
            n.set_double_value(float(m))
        air = effect.air_vel_w_mps
        for n, v in zip(self._wind, (air[1], air[0], -air[2]), strict=True):
            n.set_double_value(float(v) / FT_M)
        for n, v in zip(self._dist_f, F_FRD_FLU @ effect.force_b_n, strict=True):
            n.set_double_value(float(v) / N_PER_LBF)
        for n, v in zip(self._dist_m, F_FRD_FLU @ effect.torque_b_nm, strict=True):
            n.set_double_value(float(v) / NM_PER_LBFFT)

    # --- the Plant protocol --------------------------------------------------------------------------

    @property
    def state(self) -> Array:
        return self._x.copy()

    @property
    def motor_thrusts_n(self) -> Array:
        return self.params.thrust_from_command(self._motor_cmd)

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        """Start JSBSim at `state` (13-state, ENU/FLU) with the motors at motor_thrusts_n (4,), N
        (default: hover thrust)."""
        x = np.asarray(state, dtype=float)
        fdm = self.fdm
        # R_NED<-FRD from R_ENU<-FLU: NED = M ENU with M the axis swap (north, east, down) = (y, x, -z)
        m = M_NED_ENU
        r_ned_frd = m @ quat_to_rot(x[6:10]) @ F_FRD_FLU
        phi = math.atan2(r_ned_frd[2, 1], r_ned_frd[2, 2])
        theta = -math.asin(max(-1.0, min(1.0, r_ned_frd[2, 0])))
        psi = math.atan2(r_ned_frd[1, 0], r_ned_frd[0, 0])
        v_ned = m @ x[3:6]
        pqr = F_FRD_FLU @ x[10:13]
        ic = {
            "ic/lat-gc-deg": 0.0, "ic/long-gc-deg": 0.0, "ic/terrain-elevation-ft": 0.0,
            "ic/h-sl-ft": x[2] / FT_M,
            "ic/phi-rad": phi, "ic/theta-rad": theta, "ic/psi-true-rad": psi,
            "ic/vn-fps": v_ned[0] / FT_M, "ic/ve-fps": v_ned[1] / FT_M, "ic/vd-fps": v_ned[2] / FT_M,
            "ic/p-rad_sec": pqr[0], "ic/q-rad_sec": pqr[1], "ic/r-rad_sec": pqr[2],
        }  # fmt: skip
        for k, v in ic.items():
            fdm[k] = float(v)
        turb = self.config.turbulence
        if turb is not None:
            fdm["atmosphere/randomseed"] = turb.seed
            fdm["atmosphere/turb-type"] = TURB_TYPE[turb.model]
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = turb.w20_mps() / FT_M
            fdm["atmosphere/turbulence/milspec/severity"] = turb.poe_index()
        else:
            fdm["atmosphere/turb-type"] = 0
        thrusts = np.full(4, self.params.hover_thrust_n / 4.0) if motor_thrusts_n is None else motor_thrusts_n
        self._motor_cmd = self.params.command_from_thrust(thrusts)
        # the forces are in place before run_ic, so that JSBSim's multistep integrators start from
        # the hover derivatives and not from free fall
        self._set_forces(self.motor_thrusts_n, Effect())
        if not fdm.run_ic():
            raise RuntimeError("JSBSim refused the initial conditions")
        self._p0 = x[0:3].copy()
        self._p0[2] = 0.0  # the altitude is JSBSim's own (h-sl), carried by the ECEF radius
        self._ecef0 = np.array([n.get_double_value() for n in self._ecef]) * FT_M
        self._ecef0[0] -= x[2]  # the ECEF point of the ENU origin's height: x_ecef = R + h
        self.front.reset()
        self._x = self._read_state()

    def info(self) -> dict[str, object]:
        t = self.config.turbulence
        turb = None if t is None else {**t.model_dump(), "w20_mps": t.w20_mps(), "jsbsim_severity_index": t.poe_index()}
        return {
            "type": self.name, "vehicle": self.params.name, "aircraft_file": str(self.aircraft_path),
            "jsbsim": self.jsbsim_version, "written_to_aircraft": self.written, "turbulence": turb,
        }  # fmt: skip

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        if dt_s != self._dt:
            self.fdm.set_dt(dt_s)
            self._dt = dt_s
        motor_sp = self.front.motor_thrusts(command, self._x[10:13], dt_s)
        cmd_sp = self.params.command_from_thrust(motor_sp)
        self._motor_cmd = self._motor_cmd + lag_alpha(dt_s, self.params.motor_tau_s) * (cmd_sp - self._motor_cmd)
        self._set_forces(self.motor_thrusts_n, effect)
        self.fdm.run()
        self._x = self._read_state()
