"""Benchmarks (timings live here, never in tests).

`bench_controllers` times each controller's whole control step, `update()` as the runner calls
it (the observer, the reference states, the engine step with its host transfers), after a
warm-up, on a moving circle reference from a perturbed state; with `realtime_guidance`, sa_mppi
runs with its NMPC process beside it (paced to the wall clock, as in a realtime flight).
`engine_trace` / `compare_traces` compare engine steps on the CPU and on CUDA from one seed.
`bench_flight` times a whole simulated flight and where its time goes.
"""

from __future__ import annotations

import os
import platform
import resource
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.registry import CONTROLLERS, BuildContext
from harness.core import Array, VehicleParams, hover_state
from harness.scenario_io import load_vehicle
from harness.trajectories import CircleConfig, make_trajectory, ref_window

DEFAULT_CONTROLLERS = CONTROLLERS.names()
# In flight sa_mppi's guidance runs in its own process; `bench guidance` times its solve, and the
# step timed here is the control loop's own work (sampling around U_aux costs the same).
BENCH_OVERRIDES: dict[str, dict[str, object]] = {"sa_mppi": {"guidance": "off"}}
# the realtime case: the NMPC in its own process, competing for the same cores
REALTIME_OVERRIDES: dict[str, dict[str, object]] = {
    "sa_mppi": {"guidance": "on", "nmpc_guidance": {"mode": "realtime", "rate_hz": 50}}
}


@dataclass(frozen=True)
class StepTiming:
    controller: str
    device: str
    K: int | None
    L: int | None
    N: int | None
    steps: int
    median_ms: float
    p99_ms: float
    max_ms: float
    mean_ms: float
    engine_median_ms: float | None  # the Warp step alone: graph replay, transfers, sync
    engine_p99_ms: float | None
    buffers_mib: float | None  # the engine's device buffers
    peak_rss_mib: float  # the whole process, after this controller ran
    gpu_mempool_high_mib: float | None
    guidance: str = "off"  # "realtime": the NMPC process ran beside the timed steps
    paced: bool = False  # each step at its tick of the wall clock after a sleep (realtime guidance: always)
    cpu_threads: int | None = None  # the engine's CPU split
    launches: dict[str, bool] | None = None  # the engine's launch choices, resolved for the device


def _buffers_mib(ctrl: Any) -> float | None:
    fn = getattr(ctrl, "buffers_mib", None)
    return None if fn is None else float(fn())


def _engine_times(ctrl: Any, x: Array, ref: Any, steps: int) -> Array | None:
    parts = getattr(ctrl, "profile_parts", None)
    if parts is None:
        return None
    step = parts(x, ref)["engine_step"]
    out = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        out.append((time.perf_counter() - t0) * 1e3)
    return np.asarray(out)


def device_problem(device: str) -> str | None:
    """Why the Warp engine cannot run on `device` here (None: it can, or `device` is the CPU)."""
    if not device.startswith("cuda"):
        return None
    try:
        import warp as wp

        import controller.mppi_kernels  # noqa: F401  (Warp's init as the engine does it: no banner, no driver line)
    except ImportError as e:
        return f"Warp does not import here ({e}); install the project with its Warp dependency"
    try:
        wp.get_device(device)
    except (ValueError, RuntimeError) as e:
        count = wp.get_cuda_device_count()
        return f"{e} (CUDA devices on this machine: {count or 'none'})"
    return None


def _gpu_high_mib(device: str) -> float | None:
    """The device's memory pool high-water mark, MiB: the process's, never reset (None off CUDA or
    without a memory pool)."""
    return _mempool_mib(device, "high")


def _gpu_used_mib(device: str) -> float | None:
    """The device's memory pool in use now, MiB, after the frees still queued (None off CUDA or
    without a memory pool: then nothing in it counts)."""
    return _mempool_mib(device, "current")


