"""The figures people look at: the 3-D plots and the rendered frames have the same scale
on every axis (a sphere looks round), a legend, collision markers, and a view that stays
fixed through an episode (a video does not rescale)."""

import numpy as np
import pytest

import auv_marl
from auv_marl.cli import main as cli_main
from auv_marl.plots import trajectories_figure
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.rollout import rollout


def _scales(ax) -> np.ndarray:
    """Metres per unit of box length on x, y and z (equal: the same scale)."""
    spans = np.array(
        [
            abs(np.subtract(*ax.get_xlim())),
            abs(np.subtract(*ax.get_ylim())),
            abs(np.subtract(*ax.get_zlim())),
        ]
    )
    return spans / np.asarray(ax.get_box_aspect())


def _assert_equal_axes(ax) -> None:
    scales = _scales(ax)
    assert scales.max() / scales.min() - 1.0 < 0.01, scales


def _labels(ax) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None
    return [text.get_text() for text in legend.get_texts()]


@pytest.mark.parametrize("scenario", ["paper", "obstacles_rl", "dense_swarm"])
def test_the_trajectory_plot_has_equal_axes_holding_every_path_and_obstacle(scenario):
    env = auv_marl.parallel_env(scenario)
    run = rollout(env, ExpertPolicy(env), seed=0, max_steps=60)
    obstacles = env.snapshot().obstacle_positions
    ax = trajectories_figure(run, obstacles).axes[0]
    _assert_equal_axes(ax)
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    z0, z1 = sorted(ax.get_zlim())
    points = np.vstack([run.states[:, :, :3].reshape(-1, 3), run.leader_states[:, :3]])
    assert (points[:, 0] >= x0).all() and (points[:, 0] <= x1).all()
    assert (points[:, 1] >= y0).all() and (points[:, 1] <= y1).all()
    assert (points[:, 2] >= z0).all() and (points[:, 2] <= z1).all()
    assert ax.zaxis_inverted()  # depth down
    labels = _labels(ax)
    assert "leader" in labels and "AUV 1" in labels
    assert ("obstacle (D_s)" in labels) == bool(len(obstacles))
    assert "collision" not in labels


def test_a_collision_is_marked_where_and_when_it_happened():
    env = auv_marl.parallel_env("obstacles_rl")
    run = rollout(env, NominalIETPolicy(env), seed=0)  # no barrier: it hits an obstacle
    assert run.collided and run.collisions.any()
    ax = trajectories_figure(run, env.snapshot().obstacle_positions).axes[0]
    assert "collision" in _labels(ax)
    first = run.times[np.nonzero(run.collisions)[0][0]]
    assert f"collision at t = {first:.2f} s" in ax.get_title()


def test_auv_marl_run_marks_the_collision_and_says_so(tmp_path, capsys):
    assert cli_main(["run", "--scenario", "obstacles_rl", "--policy", "nominal",
                     "--out", str(tmp_path)]) == 0  # fmt: skip
    assert "COLLISION" in capsys.readouterr().out
    assert (tmp_path / "trajectories_3d.png").stat().st_size > 10_000


@pytest.mark.parametrize("scenario", ["paper", "moving_obstacles"])
def test_rendered_frames_keep_one_view_one_size_and_a_legend(scenario):
    env = auv_marl.parallel_env(scenario, render_mode="rgb_array")
    policy = ExpertPolicy(env)
    obs, _ = env.reset(seed=0)
    frames, limits = [], []
    for step in range(40):
        if step % 10 == 0:
            frames.append(env.render())
            ax = env._renderer.axes
            limits.append((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()))
            _assert_equal_axes(ax)
            labels = _labels(ax)
            assert {"leader", "leader path", "obstacle (D_s sphere)"} <= set(labels)
        obs, *_ = env.step(policy(obs))
    assert len({frame.shape for frame in frames}) == 1
    assert all(np.allclose(limit, limits[0]) for limit in limits)  # no rescaling
    assert not np.array_equal(frames[0], frames[-1])  # but the AUVs moved
    env.close()


def test_each_episode_gets_its_own_view_holding_its_obstacles():
    """random_field draws other obstacles each episode: the view is fixed anew at reset."""
    env = auv_marl.parallel_env("random_field", render_mode="rgb_array")
    views = []
    for seed in (0, 1):
        env.reset(seed=seed)
        env.render()
        ax = env._renderer.axes
        _assert_equal_axes(ax)
        low = np.array([min(ax.get_xlim()), min(ax.get_ylim()), min(ax.get_zlim())])
        high = np.array([max(ax.get_xlim()), max(ax.get_ylim()), max(ax.get_zlim())])
        snap = env.snapshot()
        for centre, radius in zip(snap.obstacle_positions, snap.safety_distances, strict=True):
            assert (centre - radius >= low - 1e-9).all() and (centre + radius <= high + 1e-9).all()
        views.append((low, high))
    assert not np.allclose(views[0][0], views[1][0])
    env.close()


def test_the_view_holds_a_moving_obstacle_over_the_whole_episode():
    env = auv_marl.parallel_env("moving_obstacles", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    ax = env._renderer.axes
    low = np.array([min(ax.get_xlim()), min(ax.get_ylim()), min(ax.get_zlim())])
    high = np.array([max(ax.get_xlim()), max(ax.get_ylim()), max(ax.get_zlim())])
    field = env.simulation.obstacles
    for t in np.linspace(0.0, env.config.max_time, 7):
        centres = field.state(np.full(field.num_envs, t)).positions[0]
        assert (centres >= low).all() and (centres <= high).all(), t
    env.close()
