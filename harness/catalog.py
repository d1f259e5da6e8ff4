"""What a scenario file can name, for `sampi list` and `sampi schema`: every role's registry (its
entries, other packages' entry points included) and the scenario file's JSON Schema."""

from __future__ import annotations

import warnings
from typing import Any

from controller.registry import CONTROLLERS
from harness.core import Registry
from harness.disturbances import DISTURBANCES
from harness.plants import PLANTS
from harness.scenario import Scenario
from harness.trajectories import TRAJECTORIES

ROLES: dict[str, Registry[Any]] = {
    "controllers": CONTROLLERS,
    "plants": PLANTS,
    "trajectories": TRAJECTORIES,
    "disturbances": DISTURBANCES,
}
COLUMNS = ("type", "what", "needs", "from")


def listing(role: str) -> list[list[str]]:
    """One row per entry of `role`: its type name, one line saying what it is, the extra it
    needs, and where it comes from (sampi, or another package's entry point)."""
    reg = ROLES[role]
    return [
        [e.name, e.description, f"the {e.extra} extra" if e.extra else "-", reg.origin(e.name) or "sampi"]
        for e in reg.values()
    ]


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema (2020-12) of a scenario file, for editors (yaml-language-server) and CI:
    built from the same models `sampi validate` checks against, every registered type included."""
    with warnings.catch_warnings():  # defaults JSON cannot hold (numpy floats) are left out
        warnings.simplefilter("ignore")
        schema = Scenario.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, "title": "sampi scenario"}
