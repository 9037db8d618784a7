"""The expert (IET + CBF-QP): from observations as from the privileged state; safe on `paper`."""

import dataclasses

import numpy as np
import pytest

import auv_marl
from auv_marl.barrier import input_box
from auv_marl.cbf import HoldModel, QPFilter, obstacle_rows
from auv_marl.config import CommsConfig, ObstacleConfig
from auv_marl.policies import ExpertPolicy, iet_consensus_control
from auv_marl.rollout import rollout

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def _privileged_actions(env, qp):
    """The expert's actions computed from the core's state, without observations."""
    sim, cfg = env.simulation, env.config
    u_max = cfg.dynamics.u_max
    u = iet_consensus_control(
        sim.laplacian, sim.pinning, sim.hat_x - sim.offsets, sim.hat_v, sim.leader_x, sim.leader_v
    )[0]
    n, k = cfg.n_agents, cfg.obstacles.max_observed
    order = np.argsort(sim.obstacle_distances[0], axis=1)[:, :k]
    seen = (
        np.take_along_axis(sim.obstacle_distances[0], order, axis=1) < cfg.obstacles.sensing_range
    )
    rows = obstacle_rows(
        sim.x[0, :, :3],
        sim.v[0, :, :3],
        sim.delayed_drift()[0, :, :3],
        sim.obstacle_positions[0][order],
        sim.obstacle_velocities[0][order],
        sim.obstacle_accelerations[0][order],
        sim.obstacles.safety_distances[0][order],
        sim.obstacles.acceleration_bounds[0][order],
        u_max,
        cfg.cbf.alpha,
        valid=seen,
        hold=HoldModel.from_config(cfg),
    )
    lower, upper = input_box(
        sim.v[0, :, :3], sim.delayed_drift()[0, :, :3], u_max, cfg.dynamics.v_max, cfg.dynamics.dt
    )
    result = qp.filter(u[:, :3], rows, lower, upper)
    u[:, :3] = result.u
    assert n == u.shape[0]
    return np.clip(u / u_max, -1, 1), result.status


@pytest.mark.parametrize("name", ["paper", "obstacles_rl", "moving_obstacles"])
def test_actions_from_observations_equal_the_privileged_ones(name):
    env = auv_marl.parallel_env(name)
    expert = ExpertPolicy(env)
    qp = QPFilter(10.0, env.config.cbf)
    obs, _ = env.reset(seed=3)
    solved = 0
    for _ in range(1500):
        if not env.agents:
            break
        actions = expert(obs)
        expected, status = _privileged_actions(env, qp)
        got = np.stack([actions[a] for a in env.possible_agents])
        np.testing.assert_allclose(got, expected, atol=1e-4)
        np.testing.assert_array_equal(expert.last_result.status, status)
        solved += int(np.sum(status == 1))
        obs, *_ = env.step(actions)
    assert solved > 0 or name != "paper"


def test_the_compiled_qp_course_acts_as_the_python_path(monkeypatch):
    """The expert solves its QPs inside its own kernel when the backend is the compiled
    active set; with that course closed it takes the filter's Python path: same actions,
    statuses and counts, bit for bit, through the first obstacle of `paper`."""
    from auv_marl.solvers.active_set import ActiveSetSolver

    genuine = ActiveSetSolver.solve
    runs = []
    for compiled in (True, False):
        with monkeypatch.context() as patch:
            if not compiled:  # the same QP behind another solve(): the Python path
                patch.setattr(ActiveSetSolver, "solve", lambda self, *a: genuine(self, *a))
            env = auv_marl.parallel_env("paper")
            expert = ExpertPolicy(env)
            obs, _ = env.reset(seed=0)
            actions = []
            for _ in range(2500):
                act = expert(obs)
                actions.append(np.stack([act[a] for a in env.possible_agents]))
                obs, *_ = env.step(act)
            runs.append((np.array(actions), expert.status_counts, expert.qp.solve_counts))
    (a, counts_a, solves_a), (b, counts_b, solves_b) = runs
    np.testing.assert_array_equal(a, b)
    assert counts_a == counts_b and counts_a["solved"] > 0
    assert solves_a == solves_b


