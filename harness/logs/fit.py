"""Identify the vehicle from a flight (a ULog or a sampi run folder) by least squares, and check
the result on a held-out segment.

The data: the segment's airborne part (NEAR_GROUND_M above the ground, LogSeries.ground_z_m), the
first FIT_FRACTION of it to fit, the rest held out. The translational model, in the body frame
at the midpoints of consecutive velocity samples (a = dv/dt there):

    R^T (a + g e_z) = k U e_z - (D / m) R^T v          (FLU; D = diag(drag), per body axis)

U is the thrust input: a run folder's motor thrusts (N, as the plant produced them); a ULog's
normalized collective command through a first-order motor lag (tau) and, where the thrust map is
given (--vehicle), through the map (N). Then k = 1/m (a run; a ULog with the thrust map) and the
mass follows; with the mass given instead (`assume="mass"`), k m is the thrust map's scale; with
neither, only the thrust per unit command per kilogram and the hover thrust (g / k, PX4's linear
thrust model) are identifiable, and the mass is not. x, y and z are separate linear fits.
tau (a ULog) is the minimum of the z fit's residual over a grid (the profile); a run's from its
motors: M(t + dt) - C = e^(-dt/tau) (M - C). The rate loop: a first-order lag from the rate
setpoint to the measured rate, per axis, fitted by its output error (no vehicle field: reported).

Uncertainties are one standard deviation from the least-squares covariance, inflated by
sqrt(n / n_eff) for the residuals' lag-1 autocorrelation rho (n_eff = n (1 - rho) / (1 + rho)),
and from the curvature of the residual at a profile's minimum. A parameter the data cannot pin
down (no excitation, a minimum at the edge of the search) is reported as not identifiable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.core import Array, VehicleParams, quat_to_rot
from harness.logs import LogError
from harness.logs.judge import Segment, choose_segment, hover_thrust_info
from harness.logs.replay import NEAR_GROUND_M, replay
from harness.logs.series import LogSeries
from harness.mavlink import frames

FIT_FRACTION = 0.7
TAU_GRID_S = np.geomspace(0.005, 0.5, 41)
RATE_TAU_GRID_S = np.geomspace(0.005, 1.0, 47)
LAG_HZ = 500  # the grid the lags are filtered on
MIN_EXCITATION_MPS = 0.1  # a drag axis needs this rms body velocity to be identified
CHECK_WINDOW_S = 1.0


@dataclass
class Estimate:
    """One identified quantity: value +- sigma (1 sd) in unit; residual says how well the model
    fitted; value None when not identifiable (note says why)."""

    name: str
    value: float | None
    sigma: float | None
    unit: str
    residual: str = ""
    note: str = ""
    given: bool = False  # not fitted: taken as known (note says from what)

    def text(self, digits: int = 5) -> str:
        if self.value is None:
            return f"{'not fitted' if self.given else 'not identifiable'}: {self.note}"
        s = f"{self.value:.{digits}g}" + (f" +- {self.sigma:.2g}" if self.sigma is not None else "") + f" {self.unit}"
        return s + (f" ({self.residual})" if self.residual else "") + (f"; {self.note}" if self.note else "")


@dataclass
class FitResult:
    source: str
    segment: Segment
    fit_span_s: tuple[float, float]
    held_out_s: tuple[float, float]
    base: VehicleParams
    base_from: str
    fitted: VehicleParams
    estimates: dict[str, Estimate]
    thrust_input: str
    check: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _ls(a: Array, y: Array) -> tuple[Array, Array, float, Array]:
    """Linear least squares y ~ A theta: (theta (p,), covariance (p, p), residual rms, residuals
    (n,)), the covariance inflated for the residuals' lag-1 autocorrelation."""
    theta = np.asarray(np.linalg.lstsq(a, y, rcond=None)[0], dtype=float)
    r = y - a @ theta
    n, p = a.shape
    s2 = float(r @ r) / max(n - p, 1)
    try:
        cov = s2 * np.linalg.inv(a.T @ a)
    except np.linalg.LinAlgError:
        cov = np.full((p, p), np.inf)
    return theta, cov * _inflation(r), float(np.sqrt(np.mean(r * r))), r


