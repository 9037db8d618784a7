"""The trigger over time (auv_marl.trigger_timeline) and the threshold floor epsilon."""

import dataclasses
import math

import numpy as np
import pytest

import auv_marl
from auv_marl.config import CommsConfig, ConfigError, TopologyConfig
from auv_marl.policies import NominalIETPolicy
from auv_marl.policies.nominal import PAPER_GAIN
from auv_marl.rollout import Run, rollout
from auv_marl.trigger_timeline import broadcast_bins, inter_events, reduction


def _long_nominal(seed: int = 0, floor: float = 0.0, max_time: float = 120.0):
    config = auv_marl.scenarios.make("paper_nominal")
    config = dataclasses.replace(
        config,
        max_time=max_time,
        comms=dataclasses.replace(config.comms, threshold_floor=floor),
    )
    env = auv_marl.parallel_env(config=config)
    run = rollout(env, NominalIETPolicy(env), seed=seed)
    return run, inter_events(run, config, PAPER_GAIN)


@pytest.fixture(scope="module")
def long_run():
    return _long_nominal()


def test_the_bins_and_the_last_instant_sum_to_the_totals(long_run):
    run, events = long_run
    bins = broadcast_bins(run, events, width=10.0)
    assert bins.edges.tolist() == [10.0 * k for k in range(13)]
    total = bins.triggered.sum(axis=0) + bins.forced.sum(axis=0)
    np.testing.assert_array_equal(
        total + bins.at_end_triggered + bins.at_end_forced, run.trigger_counts[-1]
    )
    # forced + triggered = all, bin by bin, against the cumulative counts
    k = np.searchsorted(run.times, bins.edges - 1e-9)
    counts = np.vstack([np.zeros((1, 5), int), run.trigger_counts])  # before t = 0: none
    per_bin = counts[k[1:]] - counts[k[:-1]]
    np.testing.assert_array_equal(bins.triggered + bins.forced, per_bin)
    np.testing.assert_array_equal(
        bins.forced.sum(axis=0) + bins.at_end_forced, run.forced_counts[-1]
    )
    # one forced sample per window start: ten per 10 s bin, one more at t = 120.00 s
    assert (bins.forced == 10).all() and (bins.at_end_forced == 1).all()
    assert bins.rate[-1] > 10 * bins.rate[0]  # the threshold has decayed by e^-12


def test_a_width_that_does_not_divide_the_run_gives_a_shorter_last_bin(long_run):
    run, events = long_run
    bins = broadcast_bins(run, events, width=50.0)
    assert bins.edges.tolist() == [0.0, 50.0, 100.0, 120.0]
    total = bins.triggered.sum(axis=0) + bins.forced.sum(axis=0)
    np.testing.assert_array_equal(total + bins.at_end_forced, run.trigger_counts[-1])
    with pytest.raises(ValueError, match="width = 0"):
        broadcast_bins(run, events, width=0)


def test_the_paper_bound_holds_for_every_triggered_gap(long_run):
    run, events = long_run
    triggered = ~events.forced
    assert triggered.sum() > 5000
    assert np.isnan(events.bound[events.forced]).all()
    assert (events.gap[triggered] >= events.bound[triggered] - 1e-12).all()
    # and it is not vacuous: within a factor 4 of the shortest gap in every bin
    bins = broadcast_bins(run, events)
    assert (bins.min_triggered_gap <= 4 * bins.min_bound).all()


def test_the_bound_for_one_small_case_by_hand():
    """One pinned follower, two samples 0.03 s apart in one window, the second triggered."""
    T, n = 4, 1
    times = np.arange(T) * 0.01
    zeros = np.zeros((T, n, 5))
    states = zeros.copy()
    states[:, 0, 0] = [0.0, 0.1, 0.2, 0.3]  # x - x_0 grows: 0.3 m at the end
    rates = zeros.copy()
    rates[:, 0, 0] = 1.0  # v - v_0 = 1 m/s (the leader rests)
    broadcast_rates = zeros.copy()
    broadcast_rates[:, 0, 0] = 1.0  # hat v = 1 m/s, held
    drifts = zeros.copy()
    drifts[:, 0, 1] = 0.5  # ||f|| = 0.5
    triggered = np.array([[True], [False], [False], [True]])
    forced = np.array([[True], [False], [False], [False]])
    nan = np.full((T, n), np.nan)
    theta = np.full((T, n), 2.0)
    threshold = np.full((T, n), 0.04)
    run = Run(
        times=times,
        states=states,
        rates=rates,
        leader_states=np.zeros((T, 5)),
        leader_rates=np.zeros((T, 5)),
        broadcast_states=zeros,
        broadcast_rates=broadcast_rates,
        drifts=drifts,
        formation_offsets=np.zeros((n, 5)),
        actions=np.zeros((T - 1, n, 5)),
        triggered=triggered,
        forced=forced,
        trigger_counts=np.cumsum(triggered, axis=0),
        forced_counts=np.cumsum(forced, axis=0),
        window_active=np.ones((T, n), bool),
        position_errors=nan,
        velocity_errors=nan,
        obstacle_distances=np.zeros((T, n, 0)),
        collisions=np.zeros((T, n), bool),
        safety_distances=np.zeros(0),
        trigger_error_sq=nan,
        trigger_threshold=threshold,
        trigger_theta=theta,
        rewards=np.zeros((T - 1, n)),
        collided=False,
        dt=0.01,
        min_inter_event_time=np.array([0.03]),
    )
    one_pinned = dataclasses.replace(
        auv_marl.scenarios.make("paper_nominal"),
        n_agents=1,
        topology=TopologyConfig(preset="custom", adjacency=((0.0,),), pinning=(1.0,)),
        comms=CommsConfig(beta1=0.5),
    )
    events = inter_events(run, one_pinned, PAPER_GAIN)
    # a = 1 + ||K|| c = 3; b = ||u_1|| (0, no neighbours) + ||hat v|| (1) + ||K|| c (||x~||
    # + ||v~||) (2 (0.3 + 1) at the last instant) + ||f|| (0.5) = 4.1;
    # threshold = beta_1 Theta + 0.04 = 1.04
    a, b = 3.0, 1.0 + 2.0 * 1.3 + 0.5
    expected = math.log(1.0 + a / b * math.sqrt(0.5 * 2.0 + 0.04)) / a
    assert events.gap.tolist() == pytest.approx([0.03])
    assert events.bound[0] == pytest.approx(expected, rel=1e-12)
    assert events.a[0] == a and events.b[0] == pytest.approx(b, rel=1e-12)
    assert events.agent.tolist() == [0] and not events.forced[0]


