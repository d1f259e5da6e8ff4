"""A ULog writer, written from PX4's "ULog File Format" specification (docs.px4.io, dev_log/
ulog_file_format): no pyulog needed.

    header      "ULog" 0x01 0x12 0x35, version 0x01, uint64 start timestamp (us)       16 bytes
    messages    uint16 msg_size (bytes after this 3-byte header), uint8 msg_type, payload
      'B' flag bits (first)  uint8 compat[8], uint8 incompat[8], uint64 appended_offsets[3]
      'I' info               uint8 key_len, key "type name", value
      'P' parameter          as 'I' (key "int32_t NAME" or "float NAME")
      'F' format             "name:type field;type field;..." (the first field: uint64_t timestamp)
      'A' subscription       uint8 multi_id, uint16 msg_id, the format's name
      'D' data               uint16 msg_id, the fields packed as the format lists them
      'L' logged string      uint8 level ('0'..'7'), uint64 timestamp, text

Little endian; the fields are packed in the order given (no padding: a format without padding
fields is valid, pyulog and PX4's tools read it). Data messages are written in time order.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
_TYPES = {
    "int8_t": "<i1", "uint8_t": "<u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
    "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
    "bool": "<u1", "char": "S1",
}  # fmt: skip


def _field_dtype(type_str: str) -> tuple[str, tuple[int, ...]]:
    """("float[3]") -> ("<f4", (3,)); ("uint64_t") -> ("<u8", ())."""
    base, _, rest = type_str.partition("[")
    if base not in _TYPES:
        raise ValueError(f"ULog has no type {base!r} (known: {', '.join(_TYPES)})")
    return _TYPES[base], ((int(rest.rstrip("]")),) if rest else ())


@dataclass
class Topic:
    """One logged message format and its subscription; rows added with ULogWriter.add_rows."""

    name: str
    fields: list[tuple[str, str]]  # (type, name) after the timestamp
    msg_id: int
    multi_id: int = 0
    rows: list[np.ndarray] = field(default_factory=list)

    def dtype(self) -> np.dtype:
        spec = [("msg_size", "<u2"), ("msg_type", "u1"), ("msg_id", "<u2"), ("timestamp", "<u8")]
        spec += [(name, *_field_dtype(t)) for t, name in self.fields]  # type: ignore[misc]
        return np.dtype(spec)


class ULogWriter:
    """Build a ULog in memory: info, parameters, topics and their rows, logged strings; then
    to_bytes() (or write(path))."""

    def __init__(self, start_us: int = 0) -> None:
        self.start_us = int(start_us)
        self._info: list[bytes] = []
        self._params: list[bytes] = []
        self.topics: list[Topic] = []
        self._strings: list[tuple[int, bytes]] = []

    def info(self, key: str, value: str | int | float) -> None:
        """An information message: a string, an int32 or a float."""
        self._info.append(_message("I", _key_value(key, value)))

    def param(self, name: str, value: int | float) -> None:
        """An initial parameter: an int32 (an int) or a float."""
        self._params.append(_message("P", _key_value(name, value)))

    def topic(self, name: str, fields: list[tuple[str, str]], multi_id: int = 0) -> Topic:
        """A topic `name` with (type, field) pairs (after the uint64_t timestamp, added here)."""
        for t, _ in fields:
            _field_dtype(t)
        topic = Topic(name, list(fields), msg_id=len(self.topics), multi_id=multi_id)
        self.topics.append(topic)
        return topic

    def add_rows(self, topic: Topic, t_us: Any, columns: dict[str, Any]) -> None:
        """Rows at timestamps t_us (n,) (microseconds); columns: field -> (n,) or (n, k) for a
        field of k elements; a field left out is zero."""
        dt = topic.dtype()
        n = len(t_us)
        rows = np.zeros(n, dtype=dt)
        rows["msg_size"] = dt.itemsize - 3
        rows["msg_type"] = ord("D")
        rows["msg_id"] = topic.msg_id
        rows["timestamp"] = np.asarray(t_us, dtype=np.int64)
        known = {name for _, name in topic.fields}
        for name, values in columns.items():
            if name not in known:
                raise KeyError(f"{topic.name} has no field {name!r}")
            rows[name] = values
        topic.rows.append(rows)

    def log(self, t_us: int, text: str, level: int = 6) -> None:
        """A logged string (level 0 emergency .. 7 debug; 6 info)."""
        payload = struct.pack("<BQ", ord(str(level)), int(t_us)) + text.encode()
        self._strings.append((int(t_us), _message("L", payload)))

    def to_bytes(self) -> bytes:
        out = [MAGIC, struct.pack("<BQ", VERSION, self.start_us)]
        out.append(_message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
        for topic in self.topics:
            fmt = ";".join(["uint64_t timestamp", *(f"{t} {name}" for t, name in topic.fields)]) + ";"
            out.append(_message("F", f"{topic.name}:{fmt}".encode()))
        out += self._info
        out += self._params
        for topic in self.topics:
            out.append(_message("A", struct.pack("<BH", topic.multi_id, topic.msg_id) + topic.name.encode()))
        # the data in time order: every row as (timestamp, its bytes), logged strings among them
        items: list[tuple[int, int, bytes]] = []
        for topic in self.topics:
            for block in topic.rows:
                raw = block.tobytes()
                size = block.dtype.itemsize
                for i, t in enumerate(block["timestamp"].tolist()):
                    items.append((t, 1, raw[i * size : (i + 1) * size]))
        items += [(t, 0, b) for t, b in self._strings]
        items.sort(key=lambda it: (it[0], it[1]))
        out += [b for _, _, b in items]
        return b"".join(out)

    def write(self, path: object) -> None:
        from pathlib import Path

        Path(str(path)).write_bytes(self.to_bytes())


def _message(kind: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"a ULog message holds at most 65535 bytes (got {len(payload)})")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _key_value(key: str, value: str | int | float) -> bytes:
    """The payload of an information or parameter message: key_len, "type key", the value."""
    if isinstance(value, str):
        data = value.encode()
        k = f"char[{len(data)}] {key}"
    elif isinstance(value, bool | int):
        data, k = struct.pack("<i", int(value)), f"int32_t {key}"
    else:
        data, k = struct.pack("<f", float(value)), f"float {key}"
    kb = k.encode()
    return bytes([len(kb)]) + kb + data
