"""CasADi functions compiled to C by the system's C compiler, cached on disk.

CasADi's virtual machine interprets a function one instruction at a time, and the Gauss-Newton
NMPC's linearization (the rollout and each step's Jacobians, 20 steps) is most of a solve. The C
that CasADi generates for the same function does the same IEEE double operations in the same
order; compiled without contraction into fused multiply-adds and without fast-math (`FLAGS`), its
results are the interpreted function's bit for bit (tests/unit/test_casadi_c.py). What it saves
a solve: `sampi bench guidance` against `sampi bench guidance --no-compiled` (BENCHMARKS.md).

The build and its cache are harness.core.cbuild's (under `$SAMPI_CACHE_DIR/casadi`, default
`~/.cache/sampi/casadi`; CasADi's version in the key). Where no compiler is found, or compiling or
loading fails, `compile_c` returns None and a reason, and the caller keeps the interpreted
function.
"""

from __future__ import annotations

from typing import Any

from harness.core.cbuild import c_compiler, shared_library

__all__ = ["c_compiler", "compile_c"]


def compile_c(fn: Any) -> tuple[Any | None, str]:
    """(fn compiled to C and loaded, "c"), or (None, why not). A cached library that does not
    load (truncated, another machine's) is built again once."""
    import casadi as cs

    name = fn.name()
    cg = cs.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    return shared_library(
        cg.dump(), name, "casadi", lambda lib: cs.external(name, str(lib)), key=(str(getattr(cs, "__version__", "")),)
    )
