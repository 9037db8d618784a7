"""Actions as the faces take them: real numbers only, with one error type.

Every face (PettingZoo, the batched vector env, SB3's VecEnv) converts an action with
:func:`real_array`, so a bool (full thrust from True), a string ("0.3" parsed), a
complex number (its imaginary part dropped) or an object array is refused with its
dtype named, instead of being coerced to float.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["REAL_KINDS", "ActionError", "real_array"]

REAL_KINDS = "fiu"
"""numpy dtype kinds taken as actions: floating, signed and unsigned integers."""


class ActionError(ValueError):
    """An action that cannot be applied (unknown or missing agent, bad dtype or shape, NaN)."""


def real_array(value: Any, what: str) -> np.ndarray:
    """``value`` as a float array, if it holds real numbers (any float or int dtype).

    Args:
        value: an array, a sequence of numbers or a number.
        what: names the action in the error, e.g. ``"action of auv_1"``.

    Raises:
        ActionError: a bool, str, bytes, complex, object or other non-real dtype (named),
            or a value numpy cannot make an array of.
    """
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise ActionError(f"{what} is not an array of numbers: {value!r}") from err
    if array.dtype.kind not in REAL_KINDS:
        raise ActionError(
            f"{what} has dtype {array.dtype}: expected real numbers (a float or int dtype; "
            "bool, str, complex and object actions are refused, not converted)"
        )
    return array.astype(float, copy=False)
