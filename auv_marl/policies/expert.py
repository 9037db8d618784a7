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

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from auv_marl._jit import njit
from auv_marl.barrier import (
    BarrierRows,
    HoldModel,
    assumption_warnings,
    barrier_row,
    empty_rows,
    guarantee_problems,
    hold_tuple,
    input_box_rows,
    store_normal,
)
from auv_marl.config import CBFConfig
from auv_marl.dynamics import DOF, STATE_WIDTH
from auv_marl.filter import STATUSES, FilterResult, QPFilter, bound_and_check, solve_outside
from auv_marl.observations import OBSTACLE_FEATURES
from auv_marl.policies.nominal import (
    PAPER_GAIN,
    NominalIETPolicy,
    extrapolate_rows,
    extrapolation_offsets,
    nominal_rows,
)

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv
    from auv_marl.observations import ObservationLayout

__all__ = ["PREDICTIVE_MARGIN", "ExpertPolicy", "rows_from_values"]

PREDICTIVE_MARGIN = -2.5
"""The broadcast margin of the predictive expert that the reference pipeline imitates and
the benchmark's ``predictive_cbf`` row runs (``ExpertPolicy(extrapolate=True,
broadcast_margin=PREDICTIVE_MARGIN)``): 39 % fewer optional broadcasts than the paper's
expert on ``obstacles_rl`` at 1.26x its final error (docs/training.md, "The teacher")."""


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
    hold: tuple[float, float, float, float, float],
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
    for i in range(values.shape[0]):
        row = values[i]
        for slot in range(slots):
            base = obstacle_start + OBSTACLE_FEATURES * slot
            o = row[base : base + OBSTACLE_FEATURES]
            f = row[drift_start : drift_start + 3]
            observed = row[mask_start + slot] > 0.5
            # dp = -(observed centre); dv = own - (observed relative + own) = -(observed relative)
            rhs, safe, value, gap, binds, entered, n0, n1, n2 = barrier_row(
                -o[0], -o[1], -o[2], -o[3], -o[4], -o[5], f[0] - o[6], f[1] - o[7], f[2] - o[8],
                o[9], u_max + o[10], 0.0, 1.0, alpha, u_max, observed, 1.0, hold,
            )  # fmt: skip
            g[i, slot], g_safe[i, slot], h[i, slot], clearance[i, slot] = rhs, safe, value, gap
            valid[i, slot], inside[i, slot] = binds, entered
            store_normal(G, direction, i, slot, n0, n1, n2, observed and not entered)


def rows_from_values(
    layout: ObservationLayout,
    values: np.ndarray,
    u_max: float,
    alpha: float,
    hold: HoldModel | None = None,
) -> BarrierRows:
    """The barrier rows (77) of each agent from its observation in SI units (n, size),
    ``layout.si(obs)``.

    Positions are relative, so the agent sits at the origin and each obstacle at
    its observed relative centre; velocities are made absolute with the own velocity.
    ``hold`` adds the sampled-data condition (:mod:`auv_marl.barrier`).
    """
    offsets = _offsets(layout)
    rows = empty_rows(values.shape[0], offsets[-1])
    _observed_rows(
        np.ascontiguousarray(values, dtype=float),
        *offsets,
        float(u_max),
        float(alpha),
        hold_tuple(hold),
        *rows,
    )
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


