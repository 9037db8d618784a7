"""Every bad config value is rejected where it is built, naming the field, value and range."""

import dataclasses

import numpy as np
import pytest

from auv_marl.config import (
    CBFConfig,
    CommsConfig,
    ConfigError,
    DynamicsConfig,
    EnvConfig,
    InitialStateConfig,
    ObstacleConfig,
    ObstacleSpec,
    RandomObstacleFieldConfig,
    RewardConfig,
    TopologyConfig,
    TrajectoryConfig,
)

BAD = [
    (DynamicsConfig, {"dt": 0.0}, "DynamicsConfig.dt"),
    (DynamicsConfig, {"dt": -0.01}, "DynamicsConfig.dt"),
    (DynamicsConfig, {"delay": 0.0}, "DynamicsConfig.delay"),
    (DynamicsConfig, {"delay": -0.03}, "DynamicsConfig.delay"),
    (DynamicsConfig, {"delay": 0.025}, "whole multiple"),
    (DynamicsConfig, {"v_max": 0.0}, "DynamicsConfig.v_max"),
    (DynamicsConfig, {"u_max": -1.0}, "DynamicsConfig.u_max"),
    (DynamicsConfig, {"u_max": float("nan")}, "DynamicsConfig.u_max"),
    (DynamicsConfig, {"residual": "quadratic"}, "DynamicsConfig.residual"),
    (DynamicsConfig, {"damping": -0.1}, "DynamicsConfig.damping"),
    (TrajectoryConfig, {"kind": "spiral"}, "TrajectoryConfig.kind"),
    (TrajectoryConfig, {"radius": 0.0}, "TrajectoryConfig.radius"),
    (TrajectoryConfig, {"period": -5.0}, "TrajectoryConfig.period"),
    (TrajectoryConfig, {"origin": (0.0, 0.0)}, "TrajectoryConfig.origin"),
    (TopologyConfig, {"preset": "star"}, "TopologyConfig.preset"),
    (TopologyConfig, {"preset": "custom"}, "TopologyConfig.preset"),
    (TopologyConfig, {"adjacency": ((0.0,),)}, "TopologyConfig.adjacency"),
    (CommsConfig, {"mode": "radio"}, "CommsConfig.mode"),
    (CommsConfig, {"near_obstacle_braking": "no"}, "CommsConfig.near_obstacle_braking"),
    (CommsConfig, {"force_window_start": 1}, "CommsConfig.force_window_start"),
    (CommsConfig, {"window": 1.2, "period": 1.0}, "CommsConfig.window"),
    (CommsConfig, {"period": 0.0}, "CommsConfig.period"),
    (CommsConfig, {"beta2": -1.0}, "CommsConfig.beta2"),
    (CommsConfig, {"sigma": -0.1}, "CommsConfig.sigma"),
    (CommsConfig, {"threshold_divisor": 0.0}, "CommsConfig.threshold_divisor"),
    (CommsConfig, {"periodic_interval": 0}, "CommsConfig.periodic_interval"),
    (CommsConfig, {"near_obstacle_radius": -1.0}, "CommsConfig.near_obstacle_radius"),
    (ObstacleSpec, {"centre": (1.0, 2.0)}, "ObstacleSpec.centre"),
    (ObstacleSpec, {"centre": (0.0, 0.0, 0.0), "safety_distance": 0.0}, "ObstacleSpec.safety"),
    (ObstacleSpec, {"centre": (0.0, 0.0, 0.0), "period": 0.0}, "ObstacleSpec.period"),
    (RandomObstacleFieldConfig, {"count": 0}, "RandomObstacleFieldConfig.count"),
    (RandomObstacleFieldConfig, {"time_range": (5.0, 1.0)}, "time_range"),
    (RandomObstacleFieldConfig, {"safety_distance_range": (0.0, 1.0)}, "safety_distance_range"),
    (ObstacleConfig, {"sensing_range": 0.0}, "ObstacleConfig.sensing_range"),
    (ObstacleConfig, {"max_observed": -1}, "ObstacleConfig.max_observed"),
    (RewardConfig, {"tracking": -1.0}, "RewardConfig.tracking"),
    (RewardConfig, {"margin": 0.0}, "RewardConfig.margin"),
    (InitialStateConfig, {"low": (0.0,) * 9}, "InitialStateConfig.low"),
    (InitialStateConfig, {"low": (1.0,) * 10, "high": (0.0,) * 10}, "InitialStateConfig.low"),
    (EnvConfig, {"n_agents": 0}, "EnvConfig.n_agents"),
    (EnvConfig, {"terminate_on_collision": "yes"}, "EnvConfig.terminate_on_collision"),
    (InitialStateConfig, {"relative_to_leader": None}, "InitialStateConfig.relative_to_leader"),
    (CBFConfig, {"closed_form": "off"}, "CBFConfig.closed_form"),
    (EnvConfig, {"max_time": 0.0}, "EnvConfig.max_time"),
    (EnvConfig, {"max_time": 1.005}, "EnvConfig.max_time"),
    (EnvConfig, {"decision_interval": 0}, "EnvConfig.decision_interval"),
    (EnvConfig, {"comms": CommsConfig(window=0.03)}, "tau"),
    (EnvConfig, {"comms": CommsConfig(window=0.805)}, "CommsConfig.window"),
    (EnvConfig, {"formation_offsets": ((0.0,) * 5,)}, "EnvConfig.formation_offsets"),
    (EnvConfig, {"agent_collision_distance": -1.0}, "EnvConfig.agent_collision_distance"),
    (EnvConfig, {"position_scale": 0.0}, "EnvConfig.position_scale"),
]


