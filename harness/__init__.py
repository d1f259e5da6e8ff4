"""sampi harness: scenarios, plants, disturbances, trajectories, the runner, metrics and records."""

__version__ = "0.1.0"
