"""Leader trajectories: derivatives consistent with positions, yaw continuous, the paper's helix."""

import numpy as np
import pytest

from auv_marl.config import TrajectoryConfig
from auv_marl.trajectories import Trajectory

KINDS = [
    TrajectoryConfig(kind="helix"),
    TrajectoryConfig(kind="transect", heading=0.7, climb_rate=0.1),
    TrajectoryConfig(kind="lawnmower", radius=80.0, lane_spacing=30.0, speed=3.0, heading=0.3),
    TrajectoryConfig(kind="figure_eight", radius=100.0, period=120.0),
]


@pytest.mark.parametrize("config", KINDS, ids=lambda c: c.kind)
def test_rates_are_the_derivatives(config):
    traj = Trajectory(config)
    t = np.linspace(0.5, 200.0, 4001)
    h = 1e-5
    now = traj.leader_state(t)
    ahead, behind = traj.leader_state(t + h), traj.leader_state(t - h)
    fd_velocity = (ahead.position - behind.position) / (2 * h)
    fd_acceleration = (ahead.velocity - behind.velocity) / (2 * h)
    # lawnmower joints have jumps in acceleration: compare away from them
    smooth = np.all(np.abs(ahead.acceleration - behind.acceleration) < 1e-3, axis=-1)
    np.testing.assert_allclose(fd_velocity, now.velocity, atol=1e-5)
    np.testing.assert_allclose(fd_acceleration[smooth], now.acceleration[smooth], atol=1e-4)
    assert smooth.mean() > 0.9


@pytest.mark.parametrize("config", KINDS, ids=lambda c: c.kind)
def test_yaw_is_continuous_and_follows_velocity(config):
    state = Trajectory(config).leader_state(np.linspace(0.0, 400.0, 40001))
    psi, theta = state.position[:, 4], state.position[:, 3]
    assert np.max(np.abs(np.diff(psi))) < 0.05
    v = state.velocity[:, :3]
    np.testing.assert_allclose(np.cos(psi), v[:, 0] / np.hypot(v[:, 0], v[:, 1]), atol=1e-9)
    np.testing.assert_allclose(np.sin(psi), v[:, 1] / np.hypot(v[:, 0], v[:, 1]), atol=1e-9)
    np.testing.assert_allclose(np.tan(theta), -v[:, 2] / np.hypot(v[:, 0], v[:, 1]), atol=1e-9)


def test_paper_helix_values():
    traj = Trajectory(TrajectoryConfig())
    state = traj.leader_state(np.array([0.0, 125.0]))
    np.testing.assert_allclose(state.position[0, :3], [320.0, 0.0, 10.0], atol=1e-12)
    np.testing.assert_allclose(state.position[1, :3], [0.0, 320.0, 17.5], atol=1e-9)
    speed = 320 * 2 * np.pi / 500
    np.testing.assert_allclose(state.velocity[0, :3], [0.0, speed, 0.06], atol=1e-12)
    np.testing.assert_allclose(state.position[0, 4], np.pi / 2)
    np.testing.assert_allclose(state.velocity[:, 4], 2 * np.pi / 500, rtol=1e-9)
    # descending at 0.06 m/s (z down): nose slightly down
    np.testing.assert_allclose(state.position[:, 3], -np.arctan2(0.06, speed), rtol=1e-9)


def test_scalar_and_array_times_agree():
    traj = Trajectory(TrajectoryConfig(kind="lawnmower"))
    many = traj.leader_state(np.array([3.0, 77.0]))
    one = traj.leader_state(77.0)
    np.testing.assert_allclose(one.position, many.position[1])