def _mempool_mib(device: str, which: str) -> float | None:
    if not device.startswith("cuda"):
        return None
    import gc

    import warp as wp

    if not (wp.is_mempool_supported(device) and wp.is_mempool_enabled(device)):
        return None
    if which == "high":
        return float(wp.get_mempool_used_mem_high(device)) / 2**20
    gc.collect()
    wp.synchronize_device(device)
    return float(wp.get_mempool_used_mem_current(device)) / 2**20


def bench_controllers(
    device: str = "cpu",
    names: tuple[str, ...] = DEFAULT_CONTROLLERS,
    steps: int = 300,
    warmup: int = 30,
    params: VehicleParams | None = None,
    seed: int = 0,
    realtime_guidance: bool = False,
    launches: dict[str, bool] | None = None,
    paced: bool = False,
) -> list[StepTiming]:
    """realtime_guidance: sa_mppi with its NMPC process (REALTIME_OVERRIDES), the steps paced at
    the control rate on the wall clock and timed once the process publishes plans. paced: every
    controller's steps paced so, each started at its 10 ms tick after a sleep, as a realtime
    flight's (without it they run back to back). launches:
    launch choices (controller.mppi_launches.Launches fields) for the controllers with a Warp engine."""
    params = params or load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0))
    out: list[StepTiming] = []
    for name in names:
        entry = CONTROLLERS[name]
        rt = realtime_guidance and name in REALTIME_OVERRIDES
        overrides = REALTIME_OVERRIDES[name] if rt else BENCH_OVERRIDES.get(name, {})
        cfg = entry.config.model_validate({"type": name, **overrides, **_launch_fields(entry.config, launches)})
        ctrl = entry.build(cfg, BuildContext(params=params, control_dt_s=0.01, device=device, seed=seed))
        pos0, _, _ = traj.pos_vel_acc(0.0)
        x = hover_state(pos0 + np.array([0.05, -0.05, 0.02]))
        ctrl.reset(0.0, x)
        if rt:
            _wait_for_plans(ctrl, traj, x)
        times = []
        wall0 = time.monotonic()
        try:
            for k in range(warmup + steps):
                t = 0.01 * k
                if rt or paced:
                    time.sleep(max(0.0, wall0 + t - time.monotonic()))
                ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
                t0 = time.perf_counter()
                ctrl.update(t, x, ref)
                dt = time.perf_counter() - t0
                if k >= warmup:
                    times.append(dt * 1e3)
            info = ctrl.info()
        finally:
            ctrl.close()
        ms = np.asarray(times)
        eng = None if rt else _engine_times(ctrl, x, ref, steps)
        out.append(
            StepTiming(
                controller=name,
                device=device if name != "px4_pid" else "cpu",
                K=info.get("K"),  # type: ignore[arg-type]
                L=info.get("L"),  # type: ignore[arg-type]
                N=info.get("N"),  # type: ignore[arg-type]
                steps=steps,
                median_ms=float(np.median(ms)),
                p99_ms=float(np.percentile(ms, 99)),
                max_ms=float(ms.max()),
                mean_ms=float(ms.mean()),
                engine_median_ms=None if eng is None else float(np.median(eng)),
                engine_p99_ms=None if eng is None else float(np.percentile(eng, 99)),
                buffers_mib=_buffers_mib(ctrl),
                peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                gpu_mempool_high_mib=_gpu_high_mib(device),
                guidance="realtime" if rt else str(getattr(cfg, "guidance", "off")),
                paced=rt or paced,
                cpu_threads=getattr(getattr(ctrl, "engine", None), "cpu_threads", None),
                launches=_engine_launches(ctrl),
            )
        )
    return out


def _wait_for_plans(ctrl: Any, traj: Any, x: Array, timeout_s: float = 60.0) -> None:
    """Step the controller at the control rate until its guidance process publishes plans."""
    wall0 = time.monotonic()
    k = 0
    while ctrl.guidance.stats.used == 0 and time.monotonic() - wall0 < timeout_s:
        t = 0.01 * k
        time.sleep(max(0.0, wall0 + t - time.monotonic()))
        ctrl.update(t, x, ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s))
        k += 1
    ctrl.reset(0.0, x)


