"""Zeroing control barrier functions (75)/(77) and their sampled-data condition, as linear rows.

Only the translational input u_T = [u_x, u_y, u_z] is constrained (the paper's
Section 3.3). For an AUV at p, with velocity nu and known translational drift f
(the delayed residual of (23)), and an object o at p_o with velocity nu_o,
known acceleration u_o and acceleration bound u_mo::

    dp = p - p_o,  dv = nu - nu_o,  d = ||dp||,  n = dp / d,  r = n.dv,
    a = u_m + u_mo,  D_s = R_0 + R_o

    h = sqrt(2 a (d - D_s)) + r                                                   (75)

h >= 0 says the approach can still be stopped with the relative braking a. Its
derivative along v' = f + u is h' = a r / sqrt(2a(d - D_s)) + (||dv||^2 - r^2) / d
+ n.(u + f - u_o), and the ZCBF condition h' >= -alpha h^3 (6) is the row (77),
written with the unit row G = -n (so g is in m/s^2):

    -n.u <= [ alpha h^3 d + ||dv||^2 - r^2 + a r d / sqrt(2a(d - D_s)) ] / d + n.(f - u_o)   (77)

For two AUVs i, j (dp = p_i - p_j, dv = nu_i - nu_j, a = 2 u_m) the row on u_i - u_j is
split between them (Wang, Ames & Egerstedt 2017): AUV i takes ``share`` of the
bracket and its own drift n.f_i.

## The sampled-data condition (the project's addition; docs/safety.md)

(77) holds at an instant, but the core holds u over a physics step of length dt (a
zero-order hold), so at a large u_m the state can leave {h >= 0} between two
samples. With ``hold`` given, each row also carries the condition that the state at
the next physics instant is still one from which braking succeeds:

    s+ <= sqrt(2 b c+),   c+ = d+ - D_s,  s+ = -r+ (the approach speed)

with b = ``sampled_braking`` the braking the AUV can always apply (u_m less the
obstacle's acceleration bound, the drift bound and the step's error terms). Along
the fixed normal n the one-step motion under the held relative acceleration
q = n.(f + u - u_o) is exact, and d+ >= n.dp+. The approach speed along the new
normal n+ differs from the one along n by the turn of the normal: writing
dp+ = alpha n + beta and dv+ = gamma n + omega (beta, omega perpendicular to n),
r+ = (alpha gamma + beta.omega) / ||dp+||, where beta.omega >= -(9/16) A^2 dt^3 for
every tangential speed (A the relative acceleration bound) and the gamma term only
helps an approach; so s+ <= -(n.dv+) + eps_rot with eps_rot = (9/16) A^2 dt^3 / d_min,
d_min the least distance within the step. With E_v = 2 u_mo dt the obstacle's
acceleration change over the step

    c+ >= c + r dt + q dt^2 / 2 - E_v dt / 2,   s+ <= -(r + q dt - E_v) + eps_rot,

and the condition is q >= q_min, q_min the smaller root of a quadratic (below):
one more linear row on u, of the same normal. The row kept is the tighter of the
two, g = min(g_(77), g_sampled). From any state with s <= sqrt(2 b c), pushing out
at full bound meets the sampled condition (the one-step braking identity
(s - b dt)^2 = 2 b (c - s dt + b dt^2 / 2) - (2 b c - s^2)), so it never makes the
QP infeasible on its own; where (77) is the tighter row (the paper's parameters),
the filter is the paper's.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np

from auv_marl._jit import inline_njit, njit
from auv_marl.config import CBFConfig, ConfigError, EnvConfig
from auv_marl.currents import current_bounds

__all__ = [
    "BarrierRows",
    "HoldModel",
    "agent_rows",
    "barrier_row",
    "braking_table",
    "check_guarantee",
    "empty_rows",
    "guarantee_problems",
    "hold_tuple",
    "input_box",
    "input_box_rows",
    "obstacle_rows",
    "sampled_braking",
    "stack_rows",
    "store_normal",
]

INSIDE_EPS = 1e-9
"""Clearance (m) at or below which an agent counts as inside a barrier."""
_SQRT3 = math.sqrt(3.0)
_TURNING = 9.0 / 16.0
"""eps_rot = (9/16) A^2 dt^3 / d_min (module docstring)."""


class BarrierRows(NamedTuple):
    """Linear barrier constraints G u <= g on each agent's translational input.

    A named tuple (cheap to build at every physics step) of arrays.

    Attributes:
        G: (N, K, 3) unit rows -dp / d.
        g: (N, K) right-hand sides, m/s^2.
        h: (N, K) barrier values (75), m/s (nan inside the barrier).
        clearance: (N, K) d - D_s, m.
        valid: (N, K) a real row (not padding, inside the neighbourhood).
        inside: (N, K) the agent is inside this barrier (d <= D_s).
        direction: (N, K, 3) unit vector from the object to the agent (push-out direction).
        g_safe: (N, K) the right-hand side of the sampled-data condition alone (the safety
            guarantee; g is the tighter of it and (77)); g itself without a hold.
    """

    G: np.ndarray
    g: np.ndarray
    h: np.ndarray
    clearance: np.ndarray
    valid: np.ndarray
    inside: np.ndarray
    direction: np.ndarray
    g_safe: np.ndarray


class HoldModel(NamedTuple):
    """What the sampled-data condition needs of the zero-order hold (see the module docstring).

    Attributes:
        dt: the hold (physics step), s.
        v_max: the per-component velocity bound, m/s.
        drift_bound: a bound on ||f_T|| over admissible states, m/s^2.
        input_reach: the largest ||u|| admissible: sqrt(3) u_m (box) or u_m (norm), m/s^2.
        neighbours: the most other AUVs an AUV avoids at once (n - 1; 1 without AUV-AUV
            avoidance): each AUV's push is shared among its pairs.
    """

    dt: float
    v_max: float
    drift_bound: float
    input_reach: float
    neighbours: float = 1.0

    @classmethod
    def from_config(cls, config: EnvConfig, cbf: CBFConfig | None = None) -> HoldModel:
        cbf = cbf if cbf is not None else config.cbf
        dynamics = config.dynamics
        reach = dynamics.u_max * (_SQRT3 if cbf.input_bound == "box" else 1.0)
        neighbours = max(config.n_agents - 1, 1) if config.agent_collision_distance > 0 else 1
        return cls(
            dynamics.dt, dynamics.v_max, dynamics.translational_drift_bound, reach, neighbours
        )

    def check(self) -> None:
        """Raise ValueError naming the first field out of its range."""
        for name, low, strict in (
            ("dt", 0.0, True),
            ("v_max", 0.0, True),
            ("drift_bound", 0.0, False),
            ("input_reach", 0.0, True),
            ("neighbours", 1.0, False),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value > low if strict else value >= low)):
                sign = ">" if strict else ">="
                raise ValueError(f"HoldModel.{name} = {value!r} is invalid: expected {sign} {low}")


@inline_njit
def sampled_braking(
    u_max: float,
    u_mo: float,
    v_mo: float,
    safety: float,
    pair: float,
    hold: tuple[float, float, float, float, float],
) -> tuple[float, float]:
    """(b, A): the braking the sampled-data condition assumes and the relative acceleration bound.

    b = min(u_m, (v_max - v_mo) / dt) - f_bound - 3 u_mo - eps / dt:

    - the push one agent can hold over a whole step: u_m, unless the velocity bound stops
      it first. Braking drives the agent's velocity towards the obstacle's (at most v_mo),
      so each component keeps at least v_max - v_mo of room, which a step's push of
      (v_max - v_mo) / dt uses up (the input box of :func:`input_box`);
    - less the drift bound, the obstacle's acceleration now (u_mo) and its change over the
      step (2 u_mo), and eps / dt, eps the turning term of the module docstring at its
      largest (the distance within one step of D_s at the relative speed 2 sqrt(3) v_max).

    ``pair`` is 1 for an obstacle and 2 for two AUVs (v_mo = u_mo = 0 then). An AUV
    squeezed between others cannot brake for both sides: the AUVs beyond it must, and at
    the end of a chain of k AUVs closing on one more, the last one brakes k times a pair's
    braking (the joint QP of :class:`auv_marl.shield.Shield` makes them). With the
    ``neighbours`` (n - 1) as the longest chain, b = (push - f_bound) / neighbours - eps / dt
    leaves every AUV the push it may need.
    A, the relative acceleration bound of the turning term, counts both AUVs. b <= 0
    means no braking can be relied on (the configuration is refused).
    """
    dt, v_max, drift_bound, reach, neighbours = hold
    accel = pair * (reach + drift_bound) + u_mo
    speed = 2.0 * _SQRT3 * v_max + accel * dt
    nearest = safety - speed * dt - 0.5 * accel * dt * dt
    if nearest <= 0.0 or v_mo >= v_max:
        return -math.inf, accel
    turning = _TURNING * accel * accel * dt * dt * dt / nearest
    push = min(u_max, (v_max - v_mo) / dt)
    if pair > 1.0:
        return (push - drift_bound) / neighbours - turning / dt, accel
    return push - drift_bound - 3.0 * u_mo - turning / dt, accel


@inline_njit
def _sampled_minimum(
    clearance: float,
    radial: float,
    speed: float,
    d: float,
    braking: float,
    variation: float,
    accel: float,
    dt: float,
) -> float:
    """q_min: the least radial relative acceleration n.(f + u - u_o) that keeps the next
    instant brakeable (module docstring). ``variation`` is the obstacle's E_v / dt."""
    e_v = variation * dt
    nearest = max(d - speed * dt - 0.5 * accel * dt * dt, 1e-9)
    turning = _TURNING * accel * accel * dt * dt * dt / nearest
    x0 = clearance + radial * dt - 0.5 * e_v * dt  # c+ = x0 + w dt / 2, w = q dt
    y0 = e_v + turning - radial  # s+ = y0 - w
    domain = -2.0 * x0 / dt  # c+ >= 0
    # (y0 - w)^2 <= 2 b (x0 + w dt / 2):  w^2 - B w + C <= 0
    B = 2.0 * y0 + braking * dt
    C = y0 * y0 - 2.0 * braking * x0
    disc = B * B - 4.0 * C
    least = y0  # where s+ <= 0 starts
    if disc >= 0.0:
        root = math.sqrt(disc)
        low = 2.0 * C / (B + root) if B > 0.0 else 0.5 * (B - root)
        if low <= y0:
            least = low
    return max(least, domain) / dt


