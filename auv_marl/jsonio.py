"""Strict JSON for every file the project writes.

Python's ``json`` writes ``NaN`` and ``Infinity``, which strict parsers (JavaScript's
``JSON.parse``, jq, ``json.loads(..., parse_constant=...)`` set to refuse them) reject.
:func:`dumps` writes a NaN as ``null`` and an infinity as the string ``"inf"`` or
``"-inf"`` (a metric that was never defined, such as an inter-event time without two
events, or a distance to no obstacle), numpy scalars and arrays as numbers and lists,
and refuses anything else that is not JSON. :func:`loads` reads such a file back,
the strings ``"inf"`` and ``"-inf"`` as floats (so a text value that is exactly one of
those strings comes back as a float too: ``restore_infinities=False`` keeps them).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["dumps", "loads", "strict"]

INFINITIES = {"inf": math.inf, "-inf": -math.inf}
"""How :func:`dumps` writes the infinities, and :func:`loads` reads them."""


def strict(value: Any) -> Any:
    """``value`` with every NaN as None, every infinity as "inf" / "-inf", numpy
    scalars and arrays as Python numbers and lists, tuples as lists (a new object)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if isinstance(value, dict):  # keys as json writes them (it refuses other kinds)
        return {
            (key.item() if isinstance(key, np.generic) else key): strict(item)
            for key, item in value.items()
        }
    if isinstance(value, list | tuple):
        return [strict(item) for item in value]
    return value


def dumps(value: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``value`` (see the module).

    Raises:
        TypeError: a value that is not JSON (e.g. an object without a JSON form).
    """
    return json.dumps(strict(value), indent=indent, allow_nan=False)


def loads(text: str, allow_constants: bool = False, restore_infinities: bool = True) -> Any:
    """Parse JSON written by :func:`dumps`, "inf" and "-inf" back as floats (a NaN stays
    None: it is not told apart from a missing value).

    Args:
        allow_constants: read ``NaN``, ``Infinity`` and ``-Infinity`` as floats, as
            files written before :func:`dumps` hold them; False (default) refuses
            them (a ValueError).
        restore_infinities: the strings "inf" and "-inf" as floats (default); False
            keeps every string as it is.
    """

    def refuse(constant: str) -> Any:
        if allow_constants:
            return float(constant)
        raise ValueError(f"not strict JSON: {constant} (write it with auv_marl.jsonio.dumps)")

    def restore(value: Any) -> Any:
        if isinstance(value, str) and value in INFINITIES:
            return INFINITIES[value]
        if isinstance(value, dict):
            return {key: restore(item) for key, item in value.items()}
        if isinstance(value, list):
            return [restore(item) for item in value]
        return value

    value = json.loads(text, parse_constant=refuse)
    return restore(value) if restore_infinities else value
