"""A 3-D view of the AUVs, the leader, the obstacles and the communication links.

``rgb_array`` draws off-screen with matplotlib's Agg canvas (no display needed);
``human`` draws into a pyplot window and lets its event loop run briefly.
Depth z points down (the marine convention), so the z axis is inverted.

The view is fixed for the episode (frames of a video do not rescale): set at the
first frame to the leader's whole path, the followers and the obstacles' spheres
(moving ones over the whole episode), with the same scale on every axis. A follower
far off the leader's path can leave it. A legend names the markers and the link styles.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from auv_marl.config import EnvConfig
from auv_marl.plots import equal_axes_3d, sphere_points
from auv_marl.simulation import Snapshot
from auv_marl.topology import Graph
from auv_marl.trajectories import Trajectory

__all__ = ["Renderer"]

_SPHERE_U, _SPHERE_V = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
_UNIT_SPHERE = np.stack(
    [
        np.cos(_SPHERE_U) * np.sin(_SPHERE_V),
        np.sin(_SPHERE_U) * np.sin(_SPHERE_V),
        np.cos(_SPHERE_V),
    ]
)


class Renderer:
    """Draws frames of one env; reuse one per env (the figure is kept between frames)."""

    def __init__(
        self, config: EnvConfig, graph: Graph, human: bool = False, size: int = 480
    ) -> None:
        self.config = config
        self.graph = graph
        self.human = human
        grid = np.linspace(0.0, config.max_time, 400)
        self.leader_path = Trajectory(config.trajectory).translational(grid)[0]
        dpi = 80
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.figure = plt.figure(figsize=(size / dpi, size / dpi), dpi=dpi)
        else:
            self.figure = Figure(figsize=(size / dpi, size / dpi), dpi=dpi)
            FigureCanvasAgg(self.figure)
        self.axes = self.figure.add_subplot(projection="3d")
        self._colors = [f"C{i % 10}" for i in range(config.n_agents)]
        self._view: np.ndarray | None = None  # (k, 3) points the fixed view must hold
        self._legend = self._legend_handles()

    def _legend_handles(self) -> list[Line2D]:
        n = self.config.n_agents
        followers = (
            [
                Line2D([], [], color=c, marker="o", ls="-", lw=1.0, label=f"AUV {i + 1}")
                for i, c in enumerate(self._colors)
            ]
            if n <= 6
            else [Line2D([], [], color="C0", marker="o", ls="-", lw=1.0, label=f"{n} AUVs")]
        )
        return [
            Line2D([], [], color="k", marker="*", ls="", markersize=9, label="leader"),
            Line2D([], [], color="0.6", ls="--", lw=0.8, label="leader path"),
            *followers,
            Line2D([], [], color="C0", lw=1.5, label="link, broadcast this step"),
            Line2D([], [], color="0.8", lw=0.5, label="link, silent"),
            Line2D([], [], color="tab:red", lw=0.6, label="obstacle (D_s sphere)"),
        ]

    def new_episode(self) -> None:
        """Fix the view anew at the next frame (obstacles and start may have moved)."""
        self._view = None

    def _fix_view(self, snap: Snapshot, obstacle_sweep: np.ndarray | None) -> None:
        """The episode's view: the whole leader path, the followers, the obstacles (at
        every instant of ``obstacle_sweep`` if given)."""
        radii = np.asarray(snap.safety_distances)
        centres = np.asarray(snap.obstacle_positions)
        if obstacle_sweep is not None and len(obstacle_sweep):
            centres = np.concatenate([centres[None], np.asarray(obstacle_sweep)]).reshape(-1, 3)
            radii = np.tile(radii, len(obstacle_sweep) + 1)
        self._view = np.vstack(
            [self.leader_path[:, :3], snap.positions[:, :3], sphere_points(centres, radii)]
        )

    @property
    def needs_view(self) -> bool:
        """The next frame fixes the episode's view (the first frame of an episode)."""
        return self._view is None

    def draw(
        self,
        snap: Snapshot,
        trail: np.ndarray,
        broadcast: np.ndarray,
        obstacle_sweep: np.ndarray | None = None,
    ) -> np.ndarray:
        """Draw a frame.

        Args:
            snap: the current state.
            trail: (T, n, 3) past positions of the followers, m.
            broadcast: (n,) which followers broadcast during the last step.
            obstacle_sweep: (k, m, 3) the obstacles' centres at k instants of the episode,
                m, for moving obstacles: the view fixed at the first frame holds them all.

        Returns:
            (H, W, 3) uint8 image.
        """
        ax = self.axes
        ax.cla()
        if self._view is None:
            self._fix_view(snap, obstacle_sweep)
        path = self.leader_path
        ax.plot(
            path[:, 0], path[:, 1], path[:, 2], color="0.6", lw=0.8, ls="--", label="leader path"
        )
        lead = snap.leader_position
        ax.scatter(*lead, color="k", marker="*", s=80, label="leader")
        for i in range(trail.shape[1]):
            ax.plot(trail[:, i, 0], trail[:, i, 1], trail[:, i, 2], color=self._colors[i], lw=1.0)
        pos = snap.positions
        ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], c=self._colors, s=25, depthshade=False)
        # Links j -> i: grey when silent, coloured when j broadcast this step.
        for i, j in zip(*np.nonzero(self.graph.adjacency), strict=True):
            style = (
                {"color": self._colors[j], "lw": 1.5}
                if broadcast[j]
                else {"color": "0.8", "lw": 0.5}
            )
            ax.plot(*np.stack([pos[j], pos[i]]).T, **style)
        for k in np.flatnonzero(self.graph.pinning):
            ax.plot(*np.stack([lead, pos[k]]).T, color="k", lw=0.4, ls=":")
        for centre, radius in zip(snap.obstacle_positions, snap.safety_distances, strict=True):
            sphere = centre[:, None, None] + radius * _UNIT_SPHERE
            ax.plot_wireframe(*sphere, color="tab:red", lw=0.4, alpha=0.6)
        assert self._view is not None
        equal_axes_3d(ax, self._view, margin=0.1)
        ax.legend(handles=self._legend, loc="upper left", fontsize=7, framealpha=0.7)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m, down)")
        ax.set_title(f"t = {snap.time:6.2f} s   broadcasts: {int(snap.trigger_counts.sum())}")
        self.figure.canvas.draw()
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(1e-3)
        buffer = np.asarray(self.figure.canvas.buffer_rgba())  # type: ignore[attr-defined]
        return buffer[..., :3].copy()

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
