"""C sources compiled by the system's C compiler into shared libraries, cached on disk.

Used where a hot path in Python or in an interpreter is the same arithmetic as a few lines of C:
the NMPC's CasADi functions (controller.casadi_c) and the native plant's step
(harness.plants.px4_like_c). `FLAGS` keep IEEE double arithmetic as written: no contraction into
fused multiply-adds, no fast-math, so the C does the operations of the code it stands for, in
their order, and its results can be held equal to it bit for bit.

A library is cached under `$SAMPI_CACHE_DIR/<namespace>` (default `~/.cache/sampi/<namespace>`),
named by a hash of the source, the compiler (its path and version), the target, the flags and
what the caller adds to the key, so a changed source or compiler compiles again and flights in
parallel processes share one build (written to a temporary name, then renamed); a cached
library that does not load is built again once. Where no compiler is found, or compiling or
loading fails, `shared_library` returns None and the reason, and the caller keeps its Python
(or interpreted) path.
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
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
COMPILE_TIMEOUT_S = 300.0
NO_COMPILER = "no C compiler (set CC, or install cc)"

T = TypeVar("T")


def cache_dir(namespace: str) -> Path:
    root = os.environ.get("SAMPI_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "sampi")
    return Path(root) / namespace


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


def shared_library(
    source: str, name: str, namespace: str, load: Callable[[Path], T], key: Iterable[str] = ()
) -> tuple[T | None, str]:
    """(load(the library built from source), "c"), or (None, why not). `load` raises OSError or
    RuntimeError for a library that does not load (truncated, another machine's): it is built
    again once. `key`: what else decides the build (a generator's version)."""
    cc = c_compiler()
    if cc is None:
        return None, NO_COMPILER
    parts = [source, cc, _compiler_id(cc), *FLAGS, *key]
    lib = cache_dir(namespace) / f"{name}_{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:20]}.so"
    why = ""
    for attempt in range(2):
        if (attempt or not lib.exists()) and (why := _build(cc, source, name, lib)):
            return None, why
        try:
            return load(lib), "c"
        except (OSError, RuntimeError) as e:
            why = f"loading {lib}: {(str(e).strip().splitlines() or [''])[-1][:200]}"
    return None, why
