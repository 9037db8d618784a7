"""The acoustic channel by hand: delay, loss, collisions, busy modems, order, seeds.

Followers at rest (zero residual, zero velocity, zero input) keep their distances, so a
message's delay is known in advance: ceil(d / (c h)) physics steps (at least one), and
with a bit rate D / h more. Learned mode with always-open windows and no forced samples
lets a test choose who broadcasts when.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

import auv_marl
from auv_marl.comms import CHANNEL_COUNTS, channel_uniform, loss_chance
from auv_marl.config import (
    ChannelConfig,
    CommsConfig,
    ConfigError,
    EnvConfig,
    InitialStateConfig,
    TopologyConfig,
)
from auv_marl.simulation import Simulation
from tests.resting import resting

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

C = 1500.0
H = 0.01
DELIVERED, LOST, COLLIDED, BLOCKED = (
    CHANNEL_COUNTS.index(name) for name in ("delivered", "lost", "collided", "blocked")
)


def _config(positions, *, mode="learned", max_time=60.0, **channel):
    """Followers at rest at ``positions`` (n, 3), every pair linked both ways, the first
    pinned; windows always open, no forced samples."""
    n = len(positions)
    adjacency = tuple(tuple(0.0 if i == j else 1.0 for j in range(n)) for i in range(n))
    pinning = (1.0,) + (0.0,) * (n - 1)
    return EnvConfig(
        n_agents=n,
        max_time=max_time,
        topology=TopologyConfig(preset="custom", adjacency=adjacency, pinning=pinning),
        comms=CommsConfig(
            mode=mode,
            period=1.0,
            window=1.0,
            force_window_start=False,
            channel=ChannelConfig(kind="acoustic", sound_speed=C, **channel),
        ),
    )


def _step(sim, request=None):
    B, n = sim.num_envs, sim.n_agents
    broadcast = np.zeros((B, n), dtype=bool) if request is None else request
    sim.step(np.zeros((B, n, 5)), broadcast)


@pytest.mark.parametrize("distance", [1.0, 14.99, 15.0, 15.01, 100.0, 150.0, 1234.5])
def test_a_message_arrives_after_ceil_distance_over_c_h_steps(distance):
    positions = np.array([[0.0, 0.0, 0.0], [distance, 0.0, 0.0]])
    sim = resting(_config(positions), positions)
    expected = max(1, math.ceil(distance / C / H - 1e-9))
    request = np.array([[True, False]])
    send_step = int(sim.step_index[0])
    _step(sim, request)  # follower 1 broadcasts at send_step
    arrival = None
    for _ in range(expected + 5):
        if sim.heard_step[0, 1, 0] == send_step and sim.channel_counts()[0, 1, DELIVERED] == 1:
            arrival = int(sim.step_index[0])
            break
        _step(sim)
    assert arrival == send_step + expected
    np.testing.assert_array_equal(sim.heard_z[0, 1, 0], sim.hat_z[0, 0])
    assert sim.message_ages()[0, 1, 0] == pytest.approx(expected * H)


def test_a_bit_rate_adds_the_message_duration():
    positions = np.array([[0.0, 0.0, 0.0], [300.0, 0.0, 0.0]])  # 20 steps of sound
    sim = resting(_config(positions, bit_rate=1000.0, message_bits=250), positions)  # 0.25 s
    _step(sim, np.array([[True, False]]))  # sent at step 0
    while sim.channel_counts()[0, 1, DELIVERED] == 0 and sim.step_index[0] < 60:
        _step(sim)
    assert sim.step_index[0] == 20 + 25


def test_loss_within_the_binomial_99_percent_interval():
    """10^4 messages over one 500 m link, with a range-independent and a logistic loss."""
    distance = 500.0
    positions = np.array([[0.0, 0.0, 0.0], [distance, 0.0, 0.0]])
    channel = {"loss_probability": 0.2, "loss_range": 520.0, "loss_width": 40.0}
    chance = loss_chance(distance, 0.2, 520.0, 40.0)
    assert chance == pytest.approx(1 - 0.8 * (1 - 1 / (1 + math.exp(20 / 40))))
    sim = resting(_config(positions, mode="continuous", max_time=101.0, **channel), positions)
    messages = 10_000
    while sim.channel_counts()[0, 1, [DELIVERED, LOST]].sum() < messages:
        _step(sim)
    counts = sim.channel_counts()[0, 1]
    assert counts[DELIVERED] + counts[LOST] == messages and counts[COLLIDED] == 0
    low, high = stats.binom.interval(0.99, messages, chance)
    assert low <= counts[LOST] <= high


def test_messages_beyond_max_range_are_lost():
    positions = np.array([[0.0, 0.0, 0.0], [800.0, 0.0, 0.0]])
    sim = resting(_config(positions, max_range=700.0, mode="continuous"), positions)
    for _ in range(200):
        _step(sim)
    counts = sim.channel_counts()[0]
    # one message a step from t = 0 (201 instants), each counted lost at the next instant
    np.testing.assert_array_equal(counts[:, LOST], [200, 200])
    assert counts[:, DELIVERED].sum() == 0 and counts[:, BLOCKED].sum() == 0
    assert (sim.heard_step[0, 1, 0], sim.heard_step[0, 0, 1]) == (0, 0)  # the reset's only


def test_a_follower_out_of_range_does_not_starve_the_others():
    positions = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [1e5, 0.0, 0.0]])
    sim = resting(_config(positions, max_range=100.0, mode="continuous"), positions)
    for _ in range(200):
        _step(sim)
    np.testing.assert_array_equal(sim.trigger_counts[0], [201] * 3)
    counts = sim.channel_counts()[0]
    # 1 hears 0 (50 m: 4 steps of sound, 197 arrived) and loses all of 2's
    assert (counts[1, DELIVERED], counts[1, LOST]) == (197, 200)
    assert counts[:, BLOCKED].sum() == 0
    assert sim.heard_step[0, 1, 2] == 0  # the reset's only


@pytest.mark.parametrize("collisions", [True, False])
def test_two_overlapping_messages_collide_at_a_receiver(collisions):
    # Followers 1 and 2 equidistant (100 m) from follower 3, 200 m apart: their messages
    # reach 3 over the same 0.1 s; they reach each other after 3's reception ended.
    positions = np.array([[-100.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    config = _config(positions, bit_rate=1000.0, message_bits=100, collisions=collisions)
    sim = resting(config, positions)
    _step(sim, np.array([[True, True, False]]))
    for _ in range(40):
        _step(sim)
    receiver = sim.channel_counts()[0, 2]
    if collisions:
        assert (receiver[DELIVERED], receiver[COLLIDED]) == (0, 2)
        assert (sim.heard_step[0, 2, :2] == 0).all()  # still the reset's states
    else:
        assert (receiver[DELIVERED], receiver[COLLIDED]) == (2, 0)
    # 1 and 2 hear each other (200 m: 14 steps to start, their own sends ended at 10)
    np.testing.assert_array_equal(sim.channel_counts()[0, :2, DELIVERED], [1, 1])


def test_messages_that_do_not_overlap_do_not_collide():
    positions = np.array([[-100.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    sim = resting(_config(positions, bit_rate=1000.0, message_bits=100), positions)
    _step(sim, np.array([[True, False, False]]))
    for _ in range(10):  # 1's reception at 3 is over [6.67, 16.67) steps
        _step(sim)
    _step(sim, np.array([[False, True, False]]))  # 2's at 3 over [17.67, 27.67)
    for _ in range(40):
        _step(sim)
    np.testing.assert_array_equal(sim.channel_counts()[0, 2, [DELIVERED, COLLIDED]], [2, 0])


def test_a_receiver_that_transmits_cannot_hear():
    positions = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0]])  # 2 steps of sound
    sim = resting(_config(positions, bit_rate=1000.0, message_bits=100), positions)  # 10 steps
    _step(sim, np.array([[True, False]]))
    _step(sim, np.array([[False, True]]))  # 2 transmits over [1, 11): 1's arrives [2, 12)
    for _ in range(40):
        _step(sim)
    assert sim.channel_counts()[0, 1, COLLIDED] == 1
    assert sim.channel_counts()[0, 0, COLLIDED] == 1  # and 2's reaches 1 over [3, 13)


def test_a_busy_modem_blocks_broadcasts():
    positions = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    config = _config(positions, mode="continuous", bit_rate=1000.0, message_bits=100)
    sim = resting(config, positions)
    for _ in range(99):
        _step(sim)
    # 100 instants (t = 0 ... 0.99 s) of a 0.1 s message: one broadcast each 10 steps;
    # the one due at the step after each waits (blocked once) and goes at the next 10
    np.testing.assert_array_equal(sim.trigger_counts[0], [10, 10])
    np.testing.assert_array_equal(sim.channel_counts()[0, :, BLOCKED], [10, 10])
    assert (sim.last_broadcast_step[0] == 90).all()


def test_a_waiting_broadcast_goes_with_the_state_of_its_instant():
    positions = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    sim = resting(_config(positions, bit_rate=1000.0, message_bits=100), positions)
    _step(sim, np.array([[True, False]]))  # at step 0; busy until 10
    _step(sim, np.array([[True, False]]))  # at step 1: waits
    for _ in range(7):  # to the instant of step 9
        _step(sim)
        assert sim.trigger_counts[0, 0] == 1
    _step(sim)  # the instant of step 10: the waiting broadcast goes
    assert (sim.trigger_counts[0, 0], sim.last_broadcast_step[0, 0]) == (2, 10)
    assert sim.channel_counts()[0, 0, BLOCKED] == 1


def test_tdma_gives_each_follower_its_slot():
    positions = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    config = _config(
        positions, mode="continuous", bit_rate=2000.0, message_bits=100, access="tdma",
        tdma_slot=0.1,
    )  # fmt: skip
    sim = resting(config, positions)
    sends = {i: [] for i in range(3)}
    for _ in range(90):  # instants 1 ... 90; frames of 30 steps, slots at 0, 10, 20
        _step(sim)
        for i in np.flatnonzero(sim.broadcast[0]).tolist():
            sends[i].append(int(sim.step_index[0]))
    assert sends == {0: [30, 60, 90], 1: [10, 40, 70], 2: [20, 50, 80]}
    counts = sim.channel_counts()[0]
    assert counts[:, COLLIDED].sum() == 0 and counts[:, DELIVERED].sum() > 0
    with pytest.raises(ConfigError, match=r"ChannelConfig\.tdma_slot = 0\.01 .* duration"):
        ChannelConfig(
            kind="acoustic", access="tdma", tdma_slot=0.01, bit_rate=1000.0, message_bits=100
        )


def test_messages_arrive_in_order_per_link_while_the_team_moves():
    config = dataclasses.replace(
        auv_marl.scenarios.make("paper"),
        max_time=20.0,
        comms=CommsConfig(mode="continuous", channel=ChannelConfig(kind="acoustic")),
    )
    sim = Simulation(config)
    sim.reset([np.random.default_rng(2)])
    previous = sim.heard_step.copy()
    rng = np.random.default_rng(0)
    arrivals = 0
    for _ in range(1500):
        sim.step(rng.uniform(-10, 10, size=(1, sim.n_agents, 5)))
        now = sim.heard_step
        assert (now >= previous).all()  # never an older message after a newer one
        arrivals += int((now > previous).sum())
        previous = now.copy()
    assert arrivals > 1000


def test_same_seed_same_channel_and_batch_independent():
    def counts(seed, num_envs, env):
        config = dataclasses.replace(
            auv_marl.scenarios.make("paper_nominal"),
            max_time=10.0,
            comms=CommsConfig(channel=ChannelConfig(kind="acoustic", loss_probability=0.4)),
        )
        sim = Simulation(config, num_envs)
        sim.reset([np.random.default_rng(seed + b) for b in range(num_envs)])
        for _ in range(1000):
            sim.step(np.zeros((num_envs, sim.n_agents, 5)))
        return sim.channel_counts()[env].copy(), sim.z[env].copy()

    first, second = counts(5, 1, 0), counts(5, 1, 0)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    in_batch = counts(4, 3, 1)  # env 1 of the batch has the seed 5
    np.testing.assert_array_equal(first[0], in_batch[0])
    np.testing.assert_array_equal(first[1], in_batch[1])
    assert not np.array_equal(first[0], counts(6, 1, 0)[0])
    assert first[0][:, LOST].sum() > 0


def test_channel_uniform_is_uniform_and_keyed():
    draws = np.array([channel_uniform(np.uint64(7), k, 1, 2) for k in range(20_000)])
    assert draws.min() >= 0.0 and draws.max() < 1.0
    assert stats.kstest(draws, "uniform").pvalue > 1e-3
    other = np.array([channel_uniform(np.uint64(8), k, 1, 2) for k in range(200)])
    assert not np.array_equal(draws[:200], other)


def test_the_ideal_channel_delivers_every_broadcast_at_once():
    env = auv_marl.parallel_env("paper_nominal")
    env.reset(seed=0)
    for _ in range(300):
        env.step({a: np.zeros(5, dtype=np.float32) for a in env.agents})
    sim = env.simulation
    counts = sim.channel_counts()[0]
    adjacency = sim.graph.adjacency
    np.testing.assert_array_equal(counts[:, DELIVERED], adjacency @ sim.trigger_counts[0])
    assert not counts[:, [LOST, COLLIDED, BLOCKED]].any()
    np.testing.assert_array_equal(sim.heard_z[0, 3], sim.hat_z[0])
    assert (sim.message_ages()[0] >= 0).all()


@pytest.mark.parametrize(
    "field, value",
    [
        ("kind", "radio"),
        ("sound_speed", 0.0),
        ("max_range", -1.0),
        ("loss_probability", 1.5),
        ("loss_range", float("nan")),
        ("loss_width", 0.0),
        ("bit_rate", 0.0),
        ("message_bits", 0),
        ("collisions", "yes"),
        ("access", "aloha"),
        ("tdma_slot", 0.0),
    ],
)
def test_bad_channel_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=rf"ChannelConfig\.{field} = "):
        ChannelConfig(**{field: value})


def test_a_channel_too_long_for_the_ring_is_refused():
    channel = ChannelConfig(kind="acoustic", max_range=1e6, sound_speed=1.0)
    with pytest.raises(ConfigError, match=r"ChannelConfig\.max_range = .* flight of at most"):
        EnvConfig(comms=CommsConfig(channel=channel))
    big = ChannelConfig(kind="acoustic", max_range=20_000.0, sound_speed=200.0)
    config = EnvConfig(n_agents=200, comms=CommsConfig(channel=big), initial_state=WIDE)
    with pytest.raises(ConfigError, match=r"ChannelConfig\.max_range = .* GiB"):
        Simulation(config)


WIDE = InitialStateConfig(
    low=(-5000.0, -5000.0, -5000.0, 0, 0, 0, 0, 0, 0, 0),
    high=(5000.0, 5000.0, 5000.0, 0, 0, 0, 0, 0, 0, 0),
)


def test_a_forced_sample_that_waits_stays_forced():
    positions = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    config = _config(positions, mode="event", bit_rate=2000.0, message_bits=100,
                     access="tdma", tdma_slot=0.1)  # fmt: skip
    config = dataclasses.replace(
        config, comms=dataclasses.replace(config.comms, window=0.8, force_window_start=True)
    )
    sim = resting(config, positions)
    for _ in range(300):
        _step(sim)
    # each forced sample goes in its sender's slot (0 at kT, 1 at kT + 0.1, 2 at kT + 0.2)
    np.testing.assert_array_equal(sim.forced_counts[0], [4, 3, 3])  # t = 0, 1, 2, 3 s for 0


def test_receptions_that_touch_within_rounding_do_not_collide():
    # a 7-step message (0.07 s = 7.000000000000001 steps) and two senders 7 steps apart
    positions = np.array([[-33.3, 0.0, 0.0], [33.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    sim = resting(_config(positions, bit_rate=1000.0, message_bits=70), positions)
    _step(sim, np.array([[True, False, False]]))
    for _ in range(6):
        _step(sim)
    _step(sim, np.array([[False, True, False]]))
    for _ in range(30):
        _step(sim)
    np.testing.assert_array_equal(sim.channel_counts()[0, 2, [DELIVERED, COLLIDED]], [2, 0])


@pytest.mark.parametrize(
    "field, value", [("loss_probability", 0.3), ("bit_rate", 5400.0), ("access", "tdma")]
)
def test_acoustic_fields_are_refused_on_the_ideal_channel(field, value):
    with pytest.raises(ConfigError, match=rf"ChannelConfig\.{field} = .* kind = \"ideal\""):
        ChannelConfig(**{field: value})
