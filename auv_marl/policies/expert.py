"""The expert baseline: the nominal IET controller (27) filtered by the CBF-QP (75)-(78).

Per agent, the QP takes the nominal control as the controller computes it,
unsaturated (the paper's u_bar), and changes only its translational part; the
attitude part is passed on and saturated by the action bound. Obstacles come
from the agent's own observation (the nearest ``max_observed`` within sensing
range, their velocity, acceleration and bounds) and the drift f from its own
delayed state, so the expert competes on the information a learned policy has.
With ``CBFConfig.sampled_data`` its rows carry the sampled-data condition and its
input box the velocity bound, as the shield's do (:mod:`auv_marl.barrier`); at the
paper's parameters neither binds, so it is the paper's controller.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from auv_marl._jit import njit
from auv_marl.barrier import (
    NO_HOLD,
    BarrierRows,
    HoldModel,
    barrier_row,
    empty_rows,
    guarantee_problems,
    hold_tuple,
)
from auv_marl.config import CBFConfig
from auv_marl.filter import STATUSES, FilterResult, QPFilter
from auv_marl.observations import OBSTACLE_FEATURES
from auv_marl.policies.nominal import PAPER_GAIN, NominalIETPolicy
from auv_marl.shield import input_box

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv
    from auv_marl.observations import ObservationLayout

__all__ = ["ExpertPolicy", "rows_from_observations", "rows_from_values"]


@njit
def _observed_rows(
    values: np.ndarray,
    velocity_start: int,
    drift_start: int,
    obstacle_start: int,
    mask_start: int,
    slots: int,
    u_max: float,
    alpha: float,
    hold: tuple[float, float, float, float],
    G: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    clearance: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
    g_safe: np.ndarray,
) -> None:
    """(77) per agent and observed obstacle slot, from observations in SI units (n, size).

    The agent sits at the origin of its relative frame: dp = -(observed centre),
    dv = own velocity - (observed relative velocity + own velocity), and the relative
    drift is its own f_T minus the obstacle's acceleration; a = u_m + u_mo. The
    observation holds no speed bound, so the sampled-data braking takes v_mo = 0.
    """
    dp = np.empty(3)
    dv = np.empty(3)
    relative_drift = np.empty(3)
    for i in range(values.shape[0]):
        row = values[i]
        for slot in range(slots):
            base = obstacle_start + OBSTACLE_FEATURES * slot
            for k in range(3):
                own = row[velocity_start + k]
                dp[k] = 0.0 - row[base + k]
                dv[k] = own - (row[base + 3 + k] + own)
                relative_drift[k] = row[drift_start + k] - row[base + 6 + k]
            barrier_row(
                dp, dv, relative_drift, row[base + 9], u_max + row[base + 10], 0.0, 1.0,
                alpha, u_max, row[mask_start + slot] > 0.5, 1.0, hold, i, slot,
                G, g, h, clearance, valid, inside, direction, g_safe,
            )  # fmt: skip


def rows_from_values(
    layout: ObservationLayout,
    values: np.ndarray,
    u_max: float,
    alpha: float,
    hold: HoldModel | None = None,
) -> BarrierRows:
    """:func:`rows_from_observations` from observations already in SI units (``layout.si``)."""
    return _rows_at(
        np.ascontiguousarray(values, dtype=float), _offsets(layout), u_max, alpha, hold_tuple(hold)
    )


def _rows_at(
    values: np.ndarray,
    offsets: tuple[int, int, int, int, int],
    u_max: float,
    alpha: float,
    hold: tuple[float, float, float, float] = NO_HOLD,
) -> BarrierRows:
    rows = empty_rows(values.shape[0], offsets[-1])
    _observed_rows(values, *offsets, float(u_max), float(alpha), hold, *rows)
    return rows


def _offsets(layout: ObservationLayout) -> tuple[int, int, int, int, int]:
    """Where :func:`_observed_rows` reads: own velocity, own drift, obstacles, mask, slots."""
    return (
        layout["own_velocity"].start,
        layout["own_drift"].start,
        layout["obstacles"].start,
        layout["obstacle_mask"].start,
        layout["obstacle_mask"].size,
    )


def rows_from_observations(
    layout: ObservationLayout,
    obs: np.ndarray,
    u_max: float,
    alpha: float,
    hold: HoldModel | None = None,
) -> BarrierRows:
    """The barrier rows (77) of each agent from its observation (n, size).

    Positions are relative, so the agent sits at the origin and each obstacle at
    its observed relative centre; velocities are made absolute with the own velocity.
    ``hold`` adds the sampled-data condition (:mod:`auv_marl.barrier`).
    """
    return rows_from_values(layout, layout.si(obs), u_max, alpha, hold)


class ExpertPolicy:
    """IET consensus + CBF-QP, acting from each agent's observation alone.

    ``policy(obs)`` maps the observation dict to the action dict.
    ``policy.last_result`` holds the filter's result of the latest call
    (statuses, corrections), and ``policy.status_counts`` the counts of each
    status since construction.

    Args:
        env: the environment (layout, bounds, gains are read from it).
        gain: the diagonal of K in (27).
        cbf: the filter's settings (default: ``env.config.cbf``).
    """

    def __init__(
        self, env: MultiAUVEnv, gain: tuple[float, ...] = PAPER_GAIN, cbf: CBFConfig | None = None
    ) -> None:
        self.nominal = NominalIETPolicy(env, gain)
        self.layout = env.observation_layout
        self.agents = list(env.possible_agents)
        self.cbf = cbf if cbf is not None else env.config.cbf
        dynamics = env.config.dynamics
        self.u_max, self._v_max, self._dt = dynamics.u_max, dynamics.v_max, dynamics.dt
        self.qp = QPFilter(self.u_max, self.cbf)
        self.hold = HoldModel.from_config(env.config, self.cbf) if self.cbf.sampled_data else None
        self._hold = hold_tuple(self.hold)
        problems = guarantee_problems(env.config, self.cbf) if self.cbf.sampled_data else []
        if problems:
            warnings.warn(
                "ExpertPolicy: no filter can guarantee D_s here (" + "; ".join(problems) + ")",
                stacklevel=2,
            )
        self.last_result: FilterResult | None = None
        self.status_counts = dict.fromkeys(STATUSES, 0)
        self._offsets = _offsets(self.layout)
        self._velocity = self.layout["own_velocity"].slice.start
        self._drift = self.layout["own_drift"].slice.start

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for the stacked observations of all agents (n, size) -> (n, action_dim)."""
        values = self.layout.si(obs)
        u, fire = self.nominal.control_and_trigger_values(values)
        rows = _rows_at(values, self._offsets, self.u_max, self.cbf.alpha, self._hold)
        lower = upper = None
        if self.hold is not None:
            v, f = self._velocity, self._drift
            lower, upper = input_box(
                values[:, v : v + 3], values[:, f : f + 3], self.u_max, self._v_max, self._dt
            )
        result = self.qp.filter(u[:, :3], rows, lower, upper)
        self.last_result = result
        for code in result.status.tolist():
            self.status_counts[STATUSES[code]] += 1
        u[:, :3] = result.u  # u is this call's own array
        return self.nominal.to_action(u, fire)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = [a for a in self.agents if a in observations]
        if len(agents) != len(self.agents):
            missing = [a for a in self.agents if a not in observations]
            raise ValueError(f"ExpertPolicy needs every agent's observation; missing {missing}")
        actions = self.act(np.stack([observations[a] for a in agents]))
        return dict(zip(agents, actions, strict=True))