@pytest.mark.parametrize(("cls", "kwargs", "needle"), BAD)
def test_bad_values_name_the_field(cls, kwargs, needle):
    with pytest.raises(ConfigError) as info:
        cls(**kwargs)
    message = str(info.value)
    assert needle in message
    assert "expected" in message


def test_delay_not_smaller_than_window_is_rejected():
    with pytest.raises(ConfigError, match="tau"):
        EnvConfig(dynamics=DynamicsConfig(delay=0.8), comms=CommsConfig(window=0.8))


def test_replace_revalidates():
    with pytest.raises(ConfigError, match=r"EnvConfig\.n_agents"):
        dataclasses.replace(EnvConfig(), n_agents=-3)


def test_defaults_are_the_papers():
    cfg = EnvConfig()
    assert cfg.n_agents == 5
    assert cfg.dynamics.dt == 0.01 and cfg.dynamics.delay == 0.03
    assert cfg.dynamics.delay_steps == 3
    assert cfg.dynamics.u_max == 10.0 and cfg.dynamics.v_max == 20.0
    assert cfg.comms.window == 0.8 and cfg.comms.period == 1.0
    assert (cfg.comms.beta1, cfg.comms.beta2, cfg.comms.sigma) == (1e-6, 400.0, 0.1)


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        EnvConfig().n_agents = 3  # type: ignore[misc]


def test_custom_topology_shape_is_checked():
    topo = TopologyConfig(preset="custom", adjacency=((0.0, 1.0), (1.0, 0.0)), pinning=(1.0, 0.0))
    with pytest.raises(ConfigError, match=r"TopologyConfig\.adjacency"):
        EnvConfig(n_agents=3, topology=topo)


