"""CasADi functions compiled to C by the system's C compiler, cached on disk.

CasADi's virtual machine interprets a function one instruction at a time, and the Gauss-Newton
NMPC's linearization (the rollout and each step's Jacobians, 20 steps) is most of a solve. The C
that CasADi generates for the same function does the same IEEE double operations in the same
order; compiled without contraction into fused multiply-adds and without fast-math (`FLAGS`), its
results are the interpreted function's bit for bit (tests/unit/test_casadi_c.py). What it saves
a solve: `sampi bench guidance` against `sampi bench guidance --no-compiled` (BENCHMARKS.md).

The shared library is cached under `$SAMPI_CACHE_DIR/casadi` (default `~/.cache/sampi/casadi`),
named by a hash of the generated source, the compiler (its path and version), the target and the
flags, so a changed model or compiler compiles again and flights in parallel processes share one
build (written to a temporary name, then renamed); a cached library that does not load is built
again once. Where no compiler is found, or compiling or loading fails, `compile_c` returns None
and a reason, and the caller keeps the interpreted function.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
COMPILE_TIMEOUT_S = 300.0


def cache_dir() -> Path:
    root = os.environ.get("SAMPI_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "sampi")
    return Path(root) / "casadi"


def c_compiler() -> str | None:
    """$CC, else cc, gcc or clang on the PATH."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and (path := shutil.which(name)):
            return path
    return None


@functools.cache
def _compiler_id(cc: str) -> str:
    """The compiler's version line and the target: part of the cache key, so that an upgraded
    compiler or another machine sharing the cache builds its own."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    return "\0".join([(out.strip().splitlines() or [""])[0], platform.machine(), sys.platform])


def _build(cc: str, source: str, name: str, lib: Path) -> str:
    """Compile source into lib (through a temporary name, then an atomic rename: a parallel build
    of the same key writes the same bytes); "" or why it failed."""
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
            src_path = Path(tmp) / f"{name}.c"
            src_path.write_text(source)
            tmp_lib = Path(tmp) / lib.name
            proc = subprocess.run(
                [cc, *FLAGS, "-o", str(tmp_lib), str(src_path), "-lm"],
                capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S, check=False,
            )  # fmt: skip
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1][:200]
                return f"{cc} failed ({proc.returncode}): {tail}"
            os.replace(tmp_lib, lib)
    except (OSError, subprocess.SubprocessError) as e:
        return f"compiling {name}: {type(e).__name__}: {e}"
    return ""


def compile_c(fn: Any) -> tuple[Any | None, str]:
    """(fn compiled to C and loaded, "c"), or (None, why not). A cached library that does not
    load (truncated, another machine's) is built again once."""
    import casadi as cs

    cc = c_compiler()
    if cc is None:
        return None, "no C compiler (set CC, or install cc)"
    name = fn.name()
    cg = cs.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    source = cg.dump()
    parts = [source, cc, _compiler_id(cc), *FLAGS, str(getattr(cs, "__version__", ""))]
    lib = cache_dir() / f"{name}_{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:20]}.so"
    why = ""
    for attempt in range(2):
        if (attempt or not lib.exists()) and (why := _build(cc, source, name, lib)):
            return None, why
        try:
            return cs.external(name, str(lib)), "c"
        except RuntimeError as e:
            why = f"loading {lib}: {str(e).strip().splitlines()[-1][:200]}"
    return None, why