@inline_njit
def barrier_row(
    dp0: float,
    dp1: float,
    dp2: float,
    dv0: float,
    dv1: float,
    dv2: float,
    drift0: float,
    drift1: float,
    drift2: float,
    safety: float,
    braking: float,
    speed_bound: float,
    share: float,
    alpha: float,
    u_max: float,
    valid: bool,
    pair: float,
    hold: tuple[float, float, float, float, float],
) -> tuple[float, float, float, float, bool, bool, float, float, float]:
    """(75)/(77) for one pair, with the sampled-data condition when ``hold[0]`` > 0.

    Scalars in and out (the compiled callers write the arrays: passing arrays to a
    function costs their reference counts, several times the arithmetic here).

    Args:
        dp*, dv*, drift*: p - p_o, nu - nu_o, f - u_o (own f only for two AUVs).
        safety: D_s, m.  braking: the relative braking a of (75).
        speed_bound: the object's speed bound v_mo, m/s (0 for an AUV).
        share: the pair's part taken.  valid: a real pair (not padding).
        pair: 1 for an obstacle (u_mo = braking - u_m), 2 for two AUVs.
        hold: :class:`HoldModel` as a tuple; dt = 0 leaves (77) alone.

    Returns:
        (g, g_safe, h, clearance, valid row, inside, n): the row is G = -n with
        n = dp / d; g = g_safe = inf and h = nan when the row is unusable (padding or
        inside), clearance = inf for padding; "valid row" is False also for a row that
        cannot bind anywhere in the box (g exceeds u_m ||G||_1).
    """
    d = math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2)
    gap = d - safety
    entered = valid and gap <= INSIDE_EPS
    if d > 0.0:
        inverse = 1.0 / d
        n0, n1, n2 = dp0 * inverse, dp1 * inverse, dp2 * inverse
    else:
        # at the exact centre the outward normal is undefined: out along the relative
        # velocity (the way the pair is separating), else up, -z (docs/safety.md)
        inverse = 1.0
        speed = math.sqrt(dv0 * dv0 + dv1 * dv1 + dv2 * dv2)
        if speed > 0.0:
            n0, n1, n2 = dv0 / speed, dv1 / speed, dv2 / speed
        else:
            n0, n1, n2 = 0.0, 0.0, -1.0
    if not valid or entered:
        return math.inf, math.inf, math.nan, gap if valid else math.inf, False, entered, n0, n1, n2
    radial = (dp0 * dv0 + dp1 * dv1 + dp2 * dv2) * inverse  # n . dv
    root = math.sqrt(2.0 * braking * gap)
    value = root + radial
    speed_sq = dv0 * dv0 + dv1 * dv1 + dv2 * dv2
    # (77) divided by d; products, not powers (pow is a library call in the inner loop)
    rhs = alpha * value * value * value + (speed_sq - radial * radial) * inverse
    rhs += braking * radial / root
    drift = n0 * drift0 + n1 * drift1 + n2 * drift2
    row = share * rhs + drift
    safe = row
    dt = hold[0]
    if dt > 0.0:
        u_mo = braking - pair * u_max
        b, accel = sampled_braking(u_max, u_mo, speed_bound, safety, pair, hold)
        if b > 0.0:  # else nothing can be guaranteed (the shield refuses such configurations)
            q_min = _sampled_minimum(gap, radial, math.sqrt(speed_sq), d, b, 2.0 * u_mo, accel, dt)
            safe = drift - share * q_min
            row = min(row, safe)
    # Rows that cannot bind for any |u_k| <= u_m are dropped: max_u G.u = u_m ||G||_1.
    binds = row < u_max * (abs(n0) + abs(n1) + abs(n2))
    return row, safe, value, gap, binds, False, n0, n1, n2


