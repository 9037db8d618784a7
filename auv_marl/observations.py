"""Decentralised observations: what follower i could know, as one flat float32 vector.

The layout is a sequence of named slices (:class:`ObservationLayout`); each has a
unit and a scale (the vector holds value / scale). ``layout.decode(obs)`` gives
back SI values by name, which is how the analytic policies read observations.
With p = ``position_scale`` (m) and s = ``velocity_scale`` (m/s), generalised
positions are scaled by [p, p, p, 1, 1] and velocities by [s, s, s, 1, 1]
(angles stay in rad, rates in rad/s). tx = hat x - delta (formation offsets).

=====================  =========  ==========================================================
slice                  size       content (SI unit before scaling)
=====================  =========  ==========================================================
own_velocity           5          v_i (m/s, rad/s)
own_attitude           2          [theta_i, psi_i] (rad)
measurement_error      10         [hat x_i - x_i, hat v_i - v_i] (m, rad, m/s, rad/s)
own_drift              5          f(x_i(t - tau), v_i(t - tau)) / u_m (dimensionless)
leader_relative        10         [tx_i - x_0(t), hat v_i - v_0(t)] if pinned, else 0
pinned                 1          c_i
neighbour_relative     10 * d     per in-neighbour slot: [tx_i - tx_j, hat v_i - hat v_j]
neighbour_mask         d          1 for a real in-neighbour, 0 for padding
obstacles              10 * k     per nearest obstacle within sensing range: centre minus own
                                  position (m), its velocity minus own (m/s), its
                                  acceleration / u_m, D_s (m); nearest first
obstacle_mask          k          1 for a real obstacle slot
window                 4          [window active, phase (t mod T) / T, time since own last
                                  broadcast / T, t / max_time]
=====================  =========  ==========================================================

d = the graph's maximum in-degree, k = ``ObstacleConfig.max_observed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from auv_marl.config import EnvConfig
from auv_marl.simulation import TRANSLATION, Simulation

__all__ = ["ObservationBuilder", "ObservationLayout", "Slot", "build_state", "state_size"]


@dataclass(frozen=True)
class Slot:
    """One named slice of the observation vector."""

    name: str
    start: int
    shape: tuple[int, ...]
    unit: str
    scale: np.ndarray
    """Broadcastable to ``shape``: the vector stores value / scale."""
    size: int = field(init=False)
    slice: slice = field(init=False)

    def __post_init__(self) -> None:
        size = int(np.prod(self.shape))
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "slice", slice(self.start, self.start + size))


class ObservationLayout:
    """The named slices of an observation, their units and scales."""

    def __init__(self, config: EnvConfig, max_in_degree: int) -> None:
        p, s = config.position_scale, config.velocity_scale
        u_m = config.dynamics.u_max
        self.position_scale = np.array([p, p, p, 1.0, 1.0])
        self.velocity_scale = np.array([s, s, s, 1.0, 1.0])
        state_scale = np.concatenate([self.position_scale, self.velocity_scale])
        k = config.obstacles.max_observed
        obstacle_scale = np.array([p, p, p, s, s, s, u_m, u_m, u_m, p])
        spec: list[tuple[str, tuple[int, ...], str, np.ndarray]] = [
            ("own_velocity", (5,), "m/s, rad/s", self.velocity_scale),
            ("own_attitude", (2,), "rad", np.ones(2)),
            ("measurement_error", (10,), "m, rad, m/s, rad/s", state_scale),
            ("own_drift", (5,), "m/s^2, rad/s^2", np.full(5, u_m)),
            ("leader_relative", (10,), "m, rad, m/s, rad/s", state_scale),
            ("pinned", (1,), "1", np.ones(1)),
            ("neighbour_relative", (max_in_degree, 10), "m, rad, m/s, rad/s", state_scale),
            ("neighbour_mask", (max_in_degree,), "1", np.ones(1)),
            ("obstacles", (k, 10), "m, m/s, m/s^2, m", obstacle_scale),
            ("obstacle_mask", (k,), "1", np.ones(1)),
            (
                "window",
                (4,),
                "1, 1, periods, 1",
                np.array([1.0, 1.0, config.comms.period, config.max_time]),
            ),
        ]
        self.slots: dict[str, Slot] = {}
        start = 0
        for name, shape, unit, scale in spec:
            slot = Slot(name, start, shape, unit, scale)
            self.slots[name] = slot
            start += slot.size
        self.size = start

    def __getitem__(self, name: str) -> Slot:
        return self.slots[name]

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """SI values by name from observations of shape (..., size)."""
        obs = np.asarray(obs, dtype=float)
        lead = obs.shape[:-1]
        return {
            name: obs[..., slot.slice].reshape(*lead, *slot.shape) * slot.scale
            for name, slot in self.slots.items()
        }

    def describe(self) -> str:
        """A text table of the layout."""
        rows = [f"{'slice':<20} {'indices':<12} {'shape':<10} unit"]
        for slot in self.slots.values():
            span = f"{slot.start}:{slot.start + slot.size}"
            rows.append(f"{slot.name:<20} {span:<12} {slot.shape!s:<10} {slot.unit}")
        return "\n".join(rows)


class ObservationBuilder:
    """Fills observations for a simulation; the constant parts are computed once."""

    def __init__(self, sim: Simulation, layout: ObservationLayout) -> None:
        self.sim = sim
        self.layout = layout
        n = sim.n_agents
        neighbours = sim.graph.neighbours  # (n, d), -1 = padding
        self.valid = neighbours >= 0
        self.safe_neighbours = np.where(self.valid, neighbours, 0)
        self.template = np.zeros((sim.num_envs, n, layout.size))
        self.template[..., layout["pinned"].slice] = sim.pinning[:, None]
        self.template[..., layout["neighbour_mask"].slice] = self.valid.astype(float)
        self.inverse = {name: 1.0 / slot.scale for name, slot in layout.slots.items()}
        self.period = sim.config.comms.period

    def _put(self, out: np.ndarray, name: str, value: np.ndarray) -> None:
        slot = self.layout[name]
        B, n = out.shape[:2]
        out[..., slot.slice] = (value * self.inverse[name]).reshape(B, n, slot.size)

    def build(self) -> np.ndarray:
        """Every follower's observation, (B, n, layout.size) float32."""
        sim, put = self.sim, self._put
        cfg = sim.config
        B, n = sim.num_envs, sim.n_agents
        out = self.template.copy()
        tx = sim.hat_x - sim.offsets
        put(out, "own_velocity", sim.v)
        put(out, "own_attitude", sim.x[..., 3:5])
        put(
            out,
            "measurement_error",
            np.concatenate([sim.hat_x - sim.x, sim.hat_v - sim.v], axis=-1),
        )
        put(out, "own_drift", sim.delayed_drift())
        c = sim.pinning[None, :, None]
        leader_rel = np.concatenate(
            [tx - sim.leader_x[:, None], sim.hat_v - sim.leader_v[:, None]], axis=-1
        )
        put(out, "leader_relative", leader_rel * c)
        safe = self.safe_neighbours
        rel = np.concatenate(
            [tx[:, :, None, :] - tx[:, safe, :], sim.hat_v[:, :, None, :] - sim.hat_v[:, safe, :]],
            axis=-1,
        )
        put(out, "neighbour_relative", rel * self.valid[None, :, :, None])
        k = cfg.obstacles.max_observed
        if k and sim.obstacles.count:
            distances = sim.obstacle_distances  # (B, n, m)
            order = np.argsort(distances, axis=2)[..., :k]
            take = order.shape[-1]
            seen = np.take_along_axis(distances, order, axis=2) < cfg.obstacles.sensing_range
            b_idx = np.arange(B)[:, None, None]
            rel_p = sim.obstacle_positions[b_idx, order] - sim.x[:, :, None, TRANSLATION]
            rel_v = sim.obstacle_velocities[b_idx, order] - sim.v[:, :, None, TRANSLATION]
            acc = sim.obstacle_accelerations[b_idx, order]
            ds = sim.obstacles.safety_distances[b_idx, order][..., None]
            slots = np.zeros((B, n, k, 10))
            slots[:, :, :take] = np.concatenate([rel_p, rel_v, acc, ds], axis=-1) * seen[..., None]
            mask = np.zeros((B, n, k))
            mask[:, :, :take] = seen
            put(out, "obstacles", slots)
            put(out, "obstacle_mask", mask)
        window = out[..., self.layout["window"].slice]
        t = sim.time[:, None]
        window[..., 0] = sim.window_active
        window[..., 1] = (t % self.period) / self.period
        window[..., 2] = (sim.step_index[:, None] - sim.last_broadcast_step) * (
            sim.dt / self.period
        )
        window[..., 3] = t / cfg.max_time
        return out.astype(np.float32)