@njit
def _act(
    obs: np.ndarray,
    scale: np.ndarray,
    gain: np.ndarray,
    neighbour: int,
    degree: int,
    leader: int,
    error: int,
    decay_index: int,
    beta1: float,
    threshold: float,
    threshold_floor: float,
    broadcast_margin: float,
    extrapolate: bool,
    own_share: float,
    extrapolation: np.ndarray,
    velocity: int,
    drift: int,
    obstacle: int,
    mask: int,
    slots: int,
    u_max: float,
    alpha: float,
    hold_dt: float,
    hold_v_max: float,
    hold_drift: float,
    hold_reach: float,
    hold_neighbours: float,
    norm: float,
    tolerance: float,
    closed_form: bool,
    compiled: bool,
    values: np.ndarray,
    u: np.ndarray,
    fire: np.ndarray,
    margin: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    clearance: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
    g_safe: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    u_nom: np.ndarray,
    filtered: np.ndarray,
    status: np.ndarray,
    active: np.ndarray,
    correction: np.ndarray,
    max_violation: np.ndarray,
    safety_violation: np.ndarray,
    need: np.ndarray,
    within: np.ndarray,
    solve_counts: np.ndarray,
    status_counts: np.ndarray,
    action: np.ndarray,
) -> bool:
    """One call of :meth:`ExpertPolicy.act`: observations (n, size) to SI ``values``, (27)
    and (28) (``u``, ``fire``; :meth:`NominalIETPolicy.kernel_parameters` from ``gain`` to
    ``threshold_floor``; in learned mode the broadcast is asked for where the trigger margin
    exceeds ``broadcast_margin``, or where (28) fires if it is 0; with ``extrapolate``, on
    the predicted rows, :func:`extrapolate_rows` at the offsets ``extrapolation`` with
    ``own_share``), the
    rows (77) (+ the sampled-data condition of the hold model's fields
    ``hold_*``), the input box, the bounded nominal input and its check, the QP where an
    agent needs it (if ``compiled``, the backend is the compiled active set: the filter's
    common course, :func:`~auv_marl.filter.solve_outside`), the result (a
    :class:`~auv_marl.filter.FilterResult`'s arrays, ``filtered`` to
    ``safety_violation``), the filter's ``solve_counts`` and the ``status_counts``, and
    the ``action`` (n, dim). True if the QP is left to the filter's Python path (the
    ``action``'s translational part, the result's statuses and the status counts are
    then still to be written from it). Arguments are flat: a tuple costs the call more
    than its elements."""
    n, size = obs.shape
    for i in range(n):
        for k in range(size):
            values[i, k] = obs[i, k] * scale[k]
    if extrapolate:
        e = extrapolation
        extrapolate_rows(values, e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8], own_share)
    nominal_rows(
        values, gain, neighbour, degree, leader, error, decay_index, beta1, threshold,
        threshold_floor, u, fire, margin,
    )  # fmt: skip
    hold = (hold_dt, hold_v_max, hold_drift, hold_reach, hold_neighbours)
    _observed_rows(
        values, velocity, drift, obstacle, mask, slots, u_max, alpha, hold,
        G, g, h, clearance, valid, inside, direction, g_safe,
    )  # fmt: skip
    for i in range(n):
        for k in range(3):
            u_nom[i, k] = u[i, k]
    if hold[0] > 0.0:
        input_box_rows(
            values[:, velocity : velocity + 3], values[:, drift : drift + 3],
            u_max, hold[1], hold[0], lower, upper,
        )  # fmt: skip
    else:
        lower[:] = -u_max
        upper[:] = u_max
    status[:] = 0  # PASSTHROUGH unless the QP says otherwise
    bound_and_check(
        u_nom, lower, upper, norm, G, g, g_safe, valid, inside, tolerance,
        filtered, active, correction, max_violation, safety_violation, need, within,
    )  # fmt: skip
    python_path = bool(need.any()) and not (
        compiled
        and solve_outside(
            u_nom, G, g, g_safe, valid, inside, lower, upper, norm, tolerance, closed_form,
            need, within, status, filtered, active, correction, max_violation,
            safety_violation, solve_counts,
        )
    )  # fmt: skip
    if not python_path:
        for i in range(n):
            status_counts[status[i]] += 1
    for i in range(n):
        for k in range(5):
            value = (filtered[i, k] if k < 3 else u[i, k]) / u_max
            action[i, k] = min(max(value, -1.0), 1.0)
        if action.shape[1] > 5:
            ask = fire[i] if broadcast_margin == 0.0 else margin[i] > broadcast_margin
            action[i, 5] = 1.0 if ask else -1.0
    return python_path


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
        broadcast_margin: in ``learned`` communication mode, ask for a broadcast only where
            :attr:`trigger_margin` exceeds it: 0 (default) is the trigger (28); log 4
            waits until ||e||^2 is four times the trigger's bound, -2 asks once it is
            e^-2 of it (any finite value). Ignored in event mode, where the environment
            runs (28) itself.
        extrapolate: act on each held broadcast's constant-velocity prediction
            (:func:`~auv_marl.policies.nominal.extrapolate_rows`): the consensus on
            where the neighbours are expected to be, and in ``learned`` mode the trigger
            (28) on the error of the prediction its neighbours make of it, so it
            broadcasts when the extrapolation fails. False (default): the paper's
            controller.
        own_share: with ``extrapolate``, the own state the consensus compares with the
            neighbours' predictions: the true state moved this share of the way to the
            prediction its neighbours make of it (0, default: the true state; 1: that
            prediction, a symmetric consensus; 0.5: halfway). In [0, 1]; 0 without
            ``extrapolate``. Measured in docs/training.md ("Better teachers, and why
            they did not make better learners (before v4)").
    """

    def __init__(
        self,
        env: MultiAUVEnv,
        gain: tuple[float, ...] = PAPER_GAIN,
        cbf: CBFConfig | None = None,
        broadcast_margin: float = 0.0,
        extrapolate: bool = False,
        own_share: float = 0.0,
    ) -> None:
        self.extrapolate = bool(extrapolate)
        real = isinstance(own_share, (int, float, np.floating, np.integer))
        share = float(own_share) if real and not isinstance(own_share, bool) else math.nan
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"own_share = {own_share!r} is invalid: expected a number in [0, 1]")
        if share and not self.extrapolate:
            raise ValueError(
                f"own_share = {own_share!r} is invalid without extrapolate=True: expected 0"
            )
        self.own_share = share
        margin = float(broadcast_margin)
        if not math.isfinite(margin):
            raise ValueError(
                f"broadcast_margin = {broadcast_margin!r} is invalid: expected a finite number"
            )
        self.broadcast_margin = margin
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
        for warning in assumption_warnings(env.config, self.cbf) if self.cbf.sampled_data else []:
            warnings.warn(f"ExpertPolicy: {warning}", stacklevel=2)
        self._acted = False
        self._counts = np.zeros(len(STATUSES), dtype=np.int64)
        self._offsets = _offsets(self.layout)
        n, size = env.config.n_agents, self.layout.size
        # work arrays of one call, reused (nothing of them is handed out)
        self._scale = self.layout.si(np.ones(size))
        self._values = np.empty((n, size))
        self._rows = empty_rows(n, self._offsets[-1])
        self._box = (np.empty((n, 3)), np.empty((n, 3)))
        self._nominal_parameters = self.nominal.kernel_parameters()
        self._u, self._fire = np.empty((n, DOF)), np.empty(n, dtype=np.bool_)
        self._margin = np.full(n, np.nan)  # NaN before the first call
        self._u_nom = np.empty((n, 3))
        self._need, self._within = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        self._result = FilterResult(
            np.empty((n, 3)),
            np.zeros(n, dtype=np.int64),
            np.empty(n, dtype=np.int64),
            np.empty(n),
            np.empty(n),
            np.empty(n),
        )
        # _act's arguments, but for the observations, the backend and the counts
        self._settings = (
            self._scale,
            *self._nominal_parameters,
            self.broadcast_margin,
            self.extrapolate,
            self.own_share,
            np.array(extrapolation_offsets(self.layout), dtype=np.int64),
            *self._offsets,
            self.u_max,
            self.cbf.alpha,
            *self._hold,
            self.qp.norm,
            self.cbf.tolerance,
            self.cbf.closed_form,
        )
        self._work = (
            self._values,
            self._u,
            self._fire,
            self._margin,
            *self._rows,
            *self._box,
            self._u_nom,
            *self._result,
            self._need,
            self._within,
        )
        self._action_dim = env.action_dim

    @property
    def status_counts(self) -> dict[str, int]:
        """Agent-steps of each filter status since construction."""
        return dict(zip(STATUSES, self._counts.tolist(), strict=True))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for the stacked observations of all agents (n, size) -> (n, action_dim)."""
        action = np.empty((len(obs), self._action_dim), dtype=np.float32)
        qp = self.qp
        if _act(
            np.asarray(obs), *self._settings, qp.compiled_backend, *self._work, qp.counts,
            self._counts, action,
        ):  # fmt: skip
            result, lower, upper = self._result, *self._box
            qp.solve_in_python(  # _act tried the compiled course
                self._u_nom, self._rows, lower, upper, self._need, self._within, result
            )
            self._counts += np.bincount(result.status, minlength=len(STATUSES))
            action[:, :3] = np.clip(result.u / self.u_max, -1.0, 1.0)
        self._acted = True
        return action

    @property
    def trigger_margin(self) -> np.ndarray:
        """(n,) of the latest call: how far each agent's trigger (28) is from firing,
        log ||e||^2 - log(beta_1 Theta + threshold) (> 0 where it fires); a copy; NaN
        before the first call."""
        return self._margin.copy()

    @property
    def trigger_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Of the latest call, what the trigger (28) compared, SI (copies; NaN before the
        first call): the error e_i (n, 10) (with ``extrapolate``, the error of the
        prediction the neighbours make of follower i), the consensus sum s_i (n, 10) whose
        squared norm is Theta_i, and the threshold (beta_2 / divisor) exp(-sigma t) +
        epsilon (n,).
        (28) fires where ||e_i||^2 > beta_1 ||s_i||^2 + threshold (``beta_1`` is
        ``nominal.kernel_parameters()[6]``)."""
        if not self._acted:
            n = len(self.agents)
            return (
                np.full((n, STATE_WIDTH), np.nan),
                np.full((n, STATE_WIDTH), np.nan),
                np.full(n, np.nan),
            )
        values, layout = self._values, self.layout
        error = values[:, layout["measurement_error"].slice].copy()
        neighbours = values[:, layout["neighbour_relative"].slice].reshape(len(values), -1, 10)
        consensus = neighbours.sum(axis=1) + values[:, layout["leader_relative"].slice]
        decay = values[:, layout["trigger_decay"].start]
        scale, floor = self._nominal_parameters[7], self._nominal_parameters[8]
        return error, consensus, scale * decay + floor

    @property
    def nominal_action(self) -> np.ndarray:
        """(n, 5) of the latest call: the consensus (27) before the CBF-QP, u / u_m clipped
        to [-1, 1] (what the shield would filter); a copy; NaN before the first call."""
        if not self._acted:
            return np.full((len(self.agents), DOF), np.nan)
        return np.clip(self._u / self.u_max, -1.0, 1.0)

    @property
    def last_result(self) -> FilterResult | None:
        """The filter's result of the latest call, None before the first call: a copy made
        on each read (the policy works in buffers it reuses), so a result kept by a caller
        keeps its values; read-only (assigning it is an error)."""
        if not self._acted:
            return None
        return FilterResult(*(array.copy() for array in self._result))

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = self.agents
        try:
            stacked = np.array([observations[a] for a in agents])
        except KeyError:
            missing = [a for a in agents if a not in observations]
            raise ValueError(
                f"ExpertPolicy needs every agent's observation; missing {missing}"
            ) from None
        return dict(zip(agents, self.act(stacked), strict=False))  # n each (strict is slower)
