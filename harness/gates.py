"""Gates: Metrics x Scenario.gates -> Verdict. Pure."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from harness.metrics import Metrics
from harness.scenario import Gates


@dataclass(frozen=True)
class GateResult:
    name: str
    value: float | str
    limit: float | str
    passed: bool


@dataclass(frozen=True)
class Verdict:
    gates: list[GateResult]
    completed: bool

    @property
    def passed(self) -> bool:
        return self.completed and all(g.passed for g in self.gates)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def as_list(self) -> list[dict[str, object]]:
        return [asdict(g) for g in self.gates]


def _le(name: str, value: float, limit: float | None) -> list[GateResult]:
    if limit is None:
        return []
    return [GateResult(name, value, limit, bool(math.isfinite(value) and value <= limit))]


def judge(metrics: Metrics, gates: Gates) -> Verdict:
    """Every configured gate; a flight that crashed is judged on the part it flew.

    An interrupted flight or one whose controller raised never passes (completed=False).
    """
    out: list[GateResult] = []
    out += _le("mae_m", metrics.mae_m, gates.mae_m_max)
    out += _le("rmse_m", metrics.rmse_m, gates.rmse_m_max)
    out += _le("max_error_m", metrics.max_error_m, gates.max_error_m_max)
    crash_value = "crashed" if metrics.crashed else "no crash"
    if gates.crash == "must_not":
        out.append(GateResult("crash", crash_value, "must_not", not metrics.crashed))
    elif gates.crash == "expected":
        out.append(GateResult("crash", crash_value, "expected", metrics.crashed))
    else:
        out.append(GateResult("crash", crash_value, "allowed", True))
    completed = metrics.exit_status not in ("interrupted", "controller_error")
    return Verdict(gates=out, completed=completed)
