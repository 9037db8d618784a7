"""Observations v2 to v4 by hand: broadcast ages, the trigger's decay instead of a clock,
the shield's correction, the heading frame, the predictive expert's extrapolation, v3's
prediction slots (with which every expert's consensus is linear in the observation) and
v4's trigger threshold (with which every expert's trigger (28) is a ratio of quadratic
forms of it)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import auv_marl
from auv_marl.config import CommsConfig, ObstacleConfig, ObstacleSpec, TrajectoryConfig
from auv_marl.observations import OBSERVATION_VERSION, HeadingFrame
from auv_marl.policies import ExpertPolicy
from auv_marl.policies.nominal import extrapolate_rows, extrapolation_offsets
from auv_marl.wrappers import CBFShield

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def _silent_env(**overrides):
    """consensus_rl in learned mode (decisions of 10 physics steps of 0.01 s)."""
    config = auv_marl.scenarios.make("consensus_rl", comms=CommsConfig(mode="learned"), **overrides)
    return auv_marl.parallel_env(config=config)


def _silent_step(env, obs):
    """Every agent holds still and asks for no broadcast."""
    action = np.zeros(6, dtype=np.float32)
    action[5] = -1.0
    return env.step({a: action for a in env.agents})[0]


def test_the_layout_is_version_4_without_the_episode_clock():
    env = _silent_env()
    layout = env.observation_layout
    assert OBSERVATION_VERSION == 4
    assert layout["window"].shape == (3,)
    names = list(layout.slots)
    for name in ("neighbour_age", "trigger_decay", "shield_correction"):
        assert name in names
    degree = layout["neighbour_relative"].shape[0]
    assert names[-5:] == [
        "own_prediction_error",
        "neighbour_prediction",
        "leader_prediction",
        "consensus_own_error",
        "trigger_threshold",
    ]
    assert layout["trigger_threshold"].shape == (1,)
    assert layout["neighbour_prediction"].shape == (degree, 10)
    assert layout["leader_prediction"].shape == layout["consensus_own_error"].shape == (10,)
    assert env.config.obstacles.slot_order == "barrier"  # v2's default order


def test_broadcast_ages_and_trigger_decay_by_hand():
    env = _silent_env()
    obs, _ = env.reset(seed=3)
    layout = env.observation_layout
    decoded = {a: layout.decode(o) for a, o in obs.items()}
    for values in decoded.values():
        np.testing.assert_allclose(values["neighbour_age"], 0.0)  # everyone sampled at t = 0
        np.testing.assert_allclose(values["trigger_decay"], [1.0])
    for _ in range(3):  # 0.3 s inside the first window, no request: only the t = 0 samples
        obs = _silent_step(env, obs)
    mask = env.observation_layout["neighbour_mask"]
    for o in obs.values():
        values = layout.decode(o)
        real = o[mask.slice] > 0
        assert real.any()
        np.testing.assert_allclose(values["neighbour_age"][real], 0.3, atol=1e-6)  # seconds
        np.testing.assert_allclose(values["neighbour_age"][~real], 0.0)
        np.testing.assert_allclose(values["window"][2], 0.3, atol=1e-6)  # own age
        np.testing.assert_allclose(values["trigger_decay"], [math.exp(-0.1 * 0.3)], rtol=1e-6)


def test_the_observation_does_not_depend_on_the_episode_length():
    short, long = _silent_env(max_time=10.0), _silent_env(max_time=40.0)
    a, _ = short.reset(seed=5)
    b, _ = long.reset(seed=5)
    for _ in range(4):
        a, b = _silent_step(short, a), _silent_step(long, b)
    for agent in a:
        np.testing.assert_array_equal(a[agent], b[agent])


def _blocked_env(shield: bool):
    """consensus_rl with one obstacle (D_s = 5 m) at the origin."""
    blocker = ObstacleSpec(centre=(0.0, 0.0, 0.0), safety_distance=5.0)
    config = auv_marl.scenarios.make("consensus_rl", obstacles=ObstacleConfig(obstacles=(blocker,)))
    env = auv_marl.parallel_env(config=config)
    return CBFShield(env) if shield else env


def test_the_shield_correction_is_observed():
    for shielded in (False, True):
        env = _blocked_env(shielded)
        base = env.unwrapped
        obs, _ = env.reset(seed=0)
        sim = base.simulation
        state = np.concatenate([sim.x[0], sim.v[0]], axis=1)
        state[0, :3] = (7.0, 0.0, 0.0)  # 2 m outside D_s, heading at the centre at 3 m/s
        state[0, 5:8] = (-3.0, 0.0, 0.0)
        obs, _ = env.reset(seed=0, options={"initial_state": state})
        action = np.zeros(5, dtype=np.float32)
        action[0] = -1.0  # full thrust at the obstacle
        obs = env.step({a: action for a in env.agents})[0]
        seen = base.observation_layout.decode(obs["auv_1"])["shield_correction"]
        if not shielded:
            np.testing.assert_array_equal(seen, 0.0)
            continue
        expected = env.shield.last_correction[0, 0]
        np.testing.assert_allclose(seen, expected, rtol=1e-5, atol=1e-6)
        assert seen[0] > 1.0  # pushed back, away from the obstacle (m/s^2)
        env.reset(seed=1)
        np.testing.assert_array_equal(env.shield.last_correction, 0.0)


def _rotate_pairs(frame: HeadingFrame, obs: np.ndarray, angle: float) -> np.ndarray:
    """The same scene turned by ``angle`` about the vertical."""
    out = obs.copy()
    c, s = math.cos(angle), math.sin(angle)
    x, y = obs[..., frame.first], obs[..., frame.second]
    out[..., frame.first] = c * x - s * y
    out[..., frame.second] = s * x + c * y
    out[..., frame.yaw_index] += angle
    return out


def test_the_heading_frame_is_invariant_to_the_scene_s_heading():
    env = auv_marl.parallel_env("obstacles_rl")
    obs, _ = env.reset(seed=2)
    stacked = np.stack(list(obs.values())).astype(float)
    frame = HeadingFrame(env.observation_layout)
    turned = _rotate_pairs(frame, stacked, 1.1)
    np.testing.assert_allclose(frame.observe(turned), frame.observe(stacked), atol=1e-9)
    assert not np.allclose(turned, stacked)
    # by hand: an AUV heading north (psi = pi / 2) moving north sees its velocity ahead (+x)
    row = np.zeros(env.observation_layout.size)
    row[frame.yaw_index] = math.pi / 2
    velocity = env.observation_layout["own_velocity"]
    row[velocity.start + 1] = 1.0
    seen = frame.observe(row)
    np.testing.assert_allclose(seen[velocity.start : velocity.start + 2], [1.0, 0.0], atol=1e-12)
    assert seen[frame.yaw_index] == 0.0
    # ... and a frame action "ahead" is north in the world
    np.testing.assert_allclose(frame.to_world(np.array([0.5, 0, 0, 0, 0]), row)[:2], [0, 0.5],
                               atol=1e-7)  # fmt: skip


def _transect_env(heading: float):
    config = auv_marl.scenarios.make(
        "consensus_rl",
        comms=CommsConfig(mode="learned"),
        trajectory=TrajectoryConfig(kind="transect", heading=heading, climb_rate=0.0),
    )
    return auv_marl.parallel_env(config=config)


def test_a_scene_turned_about_the_vertical_looks_the_same_in_the_heading_frame():
    """Two transects, heading 0 and 1.1 rad, the second team's start the first's turned
    about the leader: the same heading-frame observations, before and after a step."""
    angle = 1.1
    c, s = math.cos(angle), math.sin(angle)
    turn = np.array([[c, -s], [s, c]])
    straight, turned = _transect_env(0.0), _transect_env(angle)
    straight.reset(seed=0)
    turned.reset(seed=0)
    sim, other = straight.simulation, turned.simulation
    state = np.concatenate([sim.x[0], sim.v[0]], axis=1)  # (n, 10)
    rotated = state.copy()
    offset = state[:, :2] - sim.leader_x[0, :2]
    rotated[:, :2] = other.leader_x[0, :2] + offset @ turn.T
    rotated[:, 5:7] = state[:, 5:7] @ turn.T
    rotated[:, 4] += angle  # yaw
    a, _ = straight.reset(seed=0, options={"initial_state": state})
    b, _ = turned.reset(seed=0, options={"initial_state": rotated})
    frame = HeadingFrame(straight.observation_layout)
    for _ in range(2):
        seen_a = frame.observe(np.stack(list(a.values())).astype(float))
        seen_b = frame.observe(np.stack(list(b.values())).astype(float))
        np.testing.assert_allclose(seen_a, seen_b, atol=2e-5)
        action = np.full((len(a), 6), 0.1)  # the same frame action ("ahead and left")
        action[:, 5] = -1.0
        a = straight.step(dict(zip(a, frame.to_world(action, np.stack(list(a.values()))),
                                   strict=True)))[0]  # fmt: skip
        b = turned.step(dict(zip(b, frame.to_world(action, np.stack(list(b.values()))),
                                 strict=True)))[0]  # fmt: skip


def test_frame_actions_round_trip_and_reach_the_box_corners():
    env = auv_marl.parallel_env("obstacles_rl")
    frame = HeadingFrame(env.observation_layout)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(50, env.observation_layout.size))
    world = rng.uniform(-1, 1, size=(50, 6))
    in_frame = frame.to_frame(world, obs)
    assert np.abs(in_frame[:, :2]).max() <= frame.action_bound + 1e-6
    np.testing.assert_allclose(frame.to_world(in_frame, obs), world, atol=1e-6)


def test_extrapolation_by_hand():
    env = _silent_env()
    layout = env.observation_layout
    row = np.zeros(layout.size)
    names = ("velocity", "error", "leader", "pinned", "neighbour", "mask", "age", "own_age", "d")
    o = dict(zip(names, extrapolation_offsets(layout), strict=True))
    row[o["velocity"]] = 2.0  # v_i,x = 2 m/s
    row[o["error"]] = 0.5  # hat x_i - x_i = 0.5 m, sent 0.2 s ago with hat v = v = 2 m/s
    row[o["own_age"]] = 0.2
    row[o["pinned"]] = 1.0
    row[o["leader"]] = 3.0  # hat x_i - delta_i - x_0 = 3 m
    row[o["mask"]] = 1.0
    row[o["neighbour"]] = 4.0  # tx_i - tx_j = 4 m
    row[o["neighbour"] + 5] = 1.0  # hat v_i - hat v_j = 1 m/s: hat v_j = 1 m/s (hat v_i = 2)
    row[o["age"]] = 0.5  # j's broadcast is 0.5 s old
    rows = row[None].copy()
    extrapolate_rows(rows, *extrapolation_offsets(layout))
    out = rows[0]
    # the listeners predict hat x_i + hat v_i a_i = x_i + 0.5 + 0.4: error 0.9 m
    assert out[o["error"]] == pytest.approx(0.9)
    # the own true state against the leader: 3 - 0.5
    assert out[o["leader"]] == pytest.approx(2.5)
    # x_i - (hat x_j + hat v_j a_j) = (4 - 0.5) - 1 * 0.5, velocity v_i - hat v_j = 1 - 0
    assert out[o["neighbour"]] == pytest.approx(3.0)
    assert out[o["neighbour"] + 5] == pytest.approx(1.0)
    # a padding slot (mask 0) and the leader term of an unpinned row are left alone
    second = o["neighbour"] + 10
    unpinned = row.copy()
    unpinned[o["pinned"]] = 0.0
    unpinned[o["mask"] + 1] = 0.0
    unpinned[second : second + 10] = 7.0
    rows = unpinned[None].copy()
    extrapolate_rows(rows, *extrapolation_offsets(layout))
    assert rows[0, o["leader"]] == 3.0
    np.testing.assert_array_equal(rows[0, second : second + 10], 7.0)


def test_the_predictive_expert_broadcasts_less_for_a_shifted_margin():
    counts = {}
    for margin in (-4.0, 0.0):
        env = _silent_env(max_time=6.0)
        expert = ExpertPolicy(env, extrapolate=True, broadcast_margin=margin)
        obs, _ = env.reset(seed=4)
        asked = 0
        while env.agents:
            actions = expert(obs)
            asked += sum(int(a[5] > 0) for a in actions.values())
            obs = env.step(actions)[0]
        counts[margin] = asked
    assert counts[0.0] < counts[-4.0]
    with pytest.raises(ValueError, match="broadcast_margin"):
        ExpertPolicy(_silent_env(), broadcast_margin=math.nan)


def test_own_share_moves_the_own_state_to_its_prediction_by_hand():
    env = _silent_env()
    layout = env.observation_layout
    o = dict(
        zip(
            ("velocity", "error", "leader", "pinned", "neighbour", "mask", "age", "own_age", "d"),
            extrapolation_offsets(layout),
            strict=True,
        )
    )
    row = np.zeros(layout.size)
    row[o["velocity"]] = 2.0  # v_i,x = 2 m/s
    row[o["error"]] = 0.5  # hat x_i - x_i = 0.5 m ...
    row[o["error"] + 5] = 1.0  # ... hat v_i - v_i = 1 m/s: hat v_i = 3 m/s, sent 0.2 s ago
    row[o["own_age"]] = 0.2
    row[o["pinned"]] = 1.0
    row[o["leader"]] = 3.0  # hat x_i - delta_i - x_0 = 3 m
    row[o["mask"]] = 1.0
    row[o["neighbour"]] = 4.0  # tx_i - tx_j = 4 m
    row[o["neighbour"] + 5] = 1.0  # hat v_i - hat v_j = 1 m/s: hat v_j = 2 m/s
    row[o["age"]] = 0.5
    for share in (0.0, 0.5, 1.0):
        rows = row[None].copy()
        extrapolate_rows(rows, *extrapolation_offsets(layout), share)
        out = rows[0]
        # own position: x_i + share (0.5 + 3 * 0.2); own velocity: v_i + share * 1
        ahead_x, ahead_v = share * 1.1, share * 1.0
        assert out[o["leader"]] == pytest.approx(2.5 + ahead_x)  # x_i - x_0 = 2.5 m
        assert out[o["leader"] + 5] == pytest.approx(-1.0 + ahead_v)  # v_i - v_0 = -1 m/s
        # x_i - (hat x_j + hat v_j a_j) = (4 - 0.5) - 2 * 0.5 = 2.5 m, v_i - hat v_j = 0
        assert out[o["neighbour"]] == pytest.approx(2.5 + ahead_x)
        assert out[o["neighbour"] + 5] == pytest.approx(0.0 + ahead_v)
        assert out[o["error"]] == pytest.approx(0.5 + 3.0 * 0.2)  # the prediction's error


def test_own_share_is_checked():
    env = _silent_env()
    for bad in (-0.1, 1.5, float("nan"), "half", "0.5", True, None):
        with pytest.raises(ValueError, match="own_share"):
            ExpertPolicy(env, extrapolate=True, own_share=bad)
    with pytest.raises(ValueError, match="without extrapolate"):
        ExpertPolicy(env, own_share=0.5)


def _extrapolate_rows_before_own_share(rows, v, e, lead, pin, nb, mask, age, own_age, d):
    """The kernel as it was before ``own_share`` (in Python): share 0 must equal it."""
    for row in rows:
        own_age_s, pinned = row[own_age], row[pin]
        for k in range(10):
            own = row[e + k]
            if pinned > 0.0:
                row[lead + k] -= own
            for slot in range(d):
                if row[mask + slot] > 0.0:
                    row[nb + 10 * slot + k] -= own
        for k in range(5):
            hat_v = row[v + k] + row[e + 5 + k]
            row[e + k] += hat_v * own_age_s
            for slot in range(d):
                if row[mask + slot] <= 0.0:
                    continue
                base = nb + 10 * slot
                neighbour_v = row[v + k] - row[base + 5 + k]
                row[base + k] -= neighbour_v * row[age + slot]


def test_own_share_0_is_bit_identical_to_the_kernel_before_it():
    env = _silent_env()
    layout = env.observation_layout
    offsets = extrapolation_offsets(layout)
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(64, layout.size))
    rows[:, offsets[3]] = rng.integers(0, 2, 64)  # pinned or not
    mask = layout["neighbour_mask"].slice
    rows[:, mask] = rng.integers(0, 2, (64, mask.stop - mask.start))  # real or padding
    expected, got = rows.copy(), rows.copy()
    _extrapolate_rows_before_own_share(expected, *offsets)
    extrapolate_rows(got, *offsets, 0.0)
    assert np.array_equal(got, expected)
    extrapolate_rows(rows, *offsets, 0.5)
    assert not np.array_equal(rows, expected)


def _moving_scene(seed):
    """consensus_rl after 0.3 s of silence: every broadcast 0.3 s old, the agents moving."""
    env = _silent_env()
    obs, _ = env.reset(seed=seed)
    for _ in range(3):
        obs = _silent_step(env, obs)
    return env, obs


def test_the_prediction_slots_by_hand():
    """v3 from the simulation's states: hat x + hat v a - x of the own broadcast; per real
    neighbour slot (x_i - delta_i) - (hat x_j + hat v_j a_j - delta_j) and v_i - hat v_j
    (0 for padding); c_i (z_i - delta_i - z_0); and (sum_j a_ij + c_i) times the own
    prediction's error [hat x + hat v a - x, hat v - v]."""
    env, obs = _moving_scene(seed=4)
    sim, layout = env.simulation, env.observation_layout
    z, hat_z, offsets, leader = sim.z[0], sim.hat_z[0], sim.offsets_z, sim.leader_z[0]
    predicted = hat_z[:, :5] + hat_z[:, 5:] * 0.3  # every follower's prediction
    seen_padding = seen_pinned = seen_unpinned = False
    for i, agent in enumerate(env.possible_agents):
        values = layout.decode(obs[agent])
        own_error = predicted[i] - z[i, :5]
        np.testing.assert_allclose(values["own_prediction_error"], own_error, atol=1e-4)
        assert np.abs(own_error).max() > 1e-3  # not trivially 0
        count = 0
        for slot, j in enumerate(sim.graph.neighbours[i]):
            got = values["neighbour_prediction"][slot]
            if j < 0:
                np.testing.assert_array_equal(got, 0.0)
                seen_padding = True
                continue
            count += 1
            position = (z[i, :5] - offsets[i, :5]) - (predicted[j] - offsets[j, :5])
            velocity = z[i, 5:] - hat_z[j, 5:]
            np.testing.assert_allclose(got, np.r_[position, velocity], atol=1e-4)
        c = sim.pinning[i]
        expected_leader = c * (z[i] - offsets[i] - leader)
        np.testing.assert_allclose(values["leader_prediction"], expected_leader, atol=1e-4)
        seen_pinned |= c > 0
        seen_unpinned |= c == 0
        expected_own = (count + c) * np.r_[own_error, hat_z[i, 5:] - z[i, 5:]]
        np.testing.assert_allclose(values["consensus_own_error"], expected_own, atol=1e-4)
    assert seen_padding and seen_pinned and seen_unpinned


