"""The structured actor's CBF layer (auv_marl.baselines.networks.BarrierLayer): its rows are the
filter's (77), read from the observation; its projection by hand; it turns with the
heading frame; a model saves and reloads it; bad settings are clear errors."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import auv_marl
from auv_marl.barrier import barrier_row
from auv_marl.baselines.networks import (
    BarrierLayer,
    StructuredPolicy,
    barrier_settings,
    check_barrier,
)
from auv_marl.observations import HeadingFrame
from auv_marl.policies import ExpertPolicy
from auv_marl.training.imitate import ImitationOptions, _mean_action, new_model


def _env_and_layer(scenario: str = "obstacles_rl") -> tuple:
    config = auv_marl.scenarios.make(scenario)
    env = auv_marl.parallel_env(config=config)
    return env, config, BarrierLayer(barrier_settings(env.observation_layout, config))


def _one_obstacle(layout, centre_minus_own, velocity_minus_own, safety, slot=0, mask=1.0):
    """An observation (1, size) whose only content is one obstacle slot (SI in, scaled)."""
    obs = np.zeros(layout.size, dtype=np.float32)
    obstacles = layout["obstacles"]
    width = obstacles.shape[1]
    values = np.r_[centre_minus_own, velocity_minus_own, 0.0, 0.0, 0.0, safety, 0.0]
    start = obstacles.start + slot * width
    obs[start : start + width] = values / obstacles.scale
    obs[layout["obstacle_mask"].start + slot] = mask
    return torch.as_tensor(obs[None])


@pytest.mark.parametrize("scenario", ["obstacles_rl", "moving_obstacles"])
def test_the_layer_s_rows_are_the_filter_s_rows_77(scenario):
    """On an expert episode (the first 3000 decisions), every usable row the layer reads
    from an observation is barrier_row's (77) (no sampled-data term) for the decoded
    values: static obstacles, and drifting and oscillating ones (their velocity,
    acceleration and acceleration bound enter the row)."""
    env, config, layer = _env_and_layer(scenario)
    layout, u_max = env.observation_layout, config.dynamics.u_max
    expert = ExpertPolicy(env)
    agents = env.possible_agents
    obs, _ = env.reset(seed=3)
    compared, worst, moving = 0, 0.0, 0
    for _ in range(3000):
        stacked = np.stack([obs[a] for a in agents])
        normal, lower = layer.rows(torch.as_tensor(stacked))
        decoded = layout.decode(stacked)
        for i in range(len(agents)):
            for k in range(layer.slots):
                if decoded["obstacle_mask"][i, k] < 0.5:
                    continue
                slot = decoded["obstacles"][i, k]
                drift = decoded["own_drift"][i, :3] - slot[6:9]
                g, _, _, _, _, inside, *n = barrier_row(
                    *-slot[0:3], *-slot[3:6], *drift, slot[9], u_max + slot[10], 0.0, 1.0,
                    config.cbf.alpha, u_max, True, 1.0, (0.0, 0.0, 0.0, 0.0, 0.0),
                )  # fmt: skip
                if inside:
                    assert float(lower[i, k]) < -1e5  # left out
                    continue
                scale = max(1.0, abs(g) / u_max)
                worst = max(worst, abs(-g / u_max - float(lower[i, k])) / scale)
                np.testing.assert_allclose(normal[i, k].numpy(), n, atol=1e-5)
                compared += 1
                moving += bool(np.any(slot[6:9] != 0) and slot[10] > 0)
        obs, *_ = env.step(dict(zip(agents, expert.act(stacked), strict=True)))
        if not env.agents:
            break
    assert compared > 1000
    assert worst < 1e-5
    assert (moving > 50) == (scenario == "moving_obstacles")


def test_the_projection_by_hand():
    """An AUV 10.5 m from an obstacle's centre (D_s 10 m) closing at 2 m/s along x, u_m 10,
    alpha 0.1: a = 10, sqrt(2 a 0.5) = sqrt 10, h = sqrt 10 - 2, and (77) reads
    u_x <= alpha h^3 - a 2 / sqrt 10 (m/s^2). An action beyond it is moved onto it along
    the normal (y untouched); one within it, a padding slot and a slot inside D_s are
    left alone."""
    env, config, layer = _env_and_layer()
    assert (config.dynamics.u_max, config.cbf.alpha) == (10.0, 0.1)
    layout = env.observation_layout
    obs = _one_obstacle(layout, (10.5, 0.0, 0.0), (-2.0, 0.0, 0.0), 10.0)
    h = math.sqrt(10.0) - 2.0
    bound = (0.1 * h**3 - 10.0 * 2.0 / math.sqrt(10.0)) / 10.0  # about -0.617 u_m
    pushing = torch.tensor([[0.5, 0.3, -0.2]])
    torch.testing.assert_close(layer(obs, pushing), torch.tensor([[bound, 0.3, -0.2]]))
    braking = torch.tensor([[-0.8, 0.3, 0.0]])
    torch.testing.assert_close(layer(obs, braking), braking)
    padding = _one_obstacle(layout, (10.5, 0.0, 0.0), (-2.0, 0.0, 0.0), 10.0, mask=0.0)
    torch.testing.assert_close(layer(padding, pushing), pushing)
    inside = _one_obstacle(layout, (9.0, 0.0, 0.0), (-2.0, 0.0, 0.0), 10.0)
    torch.testing.assert_close(layer(inside, pushing), pushing)
    # differentiable: on an active row the Jacobian is the projector I - n n^T
    jacobian = torch.autograd.functional.jacobian(lambda u: layer(obs, u)[0], pushing)[:, 0]
    torch.testing.assert_close(jacobian, torch.diag(torch.tensor([0.0, 1.0, 1.0])))
    jacobian = torch.autograd.functional.jacobian(lambda u: layer(obs, u)[0], braking)[:, 0]
    torch.testing.assert_close(jacobian, torch.eye(3))


def test_the_layer_turns_with_the_heading_frame():
    """Rows and projection are rotation equivariant: the layer on the heading frame's
    observation, of the frame's action, is the world's answer turned into the frame."""
    env, _, layer = _env_and_layer()
    expert = ExpertPolicy(env)
    agents = env.possible_agents
    obs, _ = env.reset(seed=5)
    frame = HeadingFrame(env.observation_layout)
    generator = torch.Generator().manual_seed(1)
    checked = 0
    for _ in range(400):
        stacked = np.stack([obs[a] for a in agents])
        if stacked[:, env.observation_layout["obstacle_mask"].slice].any():
            world_action = torch.randn(len(agents), 3, generator=generator)
            world = layer(torch.as_tensor(stacked), world_action).numpy()
            yaw = frame.yaw(stacked)
            frame_action = torch.as_tensor(HeadingFrame.rotate(world_action.numpy(), -yaw))
            seen = torch.as_tensor(frame.observe(stacked))
            turned = HeadingFrame.rotate(layer(seen, frame_action.float()).numpy(), yaw)
            np.testing.assert_allclose(turned, world, atol=1e-4)
            checked += 1
        obs, *_ = env.step(dict(zip(agents, expert.act(stacked), strict=True)))
        if not env.agents:
            break
    assert checked > 50


def test_a_model_with_the_layer_saves_and_reloads(tmp_path):
    """--barrier-layer builds the structured actor with the layer (the env's settings);
    its mean is the layer's projection of the network's; a saved model keeps it."""
    options = ImitationOptions(
        scenario="obstacles_rl", comm_mode="learned", net=(8, 8), barrier_layer=True
    )
    model = new_model(options)
    policy = model.policy
    assert isinstance(policy, StructuredPolicy) and policy.barrier is not None
    assert policy.barrier.settings == barrier_settings(options.layout, options.env_config)
    env, *_ = _env_and_layer()
    obs, _ = env.reset(seed=0)
    stacked = torch.as_tensor(np.stack([obs[a] for a in env.possible_agents]))
    near = _one_obstacle(env.observation_layout, (10.5, 0.0, 0.0), (-2.0, 0.0, 0.0), 10.0)
    batch = torch.cat([stacked, near])
    with torch.no_grad():
        mean = _mean_action(model, batch)
        latent = policy.mlp_extractor.forward_actor(batch)
        raw = policy.action_net(latent)
    torch.testing.assert_close(mean[:, :3], policy.barrier(batch, raw[:, :3]))
    torch.testing.assert_close(mean[:, 3:], raw[:, 3:])
    h = math.sqrt(10.0) - 2.0
    bound = (0.1 * h**3 - 10.0 * 2.0 / math.sqrt(10.0)) / 10.0
    assert float(mean[-1, 0]) <= bound + 1e-5  # the near obstacle's row holds
    if float(raw[-1, 0]) > bound:  # and the network's own action was moved onto it
        assert float(mean[-1, 0]) == pytest.approx(bound, abs=1e-5)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.barrier is not None
    with torch.no_grad():
        torch.testing.assert_close(_mean_action(loaded, batch), mean)
    assert new_model(dataclasses.replace(options, barrier_layer=False)).policy.barrier is None
    # the default: on for the structured actor, off (and no such attribute) for SB3's MLP
    assert dataclasses.replace(options, barrier_layer=None).uses_barrier_layer
    plain = dataclasses.replace(options, barrier_layer=None, policy="mlp")
    assert not plain.uses_barrier_layer
    assert not hasattr(new_model(plain).policy, "barrier")


@pytest.mark.parametrize(
    ("change", "needle"),
    [({"u_max": 0.0}, "u_max"), ({"alpha": True}, "alpha"), ({"gain": 1.0}, "unknown"),
     ({"position_scale": float("nan")}, "position_scale"),
     ({"velocity_scale": float("inf")}, "finite number > 0"),
     ({"slots": 2.7}, "'slots'.*integer >= 0"), ({"mask_start": -1}, "mask_start"),
     ({"drift_start": True}, "drift_start")],
)  # fmt: skip
def test_bad_layer_settings_are_clear_errors(change, needle):
    env, config, _ = _env_and_layer()
    settings = {**barrier_settings(env.observation_layout, config), **change}
    with pytest.raises(ValueError, match=needle):
        BarrierLayer(settings)
    with pytest.raises(ValueError, match="missing"):
        BarrierLayer({"slots": 3})


def test_the_layer_option_is_the_structured_actor_s():
    with pytest.raises(ValueError, match="--barrier-layer"):
        ImitationOptions(scenario="obstacles_rl", policy="mlp", barrier_layer=True)
    with pytest.raises(ValueError, match="--barrier-layer 1"):
        ImitationOptions(scenario="obstacles_rl", barrier_layer=1)


def test_any_finite_observation_gives_a_finite_action():
    """Random observations (negative D_s and braking, masks of any value: what no env
    gives, but a policy must answer) and huge values give finite projections."""
    env, _, layer = _env_and_layer()
    generator = torch.Generator().manual_seed(0)
    obs = torch.randn(512, env.observation_layout.size, generator=generator)
    obs[:256] *= 1e3
    out = layer(obs, torch.randn(512, 3, generator=generator))
    assert torch.isfinite(out).all()


def test_a_policy_with_the_layer_checks_what_it_reads():
    """The layer's slots must lie within the observation, SB3's gSDE is refused at
    construction, and a model's layer is checked against the env it acts in
    (check_barrier: another u_m is an error naming it)."""
    options = ImitationOptions(scenario="obstacles_rl", net=(8, 8))
    env, config, _ = _env_and_layer()
    settings = barrier_settings(env.observation_layout, config)
    model = new_model(options)
    kwargs = {"net_arch": [8, 8]}
    space, actions = model.observation_space, model.action_space
    with pytest.raises(ValueError, match=r"'obstacle_start'.*reads up to entry"):
        StructuredPolicy(space, actions, lambda _: 1e-3, **kwargs,
                         barrier={**settings, "obstacle_start": space.shape[0] - 5})  # fmt: skip
    with pytest.raises(ValueError, match="use_sde=False, got use_sde=True"):
        StructuredPolicy(space, actions, lambda _: 1e-3, use_sde=True, barrier=settings, **kwargs)
    check_barrier(model.policy, env.observation_layout, config)  # its own env: fine
    faster = dataclasses.replace(config, dynamics=dataclasses.replace(config.dynamics, u_max=20.0))
    with pytest.raises(ValueError, match=r"u_max = 10\.0, but this env has 20\.0"):
        check_barrier(model.policy, env.observation_layout, faster)
