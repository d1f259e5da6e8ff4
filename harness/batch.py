"""Many flights in lockstep: B scenarios that share a controller type, a plant type and their rates
fly as one batch of B vehicles on one device (harness.core.batch's layout), one control step at a
time for all of them, and each comes out as its own FlightLog, judged as a single flight is.

    control tick   check (crash, finish) -> controller.update -> record
    plant step     x substeps: effect = 0, each disturbance adds, plant.step, clock += 1

A control step only launches kernels (on CUDA it is captured once as a graph and replayed); the
records are written on the device into a chunk of `chunk` ticks and copied to the host once a
chunk (the only host synchronization), where each vehicle's rows are appended to its log. A vehicle
that crashes, diverges or finishes leaves the batch (alive = 0): every kernel leaves its rows alone
and the others fly on undisturbed.

A rig other than the ideal one (harness.rig.batch: the state the controllers read, late and noisy;
the command, late, through PX4's inner loop) stands between the plants and the controllers as it
does in harness.runner.fly, with its delay compensation (harness.delay_batch) where the rig asks
for it; the ideal rig flies the loop above, bit for bit what it was:

    control tick   check -> rig.read -> controller.update(seen) -> record -> rig.issue
    plant step     effect = 0, disturbances add, rig.before_step, plant.step(rig's command),
                   clock += 1, rig.after_step

What the batch cannot fly yet is refused by `batch_problem` (the executor then flies it on the
local executor and says so): a controller, plant or disturbance type without a batched builder,
a wrench controller behind a delaying rig without an inner loop, a realtime guidance.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.registry import CONTROLLERS, BuildContext
from harness.core import NX, ExitStatus, RateGains, RateLoop, hover_state, lowpass_alpha
from harness.core.batch import CMD_COLS, EFFECT_COLS, REF_COLS, BatchBuildError, BatchController, BatchPlant, BatchRig
from harness.disturbances import DISTURBANCES, batch_disturbances
from harness.flightlog import FlightLog
from harness.plants import PLANTS, model_differences, plant_params
from harness.rig import RigConfig
from harness.runner import GROUNDED_S
from harness.scenario_io import LoadedScenario, load_rig
from harness.trajectories import make_trajectory

# exit codes written by the check kernel (0: still flying)
EXIT_CODES = (
    None, ExitStatus.COMPLETED, ExitStatus.DIVERGED, ExitStatus.GROUND, ExitStatus.TILT, ExitStatus.FLY_AWAY,
    ExitStatus.GROUNDED,
)  # fmt: skip
REC_COLS = NX + 3 + 3 + CMD_COLS + 4  # state, ref pos, ref vel, cmd, motors


# controller fields that fix an array's shape or a kernel's form: equal across one batch
SHAPE_FIELDS = ("samples", "rollouts", "horizon_steps", "horizon_s", "output")
# the guidance NMPC's (controller.nmpc_warp solves one problem shape a batch)
NMPC_SHAPE_FIELDS = ("horizon_steps", "horizon_s", "gn_iterations")


def _whole_periods(step_s: float, control_dt_s: float) -> bool:
    """A horizon step the reference table's rows (one a control period) can give."""
    ratio = step_s / control_dt_s
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-6


def batch_key(loaded: LoadedScenario) -> tuple[Any, ...]:
    """What must be equal across one batch: the controller's and the plant's types, the rates, the
    controller's shape (SHAPE_FIELDS, e.g. MPPI's samples, rollouts and horizon), and the rig's
    form (rig_form)."""
    scn = loaded.scenario
    ctrl = scn.controller
    shape = tuple(getattr(ctrl, f, None) for f in SHAPE_FIELDS)
    nmpc = getattr(getattr(ctrl, "nmpc_guidance", None), "nmpc", None)
    guided = getattr(ctrl, "guidance", "off") == "on" and nmpc is not None
    nmpc_shape = tuple(getattr(nmpc, f, None) for f in NMPC_SHAPE_FIELDS) if guided else None
    return (ctrl.type, scn.plant.type, scn.rates.control_hz, scn.rates.plant_hz, shape, nmpc_shape, rig_form(loaded))


