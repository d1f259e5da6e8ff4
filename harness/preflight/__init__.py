"""`sampi preflight`: the checklist before the vehicle flies, run by the operator and by
`sampi run --backend mavlink` before it arms.

    limits   the thresholds (PreflightLimits) and `--limits FILE`
    measure  what is measured over the link (one bounded window) and on this machine
    checks   the checks: pure functions of the measurements -> pass / warn / fail / skip
    report   the table, preflight.json and preflight.md
    run      `preflight_command` (the CLI) and `RunGate` (the run's gate)

Needs the `vehicle` extra (mavsdk, pymavlink).
"""

from harness.preflight.checks import CHECK_NAMES, Check
from harness.preflight.limits import PreflightLimits, load_limits
from harness.preflight.run import PreflightInputError, PreflightResult, RunGate, preflight_command, run_preflight

__all__ = [
    "CHECK_NAMES",
    "Check",
    "PreflightInputError",
    "PreflightLimits",
    "PreflightResult",
    "RunGate",
    "load_limits",
    "preflight_command",
    "run_preflight",
]
