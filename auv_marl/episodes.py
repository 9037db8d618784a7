"""One episode runner and one set of metric definitions, for every caller.

:func:`run_episode` runs a policy through an env (a :class:`~auv_marl.env.MultiAUVEnv`
or a wrapper of one, e.g. :class:`~auv_marl.wrappers.CBFShield`) and returns
:data:`METRICS`; :func:`auv_marl.rollout.rollout` (recorded runs), the benchmark's
cells (``auv_marl.baselines.runner``) and training's evaluation
(``auv_marl.training.common.evaluate_episodes``: the callback, ``evaluate.py``,
``export.py``) all call it, so the same policy on the same seed gives the same figures
through each. The state is sampled at the physics rate (before every physics step and
after the last), whatever the decision interval, by an identity action filter.

============================================  ==============================================
duration_s                                    simulated time, s
env_steps                                     env steps (policy calls)
collided                                      1 if an AUV came closer than D_s to an
                                              obstacle, or than the agent distance to
                                              another AUV, at any physics step, else 0
lost_control                                  1 if a vehicle lost control (full model)
min_clearance_m                               min over physics instants, AUVs and
                                              obstacles of d - D_s, m (inf: no obstacle)
final_error_m                                 the team's consensus error at the end,
                                              max_i ||p_i - delta_i - p_0||, m
mean_error_m                                  the team error averaged over physics instants
rms_error_m                                   sqrt of the mean of ||p_i - delta_i - p_0||^2
                                              over physics instants and AUVs, m
broadcasts_per_agent_per_s                    broadcasts / n / duration
optional_broadcasts_per_agent_per_s           the same without the forced window-start
                                              samples kT
reduction                                     1 - broadcasts per agent / (duration / h):
                                              against broadcasting at every physics step
control_effort                                mean over time and AUVs of ||u / u_m||^2
                                              (the reward's effort term, unweighted)
return                                        the episode's rewards summed, mean over AUVs
intervention_rate                             share of agent-steps the CBF filter changed
                                              the action (the shield's, or the policy's
                                              own QP: the expert); NaN without a filter
fallbacks                                     agent-steps at which the filter fell back
                                              (NaN without a filter)
wall_ms_per_step                              wall time of the policy and env.step per env
                                              step, ms (the only figure that varies)
============================================  ==============================================
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import broadcast_rate, communication_reduction
from auv_marl.rewards import EFFORT
from auv_marl.simulation import Simulation
from auv_marl.wrappers import CBFShield

__all__ = ["METRICS", "PhysicsMonitor", "run_episode"]

METRICS = (
    "duration_s",
    "env_steps",
    "collided",
    "lost_control",
    "min_clearance_m",
    "final_error_m",
    "mean_error_m",
    "rms_error_m",
    "broadcasts_per_agent_per_s",
    "optional_broadcasts_per_agent_per_s",
    "reduction",
    "control_effort",
    "return",
    "intervention_rate",
    "fallbacks",
    "wall_ms_per_step",
)
"""The keys :func:`run_episode` returns, in table order (module docstring)."""

Policy = Callable[[dict[str, np.ndarray]], dict[str, Any]]


class PhysicsMonitor:
    """Sees the state before every physics step (an identity action filter) and, through
    :meth:`observe`, after the last: the minimum clearance and the consensus errors at
    the physics rate of env 0, whatever the decision interval."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.min_clearance = np.inf
        self.error_sq_sum = 0.0
        self.team_error_sum = 0.0
        self.instants = 0
        self.samples = 0

    def observe(self) -> None:
        sim = self.sim
        errors = sim.tracking_error_array()[0, 0]
        self.error_sq_sum += float(errors @ errors)
        self.team_error_sum += float(errors.max())
        self.samples += errors.size
        self.instants += 1
        if sim.obstacles.count:
            gap = sim.obstacle_distances[0] - sim.obstacles.safety_distances[0][None, :]
            self.min_clearance = min(self.min_clearance, float(gap.min()))

    def __call__(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        self.observe()
        return u


def _filter_figures(env: Any, policy: Any) -> tuple[float, float]:
    """(intervention rate, fallback count) of a shield wrapper or of the policy's own QP."""
    layer = env
    while layer is not None:  # the outermost shield: a CBFShield wrapper or the env's own
        if isinstance(layer, CBFShield) or (
            isinstance(layer, MultiAUVEnv) and layer.shield_stage is not None
        ):
            figures = layer.episode_statistics()
            return float(figures["intervention_rate"]), float(figures["status_counts"]["fallback"])
        layer = None if isinstance(layer, MultiAUVEnv) else getattr(layer, "env", None)
    counts = getattr(policy, "status_counts", None)
    if counts is None:
        return float("nan"), float("nan")
    total = sum(counts.values())
    rate = 1.0 - counts["passthrough"] / total if total else 0.0
    return float(rate), float(counts["fallback"])


def run_episode(
    env: Any,
    policy: Policy,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
    max_steps: int | None = None,
    on_step: Callable[[MultiAUVEnv, dict[str, Any] | None, dict[str, Any] | None], None]
    | None = None,
    filter_owner: Any = None,
) -> dict[str, float]:
    """Reset ``env`` with ``seed`` and run ``policy`` to the episode's end (or for
    ``max_steps`` env steps); return :data:`METRICS`.

    Args:
        env: a MultiAUVEnv or a wrapper of one (``env.unwrapped``).
        policy: maps the observation dict to the action dict.
        on_step: called as ``on_step(base_env, rewards, infos)`` after the reset (both
            None) and after every env step, e.g. to record the trajectory.
        filter_owner: whose QP statistics count as the filter's when ``env`` is not a
            shield wrapper (default ``policy``: the expert's ``status_counts``).
    """
    base: MultiAUVEnv = env.unwrapped
    sim = base.simulation
    monitor = PhysicsMonitor(sim)
    base.add_action_filter(monitor)
    try:
        observations, _ = env.reset(seed=seed, options=options)
        if on_step is not None:
            on_step(base, None, None)
        agents = list(base.possible_agents)
        effort = np.zeros(len(agents))
        total_return = 0.0
        collided = lost = False
        wall = 0.0
        steps = 0
        while env.agents and (max_steps is None or steps < max_steps):
            start = time.perf_counter()
            actions = policy(observations)
            observations, rewards, _, _, infos = env.step(actions)
            wall += time.perf_counter() - start
            steps += 1
            effort += base.raw_reward_terms[EFFORT]
            total_return += float(np.mean([rewards[a] for a in agents]))
            collided = collided or any(infos[a]["collision"] for a in agents)
            lost = lost or any(infos[a]["lost_control"] for a in agents)
            if on_step is not None:
                on_step(base, rewards, infos)
        monitor.observe()  # the final state, after the last physics step
    finally:
        base.remove_action_filter(monitor)
    duration = float(sim.time[0])
    counts = sim.trigger_counts[0].astype(float)
    optional = counts - sim.forced_counts[0]
    intervention, fallbacks = _filter_figures(env, policy if filter_owner is None else filter_owner)
    errors = sim.tracking_error_array()[0, 0]
    positive = duration > 0
    return {
        "duration_s": duration,
        "env_steps": steps,
        "collided": float(collided),
        "lost_control": float(lost),
        "min_clearance_m": monitor.min_clearance,
        "final_error_m": float(errors.max()),
        "mean_error_m": monitor.team_error_sum / monitor.instants,
        "rms_error_m": float(np.sqrt(monitor.error_sq_sum / monitor.samples)),
        "broadcasts_per_agent_per_s": broadcast_rate(counts, duration) if positive else 0.0,
        "optional_broadcasts_per_agent_per_s": (
            broadcast_rate(optional, duration) if positive else 0.0
        ),
        "reduction": (
            float(np.mean(communication_reduction(counts, duration, sim.dt))) if positive else 0.0
        ),
        "control_effort": float(np.mean(effort) / duration) if positive else 0.0,
        "return": total_return,
        "intervention_rate": intervention,
        "fallbacks": fallbacks,
        "wall_ms_per_step": 1000.0 * wall / steps if steps else 0.0,
    }