@njit
def _pair_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    relative_drift: np.ndarray,
    safety: np.ndarray,
    braking: np.ndarray,
    speed_bound: np.ndarray,
    share: float,
    alpha: float,
    u_max: float,
    valid: np.ndarray,
    pair: float,
    hold: tuple[float, float, float, float, float],
    G: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    clearance: np.ndarray,
    valid_out: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
    g_safe: np.ndarray,
) -> None:
    for i in range(dp.shape[0]):
        for k in range(dp.shape[1]):
            a, b, c = dp[i, k], dv[i, k], relative_drift[i, k]
            row, safe, value, gap, binds, entered, n0, n1, n2 = barrier_row(
                a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2], safety[i, k],
                braking[i, k], speed_bound[i, k], share, alpha, u_max, valid[i, k], pair, hold,
            )  # fmt: skip
            g[i, k], g_safe[i, k], h[i, k], clearance[i, k] = row, safe, value, gap
            valid_out[i, k], inside[i, k] = binds, entered
            store_normal(G, direction, i, k, n0, n1, n2, valid[i, k] and not entered)


@inline_njit
def store_normal(
    G: np.ndarray,
    direction: np.ndarray,
    p: int,
    k: int,
    n0: float,
    n1: float,
    n2: float,
    usable: bool,
) -> None:
    """direction[p, k] = n and G[p, k] = -n (zero for an unusable row: padding or inside)."""
    direction[p, k, 0], direction[p, k, 1], direction[p, k, 2] = n0, n1, n2
    if usable:
        G[p, k, 0], G[p, k, 1], G[p, k, 2] = -n0, -n1, -n2
    else:
        G[p, k, 0] = G[p, k, 1] = G[p, k, 2] = 0.0


