"""A shared-memory slot for the realtime guidance: one writer, any readers, never a torn read."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from multiprocessing import resource_tracker, shared_memory

import numpy as np

from harness.core import Array


class SharedSlot:
    """One writer, any readers: a counter and a float64 payload in shared memory, guarded by an
    flock on a lock file that readers only try (a busy slot is skipped, never waited on). Reads
    are never torn, on any memory model (the lock orders the stores; a bare seqlock would not on
    aarch64), and the kernel releases the lock of a process that dies holding it.

    Layout: [seq (int64), payload (n float64)]; seq counts completed writes.
    """

    def __init__(self, n: int, name: str | None = None) -> None:
        self.n = n
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=8 * (n + 1))
        self.name = self.shm.name
        self.lock_path = os.path.join(tempfile.gettempdir(), f"{self.name.lstrip('/')}.lock")
        self._fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o600)
        self._seq = np.ndarray((1,), dtype=np.int64, buffer=self.shm.buf, offset=0)
        self._data = np.ndarray((n,), dtype=np.float64, buffer=self.shm.buf, offset=8)
        self._owner = name is None
        if self._owner:
            self._seq[0] = 0
        else:
            # Python < 3.13 registers an attached segment with this process's resource tracker,
            # which unlinks it when this process dies: the owner's slot would vanish with it.
            with contextlib.suppress(Exception):
                resource_tracker.unregister(self.shm._name, "shared_memory")  # type: ignore[attr-defined]

    def _lock(self, wait: bool, tries: int) -> bool:
        """Take the slot's lock: blocking, or up to `tries` non-blocking attempts."""
        if wait:
            fcntl.flock(self._fd, fcntl.LOCK_EX)
            return True
        for _ in range(tries):
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return True
            except BlockingIOError:
                continue
        return False

    def write(self, values: Array, wait: bool = True, tries: int = 20) -> bool:
        """Publish values. wait=False (the control loop's side, which never waits) gives up and
        returns False when the slot stays busy."""
        if not self._lock(wait, tries):
            return False
        try:
            self._data[:] = values
            self._seq[0] += 1
            return True
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    def try_read(self, out: Array, tries: int = 20) -> int | None:
        """Copy the payload into out and return its seq, or None if the slot stayed busy."""
        if not self._lock(False, tries):
            return None
        try:
            out[:] = self._data
            return int(self._seq[0])
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    def close(self) -> None:
        if self._fd < 0:
            return
        del self._seq, self._data
        self.shm.close()
        os.close(self._fd)
        self._fd = -1
        if self._owner:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.lock_path)