def engine_trace(device: str, name: str = "sa_mppi", steps: int = 5, seed: int = 0) -> dict[str, Array]:
    """`steps` engine steps from one seed and state: the samples, rollout costs, weights and
    outputs of each, to compare devices (Warp's CPU and CUDA RNG streams are the same)."""
    from controller.mppi import build_engine

    params = load_vehicle("table1")
    cfg = CONTROLLERS[name].config.model_validate({"type": name, **BENCH_OVERRIDES.get(name, {})})
    engine = build_engine(cfg, params, device, seed, 0.01)  # type: ignore[arg-type]
    x = hover_state(np.array([0.05, -0.05, 1.02]))
    n = engine.N + 1
    ref = engine.pva(np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
    out: dict[str, list[Array]] = {"samples": [], "costs": [], "weights": [], "out": []}
    for _ in range(steps):
        o = engine.step(x, ref, np.zeros(6), None)
        for key, value in engine.snapshot().items():
            out[key].append(value)
        out["out"].append(o)
    return {k: np.stack(v) for k, v in out.items()}


def compare_traces(a: dict[str, Array], b: dict[str, Array]) -> dict[str, float]:
    """Largest differences between two traces: samples (abs), costs (relative), the command
    (abs) and on how many steps the best sample is the same."""
    return {
        "samples_abs": float(np.abs(a["samples"] - b["samples"]).max()),
        "costs_rel": float((np.abs(a["costs"] - b["costs"]) / (np.abs(a["costs"]) + 1e-6)).max()),
        "command_abs": float(np.abs(a["out"][:, :7] - b["out"][:, :7]).max()),
        "same_best_sample_steps": float(np.sum(a["weights"].argmax(1) == b["weights"].argmax(1))),
        "steps": float(len(a["out"])),
    }


def machine() -> str:
    return f"{platform.node()} {platform.machine()} {platform.processor() or ''}".strip()


def as_dicts(rows: list[StepTiming]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


@dataclass(frozen=True)
class SolveTiming:
    solver: str
    solves: int
    median_ms: float
    p99_ms: float
    max_ms: float
    failures: int
    functions: str = ""  # gn: its model functions, "c" or "interpreted (why)"


def bench_guidance(
    solvers: tuple[str, ...] = ("gn",), solves: int = 200, warmup: int = 10, compiled: bool = True
) -> list[SolveTiming]:
    """Time NMPC solves (2.0 s, 20 steps) warm-started along a circle, the state following the
    NMPC's own prediction (closed loop on the model), as the guidance process solves them.
    compiled: the Gauss-Newton solver's model functions compiled to C (NMPCConfig.compiled)."""
    from controller.nmpc import NMPCConfig, NMPCSpec, make_nmpc, reference_states
    from harness.core import RateLoop, TrackingCost

    params = load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=1.0))
    out: list[SolveTiming] = []
    for solver in solvers:
        cfg = NMPCConfig(solver=solver, compiled=compiled)  # type: ignore[arg-type]
        nmpc = make_nmpc(NMPCSpec.of(cfg, TrackingCost(), RateLoop()), params)
        x = hover_state(traj.pos_vel_acc(0.0)[0])
        times, failures = [], 0
        for k in range(warmup + solves):
            t = 0.04 * k  # a 25 Hz guidance rate
            ref = reference_states(
                ref_window(traj, t, cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps), params.gravity_mps2
            )
            sol = nmpc.solve(x, ref, np.zeros(6), elapsed_s=0.04)
            failures += not sol.ok
            if k >= warmup:
                times.append(sol.solve_ms)
            # advance 40 ms along the prediction (0.4 of the first 0.1 s step)
            x = sol.x[0] + 0.4 * (sol.x[1] - sol.x[0])
            x[6:10] /= np.linalg.norm(x[6:10])
        ms = np.asarray(times)
        functions = getattr(nmpc, "functions", "nlpsol")
        out.append(
            SolveTiming(solver, solves, float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max()), failures,
                        functions)
        )
    return out