def empty_rows(N: int, K: int) -> BarrierRows:
    """Uninitialised rows for N agents and K objects (filled by the kernels)."""
    return BarrierRows(
        G=np.empty((N, K, 3)),
        g=np.empty((N, K)),
        h=np.empty((N, K)),
        clearance=np.empty((N, K)),
        valid=np.empty((N, K), dtype=np.bool_),
        inside=np.empty((N, K), dtype=np.bool_),
        direction=np.empty((N, K, 3)),
        g_safe=np.empty((N, K)),
    )


NO_HOLD = (0.0, 0.0, 0.0, 0.0, 1.0)
"""The hold tuple that leaves (77) as the paper writes it."""


def hold_tuple(hold: HoldModel | None) -> tuple[float, float, float, float, float]:
    """``hold`` as the kernels take it (NO_HOLD for None)."""
    return NO_HOLD if hold is None else tuple(float(x) for x in hold)  # type: ignore[return-value]


def _rows(
    dp: np.ndarray,
    dv: np.ndarray,
    relative_drift: np.ndarray,
    safety: np.ndarray,
    braking: np.ndarray,
    speed_bound: np.ndarray,
    share: float,
    alpha: float,
    u_max: float,
    valid: np.ndarray,
    pair: float,
    hold: HoldModel | None,
) -> BarrierRows:
    """(75)/(77) for pairs with leading shape (N, K); see :func:`barrier_row`."""
    N, K = dp.shape[:2]
    rows = empty_rows(N, K)

    def dense(array: np.ndarray, shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(array, shape), dtype=dtype)

    _pair_rows(
        dense(dp, (N, K, 3)),
        dense(dv, (N, K, 3)),
        dense(relative_drift, (N, K, 3)),
        dense(safety, (N, K)),
        dense(braking, (N, K)),
        dense(speed_bound, (N, K)),
        float(share),
        float(alpha),
        float(u_max),
        dense(valid, (N, K), np.bool_),
        float(pair),
        hold_tuple(hold),
        *rows,  # the outputs, in BarrierRows' field order
    )
    return rows