# The adversarial pass's findings, one each: an unclear error (AttributeError, TypeError,
# OverflowError, ZeroDivisionError, numpy's "Maximum allowed size exceeded"), a value that
# put inf into the env, or one that stalled construction. Each is the config's own error now.
REFUSED = [
    (lambda: EnvConfig(dynamics="abc"), "EnvConfig.dynamics"),
    (lambda: EnvConfig(comms=CBFConfig()), "EnvConfig.comms"),
    (lambda: EnvConfig(obstacles=None), "EnvConfig.obstacles"),
    (lambda: ObstacleConfig(random_field=5), "ObstacleConfig.random_field"),
    (lambda: ObstacleConfig(obstacles=(5,)), r"ObstacleConfig.obstacles\[0\]"),
    (lambda: ObstacleConfig(obstacles="abc"), "ObstacleConfig.obstacles"),
    (lambda: TrajectoryConfig(origin=5.0), "TrajectoryConfig.origin"),
    (lambda: ObstacleSpec(centre=None), "ObstacleSpec.centre"),
    (lambda: InitialStateConfig(low=5.0), "InitialStateConfig.low"),
    (lambda: EnvConfig(formation_offsets=5.0), "EnvConfig.formation_offsets"),
    (lambda: DynamicsConfig(u_max=1e300), "DynamicsConfig.u_max"),
    (lambda: DynamicsConfig(u_max=1e-300), "DynamicsConfig.u_max"),
    (lambda: DynamicsConfig(dt=1e-300), "DynamicsConfig.dt"),
    (lambda: DynamicsConfig(delay=1e-300), "DynamicsConfig.delay"),
    (lambda: EnvConfig(max_time=1e300), "EnvConfig.max_time"),
    (lambda: EnvConfig(max_time=1e-12), "EnvConfig.max_time"),
    (lambda: CommsConfig(period=1e-300), "CommsConfig.window"),
    (lambda: CommsConfig(period=1e300), "CommsConfig.period"),
    (lambda: ObstacleSpec(centre=(0.0, 0.0, 0.0), period=1e-300), "ObstacleSpec.period"),
    (lambda: RandomObstacleFieldConfig(lateral_spread="abc"), "lateral_spread"),
    (lambda: RandomObstacleFieldConfig(time_range=5.0), "time_range"),
    (lambda: RandomObstacleFieldConfig(count=10**7), "RandomObstacleFieldConfig.count"),
    (lambda: ObstacleConfig(max_observed=10**7), "ObstacleConfig.max_observed"),
    (lambda: EnvConfig(n_agents=10**7), "EnvConfig.n_agents"),
    (lambda: CommsConfig(periodic_interval=2**70), "CommsConfig.periodic_interval"),
    (lambda: RewardConfig(margin=2**70), "RewardConfig.margin"),
    (lambda: EnvConfig(position_scale=1e-300), "EnvConfig.position_scale"),
    (lambda: EnvConfig(velocity_scale=2**70), "EnvConfig.velocity_scale"),
    (lambda: TrajectoryConfig(radius=1e300), "TrajectoryConfig.radius"),
    (lambda: TrajectoryConfig(depth_offset=1e300), "TrajectoryConfig.depth_offset"),
    (lambda: TrajectoryConfig(period=1e-3), "TrajectoryConfig.period"),  # a 2e6 m/s leader
    (lambda: ObstacleSpec(centre=(1e300, 0.0, 0.0)), "ObstacleSpec.centre"),
    (lambda: ObstacleSpec(centre=(0.0, 0.0, 0.0), safety_distance=1e300), "safety_distance"),
    (lambda: CommsConfig(beta2=1e300), "CommsConfig.beta2"),
    (lambda: CommsConfig(threshold_divisor=1e-300), "CommsConfig.threshold_divisor"),
    (lambda: EnvConfig(formation_offsets=((1e300,) * 5,) * 5), r"formation_offsets\[0\]"),
    (lambda: CBFConfig(alpha=True), "CBFConfig.alpha"),
    (lambda: CBFConfig(solver=["auto"]), "CBFConfig.solver"),
    (lambda: DynamicsConfig(residual=np.array(["zero"])), "DynamicsConfig.residual"),
    # and what an outside review found after them
    (lambda: TrajectoryConfig(origin=np.array(1.0)), "TrajectoryConfig.origin"),  # 0-d
    (lambda: TrajectoryConfig(origin=bytearray(b"abc")), "TrajectoryConfig.origin"),
    (lambda: DynamicsConfig(dt=1e-6, delay=1e3), "DynamicsConfig.delay"),  # a 373 GiB line
    (
        lambda: ObstacleSpec(centre=(0.0, 0.0, 0.0), amplitude=(1e6, 0.0, 0.0), period=1e-3),
        "ObstacleSpec.period",
    ),
    (lambda: InitialStateConfig(high=(325.0, 5.0, 0.0, 1.0, 3.0, 1e6, 5.0, 0.0, 0.2, 0.2)), "high"),
    (lambda: CommsConfig(period=0.5), r"CommsConfig\.window.*CommsConfig\.period"),
    # and what the fuzz test found after them: a 4 pi m/s leader whose rates overflow
    (lambda: TrajectoryConfig(radius=1e-300, period=1e-300), "TrajectoryConfig.period"),
    (lambda: TrajectoryConfig(radius=1e5, period=10.0), "TrajectoryConfig.period"),  # 1.3e5 m/s
    (lambda: TrajectoryConfig(radius=10.0, period=0.01), r"period.*acceleration"),  # 1.6e7
]