def _engine_launches(ctrl: Any) -> dict[str, bool] | None:
    eng = getattr(ctrl, "engine", None)
    return None if eng is None else {k: bool(v) for k, v in eng.launches.model_dump().items()}


def _launch_fields(config: type[Any], launches: dict[str, bool] | None) -> dict[str, object]:
    """{"launches": launches} for a config with that field (the MPPI family), else nothing."""
    return {"launches": launches} if launches and "launches" in config.model_fields else {}


def _stepped_controller(name: str, device: str, launches: dict[str, bool] | None = None) -> tuple[Any, Array, Any]:
    """The bench's controller (BENCH_OVERRIDES, and launch choices) on a 1 m circle from a
    perturbed hover state, stepped 10 times: (controller, state, reference window)."""
    params = load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0))
    config = CONTROLLERS[name].config
    cfg = config.model_validate({"type": name, **BENCH_OVERRIDES.get(name, {}), **_launch_fields(config, launches)})
    ctrl: Any = CONTROLLERS[name].build(cfg, BuildContext(params=params, control_dt_s=0.01, device=device, seed=0))
    x = hover_state(traj.pos_vel_acc(0.0)[0] + np.array([0.05, -0.05, 0.02]))
    ctrl.reset(0.0, x)
    ref = ref_window(traj, 0.0, ctrl.ref_steps, ctrl.ref_dt_s)
    for _ in range(10):
        ctrl.update(0.0, x, ref)
    return ctrl, x, ref


def profile_step(
    name: str = "sa_mppi", device: str = "cpu", repeats: int = 200, launches: dict[str, bool] | None = None
) -> dict[str, float]:
    """Median ms of the parts of one control step (the controller's profile_parts(): the whole
    update(), the engine step, the graph replay alone, the sampling alone, the rollout kernel
    alone and the L1 observer)."""
    ctrl, x, ref = _stepped_controller(name, device, launches)
    out: dict[str, float] = {}
    for key, fn in ctrl.profile_parts(x, ref).items():
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append((time.perf_counter() - t0) * 1e3)
        out[key] = float(np.median(ts))
    out["rollout_steps"] = float(ctrl.engine.rollout_model_steps())
    ctrl.close()
    return out


def launch_times(
    name: str = "sa_mppi", device: str = "cuda:0", steps: int = 50, launches: dict[str, bool] | None = None
) -> dict[str, float]:
    """CUDA: median device ms of each launch of one control step and of its graph
    (MPPIEngine.launch_times_ms), for the controller built as profile_step builds it."""
    ctrl, _x, _ref = _stepped_controller(name, device, launches)
    times: dict[str, float] = ctrl.engine.launch_times_ms(steps)
    ctrl.close()
    return times


# --- a whole flight ----------------------------------------------------------------------------


class _Clock:
    """Seconds spent in the calls it wraps."""

    def __init__(self) -> None:
        self.s = 0.0
        self.calls = 0

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.s += time.perf_counter() - t0
                self.calls += 1

        return timed


class _Timed:
    """A proxy that times the named methods of the object it wraps and passes the rest on."""

    def __init__(self, inner: Any, clocks: dict[str, _Clock]) -> None:
        self._inner = inner
        self._wrapped = {name: clock.wrap(getattr(inner, name)) for name, clock in clocks.items()
                         if hasattr(inner, name)}  # fmt: skip

    def __getattr__(self, name: str) -> Any:
        wrapped = self.__dict__.get("_wrapped", {})
        if name in wrapped:
            return wrapped[name]
        return getattr(self.__dict__["_inner"], name)


@dataclass(frozen=True)
class FlightTiming:
    scenario: str
    controller: str
    plant: str
    device: str
    simulated_s: float
    wall_s: float  # the flight and its records
    real_time_factor: float  # simulated seconds per wall-clock second
    fly_s: float
    records_s: float
    exit_status: str
    fly_cpu_s: float = 0.0  # CPU time of this process's threads during the flight (the workers' not included)
    blas_threads: str = ""  # OPENBLAS_NUM_THREADS as the flight ran
    parts_s: dict[str, float] = field(default_factory=dict)  # where the wall time went
    calls: dict[str, int] = field(default_factory=dict)
    step_ms: dict[str, float] = field(default_factory=dict)
    deadlines: dict[str, object] = field(default_factory=dict)


