"""One registry mechanism for every role: type name -> (config model, factory).

A scenario's discriminated union for a role is built from its registry (`union()`), so an
unknown `type` is invalid input naming the known ones; the conformance test drives every entry.
Adding a controller, plant, disturbance or trajectory is one module plus one `register` line.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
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

    def missing(self, role: str, exc: ImportError) -> str:
        """What a user reads when the builder's import failed: the module and the extra to install."""
        hint = f" (install the '{self.extra}' extra: pip install -e '.[{self.extra}]')" if self.extra else ""
        return f"{role} {self.name} needs {exc.name or exc}{hint}"


class Registry(Generic[T]):
    """Entries of one role, in registration order."""

    def __init__(self, role: str) -> None:
        self.role = role
        self._entries: dict[str, Entry[T]] = {}

    def register(
        self, name: str, config: type[BaseModel], build: Callable[..., T], extra: str = "", summary: str = ""
    ) -> None:
        if name in self._entries:
            raise ValueError(f"{self.role} {name!r} is registered twice")
        self._entries[name] = Entry(name, config, build, extra, summary)

    def __getitem__(self, name: str) -> Entry[T]:
        return self._entries[name]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def values(self) -> list[Entry[T]]:
        return list(self._entries.values())

    def union(self) -> Any:
        """The pydantic discriminated union of every entry's config, told apart by `type`."""
        configs = tuple(e.config for e in self._entries.values())
        if len(configs) == 1:
            return configs[0]
        return Annotated[Union[configs], Field(discriminator="type")]  # noqa: UP007

    def config_from(self, data: dict[str, Any]) -> BaseModel:
        """Validate a config mapping whose `type` names an entry."""
        return self._entries[data["type"]].config.model_validate(data)
