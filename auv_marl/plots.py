"""Figures of a recorded run (PNG), drawn off-screen with matplotlib's Agg canvas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from auv_marl.rollout import Run
from auv_marl.runs import atomic_path

__all__ = [
    "equal_axes_3d",
    "plot_obstacle_distances",
    "plot_positions",
    "plot_rates",
    "plot_trajectories_3d",
    "plot_trigger",
    "plot_trigger_timeline",
    "save_run_figures",
    "trajectories_figure",
]

POSITION_LABELS = ("x (m)", "y (m)", "z (m)", "theta (rad)", "psi (rad)")
RATE_LABELS = ("u (m/s)", "v (m/s)", "w (m/s)", "q (rad/s)", "r (rad/s)")


def _save(figure: Figure, path: Path) -> Path:
    FigureCanvasAgg(figure)
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110)
    return path


def equal_axes_3d(ax: Any, points: np.ndarray, margin: float = 0.05) -> None:
    """Give a 3-D axes the same scale on x, y and z (a sphere looks round), around ``points``.

    Args:
        ax: a matplotlib 3-D axes.
        points: (k, 3) positions that must be in view, m (nan rows ignored).
        margin: extra room on each side, as a fraction of the largest span.

    The three limits get the largest span of the points (a cube), and the box aspect is
    1:1:1, so a metre is as long on every axis. Depth z points down (inverted).
    """
    finite = points[np.isfinite(points).all(axis=1)]
    low, high = (finite.min(axis=0), finite.max(axis=0)) if len(finite) else (-1.0, 1.0)
    centre = (np.asarray(low) + np.asarray(high)) / 2.0
    half = max(float(np.max(np.asarray(high) - np.asarray(low))) / 2.0, 1.0) * (1.0 + margin)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] + half, centre[2] - half)  # depth down
    ax.set_box_aspect((1.0, 1.0, 1.0))


def sphere_points(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(2 k * 3, 3) the extreme points of k spheres on each axis (for the view's bounds)."""
    if len(centres) == 0:
        return np.empty((0, 3))
    offsets = np.vstack([np.eye(3), -np.eye(3)])  # (6, 3)
    return (centres[:, None, :] + radii[:, None, None] * offsets[None]).reshape(-1, 3)


def plot_trajectories_3d(
    run: Run, path: Path, obstacle_positions: np.ndarray | None = None
) -> Path:
    """Save :func:`trajectories_figure` to ``path``."""
    return _save(trajectories_figure(run, obstacle_positions), path)


def trajectories_figure(run: Run, obstacle_positions: np.ndarray | None = None) -> Figure:
    """3-D paths of the followers and the leader (depth down, equal scale on every axis),
    with the obstacles' D_s spheres (``obstacle_positions`` (m, 3), m) and a red cross
    where a follower collided."""
    figure = Figure(figsize=(7, 6.5))
    ax = figure.add_subplot(projection="3d")
    lead = run.leader_states
    ax.plot(lead[:, 0], lead[:, 1], lead[:, 2], "k--", lw=1.5, label="leader")
    for i in range(run.states.shape[1]):
        s = run.states[:, i]
        ax.plot(s[:, 0], s[:, 1], s[:, 2], lw=1.0, label=f"AUV {i + 1}")
    bounds = [lead[:, :3], run.states[:, :, :3].reshape(-1, 3)]
    if obstacle_positions is not None and len(obstacle_positions):
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 20), np.linspace(0, np.pi, 10))
        for centre, radius in zip(obstacle_positions, run.safety_distances, strict=True):
            ax.plot_wireframe(
                centre[0] + radius * np.cos(u) * np.sin(v),
                centre[1] + radius * np.sin(u) * np.sin(v),
                centre[2] + radius * np.cos(v),
                color="tab:red",
                lw=0.4,
                alpha=0.5,
            )
        # a solid proxy: the wireframe's own thin, faint line is hard to see in the legend
        ax.plot([], [], color="tab:red", lw=1.5, label="obstacle (D_s)")
        bounds.append(sphere_points(np.asarray(obstacle_positions), run.safety_distances))
    hit_times, hit_agents = np.nonzero(run.collisions)
    if len(hit_times):
        where = run.states[hit_times, hit_agents, :3]
        ax.scatter(
            where[:, 0], where[:, 1], where[:, 2], marker="X", s=70, color="red",
            edgecolors="black", depthshade=False, zorder=5, label="collision",
        )  # fmt: skip
    equal_axes_3d(ax, np.vstack(bounds))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m, down)")
    ax.legend(loc="upper left", fontsize=8)
    title = "Trajectories"
    if len(hit_times):
        title += f" - collision at t = {run.times[hit_times[0]]:.2f} s"
    ax.set_title(title)
    return figure


def _plot_states(
    run: Run,
    values: np.ndarray,
    leader: np.ndarray,
    labels: tuple[str, ...],
    path: Path,
    title: str,
) -> Path:
    figure = Figure(figsize=(11, 9))
    axes = figure.subplots(5, 1, sharex=True)
    for k, ax in enumerate(axes):
        for i in range(values.shape[1]):
            ax.plot(run.times, values[:, i, k], lw=0.9, label=f"AUV {i + 1}")
        ax.plot(run.times, leader[:, k], "k--", lw=1.2, label="leader")
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=values.shape[1] + 1, fontsize=8, loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    figure.tight_layout()
    return _save(figure, path)


def plot_positions(run: Run, path: Path) -> Path:
    """The five position states of every follower and the leader over time."""
    return _plot_states(
        run, run.states, run.leader_states, POSITION_LABELS, path, "Position states"
    )


