"""Read a ULog (plain or xz-compressed) with pyulog (the `logs` extra) into plain numpy arrays.

A file that is not a ULog, a truncated one (its last message cut short, or an xz stream that
ends early) and one pyulog found damaged bytes in are refused with one line (LogError); a log
with logger dropouts is read, and its dropouts listed.
"""

from __future__ import annotations

import contextlib
import io
import lzma
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.core import Array
from harness.logs import LogError

MAGIC = b"ULog\x01\x12\x35"
EXTRA_HINT = "install the logs extra: pip install -e '.[logs]' (pyulog)"


@dataclass
class ULogData:
    """A log's topics (instance 0 of each), parameters and messages.

    topics: name -> field -> (n,) array, with 'timestamp' in microseconds (int64); times elsewhere
    are seconds since the log's start (start_us)."""

    path: str
    start_us: int
    end_us: int
    topics: dict[str, dict[str, Array]]
    initial_params: dict[str, float | int]
    param_changes: list[tuple[float, str, float | int]]  # (t_s, name, value)
    info: dict[str, object]
    dropouts: list[tuple[float, float]] = field(default_factory=list)  # (t_s, duration_s)
    messages: list[tuple[float, str]] = field(default_factory=list)  # (t_s, text)
    instances: dict[str, int] = field(default_factory=dict)  # topic -> how many instances the log has

    @property
    def duration_s(self) -> float:
        return (self.end_us - self.start_us) * 1e-6

    def has(self, topic: str, *fields: str) -> bool:
        d = self.topics.get(topic)
        return d is not None and len(d["timestamp"]) > 0 and all(f in d for f in fields)

    def t_s(self, topic: str, key: str = "timestamp") -> Array:
        """A topic's times (n,), seconds since the log's start: `key` (timestamp_sample where the
        caller asks for it and it is set, else timestamp)."""
        d = self.topics[topic]
        ts = d["timestamp"].astype(np.int64)
        if key != "timestamp" and key in d:
            sample = d[key].astype(np.int64)
            ts = np.where(sample > 0, sample, ts)
        return np.asarray((ts - self.start_us) * 1e-6, dtype=np.float64)

    def param_at(self, name: str, t_s: float) -> float | int | None:
        """A parameter's value at log time t_s: the initial value, then each change logged."""
        value = self.initial_params.get(name)
        for t, n, v in self.param_changes:
            if n == name and t <= t_s:
                value = v
        return value


def read_bytes(path: Path) -> bytes:
    """The ULog's bytes: decompressed when the file is xz (by its magic, whatever its name)."""
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise LogError(f"{path}: cannot read it: {e.strerror or e}") from None
    if raw[:6] == b"\xfd7zXZ\x00":
        try:
            raw = lzma.decompress(raw)
        except (lzma.LZMAError, EOFError) as e:
            raise LogError(f"{path}: a corrupt or truncated xz file ({e})") from None
    return raw


def check_framing(raw: bytes, path: Path) -> None:
    """Refuse what is not a ULog, or a ULog whose last message is cut short (a truncated file)."""
    if len(raw) < 16 or raw[:7] != MAGIC:
        raise LogError(f"{path}: not a ULog file (no ULog header)")
    pos, n = 16, len(raw)
    unpack = struct.Struct("<HB").unpack_from
    while pos + 3 <= n:
        size, _ = unpack(raw, pos)
        pos += 3 + size
    if pos != n:
        raise LogError(f"{path}: truncated: its last message is cut short ({n} bytes, the message needs {pos})")


def read_ulog(path: Path | str, topics: list[str] | None = None) -> ULogData:
    """Parse the log (only `topics`, when given). Raises LogError."""
    path = Path(path)
    try:
        from pyulog import ULog
    except ImportError:
        raise LogError(f"{path}: reading a ULog needs pyulog: {EXTRA_HINT}") from None
    raw = read_bytes(path)
    check_framing(raw, path)
    try:  # pyulog prints what it skips: the reasons are ours to give
        with contextlib.redirect_stdout(io.StringIO()):
            ulog = ULog(io.BytesIO(raw), topics, disable_str_exceptions=True)
    except Exception as e:
        raise LogError(f"{path}: a corrupt ULog: {type(e).__name__}: {e}") from None
    if ulog.file_corruption:
        raise LogError(f"{path}: a corrupt ULog: pyulog found damaged data and skipped it")
    start = int(ulog.start_timestamp)
    data: dict[str, dict[str, Array]] = {}
    instances: dict[str, int] = {}
    for d in ulog.data_list:
        instances[d.name] = instances.get(d.name, 0) + 1
        if d.multi_id == 0 or d.name not in data:
            data[d.name] = {k: np.asarray(v) for k, v in d.data.items()}
    changes = [((int(t) - start) * 1e-6, str(n), v) for t, n, v in ulog.changed_parameters]
    return ULogData(
        path=str(path),
        start_us=start,
        end_us=int(ulog.last_timestamp),
        topics=data,
        initial_params=dict(ulog.initial_parameters),
        param_changes=changes,
        info=dict(ulog.msg_info_dict),
        dropouts=[((int(o.timestamp) - start) * 1e-6, o.duration * 1e-3) for o in ulog.dropouts],
        messages=[((int(m.timestamp) - start) * 1e-6, str(m.message)) for m in ulog.logged_messages],
        instances=instances,
    )
