"""Where the runs fly: `LocalExecutor` (a pool of J warm worker processes on this machine) or
`RayExecutor` (one Ray task per run, on a local Ray instance or a cluster). Both yield
(job, record, files) as runs finish, in completion order; the driver writes them.

No queue of our own: the pool's and Ray's schedulers hand out the runs.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import socket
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


class RayExecutor:
    """One Ray task per run (num_cpus=1), results taken as they finish (`ray.wait`).

    address None: a Ray instance already initialized in this process, else a local one with
    `jobs` CPUs; "auto": the cluster this machine belongs to (`ray start` ran here);
    HOST:PORT: the head node's GCS address; ray://HOST:PORT: the Ray client server. Every node
    needs sampi installed with the same code (the scenario travels with the task; the run
    folder's files come back with the result)."""

    name = "ray"

    def __init__(self, address: str | None, jobs: int, warm: tuple[str, ...] = (), device: str = "cpu") -> None:
        if address is not None:
            check_address(address)
        try:
            import ray
        except ImportError:
            raise SuiteInputError(
                ["--executor ray: ray is not installed (pip install -e '.[cluster]')"]
            ) from None
        self.ray = ray
        self.warm, self.device = warm, device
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
        self.task = ray.remote(num_cpus=1)(run_job)
        self.refs: list[Any] = []

    def run(self, jobs: list[Job]) -> Iterator[Result]:
        by_ref = {self.task.remote(j, self.warm): j for j in jobs}
        self.refs = list(by_ref)
        remaining = list(by_ref)
        while remaining:
            done, remaining = self.ray.wait(remaining, num_returns=1)
            for ref in done:
                job = by_ref[ref]
                try:
                    rec, files = self.ray.get(ref)
                except Exception as e:  # the task or its worker failed
                    rec, files = error_record(job, f"{type(e).__name__}: {str(e).splitlines()[0]}"), {}
                yield job, rec, files

    def stop(self) -> None:
        for ref in self.refs:
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        self.close()

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
            self.started = False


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
        import time

        from harness.batch import Batch
        from harness.core.batch import BatchBuildError
        from harness.suite.worker import record_flight

        batches, rest = self.plan(jobs)
        reasons: dict[str, int] = {}
        for _, why in rest:
            reasons[why] = reasons.get(why, 0) + 1
        self.notes = [f"batch: {sum(map(len, batches))} runs in {len(batches)} batches on {self.device}"]
        self.notes += [f"batch: {n} runs fly on the local executor instead: {why}" for why, n in reasons.items()]
        for line in self.notes:
            print(line, file=sys.stderr)
        for group in batches:
            t0 = time.perf_counter()
            try:
                batch = Batch([j.loaded for j in group], self.device)
            except (BatchBuildError, ImportError, ValueError) as e:
                for j in group:
                    yield j, error_record(j, f"batch: {e}"), {}
                continue
            build_s = time.perf_counter() - t0
            result = batch.fly()
            self.batches.append({**result.info, "build_s": build_s})
            share = {"batch": {**result.info, "build_s": build_s}}
            for j, log in zip(group, result.logs, strict=True):
                timing = {"build_s": build_s / len(group), "fly_s": result.info["fly_s"] / len(group)}
                rec, files = record_flight(j, log, timing, extra=share)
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
