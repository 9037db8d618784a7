"""The CBF-QP filter for one AUV, for users with their own simulator; and the public names.

``safety_filter(u_nom, position, velocity, obstacle_positions, obstacle_velocities, ...)``
filters one AUV's nominal translational acceleration with the CBF-QP (75)-(78).
The pieces live in their own modules and are importable from here too:

- :mod:`auv_marl.barrier`: the barrier (75), its rows (77) and the sampled-data
  condition (``BarrierRows``, ``obstacle_rows``, ``agent_rows``, ``stack_rows``);
- :mod:`auv_marl.filter`: the QP (78) over a batch, its statuses and fallbacks
  (``QPFilter``, ``FilterResult``, ``STATUSES``);
- :mod:`auv_marl.solvers`: the QP backends behind one interface (active set, OSQP).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from auv_marl.barrier import (
    BarrierRows,
    HoldModel,
    agent_rows,
    barrier_row,
    empty_rows,
    input_box,
    obstacle_rows,
    sampled_braking,
    stack_rows,
)
from auv_marl.config import CBFConfig
from auv_marl.filter import (
    FALLBACK,
    PASSTHROUGH,
    RELAXED,
    SOLVED,
    STATUSES,
    FilterResult,
    QPFilter,
)

__all__ = [
    "FALLBACK",
    "PASSTHROUGH",
    "RELAXED",
    "SOLVED",
    "STATUSES",
    "BarrierRows",
    "FilterResult",
    "HoldModel",
    "QPFilter",
    "SafetyResult",
    "agent_rows",
    "barrier_row",
    "empty_rows",
    "obstacle_rows",
    "safety_filter",
    "stack_rows",
]


@dataclass(frozen=True)
class SafetyResult:
    """The filtered action of one agent.

    Attributes:
        u: (3,) filtered translational acceleration, m/s^2.
        status: "passthrough" | "solved" | "relaxed" | "fallback".
        active: number of barrier constraints active at the solution.
        correction: ||u - u_nom||, m/s^2.
        barrier: (m,) h of (75) per obstacle, m/s (nan inside the barrier).
    """

    u: np.ndarray
    status: str
    active: int
    correction: float
    barrier: np.ndarray


LIMITS = {"position": 1e9, "velocity": 1e6, "acceleration": 1e6, "gain": 1e6}
"""The largest magnitudes :func:`safety_filter` takes: m (positions, distances), m/s
(velocities, speed bounds), m/s^2 (accelerations, bounds, u_max, drift), and alpha
(gain). Far beyond any
vehicle, and small enough that (77)'s cube of h cannot overflow: past them a row would
be NaN and dropped, and the filter would pass the input through unchecked."""


def _array(name: str, value: object, shape: tuple[int, ...], kind: str) -> np.ndarray:
    """``value`` as a float array of ``shape``, finite, real (not bool), within LIMITS[kind]."""
    try:
        raw = np.asarray(value)
        array = raw.astype(float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} = {value!r} is not numeric: expected shape {shape}") from err
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"{name} has dtype {raw.dtype}: expected real numbers (not bool)")
    if array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}: expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} = {array.tolist()} contains NaN or infinite values")
    limit = LIMITS[kind]
    if array.size and np.abs(array).max() > limit:
        raise ValueError(
            f"{name} = {array.tolist()} is out of range: expected magnitudes <= {limit:g}"
        )
    return array


def _scalar(name: str, value: object, kind: str) -> float:
    """A real number (numpy scalars too; not a bool) > 0, finite, within LIMITS[kind]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name} = {value!r} is invalid: expected a real number > 0")
    number = float(value)
    if not (math.isfinite(number) and 0.0 < number <= LIMITS[kind]):
        raise ValueError(
            f"{name} = {value!r} is invalid: expected a finite value in (0, {LIMITS[kind]:g}]"
        )
    return number


def _check_hold(
    hold: HoldModel,
    u_max: float,
    acceleration_bounds: np.ndarray,
    speed_bounds: np.ndarray,
    safety_distances: np.ndarray,
) -> None:
    """ValueError unless ``hold`` is a valid HoldModel that leaves braking for every obstacle."""
    if not isinstance(hold, HoldModel):
        raise ValueError(
            f"hold = {hold!r} is invalid: expected an auv_marl.barrier.HoldModel or None"
        )
    hold.check()
    for k, (u_mo, v_mo, safety) in enumerate(
        zip(acceleration_bounds, speed_bounds, safety_distances, strict=True)
    ):
        braking, _ = sampled_braking(u_max, float(u_mo), float(v_mo), float(safety), 1.0, hold)
        if not braking > 0.0:
            raise ValueError(
                f"hold = {hold!r} leaves no braking against obstacle {k} (u_mo {u_mo:g} m/s^2, "
                f"v_mo {v_mo:g} m/s, D_s {safety:g} m) with u_max = {u_max:g}: no filter can "
                "keep it out of D_s under this hold"
            )


@functools.lru_cache(maxsize=16)
def _filter(u_max: float, config: CBFConfig) -> QPFilter:
    """One filter per (bound, settings), the 16 most recent kept: a filter holds no state
    between calls but its backend, so reusing it saves only the set-up."""
    return QPFilter(u_max, config)