def obstacle_rows(
    positions: np.ndarray,
    velocities: np.ndarray,
    drifts: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    obstacle_accelerations: np.ndarray,
    safety_distances: np.ndarray,
    acceleration_bounds: np.ndarray,
    u_max: float,
    alpha: float,
    valid: np.ndarray | None = None,
    hold: HoldModel | None = None,
    speed_bounds: np.ndarray | float = 0.0,
) -> BarrierRows:
    """Constraints (77) of N agents against K obstacles each.

    Args:
        positions, velocities, drifts: (N, 3) agent translational state and drift f_T.
        obstacle_positions, obstacle_velocities, obstacle_accelerations: (N, K, 3)
            the obstacles each agent considers (broadcast (K, 3) to all agents).
        safety_distances, acceleration_bounds: (N, K) D_s and u_mo.
        u_max: the agents' input bound u_m.  alpha: kappa gain.
        valid: (N, K) which slots are real (default all).
        hold: add the sampled-data condition for this hold (None: (77) alone).
        speed_bounds: (N, K) the obstacles' speed bounds v_mo, m/s (the sampled-data braking).
    """
    dp = positions[:, None, :] - obstacle_positions
    dv = velocities[:, None, :] - obstacle_velocities
    relative_drift = drifts[:, None, :] - obstacle_accelerations
    shape = dp.shape[:2]
    mask = np.ones(shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    return _rows(
        dp,
        dv,
        relative_drift,
        np.broadcast_to(safety_distances, shape),
        u_max + np.broadcast_to(acceleration_bounds, shape),
        np.broadcast_to(speed_bounds, shape),
        1.0,
        alpha,
        u_max,
        mask,
        1.0,
        hold,
    )


def agent_rows(
    positions: np.ndarray,
    velocities: np.ndarray,
    drifts: np.ndarray,
    distance: float,
    u_max: float,
    alpha: float,
    share: float = 0.5,
    hold: HoldModel | None = None,
) -> BarrierRows:
    """Constraints of every AUV against every other (N, N - 1 rows each), responsibility split.

    Args:
        positions, velocities, drifts: (N, 3).
        distance: AUV-AUV safety distance, m.
        share: the part of each pairwise constraint an AUV takes.
        hold: add the sampled-data condition for this hold (None: (77) alone).
    """
    N = positions.shape[0]
    others = np.array([[j for j in range(N) if j != i] for i in range(N)], dtype=np.int64)
    others = others.reshape(N, max(N - 1, 0))
    dp = positions[:, None, :] - positions[others]
    dv = velocities[:, None, :] - velocities[others]
    shape = dp.shape[:2]
    return _rows(
        dp,
        dv,
        np.broadcast_to(drifts[:, None, :], dp.shape),
        np.full(shape, float(distance)),
        np.full(shape, 2.0 * u_max),
        np.zeros(shape),
        share,
        alpha,
        u_max,
        np.ones(shape, dtype=bool),
        2.0,
        hold,
    )


def stack_rows(*parts: BarrierRows) -> BarrierRows:
    """Concatenate the rows of several constraint sets along K."""
    return BarrierRows(
        *(np.concatenate([getattr(p, f) for p in parts], axis=1) for f in BarrierRows._fields)
    )


def braking_table(
    config: EnvConfig,
    acceleration_bounds: np.ndarray,
    speed_bounds: np.ndarray,
    safety_distances: np.ndarray,
    pair: float,
    cbf: CBFConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(braking b, coasting push) for objects of these bounds, each of their shape.

    What the core's off-window rule (:class:`~auv_marl.simulation.Simulation`) assumes of
    the shield: after coasting, braking at b (:func:`sampled_braking`, with the hold of
    ``cbf``, default ``config.cbf``) must still stop an approach, which the coast itself
    pushes by up to push = pair * drift bound + u_mo. Where b <= 0 (no guarantee is
    possible, the shield refuses the configuration) b falls back to pair * u_m.

    Args:
        acceleration_bounds, speed_bounds, safety_distances: u_mo, v_mo and D_s of each
            object (any shape).
        pair: 1 for obstacles, 2 for AUV pairs.
    """
    hold = hold_tuple(HoldModel.from_config(config, cbf))
    u_max = config.dynamics.u_max
    bounds = np.asarray(acceleration_bounds, dtype=float)
    distances = np.broadcast_to(np.asarray(safety_distances, dtype=float), bounds.shape)
    speeds = np.broadcast_to(np.asarray(speed_bounds, dtype=float), bounds.shape)
    braking = np.empty(bounds.shape)
    for index in np.ndindex(bounds.shape):
        b, _ = sampled_braking(
            u_max, float(bounds[index]), float(speeds[index]), float(distances[index]), pair, hold
        )
        braking[index] = b if b > 0.0 else pair * u_max
    push = pair * config.dynamics.translational_drift_bound + bounds
    return braking, push


@njit
def input_box_rows(
    velocity: np.ndarray,
    drift: np.ndarray,
    u_max: float,
    v_max: float,
    dt: float,
    lower: np.ndarray,
    upper: np.ndarray,
) -> None:
    """:func:`input_box` into ``lower``, ``upper`` (compiled)."""
    for i in range(velocity.shape[0]):
        for k in range(3):
            high = min(u_max, (v_max - velocity[i, k]) / dt - drift[i, k])
            low = max(-u_max, (-v_max - velocity[i, k]) / dt - drift[i, k])
            high = max(high, -u_max)
            low = min(low, high)
            lower[i, k] = low
            upper[i, k] = high


def input_box(
    velocity: np.ndarray, drift: np.ndarray, u_max: float, v_max: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (P, 3): the inputs within |u_k| <= u_m under which no velocity
    component reaches v_max inside the coming step (v + (f + u) dt within the bound),
    so that the held input acts exactly as the barrier rows assume.

    Args:
        velocity, drift: (P, 3) translational velocity (m/s) and drift f_T (m/s^2).
    """
    velocity = np.ascontiguousarray(velocity, dtype=float)
    lower, upper = np.empty(velocity.shape), np.empty(velocity.shape)
    input_box_rows(
        velocity,
        np.ascontiguousarray(drift, dtype=float),
        float(u_max),
        float(v_max),
        float(dt),
        lower,
        upper,
    )
    return lower, upper


def guarantee_problems(config: EnvConfig, cbf: CBFConfig | None = None) -> list[str]:
    """Why no filter can keep every AUV out of every D_s under this configuration ([] if none).

    The sampled-data guarantee (docs/safety.md) needs: inputs that act (not the full
    vehicle's bare hull), every obstacle slower than v_max (else it can run an AUV down),
    and a positive braking b (:func:`sampled_braking`) for the largest acceleration bound
    and the smallest D_s the configuration admits, and for AUV pairs when AUV-AUV avoidance
    is on.
    """
    cbf = cbf if cbf is not None else config.cbf
    hold = hold_tuple(HoldModel.from_config(config, cbf))
    dynamics = config.dynamics
    u_max, v_max = dynamics.u_max, dynamics.v_max
    problems = []
    if dynamics.model == "full" and dynamics.vehicle.linearisation == "bare":
        problems.append(
            "VehicleConfig.linearisation = 'bare' applies no input (the hull alone, tau = 0), "
            "so nothing the shield computes acts: expected 'delayed' or 'continuous'"
        )
    speeds, accelerations, distances = [], [], []
    # seen from the water (the AUVs' rates are through it), an obstacle moves at w - c
    current_speed, current_acceleration = current_bounds(config.current, dynamics.dt)
    water = " relative to the water (EnvConfig.current)" if current_speed > 0 else ""
    for k, spec in enumerate(config.obstacles.obstacles):
        speeds.append((f"obstacles[{k}]", spec.speed_bound + current_speed))
        accelerations.append(spec.acceleration_bound + current_acceleration)
        distances.append(spec.safety_distance)
    field = config.obstacles.random_field
    if field is not None:
        speeds.append(("random_field.max_speed", field.max_speed + current_speed))
        accelerations.append(current_acceleration)
        distances.append(field.safety_distance_range[0])
    for name, speed in speeds:
        if speed >= v_max:
            problems.append(
                f"ObstacleConfig.{name} moves at up to {speed:.3g} m/s{water}, not below "
                f"DynamicsConfig.v_max = {v_max:.3g} m/s: it can run an AUV down"
            )
    fastest = max((speed for _, speed in speeds), default=0.0)
    pairs = [(max(accelerations), fastest, min(distances), 1.0, "obstacles")] if distances else []
    if config.agent_collision_distance > 0 and config.n_agents > 1:
        pairs.append((0.0, 0.0, config.agent_collision_distance, 2.0, "AUV pairs"))
    for u_mo, v_mo, safety, pair, what in pairs:
        if v_mo >= v_max:
            continue  # said above
        braking, accel = sampled_braking(u_max, u_mo, v_mo, safety, pair, hold)
        if braking > 0.0:
            continue
        closing = (2.0 * _SQRT3 * v_max + accel * dynamics.dt) * dynamics.dt
        causes = [f"u_max = {u_max:.3g} m/s^2"]
        if dynamics.translational_drift_bound > 0:
            source = (
                "VehicleConfig.residual_bound"
                if dynamics.model == "full"
                else f"DynamicsConfig.residual = {dynamics.residual!r} at v_max = {v_max:.3g} m/s"
            )
            causes.append(
                f"a drift bound of {dynamics.translational_drift_bound:.3g} m/s^2 ({source})"
            )
        if u_mo > 0:
            causes.append(f"an obstacle acceleration bound of {u_mo:.3g} m/s^2{water}")
        if v_mo > 0:
            causes.append(f"a step's push of only (v_max - v_mo) / dt with v_mo = {v_mo:.3g} m/s")
        if pair > 1.0:
            causes.append(f"each AUV's push shared among {hold[4]:g} neighbours")
        problems.append(
            f"no braking is left for {what} (D_s = {safety:.3g} m, closed by up to "
            f"{closing:.3g} m within one step of dt = {dynamics.dt:.3g} s) with "
            + ", ".join(causes)
            + " (the turning margin grows as u_max^2 / D_s, the closing as v_max): expected "
            "a smaller DynamicsConfig.v_max, a larger contact distance, or a u_max whose "
            "braking outgrows its own one-step margin"
        )
    if (
        config.agent_collision_distance > 0
        and config.n_agents > 1
        and cbf.sampled_data
        and cbf.agent_share != 0.5
    ):
        problems.append(
            f"CBFConfig.agent_share = {cbf.agent_share!r}: the two halves of an AUV pair's "
            "row add up to the whole row only with 0.5"
        )
    return problems


def assumption_warnings(
    config: EnvConfig, cbf: CBFConfig | None = None, shield: bool = False
) -> list[str]:
    """What the guarantee assumes but the configuration cannot promise ([] if nothing):

    - the full vehicle's residual has no bound known in advance: the braking b the rows
      (and the shield's exact check, :mod:`auv_marl.lookahead`) assume holds only while it
      stays within ``VehicleConfig.residual_bound``;
    - a norm bound where two objects can corner an AUV: it may find no input in the ball
      that brakes for both (the box reaches sqrt(3) u_m along its diagonals), so the
      guarantee is the one-object-at-a-time one, and such steps are the unguarded ones.

    ``shield``: say what the shield does about them (it counts and flags those steps).
    """
    cbf = cbf if cbf is not None else config.cbf
    dynamics = config.dynamics
    reported = " (unguarded_steps, shield_unguarded in the infos)" if shield else ""
    notes = []
    if dynamics.model == "full" and dynamics.vehicle.linearisation == "delayed":
        notes.append(
            f"the full vehicle's residual is assumed within VehicleConfig.residual_bound = "
            f"{dynamics.vehicle.residual_bound:g} m/s^2, which nothing guarantees (the "
            "'delayed' linearisation exceeds it in most steps of the paper's scenario: "
            "docs/realism.md)"
            + (
                "; the shield checks each step on the vehicle model and counts a step that "
                f"fails{reported}"
                if shield
                else ""
            )
        )
    pairs = config.agent_collision_distance > 0 and config.n_agents > 1
    objects = config.obstacles.count + (config.n_agents - 1 if pairs else 0)
    if cbf.input_bound == "norm" and objects >= 2:
        notes.append(
            "CBFConfig.input_bound = 'norm' keeps AUVs out of one object at a time: an AUV "
            "cornered by two may find no input in the ball that brakes for both (the box "
            "reaches sqrt(3) u_max along its diagonals); such steps are counted as "
            f"unguarded{reported}"
        )
    return notes


def check_guarantee(config: EnvConfig, cbf: CBFConfig | None = None) -> None:
    """Raise :class:`~auv_marl.config.ConfigError` listing :func:`guarantee_problems`."""
    problems = guarantee_problems(config, cbf)
    if problems:
        raise ConfigError(
            "the shield cannot guarantee D_s under this configuration: " + "; ".join(problems)
        )
    for warning in assumption_warnings(config, cbf, shield=True):
        warnings.warn(f"the shield's guarantee: {warning}", stacklevel=3)
