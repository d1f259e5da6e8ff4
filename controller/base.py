"""What every controller config shares: a `type` naming its registry entry."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class ControllerConfigBase(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    type: str