def _inflation(r: Array) -> float:
    """n / n_eff for residuals r: (1 + rho) / (1 - rho), rho their lag-1 autocorrelation in [0, 0.99]."""
    if len(r) < 3 or not np.any(r):
        return 1.0
    rho = float(np.clip(np.dot(r[1:], r[:-1]) / np.dot(r, r), 0.0, 0.99))
    return (1 + rho) / (1 - rho)


def lag(t_s: Array, u: Array, tau_s: float, x0: float) -> Array:
    """A first-order lag of a held input u (n,) sampled at the uniform times t_s (n,): x' = (u - x) / tau."""
    if len(t_s) < 2:
        return np.full(len(t_s), x0)
    a = math.exp(-(t_s[1] - t_s[0]) / tau_s)
    out = np.empty(len(u))
    x = x0
    b = 1.0 - a
    for i, ui in enumerate(u.tolist()):
        out[i] = x
        x = a * x + b * ui
    return out


def _profile_min(grid: Array, rss: Array) -> tuple[float, float | None, bool]:
    """The minimum of a residual profile over a log grid: (argmin refined by a parabola in log tau,
    the curvature d2(rss)/dtau2 there or None, interior?)."""
    i = int(np.argmin(rss))
    if i in (0, len(grid) - 1):
        return float(grid[i]), None, False
    x = np.log(grid[i - 1 : i + 2])
    c2, c1, _ = np.polyfit(x, rss[i - 1 : i + 2], 2)
    if c2 <= 0:
        return float(grid[i]), None, True
    lx = -c1 / (2 * c2)
    tau = float(math.exp(lx))
    # d2 rss / d tau2 = (d2 rss / dx2) / tau^2 at a minimum (x = log tau)
    return tau, float(2 * c2 / tau**2), True


@dataclass
class _Samples:
    t: Array  # (n,) midpoints, log time
    b: Array  # (n, 3) R^T (a + g e_z)
    vb: Array  # (n, 3) R^T v
    span: tuple[float, float]


def _samples(series: LogSeries, t0: float, t1: float, ground: float, g: float) -> _Samples:
    vel = series.vel_w_mps
    m = (vel.t_s >= t0) & (vel.t_s <= t1)
    t, v = vel.t_s[m], vel.v[m]
    if len(t) < 10:
        raise LogError(f"{series.source}: fewer than 10 velocity samples in log time {t0:.2f}-{t1:.2f} s")
    dt = np.diff(t)
    ok = dt > 0
    tm = 0.5 * (t[1:] + t[:-1])[ok]
    acc = (np.diff(v, axis=0)[ok]) / dt[ok][:, None]
    vm = 0.5 * (v[1:] + v[:-1])[ok]
    z = series.pos_w_m.interp(tm)[:, 2]
    keep = z > ground + NEAR_GROUND_M
    tm, acc, vm = tm[keep], acc[keep], vm[keep]
    q = series.q_wb.quat_interp(tm)
    r = np.array([quat_to_rot(qi) for qi in q])  # (n, 3, 3)
    b = np.einsum("nji,nj->ni", r, acc + np.array([0.0, 0.0, g]))
    vb = np.einsum("nji,nj->ni", r, vm)
    good = np.isfinite(b).all(axis=1) & np.isfinite(vb).all(axis=1)
    return _Samples(tm[good], b[good], vb[good], (t0, t1))