def safety_filter(
    u_nom: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    safety_distance: float | np.ndarray = 15.0,
    u_max: float = 10.0,
    alpha: float = 0.1,
    *,
    obstacle_accelerations: np.ndarray | None = None,
    obstacle_acceleration_bounds: float | np.ndarray = 0.0,
    obstacle_speed_bounds: float | np.ndarray = 0.0,
    drift: np.ndarray | None = None,
    input_bound: str = "box",
    closed_form: bool = True,
    solver: str = "auto",
    hold: HoldModel | None = None,
) -> SafetyResult:
    """Filter one AUV's nominal translational acceleration with the CBF-QP (75)-(78).

    For users with their own simulator: the AUV follows p'' = drift + u, obstacles
    are spheres (centre distance D_s = R_0 + R_o).

    Args:
        u_nom: (3,) nominal acceleration, m/s^2.
        position, velocity: (3,) of the AUV, m and m/s.
        obstacle_positions, obstacle_velocities: (m, 3) centres and velocities.
        safety_distance: D_s, m, a scalar or (m,).
        u_max: input bound u_m (box per component, or norm), m/s^2.
        alpha: the kappa(h) = alpha h^3 gain.
        obstacle_accelerations: (m, 3) known obstacle accelerations (default zero).
        obstacle_acceleration_bounds: u_mo, m/s^2, a scalar or (m,).
        obstacle_speed_bounds: v_mo, m/s, a scalar or (m,): the sampled-data braking's
            room to the velocity bound (used with ``hold`` only).
        drift: (3,) known drift of the AUV's dynamics (default zero).
        input_bound: "box" or "norm".
        closed_form: solve single-active-row QPs in closed form (else the solver solves all).
        solver: the QP backend ("auto", "active_set", "osqp", or a registered name).
        hold: the zero-order hold of your simulator (:class:`~auv_marl.barrier.HoldModel`),
            to add the sampled-data condition and bound the input so that no velocity
            component passes ``hold.v_max`` within the step; None (default) gives (77) as
            the paper writes it.

    Raises:
        ValueError: NaN or infinite values, wrong shapes, non-positive distances or
            bounds, negative acceleration or speed bounds, an unknown input bound or
            solver; a ``hold`` that is no HoldModel, is out of range, or leaves no braking
            (an obstacle not slower than its v_max, or u_max too small for its margins).
    """
    u_nom = _array("u_nom", u_nom, (3,), "acceleration")
    position = _array("position", position, (3,), "position")
    velocity = _array("velocity", velocity, (3,), "velocity")
    obstacles = np.asarray(obstacle_positions, dtype=float)
    m = obstacles.shape[0] if obstacles.ndim == 2 else -1
    if m < 0:
        raise ValueError(f"obstacle_positions has shape {obstacles.shape}: expected (m, 3)")
    obstacles = _array("obstacle_positions", obstacles, (m, 3), "position")
    obstacle_velocities = _array("obstacle_velocities", obstacle_velocities, (m, 3), "velocity")
    accelerations = (
        np.zeros((m, 3))
        if obstacle_accelerations is None
        else _array("obstacle_accelerations", obstacle_accelerations, (m, 3), "acceleration")
    )
    distances = _array("safety_distance", np.broadcast_to(safety_distance, (m,)), (m,), "position")
    if np.any(distances <= 0):
        raise ValueError(f"safety_distance = {safety_distance!r} is invalid: expected values > 0")
    bounds = _array(
        "obstacle_acceleration_bounds",
        np.broadcast_to(obstacle_acceleration_bounds, (m,)),
        (m,),
        "acceleration",
    )
    if np.any(bounds < 0):
        raise ValueError(
            f"obstacle_acceleration_bounds = {obstacle_acceleration_bounds!r} is invalid: "
            "expected values >= 0"
        )
    speeds = _array(
        "obstacle_speed_bounds", np.broadcast_to(obstacle_speed_bounds, (m,)), (m,), "velocity"
    )
    if np.any(speeds < 0):
        raise ValueError(
            f"obstacle_speed_bounds = {obstacle_speed_bounds!r} is invalid: expected values >= 0"
        )
    drift = np.zeros(3) if drift is None else _array("drift", drift, (3,), "acceleration")
    u_max = _scalar("u_max", u_max, "acceleration")
    alpha = _scalar("alpha", alpha, "gain")
    config = CBFConfig(
        alpha=float(alpha), input_bound=input_bound, closed_form=closed_form, solver=solver
    )
    if hold is not None:
        _check_hold(hold, float(u_max), bounds, speeds, distances)
    rows = obstacle_rows(
        position[None],
        velocity[None],
        drift[None],
        obstacles[None],
        obstacle_velocities[None],
        accelerations[None],
        distances[None],
        bounds[None],
        float(u_max),
        float(alpha),
        hold=hold,
        speed_bounds=speeds[None],
    )
    lower = upper = None
    if hold is not None:
        lower, upper = input_box(velocity[None], drift[None], float(u_max), hold.v_max, hold.dt)
    result = _filter(float(u_max), config).filter(u_nom[None], rows, lower, upper)
    return SafetyResult(
        u=result.u[0],
        status=STATUSES[int(result.status[0])],
        active=int(result.active[0]),
        correction=float(result.correction[0]),
        barrier=rows.h[0],
    )