@pytest.mark.parametrize("index", range(len(REFUSED)))
def test_each_found_bad_value_is_the_configs_own_error(index):
    build, needle = REFUSED[index]
    with pytest.raises(ConfigError, match=needle) as info:
        build()
    assert "expected" in str(info.value)


def test_numpy_scalars_and_arrays_are_taken_as_numbers_and_normalised():
    config = EnvConfig(
        n_agents=np.int64(3),
        max_time=np.float32(10),
        dynamics=DynamicsConfig(u_max=np.float64(8.0)),
        trajectory=TrajectoryConfig(origin=np.array([1.0, 2.0, 3.0])),
        comms=CommsConfig(periodic_interval=np.int32(5), force_window_start=np.bool_(True)),
    )
    assert config == EnvConfig(
        n_agents=3,
        max_time=10.0,
        dynamics=DynamicsConfig(u_max=8.0),
        trajectory=TrajectoryConfig(origin=(1.0, 2.0, 3.0)),
        comms=CommsConfig(periodic_interval=5),
    )
    assert type(config.n_agents) is int and type(config.max_time) is float
    assert type(config.trajectory.origin) is tuple and type(config.comms.force_window_start) is bool
    hash(config)  # still hashable: no arrays kept
    assert repr(RandomObstacleFieldConfig(max_speed=-0.0).max_speed) == "0.0"
    assert repr(TrajectoryConfig(origin=(-0.0, 0.0, 1.0)).origin) == "(0.0, 0.0, 1.0)"
    # a float32 is what its user wrote: the paper's step, not 0.009999999776...
    assert DynamicsConfig(dt=np.float32(0.01)) == DynamicsConfig(dt=0.01)


def test_memory_and_construction_time_do_not_grow_with_the_episode_or_the_period():
    import tracemalloc

    from auv_marl.simulation import TABLE_STEPS, Simulation

    tracemalloc.start()
    long = Simulation(EnvConfig(max_time=1e6, comms=CommsConfig(period=1e5, window=0.8)))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 64 * 2**20  # 1e8 steps; the tables alone were 1.3 GB per 1e7 steps
    assert len(long._leader_table) == TABLE_STEPS + 1


def test_an_episode_beyond_the_tables_is_the_same_as_one_within_them(monkeypatch):
    """Past TABLE_STEPS the tables are filled anew from the batch's earliest step, or,
    for envs further apart than the tables hold, the instants are computed per step; both
    give what one table over the whole episode gives, bit for bit (three envs, the
    second reset partway so that their steps differ)."""
    from auv_marl import simulation

    config = EnvConfig(max_time=1.2)
    runs = []
    for table_steps in (16, 80, 1000):  # refills and per-step instants; refills; one table
        monkeypatch.setattr(simulation, "TABLE_STEPS", table_steps)
        sim = simulation.Simulation(config, num_envs=3)
        rngs = [np.random.default_rng(seed) for seed in range(3)]
        sim.reset(rngs)
        record = []
        for step in range(config.steps_per_episode - 1):
            if step == 30:
                sim.reset(rngs, env_mask=np.array([False, True, False]))
            sim.step(np.full((3, 5, 5), 0.5))
            record.append((sim.z.copy(), sim.leader_z.copy(), sim.trigger_counts.copy()))
        runs.append(record)
    for other in runs[:2]:
        for a, b in zip(other, runs[2], strict=True):
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)


