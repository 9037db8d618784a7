"""The nominal IET controller: from observations as from the privileged state; consensus."""

import numpy as np
import pytest

import auv_marl
from auv_marl.policies import NominalIETPolicy, iet_consensus_control
from auv_marl.rollout import rollout


@pytest.mark.parametrize("name", ["paper", "paper_nominal", "consensus_rl", "obstacles_rl"])
@pytest.mark.parametrize("preset", ["mixed_tree", "chain", "all_pinned", "ring_one_pin"])
def test_actions_from_observations_equal_the_privileged_ones(name, preset):
    from auv_marl.config import TopologyConfig

    cfg = auv_marl.scenarios.make(name, topology=TopologyConfig(preset=preset))
    env = auv_marl.parallel_env(config=cfg)
    policy = NominalIETPolicy(env)
    obs, _ = env.reset(seed=5)
    sim = env.simulation
    u_max = cfg.dynamics.u_max
    for _ in range(150):
        if not env.agents:
            break
        actions = policy(obs)
        u = iet_consensus_control(
            sim.laplacian,
            sim.pinning,
            sim.hat_x - sim.offsets,
            sim.hat_v,
            sim.leader_x,
            sim.leader_v,
        )[0]
        expected = np.clip(u / u_max, -1, 1)
        got = np.stack([actions[a] for a in env.possible_agents])
        # observations are float32: agree to float32 precision of the scaled inputs
        np.testing.assert_allclose(got, expected, atol=2e-5)
        obs, *_ = env.step(actions)


SEEDS = range(6)


@pytest.fixture(scope="module")
def nominal_runs():
    env = auv_marl.parallel_env("paper_nominal")
    policy = NominalIETPolicy(env)
    return [rollout(env, policy, seed=s) for s in SEEDS]


def test_paper_nominal_reaches_consensus(nominal_runs):
    # At t = 40 s the trigger (28) bounds the sampling error inside windows by
    # sqrt(beta_2 / n * exp(-0.1 * 40)) = 1.21 m; the consensus error is driven down to the
    # order of that sampling error (measured 0.57-0.58 m over seeds 0-9), so 1.21 m is the
    # bound: beyond it consensus has not been reached.
    bound = np.sqrt(400 / 5 * np.exp(-0.1 * 40))
    for run in nominal_runs:
        assert not run.collided
        assert run.metrics["position_error_at"][40.0] < bound
        assert run.metrics["final_velocity_error"] < 0.2
        # and it is converging: the error at 40 s is far below the initial one
        assert run.metrics["position_error_at"][40.0] < 0.1 * run.position_errors[0].max()


def test_paper_nominal_broadcasts_over_90_percent_less(nominal_runs):
    for run in nominal_runs:
        every_step = 40.0 / 0.01
        counts = run.trigger_counts[-1]
        assert np.all(counts < 0.1 * every_step)
        assert np.all(np.array(run.metrics["communication_reduction"]) > 0.9)
        assert np.all(counts >= 40)  # at least the forced window-start samples


def test_policy_validates_gain():
    env = auv_marl.parallel_env("paper_nominal")
    with pytest.raises(ValueError, match="gain"):
        NominalIETPolicy(env, gain=(1.0, 2.0))


def test_same_seed_same_rollout(nominal_runs):
    env = auv_marl.parallel_env("paper_nominal")
    again = rollout(env, NominalIETPolicy(env), seed=0)
    np.testing.assert_array_equal(again.states, nominal_runs[0].states)
    np.testing.assert_array_equal(again.trigger_counts, nominal_runs[0].trigger_counts)