def test_reduction_counts_the_sample_at_the_end_by_choice(long_run):
    run, _ = long_run
    k = int(np.searchsorted(run.times, 40.0 - 1e-9))
    with_end = 1 - run.trigger_counts[k].mean() / 4000
    assert reduction(run, 40.0) == pytest.approx(with_end)
    assert reduction(run, 40.0, include_end=False) > reduction(run, 40.0)
    with pytest.raises(ValueError, match="until = 200"):
        reduction(run, 200.0)


def test_a_run_recorded_every_ten_steps_is_refused():
    config = dataclasses.replace(auv_marl.scenarios.make("paper_nominal"), decision_interval=10)
    env = auv_marl.parallel_env(config=config)
    run = rollout(env, NominalIETPolicy(env), seed=0, max_steps=20)
    with pytest.raises(ValueError, match="decision_interval = 1"):
        inter_events(run, config)


@pytest.mark.parametrize("scenario", ["paper_acoustic", "currents", "paper_full_dynamics"])
def test_the_bound_refuses_what_its_argument_does_not_cover(scenario):
    config = dataclasses.replace(auv_marl.scenarios.make(scenario), max_time=1.0)
    env = auv_marl.parallel_env(config=config)
    run = rollout(env, NominalIETPolicy(env), seed=0)
    with pytest.raises(ValueError, match="does not cover"):
        inter_events(run, config)
    gaps = inter_events(run, config, bounded=False)  # the gaps alone are fine
    assert gaps.gap.size > 0 and np.isnan(gaps.bound).all()


def test_a_floor_of_zero_is_the_paper_trigger_bit_for_bit():
    run_default, _ = _long_nominal(max_time=20.0)
    run_zero, _ = _long_nominal(max_time=20.0, floor=0.0)
    np.testing.assert_array_equal(run_default.states, run_zero.states)
    np.testing.assert_array_equal(run_default.triggered, run_zero.triggered)


@pytest.mark.parametrize("seed", [0, 3])
def test_a_floor_bounds_the_long_run_rate(long_run, seed):
    """With epsilon > 0 the bound stays away from zero, so it caps the rate: at most one
    triggered broadcast per smallest bound, plus one forced sample per period."""
    floor = 1.0
    run, events = _long_nominal(seed=seed, floor=floor)
    late = (run.times >= 80.0 - 1e-9) & (run.times < 120.0 - 1e-9)
    rate = run.triggered[late].sum(axis=0).mean() / 40.0
    late_events = (events.time >= 80.0) & ~events.forced
    assert (events.gap[late_events] >= events.bound[late_events] - 1e-12).all()
    ceiling = 1.0 / np.nanmin(events.bound[late_events]) + 1.0
    assert rate <= ceiling
    # the study's figure (docs/reproduction.md): 4.0 per AUV per second at epsilon = 1,
    # against over 40 without the floor
    assert rate < 5.0
    paper_run, _ = long_run
    assert paper_run.triggered[late].sum(axis=0).mean() / 40.0 > 40.0


def test_a_floor_is_refused_where_no_trigger_reads_it():
    with pytest.raises(ConfigError, match="threshold_floor"):
        CommsConfig(mode="periodic", threshold_floor=1.0)
    with pytest.raises(ConfigError, match="threshold_floor"):
        CommsConfig(threshold_floor=-1.0)
    assert CommsConfig(mode="learned", threshold_floor=1.0).threshold_floor == 1.0


def test_a_config_that_is_not_the_run_s_or_a_bad_gain_is_refused(long_run):
    run, _ = long_run
    swarm = auv_marl.scenarios.make("swarm_rl")
    with pytest.raises(ValueError, match="is not the run's"):
        inter_events(run, swarm)
    config = dataclasses.replace(auv_marl.scenarios.make("paper_nominal"), max_time=120.0)
    with pytest.raises(ValueError, match="gain = "):
        inter_events(run, config, gain=(1.0, 1.0))
    with pytest.raises(ValueError, match=r"past config\.max_time"):
        inter_events(run, auv_marl.scenarios.make("paper_nominal"))
