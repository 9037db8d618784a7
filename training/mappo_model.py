"""The MAPPO recipe's actor as plain torch, so that a trained one loads without TorchRL.

``training/torchrl_mappo.py`` trains :class:`SharedActor` inside TorchRL's
``ProbabilisticActor`` (a tanh-squashed Gaussian, a state-independent scale) and saves its
state dict as ``OUT/policy.pt``; :class:`MappoModel` loads it with the run's
``config.json`` and acts deterministically (the squashed mean), with the interface the
benchmark's learned policies use of an SB3 model (``observation_space``,
``action_space``, ``policy`` and ``predict``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

__all__ = ["MappoModel", "SharedActor"]


class SharedActor(nn.Module):
    """One MLP for every agent: observations (..., size) -> Gaussian means (..., width) of
    the pre-squash action (tanh units, then scaled to the action bound)."""

    def __init__(self, size: int, width: int, hidden: int, depth: int = 2) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        inputs = size
        for _ in range(depth):
            layers += [nn.Linear(inputs, hidden), nn.Tanh()]
            inputs = hidden
        last = nn.Linear(inputs, width)
        # small initial means: the untrained team starts near the zero action, whose drift
        # is the smallest of any fixed policy (docs/tasks.md, "The learnability study")
        nn.init.orthogonal_(last.weight, gain=0.01)
        nn.init.zeros_(last.bias)
        self.net = nn.Sequential(*layers, last)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.net(observation)


class MappoModel:
    """A trained :class:`SharedActor` from ``policy.pt`` and the settings in ``options``
    (config.json's: ``hidden``, ``observation_size``, ``action_bound``)."""

    def __init__(self, path: str | Path, options: dict[str, Any]) -> None:
        bound = np.asarray(options["action_bound"], dtype=np.float32)
        size = int(options["observation_size"])
        self.actor = SharedActor(size, len(bound), int(options["hidden"]))
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
        self.actor.load_state_dict(state)
        self.actor.eval()
        self.bound = bound
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float32)
        self.policy = None  # no CBF layer

    def predict(self, observations: np.ndarray, deterministic: bool = True) -> tuple[Any, None]:
        """(actions (n, width), None): the squashed mean, bound * tanh(mean)."""
        with torch.no_grad():
            mean = self.actor(torch.as_tensor(np.asarray(observations, dtype=np.float32)))
        return (np.tanh(mean.numpy()) * self.bound).astype(np.float32), None