def _drag_axis(s: _Samples, axis: int, mass: float | None, sigma_mass: float | None) -> Estimate:
    x, y = -s.vb[:, axis : axis + 1], s.b[:, axis]
    name = "xyz"[axis]
    excitation = float(np.sqrt(np.mean(x * x)))
    if excitation < MIN_EXCITATION_MPS:
        return Estimate(f"drag_{name}", None, None, "N/(m/s)",
                        note=f"the body {name} speed was {excitation:.3f} m/s rms (< {MIN_EXCITATION_MPS} m/s)")
    theta, cov, rms, _ = _ls(x, y)
    dm, sdm = float(theta[0]), float(math.sqrt(cov[0, 0]))
    res = f"residual rms {rms:.3g} m/s^2, {len(y)} samples"
    if mass is None:
        return Estimate(f"drag_{name}", None, None, "N/(m/s)", residual=res,
                        note=f"drag / mass = {dm:.4g} +- {sdm:.2g} 1/s; the mass is not identified")  # fmt: skip
    sm = sigma_mass or 0.0
    sigma = math.sqrt((mass * sdm) ** 2 + (dm * sm) ** 2)
    return Estimate(f"drag_{name}", dm * mass, sigma, "N/(m/s)", residual=res)


def _thrust_fit(s: _Samples, u: Array) -> tuple[Array, Array, float, Array]:
    """The body-z fit: b_z = k U - (d_z / m) v_bz -> (theta [k, d_z/m], covariance, rms, residuals)."""
    a = np.column_stack([u, -s.vb[:, 2]])
    return _ls(a, s.b[:, 2])


def _thrust_input_ulog(series: LogSeries, s: _Samples, tau: float, vehicle: VehicleParams | None) -> Array:
    """The lagged normalized collective at the samples' times, through the thrust map when given."""
    sig = series.thrust_sp_norm
    assert sig is not None
    t0 = s.span[0] - 1.0
    grid = np.arange(t0, s.span[1] + 1.0 / LAG_HZ, 1.0 / LAG_HZ)
    u = np.nan_to_num(sig.hold(grid)[:, 0], nan=0.0)
    x = lag(grid, u, tau, float(u[0]))
    xs = np.interp(s.t, grid, x)
    if vehicle is None:
        return xs
    return frames.normalized_to_thrust_n(xs, vehicle)


def rate_loop(series: LogSeries, t0: float, t1: float) -> dict[str, Estimate]:
    """The first-order time constant from the rate setpoint to the measured rate, per axis."""
    out: dict[str, Estimate] = {}
    names = ("roll", "pitch", "yaw")
    if series.rate_sp_b_radps is None or series.rate_b_radps is None:
        why = series.missing.get("rate setpoint") or series.missing.get("body rates") or "no rates"
        for n in names:
            out[f"rate_tau_{n}"] = Estimate(f"rate_tau_{n}", None, None, "s", note=f"the log lacks {why}")
        return out
    grid = np.arange(t0, t1, 1.0 / 200)
    sp = series.rate_sp_b_radps.hold(grid)
    w = series.rate_b_radps.interp(grid)
    ok = np.asarray(np.isfinite(sp).all(axis=1) & np.isfinite(w).all(axis=1))
    if ok.sum() < 100:
        for n in names:
            out[f"rate_tau_{n}"] = Estimate(f"rate_tau_{n}", None, None, "s", note="fewer than 0.5 s of rates")
        return out
    first = int(np.argmax(ok))
    last = len(ok) - int(np.argmax(ok[::-1]))
    grid, sp, w = grid[first:last], np.nan_to_num(sp[first:last]), np.nan_to_num(w[first:last])
    for j, n in enumerate(names):
        rss = np.array([np.sum((lag(grid, sp[:, j], tau, float(w[0, j])) - w[:, j]) ** 2) for tau in RATE_TAU_GRID_S])
        tau, curv, interior = _profile_min(RATE_TAU_GRID_S, rss)
        resid = lag(grid, sp[:, j], tau, float(w[0, j])) - w[:, j]
        vaf = 1.0 - float(np.var(resid) / np.var(w[:, j])) if np.var(w[:, j]) > 0 else float("nan")
        res = f"output error rms {math.sqrt(np.mean(resid**2)):.3g} rad/s, variance accounted for {100 * vaf:.0f} %"
        if not interior:
            note = f"the best lag is at the edge of the search ({tau:.3g} s)"
            out[f"rate_tau_{n}"] = Estimate(f"rate_tau_{n}", None, None, "s", residual=res, note=note)
            continue
        sigma = _curvature_sigma(resid, curv, n_params=1)
        out[f"rate_tau_{n}"] = Estimate(f"rate_tau_{n}", tau, sigma, "s", residual=res)
    return out