def plot_rates(run: Run, path: Path) -> Path:
    """The five velocity states of every follower and the leader over time."""
    return _plot_states(run, run.rates, run.leader_rates, RATE_LABELS, path, "Velocity states")


def save_run_figures(
    run: Run, out: Path, obstacle_positions: np.ndarray | None = None
) -> list[Path]:
    """Write trajectories_3d.png, positions.png and rates.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_trajectories_3d(run, out / "trajectories_3d.png", obstacle_positions),
        plot_positions(run, out / "positions.png"),
        plot_rates(run, out / "rates.png"),
    ]


def plot_trigger(run: Run, beta1: float, path: Path, until: float | None = None) -> Path:
    """Per follower: the measurement error ||e_i||^2 against the trigger's bound
    beta_1 Theta_i + (beta_2 / divisor) exp(-sigma t) + epsilon of (28), with the broadcast
    instants."""
    n = run.states.shape[1]
    last = len(run.times) if until is None else int(np.searchsorted(run.times, until + 1e-9))
    t = run.times[:last]
    figure = Figure(figsize=(11, 2.0 * n + 1))
    axes = figure.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for i, ax in enumerate(axes):
        error = run.trigger_error_sq[:last, i]
        bound = beta1 * run.trigger_theta[:last, i] + run.trigger_threshold[:last, i]
        ax.semilogy(t, np.maximum(error, 1e-12), lw=0.7, label="||e||^2 (measurement error)")
        ax.semilogy(t, bound, "k", lw=1.0, label="beta_1 Theta + threshold")
        fired = t[run.triggered[:last, i]]
        ax.plot(
            fired,
            np.full(fired.shape, bound.max() * 2),
            "|",
            color="tab:red",
            ms=6,
            label="broadcasts",
        )
        ax.set_ylabel(f"AUV {i + 1}")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=3, fontsize=8, loc="lower left")
    axes[0].set_title("Event trigger (28): measurement error against the threshold")
    axes[-1].set_xlabel("t (s)")
    figure.tight_layout()
    return _save(figure, path)


def plot_obstacle_distances(run: Run, path: Path) -> Path:
    """Each follower's distance to each obstacle centre over time, with the D_s lines."""
    n, m = run.obstacle_distances.shape[1:]
    figure = Figure(figsize=(11, 2.0 * m + 1))
    axes = figure.subplots(m, 1, sharex=True, squeeze=False)[:, 0]
    for o, ax in enumerate(axes):
        for i in range(n):
            ax.plot(run.times, run.obstacle_distances[:, i, o], lw=0.9, label=f"AUV {i + 1}")
        ax.axhline(run.safety_distances[o], color="tab:red", ls="--", lw=1.0, label="D_s")
        ax.set_ylim(0, max(4 * run.safety_distances[o], 1.0))
        ax.set_ylabel(f"obstacle {o + 1} (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=n + 1, fontsize=8, loc="upper right")
    axes[0].set_title("Distance to obstacle centres")
    axes[-1].set_xlabel("t (s)")
    figure.tight_layout()
    return _save(figure, path)


def plot_trigger_timeline(timelines: dict[str, Any], dt: float, path: Path) -> Path:
    """The trigger over time from :func:`auv_marl.reproduction.timeline`'s figures of the
    nominal and the CBF-QP runs: broadcasts per AUV per second in each bin (all, and the
    forced window-start samples), and the nominal run's shortest triggered gap per bin
    beside the paper's lower bound and the physics step."""
    figure = Figure(figsize=(10, 6.5))
    top, bottom = figure.subplots(2, 1, sharex=True)
    for name, style in (("nominal", "tab:blue"), ("cbf", "tab:orange")):
        bins = timelines[name]["bins"]
        edges = np.asarray(bins["edges"])
        label = "nominal (no obstacles)" if name == "nominal" else "CBF-QP (paper's obstacles)"
        top.stairs(bins["rate"], edges, baseline=None, color=style, lw=1.6, label=f"{label}: all")
        top.stairs(bins["triggered_rate"], edges, baseline=None, color=style, lw=1.0, ls="--",
                   label=f"{label}: triggered")  # fmt: skip
    forced = timelines["nominal"]["bins"]["forced_rate"]
    top.stairs(forced, edges, baseline=None, color="k", lw=1.0, ls=":",
               label="forced window-start samples (both)")  # fmt: skip
    top.set_yscale("log")
    top.set_ylabel("broadcasts / AUV / s")
    top.grid(alpha=0.3, which="both")
    top.legend(fontsize=8)
    top.set_title("The trigger (28) over the run: beta_2 / n exp(-sigma t) decays by e^-12")
    nominal = timelines["nominal"]["bins"]
    gap = np.asarray(nominal["min_triggered_gap"], dtype=float)
    bound = np.asarray(nominal["min_bound"], dtype=float)
    bottom.stairs(gap, edges, baseline=None, color="tab:blue", lw=1.6,
                  label="shortest triggered gap (nominal)")  # fmt: skip
    bottom.stairs(bound, edges, baseline=None, color="tab:green", lw=1.6,
                  label="paper's lower bound (smallest in the bin)")  # fmt: skip
    bottom.axhline(dt, color="tab:red", ls="--", lw=1.0, label=f"physics step h = {dt:g} s")
    bottom.set_yscale("log")
    bottom.set_ylabel("inter-event time (s)")
    bottom.set_xlabel("t (s)")
    bottom.grid(alpha=0.3, which="both")
    bottom.legend(fontsize=8)
    figure.tight_layout()
    return _save(figure, path)