def rig_of(loaded: LoadedScenario) -> RigConfig:
    """The scenario's rig, its parts (raises ScenarioError)."""
    rig = loaded.scenario.rig
    return rig if isinstance(rig, RigConfig) else load_rig(rig)


def rig_form(loaded: LoadedScenario) -> tuple[Any, ...]:
    """What of the rig fixes the batch's loop: ideal (the loop without a rig), or a SimRig with or
    without an inner loop (the plants fly torques or rates) and with or without compensation."""
    try:
        rig = rig_of(loaded)
    except Exception:  # batch_problem reports it
        return ("unreadable",)
    return ("ideal",) if rig.ideal else ("sim", rig.inner_loop is not None, rig.compensates())


def batch_problem(loaded: LoadedScenario) -> str:
    """Why this scenario cannot fly in a batch ("" when it can)."""
    scn = loaded.scenario
    if CONTROLLERS[scn.controller.type].batch is None:
        return f"controller {scn.controller.type} has no batched form"
    if PLANTS[scn.plant.type].batch is None:
        return f"plant {scn.plant.type} has no batched form"
    for d in scn.disturbances:
        if DISTURBANCES[d.type].batch is None:  # type: ignore[attr-defined]
            return f"disturbance {d.type} has no batched form"  # type: ignore[attr-defined]
    try:
        rig = rig_of(loaded)
    except Exception as e:  # the single flight reports it
        return f"rig: {e}"
    wrench = getattr(scn.controller, "output", "ctbr") == "wrench"
    if not rig.ideal and rig.inner_loop is None and rig.has_delay and wrench:
        return "a wrench controller behind a rig's delay without an inner loop flies the hover's rates first (no batch)"
    ctrl, dt = scn.controller, 1.0 / scn.rates.control_hz
    steps = getattr(ctrl, "horizon_steps", None)
    if steps and not _whole_periods(ctrl.horizon_s / steps, dt):  # type: ignore[attr-defined]
        return (f"controller.horizon_s / horizon_steps is not a whole number of control periods ({dt:g} s): the "
                "batch reads its reference a control period a row")  # fmt: skip
    guidance = getattr(ctrl, "nmpc_guidance", None)
    if getattr(ctrl, "guidance", "off") == "on" and guidance is not None:
        if getattr(guidance, "mode", "") == "realtime":
            return ("realtime guidance paces the flight to the wall clock (guidance mode simtime batches, on the Warp "
                    "NMPC)")
        nmpc = guidance.nmpc
        if not _whole_periods(nmpc.horizon_s / nmpc.horizon_steps, dt):
            return (f"controller.nmpc_guidance.nmpc's step is not a whole number of control periods ({dt:g} s): the "
                    "batch reads its reference a control period a row")  # fmt: skip
        if not rig.ideal and rig.compensates() and rig.nominal_delay_s[1] >= dt:
            return ("a guided controller behind a compensated command delay of a control period or more requests its "
                    "plans at shifted times (the single flight's schedule; no batch)")  # fmt: skip
    return ""


def reference_table(loaded: list[LoadedScenario], n_rows: int, dt_s: float) -> np.ndarray:
    """(B, n_rows, 10) float32: each vehicle's reference every dt_s from t = 0 (pos, vel, acc, yaw);
    vehicles whose trajectories are the same config share one evaluation."""
    out = np.zeros((len(loaded), n_rows, REF_COLS), dtype=np.float32)
    ts = dt_s * np.arange(n_rows, dtype=np.float64)
    cache: dict[str, np.ndarray] = {}
    for b, ls in enumerate(loaded):
        cfg = ls.scenario.trajectory
        key = json.dumps(cfg.model_dump(mode="json"), sort_keys=True)  # type: ignore[attr-defined]
        rows = cache.get(key)
        if rows is None:
            traj = make_trajectory(cfg)
            rows = np.zeros((n_rows, REF_COLS))
            window = getattr(traj, "window", None)
            if window is not None:
                pos, vel, acc, yaw = window(ts)
                rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 9] = pos, vel, acc, yaw
            else:
                for i, t in enumerate(ts):
                    p, v, a = traj.pos_vel_acc(float(t))
                    rows[i, 0:3], rows[i, 3:6], rows[i, 6:9], rows[i, 9] = p, v, a, traj.yaw_rad(float(t))
            cache[key] = rows
        out[b] = rows
    return out