def _curvature_sigma(resid: Array, curv: float | None, n_params: int) -> float | None:
    """sd of a profile's parameter: var = s^2 / (curvature / 2), inflated for autocorrelation."""
    if curv is None or curv <= 0:
        return None
    s2 = float(resid @ resid) / max(len(resid) - n_params, 1)
    return math.sqrt(s2 / (curv / 2) * _inflation(resid))


def fit_vehicle(series: LogSeries, base: VehicleParams, base_from: str, vehicle_given: bool, assume: str,
                segment: str = "auto", name: str | None = None, check: bool = True) -> FitResult:  # fmt: skip
    """Fit, write nothing. assume: "thrust_map" (the base's thrust map is the vehicle's; the mass
    is fitted) or "mass" (the base's mass is; the thrust map's scale is fitted); without a given
    vehicle (vehicle_given False) a ULog identifies neither. Raises LogError."""
    if assume not in ("thrust_map", "mass"):
        raise LogError(f"--assume {assume}: must be thrust_map or mass")
    seg = choose_segment(series, segment)
    g = base.gravity_mps2
    ground = series.ground_z_m
    z = series.pos_w_m.interp(series.pos_w_m.t_s)
    t_pos = series.pos_w_m.t_s
    inside = (t_pos >= seg.t0_s) & (t_pos <= seg.t1_s) & (z[:, 2] > ground + NEAR_GROUND_M)
    if inside.sum() < 20:
        raise LogError(f"{series.source}: {seg.label} has no airborne part to fit (the vehicle stays within "
                       f"{NEAR_GROUND_M} m of its lowest point)")  # fmt: skip
    a0, a1 = float(series.pos_w_m.t_s[inside][0]), float(series.pos_w_m.t_s[inside][-1])
    split = a0 + FIT_FRACTION * (a1 - a0)
    s = _samples(series, a0, split, ground, g)
    notes: list[str] = []
    est: dict[str, Estimate] = {}
    if series.kind == "run":
        if series.motors_n is None:
            raise LogError(f"{series.source}: trajectory.csv has no motor thrusts (m1_n..m4_n) to fit the thrust with")
        u = series.motors_n.interp(s.t).sum(axis=1)
        thrust_input = "the motor thrusts (N, trajectory.csv m1_n..m4_n)"
        est["motor_tau_s"] = _motor_tau_run(series, a0, split)
        mass_known = False
        units = "N"
    else:
        if series.thrust_sp_norm is None:
            raise LogError(f"{series.source}: the log has no thrust setpoint ({series.missing.get('thrust setpoint')})")
        mapped = base if vehicle_given else None
        rss = []
        for tau in TAU_GRID_S:
            _, _, rms, _ = _thrust_fit(s, _thrust_input_ulog(series, s, float(tau), mapped))
            rss.append(rms * rms * len(s.t))
        tau, curv, interior = _profile_min(TAU_GRID_S, np.array(rss))
        u = _thrust_input_ulog(series, s, tau, mapped)
        _, _, _, resid = _thrust_fit(s, u)
        if interior:
            est["motor_tau_s"] = Estimate("motor_tau_s", tau, _curvature_sigma(resid, curv, 3), "s",
                                          residual="the body-z fit's profile minimum")  # fmt: skip
        else:
            note = f"the body-z residual is smallest at the edge of the search ({tau:.3g} s)"
            est["motor_tau_s"] = Estimate("motor_tau_s", None, None, "s", note=note)
        thrust_input = (f"{series.thrust_sp_norm.source} through a first-order motor lag"
                        + (f" and {base.name}'s thrust map (N)" if vehicle_given else " (normalized)"))  # fmt: skip
        mass_known = vehicle_given and assume == "mass"
        units = "N" if vehicle_given else "normalized"
    theta, cov, rms, _ = _thrust_fit(s, u)
    k, sk = float(theta[0]), float(math.sqrt(cov[0, 0]))
    res = f"body-z residual rms {rms:.3g} m/s^2, {len(s.t)} samples"
    mass: float | None
    sigma_mass: float | None
    thrust_scale = 1.0
    if units == "N" and not mass_known:
        mass, sigma_mass = 1.0 / k, sk / k**2
        est["mass_kg"] = Estimate("mass_kg", mass, sigma_mass, "kg", residual=res,
                                  note="" if series.kind == "run" else f"with {base.name}'s thrust map")  # fmt: skip
        if series.kind == "run":
            est["thrust_scale"] = Estimate("thrust_scale", None, None, "", note="a run's motor thrusts are in newtons "
                                           "already (the plant's own map): the map's scale is not in them")  # fmt: skip
        else:
            est["thrust_scale"] = Estimate("thrust_scale", None, None, "", note=f"{base.name}'s thrust map taken as "
                                           "known (--assume thrust_map)", given=True)  # fmt: skip
    elif units == "N":
        mass, sigma_mass = base.mass_kg, None
        thrust_scale = k * base.mass_kg
        est["thrust_scale"] = Estimate("thrust_scale", thrust_scale, sk * base.mass_kg, f"x {base.name}'s thrust map",
                                       residual=res)  # fmt: skip
        note = f"{base.name}'s {base.mass_kg} kg taken as known (--assume mass)"
        est["mass_kg"] = Estimate("mass_kg", None, None, "kg", note=note, given=True)
    else:
        mass = sigma_mass = None
        est["thrust_per_command"] = Estimate("thrust_per_command", k, sk, "m/s^2 per unit command (thrust / mass)",
                                             residual=res)  # fmt: skip
        est["mass_kg"] = Estimate("mass_kg", None, None, "kg", note="needs a thrust map (pass --vehicle V): the log's "
                                  "commands are normalized, so thrust and mass are known only as their ratio")
    # hover thrust: the normalized command holding m g
    if units == "normalized":
        est["hover_thrust"] = Estimate("hover_thrust", g / k, g * sk / k**2, "normalized",
                                       note="PX4's linear thrust model (THR_MDL_FAC 0)")  # fmt: skip
    else:
        m_h = mass if mass is not None else base.mass_kg
        scaled = _scaled(base, thrust_scale)
        h = frames.hover_thrust_normalized(scaled.model_copy(update={"mass_kg": m_h}))
        sm = sigma_mass if sigma_mass is not None else (m_h * sk / k if mass_known else 0.0)
        dh = abs(frames.hover_thrust_normalized(scaled.model_copy(update={"mass_kg": m_h + sm})) - h) if sm else None
        est["hover_thrust"] = Estimate("hover_thrust", h, dh, "normalized", note=f"with the thrust map of {base.name}"
                                       + (f" x {thrust_scale:.4g}" if thrust_scale != 1.0 else ""))  # fmt: skip
    if units == "normalized":
        m_file = base.mass_kg
        notes.append(f"mass not identified: {base.name}'s {m_file} kg kept, the thrust map made linear so that "
                     f"thrust / mass is the fitted {k:.4g} m/s^2 per unit command")  # fmt: skip
    m_for_drag = mass if mass is not None else (base.mass_kg if units == "normalized" else None)
    for axis in range(3):
        if axis < 2:
            est[f"drag_{'xyz'[axis]}"] = _drag_axis(s, axis, m_for_drag, sigma_mass)
        else:
            dm, sdm = float(theta[1]), float(math.sqrt(cov[1, 1]))
            ex = float(np.sqrt(np.mean(s.vb[:, 2] ** 2)))
            if ex < MIN_EXCITATION_MPS:
                est["drag_z"] = Estimate("drag_z", None, None, "N/(m/s)",
                                         note=f"the body z speed was {ex:.3f} m/s rms (< {MIN_EXCITATION_MPS} m/s)")
            elif m_for_drag is None:
                est["drag_z"] = Estimate("drag_z", None, None, "N/(m/s)", residual=res,
                                         note=f"drag / mass = {dm:.4g} +- {sdm:.2g} 1/s")  # fmt: skip
            else:
                ms = sigma_mass or 0.0
                est["drag_z"] = Estimate("drag_z", dm * m_for_drag, math.sqrt((m_for_drag * sdm) ** 2 + (dm * ms) ** 2),
                                         "N/(m/s)", residual=res)  # fmt: skip
    est.update(rate_loop(series, a0, split))
    fitted = _fitted_vehicle(base, est, thrust_scale, k if units == "normalized" else None, name, notes)
    result = FitResult(series.source, seg, (a0, split), (split, a1), base, base_from, fitted, est, thrust_input,
                       notes=notes)  # fmt: skip
    if check:
        result.check = held_out_check(series, base, fitted, Segment("window", split, a1))
    return result


