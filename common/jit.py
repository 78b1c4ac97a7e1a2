"""The one switch between the compiled kernels and their plain references.

Each per-tick kernel of the hot path (common.braic, common.dynamics, common.impedance,
common.safety, console.station, slave_station.station, sim.lab, sim.lab_plant) exists twice: the plain Python/NumPy reference, the
specification and test oracle, and a loop form compiled by Numba (``cache=True``: the machine
code is written beside the sources in ``__pycache__`` on the first call of a process and loaded
from there afterwards). The environment variable ``BHT_KERNELS`` selects the path for objects
built after it is set:

* ``compiled`` (the default): the Numba kernels; where numba cannot be imported, the reference
  path with one warning line;
* ``reference``: the references everywhere (the path the compiled one is tested against).

Any other value is refused with a one-line error naming the accepted ones.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, Final, TypeVar

try:  # optional: without it every kernel runs its reference
    import numba
except ImportError:  # pragma: no cover - exercised only on machines without numba
    numba = None  # type: ignore[assignment]

from common.errors import ConfigError

ENV: Final[str] = "BHT_KERNELS"
MODES: Final[tuple[str, ...]] = ("compiled", "reference")
AVAILABLE: Final[bool] = numba is not None

F = TypeVar("F", bound=Callable[..., Any])
_warned = False


def kernel(fn: F) -> F:
    """``numba.njit(cache=True)`` of a loop-form kernel (compiled lazily, on its first call);
    the function itself where numba is missing (then it is never called: enabled() is False)."""
    if numba is None:  # pragma: no cover
        return fn
    return numba.njit(cache=True, nogil=True)(fn)  # type: ignore[return-value]


def mode() -> str:
    """The path ``BHT_KERNELS`` asks for ("compiled" when unset)."""
    value = os.environ.get(ENV, "compiled").strip().lower() or "compiled"
    if value not in MODES:
        raise ConfigError(f"{ENV}={value!r}: expected one of {', '.join(MODES)}")
    return value


def enabled() -> bool:
    """True when the compiled kernels run: asked for and numba importable (else one warning)."""
    global _warned
    if mode() != "compiled":
        return False
    if not AVAILABLE and not _warned:  # pragma: no cover
        _warned = True
        warnings.warn(
            f"numba is not importable: the reference kernels run ({ENV}=reference silences this)",
            RuntimeWarning,
            stacklevel=2,
        )
    return AVAILABLE


@contextmanager
def using(path: str) -> Iterator[None]:
    """``BHT_KERNELS=path`` while the block runs (objects built in it keep their path); for the
    benchmarks and tests that compare the two paths in one process."""
    if path not in MODES:
        raise ConfigError(f"kernel path {path!r}: expected one of {', '.join(MODES)}")
    old = os.environ.get(ENV)
    os.environ[ENV] = path
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = old