def bench_flight(
    scenario: Path, duration_s: float | None = 20.0, device: str = "cpu", out_dir: Path | None = None
) -> FlightTiming:
    """Fly `scenario` (duration overridden) in simulated time as `sampi run` does, write its
    records (summary, CSV, rerun recording, plots, report) and time it: the wall time, the real-
    time factor and the parts (plant steps, disturbances, controller updates without the
    guidance, the guidance's solves and plan lookups, reference windows, the runner's own
    bookkeeping and logging, the records)."""
    from harness.flight import build
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.record import RrdWriter, summary_dict, write_all
    from harness.runner import fly
    from harness.scenario_io import apply_overrides, load_scenario

    loaded, _ = apply_overrides(load_scenario(scenario), duration_s=duration_s)
    flight = build(loaded, device=device)
    clocks = {k: _Clock() for k in ("plant", "disturbances", "update", "guidance", "ref_windows")}
    ctrl = flight.controller
    guidance = getattr(ctrl, "guidance", None)
    if guidance is not None:  # its time is taken out of the controller's
        for name in ("post", "latest"):
            setattr(guidance, name, clocks["guidance"].wrap(getattr(guidance, name)))
    flight.plant = _Timed(flight.plant, {"step": clocks["plant"]})
    flight.disturbances = _Timed(flight.disturbances, {"effect": clocks["disturbances"]})  # type: ignore[assignment]
    flight.controller = _Timed(ctrl, {"update": clocks["update"]})
    traj = clocks["ref_windows"]
    flight.trajectory = _Timed(flight.trajectory, {"window": traj, "pos_vel_acc": traj, "yaw_rad": traj})
    t0, c0 = time.perf_counter(), time.process_time()
    rrd_writer = RrdWriter.start()  # as `sampi run` starts it: inside the timed flight
    log = fly(flight)
    t1, c1 = time.perf_counter(), time.process_time()
    metrics = compute_metrics(log)
    summary = summary_dict(log, metrics, judge(metrics, loaded.scenario.gates_for()), loaded.scenario.duration_s)
    with tempfile.TemporaryDirectory() as tmp:
        write_all(out_dir or Path(tmp), log, summary, rrd_writer)
    t2 = time.perf_counter()
    fly_s, records_s = t1 - t0, t2 - t1
    c = {k: v.s for k, v in clocks.items()}
    parts = {
        "plant": c["plant"],
        "disturbances": c["disturbances"],
        "controller": c["update"] - c["guidance"],
        "guidance": c["guidance"],
        "ref_windows": c["ref_windows"],
        "runner_and_logging": fly_s - c["plant"] - c["disturbances"] - c["update"] - c["ref_windows"],
        "records": records_s,
    }
    return FlightTiming(
        scenario=loaded.scenario.name,
        controller=log.controller,
        plant=log.plant,
        device=device,
        simulated_s=log.exit_t_s,
        wall_s=fly_s + records_s,
        real_time_factor=log.exit_t_s / (fly_s + records_s),
        fly_s=fly_s,
        fly_cpu_s=c1 - c0,
        blas_threads=os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        records_s=records_s,
        exit_status=log.exit_status.name.lower(),
        parts_s=parts,
        calls={k: v.calls for k, v in clocks.items()},
        step_ms=metrics.step_ms,
        deadlines=metrics.deadlines,
    )


def load() -> str:
    """The machine's load averages (1, 5, 15 min), as `uptime` gives them."""
    import os

    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - no load averages on this OS
        return "n/a"


def sa_vs_mppi(rows: list[StepTiming]) -> dict[str, float] | None:
    """How many times faster the sa_mppi step is than the mppi step (median, p99), when both ran."""
    by = {r.controller: r for r in rows}
    if "sa_mppi" not in by or "mppi" not in by:
        return None
    sa, mp = by["sa_mppi"], by["mppi"]
    return {"median": mp.median_ms / sa.median_ms, "p99": mp.p99_ms / sa.p99_ms, "max": mp.max_ms / sa.max_ms}