def _motor_tau_run(series: LogSeries, t0: float, t1: float) -> Estimate:
    """A run's motor lag from its rows: M_{k+1} - C_k = a (M_k - C_k), a = e^(-dt / tau)."""
    assert series.motors_n is not None and series.thrust_sp_n is not None
    t = series.motors_n.t_s
    m = (t >= t0) & (t <= t1)
    msum = series.motors_n.v[m].sum(axis=1)
    c = series.thrust_sp_n.v[m, 0]
    dt = float(np.median(np.diff(t[m])))
    x, y = (msum[:-1] - c[:-1])[:, None], msum[1:] - c[:-1]
    if float(np.sqrt(np.mean(x * x))) < 1e-6:
        return Estimate("motor_tau_s", None, None, "s", note="the motors never lagged their command")
    theta, cov, rms, _ = _ls(x, y)
    a, sa = float(theta[0]), float(math.sqrt(cov[0, 0]))
    if not 0 < a < 1:
        return Estimate("motor_tau_s", None, None, "s", note=f"the motors' step factor {a:.4g} is no first-order lag")
    tau = -dt / math.log(a)
    return Estimate("motor_tau_s", tau, dt * sa / (a * math.log(a) ** 2), "s",
                    residual=f"residual rms {rms:.3g} N, {len(y)} rows")  # fmt: skip


