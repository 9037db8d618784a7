"""The batched core: a batch of two equals two batches of one; partial resets."""

import numpy as np
import pytest

import auv_marl
from auv_marl.policies import iet_consensus_control
from auv_marl.simulation import Simulation

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def _control(sim):
    u = iet_consensus_control(
        sim.laplacian, sim.pinning, sim.hat_x - sim.offsets, sim.hat_v, sim.leader_x, sim.leader_v
    )
    return np.clip(u, -10, 10)


def test_batch_equals_singles():
    cfg = auv_marl.scenarios.make("obstacles_rl")
    batch = Simulation(cfg, num_envs=2)
    singles = [Simulation(cfg), Simulation(cfg)]
    batch.reset([np.random.default_rng(0), np.random.default_rng(1)])
    for k, sim in enumerate(singles):
        sim.reset([np.random.default_rng(k)])
    for _ in range(300):
        batch.step(_control(batch))
        for sim in singles:
            sim.step(_control(sim))
    for k, sim in enumerate(singles):
        np.testing.assert_allclose(batch.x[k], sim.x[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(batch.trigger_counts[k], sim.trigger_counts[0])
        np.testing.assert_allclose(batch.obstacle_positions[k], sim.obstacle_positions[0])


def test_partial_reset_leaves_the_other_env_alone():
    cfg = auv_marl.scenarios.make("paper_nominal")
    sim = Simulation(cfg, num_envs=2)
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    sim.reset(rngs)
    for _ in range(57):
        sim.step(_control(sim))
    keep = (sim.x[1].copy(), sim.trigger_counts[1].copy(), sim.broadcast[1].copy())
    sim.reset(rngs, env_mask=np.array([True, False]))
    assert sim.step_index.tolist() == [0, 57]
    np.testing.assert_array_equal(sim.x[1], keep[0])
    np.testing.assert_array_equal(sim.trigger_counts[1], keep[1])
    np.testing.assert_array_equal(sim.broadcast[1], keep[2])
    assert sim.broadcast[0].all()  # the reset env's forced first broadcast


def test_before_the_first_reset_the_leader_is_at_its_start():
    sim = Simulation(auv_marl.scenarios.make("paper"), num_envs=2)
    start = np.concatenate(sim.trajectory.leader_state(np.zeros(1)), axis=-1)[0]
    np.testing.assert_array_equal(sim.leader_z, np.tile(start[:10], (2, 1)))
    assert sim.trigger_terms is None  # no instant sampled yet


def test_a_wrongly_shaped_input_is_refused_before_anything_changes():
    sim = Simulation(auv_marl.scenarios.make("paper"), num_envs=1)
    sim.reset([np.random.default_rng(0)])
    before = {name: np.copy(getattr(sim, name)) for name in ("z", "drift", "leader_z")}
    head = sim.buffer._head  # the delay ring must not move either
    for u in (np.zeros((5, 5)), np.zeros((1, 4, 5)), np.zeros((1, 5, 3))):
        with pytest.raises(ValueError, match=r"u has shape .* expected \(1, 5, 5\)"):
            sim.step(u)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(sim, name), value)
    assert sim.buffer._head == head and sim.step_index[0] == 0


def test_the_nearest_obstacle_distance_propagates_nan():
    sim = Simulation(auv_marl.scenarios.make("paper"), num_envs=1)
    sim.reset([np.random.default_rng(0)])
    sim.step(np.full((1, 5, 5), np.nan))
    np.testing.assert_array_equal(
        np.isnan(sim.nearest_obstacle_distance), np.isnan(sim.obstacle_distances).any(axis=-1)
    )
    assert np.isnan(sim.nearest_obstacle_distance).all()