# --- beside a peer: pytorch_mppi with the same rollout model ------------------------------------

PEER_CASES = (("K = 5000", 5000, 1, "mppi"), ("K = 100 x M = 20", 100, 20, "sa_mppi"))


def _torch_model(params: VehicleParams, cfg: Any, torch: Any, dev: Any) -> tuple[Any, Any]:
    """controller.mppi_kernels.step_model and the tracking cost in torch (float32, batched over
    rows): the dynamics (state (B, 13), u (B, 4), t) -> state and the running cost -> (B,).
    Isotropic drag as Table I's; the rollouts' disturbance w^l drawn per row when M > 1."""
    f32 = torch.float32
    h = cfg.horizon_s / cfg.horizon_steps
    gain = torch.tensor(cfg.rate_gain, dtype=f32, device=dev)
    inertia = torch.tensor(params.inertia_kgm2, dtype=f32, device=dev)
    decay = torch.exp(-gain * h)
    inv_jk = 1.0 / (inertia * gain)
    drag = float(params.drag_n_per_mps[0])
    m, g = params.mass_kg, params.gravity_mps2
    std = np.sqrt(np.asarray(cfg.sigma_w))  # [dfz, dtx, dty, dtz, dfx, dfy]
    w_std_f = torch.tensor([std[4] * m, std[5] * m, std[0] * m], dtype=f32, device=dev)
    w_std_t = torch.tensor(std[1:4], dtype=f32, device=dev) * inertia
    noisy = cfg.rollouts > 1

    def qmul(a: Any, b: Any) -> Any:
        aw, ax, ay, az = a.unbind(-1)
        bw, bx, by, bz = b.unbind(-1)
        return torch.stack(
            [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
             aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1,
        )  # fmt: skip

    def rotate(q: Any, v: Any) -> Any:
        zero = torch.zeros_like(v[..., :1])
        conj = q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=f32, device=dev)
        return qmul(qmul(q, torch.cat([zero, v], -1)), conj)[..., 1:]

    def dynamics(x: Any, u: Any, t: int) -> Any:
        p, v, q, w = x[..., 0:3], x[..., 3:6], x[..., 6:10], x[..., 10:13]
        df = torch.zeros_like(p)
        dtau = torch.zeros_like(w)
        if noisy:
            df = df + torch.randn_like(p) * w_std_f
            dtau = dtau + torch.randn_like(w) * w_std_t
        w_ss = u[..., 1:] + inv_jk * (dtau - torch.cross(w, inertia * w, dim=-1))
        w_new = w_ss + (w - w_ss) * decay
        hw = (0.25 * h) * (w + w_new)
        q_new = q + qmul(q, torch.cat([torch.zeros_like(hw[..., :1]), hw], -1))
        q_new = q_new / q_new.norm(dim=-1, keepdim=True)
        q_mid = q + q_new
        q_mid = q_mid / q_mid.norm(dim=-1, keepdim=True)
        f_b = torch.cat([df[..., :2], df[..., 2:] + u[..., :1]], -1)
        a = (rotate(q_mid, f_b) - drag * v) / m
        a = a - torch.tensor([0.0, 0.0, g], dtype=f32, device=dev)
        v_new = v + h * a
        p_new = p + (0.5 * h) * (v + v_new)
        return torch.cat([p_new, v_new, q_new, w_new], -1)

    q_pos = torch.tensor(cfg.q_pos, dtype=f32, device=dev)
    q_vel = torch.tensor(cfg.q_vel, dtype=f32, device=dev)
    q_rate = torch.tensor(cfg.q_rate, dtype=f32, device=dev)
    r = torch.tensor(cfg.r, dtype=f32, device=dev)
    u_ref = torch.tensor([params.hover_thrust_n, 0.0, 0.0, 0.0], dtype=f32, device=dev)
    p_ref = torch.tensor([0.0, 0.0, 1.0], dtype=f32, device=dev)
    q_ref = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=f32, device=dev)

    def running_cost(x: Any, u: Any, t: int) -> Any:
        ep = x[..., 0:3] - p_ref
        d = (x[..., 6:10] * q_ref).sum(-1)
        du = u - u_ref
        return ((q_pos * ep * ep).sum(-1) + (q_vel * x[..., 3:6] ** 2).sum(-1) + cfg.q_att * (1.0 - d * d)
                + (q_rate * x[..., 10:13] ** 2).sum(-1) + (r * du * du).sum(-1))  # fmt: skip

    return dynamics, running_cost


