"""One runner (auv_marl.episodes): the same figures through every caller."""

import dataclasses
import math

import numpy as np
import pytest

import auv_marl
from auv_marl.baselines.runner import Cell, run_episode
from auv_marl.baselines.suites import Case
from auv_marl.episodes import METRICS, PhysicsMonitor
from auv_marl.policies import ExpertPolicy
from auv_marl.rollout import rollout
from auv_marl.training.common import EVALUATION_KEYS, evaluate_episodes

# every figure but those that differ by caller: the wall time, and the filter's figures
# (the training evaluation wraps the policy, so it sees no QP statistics)
SHARED = tuple(
    key
    for key in METRICS
    if key not in ("wall_ms_per_step", "intervention_rate", "fallbacks", "lost_control")
)


@pytest.mark.parametrize("scenario", ["obstacles_rl", "paper"])
def test_rollout_the_benchmark_and_training_give_the_same_figures(scenario):
    """The expert on one seed: rollout's metrics, a benchmark cell's row and training's
    evaluation agree on every shared figure, bit for bit (physics-rate sampling also
    where a decision spans 10 physics steps, obstacles_rl)."""
    case = Case(scenario, max_time=12.0)
    config = case.config()
    seed = 4
    env = auv_marl.parallel_env(config=config)
    recorded = rollout(env, ExpertPolicy(env), seed=seed).metrics
    row = run_episode(Cell("expert", case, seed))
    (evaluated,) = evaluate_episodes(
        None,
        config,
        1,
        seed,
        make_act=lambda e: ExpertPolicy(e).act,  # type: ignore[arg-type]
    )
    for key in SHARED:
        if key in row:
            assert row[key] == recorded[key], key
    for key, source in EVALUATION_KEYS.items():
        assert evaluated[key] == recorded[source], key
    assert recorded["intervention_rate"] == row["intervention_rate"]
    assert set(METRICS) <= set(recorded)
    assert recorded["min_clearance"] == recorded["min_clearance_m"] < math.inf


def test_clearance_is_sampled_at_every_physics_step():
    """With 10 physics steps a decision, the runner sees the 9 in between: its clearance
    is at most the env-step record's, and equals the minimum over a physics-rate probe."""
    config = dataclasses.replace(auv_marl.scenarios.make("obstacles_rl"), max_time=20.0)
    env = auv_marl.parallel_env(config=config)
    probe = PhysicsMonitor(env.simulation)
    env.add_action_filter(probe)
    run = rollout(env, ExpertPolicy(env), seed=1)
    probe.observe()
    env.remove_action_filter(probe)
    sampled = float((run.obstacle_distances - run.safety_distances).min())
    assert run.metrics["min_clearance_m"] == probe.min_clearance <= sampled
    with pytest.raises(ValueError, match="was not added"):
        env.remove_action_filter(probe)


def test_the_runner_leaves_no_filter_behind():
    env = auv_marl.parallel_env(config=auv_marl.scenarios.make("paper_nominal"))
    before = len(env._action_filters)
    rollout(env, lambda obs: {a: np.zeros(5, np.float32) for a in obs}, seed=0, max_steps=3)
    assert len(env._action_filters) == before


def test_a_plain_wrapper_around_an_unshielded_env_reports_no_filter():
    """PettingZoo's wrappers forward attribute lookups: the runner looks for a shield by
    type, not by the wrapper's attributes."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    from auv_marl.episodes import run_episode
    from auv_marl.wrappers import CBFShield

    config = dataclasses.replace(auv_marl.scenarios.make("paper"), max_time=1.0)
    zero = lambda obs: {a: np.zeros(5, np.float32) for a in obs}  # noqa: E731
    plain = run_episode(BaseParallelWrapper(auv_marl.parallel_env(config=config)), zero)
    assert math.isnan(plain["intervention_rate"]) and math.isnan(plain["fallbacks"])
    shielded = run_episode(
        BaseParallelWrapper(CBFShield(auv_marl.parallel_env(config=config))), zero
    )
    own = run_episode(auv_marl.parallel_env(config=config, shield=True), zero)
    assert shielded["intervention_rate"] == own["intervention_rate"] >= 0.0
