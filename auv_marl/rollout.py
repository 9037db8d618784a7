"""Run a policy through an environment and record what happened.

``rollout(env, policy, seed=0)`` returns a :class:`Run` with the privileged
trajectory, sampled at every env step (every physics step when the decision
interval is 1), and ``run.metrics``. The policy is any callable mapping the
observation dict to an action dict, e.g. :class:`~auv_marl.policies.NominalIETPolicy`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import communication_reduction, error_at, first_time_below, min_clearance
from auv_marl.simulation import NO_GAP

__all__ = ["Policy", "Run", "rollout", "summarise"]

Policy = Callable[[dict[str, np.ndarray]], dict[str, Any]]
"""A policy maps the observation dict to an action dict."""


@dataclass
class Run:
    """A recorded episode. T = number of recorded instants (reset + every env step).

    Attributes:
        times: (T,) s.
        states, rates: (T, n, 5) followers' x and v (m, rad; m/s, rad/s).
        leader_states, leader_rates: (T, 5).
        broadcast_states, broadcast_rates: (T, n, 5) latest broadcasts hat x, hat v (after
            the instant's samples).
        drifts: (T, n, 5) the residual f of each follower at the instant, m/s^2, rad/s^2.
        formation_offsets: (n, 5) delta_i (zero in the paper).
        actions: (T - 1, n, action_dim) as given to the env (before clipping).
        triggered: (T, n) broadcast at that instant, sampled at its state (at reset:
            the window-start sample of t = 0); with a decision interval of k > 1 steps, at
            one of the k physics instants that end at it.
        forced: (T, n) of those, the forced window-start samples (kT).
        trigger_counts, forced_counts: (T, n) cumulative broadcasts, forced ones.
        window_active: (T, n).
        position_errors, velocity_errors: (T, n) to the formation slot, m and m/s.
        obstacle_distances: (T, n, m) to obstacle centres, m.
        collisions: (T, n) the follower collided (closer than D_s to an obstacle, or to
            another AUV) during the step ending at that instant (at reset: t = 0).
        safety_distances: (m,) D_s.
        trigger_error_sq, trigger_threshold, trigger_theta: (T, n) the parts of g_i (28)
            (event mode; nan otherwise).
        rewards: (T - 1, n).
        collided: whether the episode ended in a collision.
        dt: physics step, s.
        min_inter_event_time: (n,) shortest gap between two broadcasts, s (inf if < 2).
        metrics: summary figures (see :func:`rollout`).
    """

    times: np.ndarray
    states: np.ndarray
    rates: np.ndarray
    leader_states: np.ndarray
    leader_rates: np.ndarray
    broadcast_states: np.ndarray
    broadcast_rates: np.ndarray
    drifts: np.ndarray
    formation_offsets: np.ndarray
    actions: np.ndarray
    triggered: np.ndarray
    forced: np.ndarray
    trigger_counts: np.ndarray
    forced_counts: np.ndarray
    window_active: np.ndarray
    position_errors: np.ndarray
    velocity_errors: np.ndarray
    obstacle_distances: np.ndarray
    collisions: np.ndarray
    safety_distances: np.ndarray
    trigger_error_sq: np.ndarray
    trigger_threshold: np.ndarray
    trigger_theta: np.ndarray
    rewards: np.ndarray
    collided: bool
    dt: float
    min_inter_event_time: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])


def rollout(
    env: MultiAUVEnv,
    policy: Policy,
    seed: int | None = 0,
    max_steps: int | None = None,
    options: dict[str, Any] | None = None,
) -> Run:
    """Run one episode (or ``max_steps`` env steps) of ``policy`` in ``env`` through
    :func:`auv_marl.episodes.run_episode` and record it.

    ``run.metrics`` holds the runner's figures (:data:`auv_marl.episodes.METRICS`, the
    same definitions the benchmark and training's evaluation use: clearance and errors
    at the physics rate) and, from the record: ``duration`` (s), ``trigger_counts`` (per
    follower), ``communication_reduction`` (per follower, against every-step
    broadcasting), ``final_position_error`` (= ``final_error_m``) and
    ``final_velocity_error`` (team maxima at the end), ``position_error_at`` (team
    maxima at 5, 10, 20, 40 s and so on within the run), ``settling_time_1m`` (s after
    which the team error stays below 1 m), ``min_clearance`` (= ``min_clearance_m``),
    ``collided``, ``min_inter_event_time`` (s).
    """
    from auv_marl.episodes import run_episode

    records: dict[str, list[np.ndarray]] = {key: [] for key in _RECORDED}
    actions_log: list[np.ndarray] = []
    rewards_log: list[np.ndarray] = []
    agents = list(env.possible_agents)
    nan = np.full(env.config.n_agents, np.nan)
    sim = env.simulation
    forced_before = np.zeros(env.config.n_agents, dtype=np.int64)

    def record(
        base: MultiAUVEnv, rewards: dict[str, Any] | None, infos: dict[str, Any] | None
    ) -> None:
        nonlocal forced_before
        if rewards is None or infos is None:  # the reset
            triggered = sim.broadcast[0].copy()
            forced = sim.forced_broadcast[0].copy()
            collisions = sim.collided[0].copy()
        else:
            triggered = np.array([infos[a]["triggered"] for a in agents])
            forced = sim.forced_counts[0] > forced_before  # (any of the step's instants)
            collisions = np.array([bool(infos[a]["collision"]) for a in agents])
            rewards_log.append(np.array([rewards[a] for a in agents]))
        forced_before = sim.forced_counts[0].copy()
        pos_err, vel_err, _ = sim.tracking_errors()
        terms = sim.trigger_terms
        values = {
            "times": np.array(sim.time[0]),
            "states": sim.x[0].copy(),
            "rates": sim.v[0].copy(),
            "leader_states": sim.leader_x[0].copy(),
            "leader_rates": sim.leader_v[0].copy(),
            "broadcast_states": sim.hat_x[0].copy(),
            "broadcast_rates": sim.hat_v[0].copy(),
            "drifts": sim.drift[0].copy(),
            "triggered": triggered,
            "forced": forced,
            "trigger_counts": sim.trigger_counts[0].copy(),
            "forced_counts": sim.forced_counts[0].copy(),
            "window_active": sim.window_active[0].copy(),
            "position_errors": pos_err[0].copy(),
            "velocity_errors": vel_err[0].copy(),
            "obstacle_distances": sim.obstacle_distances[0].copy(),
            "collisions": collisions,
            "trigger_error_sq": nan if terms is None else terms.error_sq[0].copy(),
            "trigger_threshold": nan if terms is None else terms.threshold[0].copy(),
            "trigger_theta": nan if terms is None else terms.theta[0].copy(),
        }
        for key, value in values.items():
            records[key].append(value)

    def logged(observations: dict[str, np.ndarray]) -> dict[str, Any]:
        actions = policy(observations)
        actions_log.append(np.stack([np.asarray(actions[a], dtype=float) for a in agents]))
        return actions

    figures = run_episode(
        env,
        logged,
        seed=seed,
        options=options,
        max_steps=max_steps,
        on_step=record,
        filter_owner=policy,
    )
    steps = int(figures["env_steps"])
    stacked: dict[str, Any] = {key: np.stack(values) for key, values in records.items()}
    gaps = sim.min_inter_event_steps[0]
    run = Run(
        **stacked,
        actions=np.array(actions_log).reshape(steps, len(agents), env.action_dim),
        safety_distances=sim.obstacles.safety_distances[0].copy(),
        formation_offsets=sim.offsets.copy(),
        rewards=np.array(rewards_log).reshape(steps, len(agents)),
        collided=bool(figures["collided"]),
        dt=sim.dt,
        min_inter_event_time=np.where(gaps == NO_GAP, np.inf, gaps * sim.dt),
    )
    run.metrics = {
        **figures,
        **summarise(run),
        "min_clearance": figures["min_clearance_m"],
        "final_position_error": figures["final_error_m"],
    }
    return run


_RECORDED = (
    "times",
    "states",
    "rates",
    "leader_states",
    "leader_rates",
    "broadcast_states",
    "broadcast_rates",
    "drifts",
    "triggered",
    "forced",
    "trigger_counts",
    "forced_counts",
    "window_active",
    "position_errors",
    "velocity_errors",
    "obstacle_distances",
    "collisions",
    "trigger_error_sq",
    "trigger_threshold",
    "trigger_theta",
)


def summarise(run: Run) -> dict[str, Any]:
    """The summary figures of a recorded run, from its records (sampled at the env steps;
    :func:`rollout` replaces ``min_clearance`` and ``final_position_error`` by the
    runner's, sampled at the physics rate)."""
    duration = run.duration
    counts = run.trigger_counts[-1]
    checkpoints = [t for t in (5.0, 10.0, 20.0, 40.0, 60.0, 120.0) if t <= run.times[-1] + 1e-9]
    return {
        "duration": duration,
        "trigger_counts": counts.tolist(),
        "communication_reduction": (
            communication_reduction(counts, duration, run.dt).tolist() if duration > 0 else []
        ),
        "final_position_error": float(run.position_errors[-1].max()),
        "final_velocity_error": float(run.velocity_errors[-1].max()),
        "position_error_at": {t: error_at(run.times, run.position_errors, t) for t in checkpoints},
        "settling_time_1m": first_time_below(run.times, run.position_errors, 1.0),
        "min_clearance": min_clearance(run.obstacle_distances, run.safety_distances),
        "collided": run.collided,
        "min_inter_event_time": float(np.min(run.min_inter_event_time)),
    }
