"""Controllers: px4_pid now; the Warp MPPI family and the NMPC plug into `controller.registry`."""
