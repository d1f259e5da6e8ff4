"""Benchmarks (timings live here, never in tests).

`bench_controllers` times each controller's whole control step, `update()` as the runner calls
it (the observer, the reference states, the engine step with its host transfers), after a
warm-up, on a moving circle reference from a perturbed state. `check_devices` compares one
engine step on the CPU and on CUDA from the same seed.
"""

from __future__ import annotations

import platform
import resource
import time
from dataclasses import asdict, dataclass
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


def _gpu_high_mib(device: str) -> float | None:
    if not device.startswith("cuda"):
        return None
    import warp as wp

    return float(wp.get_mempool_used_mem_high(device)) / 2**20


def bench_controllers(
    device: str = "cpu",
    names: tuple[str, ...] = DEFAULT_CONTROLLERS,
    steps: int = 300,
    warmup: int = 30,
    params: VehicleParams | None = None,
    seed: int = 0,
) -> list[StepTiming]:
    params = params or load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0))
    out: list[StepTiming] = []
    for name in names:
        entry = CONTROLLERS[name]
        cfg = entry.config.model_validate({"type": name, **BENCH_OVERRIDES.get(name, {})})
        ctrl = entry.build(cfg, BuildContext(params=params, control_dt_s=0.01, device=device, seed=seed))
        pos0, _, _ = traj.pos_vel_acc(0.0)
        x = hover_state(pos0 + np.array([0.05, -0.05, 0.02]))
        ctrl.reset(0.0, x)
        times = []
        for k in range(warmup + steps):
            t = 0.01 * k
            ref = ref_window(traj, t, ctrl.ref_steps, ctrl.ref_dt_s)
            t0 = time.perf_counter()
            ctrl.update(t, x, ref)
            dt = time.perf_counter() - t0
            if k >= warmup:
                times.append(dt * 1e3)
        ms = np.asarray(times)
        info = ctrl.info()
        eng = _engine_times(ctrl, x, ref, steps)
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
            )
        )
    return out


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


def bench_guidance(solvers: tuple[str, ...] = ("gn",), solves: int = 200, warmup: int = 10) -> list[SolveTiming]:
    """Time NMPC solves (2.0 s, 20 steps) warm-started along a circle, the state following the
    NMPC's own prediction (closed loop on the model), as the guidance process solves them."""
    from controller.mppi import reference_states
    from controller.nmpc import NMPCConfig, NMPCSpec, make_nmpc
    from harness.core import RateLoop, TrackingCost

    params = load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=1.0))
    out: list[SolveTiming] = []
    for solver in solvers:
        cfg = NMPCConfig(solver=solver)  # type: ignore[arg-type]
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
        out.append(
            SolveTiming(solver, solves, float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max()), failures)
        )
    return out


def profile_step(name: str = "sa_mppi", device: str = "cpu", repeats: int = 200) -> dict[str, float]:
    """Median ms of the parts of one control step (the controller's profile_parts(): the whole
    update(), the engine step, the graph replay alone, the rollout kernel alone, the numpy
    reference states and the L1 observer)."""
    params = load_vehicle("table1")
    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=5.0, ramp_s=0.0))
    cfg = CONTROLLERS[name].config.model_validate({"type": name, **BENCH_OVERRIDES.get(name, {})})
    ctrl: Any = CONTROLLERS[name].build(cfg, BuildContext(params=params, control_dt_s=0.01, device=device, seed=0))
    x = hover_state(traj.pos_vel_acc(0.0)[0] + np.array([0.05, -0.05, 0.02]))
    ctrl.reset(0.0, x)
    ref = ref_window(traj, 0.0, ctrl.ref_steps, ctrl.ref_dt_s)
    for _ in range(10):
        ctrl.update(0.0, x, ref)
    out: dict[str, float] = {}
    for key, fn in ctrl.profile_parts(x, ref).items():
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append((time.perf_counter() - t0) * 1e3)
        out[key] = float(np.median(ts))
    out["rollout_steps"] = float(ctrl.engine.rollout_model_steps())
    return out
