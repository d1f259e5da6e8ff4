"""run.rrd: the flight as a rerun recording."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from harness.core import QUAT
from harness.flightlog import FlightLog
from harness.metrics import position_error_m


def write_rrd(path: Path, log: FlightLog, summary: dict[str, Any] | None = None) -> None:
    """A rerun recording on the `sim_time` timeline: reference and flown paths, the pose,
    the position error, the collective thrust and the motor thrusts; with the summary, also the
    verdict, the gate limits and the disturbance windows."""
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream("sampi", recording_id=f"{log.scenario}-{log.controller}-{log.seed}")
    rec.save(str(path))
    try:
        times = [rr.TimeColumn("sim_time", duration=log.t_s)]
        rec.log("world/reference", rr.LineStrips3D([log.ref_pos_w_m], colors=[[80, 160, 255]]), static=True)
        if len(log.t_s):
            rec.log("world/flown", rr.LineStrips3D([log.pos_w_m], colors=[[255, 90, 60]]), static=True)
            q = log.state[:, QUAT]
            rec.send_columns(
                "world/vehicle",
                indexes=times,
                columns=rr.Transform3D.columns(
                    translation=log.pos_w_m, quaternion=np.column_stack([q[:, 1:], q[:, :1]])
                ),
            )
            rec.send_columns(
                "world/vehicle/position",
                indexes=times,
                columns=rr.Points3D.columns(positions=np.zeros((len(log.t_s), 3))),
            )
            rec.send_columns("world/ref_point", indexes=times, columns=rr.Points3D.columns(positions=log.ref_pos_w_m))
            rec.send_columns("plots/error_m", indexes=times, columns=rr.Scalars.columns(scalars=position_error_m(log)))
            rec.send_columns("plots/thrust_n", indexes=times, columns=rr.Scalars.columns(scalars=log.thrust_cmd_n))
            for i in range(4):
                rec.send_columns(
                    f"plots/motors/m{i + 1}_n",
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=log.motor_thrusts_n[:, i]),
                )
            for name, values in log.telemetry.items():
                rec.send_columns(f"plots/telemetry/{name}", indexes=times, columns=rr.Scalars.columns(scalars=values))
        if summary is not None:
            log_summary(rec, summary, log.t_s)
        rec.flush()
    finally:
        rec.disconnect()


def log_summary(rec: Any, summary: dict[str, Any], t_s: Any) -> None:
    """The verdict (a text document), the gate limits (constant lines on the error plot) and the
    disturbance windows (a 0/1 scalar per disturbance) into a recording."""
    import numpy as np
    import rerun as rr

    gates = "\n".join(
        f"| {g['name']} | {g['value']} | {g['limit']} | {'pass' if g['passed'] else 'FAIL'} |" for g in summary["gates"]
    )
    head = f"# {summary.get('verdict', '')}\n\n{summary.get('exit_message', '')}\n\n"
    text = head + f"| gate | value | limit | result |\n|---|---|---|---|\n{gates}\n"
    rec.log("verdict", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    if not len(t_s):
        return
    times = [rr.TimeColumn("sim_time", duration=t_s)]
    for g in summary["gates"]:
        if g["name"] in ("mae_m", "max_error_m", "rmse_m") and isinstance(g["limit"], float | int):
            rec.send_columns(
                f"plots/error_m_gate/{g['name']}", indexes=times,
                columns=rr.Scalars.columns(scalars=np.full(len(t_s), float(g["limit"]))),
            )  # fmt: skip
    for w in summary.get("disturbance_windows", []):
        on = ((t_s >= w["start_s"]) & (t_s < w["end_s"])).astype(float)
        rec.send_columns(
            f"plots/disturbances/{w['index']}_{w['type']}", indexes=times, columns=rr.Scalars.columns(scalars=on)
        )


def main(argv: list[str]) -> int:
    """`python -m harness.record.rrd PICKLE OUT`: write OUT from a pickled (FlightLog, summary)
    (harness.record.write_all runs it beside the plots); the error on stderr, exit 1.
    `--serve`: rerun imported first, then one JSON line [PICKLE, OUT] read from stdin (a
    harness.record.RrdWriter started before the flight); nothing to do at the end of stdin."""
    import json
    import pickle
    import sys

    try:
        if argv[:1] == ["--serve"]:
            import rerun  # noqa: F401 - the import is what is done ahead of the flight's end

            line = sys.stdin.readline()
            if not line.strip():
                return 0
            argv = [str(a) for a in json.loads(line)]
        with open(argv[0], "rb") as f:
            log, summary = pickle.load(f)  # our own temporary file, written just before
        write_rrd(Path(argv[1]), log, summary)
    except Exception as e:
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
