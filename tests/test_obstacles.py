"""Obstacles: the paper's five, moving kinematics and bounds, seeded random fields."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import auv_marl
from auv_marl.config import (
    ConfigError,
    ObstacleConfig,
    ObstacleSpec,
    RandomObstacleFieldConfig,
    TrajectoryConfig,
)
from auv_marl.observations import _nearest
from auv_marl.obstacles import PAPER_OBSTACLES, ObstacleField, random_obstacles
from auv_marl.trajectories import Trajectory

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def test_paper_obstacles_lie_on_the_leader_path():
    centres = np.array([o.centre for o in PAPER_OBSTACLES])
    np.testing.assert_allclose(centres[:, 0], [314, 291, 250, 105, 68])
    np.testing.assert_allclose(np.hypot(centres[:, 0], centres[:, 1]), 320, atol=6)
    path = Trajectory(TrajectoryConfig()).translational(np.linspace(0, 120, 12001))[0]
    gaps = np.linalg.norm(path[:, None] - centres[None], axis=-1).min(axis=0)
    assert np.all(gaps < 15.0)  # every one of them is within D_s of the path


def test_moving_obstacle_kinematics_and_bounds():
    spec = ObstacleSpec(
        centre=(1.0, 2.0, 3.0), velocity=(0.5, 0.0, -0.2), amplitude=(4.0, 2.0, 0.0), period=20.0
    )
    field = ObstacleField(ObstacleConfig(obstacles=(spec,)), num_envs=1)
    t = np.linspace(0, 60, 601)
    h = 1e-5
    states = [field.state(np.array([s])) for s in t]
    ahead = [field.state(np.array([s + h])) for s in t]
    behind = [field.state(np.array([s - h])) for s in t]
    speed, accel = [], []
    for now, a, b in zip(states, ahead, behind, strict=True):
        np.testing.assert_allclose((a.positions - b.positions) / (2 * h), now.velocities, atol=1e-6)
        np.testing.assert_allclose(
            (a.velocities - b.velocities) / (2 * h), now.accelerations, atol=1e-6
        )
        speed.append(np.linalg.norm(now.velocities))
        accel.append(np.linalg.norm(now.accelerations))
    assert max(speed) <= spec.speed_bound + 1e-12
    assert max(accel) <= spec.acceleration_bound + 1e-12
    assert max(speed) > 0.9 * spec.speed_bound


def test_random_field_is_seeded_and_on_the_path():
    field = RandomObstacleFieldConfig(count=6, time_range=(5.0, 30.0), lateral_spread=3.0)
    traj = Trajectory(TrajectoryConfig())
    a = random_obstacles(field, traj, np.random.default_rng(1))
    b = random_obstacles(field, traj, np.random.default_rng(1))
    c = random_obstacles(field, traj, np.random.default_rng(2))
    assert a == b and a != c
    path = traj.translational(np.linspace(0, 35, 3501))[0]
    centres = np.array([o.centre for o in a])
    assert np.linalg.norm(path[:, None] - centres[None], axis=-1).min(axis=0).max() < 20
    for o in a:
        assert 8.0 <= o.safety_distance <= 15.0


def test_env_random_field_changes_between_episodes():
    env = auv_marl.parallel_env("obstacles_rl")
    env.reset(seed=0)
    first = env.snapshot().obstacle_positions
    env.reset()
    second = env.snapshot().obstacle_positions
    env.reset(seed=0)
    again = env.snapshot().obstacle_positions
    assert first.shape == (4, 3)
    assert not np.allclose(first, second)
    np.testing.assert_array_equal(first, again)


def test_observations_and_infos_follow_a_new_draw_of_the_field():
    """What is kept between steps of still obstacles (their features, the model of the
    instant) is drawn anew with the field: a reset env sees what a fresh env sees."""
    env = auv_marl.parallel_env("obstacles_rl")
    env.reset(seed=0)
    for _ in range(3):
        env.step({a: np.zeros(5, np.float32) for a in env.agents})
    obs, infos = env.reset(seed=5)
    fresh_obs, fresh_infos = auv_marl.parallel_env("obstacles_rl").reset(seed=5)
    for agent in env.possible_agents:
        np.testing.assert_array_equal(obs[agent], fresh_obs[agent])
        assert infos[agent] == fresh_infos[agent]
    sim = env.simulation
    np.testing.assert_array_equal(
        sim.nearest_obstacle_distance, sim.obstacle_distances.min(axis=-1)
    )


def test_random_field_keeps_clear_of_the_start():
    field = RandomObstacleFieldConfig(count=8, time_range=(0.0, 10.0), start_clearance=12.0)
    traj = Trajectory(TrajectoryConfig())
    start = traj.translational(np.zeros(1))[0][0]
    for seed in range(20):
        for o in random_obstacles(field, traj, np.random.default_rng(seed)):
            assert np.linalg.norm(np.array(o.centre) - start) >= o.safety_distance + 12.0


def test_impossible_random_field_is_a_clear_error():
    import pytest

    field = RandomObstacleFieldConfig(count=1, time_range=(0.0, 0.0), lateral_spread=0.0)
    with pytest.raises(ValueError, match="start_clearance"):
        random_obstacles(field, Trajectory(TrajectoryConfig()), np.random.default_rng(0))


def test_no_random_episode_starts_in_collision():
    env = auv_marl.parallel_env("obstacles_rl")
    for seed in range(30):
        _, infos = env.reset(seed=seed)
        assert not any(info["collision"] for info in infos.values())
        assert min(info["min_obstacle_distance"] for info in infos.values()) > 15.0


@settings(max_examples=200, deadline=None)
@given(
    distances=st.lists(
        st.sampled_from([0.0, 1.0, 2.5, 7.0, 40.0, 99.0]) | st.floats(0.0, 500.0),
        min_size=1,
        max_size=40,
    ),
    data=st.data(),
)
def test_the_observed_obstacles_are_the_nearest_first(distances, data):
    """The observation's obstacle slots: the `take` nearest, nearest first, ties to the
    lower index (numpy's stable argsort), ties and repeated distances included."""
    d = np.array(distances)
    take = data.draw(st.integers(1, len(d)))
    order = np.empty(take, dtype=np.int64)
    _nearest(d, take, order)
    np.testing.assert_array_equal(order, np.argsort(d, kind="stable")[:take])


def _slots_seen(slot_order: str) -> np.ndarray:
    """AUV 1 at the origin moving +x at 3 m/s; obstacle 0 20 m behind it, obstacle 1 30 m
    ahead, obstacle 2 beyond sensing range: the observed centres (relative), in slot order."""
    obstacles = ObstacleConfig(
        obstacles=(
            ObstacleSpec(centre=(-20.0, 0.0, 0.0), safety_distance=5.0),
            ObstacleSpec(centre=(30.0, 0.0, 0.0), safety_distance=5.0),
            ObstacleSpec(centre=(0.0, 100.0, 0.0), safety_distance=5.0),
        ),
        max_observed=3,
        slot_order=slot_order,
    )
    env = auv_marl.parallel_env(config=auv_marl.scenarios.make("paper", obstacles=obstacles))
    state = np.zeros((env.config.n_agents, 10))
    state[:, 1] = 200.0 + 50.0 * np.arange(env.config.n_agents)  # the others far away
    state[0, 1] = 0.0
    state[0, 5] = 3.0
    obs, _ = env.reset(seed=0, options={"initial_state": state})
    decoded = env.observation_layout.decode(obs["auv_1"])
    assert decoded["obstacle_mask"].tolist() == [1.0, 1.0, 0.0]  # the far one is not seen
    return decoded["obstacles"][:2, :3]


def test_barrier_slot_order_puts_the_obstacle_approached_first():
    # h (75), braking u_m = 10: behind, sqrt(2 10 15) + 3 = 20.3; ahead, sqrt(2 10 25) - 3 = 19.4
    np.testing.assert_allclose(_slots_seen("distance"), [[-20, 0, 0], [30, 0, 0]], atol=1e-4)
    np.testing.assert_allclose(_slots_seen("barrier"), [[30, 0, 0], [-20, 0, 0]], atol=1e-4)
    # inside D_s comes before everything, the deepest first
    from auv_marl.observations import _barrier_keys

    z = np.zeros(10)
    features = np.zeros((3, 11))
    features[:, 0] = [4.0, 2.0, 30.0]  # centres on the x axis
    features[:, 9] = [5.0, 5.0, 5.0]  # D_s: the first two are entered, the second deeper
    keys = np.empty(3)
    _barrier_keys(z, features, np.abs(features[:, 0]), 60.0, 10.0, keys)
    assert keys[1] < keys[0] < keys[2]
    with pytest.raises(ConfigError, match=r"ObstacleConfig.slot_order = 'nearest' is invalid"):
        ObstacleConfig(slot_order="nearest")


def test_a_sparse_random_field_resets_every_time_and_an_empty_one_is_refused_when_built(
    monkeypatch,
):
    """About 1.1 % of this field's draws lie far enough from the start: 100 draws (the
    old limit) missed a third of the time, ending a training run at its first such
    reset; a reset now draws up to PLACEMENT_ATTEMPTS (10,000), and the env is built."""
    import pytest

    from auv_marl.config import ConfigError, EnvConfig, ObstacleConfig
    from auv_marl.obstacles import PLACEMENT_ATTEMPTS, admissible_share, reset_failure

    sparse = RandomObstacleFieldConfig(count=1, time_range=(0.0, 10.0), start_clearance=40.0)
    traj = Trajectory(TrajectoryConfig())
    for seed in range(40):
        (spec,) = random_obstacles(sparse, traj, np.random.default_rng(seed))
        start = traj.translational(np.zeros(1))[0][0]
        assert np.linalg.norm(np.array(spec.centre) - start) >= spec.safety_distance + 40.0
    auv_marl.MultiAUVEnv(EnvConfig(obstacles=ObstacleConfig(random_field=sparse))).reset(seed=0)
    from auv_marl import obstacles

    monkeypatch.setattr(obstacles, "PLACEMENT_ATTEMPTS", 100)  # the old limit
    failed = 0
    for seed in range(40):
        try:
            random_obstacles(sparse, traj, np.random.default_rng(seed))
        except ConfigError:
            failed += 1
    assert failed >= 5  # a third of the resets gave up; none does with 10,000 draws
    monkeypatch.undo()
    assert obstacles.PLACEMENT_ATTEMPTS == PLACEMENT_ATTEMPTS == 10_000
    empty = RandomObstacleFieldConfig(count=1, time_range=(0.0, 1.0), start_clearance=200.0)
    with pytest.raises(ConfigError, match=r"start_clearance = 200\.0 .* 0\.0%"):
        auv_marl.MultiAUVEnv(EnvConfig(obstacles=ObstacleConfig(random_field=empty)))
    # the rule: a lower bound of the share, and the chance that a reset gives up
    assert admissible_share(0, 400) == 0.0 and 0.02 < admissible_share(20, 400) < 0.05
    assert reset_failure(0.0) == 1.0 and reset_failure(1.0) == 0.0
    assert reset_failure(0.01, placements=10) < 1e-40
