"""Every bad config value is rejected where it is built, naming the field, value and range."""

import dataclasses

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