@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_every_expert_consensus_is_linear_in_the_v3_observation(share):
    """The consensus (27) of ExpertPolicy(extrapolate=True, own_share=share) is -K (s_x +
    s_v) with s = sum of the neighbour prediction slots + the leader slot + share times
    the own-error slot: sums of observed entries, no product left to learn. The paper's
    expert (held broadcasts) is -K of the v2 relative slots, as before."""
    env, obs = _moving_scene(seed=6)
    layout = env.observation_layout
    gain = np.array([2.0, 2.0, 2.0, 1.0, 1.0])
    stacked = np.stack([obs[a] for a in env.possible_agents])
    values = layout.decode(stacked)
    s = values["neighbour_prediction"].sum(axis=1) + values["leader_prediction"]
    s += share * values["consensus_own_error"]
    expected = np.clip(-gain * (s[:, :5] + s[:, 5:]) / env.config.dynamics.u_max, -1.0, 1.0)
    expert = ExpertPolicy(env, extrapolate=True, own_share=share)
    expert.act(stacked)
    np.testing.assert_allclose(expert.nominal_action, expected, atol=2e-4)
    assert np.abs(expected).max() > 1e-2
    other = 1.0 - share if share != 0.5 else 0.0  # the slot's share is read, not implied
    wrong = s + (other - share) * values["consensus_own_error"]
    wrong_action = np.clip(-gain * (wrong[:, :5] + wrong[:, 5:]) / env.config.dynamics.u_max, -1, 1)
    assert np.abs(wrong_action - expert.nominal_action).max() > 1e-3
    held = values["neighbour_relative"].sum(axis=1) + values["leader_relative"]
    paper = ExpertPolicy(env)
    paper.act(stacked)
    np.testing.assert_allclose(
        paper.nominal_action,
        np.clip(-gain * (held[:, :5] + held[:, 5:]) / env.config.dynamics.u_max, -1.0, 1.0),
        atol=2e-4,
    )


