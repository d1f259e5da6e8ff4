"""Where the runs fly: `LocalExecutor` (a pool of J warm worker processes on this machine),
`BatchExecutor` (lockstep batches of vehicles on one device) or `RayExecutor` (one Ray task per
run, or per batch with `batch=True`, on a local Ray instance or a cluster, GPUs per task if asked).
Each yields (job, record, files) as runs finish, in completion order; the driver writes them.

No queue of our own: the pool's and Ray's schedulers hand out the runs.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import socket
import sys
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from harness.suite.matrix import SuiteInputError
from harness.suite.worker import Job, error_record, pool_init, run_job

Result = tuple[Job, dict[str, Any], dict[str, bytes]]


class Executor(Protocol):
    name: str

    def run(self, jobs: list[Job]) -> Iterator[Result]: ...

    def stop(self) -> None:
        """End every worker now (Ctrl-C, SIGTERM): runs in flight are lost, not recorded."""

    def close(self) -> None: ...


class LocalExecutor:
    """J worker processes (forkserver), reused for every run; each warms up once."""

    name = "local"

    def __init__(self, jobs: int, warm: tuple[str, ...] = (), device: str = "cpu") -> None:
        self.jobs, self.warm, self.device = jobs, warm, device
        self.pool = self._pool()

    def _pool(self) -> ProcessPoolExecutor:
        ctx = mp.get_context("forkserver")
        return ProcessPoolExecutor(
            max_workers=self.jobs, mp_context=ctx, initializer=pool_init, initargs=(self.warm, self.device)
        )

    def run(self, jobs: list[Job]) -> Iterator[Result]:
        """A run whose worker dies (killed, out of memory) is tried once more in a fresh pool,
        then recorded as an error; the others go on."""
        attempts: dict[str, int] = {}
        pending = list(jobs)
        while pending:
            futures: dict[Future[Any], Job] = {self.pool.submit(run_job, j): j for j in pending}
            pending = []
            broken = False
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    job = futures.pop(fut)
                    try:
                        rec, files = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        attempts[job.run_id] = attempts.get(job.run_id, 0) + 1
                        if attempts[job.run_id] >= 2:
                            yield job, error_record(job, "the worker process died (twice)"), {}
                        else:
                            pending.append(job)
                        continue
                    except Exception as e:  # e.g. a result that does not pickle
                        rec, files = error_record(job, f"{type(e).__name__}: {e}"), {}
                    yield job, rec, files
            if broken:
                self.pool.shutdown(wait=False, cancel_futures=True)
                self.pool = self._pool()

    def stop(self) -> None:
        for p in list((getattr(self.pool, "_processes", None) or {}).values()):
            if p.is_alive():
                p.terminate()
        self.pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def check_address(address: str, timeout_s: float = 3.0) -> None:
    """A HOST:PORT (or ray://HOST:PORT) that answers a TCP connect, else SuiteInputError."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise SuiteInputError([f"--ray-address {address}: write it as auto, HOST:PORT or ray://HOST:PORT"])
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise SuiteInputError([f"--ray-address {address}: unreachable ({e.strerror or e})"]) from None


def check_gpus(gpus_per_task: float, totals: dict[str, float], nodes: list[dict[str, Any]]) -> str:
    """Why a Ray cluster cannot run tasks of `gpus_per_task` GPUs ("" when it can): none of its
    nodes has that many. `totals`: ray.cluster_resources(); `nodes`: ray.nodes()."""
    if gpus_per_task <= 0:
        return ""
    what = f"--gpus-per-task {gpus_per_task:g}"
    cpus, gpus = totals.get("CPU", 0.0), totals.get("GPU", 0.0)
    alive = [n for n in nodes if n.get("Alive", True)]
    nodes_s = f"{len(alive)} node{'s' if len(alive) != 1 else ''}"
    if gpus <= 0:
        return f"{what}: the Ray cluster has no GPU (it has {cpus:g} CPUs and 0 GPUs on {nodes_s})"
    most = max((float((n.get("Resources") or {}).get("GPU", 0.0)) for n in alive), default=0.0)
    if gpus_per_task > most:
        return (f"{what}: no node of the Ray cluster has {gpus_per_task:g} GPUs (it has {gpus:g} GPUs on {nodes_s}, "
                f"at most {most:g} on one)")  # fmt: skip
    return ""


class RayExecutor:
    """One Ray task per run (num_cpus=1, num_gpus=`gpus_per_task`), results taken as they finish
    (`ray.wait`). With `batch`, the runs are planned as BatchExecutor.plan plans them: each batch
    is one Ray task that flies it (harness.batch) on `device` and returns every vehicle's record
    and files; the runs that cannot batch are ordinary tasks.

    address None: a Ray instance already initialized in this process, else a local one with
    `jobs` CPUs; "auto": the cluster this machine belongs to (`ray start` ran here);
    HOST:PORT: the head node's GCS address; ray://HOST:PORT: the Ray client server. Every node
    needs sampi installed with the same code (the scenario travels with the task; the run
    folder's files come back with the result). A task given GPUs sees them as cuda:0.. (Ray sets
    CUDA_VISIBLE_DEVICES), hence `device` cuda:0. A cluster where no node has `gpus_per_task`
    GPUs is refused (SuiteInputError) before anything runs."""

    name = "ray"

    def __init__(
        self, address: str | None, jobs: int, warm: tuple[str, ...] = (), device: str = "cpu",
        gpus_per_task: float = 0.0, batch: bool = False, max_vehicles: int = 1024,
    ) -> None:  # fmt: skip
        if address is not None:
            check_address(address)
        try:
            import ray
        except ImportError:
            raise SuiteInputError(
                ["--executor ray: ray is not installed (pip install -e '.[cluster]')"]
            ) from None
        self.ray = ray
        self.warm, self.device, self.gpus_per_task, self.batch = warm, device, gpus_per_task, batch
        self.name = "ray-batch" if batch else "ray"  # suite.json's executor
        self.max_vehicles = max_vehicles
        self.started = False
        if not ray.is_initialized():
            try:
                if address is None:
                    ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
                else:
                    ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
            except (ConnectionError, RuntimeError, ValueError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise SuiteInputError([f"--ray-address {address}: cannot connect ({first})"]) from None
            self.started = True
        problem = check_gpus(gpus_per_task, ray.cluster_resources(), ray.nodes()) if gpus_per_task > 0 else ""
        if problem:
            self.close()
            raise SuiteInputError([problem])
        self.task = ray.remote(num_cpus=1, num_gpus=gpus_per_task)(run_job)
        self.batch_task = ray.remote(num_cpus=1, num_gpus=gpus_per_task)(fly_group_on_ray)
        self.refs: list[Any] = []
        self.notes: list[str] = []
        self.batches: list[dict[str, Any]] = []  # each batch's record, as BatchExecutor's

    def run(self, jobs: list[Job]) -> Iterator[Result]:
        groups: list[list[Job]] = []
        singles = list(jobs)
        if self.batch:
            import sys

            groups, rest = BatchExecutor(1, self.warm, self.device, self.max_vehicles).plan(jobs)
            singles = [j for j, _ in rest]
            gpus = f"{self.gpus_per_task:g} GPU" + ("s" if self.gpus_per_task != 1 else "")
            head = f"ray: {{runs}} runs in {{batches}} batches on {self.device}, one Ray task each with {gpus}"
            self.notes = plan_notes(groups, rest, head, "ray: {n} runs fly as single Ray tasks instead: {why}")
            for line in self.notes:
                print(line, file=sys.stderr)
        # ref -> (a batch?, its runs)
        by_ref: dict[Any, tuple[bool, list[Job]]] = {self.batch_task.remote(g, self.device): (True, g) for g in groups}
        by_ref.update({self.task.remote(j, self.warm): (False, [j]) for j in singles})
        self.refs = list(by_ref)
        remaining = list(by_ref)
        while remaining:
            done, remaining = self.ray.wait(remaining, num_returns=1)
            for ref in done:
                is_batch, group = by_ref[ref]
                try:
                    if is_batch:
                        info, results = self.ray.get(ref)
                        if info is not None:
                            self.batches.append(info)
                    else:
                        results = [self.ray.get(ref)]
                except Exception as e:  # the task or its worker failed
                    why = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                    results = [(error_record(j, why), {}) for j in group]
                for j, (rec, files) in zip(group, results, strict=True):
                    yield j, rec, files

    def stop(self) -> None:
        for ref in self.refs:
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        self.close()

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
            self.started = False


def fly_group(
    group: list[Job], device: str, where: dict[str, Any] | None = None, jobs: int = 1
) -> tuple[dict[str, Any] | None, list[tuple[dict[str, Any], dict[str, bytes]]]]:
    """Fly one batch (its runs share harness.batch.batch_key) on `device`: (the batch's record,
    [(record, files)] of each run in `group`'s order, as harness.suite.worker.record_flight makes
    them, on `jobs` processes: record_group); `where` (e.g. the Ray node) joins the batch's record.
    A batch that cannot be built or raises while it flies is an error record for each run (the
    batch's record None); a run's judging or writing that raises (a bug) raises here, as in the
    local executor's tail."""
    import time

    from harness.batch import Batch
    from harness.core.batch import BatchBuildError

    t0 = time.perf_counter()
    try:
        batch = Batch([j.loaded for j in group], device)
        build_s = time.perf_counter() - t0
        result = batch.fly()
    except Exception as e:  # BatchBuildError, a missing Warp, a kernel that raised
        why = f"batch: {e}" if isinstance(e, BatchBuildError) else f"batch: {type(e).__name__}: {e}"
        return None, [(error_record(j, why), {}) for j in group]
    info = {**result.info, "build_s": build_s, **(where or {})}
    timing = {"build_s": build_s / len(group), "fly_s": result.info["fly_s"] / len(group)}
    return info, record_group(group, result.logs, timing, {"batch": info}, jobs)


# What record_group's forked processes read: set just before the pool forks, cleared after.
_TAIL: tuple[list[Job], list[Any], dict[str, float], dict[str, Any]] | None = None
RECORD_MIN_PER_PROCESS = 8  # fewer runs a process than this: recorded here, one after another


def _record_init() -> None:
    """A forked recorder's initializer: Ctrl-C reaches the whole process group and SIGTERM's
    handler is the suite's (it raises): the suite ends the pool itself, so they ignore the one and
    take the other's default (no traceback from a recorder)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _record_slice(bounds: tuple[int, int]) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    from harness.suite.worker import record_flight

    assert _TAIL is not None, "record_group's slice outside its forked pool"
    group, logs, timing, extra = _TAIL
    return [record_flight(group[i], logs[i], timing, extra) for i in range(*bounds)]


def record_group(
    group: list[Job], logs: list[Any], timing: dict[str, float], extra: dict[str, Any], jobs: int
) -> list[tuple[dict[str, Any], dict[str, bytes]]]:
    """Each flown log judged and recorded as its run (worker.record_flight), in `group`'s order. On
    a GPU a batch's flights take less time than judging and writing them one after another (14 ms
    a run on one core), so with jobs > 1 and enough runs the logs are recorded by `jobs` processes
    forked from this one (they read the logs from it, no copy sent; Linux only, elsewhere or if
    the pool breaks: here, one after another; a record a run either way, the same bytes)."""
    global _TAIL
    from harness.suite.worker import record_flight

    n = len(group)
    workers = min(jobs, n // RECORD_MIN_PER_PROCESS)
    if workers > 1 and sys.platform.startswith("linux"):  # fork: not on macOS (its libraries are not fork-safe)
        cuts = [n * i // (4 * workers) for i in range(4 * workers + 1)]
        _TAIL = (group, logs, timing, extra)
        try:
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"), initializer=_record_init) as pool:
                parts = list(pool.map(_record_slice, itertools.pairwise(cuts)))
            return [r for part in parts for r in part]
        except (BrokenProcessPool, OSError) as e:
            logging.getLogger(__name__).warning("record_group: the forked pool failed (%s); recording here", e)
        finally:
            _TAIL = None
    return [record_flight(j, log, timing, extra) for j, log in zip(group, logs, strict=True)]


def fly_group_on_ray(
    group: list[Job], device: str
) -> tuple[dict[str, Any] | None, list[tuple[dict[str, Any], dict[str, bytes]]]]:
    """fly_group as a Ray task; the batch's record says where it flew (the node, the GPU ids Ray
    gave the task: CUDA_VISIBLE_DEVICES, so that `device` cuda:0 is the first of them)."""
    import ray

    where = {"ray": {"node_id": ray.get_runtime_context().get_node_id(),
                     "gpu_ids": [str(g) for g in ray.get_gpu_ids()]}}  # fmt: skip
    return fly_group(group, device, where)


def plan_notes(batches: list[list[Job]], rest: list[tuple[Job, str]], head: str, fallback: str) -> list[str]:
    """The lines that say how a suite was split: `head` with {runs} and {batches}, then one
    `fallback` line ({n}, {why}) per reason that runs could not batch."""
    reasons: dict[str, int] = {}
    for _, why in rest:
        reasons[why] = reasons.get(why, 0) + 1
    lines = [head.format(runs=sum(map(len, batches)), batches=len(batches))]
    return lines + [fallback.format(n=n, why=why) for why, n in reasons.items()]


class BatchExecutor:
    """The runs that share a controller type, a plant type and the rates fly in lockstep as one
    batch of vehicles on `device` (harness.batch), at most `max_vehicles` a batch; each vehicle is
    judged and recorded as its own run. Runs that cannot batch (harness.batch.batch_problem) fly on
    a LocalExecutor of `jobs` workers; `notes` says which and why (the CLI prints it)."""

    name = "batch"

    def __init__(self, jobs: int, warm: tuple[str, ...] = (), device: str = "cpu", max_vehicles: int = 1024) -> None:
        self.jobs, self.warm, self.device, self.max_vehicles = jobs, warm, device, max_vehicles
        self.local: LocalExecutor | None = None
        self.notes: list[str] = []
        self.batches: list[dict[str, Any]] = []  # each batch's record (harness.batch.BatchResult.info)

    def plan(self, jobs: list[Job]) -> tuple[list[list[Job]], list[tuple[Job, str]]]:
        """(batches, [(job, why it cannot batch)]); a batch's runs share harness.batch.batch_key."""
        from harness.batch import batch_key, batch_problem

        groups: dict[Any, list[Job]] = {}
        rest: list[tuple[Job, str]] = []
        for j in jobs:
            why = batch_problem(j.loaded)
            if why:
                rest.append((j, why))
            else:
                groups.setdefault(batch_key(j.loaded), []).append(j)
        batches = [g[i : i + self.max_vehicles] for g in groups.values() for i in range(0, len(g), self.max_vehicles)]
        return batches, rest

    def run(self, jobs: list[Job]) -> Iterator[Result]:
        import sys

        batches, rest = self.plan(jobs)
        self.notes = plan_notes(batches, rest, f"batch: {{runs}} runs in {{batches}} batches on {self.device}",
                                "batch: {n} runs fly on the local executor instead: {why}")  # fmt: skip
        for line in self.notes:
            print(line, file=sys.stderr)
        for group in batches:
            info, results = fly_group(group, self.device, jobs=self.jobs)
            if info is not None:
                self.batches.append(info)
            for j, (rec, files) in zip(group, results, strict=True):
                yield j, rec, files
        if rest:
            self.local = LocalExecutor(self.jobs, self.warm, self.device)
            yield from self.local.run([j for j, _ in rest])

    def stop(self) -> None:
        if self.local is not None:
            self.local.stop()

    def close(self) -> None:
        if self.local is not None:
            self.local.close()
