"""The CBF shield as a PettingZoo parallel wrapper: makes any policy's actions safe.

``CBFShield(env)`` filters the translational part of every action with the
CBF-QP (75)-(78) at every physics step (also inside a decision interval, where
the action is held), from the privileged state of the wrapped environment. It is
the core's shield stage (:class:`~auv_marl.shield.Shield`, the same one
``parallel_env(..., shield=True)`` builds in), lent to the env for the wrapper's own
``reset`` and ``step`` calls only: the wrapped env is not changed, so stepping it
directly, or through another wrapper, is not shielded. A learned broadcast
component passes through unchanged; so do the attitude inputs.

It adds to ``infos[agent]``, at reset and every step:
- ``shield_active``: a QP or a fallback changed the action at some physics step of
  this step (a pass-through action may still be clipped to the velocity bound's box:
  ``shield_correction`` says by how much);
- ``shield_correction``: the largest ||u_filtered - u|| of this step, m/s^2;
- ``shield_status``: the most severe status of this step, an integer code:
  0 passthrough < 1 solved < 2 relaxed < 3 fallback
  (:data:`auv_marl.infos.SHIELD_STATUS_CODES`; :func:`auv_marl.infos.shield_status_name`);
- ``shield_unguarded``: a physics step of this step was outside the guarantee (a
  slack-relaxed QP, a fallback, the full vehicle's failed exact check: docs/safety.md);
and keeps per-episode statistics (:meth:`CBFShield.episode_statistics`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from auv_marl.config import CBFConfig
from auv_marl.env import MultiAUVEnv, StepResult
from auv_marl.shield import Shield

__all__ = ["CBFShield"]


class CBFShield(BaseParallelWrapper):
    """Filters every action of any policy with the CBF-QP; reports what it did.

    Args:
        env: a :class:`~auv_marl.env.MultiAUVEnv`, possibly inside other PettingZoo
            parallel wrappers.
        cbf: the filter's settings (default: the environment's ``config.cbf``).

    Raises:
        TypeError: if the innermost environment is not a MultiAUVEnv.
        ValueError: if the environment is already shielded (built with ``shield=True``,
            or inside another CBFShield).
        auv_marl.config.ConfigError: a configuration under which no filter can
            guarantee D_s (see :mod:`auv_marl.shield`).
    """

    def __init__(self, env: ParallelEnv, cbf: CBFConfig | None = None) -> None:
        if not isinstance(env, ParallelEnv):
            raise TypeError(
                f"CBFShield wraps PettingZoo parallel envs; got {type(env).__name__} (for the "
                "AEC face, build it shielded: auv_marl.env(..., shield=True))"
            )
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, MultiAUVEnv):
            raise TypeError(f"CBFShield wraps auv_marl environments; got {type(base).__name__}")
        inner: Any = env
        while inner is not base:
            if isinstance(inner, CBFShield):
                raise ValueError("this environment is already inside a CBFShield")
            inner = inner.env
        if base.shield_stage is not None:
            raise ValueError("this environment already has a shield (built with shield=True)")
        self._base = base
        self.cbf = cbf if cbf is not None else base.config.cbf
        self._shield = Shield(base.config, 1, self.cbf)

    @property
    def shield(self) -> Shield:
        """The stage this wrapper lends its env."""
        return self._shield

    def _annotate(self, infos: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        extra = self._shield.info(0)
        for agent, info in infos.items():
            info.update(extra[self._base.possible_agents.index(agent)])
        return infos

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        with self._base.lend_shield(self._shield):
            observations, infos = self.env.reset(seed=seed, options=options)
        return observations, self._annotate(infos)

    def step(self, actions: dict[str, Any]) -> StepResult:
        with self._base.lend_shield(self._shield):
            observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._annotate(infos)

    def episode_statistics(self) -> dict[str, Any]:
        """This episode's shield figures, over every agent and physics step so far.

        ``filtered_steps`` (agent-steps filtered), ``intervention_rate`` (fraction not
        passed through), ``clipped_steps`` (passed through, clipped to the velocity
        bound's box), ``mean_correction`` (m/s^2 per agent-step),
        ``unguarded_steps`` (agent-steps whose input missed the sampled-data condition),
        ``unbrakeable_start`` (pairs the episode started too fast to brake: no guarantee
        for it), ``status_counts``, and ``per_agent`` counts of each status.
        """
        return self._shield.statistics(0, self._base.possible_agents)
