"""A simulation whose followers start at rest at given positions (a helper of the tests)."""

from __future__ import annotations

import numpy as np

from auv_marl.config import EnvConfig
from auv_marl.simulation import Simulation


def resting(
    config: EnvConfig, positions: np.ndarray, seed: int = 0, num_envs: int = 1
) -> Simulation:
    """A reset Simulation of ``config`` whose followers sit at ``positions`` (n, 3) with zero
    rates and attitudes, env b reset with the generator of seed + b."""
    sim = Simulation(config, num_envs)
    state = np.zeros((num_envs, len(positions), 10))
    state[..., :3] = positions
    sim.reset([np.random.default_rng(seed + b) for b in range(num_envs)], initial_state=state)
    return sim
