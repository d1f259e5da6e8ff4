"""Gates: Metrics x the controller's gate set (Scenario.gates_for) -> Verdict. Pure.

How the end of a flight is judged (the README's exit-code table holds the same rows):

| exit status                                   | crash gate                   | metric gates            |
|-----------------------------------------------|------------------------------|-------------------------|
| completed                                     | passes                       | judged on the flight    |
| crashed, `crash: must_not`                    | fails                        | judged on the part flown|
| crashed, `crash: allowed`                     | passes; `whole_flight` fails | fail: need the whole flight |
| crashed, `crash: expected`                    | passes                       | judged on the part flown|
| completed, `crash: expected`                  | fails                        | judged                  |
| diverged, interrupted, terminated, error, aborted | never a pass (completed = False)                       |
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from harness.core import ExitStatus
from harness.metrics import Metrics
from harness.scenario import DEFAULT_GATES, Gates, GateSet
from harness.texttable import TextTable


@dataclass(frozen=True)
class GateResult:
    name: str
    value: float | str
    limit: float | str
    passed: bool
    note: str = ""


@dataclass(frozen=True)
class Verdict:
    gates: list[GateResult]
    completed: bool  # False: the flight stopped for a reason that is never a pass
    status: ExitStatus = ExitStatus.COMPLETED
    gate_set: str = DEFAULT_GATES  # which of the scenario's sets judged: `default` or a controller type

    @property
    def passed(self) -> bool:
        return self.completed and all(g.passed for g in self.gates)

    @property
    def exit_code(self) -> int:
        """0 passed, 1 failed or did not complete, 130 interrupted, 143 terminated."""
        if self.status is ExitStatus.INTERRUPTED:
            return 130
        if self.status is ExitStatus.TERMINATED:
            return 143
        return 0 if self.passed else 1

    @property
    def word(self) -> str:
        """PASS, FAIL, or what stopped the flight (INTERRUPTED, TERMINATED, DIVERGED, ...)."""
        if not self.completed:
            return self.status.name.replace("_", " ")
        return "PASS" if self.passed else "FAIL"

    def as_list(self) -> list[dict[str, object]]:
        return [asdict(g) for g in self.gates]

    def table(self, scenario: str) -> TextTable:
        """The gate table a run prints (in process and over MAVLink alike)."""
        rows = []
        for g in self.gates:
            value = f"{g.value:.4f}" if isinstance(g.value, float) else str(g.value)
            result = ("pass" if g.passed else "FAIL") + (f" ({g.note})" if g.note else "")
            rows.append([g.name, value, str(g.limit), result])
        return TextTable(f"{scenario}: {self.word} (gates: {self.gate_set})", GATE_COLUMNS, rows)


GATE_COLUMNS = ("gate", "value", "limit", "result")


def _le(name: str, value: float, limit: float | None, whole_needed: bool) -> list[GateResult]:
    if limit is None:
        return []
    if whole_needed:
        return [GateResult(name, value, limit, False, "the flight ended early: this gate needs the whole flight")]
    return [GateResult(name, value, limit, bool(math.isfinite(value) and value <= limit))]


def judge(metrics: Metrics, gates: Gates | GateSet) -> Verdict:
    """The verdict under `scenario.gates_for()` (the flying controller's set), or under one bare
    set of Gates (recorded as the default)."""
    gate_set, gates = gates if isinstance(gates, GateSet) else GateSet(DEFAULT_GATES, gates)
    status = metrics.exit_status
    crashed = status.crashed
    whole_needed = crashed and gates.crash == "allowed"
    out: list[GateResult] = []
    out += _le("mae_m", metrics.mae_m, gates.mae_m_max, whole_needed)
    out += _le("rmse_m", metrics.rmse_m, gates.rmse_m_max, whole_needed)
    out += _le("max_error_m", metrics.max_error_m, gates.max_error_m_max, whole_needed)
    out += _le("violation_s", metrics.violation_s, gates.violation_s_max, whole_needed)
    crash_value = f"crashed ({status.name.lower()})" if crashed else "no crash"
    if gates.crash == "must_not":
        out.append(GateResult("crash", crash_value, "must_not", not crashed))
    elif gates.crash == "expected":
        out.append(GateResult("crash", crash_value, "expected", crashed))
    else:
        out.append(GateResult("crash", crash_value, "allowed", True))
        if crashed:  # a flight that ends early passes only under `crash: expected`
            out.append(
                GateResult("whole_flight", f"{metrics.flown_s:.2f} of {metrics.planned_s:.2f} s", "the whole duration",
                           False, "under crash: allowed the crash is no failure, but the flight must complete")
            )  # fmt: skip
    return Verdict(gates=out, completed=not status.stopped, status=status, gate_set=gate_set)
