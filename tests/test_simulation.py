"""The batched core: a batch of two equals two batches of one; partial resets."""

import numpy as np

import auv_marl
from auv_marl.policies import iet_consensus_control
from auv_marl.simulation import Simulation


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
