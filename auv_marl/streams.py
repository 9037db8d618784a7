"""Counter-based random streams for the compiled kernels.

A draw is a hash of a 64-bit key (each env's, drawn from its generator at reset) and a
few integers naming the draw (a step, an AUV, a component): no state is carried, so a
draw does not depend on the batch an env is in, the order of the calls, or anything
else the env drew, and a kernel can draw without a Python call. The hash chains
splitmix64's finaliser (Steele, Lea and Flood 2014, "Fast splittable pseudorandom number
generators"), a bijection of 64-bit words whose output bits each depend on every input
bit; the tests check the uniform and normal draws against their distributions.
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import inline_njit, njit

__all__ = ["normal", "uniform"]

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@inline_njit
def _mix(x: np.uint64) -> np.uint64:
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


@njit
def uniform(key: np.uint64, first: int, second: int, third: int) -> float:
    """A uniform draw in [0, 1), named by three integers >= 0 (with ``key``)."""
    x = _mix(key + np.uint64(first) * _GOLDEN)
    x = _mix(x + np.uint64(second + 1) * _GOLDEN)
    x = _mix(x + np.uint64(third + 1) * _GOLDEN)
    return float(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)  # 53 bits / 2^53


@njit
def normal(key: np.uint64, first: int, second: int, third: int) -> float:
    """A standard normal draw named by three integers >= 0 (Box-Muller on two uniform
    draws, ``third`` doubled and doubled plus one)."""
    radius = math.sqrt(-2.0 * math.log(1.0 - uniform(key, first, second, 2 * third)))
    return radius * math.cos(2.0 * math.pi * uniform(key, first, second, 2 * third + 1))