def bench_peer(device: str = "cpu", steps: int = 200, warmup: int = 20) -> list[dict[str, Any]] | None:
    """pytorch_mppi's MPPI.command() with the rollout model of ours (in torch), on `device`, for
    K = 5000 (as mppi) and K = 100 x M = 20 rollouts (as sa_mppi; rollout_var_cost = gamma):
    median and p99 ms. None when torch or pytorch_mppi does not import."""
    try:
        import torch
        from pytorch_mppi import MPPI
    except ImportError:
        return None
    params = load_vehicle("table1")
    dev = torch.device(device)
    out = []
    for label, k, m, ours in PEER_CASES:
        cfg: Any = CONTROLLERS[ours].config.model_validate({"type": ours, **BENCH_OVERRIDES.get(ours, {})})
        dynamics, running_cost = _torch_model(params, cfg, torch, dev)
        rl = cfg.rate_limit_radps
        ctrl = MPPI(
            dynamics, running_cost, 13, torch.diag(torch.tensor(cfg.sigma_u, dtype=torch.float32) ** 2),
            num_samples=k, horizon=cfg.horizon_steps, device=dev, lambda_=cfg.lambda_,
            u_min=torch.tensor([0.0, -rl[0], -rl[1], -rl[2]], dtype=torch.float32),
            u_max=torch.tensor([params.collective_max_n, *rl], dtype=torch.float32),
            u_init=torch.tensor([params.hover_thrust_n, 0.0, 0.0, 0.0], dtype=torch.float32),
            step_dependent_dynamics=True, rollout_samples=m, rollout_var_cost=cfg.gamma if m > 1 else 0.0,
            rollout_var_discount=1.0,
        )  # fmt: skip
        x = torch.tensor(hover_state(np.array([0.05, -0.05, 1.02])), dtype=torch.float32, device=dev)
        times = []
        for i in range(warmup + steps):
            t0 = time.perf_counter()
            u = ctrl.command(x)
            u.cpu()  # the command on the host, as ours (and a sync on CUDA)
            if i >= warmup:
                times.append((time.perf_counter() - t0) * 1e3)
        ms = np.asarray(times)
        out.append({"label": label, "K": k, "M": m, "ours": ours, "device": device,
                    "median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))})  # fmt: skip
    return out


# --- the machine's own pauses ------------------------------------------------------------------


@dataclass(frozen=True)
class Jitter:
    """How late a paced loop's ticks started: ticks, period and work per tick (ms), the lateness
    median / p99 / max (ms), when the latest tick was (s from the start), and how many ticks
    started later than one period."""

    ticks: int
    period_ms: float
    work_ms: float
    median_ms: float
    p99_ms: float
    max_ms: float
    max_at_s: float
    over_period: int


def bench_jitter(seconds: float = 60.0, period_s: float = 0.01, work_ms: float = 1.5) -> Jitter:
    """A bare loop paced as the runner paces a realtime flight (sleep to the tick's wall-clock slot,
    then `work_ms` of busy work): what the machine and the OS add to every realtime flight, with
    no controller, plant or guidance process in it."""
    n = max(1, round(seconds / period_s))
    late = np.zeros(n)
    t0 = time.monotonic()
    for k in range(n):
        time.sleep(max(0.0, t0 + k * period_s - time.monotonic()))
        late[k] = (time.monotonic() - t0 - k * period_s) * 1e3
        end = time.perf_counter() + work_ms * 1e-3
        while time.perf_counter() < end:
            pass
    worst = int(np.argmax(late))
    return Jitter(
        ticks=n, period_ms=period_s * 1e3, work_ms=work_ms, median_ms=float(np.median(late)),
        p99_ms=float(np.percentile(late, 99)), max_ms=float(late[worst]), max_at_s=worst * period_s,
        over_period=int(np.count_nonzero(late > period_s * 1e3)),
    )  # fmt: skip


@dataclass
class BatchTiming:
    """One batch size: B vehicles of `scenario` (seeds seed..seed+B-1) flown in lockstep."""

    vehicles: int
    scenario: str
    controller: str
    plant: str
    device: str
    flight_s: float  # simulated flight-seconds flown (all vehicles)
    fly_s: float  # wall time of the steady-state flight (compilation and graph capture apart)
    flight_s_per_s: float
    first_fly_s: float  # the first flight: compiles the kernels (and captures the graph on CUDA)
    build_s: float
    capture_s: float
    graph: bool
    memory_bytes_per_vehicle: float  # the batch's device arrays / B
    gpu_high_mib: float | None  # the process's pool high-water mark (earlier sizes' batches included)
    parts_ms: dict[str, float] = field(default_factory=dict)  # one control tick's time by part (synchronized)
    completed: int = 0
    gpu_used_mib: float | None = None  # the pool in use with this batch built and flown, less before it was built


def array_bytes(obj: Any, seen: set[int] | None = None, depth: int = 0) -> int:
    """The bytes of the Warp arrays reachable through `obj`'s attributes (lists included), each once."""
    import warp as wp

    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 4:
        return 0
    seen.add(id(obj))
    if isinstance(obj, wp.array):
        return int(obj.capacity)
    if isinstance(obj, list | tuple):
        return sum(array_bytes(o, seen, depth + 1) for o in obj)
    d = getattr(obj, "__dict__", None)
    if not d:
        return 0
    return sum(array_bytes(v, seen, depth + 1) for k, v in d.items() if k not in ("loaded", "wp", "params"))


def bench_batch(
    scenario: Path, vehicles: list[int], duration_s: float | None = 20.0, device: str = "cpu", profile_ticks: int = 50,
    controller: str | None = None,
) -> list[BatchTiming]:
    """For each B: build a batch of B copies of `scenario` (seeds seed, seed+1, ...), fly it once
    (compiling and capturing), then again (the steady state timed), and time one control tick's
    parts with a synchronization after each (check, controller, records, disturbances, plant)."""
    from harness.batch import Batch
    from harness.scenario_io import apply_overrides, load_scenario

    loaded, _ = apply_overrides(load_scenario(scenario), controller=controller, duration_s=duration_s)
    out = []
    for n in vehicles:
        group = [apply_overrides(loaded, seed=loaded.scenario.seed + i)[0] for i in range(n)]
        base = _gpu_used_mib(device)
        t0 = time.perf_counter()
        batch = Batch(group, device)
        build_s = time.perf_counter() - t0
        first = batch.fly()
        second = batch.fly()
        parts = batch.profile(profile_ticks)
        out.append(BatchTiming(
            vehicles=n, scenario=loaded.scenario.name, controller=batch.controller.name, plant=batch.plant.name,
            device=device, flight_s=sum(lg.exit_t_s for lg in second.logs), fly_s=second.info["fly_s"],
            flight_s_per_s=sum(lg.exit_t_s for lg in second.logs) / second.info["fly_s"],
            first_fly_s=first.info["fly_s"], build_s=build_s, capture_s=first.info["capture_s"],
            graph=bool(second.info["graph"]), memory_bytes_per_vehicle=array_bytes(batch) / n,
            gpu_high_mib=_gpu_high_mib(device), parts_ms=parts,
            completed=sum(1 for lg in second.logs if lg.exit_status.completed),
            gpu_used_mib=None if base is None else (_gpu_used_mib(device) or 0.0) - base,
        ))  # fmt: skip
        del batch
    return out
