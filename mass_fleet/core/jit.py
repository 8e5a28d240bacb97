"""How the core's kernels are compiled: one decorator, so every kernel compiles the same way.

numba turns the per-agent loops into machine code, which is what lets one Python process simulate
a thousand runs of a fleet in seconds; ``cache=True`` keeps the machine code on disk, so only the
first process after an install pays the compile time. ``error_model="numpy"``: a division by zero
gives inf/nan instead of raising, which drops a branch from every division (the kernels guard
their divisions themselves). No fastmath: results must not depend on where a kernel is inlined,
since the simulator and the companions must compute bit-for-bit the same law.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])


def kernel(func: F) -> F:
    """Compile ``func`` as a core kernel (nopython, cached, numpy error model).

    Kernels are inlined into their callers at numba's IR level: a call between compiled functions
    otherwise costs two atomic reference-count updates per array argument, which was two thirds
    of the law's time per agent.
    """
    return njit(cache=True, error_model="numpy", inline="always")(func)  # type: ignore[no-any-return]


def outlined_kernel(func: F) -> F:
    """A kernel that stays a call of its own: for kernels that write into NamedTuple fields,
    which numba 0.68 miscompiles when inlined into a parallel loop."""
    return njit(cache=True, error_model="numpy")(func)  # type: ignore[no-any-return]


def parallel_kernel(func: F) -> F:
    """Like :func:`kernel`, with ``numba.prange`` loops spread over the cores."""
    return njit(cache=True, error_model="numpy", parallel=True)(func)  # type: ignore[no-any-return]
