"""What a scenario file can name, for `sampi list` and `sampi schema`: every role's registry (its
entries, other packages' entry points included) and the scenario file's JSON Schema."""

from __future__ import annotations

import warnings
from typing import Any

from controller.registry import CONTROLLERS
from harness.core import Registry
from harness.disturbances import DISTURBANCES
from harness.plants import PLANTS
from harness.rig import RIG_PARTS
from harness.scenario import Scenario
from harness.scenario_io import ScenarioError, known_rigs, load_rig
from harness.trajectories import TRAJECTORIES

ROLES: dict[str, Registry[Any]] = {
    "controllers": CONTROLLERS,
    "plants": PLANTS,
    "trajectories": TRAJECTORIES,
    "disturbances": DISTURBANCES,
    "rig_parts": RIG_PARTS,
}
FILE_ROLES = ("rigs",)  # what a scenario names by file: the rigs of fixtures/rigs/
COLUMNS = ("type", "what", "needs", "from")


def listing(role: str) -> list[list[str]]:
    """One row per entry of `role`: its type name, one line saying what it is, the extra it
    needs, and where it comes from (sampi, or another package's entry point)."""
    if role == "rigs":
        return rig_listing()
    reg = ROLES[role]
    return [
        [e.name, e.description, f"the {e.extra} extra" if e.extra else "-", reg.origin(e.name) or "sampi"]
        for e in reg.values()
    ]


def rig_listing() -> list[list[str]]:
    """One row per shipped rig (fixtures/rigs/): its name, what it is with its nominal delays, -, sampi."""
    rows = []
    for name in known_rigs():
        try:
            rig = load_rig(name)
        except ScenarioError as e:
            rows.append([name, f"cannot be read: {e.messages[0]}", "-", "sampi"])
            continue
        state_s, command_s = rig.nominal_delay_s
        what = rig.description or rig.name
        if not rig.ideal:
            what += f" (state {state_s * 1e3:.1f} ms, command {command_s * 1e3:.1f} ms late)"
        rows.append([name, what, "-", "sampi"])
    return rows


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema (2020-12) of a scenario file, for editors (yaml-language-server) and CI:
    built from the same models `sampi validate` checks against, every registered type included."""
    with warnings.catch_warnings():  # defaults JSON cannot hold (numpy floats) are left out
        warnings.simplefilter("ignore")
        schema = Scenario.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, "title": "sampi scenario"}