def test_a_config_that_can_never_reset_is_refused_when_the_env_is_built():
    import auv_marl
    from auv_marl import scenarios

    with pytest.raises(ConfigError, match=r"EnvConfig\.agent_collision_distance = 2\.0.*0\.0%"):
        auv_marl.MultiAUVEnv(scenarios.make("dense_swarm", agent_collision_distance=2.0))
    crowded = RandomObstacleFieldConfig(time_range=(0.0, 1.0), start_clearance=500.0)
    with pytest.raises(ConfigError, match=r"RandomObstacleFieldConfig\.start_clearance"):
        auv_marl.MultiAUVEnv(EnvConfig(obstacles=ObstacleConfig(random_field=crowded)))
    # wide enough ranges are taken, and reset
    wide = InitialStateConfig(
        low=(300.0, -20.0, -20.0) + (0.0,) * 7, high=(340.0, 20.0, 20.0) + (0.0,) * 7
    )
    env = auv_marl.MultiAUVEnv(
        scenarios.make("dense_swarm", agent_collision_distance=2.0, initial_state=wide)
    )
    env.reset(seed=0)


@pytest.mark.parametrize(
    "trajectory, times, field",
    [
        ({"depth_offset": 1e6}, (10.0, 55.0), r"TrajectoryConfig\.depth_offset = 1000000\.0"),
        ({"origin": (999_700.0, 0.0, 0.0)}, (10.0, 55.0), r"TrajectoryConfig\.origin = \(9997"),
        ({"kind": "transect", "speed": 1e4}, (10.0, 150.0), r"TrajectoryConfig\.speed = 1000"),
    ],
)
def test_a_path_that_takes_a_random_field_beyond_a_centre_s_range_is_refused_when_built(
    trajectory, times, field
):
    """Obstacles drawn around the leader's path must be valid obstacles: a path beyond the
    range of a centre is refused when the env is built, naming the trajectory's field (it
    used to be refused at the first reset, naming the obstacle's derived centre)."""
    import auv_marl
    from auv_marl import scenarios

    base = scenarios.make("random_field")
    field_config = dataclasses.replace(base.obstacles.random_field, time_range=times)
    config = dataclasses.replace(
        base,
        trajectory=dataclasses.replace(base.trajectory, **trajectory),
        obstacles=dataclasses.replace(base.obstacles, random_field=field_config),
    )
    with pytest.raises(ConfigError, match=field + r".* is invalid with a random obstacle field"):
        auv_marl.MultiAUVEnv(config)
    near = dataclasses.replace(base.trajectory, depth_offset=9e5)  # in range: taken
    auv_marl.MultiAUVEnv(dataclasses.replace(base, trajectory=near)).reset(seed=0)


def test_a_random_field_spread_beyond_a_centre_s_range_names_the_spread():
    import auv_marl
    from auv_marl import scenarios

    base = scenarios.make("random_field")
    field = dataclasses.replace(base.obstacles.random_field, lateral_spread=2e5)
    config = dataclasses.replace(
        base, obstacles=dataclasses.replace(base.obstacles, random_field=field)
    )
    with pytest.raises(ConfigError, match=r"lateral_spread = 200000\.0 is invalid.*at most 124"):
        auv_marl.MultiAUVEnv(config)


@pytest.mark.parametrize("name", ["paper", "obstacles_rl", "paper_full_dynamics", "currents"])
def test_a_config_s_repr_gives_the_config_back(name):
    from auv_marl import scenarios
    from auv_marl.config import config_from_repr

    config = scenarios.make(name)
    assert config_from_repr(repr(config)) == config
    older = repr(config).replace(", threshold_floor=0.0", "")  # a field added since: defaulted
    assert config_from_repr(older) == config
    with pytest.raises(ConfigError, match=r"EnvConfig\.n_agents = 0 is invalid"):
        config_from_repr(
            repr(dataclasses.replace(config, n_agents=5)).replace("n_agents=5", "n_agents=0")
        )
    for text in (
        "__import__('os').system('true')",
        "EnvConfig(*x)",
        "print(1)",
        "EnvConfig(x=1)",
        "EnvConfig(n_agents=2, n_agents=3)",
    ):
        with pytest.raises(ConfigError):
            config_from_repr(text)
