"""sampi harness: scenarios, plants, disturbances, trajectories, the runner, metrics and records."""

__version__ = "0.1.0"

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """One BLAS/OpenMP thread, unless the environment says otherwise; effective only before numpy
    loads (cli.py calls it first). The harness's matrices are small (the NMPC's 260 x 80), and
    OpenBLAS's idle threads spin on the second core that the control loop's rollouts and the
    guidance worker need (`OPENBLAS_NUM_THREADS=2 sampi bench flight
    fixtures/scenarios/star_composite_sa_mppi_in_process.yaml` prints the CPU seconds against
    the wall time; BENCHMARKS.md). One thread also gives the same last bits on any core count."""
    import os

    for var in BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")
