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
obstacles              11 * k     per nearest obstacle within sensing range: centre minus own
                                  position (m), its velocity minus own (m/s), its
                                  acceleration / u_m, D_s (m), its acceleration bound
                                  u_mo / u_m; nearest first
obstacle_mask          k          1 for a real obstacle slot
window                 4          [window active, phase (t mod T) / T, time since own last
                                  broadcast / T, t / max_time]
=====================  =========  ==========================================================

d = the graph's maximum in-degree, k = ``ObstacleConfig.max_observed``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from auv_marl.config import EnvConfig
from auv_marl.simulation import TRANSLATION, Simulation

__all__ = [
    "OBSTACLE_FEATURES",
    "ObservationBuilder",
    "ObservationLayout",
    "Slot",
    "build_state",
    "state_size",
]

OBSTACLE_FEATURES = 11
"""Per obstacle slot: relative position (3), relative velocity (3), acceleration (3), D_s, u_mo."""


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
        obstacle_scale = np.array([p, p, p, s, s, s, u_m, u_m, u_m, p, u_m])
        spec: list[tuple[str, tuple[int, ...], str, np.ndarray]] = [
            ("own_velocity", (5,), "m/s, rad/s", self.velocity_scale),
            ("own_attitude", (2,), "rad", np.ones(2)),
            ("measurement_error", (10,), "m, rad, m/s, rad/s", state_scale),
            ("own_drift", (5,), "m/s^2, rad/s^2", np.full(5, u_m)),
            ("leader_relative", (10,), "m, rad, m/s, rad/s", state_scale),
            ("pinned", (1,), "1", np.ones(1)),
            ("neighbour_relative", (max_in_degree, 10), "m, rad, m/s, rad/s", state_scale),
            ("neighbour_mask", (max_in_degree,), "1", np.ones(1)),
            ("obstacles", (k, OBSTACLE_FEATURES), "m, m/s, m/s^2, m, m/s^2", obstacle_scale),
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
        self._scale = np.concatenate(
            [np.broadcast_to(slot.scale, slot.shape).ravel() for slot in self.slots.values()]
        )

    def __getitem__(self, name: str) -> Slot:
        return self.slots[name]

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """SI values by name from observations of shape (..., size)."""
        values = np.asarray(obs, dtype=float) * self._scale  # one product, then views
        lead = values.shape[:-1]
        return {
            name: values[..., slot.slice].reshape(*lead, *slot.shape)
            for name, slot in self.slots.items()
        }

    def describe(self) -> str:
        """A text table of the layout."""
        rows = [f"{'slice':<20} {'indices':<12} {'shape':<10} unit"]
        for slot in self.slots.values():
            span = f"{slot.start}:{slot.start + slot.size}"
            rows.append(f"{slot.name:<20} {span:<12} {slot.shape!s:<10} {slot.unit}")
        return "\n".join(rows)


# The per-agent 5-vectors lead the layout, in this order, so they are written as one block.
_OWN_BLOCK = ("own_velocity", "own_attitude", "measurement_error", "own_drift", "leader_relative")


class ObservationBuilder:
    """Fills observations for a simulation; the constant parts are computed once.

    Written for speed (it runs at every env step): few, large array operations.
    """

    def __init__(self, sim: Simulation, layout: ObservationLayout) -> None:
        self.sim = sim
        self.layout = layout
        n = sim.n_agents
        slots = [layout[name] for name in _OWN_BLOCK]
        assert slots[0].start == 0 and all(
            a.start + a.size == b.start for a, b in itertools.pairwise(slots)
        ), "the own block must be contiguous at the front of the layout"
        self.own_block = slice(0, slots[-1].start + slots[-1].size)
        # 1 / scale per entry of the own block; the leader part is zero for unpinned followers.
        inverse = np.concatenate([np.broadcast_to(1.0 / s.scale, s.shape).ravel() for s in slots])
        self.own_inverse = np.tile(inverse, (n, 1))
        self.own_inverse[:, layout["leader_relative"].slice] *= sim.pinning[:, None]
        neighbours = sim.graph.neighbours  # (n, d), -1 = padding
        valid = neighbours >= 0
        self.safe_neighbours = np.where(valid, neighbours, 0)
        nb = layout["neighbour_relative"]
        self.neighbour_slice = nb.slice
        self.neighbour_inverse = valid[:, :, None] / nb.scale  # (n, d, 10), zero for padding
        ob = layout["obstacles"]
        self.obstacle_slice, self.obstacle_inverse = ob.slice, 1.0 / ob.scale
        self.mask_slice = layout["obstacle_mask"].slice
        self.window_slice = layout["window"].slice
        self.template = np.zeros((sim.num_envs, n, layout.size))
        self.template[..., layout["pinned"].slice] = sim.pinning[:, None]
        self.template[..., layout["neighbour_mask"].slice] = valid.astype(float)
        self._env_index = np.arange(sim.num_envs)[:, None, None]
        self._agent_index = np.arange(n)[None, :, None]
        self.period = sim.config.comms.period
        self.max_observed = sim.config.obstacles.max_observed
        self.sensing_range = sim.config.obstacles.sensing_range

    def build(self) -> np.ndarray:
        """Every follower's observation, (B, n, layout.size) float32."""
        sim = self.sim
        B, n = sim.num_envs, sim.n_agents
        out = self.template.copy()
        broadcast = sim.hat_z - sim.offsets_z  # [hat x - delta, hat v], (B, n, 10)
        own = np.concatenate(
            [
                sim.v,
                sim.x[..., 3:5],
                sim.hat_z - sim.z,  # measurement errors [e_x, e_v]
                sim.delayed_drift(),
                broadcast - sim.leader_z[:, None],
            ],
            axis=-1,
        )
        out[..., self.own_block] = own * self.own_inverse
        relative = broadcast[:, :, None, :] - broadcast[:, self.safe_neighbours, :]
        out[..., self.neighbour_slice] = (relative * self.neighbour_inverse).reshape(B, n, -1)
        k = self.max_observed
        if k and sim.obstacles.count:
            self._put_obstacles(out, k)
        window = out[..., self.window_slice]
        t = sim.time[:, None]
        window[..., 0] = sim.window_active
        window[..., 1] = (t % self.period) / self.period
        window[..., 2] = (sim.step_index[:, None] - sim.last_broadcast_step) * (
            sim.dt / self.period
        )
        window[..., 3] = t / sim.config.max_time
        return out.astype(np.float32)

    def _put_obstacles(self, out: np.ndarray, k: int) -> None:
        sim = self.sim
        B, n = sim.num_envs, sim.n_agents
        features = np.concatenate(
            [
                sim.obstacle_positions,
                sim.obstacle_velocities,
                sim.obstacle_accelerations,
                sim.obstacles.safety_distances[..., None],
                sim.obstacles.acceleration_bounds[..., None],
            ],
            axis=-1,
        )  # (B, m, OBSTACLE_FEATURES)
        distances = sim.obstacle_distances  # (B, n, m)
        order = np.argsort(distances, axis=2)[..., :k]
        take = order.shape[-1]
        seen = distances[self._env_index, self._agent_index, order] < self.sensing_range
        picked = features[self._env_index, order]  # (B, n, take, OBSTACLE_FEATURES)
        picked[..., :3] -= sim.x[:, :, None, TRANSLATION]
        picked[..., 3:6] -= sim.v[:, :, None, TRANSLATION]
        picked *= seen[..., None] * self.obstacle_inverse
        block = out[..., self.obstacle_slice].reshape(B, n, k, OBSTACLE_FEATURES)
        block[:, :, :take] = picked
        out[..., self.obstacle_slice] = block.reshape(B, n, -1)
        out[..., self.mask_slice.start : self.mask_slice.start + take] = seen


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