@dataclass
class BatchResult:
    logs: list[FlightLog]
    info: dict[str, Any]  # the batch's own record: vehicles, device, graph, wall times


class Batch:
    """B flights built for lockstep (all of `loaded` must share `batch_key`). Raises BatchBuildError."""

    def __init__(self, loaded: list[LoadedScenario], device: str = "cpu", chunk: int = 100) -> None:
        import warp as wp

        from harness.batch_kernels import check_kernel, clock_kernel, record_kernel, zero_kernel

        if not loaded:
            raise BatchBuildError("a batch needs at least one flight")
        keys = {batch_key(ls) for ls in loaded}
        if len(keys) > 1:
            got = sorted(map(str, keys))
            raise BatchBuildError(f"one batch flies one batch_key (controller, plant, rates, shapes, rig form; got "
                                  f"{got})")
        for ls in loaded:
            why = batch_problem(ls)
            if why:
                raise BatchBuildError(f"{ls.path}: {why}")
        self.wp, self.loaded, self.device, self.chunk = wp, loaded, device, chunk
        self._k = (check_kernel, clock_kernel, record_kernel, zero_kernel)
        scns = [ls.scenario for ls in loaded]
        s0 = scns[0]
        self.B = len(loaded)
        self.control_dt_s = 1.0 / s0.rates.control_hz
        self.plant_dt_s = 1.0 / s0.rates.plant_hz
        self.substeps = s0.rates.plant_hz // s0.rates.control_hz
        self.n_ticks = np.array([round(s.duration_s * s.rates.control_hz) for s in scns], dtype=np.int32)
        self.params = [plant_params(ls.plant_vehicle or ls.vehicle, s.plant.mismatch)  # type: ignore[attr-defined]
                       for ls, s in zip(loaded, scns, strict=True)]  # fmt: skip
        pentry = PLANTS[s0.plant.type]
        self.plant: BatchPlant = pentry.batch([s.plant for s in scns], self.params, device)  # type: ignore[misc]
        ctxs = [BuildContext(params=ls.vehicle, control_dt_s=self.control_dt_s, device=device, seed=s.seed,
                             constraints=s.constraints) for ls, s in zip(loaded, scns, strict=True)]  # fmt: skip
        centry = CONTROLLERS[s0.controller.type]
        self.controller: BatchController = centry.batch([s.controller for s in scns], ctxs, device)  # type: ignore[misc]
        self.disturbances = self._disturbances(scns)
        horizon_rows = int(np.ceil(self.controller.ref_steps * self.controller.ref_dt_s / self.control_dt_s)) + 2
        self.n_rows = int(self.n_ticks.max()) + horizon_rows
        self.rig: BatchRig | None = self._rig(scns)
        with wp.ScopedDevice(device):
            self.ref = wp.array(reference_table(loaded, self.n_rows, self.control_dt_s), dtype=float)
            self.cmd = wp.zeros((self.B, CMD_COLS), dtype=float)
            self.effect = wp.zeros((self.B, EFFECT_COLS), dtype=float)
            self.alive = wp.zeros(self.B, dtype=wp.int32)
            self.clock = wp.zeros(1, dtype=wp.int32)
            self.tick = wp.zeros(1, dtype=wp.int32)
            self.exit_code = wp.zeros(self.B, dtype=wp.int32)
            self.exit_tick = wp.zeros(self.B, dtype=wp.int32)
            self.resting = wp.zeros(self.B, dtype=wp.int32)
            self.n_ticks_d = wp.array(self.n_ticks, dtype=wp.int32)
            lim = np.array([[s.limits.floor_m, np.cos(s.limits.max_tilt_rad) - 1e-12, s.limits.max_error_m,
                             max(1, round(GROUNDED_S * s.rates.control_hz))]
                            for s in scns], dtype=np.float32)  # fmt: skip
            self.limits = wp.array(lim, dtype=float)
            self.rec = wp.zeros((chunk, self.B, REC_COLS), dtype=float)
            self.seen_rec = None if self.rig is None else wp.zeros((chunk, self.B, NX), dtype=float)
        self.x0 = np.zeros((self.B, NX))  # the single flight's start: hovering at the reference, in float64
        for b, ls in enumerate(loaded):
            traj = make_trajectory(ls.scenario.trajectory)
            self.x0[b] = hover_state(traj.pos_vel_acc(0.0)[0], traj.yaw_rad(0.0))
        self.graph: Any = None
        self.capture_s = 0.0

    def _rig(self, scns: list[Any]) -> BatchRig | None:
        """The batch's rig (None: the ideal one, the loop without a rig), and the controllers behind
        it wrapped in their delay compensation where the rig compensates (harness.flight.build's)."""
        rigs = [rig_of(ls) for ls in self.loaded]
        if rigs[0].ideal:
            return None
        from harness.rig.batch import build_batch_rig

        gains = [getattr(s.plant, "rate_gains", None) or RateGains() for s in scns]
        rig = build_batch_rig(rigs, self.params, gains, self.plant_dt_s, self.control_dt_s, [s.seed for s in scns],
                              [int(n) for n in self.n_ticks], self.controller.cmd_kind, self.device)  # fmt: skip
        if rigs[0].compensates():
            from harness.delay_batch import DelayCompensatedBatch

            delays = [r.nominal_delay_s for r in rigs]
            self.controller = DelayCompensatedBatch(
                self.controller, [ls.vehicle for ls in self.loaded], [d[0] for d in delays], [d[1] for d in delays],
                [getattr(s.controller, "rate_gain", RateLoop().rate_gain) for s in scns],
                [lowpass_alpha(self.control_dt_s, r.command.rate_lowpass_hz) for r in rigs], self.control_dt_s,
                self.n_rows, self.device,
            )  # fmt: skip
        return rig

    def _disturbances(self, scns: list[Any]) -> list[Any]:
        """One batched disturbance per (type, occurrence) slot, each vehicle seeded as its single
        flight seeds it (harness.disturbances.batch_disturbances)."""
        return batch_disturbances([list(s.disturbances) for s in scns], self.params, [s.seed for s in scns],
                                  self.device, duration_s=max(s.duration_s for s in scns))  # fmt: skip

    def _parts(self) -> list[tuple[str, Any]]:
        """One control tick of every vehicle as its parts, in order: (name, launch it)."""
        wp = self.wp
        check_kernel, clock_kernel, record_kernel, zero_kernel = self._k
        B = self.B

        def check() -> None:
            wp.launch(check_kernel, dim=B, inputs=[self.tick, self.plant.state, self.ref, self.limits,
                                                   self.n_ticks_d, self.alive, self.exit_code, self.exit_tick,
                                                   self.resting])  # fmt: skip

        rig = self.rig
        seen = self.plant.state if rig is None else rig.seen

        def control() -> None:
            self.controller.update(self.tick, seen, self.ref, self.alive, self.cmd)

        def record() -> None:
            wp.launch(record_kernel, dim=B, inputs=[self.tick, self.plant.state, self.ref, self.cmd,
                                                    self.plant.motors_n, self.alive, self.rec])  # fmt: skip

        def disturb() -> None:
            wp.launch(zero_kernel, dim=B, inputs=[self.effect])
            for d in self.disturbances:
                d.add(self.clock, self.plant_dt_s, self.plant.state, self.alive, self.effect)

        def plant() -> None:
            self.plant.step(self.plant_dt_s, self.cmd, self.controller.cmd_kind, self.effect, self.alive)
            wp.launch(clock_kernel, dim=1, inputs=[self.clock, 1])

        def tick() -> None:
            wp.launch(clock_kernel, dim=1, inputs=[self.tick, 1])

        if rig is None:  # the ideal rig: the loop as it was
            subs = [p for _ in range(self.substeps) for p in (("disturbances", disturb), ("plant", plant))]
            return [("check", check), ("controller", control), ("records", record), *subs, ("records", tick)]

        def read() -> None:
            rig.read(self.tick, self.alive, self.seen_rec)

        def issue() -> None:
            rig.issue(self.tick, self.cmd, self.alive)

        def rig_before() -> None:
            rig.before_step(self.clock, self.plant.motors_n, self.alive, self.effect)

        def rig_plant() -> None:
            self.plant.step(self.plant_dt_s, rig.plant_cmd, rig.plant_cmd_kind, self.effect, self.alive)
            wp.launch(clock_kernel, dim=1, inputs=[self.clock, 1])
            rig.after_step(self.clock, self.plant.state, self.alive)

        subs = [p for _ in range(self.substeps)
                for p in (("disturbances", disturb), ("rig", rig_before), ("plant", rig_plant))]  # fmt: skip
        return [("check", check), ("rig", read), ("controller", control), ("records", record), ("rig", issue), *subs,
                ("records", tick)]  # fmt: skip

    def _step(self) -> None:
        """One control tick of every vehicle: launches only."""
        for _, launch in self._parts():
            launch()

    def profile(self, ticks: int) -> dict[str, float]:
        """One control tick's wall time by part, ms (the mean over `ticks` ticks from the start, the
        device synchronized after each part: the parts' sum exceeds a graph's replay)."""
        wp = self.wp
        self._reset()
        out: dict[str, float] = {}
        parts = self._parts()
        with wp.ScopedDevice(self.device):
            for _ in range(ticks):
                for name, launch in parts:
                    wp.synchronize_device(self.device)
                    t0 = time.perf_counter()
                    launch()
                    wp.synchronize_device(self.device)
                    out[name] = out.get(name, 0.0) + (time.perf_counter() - t0) * 1e3 / ticks
        return out

    def _reset(self) -> None:
        """Every vehicle back at its start (host -> device; not captured)."""
        wp = self.wp
        x0 = self.x0
        self.plant.reset(x0)
        if self.rig is not None:
            self.rig.reset(x0)
        self.controller.reset(x0)
        for d in self.disturbances:
            d.reset()
        with wp.ScopedDevice(self.device):
            self.alive.assign(np.ones(self.B, dtype=np.int32))
            for a in (self.clock, self.tick, self.exit_code, self.exit_tick, self.resting):
                a.zero_()

    def fly(self) -> BatchResult:
        wp = self.wp
        self._reset()
        cuda = wp.get_device(self.device).is_cuda
        n_max = int(self.n_ticks.max())
        chunks: list[np.ndarray] = []  # (n, B, REC_COLS) each, float32 as recorded
        seen_chunks: list[np.ndarray] = []
        wall0 = time.perf_counter()
        chunk_ms: list[float] = []
        k = 0
        with wp.ScopedDevice(self.device):
            if cuda and self.graph is None:
                t0 = time.perf_counter()
                with wp.ScopedCapture() as capture:
                    self._step()
                self.graph = capture.graph
                # capturing does not run the step: nothing flown yet
                self.capture_s = time.perf_counter() - t0
            fly0 = time.perf_counter()
            while k <= n_max:  # tick n_max only checks (the final state) and records nothing
                n = min(self.chunk, n_max + 1 - k)
                t0 = time.perf_counter()
                for _ in range(n):
                    if self.graph is not None:
                        wp.capture_launch(self.graph)
                    else:
                        self._step()
                rec = self.rec.numpy()  # waits for the chunk
                chunk_ms.append((time.perf_counter() - t0) * 1e3 / n)
                chunks.append(rec[:n].copy())  # (the buffer is written again by the next chunk)
                if self.seen_rec is not None:
                    seen_chunks.append(self.seen_rec.numpy()[:n].copy())
                k += n
                if not self.alive.numpy().any():
                    break
            fly_s = time.perf_counter() - fly0
        exit_code, exit_tick = self.exit_code.numpy(), self.exit_tick.numpy()
        step_per_tick = np.repeat(np.array(chunk_ms), self.chunk)[: n_max + 1]
        recs = np.concatenate(chunks)  # (T, B, REC_COLS)
        seen = np.concatenate(seen_chunks) if seen_chunks else None
        infos = (self.plant.info(), self.controller.info())  # once a flight: each is a list over B
        logs = [self._log(b, recs[:, b].astype(np.float64), int(exit_code[b]), int(exit_tick[b]), step_per_tick,
                          None if seen is None else seen[:, b].astype(np.float64), infos)
                for b in range(self.B)]  # fmt: skip
        info = {
            "vehicles": self.B, "device": self.device, "graph": self.graph is not None,
            "capture_s": self.capture_s, "fly_s": fly_s, "wall_s": time.perf_counter() - wall0,
            "ticks": int(min(k, n_max + 1)), "chunk": self.chunk,
            "flight_s_per_s": float(sum(lg.duration_s for lg in logs) / max(fly_s, 1e-9)),
        }  # fmt: skip
        for lg in logs:
            lg.plant_info["batch"] = {k: info[k] for k in ("vehicles", "device", "graph")}
        return BatchResult(logs, info)

    def _log(self, b: int, rec: np.ndarray, code: int, tick: int, step_ms: np.ndarray, seen: np.ndarray | None,
             infos: tuple[list[dict[str, Any]], list[dict[str, Any]]]) -> FlightLog:  # fmt: skip
        """Vehicle b's FlightLog; `infos` = (plant.info(), controller.info()), made once a flight (each
        is a list over the B vehicles: asked per vehicle, the flight's tail grew as B squared)."""
        ls = self.loaded[b]
        scn = ls.scenario
        status = EXIT_CODES[code] if 0 < code < len(EXIT_CODES) else None
        if status is None:  # never left the batch: the flight ended with the loop (a bug if ever seen)
            status, tick = ExitStatus.CONTROLLER_ERROR, int(self.n_ticks[b])
        n = int(tick)
        rec = rec[:n]
        i = 0

        def take(width: int) -> np.ndarray:
            nonlocal i
            out = rec[:, i : i + width]
            i += width
            return out

        state, ref_pos, ref_vel, cmd, motors = take(NX), take(3), take(3), take(CMD_COLS), take(4)
        plant_info = {**infos[0][b], "vehicle": self.params[b].name, "model_vehicle": ls.vehicle.name,
                      "model_differences": model_differences(ls.vehicle, self.params[b])}  # as harness.flight's
        return FlightLog(
            scenario=scn.name, controller=self.controller.name, plant=self.plant.name, seed=scn.seed,
            control_dt_s=self.control_dt_s, t_s=self.control_dt_s * np.arange(n, dtype=np.float64),
            state=state, ref_pos_w_m=ref_pos, ref_vel_w_mps=ref_vel, thrust_cmd_n=cmd[:, 0].copy(),
            body_cmd=cmd[:, 1:4].copy(), command_kind=self.controller.cmd_kind, motor_thrusts_n=motors,
            step_ms=step_ms[:n].copy(), controller_info=infos[1][b], plant_info=plant_info,
            exit_status=status, exit_t_s=n * self.control_dt_s, planned_s=scn.duration_s,
            seen_state=None if seen is None else seen[:n],
            rig_info={"name": "ideal"} if self.rig is None else self.rig.info(b, n), constraints=scn.constraints,
        )  # fmt: skip


def fly_batch(loaded: list[LoadedScenario], device: str = "cpu", chunk: int = 100) -> BatchResult:
    """Build and fly one batch (all of `loaded` share batch_key). Raises BatchBuildError."""
    return Batch(loaded, device, chunk).fly()
