"""Ocean currents: the water's velocity over ground, c(t), the same at every AUV.

c(t) = mean + g(t), each component of g a first-order Gauss-Markov process
(:class:`~auv_marl.config.CurrentConfig`). The vehicle model's rates are velocities
through the water, so the simulation moves every position by c dt over a step, with c
held at the step's start (the relative-velocity form of Fossen 2021, section 10.3, for
an irrotational current); the model (23) itself, the trigger and the controller are
unchanged. Seen from the water the obstacles move at w - c, which is how the shield and
the obstacle observations (a sonar's relative velocity) see them.

The Gauss-Markov part is advanced exactly over a step h: g+ = phi g + sd sqrt(1 - phi^2) n,
phi = exp(-h / correlation_time), n standard normal from a counter-based stream
(:mod:`auv_marl.streams`) of each env's key (drawn at reset, only for a varying current),
the step and the component: the same seed gives the same current in any batch.
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import njit
from auv_marl.config import CurrentConfig
from auv_marl.streams import normal

__all__ = [
    "CURRENT_MODEL",
    "SIGMAS",
    "current_bounds",
    "current_model",
    "initial_current",
    "step_current",
]

CURRENT_MODEL = ("on", "phi", "mean_x", "mean_y", "mean_z", "kick_x", "kick_y", "kick_z")
"""The entries of :func:`current_model`'s array: whether there is a current (1.0) at all,
phi, the mean (3) and each component's kick deviation sqrt(1 - phi^2) (3), m/s."""
SIGMAS = 4.0
"""How many standard deviations of the Gauss-Markov part the shield's bounds allow for
(a component passes 4 sigma with a chance of 6e-5 at a given instant)."""
_INITIAL, _KICKS = 0, 1  # the two streams: the stationary draw at reset, the step kicks


def current_model(config: CurrentConfig, dt: float) -> np.ndarray:
    """The current as the step kernel reads it, (len(CURRENT_MODEL),) float64."""
    phi = math.exp(-dt / config.correlation_time)
    kick = math.sqrt(max(0.0, 1.0 - phi * phi))
    deviation = np.asarray(config.deviation)
    return np.array(
        [0.0 if config.is_still else 1.0, phi, *config.mean, *(deviation * kick)], dtype=float
    )


def current_bounds(config: CurrentConfig, dt: float) -> tuple[float, float]:
    """(speed, acceleration) bounds of c(t) the shield assumes, m/s and m/s^2: ||mean|| +
    SIGMAS ||deviation||, and SIGMAS ||deviation|| ((1 - phi) + sqrt(1 - phi^2)) / dt, the
    largest change of a step (its mean reversion and its kick) over the step."""
    deviation = float(np.linalg.norm(config.deviation))
    phi = math.exp(-dt / config.correlation_time)
    speed = float(np.linalg.norm(config.mean)) + SIGMAS * deviation
    change = SIGMAS * deviation * ((1.0 - phi) + math.sqrt(max(0.0, 1.0 - phi * phi)))
    return speed, change / dt


@njit
def initial_current(
    config_mean: np.ndarray, deviation: np.ndarray, key: np.uint64, out: np.ndarray
) -> None:
    """c(0) = mean + deviation n into out (3,), n drawn from the stationary law."""
    for k in range(3):
        out[k] = config_mean[k] + deviation[k] * normal(key, _INITIAL, 0, k)


@njit
def step_current(
    model: np.ndarray, keys: np.ndarray, step_index: np.ndarray, current: np.ndarray
) -> None:
    """Advance c (B, 3) in place from each env's step ``step_index`` (B,) to the next."""
    phi = model[1]
    for b in range(current.shape[0]):
        for k in range(3):
            mean = model[2 + k]
            kick = model[5 + k]
            deviation = current[b, k] - mean
            if kick != 0.0:
                deviation = phi * deviation + kick * normal(keys[b], _KICKS, step_index[b], k)
            current[b, k] = mean + deviation
