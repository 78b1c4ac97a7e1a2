"""MuJoCo's C API for the plant kernels: ``mj_step1``, ``mj_step2`` and ``mj_jacSite`` called
from Numba-compiled code, by symbol name.

A lab plant's control period is ``substeps`` rounds of a few library calls with a little
arithmetic between them (the grip force, the joint friction). Driven from Python, each round pays
the interpreter for the glue: the attribute lookups, the views and the dispatch of each kernel.
Here the whole round is one kernel and the library calls are made from inside it, on the very
``mjModel`` / ``mjData`` the Python bindings own (their ``_address``): the same C functions, on
the same memory, in the same order, so the results are bit-identical to the Python loop
(``tests/sim/test_lab_kernels.py``).

``libmujoco`` (shipped inside the ``mujoco`` wheel) is loaded into the process's symbol table
once, at import; the kernels refer to the functions by name (``numba.types.ExternalFunction``),
so their machine code caches across processes (``cache=True``) like every other kernel.
``AVAILABLE`` is False where numba is missing or the library cannot be found; the plants then
keep their per-substep loop.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import mujoco

from common import jit


def _library() -> Path | None:
    """The wheel's shared library (libmujoco.so.X.Y.Z), or None."""
    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    return found[0] if found else None


mj_step1: Any = None
mj_step2: Any = None
mj_jacSite: Any = None

_LIB = _library() if jit.AVAILABLE else None
if _LIB is not None:
    import llvmlite.binding as llvm
    from numba import types

    llvm.load_library_permanently(str(_LIB))
    # pointers are passed as intp (the same register on every 64-bit ABI numba supports)
    _ptr = types.intp
    mj_step1 = types.ExternalFunction("mj_step1", types.void(_ptr, _ptr))
    mj_step2 = types.ExternalFunction("mj_step2", types.void(_ptr, _ptr))
    # mj_jacSite(m, d, jacp, jacr, site): jacr NULL (0) when only the position rows are wanted
    mj_jacSite = types.ExternalFunction(
        "mj_jacSite", types.void(_ptr, _ptr, _ptr, _ptr, types.int32)
    )

AVAILABLE: Final[bool] = _LIB is not None


def address(obj: mujoco.MjModel | mujoco.MjData) -> int:
    """The C pointer (mjModel* / mjData*) behind a binding object, for the kernels."""
    return int(obj._address)