@pytest.mark.parametrize(("scenario", "divisor"), [("consensus_rl", None), ("swarm_rl", None),
                                                   ("consensus_rl", 25.0)])  # fmt: skip
def test_the_trigger_threshold_by_hand(scenario, divisor):
    """v4's slot is (beta_2 / divisor) exp(-sigma t), divisor n unless the config sets one:
    80 m^2 at t = 0 for 5 AUVs, 33.3 for 12, then decaying."""
    base = auv_marl.scenarios.make(scenario)
    comms = CommsConfig(mode="learned", threshold_divisor=divisor)
    env = auv_marl.parallel_env(config=auv_marl.scenarios.make(scenario, comms=comms))
    obs, _ = env.reset(seed=0)
    layout, config = env.observation_layout, env.config
    expected = config.comms.beta2 / (divisor or base.n_agents)
    for _ in range(2):
        t = float(env.simulation.time[0])
        for o in obs.values():
            got = layout.decode(o)["trigger_threshold"]
            np.testing.assert_allclose(
                got, [expected * math.exp(-config.comms.sigma * t)], rtol=1e-6
            )
        for _ in range(5):
            obs = _silent_step(env, obs)
    assert t > 0


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_every_expert_trigger_is_a_ratio_of_quadratic_forms(share):
    """The trigger (28) of ExpertPolicy(extrapolate=True, own_share=share), in learned
    mode, compares ||e||^2 with beta_1 ||s||^2 + threshold where e = [own_prediction_error,
    the measurement error's velocity part], s = its consensus sum (the v3 slots) and the
    threshold v4's slot: ExpertPolicy.trigger_terms gives those, and its broadcast bits
    and margins follow from them. The paper's expert: e is the measurement error, s the
    held relative slots."""
    env, obs = _moving_scene(seed=6)
    layout, beta1 = env.observation_layout, env.config.comms.beta1
    stacked = np.stack([obs[a] for a in env.possible_agents])
    values = layout.decode(stacked)
    threshold = values["trigger_threshold"][:, 0]
    for make, error, consensus in (
        (
            lambda margin: ExpertPolicy(
                env, extrapolate=True, own_share=share, broadcast_margin=margin
            ),
            np.c_[values["own_prediction_error"], values["measurement_error"][:, 5:]],
            values["neighbour_prediction"].sum(axis=1)
            + values["leader_prediction"]
            + share * values["consensus_own_error"],
        ),
        (
            lambda margin: ExpertPolicy(env, broadcast_margin=margin),
            values["measurement_error"],
            values["neighbour_relative"].sum(axis=1) + values["leader_relative"],
        ),
    ):
        margin = np.log(np.sum(error**2, 1)) - np.log(beta1 * np.sum(consensus**2, 1) + threshold)
        ordered = np.sort(margin)  # split at the widest gap: asks for some agents only
        split = int(np.argmax(np.diff(ordered)))
        middle = float(ordered[split] + ordered[split + 1]) / 2
        assert ordered[split + 1] - ordered[split] > 1e-2
        expert = make(middle)
        action = expert.act(stacked)
        got_error, got_consensus, got_threshold = expert.trigger_terms
        np.testing.assert_allclose(got_error, error, atol=1e-5)
        np.testing.assert_allclose(got_consensus, consensus, atol=1e-4)
        np.testing.assert_allclose(got_threshold, threshold, rtol=1e-5)
        np.testing.assert_allclose(expert.trigger_margin, margin, atol=1e-3)
        asks = action[:, 5] > 0
        np.testing.assert_array_equal(asks, margin > middle)
        assert asks.any() and not asks.all()
        assert np.abs(error).max() > 1e-3 and np.abs(consensus).max() > 1e-2  # each expert
