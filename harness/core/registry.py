"""One registry mechanism for every role: type name -> (config model, factory).

A scenario's discriminated union for a role is built from its registry (`union()`), so an
unknown `type` is invalid input naming the known ones; the conformance test drives every entry.
Adding a controller, plant, disturbance or trajectory is one module plus one `register` line.

Other packages add entries through entry points: the group `sampi.controllers` (`sampi.plants`,
`sampi.disturbances`, `sampi.trajectories`), the entry point's name the type, its object an
`Entry` (or a callable returning one). They are loaded at the registry's first use (the
scenario's unions are built from it); one that fails to load is a one-line warning naming it on
stderr, and the rest go on.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import metadata
from typing import Annotated, Any, Generic, TypeVar, Union

from pydantic import BaseModel, Field

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    name: str
    config: type[BaseModel]
    build: Callable[..., T]
    extra: str = ""  # the optional-dependency extra its builder needs ("" for none)
    summary: str = ""
    # the batched builder (harness.core.batch's roles: many vehicles in lockstep), None where the
    # type cannot batch (the batch executor refuses it, naming it)
    batch: Callable[..., Any] | None = None

    def missing(self, role: str, exc: ImportError) -> str:
        """What a user reads when the builder's import failed: the module and the extra to install."""
        hint = f" (install the '{self.extra}' extra: pip install -e '.[{self.extra}]')" if self.extra else ""
        return f"{role} {self.name} needs {exc.name or exc}{hint}"


    @property
    def description(self) -> str:
        """One line: the summary given at registration, else the config's docstring's first line."""
        doc = (self.config.__doc__ or "").strip()
        return self.summary or (doc.splitlines()[0] if doc else "")


class Registry(Generic[T]):
    """Entries of one role, in registration order; then those of the entry point group `group`
    (other packages'), loaded at first use."""

    def __init__(self, role: str, group: str = "") -> None:
        self.role = role
        self.group = group
        self._entries: dict[str, Entry[T]] = {}
        self._plugins: dict[str, str] = {}  # type name -> the entry point's value (module:object)
        self._loaded = not group

    def register(
        self, name: str, config: type[BaseModel], build: Callable[..., T], extra: str = "", summary: str = "",
        batch: Callable[..., Any] | None = None,
    ) -> None:
        if name in self._entries:
            raise ValueError(f"{self.role} {name!r} is registered twice")
        self._entries[name] = Entry(name, config, build, extra, summary, batch)

    def _load_entry_points(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for ep in sorted(metadata.entry_points(group=self.group), key=lambda e: e.name):
            try:
                obj = ep.load()
                entry = obj() if callable(obj) and not isinstance(obj, Entry) else obj
                if not isinstance(entry, Entry):
                    raise TypeError(f"{ep.value} is a {type(entry).__name__}, not a harness.core.Entry")
                if entry.name != ep.name:
                    raise ValueError(f"its Entry is named {entry.name!r}")
                if ep.name in self._entries:
                    raise ValueError(f"{self.role} {ep.name!r} is registered already")
            except Exception as e:  # a broken plug-in is its own problem, not every flight's
                reason = f"{type(e).__name__}: {e}".splitlines()[0]
                print(f"warning: {self.group} entry point {ep.name!r} ({ep.value}) not loaded: {reason}",
                      file=sys.stderr)  # fmt: skip
                continue
            self._entries[ep.name] = entry
            self._plugins[ep.name] = ep.value

    def origin(self, name: str) -> str:
        """Where an entry comes from: "" (this package) or its entry point's module:object."""
        self._load_entry_points()
        return self._plugins.get(name, "")

    def __getitem__(self, name: str) -> Entry[T]:
        self._load_entry_points()
        return self._entries[name]

    def __contains__(self, name: object) -> bool:
        self._load_entry_points()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        self._load_entry_points()
        return iter(self._entries)

    def __len__(self) -> int:
        self._load_entry_points()
        return len(self._entries)

    def names(self) -> tuple[str, ...]:
        self._load_entry_points()
        return tuple(self._entries)

    def values(self) -> list[Entry[T]]:
        self._load_entry_points()
        return list(self._entries.values())

    def union(self) -> Any:
        """The pydantic discriminated union of every entry's config, told apart by `type`."""
        self._load_entry_points()
        configs = tuple(e.config for e in self._entries.values())
        if len(configs) == 1:
            return configs[0]
        return Annotated[Union[configs], Field(discriminator="type")]  # noqa: UP007

    def config_from(self, data: dict[str, Any]) -> BaseModel:
        """Validate a config mapping whose `type` names an entry."""
        return self[data["type"]].config.model_validate(data)
