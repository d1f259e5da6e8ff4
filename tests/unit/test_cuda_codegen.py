"""The MPPI kernels compile for the GPUs the harness flies on, on a machine without one: Warp's
CUDA code generation and NVRTC, ahead of time, to PTX for the Jetson Orin (sm_87) and the H100
(sm_90), at the block sizes the engine launches post_kernel with. (What a CPU-only CI can check of
the CUDA path; it runs the CPU build of the same kernels.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("warp")

SCRIPT = """
import sys
import warp as wp
from controller import mppi_kernels as mk
wp.set_module_options({"block_dim": int(sys.argv[2])}, module=mk)
try:
    out = wp.compile_aot_module(mk, arch=int(sys.argv[3]), module_dir=sys.argv[1], use_ptx=True)
except Exception as e:  # a Warp build without CUDA: nothing to check here
    if "CUDA" in str(e) and ("support" in str(e) or "not" in str(e)):
        print("NO-CUDA-BUILD", e)
        sys.exit(0)
    raise
print(*out)
"""


@pytest.mark.parametrize(("arch", "block_dim"), [(87, 128), (90, 256)])
def test_the_kernels_compile_for_the_gpu(root: Path, tmp_path: Path, arch: int, block_dim: int) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path), str(block_dim), str(arch)],
        capture_output=True, text=True, cwd=root, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    if "NO-CUDA-BUILD" in proc.stdout:
        pytest.skip(proc.stdout.strip())
    ptx = list(tmp_path.glob(f"*.sm{arch}.ptx"))
    assert len(ptx) == 1, proc.stdout
    text = ptx[0].read_text()
    for kernel in ("prepare_kernel", "sample_kernel", "rollout_kernel", "post_kernel", "sample_rollout_kernel",
                   "prepare_rollout_kernel", "partials_kernel", "block_weights_kernel", "combine_kernel"):
        assert f".entry {kernel}" in text or f"{kernel}_" in text, kernel
    # early_output's fence before the ticket (post_kernel's and combine_kernel's finish_lanes)
    assert text.count("membar.sys") >= 2
