"""The Warp MPPI engine's launch choices (controller.mppi_engine): a config field of the MPPI
controllers (controller.mppi) and what the engine resolves for its device. Imports without Warp."""

from __future__ import annotations

import platform

from pydantic import Field, model_validator

from harness.core import StrictModel

# CUDA defaults, from `sampi bench controllers --device cuda:0` on three H100s (BENCHMARKS.md,
# 2026-12-21): the mapped output took sa_mppi's update() from 0.058-0.063 to 0.055-0.056 ms median
# (mppi 0.067-0.069 -> 0.062-0.063) and is on. The early return on top gave 0.049-0.051 (mppi
# 0.056-0.059), but on one machine of the three sa_mppi's max rose to 0.16-0.18 ms in every run
# (0.08 without; 0.06-0.09 on the other two), so it is off. The fused prepare made sa_mppi slower
# (0.071: its one launch 42 us against 12.5 + 22) and is off. Every choice is tested against the
# unfused, copied step (tests/unit/test_mppi_device.py).
FUSED_PREPARE_DEFAULT = False
MAPPED_OUTPUT_DEFAULT = True
EARLY_OUTPUT_DEFAULT = False  # a lower median, but sa_mppi's max 0.16-0.18 ms on one H100 of three
EARLY_OUTPUT_HOSTS = ("x86_64", "amd64")  # x86 keeps the host's loads in order (MPPIEngine._wait_done)


def early_output_host() -> bool:
    """Whether this host may take early_output: x86-64 only (MPPIEngine refuses it elsewhere)."""
    return platform.machine().lower() in EARLY_OUTPUT_HOSTS


class Launches(StrictModel):
    """How the Warp engine (controller.mppi_engine) launches a step; every choice gives the same
    step to float32 rounding (tests/unit/test_mppi_device.py). Unset (None): the device's default,
    resolved().

    fused_sampling: each rollout thread draws its sample (sample_rollout_kernel) rather than a
    sample_kernel launch before the rollouts.
    fused_prepare: prepare_kernel's work in the rollout threads too (prepare_rollout_kernel: the
    inputs, the reference rows, the observer's sigma_hat, the disturbances; the step's end stores
    the observer's state); needs the K samples in one launch and fused_sampling.
    post_partials: the step's end as three launches over blocks of samples (partials_kernel,
    block_weights_kernel, combine_kernel) rather than post_kernel's one block.
    mapped_output: CUDA: the kernels store the float64 output straight into pinned host memory
    (mapped into the device's address space) instead of a device buffer and a copy-out node.
    early_output: CUDA with mapped_output, x86-64 hosts: a step returns once the output is in host
    memory (the kernel's lane 0 stores the step's ticket after it, behind a system-wide fence),
    not when the whole graph has finished (the optimal sequence's rollout for the diagnostics,
    the seed's advance); the next launch still waits for the graph in the stream."""

    fused_sampling: bool | None = Field(None, description="each rollout thread draws its sample (default: CUDA)")
    fused_prepare: bool | None = Field(
        None, description="the inputs, the observer's estimate, the reference and w in the rollout threads (one "
        "launch less; default: off)",
    )  # fmt: skip
    post_partials: bool | None = Field(
        None, description="the step's end over blocks of samples (default: CUDA with more than 1024 samples)"
    )
    mapped_output: bool | None = Field(
        None, description="CUDA: the output stored straight into mapped host memory, no copy node (default: on)"
    )
    early_output: bool | None = Field(
        None, description="CUDA, x86-64 host, mapped_output: return once the output is in host memory (default: "
        "off)",
    )

    @model_validator(mode="after")
    def _consistent(self) -> Launches:
        if self.fused_prepare and self.fused_sampling is False:
            raise ValueError("fused_prepare needs fused_sampling (the fused kernel draws the samples)")
        mapped = MAPPED_OUTPUT_DEFAULT if self.mapped_output is None else self.mapped_output
        if self.early_output and not mapped:
            raise ValueError("early_output needs mapped_output: on (the host waits on a ticket in host memory)")
        return self

    def resolved(self, cuda: bool, partials: bool) -> Launches:
        """Every None replaced by its default on a CUDA device (cuda) or the CPU; partials: the
        default of post_partials (the engine's, from K)."""

        def pick(v: bool | None, default: bool) -> bool:
            return default if v is None else v

        fused_sampling = pick(self.fused_sampling, cuda or bool(self.fused_prepare))
        mapped_output = pick(self.mapped_output, MAPPED_OUTPUT_DEFAULT) and cuda
        return Launches(
            fused_sampling=fused_sampling,
            fused_prepare=pick(self.fused_prepare, FUSED_PREPARE_DEFAULT and cuda and fused_sampling),
            post_partials=pick(self.post_partials, partials),
            mapped_output=mapped_output,
            early_output=pick(self.early_output, EARLY_OUTPUT_DEFAULT and early_output_host()) and mapped_output,
        )