def _scaled(base: VehicleParams, scale: float) -> VehicleParams:
    if scale == 1.0:
        return base
    c2, c1, c0 = base.thrust_map
    return base.model_copy(update={"thrust_map": (c2 * scale, c1 * scale, c0 * scale),
                                   "motor_thrust_max_n": base.motor_thrust_max_n * scale})  # fmt: skip


def _fitted_vehicle(base: VehicleParams, est: dict[str, Estimate], thrust_scale: float, k_norm: float | None,
                    name: str | None, notes: list[str]) -> VehicleParams:  # fmt: skip
    upd: dict[str, Any] = {"name": name or f"{base.name}_fit"}
    v = _scaled(base, thrust_scale)
    if k_norm is not None:  # no thrust map: a linear one that gives the fitted thrust / mass
        c1 = k_norm * base.mass_kg / 4.0
        v = v.model_copy(update={"thrust_map": (0.0, c1, 0.0), "motor_thrust_max_n": c1, "motor_thrust_min_n": 0.0})
    m = est.get("mass_kg")
    if m is not None and m.value is not None:
        upd["mass_kg"] = m.value
    drag = list(base.drag_n_per_mps)
    for i, axis in enumerate("xyz"):
        e = est.get(f"drag_{axis}")
        if e is not None and e.value is not None:
            if e.value < 0:
                notes.append(f"drag {axis} fitted negative ({e.value:.3g} N/(m/s)): written as 0")
            drag[i] = max(0.0, e.value)
    upd["drag_n_per_mps"] = tuple(drag)
    tau = est.get("motor_tau_s")
    if tau is not None and tau.value is not None:
        upd["motor_tau_s"] = tau.value
    return VehicleParams.model_validate({**v.model_dump(), **upd})


