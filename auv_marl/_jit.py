"""The package's one numba configuration, for the kernels that run at every physics step.

Why compiled kernels: a physics step of a 5-AUV system works on arrays of a few
dozen numbers, so with numpy the time goes to per-call overhead (a few hundred
calls a step), not arithmetic. The hot loops (dynamics, trigger, barrier rows,
observations) are therefore written once, as plain loops compiled by numba, and
the numpy-facing functions of each module call them.

``cache=True`` keeps the machine code beside the sources, so only the first import
on a machine compiles; ``error_model="numpy"`` makes a division by zero give inf
or nan (checked by the callers) instead of raising inside the kernel.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

__all__ = ["inline_njit", "njit"]

F = TypeVar("F", bound=Callable[..., Any])


def njit(function: F) -> F:
    """Compile ``function`` in nopython mode with the package's settings."""
    return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy")(function))


def inline_njit(function: F) -> F:
    """:func:`njit`, inlined into its compiled callers: for the small per-pair kernels that
    run in the innermost loops, where a call costs more than their arithmetic."""
    return cast(
        F, numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(function)
    )
