"""The peer environment of the throughput benchmarks: mpe2's simple_spread, a multi-agent
env users know (N = 5, continuous actions).

mpe2 1.2 renamed ``simple_spread_v3`` to ``simple_spread_v4``; whichever the installed
mpe2 has is used, and its name printed beside the figures.
"""

from __future__ import annotations

from types import ModuleType


def simple_spread() -> ModuleType:
    """mpe2's simple_spread module (``simple_spread_v4`` or ``simple_spread_v3``).

    Raises:
        ImportError: mpe2 is not installed (``pip install -e '.[bench]'``).
    """
    try:
        from mpe2 import simple_spread_v4 as module
    except ImportError:
        from mpe2 import simple_spread_v3 as module
    return module


def name(module: ModuleType) -> str:
    """The short name of an mpe2 module, e.g. ``simple_spread_v4``."""
    return module.__name__.rsplit(".", 1)[-1]