def held_out_check(series: LogSeries, base: VehicleParams, fitted: VehicleParams, held: Segment) -> dict[str, Any]:
    """px4_like replays of the held-out segment (CHECK_WINDOW_S windows) with the base and the
    fitted vehicle: the median position error at the windows' ends, before and after."""
    out: dict[str, Any] = {"plant": "px4_like", "window_s": CHECK_WINDOW_S, "segment_s": [held.t0_s, held.t1_s]}
    if series.rate_sp_b_radps is None:
        out["rates"] = "the measured body rates as the rate command (the run has no commanded rates)"
    try:
        before = replay(series, "px4_like", base, held, lengths_s=(CHECK_WINDOW_S,))
        after = replay(series, "px4_like", fitted, held, lengths_s=(CHECK_WINDOW_S,))
    except LogError as e:
        out["error"] = str(e)
        return out
    sb, sa = before.stats(CHECK_WINDOW_S), after.stats(CHECK_WINDOW_S)
    if not sb.get("windows"):
        out["error"] = "no replay window fits in the held-out segment"
        return out
    out.update({
        "windows": sb["windows"],
        "before_pos_err_m_median": sb["pos_err_m_median"], "after_pos_err_m_median": sa["pos_err_m_median"],
        "before_att_err_deg_median": sb["att_err_deg_median"], "after_att_err_deg_median": sa["att_err_deg_median"],
        "constant_velocity_pos_err_m_median": sb["cv_pos_err_m_median"],
    })  # fmt: skip
    out["better"] = bool(sa["pos_err_m_median"] < sb["pos_err_m_median"])
    if not out["better"]:
        change = 100 * (sa["pos_err_m_median"] / sb["pos_err_m_median"] - 1)
        diffs = _differences(base, fitted)
        out["why_not"] = (
            f"{change:+.1f} %: the base vehicle predicts this segment as well as the fitted one"
            + (f" (the fit changed {diffs})" if diffs else " (the fit changed nothing by more than 1 %)")
            + "; what is left is what neither file holds: the rate loop, the motors' start at hover, the setpoints' "
            "timing, effects the model lacks"
        )
    return out


def _differences(base: VehicleParams, fitted: VehicleParams) -> str:
    """The fields where the fitted vehicle differs from the base by more than 1 %."""
    out = []
    a, b = base.model_dump(), fitted.model_dump()
    for key, va in a.items():
        vb = b[key]
        if key == "name" or va == vb:
            continue
        pairs = zip(va, vb, strict=True) if isinstance(va, tuple | list) else [(va, vb)]
        if any(abs(y - x) > 0.01 * max(abs(x), 1e-9) for x, y in pairs):
            out.append(f"{key} {va} -> {_round(vb)}")
    return ", ".join(out)


def _round(v: Any) -> Any:
    return tuple(round(x, 4) for x in v) if isinstance(v, tuple | list) else round(v, 4)


def hover_from_log(series: LogSeries, res: FitResult) -> dict[str, Any]:
    """The log's own hover thrust over the fit span (hover_thrust_estimate, MPC_THR_HOVER then)."""
    return hover_thrust_info(series, *res.fit_span_s)