def state_size(config: EnvConfig) -> int:
    """Length of :func:`build_state`'s vector."""
    return 20 * config.n_agents + 8 + 7 * config.obstacles.count + 2


def build_state(sim: Simulation, layout: ObservationLayout) -> np.ndarray:
    """The global state for centralised critics, (B, state_size) float32.

    Per follower [x_i - delta_i - x_0, v_i - v_0, hat x_i - x_i, hat v_i - v_i] (scaled as
    in the observations), then the leader's [z_0 / p, theta_0, psi_0, v_0 (scaled)], then per
    obstacle [centre - leader position (/ p), velocity (/ s), D_s / p], then
    [phase (t mod T) / T, t / max_time]. Everything is relative to the leader, so the state
    does not grow with the distance travelled.
    """
    cfg = sim.config
    B = sim.num_envs
    ps, vs = layout.position_scale, layout.velocity_scale
    per_agent = np.concatenate(
        [
            (sim.x - sim.offsets - sim.leader_x[:, None]) / ps,
            (sim.v - sim.leader_v[:, None]) / vs,
            (sim.hat_x - sim.x) / ps,
            (sim.hat_v - sim.v) / vs,
        ],
        axis=-1,
    ).reshape(B, -1)
    leader = np.concatenate([sim.leader_x[:, 2:] / ps[2:], sim.leader_v / vs], axis=-1)
    p_scale = cfg.position_scale
    obstacles = np.concatenate(
        [
            (sim.obstacle_positions - sim.leader_x[:, None, :3]) / p_scale,
            sim.obstacle_velocities / cfg.velocity_scale,
            sim.obstacles.safety_distances[..., None] / p_scale,
        ],
        axis=-1,
    ).reshape(B, -1)
    period = cfg.comms.period
    clock = np.stack([(sim.time % period) / period, sim.time / cfg.max_time], axis=-1)
    return np.concatenate([per_agent, leader, obstacles, clock], axis=-1).astype(np.float32)
