"""Ocean currents: the drift over ground, the Gauss-Markov law, seeds, the shield's view."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import auv_marl
from auv_marl.config import (
    ConfigError,
    CurrentConfig,
    EnvConfig,
    ObstacleConfig,
    ObstacleSpec,
)
from auv_marl.currents import current_bounds
from auv_marl.simulation import Simulation
from tests.resting import resting

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def test_a_uniform_current_carries_a_resting_vehicle_at_its_speed():
    current = CurrentConfig(mean=(0.4, -0.3, 0.05))
    config = EnvConfig(n_agents=2, max_time=20.0, current=current)
    start = np.array([[0.0, 0.0, 0.0], [10.0, 5.0, 0.0]])
    sim = resting(config, start)
    for _ in range(1000):
        sim.step(np.zeros((1, 2, 5)))
    expected = start + 1000 * 0.01 * np.array(current.mean)
    np.testing.assert_allclose(sim.x[0, :, :3], expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(sim.v[0], 0.0)  # the rates are through the water
    np.testing.assert_array_equal(sim.current[0], current.mean)


def test_the_gauss_markov_part_has_its_stationary_law_and_correlation():
    deviation, correlation_time = (0.2, 0.1, 0.05), 3.0
    current = CurrentConfig(mean=(1.0, 0.0, 0.0), deviation=deviation,
                            correlation_time=correlation_time)  # fmt: skip
    config = EnvConfig(n_agents=1, max_time=10.0, current=current)
    sim = resting(config, np.zeros((1, 3)), num_envs=4000)
    start = sim.current.copy()
    np.testing.assert_allclose(start.mean(axis=0), current.mean, atol=4 * 0.2 / math.sqrt(4000))
    np.testing.assert_allclose(start.std(axis=0), deviation, rtol=0.05)
    for _ in range(300):  # one correlation time
        sim.step(np.zeros((4000, 1, 5)))
    later = sim.current
    np.testing.assert_allclose(later.std(axis=0), deviation, rtol=0.05)
    for k in range(3):
        correlation = np.corrcoef(start[:, k], later[:, k])[0, 1]
        assert correlation == pytest.approx(math.exp(-1.0), abs=0.05)


def test_same_seed_same_current_in_any_batch():
    config = dataclasses.replace(auv_marl.scenarios.make("currents"), max_time=5.0)

    def currents(seed, num_envs, env):
        sim = Simulation(config, num_envs)
        sim.reset([np.random.default_rng(seed + b) for b in range(num_envs)])
        history = []
        for _ in range(200):
            sim.step(np.zeros((num_envs, sim.n_agents, 5)))
            history.append(sim.current[env].copy())
        return np.array(history), sim.z[env].copy()

    first, again, in_batch = currents(3, 1, 0), currents(3, 1, 0), currents(1, 3, 2)
    for a, b in ((first, again), (first, in_batch)):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(first[0], currents(4, 1, 0)[0])
    assert first[0].std(axis=0)[0] > 0  # it varies


def test_obstacles_are_seen_moving_against_the_current():
    obstacle = ObstacleSpec(centre=(40.0, 0.0, 0.0), safety_distance=5.0)
    current = CurrentConfig(mean=(0.5, 0.0, 0.0))
    config = EnvConfig(n_agents=1, max_time=5.0, current=current,
                       obstacles=ObstacleConfig(obstacles=(obstacle,)))  # fmt: skip
    env = auv_marl.parallel_env(config=config)
    start = np.zeros((1, 10))
    start[0, 5:8] = (1.0, 0.5, 0.0)  # moving through the water
    obs, _ = env.reset(seed=0, options={"initial_state": start})
    sim = env.simulation
    np.testing.assert_array_equal(sim.obstacle_velocities[0], 0.0)  # over ground
    np.testing.assert_allclose(sim.obstacle_water_velocities[0], [[-0.5, 0.0, 0.0]])
    layout = env.observation_layout
    decoded = layout.decode(obs["auv_1"])
    velocity = decoded["obstacles"][0, 3:6]  # its velocity minus the own, in the water
    np.testing.assert_allclose(velocity, [-0.5, 0.0, 0.0] - sim.v[0, 0, :3], atol=1e-5)
    speed, _ = current_bounds(current, 0.01)
    np.testing.assert_allclose(sim.obstacle_speed_bounds[0], [speed])


def test_the_shield_keeps_a_vehicle_the_current_pushes_at_an_obstacle_clear():
    obstacle = ObstacleSpec(centre=(30.0, 0.0, 0.0), safety_distance=10.0)
    current = CurrentConfig(mean=(2.0, 0.0, 0.0), deviation=(0.1, 0.1, 0.0),
                            correlation_time=120.0)  # fmt: skip
    config = EnvConfig(n_agents=1, max_time=20.0, current=current,
                       obstacles=ObstacleConfig(obstacles=(obstacle,)))  # fmt: skip

    def closest(shield):
        env = auv_marl.parallel_env(config=config, shield=shield)
        env.reset(seed=0, options={"initial_state": np.zeros((1, 10))})
        nearest, collided = np.inf, False
        while env.agents:
            _, _, _, _, infos = env.step({"auv_1": np.zeros(5, dtype=np.float32)})
            nearest = min(nearest, infos["auv_1"]["min_obstacle_distance"])
            collided |= infos["auv_1"]["collision"]
        return nearest, collided

    assert closest(False)[1]  # the water alone carries it into the obstacle
    nearest, collided = closest(True)
    assert not collided and nearest >= 10.0


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"mean": (0.0, 11.0, 0.0)}, r"mean\[1\]"),
        ({"mean": (0.0, 0.0)}, "mean"),
        ({"deviation": (0.1, -0.1, 0.0)}, "deviation"),
        ({"deviation": (float("nan"), 0.0, 0.0)}, r"deviation\[0\]"),
        ({"correlation_time": 0.0}, "correlation_time"),
        ({"correlation_time": 60.0}, "correlation_time"),  # no deviation: it would not act
    ],
)
def test_bad_currents_name_the_field(changes, field):
    with pytest.raises(ConfigError, match=rf"CurrentConfig\.{field} = "):
        CurrentConfig(**changes)


def test_a_current_the_shield_cannot_brake_against_is_refused():
    current = CurrentConfig(deviation=(3.0, 3.0, 3.0), correlation_time=0.05)
    config = dataclasses.replace(auv_marl.scenarios.make("paper"), current=current)
    with pytest.raises(ConfigError, match=r"relative to the water \(EnvConfig\.current\)"):
        auv_marl.parallel_env(config=config, shield=True)
    fast = CurrentConfig(mean=(25.0 / 2.5, 0.0, 0.0))  # 10 m/s, with v_max = 5 m/s
    slow_vehicle = dataclasses.replace(config.dynamics, v_max=5.0)
    config = dataclasses.replace(config, current=fast, dynamics=slow_vehicle)
    with pytest.raises(ConfigError, match="can run an AUV down"):
        auv_marl.parallel_env(config=config, shield=True)


def test_check_stability_says_what_theorem_1_does_not_cover():
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", "check-stability", "--scenario", "currents"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "not covered by the theorem" in result.stdout and "a current" in result.stdout