def vehicle_yaml(res: FitResult, log_hover: dict[str, Any], when: str) -> str:
    """The fitted vehicle file: every field, each fitted one with its value, uncertainty and
    residual in a comment; the base's fields marked as such."""
    v, est = res.fitted, res.estimates
    lines = [
        f"# Fitted by sampi fit-vehicle from {res.source} ({when}), {res.segment.label}:",
        f"# fit on log time {res.fit_span_s[0]:.2f}-{res.fit_span_s[1]:.2f} s, held out "
        f"{res.held_out_s[0]:.2f}-{res.held_out_s[1]:.2f} s. Base: {res.base.name} ({res.base_from}): a field not",
        "# fitted is the base's. +- is one standard deviation (least squares, inflated for the residuals'",
        f"# autocorrelation). Thrust input: {res.thrust_input}.",
        f"name: {v.name}",
    ]

    def field_line(key: str, value: str, comment: str) -> None:
        text = f"{key}: {value}"
        lines.append(text.ljust(max(42, len(text) + 2)) + f"# {comment}")

    def fmt(x: float) -> str:
        return f"{x:.6g}"

    m = est.get("mass_kg")
    field_line("mass_kg", fmt(v.mass_kg), f"fitted: {m.text()}" if m and m.value is not None else
               f"base ({m.text() if m else 'not fitted'})")  # fmt: skip
    field_line("inertia_kgm2", f"[{', '.join(fmt(x) for x in v.inertia_kgm2)}]", "base (not identified from a log)")
    drag = [est.get(f"drag_{a}") for a in "xyz"]
    dtext = "; ".join(f"{a} {e.text(3) if e else '-'}" for a, e in zip("xyz", drag, strict=True))
    field_line("drag_n_per_mps", f"[{', '.join(fmt(x) for x in v.drag_n_per_mps)}]", f"per axis: {dtext}")
    t = est.get("motor_tau_s")
    field_line("motor_tau_s", fmt(v.motor_tau_s), f"fitted: {t.text()}" if t and t.value is not None else
               f"base ({t.text() if t else 'not fitted'})")  # fmt: skip
    field_line("arm_length_m", fmt(v.arm_length_m), "base")
    field_line("torque_constant_m", fmt(v.torque_constant_m), "base")
    ts = est.get("thrust_scale") or est.get("thrust_per_command")
    field_line("thrust_map", f"[{', '.join(fmt(x) for x in v.thrust_map)}]",
               f"{ts.name}: {ts.text()}" if ts else "base")
    field_line("motor_thrust_min_n", fmt(v.motor_thrust_min_n), "base")
    field_line("motor_thrust_max_n", fmt(v.motor_thrust_max_n), "base (scaled with the thrust map)")
    field_line("gravity_mps2", fmt(v.gravity_mps2), "base")
    h = est.get("hover_thrust")
    lines.append(f"# hover thrust: {h.text() if h else '-'}; the log: " + (", ".join(
        f"{k} {val:.4g}" for k, val in log_hover.items()) or "no hover_thrust_estimate or MPC_THR_HOVER"))  # fmt: skip
    for axis in ("roll", "pitch", "yaw"):
        e = est.get(f"rate_tau_{axis}")
        lines.append(f"# rate loop {axis} (rate setpoint -> rate, first order; no vehicle field): "
                     f"{e.text() if e else '-'}")  # fmt: skip
    c = res.check
    if c.get("windows"):
        lines.append(f"# held-out check ({c['plant']} replay, {c['windows']} windows of {c['window_s']:g} s): median "
                     f"position error {c['before_pos_err_m_median']:.4g} m with {res.base.name}, "
                     f"{c['after_pos_err_m_median']:.4g} m fitted"
                     + ("" if c["better"] else f" - NOT better: {c['why_not']}"))  # fmt: skip
    elif c.get("error"):
        lines.append(f"# held-out check: not run ({c['error']})")
    lines += [f"# {n}" for n in res.notes]
    return "\n".join(lines) + "\n"
