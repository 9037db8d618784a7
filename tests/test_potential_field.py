"""The potential-field baseline (IET consensus + APF) on hand-made cases."""

import numpy as np
import pytest

import auv_marl
from auv_marl.policies import NominalIETPolicy, PotentialFieldPolicy
from auv_marl.policies.potential_field import repulsion
from auv_marl.rollout import rollout


def test_repulsion_by_hand():
    # one obstacle 25 m straight ahead (+x), D_s = 15: clearance 10 m, inside rho_0 = 40
    centre = np.array([[25.0, 0.0, 0.0]])
    force = repulsion(centre, np.array([15.0]), np.array([True]), 1000.0, 40.0, 10.0)
    expected = 1000.0 * (1 / 10 - 1 / 40) / 10**2
    np.testing.assert_allclose(force, [-expected, 0.0, 0.0])  # pushed away, along -x


def test_no_force_beyond_influence_or_for_padding():
    centres = np.array([[0.0, 60.0, 0.0], [0.0, 20.0, 0.0]])
    ds = np.array([15.0, 15.0])
    far = repulsion(centres[:1], ds[:1], np.array([True]), 1000.0, 40.0, 10.0)
    padding = repulsion(centres[1:], ds[1:], np.array([False]), 1000.0, 40.0, 10.0)
    np.testing.assert_array_equal(far, 0.0)
    np.testing.assert_array_equal(padding, 0.0)


def test_forces_add_and_inside_a_barrier_push_straight_out():
    centres = np.array([[20.0, 0.0, 0.0], [-20.0, 0.0, 0.0]])  # symmetric: they cancel
    both = repulsion(centres, np.array([15.0, 15.0]), np.array([True, True]), 1e3, 40.0, 10.0)
    np.testing.assert_allclose(both, 0.0, atol=1e-12)
    inside = repulsion(centres[:1] * 0.5, np.array([15.0]), np.array([True]), 1e3, 40.0, 10.0)
    np.testing.assert_allclose(inside, [[-10.0 * np.sqrt(3.0), 0.0, 0.0]][0])


def test_without_obstacles_it_is_the_nominal_controller():
    env = auv_marl.parallel_env("paper_nominal")
    obs, _ = env.reset(seed=0)
    stacked = np.stack([obs[a] for a in env.possible_agents])
    np.testing.assert_array_equal(
        PotentialFieldPolicy(env).act(stacked), NominalIETPolicy(env).act(stacked)
    )


def test_passes_the_paper_obstacles_with_the_default_gains():
    env = auv_marl.parallel_env("paper")
    run = rollout(env, PotentialFieldPolicy(env), seed=0)
    assert not run.collided and run.duration == pytest.approx(120.0)
    assert run.metrics["min_clearance"] > 0.0


def test_bad_gains_are_errors():
    env = auv_marl.parallel_env("paper")
    with pytest.raises(ValueError, match="influence"):
        PotentialFieldPolicy(env, influence=0.0)
    with pytest.raises(ValueError, match="repulsion_gain"):
        PotentialFieldPolicy(env, repulsion_gain=float("nan"))