def test_last_result_is_a_copy_of_the_latest_call():
    env = auv_marl.parallel_env("paper")
    expert = ExpertPolicy(env)
    assert expert.last_result is None
    obs, _ = env.reset(seed=0)
    expert(obs)
    first = expert.last_result
    first.u[:] = np.nan  # a user's copy: the policy's own arrays are not touched
    assert np.isfinite(expert.last_result.u).all()
    obs, *_ = env.step(expert(obs))
    assert first.status.shape == (env.config.n_agents,)


@pytest.fixture(scope="module")
def paper_runs():
    env = auv_marl.parallel_env("paper")
    run = rollout(env, ExpertPolicy(env), seed=0)
    free_cfg = dataclasses.replace(auv_marl.scenarios.make("paper"), obstacles=ObstacleConfig())
    free_env = auv_marl.parallel_env(config=free_cfg)
    free = rollout(free_env, ExpertPolicy(free_env), seed=0)
    return run, free


def test_expert_on_paper_keeps_15_m_from_every_obstacle(paper_runs):
    run, _ = paper_runs
    assert not run.collided
    assert run.duration == pytest.approx(120.0)
    assert run.obstacle_distances.min() >= 15.0 - 1e-3
    # and it does avoid: every obstacle is approached within 1 m of its barrier
    closest = (run.obstacle_distances - run.safety_distances).min(axis=(0, 1))
    assert np.all(closest < 1.0)


def test_expert_recovers_consensus_after_each_avoidance(paper_runs):
    """Recovery: the team error returns to within 0.5 m of an obstacle-free run's error.

    An avoidance lasts while an AUV is within 5 m of the obstacle's barrier; it is judged
    if the next avoidance starts at least 6 s later (obstacles 4 and 5 of the paper overlap).
    """
    run, free = paper_runs
    error = run.position_errors.max(axis=1)
    reference = free.position_errors.max(axis=1)
    gap = (run.obstacle_distances - run.safety_distances).min(axis=1)  # (T, m)
    close = gap < 5.0
    intervals = []
    for o in range(gap.shape[1]):
        steps = np.flatnonzero(close[:, o])
        intervals.append((run.times[steps[0]], run.times[steps[-1]]))
    intervals.sort()
    judged = 0
    for (start, end), nxt in zip(intervals, [*intervals[1:], (np.inf, np.inf)], strict=True):
        if nxt[0] - end < 6.0:
            continue
        k = int(np.searchsorted(run.times, end))
        recovered = np.flatnonzero(error[k:] <= reference[k:] + 0.5)
        assert len(recovered), f"no recovery after the avoidance at {start:.1f}-{end:.1f} s"
        assert run.times[k + recovered[0]] - end <= 5.0
        judged += 1
    assert judged >= 3
    assert abs(error[-1] - reference[-1]) < 0.1


def test_expert_needs_every_agent():
    env = auv_marl.parallel_env("paper")
    obs, _ = env.reset(seed=0)
    obs.pop("auv_2")
    with pytest.raises(ValueError, match="auv_2"):
        ExpertPolicy(env)(obs)


def test_the_trigger_margin_has_the_sign_of_the_broadcast_decision():
    cfg = auv_marl.scenarios.make("consensus_rl", comms=CommsConfig(mode="learned"))
    env = auv_marl.parallel_env(config=cfg)
    expert = ExpertPolicy(env)
    obs, _ = env.reset(seed=0)
    fired = 0
    for _ in range(100):
        stacked = np.stack([obs[a] for a in env.possible_agents])
        action = expert.act(stacked)
        margin = expert.trigger_margin
        np.testing.assert_array_equal(margin > 0, action[:, 5] > 0)
        fired += int((margin > 0).sum())
        obs, *_ = env.step(dict(zip(env.possible_agents, action, strict=True)))
    assert 0 < fired < 100 * cfg.n_agents  # both decisions were met
