"""The vehicle link: MAVLink to a PX4 (real, PX4 SITL, or our `sim-vehicle`).

    frames       the only place that knows NED/FRD and normalized thrust
    link         URLs, the pymavlink connection (MAVLink 2, PX4's dialect), PX4 custom modes
    sim_vehicle  any plant served as a PX4 over MAVLink (`sampi sim-vehicle`)
    backend      `sampi run --backend mavlink`: MAVSDK + pymavlink, the watchdog
    mocap        a motion-capture stream forwarded to PX4 as ODOMETRY

`sampi preflight` (the checklist before a flight) is harness.preflight, on top of this.

Needs the `vehicle` extra (mavsdk, pymavlink) except for `frames`.
"""
