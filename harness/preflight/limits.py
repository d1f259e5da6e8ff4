"""The preflight's thresholds: defaults for the rig (Jetson + PX4 + mocap) and `sim-vehicle`, and
the `--limits FILE` YAML that changes any of them (unknown or invalid fields: exit 2, located)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, ValidationError, model_validator

from harness.core import StrictModel
from harness.feasibility import THRUST_MARGIN
from harness.scenario_io import ScenarioError, message, read_yaml, where


class PreflightLimits(StrictModel):
    """Every threshold the checks judge against (names carry their units)."""

    # measuring
    window_s: float = Field(2.0, gt=0, le=60, description="how long the link, streams and latency are measured")
    heartbeat_timeout_s: float = Field(5.0, gt=0, le=120, description="no heartbeat within this: exit 2")
    deadline_steps: int = Field(300, ge=20, le=100_000, description="controller steps timed (after 30 warm-up)")
    # link
    heartbeat_min_hz: float = Field(0.8, ge=0, description="PX4 sends 1 Hz")
    latency_warn_ms: float = Field(20.0, gt=0, description="round trip (TIMESYNC, else PING), median")
    latency_max_ms: float = Field(50.0, gt=0)
    loss_warn_pct: float = Field(
        2.0, ge=0, le=100,
        description="from the MAVLink sequence numbers; PX4 v1.16 SITL skips 0.3-1.7 % of its own on localhost "
        "(messages it never sent), so a gap is not always a loss",
    )
    loss_max_pct: float = Field(5.0, ge=0, le=100)
    # battery
    battery_warn_pct: float = Field(40.0, ge=0, le=100, description="QGroundControl's default low-battery warning")
    battery_min_pct: float = Field(25.0, ge=0, le=100)
    cell_warn_v: float = Field(3.7, gt=0)
    cell_min_v: float = Field(3.5, gt=0, description="per cell, under no load")
    # state stream
    state_rate_hz: float | None = Field(None, gt=0, le=1000, description="ODOMETRY rate requested; default: control_hz")
    state_min_fraction: float = Field(0.75, gt=0, le=1, description="of the requested rate (150 of 200 Hz)")
    state_max_gap_s: float = Field(0.2, gt=0, description="longest wait for a new (newer time_usec) state")
    mocap_min_rate_hz: float = Field(150.0, ge=0, description="--mocap: the stream received (of 200 Hz offered)")
    mocap_forward_max_ms: float = Field(5.0, gt=0, description="--mocap: receipt to ODOMETRY sent, p99")
    estimate_max_m: float = Field(
        0.1, gt=0, description="the vehicle's estimate at rest against the mocap (fail) or its ground truth (warn)"
    )
    # parameters
    of_loss_max_s: float = Field(1.0, gt=0, description="COM_OF_LOSS_T upper bound")
    rcl_except_offboard: bool = Field(
        True, description="COM_RCL_EXCEPT's offboard bit is checked (a warning without it: see the check)"
    )
    hover_tolerance: float = Field(0.05, gt=0, description="|MPC_THR_HOVER - predicted|, normalized thrust")
    thr_mdl_fac_tolerance: float = Field(0.1, gt=0, description="|THR_MDL_FAC - the vehicle file's|")
    geofence_margin_m: float = Field(1.0, ge=0, description="the trajectory stays this far inside GF_MAX_*")
    # this machine
    deadline_fraction: float = Field(0.5, gt=0, le=1, description="controller step p99 below this of the period")
    guidance_min_fraction: float = Field(0.8, gt=0, le=1, description="realtime guidance: solves/s of rate_hz")
    disk_warn_mib: float = Field(1024.0, ge=0)
    disk_min_mib: float = Field(200.0, ge=0)
    thrust_max_fraction: float = Field(
        THRUST_MARGIN, gt=0, le=1, description="peak thrust the trajectory needs / motors' total"
    )

    @model_validator(mode="after")
    def _ordered(self) -> PreflightLimits:
        pairs = (("latency_warn_ms", "latency_max_ms"), ("loss_warn_pct", "loss_max_pct"),
                 ("battery_min_pct", "battery_warn_pct"), ("cell_min_v", "cell_warn_v"),
                 ("disk_min_mib", "disk_warn_mib"))  # fmt: skip
        for lo, hi in pairs:
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(f"{lo} ({getattr(self, lo)}) must be <= {hi} ({getattr(self, hi)})")
        return self


def load_limits(path: Path | None, **overrides: object) -> PreflightLimits:
    """The defaults, the file's fields over them, then `overrides` (those not None). Raises
    ScenarioError with file:line: field: reason lines."""
    data: dict[str, object] = {}
    root = None
    if path is not None:
        raw, root = read_yaml(path)
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise ScenarioError([f"{path}: expected a mapping of limits (e.g. battery_min_pct: 30)"])
        data.update(raw)
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return PreflightLimits.model_validate(data)
    except ValidationError as e:
        raise ScenarioError([
            f"{where(path, root, tuple(err['loc'])) if path else 'limits: ' + '.'.join(map(str, err['loc']))}: "
            f"{message(err)}" for err in e.errors()
        ]) from None  # fmt: skip
