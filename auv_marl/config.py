"""Frozen configuration dataclasses, one per concern, composed into :class:`EnvConfig`.

Every field documents its unit. ``__post_init__`` validates eagerly and raises
:class:`ConfigError` (a ``ValueError``) naming the field, the value and the valid
range, so a bad configuration fails where it is built, not mid-episode.
Derived quantities (steps per period, delay in steps, ...) are properties, never
stored defaults. Variants are made with :func:`dataclasses.replace`, which
re-runs the validation.

The defaults are the paper's values (Sun & Lin 2025, Table 3) and the project's
decisions where the paper is silent (docs/interpretation.md).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from auv_marl import solvers

__all__ = [
    "AGENT_LIMIT",
    "ANGLE_LIMIT",
    "CONFIG_CLASSES",
    "DELAY_STEP_LIMIT",
    "LENGTH_LIMIT",
    "OBSTACLE_LIMIT",
    "REWARD_FORMS",
    "SPEED_LIMIT",
    "STEP_LIMIT",
    "SUB_CONFIGS",
    "TIME_LIMIT",
    "CBFConfig",
    "ChannelConfig",
    "CommsConfig",
    "ConfigError",
    "CurrentConfig",
    "DynamicsConfig",
    "EnvConfig",
    "InitialStateConfig",
    "ObstacleConfig",
    "ObstacleSpec",
    "RandomObstacleFieldConfig",
    "RewardConfig",
    "TopologyConfig",
    "TrajectoryConfig",
    "VehicleConfig",
    "config_from_repr",
    "replace_fields",
]

_STEP_TOL = 1e-9

LENGTH_LIMIT = 1e6
"""Largest length a config takes (positions, distances, radii, ranges), m: 1000 km,
beyond any AUV mission, and far enough from float overflow that squared distances and
barrier values stay finite."""
SPEED_LIMIT = 1e4
"""Largest speed a config takes (vehicle bound, leader, obstacles), m/s (or rad/s)."""
ACCELERATION_LIMIT = 1e6
"""Largest acceleration bound, m/s^2 (or rad/s^2)."""
SMALLEST_BOUND = 1e-6
"""Smallest velocity or input bound, and smallest physics step (s): below it the bounds'
reciprocals (braking distances, observation scales) overflow."""
TIME_LIMIT = 1e7
"""Longest time a config takes (episode, periods, delays), s: about 116 days."""
STEP_LIMIT = 10**9
"""Most physics steps in an episode (max_time / dt)."""
DELAY_STEP_LIMIT = 10_000
"""Longest delay tau in physics steps: the delay line holds this many states per AUV
(800 kB each; ``Simulation`` also refuses a batch whose line would pass 2 GiB)."""
RATE_LIMIT = 1e6
"""Largest rate or gain (damping, decay sigma, residual gains, CBF alpha), in its unit."""
WEIGHT_LIMIT = 1e9
"""Largest reward weight, trigger weight or threshold scale."""
AGENT_LIMIT = 1024
"""Most followers n (the consensus and the pairwise barrier rows grow as n^2)."""
OBSTACLE_LIMIT = 10_000
"""Most obstacles m (fixed plus random)."""
SLOT_LIMIT = 1024
"""Most obstacle slots in an observation (``ObstacleConfig.max_observed``)."""
COUNT_LIMIT = 10**9
"""Largest other integer setting (intervals in steps, iteration limits)."""
SCALE_RANGE = (1e-3, 1e6)
"""Range of the observation scales (``EnvConfig.position_scale``, ``velocity_scale``)."""
ANGLE_LIMIT = 1e6
"""Largest angle (headings, phases, initial attitudes), rad."""
STATE_BOUNDS = (LENGTH_LIMIT,) * 3 + (ANGLE_LIMIT,) * 2 + (SPEED_LIMIT,) * 5
"""Bounds of the 10 components [x, y, z, theta, psi, u, v, w, q, r] of a state range."""


class ConfigError(ValueError):
    """A configuration value is out of its valid range."""


def replace_fields(instance: Any, changes: dict[str, Any], what: str) -> Any:
    """``dataclasses.replace(instance, **changes)``, with names that are not fields of
    ``instance`` refused first: a ValueError naming them (as ``what``) and the valid ones.
    The replaced config validates its values as any config does."""
    fields = {f.name for f in dataclasses.fields(instance)}
    unknown = sorted(set(changes) - fields)
    if unknown:
        raise ValueError(f"{what} {unknown} are unknown: expected some of {sorted(fields)}")
    return dataclasses.replace(instance, **changes) if changes else instance


def _fail(owner: str, name: str, value: Any, valid: str) -> NoReturn:
    raise ConfigError(f"{owner}.{name} = {value!r} is invalid: expected {valid}")


def _store(config: Any, name: str, value: Any) -> None:
    """Set a frozen config's field to its checked, normalised value (a Python float, int,
    bool, str or tuple: numpy scalars and arrays are taken and converted)."""
    object.__setattr__(config, name, value)


def _interval(low: float, high: float, low_open: bool, unit: str) -> str:
    left = "(" if low_open else "["
    suffix = f" {unit}" if unit else ""
    return f"a finite number in {left}{low:g}, {high:g}]{suffix}"


def _real(value: Any) -> float | None:
    """``value`` as a finite float if it is a real number (numpy scalars included, and
    0-d arrays of one; bools not), else None. A float32 or float16 scalar is read as the
    shortest decimal that gives it (np.float32(0.01) is 0.01, not 0.009999999776...),
    what its user wrote; -0.0 is 0.0 (for rng.uniform(0, x) and the repr)."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu":
        value = value[()]  # a 0-d array of a number: that number
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    try:
        if isinstance(value, np.floating) and value.dtype.itemsize < 8:
            number = float(np.format_float_positional(value, unique=True))
        else:
            number = float(value)
    except (OverflowError, TypeError, ValueError):
        return None
    return number + 0.0 if math.isfinite(number) else None


def _number(
    owner: str,
    name: str,
    value: Any,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a float (:func:`_real`), if it is in the interval from ``low``
    (excluded with ``low_open``) to ``high``."""
    number = _real(value)
    if number is None or number > high or number < low or (low_open and number == low):
        _fail(owner, name, value, _interval(low, high, low_open, unit))
    return number


def _count(owner: str, name: str, value: Any, minimum: int, maximum: int) -> int:
    """``value`` as an int, if it is an integer (numpy integers included, bools not) in
    [minimum, maximum]."""
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
        value = value[()]
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, numbers.Integral)
        or not minimum <= int(value) <= maximum
    ):
        _fail(owner, name, value, f"an integer in [{minimum}, {maximum}]")
    return int(value)


def _flag(owner: str, name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        _fail(owner, name, value, "True or False")
    return bool(value)


def _choice(owner: str, name: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in choices:
        _fail(owner, name, value, f"one of {choices}")
    return str(value)


def _whole_steps(owner: str, name: str, value: float, step: float) -> int:
    """Return ``value / step`` as an int, or fail if it is not a whole number."""
    ratio = value / step
    steps = round(ratio)
    if abs(ratio - steps) > _STEP_TOL * max(1.0, abs(ratio)):
        _fail(owner, name, value, f"a whole multiple of the physics step {step} s")
    return int(steps)


def _sequence(owner: str, name: str, value: Any, valid: str) -> list[Any]:
    """The items of a sequence (a tuple, list or array of one dimension or more), or
    fail with ``valid`` (a string, bytes, a mapping, a 0-d array or a scalar)."""
    if isinstance(value, (str, bytes, bytearray, memoryview, dict)) or not isinstance(
        value, (Sequence, np.ndarray)
    ):
        _fail(owner, name, value, valid)
    if isinstance(value, np.ndarray) and value.ndim == 0:
        _fail(owner, name, value, valid)
    return list(value)


def _vector(
    owner: str,
    name: str,
    value: Any,
    length: int | None,
    bound: float | Sequence[float],
    unit: str = "",
) -> tuple[float, ...]:
    """``value`` as a tuple of floats (:func:`_real` each), if it is a sequence of
    ``length`` (any length when None) real numbers, item k in [-bound_k, bound_k] (one
    bound for all, or one per item)."""
    count = f"{length} " if length is not None else ""
    if isinstance(bound, (int, float)):
        valid = f"a sequence of {count}finite numbers in [{-bound:g}, {bound:g}]"
    else:
        valid = f"a sequence of {count}finite numbers, item k within +/- {list(bound)}[k]"
    if unit:
        valid += f" {unit}"
    items = _sequence(owner, name, value, valid)
    if length is not None and len(items) != length:
        _fail(owner, name, value, valid)
    bounds = [bound] * len(items) if isinstance(bound, (int, float)) else list(bound)
    numbers_ = []
    for k, (item, limit) in enumerate(zip(items, bounds, strict=True)):
        number = _real(item)
        if number is None or abs(number) > limit:
            suffix = f" {unit}" if unit else ""
            _fail(
                owner, f"{name}[{k}]", item, f"a finite number in [{-limit:g}, {limit:g}]{suffix}"
            )
        numbers_.append(number)
    return tuple(numbers_)


def _matrix(
    owner: str, name: str, value: Any, width: int | None, bound: float
) -> tuple[tuple[float, ...], ...]:
    """``value`` as a tuple of rows (:func:`_vector` each, of ``width`` items)."""
    valid = "a sequence of rows of finite numbers"
    rows = _sequence(owner, name, value, valid)
    return tuple(_vector(owner, f"{name}[{k}]", row, width, bound) for k, row in enumerate(rows))


def _instance(owner: str, name: str, value: Any, kind: type) -> None:
    if not isinstance(value, kind):
        _fail(owner, name, value, f"an instance of {kind.__name__}")


def _set_number(
    config: Any, name: str, low: float, high: float, *, low_open: bool = False, unit: str = ""
) -> float:
    """Check ``config``'s field ``name`` with :func:`_number` and store the float."""
    owner = type(config).__name__
    value = _number(owner, name, getattr(config, name), low, high, low_open=low_open, unit=unit)
    _store(config, name, value)
    return value


def _set_count(config: Any, name: str, minimum: int, maximum: int) -> int:
    """Check ``config``'s field ``name`` with :func:`_count` and store the int."""
    value = _count(type(config).__name__, name, getattr(config, name), minimum, maximum)
    _store(config, name, value)
    return value


def _set_flag(config: Any, name: str) -> bool:
    """Check ``config``'s field ``name`` with :func:`_flag` and store the bool."""
    value = _flag(type(config).__name__, name, getattr(config, name))
    _store(config, name, value)
    return value


def _set_choice(config: Any, name: str, choices: Sequence[str]) -> str:
    """Check ``config``'s field ``name`` with :func:`_choice` and store the str."""
    value = _choice(type(config).__name__, name, getattr(config, name), choices)
    _store(config, name, value)
    return value


def _set_vector(
    config: Any, name: str, length: int | None, bound: float | Sequence[float], unit: str = ""
) -> tuple[float, ...]:
    """Check ``config``'s field ``name`` with :func:`_vector` and store the tuple."""
    value = _vector(type(config).__name__, name, getattr(config, name), length, bound, unit)
    _store(config, name, value)
    return value


def _set_matrix(
    config: Any, name: str, width: int | None, bound: float
) -> tuple[tuple[float, ...], ...]:
    """Check ``config``'s field ``name`` with :func:`_matrix` and store the rows."""
    value = _matrix(type(config).__name__, name, getattr(config, name), width, bound)
    _store(config, name, value)
    return value


RESIDUALS = ("zero", "damping", "nonlinear")
MODELS = ("linearised", "full")
"""The vehicle models (``DynamicsConfig.model``)."""
LINEARISATIONS = ("delayed", "continuous", "bare")
"""How the full model's feedback linearisation is evaluated (``VehicleConfig.linearisation``)."""


@dataclass(frozen=True)
class VehicleConfig:
    """The full 5-DOF vehicle of the paper's (7)-(22) (``DynamicsConfig.model = "full"``;
    auv_marl/vehicle.py, docs/realism.md has the sources).

    The defaults are a REMUS-100 (Prestero 2001, MIT MSc thesis "Verification of a
    six-degree of freedom simulation model for the REMUS autonomous underwater vehicle",
    Tables 2.3-2.6 and Appendix B), in his SNAME convention: each coefficient multiplies
    its term in the force sum (Y contains Y_v|v| v|v| + Y_uv u v + ...); the cross terms
    hold the added-mass Coriolis and Munk parts; the rigid-body Coriolis is added apart.
    """

    mass: float = 30.48
    """Mass m, kg (W / g, W = 299 N)."""
    inertia: tuple[float, float] = (3.45, 3.45)
    """[I_yy, I_zz] about the centre of buoyancy, kg m^2."""
    restoring: float = 5.86
    """z_g W, N m, of the pitch-restoring moment z_g W sin(theta) (z_g = 1.96 cm below the
    centre of buoyancy; neutral buoyancy, W = B = 299 N)."""
    added_mass: tuple[float, ...] = (-0.93, -35.5, 1.93, -35.5, -1.93, -1.93, -4.88, 1.93, -4.88)
    """[X_u., Y_v., Y_r., Z_w., Z_q., M_w., M_q., N_v., N_r.], kg, kg m, kg m^2."""
    quadratic_drag: tuple[float, ...] = (
        -1.62, -1310.0, 0.632, -131.0, -0.632, 3.18, -188.0, -3.18, -94.0
    )  # fmt: skip
    """[X_u|u|, Y_v|v|, Y_r|r|, Z_w|w|, Z_q|q|, M_w|w|, M_q|q|, N_v|v|, N_r|r|] (Appendix B,
    the values Prestero adjusted to his field data)."""
    cross_terms: tuple[float, ...] = (
        -35.5, -1.93, 35.5, -1.93, -28.6, 5.22, -28.6, -5.22, 24.0, -2.0, -24.0, -2.0
    )  # fmt: skip
    """[X_wq, X_qq, X_vr, X_rr, Y_uv, Y_ur, Z_uw, Z_uq, M_uw, M_uq, N_uv, N_ur]."""
    linearisation: str = "delayed"
    """"delayed": the paper's feedback linearisation (22) from the state measured
    ``DynamicsConfig.delay`` ago, held over a physics step (it leaves a residual f);
    "continuous": from the true state at every stage of the integrator (the perfect
    linearisation: the closed loop is (23) with f = 0); "bare": none, tau = 0 (the hull
    alone, whatever the controller asks: for studies of the hydrodynamics)."""
    residual_bound: float = 2.0
    """The bound on the translational residual ||f_T|| the shield's braking and the
    off-window rule assume in the steps to come, m/s^2 (no analytic bound exists;
    docs/realism.md gives the measured one). The shield poses each step on the drift the
    vehicle model predicts for it and counts a step the vehicle cannot be braked in
    (docs/safety.md, "The full vehicle"); a larger bound brakes earlier."""

    def __post_init__(self) -> None:
        _set_number(self, "mass", 1e-3, 1e9, low_open=False, unit="kg")
        inertia = _set_vector(self, "inertia", 2, 1e9, "kg m^2")
        if min(inertia) <= 0.0:
            _fail("VehicleConfig", "inertia", self.inertia, "values > 0 kg m^2")
        _set_number(self, "restoring", -1e9, 1e9, unit="N m")
        _set_vector(self, "added_mass", 9, 1e9)
        _set_vector(self, "quadratic_drag", 9, 1e9)
        _set_vector(self, "cross_terms", 12, 1e9)
        _set_choice(self, "linearisation", LINEARISATIONS)
        _set_number(self, "residual_bound", 0.0, ACCELERATION_LIMIT, unit="m/s^2")
        mass = np.array(
            [
                [self.mass - self.added_mass[0], 0, 0, 0, 0],
                [0, self.mass - self.added_mass[1], 0, 0, -self.added_mass[2]],
                [0, 0, self.mass - self.added_mass[3], -self.added_mass[4], 0],
                [0, 0, -self.added_mass[5], inertia[0] - self.added_mass[6], 0],
                [0, -self.added_mass[7], 0, 0, inertia[1] - self.added_mass[8]],
            ]
        )
        if np.linalg.eigvalsh(0.5 * (mass + mass.T)).min() <= 0.0:
            _fail(
                "VehicleConfig",
                "added_mass",
                self.added_mass,
                "a mass matrix M = M_RB + M_A whose symmetric part is positive definite",
            )


@dataclass(frozen=True)
class DynamicsConfig:
    """Feedback-linearised 5-DOF model (23)/(25): dx/dt = v, dv/dt = f(x(t-tau), v(t-tau)) + h(t) u.

    The state of each AUV is x = [x, y, z, theta, psi] (m, m, m, rad, rad) and
    v = [u, v, w, q, r] (m/s, m/s, m/s, rad/s, rad/s).
    """

    dt: float = 0.01
    """Physics (integration) step h, s. Paper: 0.01."""
    delay: float = 0.03
    """Inner state delay tau of the residual f, s; a whole number of steps. Paper: 0.03."""
    v_max: float = 20.0
    """Velocity bound v_m, applied per component to v, (m/s or rad/s). Paper: 20. Model (23)
    clips at it exactly; the full vehicle is not clipped (its drag bounds it), only the
    shield's input box keeps its commanded rates within it."""
    u_max: float = 10.0
    """Actuator bound u_m, applied per component to u, (m/s^2 or rad/s^2). Paper: 10."""
    residual: str = "zero"
    """The residual f: "zero", "damping" (-c v(t-tau)) or "nonlinear" (see dynamics.py)."""
    damping: float = 0.1
    """Linear damping coefficient c of the "damping" and "nonlinear" residuals, 1/s."""
    drag: float = 0.2
    """Saturating drag gain of the "nonlinear" residual (-drag * tanh(v(t-tau))), m/s^2."""
    restoring: float = 0.5
    """Pitch restoring gain of the "nonlinear" residual (-restoring * sin(theta(t-tau))), 1/s^2."""
    model: str = "linearised"
    """"linearised", the paper's (23) (the residual f as ``residual`` says), or "full", the
    5-DOF vehicle (7)-(22) under its feedback linearisation (``vehicle``), whose residual
    is what the linearisation misses (``residual`` must then be "zero")."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    """The full model's vehicle (a REMUS-100 by default); used with model = "full"."""

    def __post_init__(self) -> None:
        _set_choice(self, "model", MODELS)
        _instance("DynamicsConfig", "vehicle", self.vehicle, VehicleConfig)
        _set_number(self, "dt", SMALLEST_BOUND, 1.0, unit="s")
        _set_number(self, "delay", 0.0, TIME_LIMIT, low_open=True, unit="s")
        if (
            not 1
            <= _whole_steps("DynamicsConfig", "delay", self.delay, self.dt)
            <= DELAY_STEP_LIMIT
        ):
            _fail(
                "DynamicsConfig",
                "delay",
                self.delay,
                f"between one and {DELAY_STEP_LIMIT} physics steps of dt = {self.dt} s (the "
                f"delay line holds that many states per AUV)",
            )
        _set_number(self, "v_max", SMALLEST_BOUND, SPEED_LIMIT, unit="m/s")
        _set_number(self, "u_max", SMALLEST_BOUND, ACCELERATION_LIMIT, unit="m/s^2")
        _set_choice(self, "residual", RESIDUALS)
        for name in ("damping", "drag", "restoring"):
            _set_number(self, name, 0.0, RATE_LIMIT)
        if self.model == "full" and self.residual != "zero":
            _fail(
                "DynamicsConfig",
                "residual",
                self.residual,
                '"zero" with model = "full" (its residual is what the linearisation misses)',
            )
        if self.model == "linearised" and self.vehicle != VehicleConfig():
            _fail(
                "DynamicsConfig",
                "vehicle",
                self.vehicle,
                'the default VehicleConfig with model = "linearised" (it acts with "full" only)',
            )

    @property
    def delay_steps(self) -> int:
        """tau / h, the delay in physics steps."""
        return round(self.delay / self.dt)

    @property
    def translational_drift_bound(self) -> float:
        """A bound on ||f_T|| (the translational residual) over |v_k| <= v_max, m/s^2."""
        if self.model == "full":
            return self.vehicle.residual_bound
        if self.residual == "zero":
            return 0.0
        per_component = self.damping * self.v_max
        if self.residual == "nonlinear":
            per_component += self.drag * math.tanh(self.v_max)
        return math.sqrt(3.0) * per_component

    @property
    def lipschitz(self) -> tuple[float, float]:
        """(alpha_f, beta_f) of Assumption 2 for the configured residual."""
        if self.residual == "zero":
            return 0.0, 0.0
        if self.residual == "damping":
            return 0.0, self.damping
        return self.restoring, self.damping + self.drag


TRAJECTORIES = ("helix", "transect", "lawnmower", "figure_eight")


@dataclass(frozen=True)
class TrajectoryConfig:
    """The virtual leader's reference trajectory; its pitch and yaw follow its velocity."""

    kind: str = "helix"
    """"helix" (57), "transect", "lawnmower" or "figure_eight"."""
    radius: float = 320.0
    """Helix radius, m; figure-eight half-width; lawnmower leg length. Paper: 320."""
    period: float = 500.0
    """Helix period, s; figure-eight period. Paper: 500."""
    speed: float = 4.0
    """Along-track speed of the transect and lawnmower, m/s."""
    climb_rate: float = 0.06
    """dz/dt of the helix and transect, m/s. Paper: 0.06."""
    depth_offset: float = 10.0
    """z(0) of the trajectory, m (the paper's sign was lost; +10 puts the obstacles on the path)."""
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Helix centre / start point of the other trajectories, m."""
    heading: float = 0.0
    """Initial heading of the transect and lawnmower legs, rad."""
    lane_spacing: float = 40.0
    """Lawnmower distance between legs, m."""

    def __post_init__(self) -> None:
        _set_choice(self, "kind", TRAJECTORIES)
        _set_number(self, "radius", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_number(self, "period", 1e-3, TIME_LIMIT, low_open=True, unit="s")  # rates finite
        _set_number(self, "speed", 0.0, SPEED_LIMIT, low_open=True, unit="m/s")
        _set_number(self, "lane_spacing", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_number(self, "climb_rate", -SPEED_LIMIT, SPEED_LIMIT, unit="m/s")
        _set_number(self, "depth_offset", -LENGTH_LIMIT, LENGTH_LIMIT, unit="m")
        _set_number(self, "heading", -ANGLE_LIMIT, ANGLE_LIMIT, unit="rad")
        _set_vector(self, "origin", 3, LENGTH_LIMIT, "m")
        if self.kind in ("helix", "figure_eight"):
            # The leader's speed in the plane is about 2 pi radius / period and its
            # acceleration (2 pi / period)^2 radius (the figure eight's peaks are at most
            # twice and four times those).
            acceleration = (4.0 * math.pi / self.period) ** 2 * self.radius
            if acceleration > ACCELERATION_LIMIT:
                _fail(
                    "TrajectoryConfig",
                    "period",
                    self.period,
                    f"a leader acceleration (4 pi / period)^2 radius <= {ACCELERATION_LIMIT:g} "
                    f"m/s^2 for radius {self.radius:g} m (it is {acceleration:.3g})",
                )
            shortest = 4.0 * math.pi * self.radius / SPEED_LIMIT
            if 4.0 * math.pi * self.radius / self.period > SPEED_LIMIT:
                _fail(
                    "TrajectoryConfig",
                    "period",
                    self.period,
                    f">= 4 pi radius / {SPEED_LIMIT:g} m/s = {shortest:g} s for radius "
                    f"{self.radius:g} m (a leader faster than {SPEED_LIMIT:g} m/s)",
                )


TOPOLOGIES = ("all_pinned", "chain", "mixed_tree", "ring_one_pin", "custom")


@dataclass(frozen=True)
class TopologyConfig:
    """Directed communication graph of the followers plus the leader's pinning.

    ``adjacency[i][j] = 1`` when follower i receives follower j's broadcasts;
    ``pinning[i] = 1`` when follower i receives the leader. Presets build both;
    "custom" uses the two fields as given.
    """

    preset: str = "mixed_tree"
    """"all_pinned", "chain", "mixed_tree", "ring_one_pin" or "custom"."""
    adjacency: tuple[tuple[float, ...], ...] | None = None
    """(n, n) adjacency a_ij, only with preset "custom"; a_ii must be 0."""
    pinning: tuple[float, ...] | None = None
    """(n,) pinning gains c_i in {0, 1}, only with preset "custom"."""

    def __post_init__(self) -> None:
        _set_choice(self, "preset", TOPOLOGIES)
        if self.preset == "custom":
            if self.adjacency is None or self.pinning is None:
                _fail("TopologyConfig", "preset", self.preset, "adjacency and pinning both given")
        else:
            for name in ("adjacency", "pinning"):
                if getattr(self, name) is not None:
                    _fail(
                        "TopologyConfig",
                        name,
                        getattr(self, name),
                        'None unless preset == "custom"',
                    )
            return
        # Numbers here; 0 or 1 and a spanning tree are checked by topology.build_graph,
        # the n x n shape by EnvConfig.
        _set_matrix(self, "adjacency", None, WEIGHT_LIMIT)
        _set_vector(self, "pinning", None, WEIGHT_LIMIT)


CHANNELS = ("ideal", "acoustic")
"""The communication channels (``ChannelConfig.kind``)."""
ACCESS_RULES = ("none", "tdma")
"""The medium-access rules of the acoustic channel (``ChannelConfig.access``)."""
SOUND_SPEED_RANGE = (1.0, 1e5)
"""Range of ``ChannelConfig.sound_speed``, m/s (water: about 1500)."""
FLIGHT_STEP_LIMIT = 100_000
"""Most physics steps a message may spend in flight (range / sound speed plus its
duration): each sender keeps a ring of this many messages at most."""


@dataclass(frozen=True)
class ChannelConfig:
    """The channel broadcasts travel through (docs/communication.md).

    ``"ideal"``, the paper's: a broadcast reaches every receiver at the instant it is
    sent, always. ``"acoustic"``: a message from a sender at distance d starts to arrive
    d / ``sound_speed`` after it is sent (the distance at the send instant) and is
    delivered once wholly received, ``message_bits / bit_rate`` later; it is lost beyond
    ``max_range``, and else with probability
    1 - (1 - ``loss_probability``) (1 - 1 / (1 + exp(-(d - ``loss_range``) / ``loss_width``)));
    with ``collisions``, two messages whose receptions overlap at a receiver are both
    lost, and so is a message that arrives while the receiver transmits (half duplex).
    A sender whose modem is still transmitting cannot broadcast.
    """

    kind: str = "ideal"
    """"ideal" (the paper's; the default) or "acoustic"."""
    sound_speed: float = 1500.0
    """Speed of sound c, m/s (sea water: 1450-1550)."""
    max_range: float = 2000.0
    """Messages to a receiver farther than this from the sender are lost, m."""
    loss_probability: float = 0.0
    """Chance that a message within range is lost whatever its range, in [0, 1]."""
    loss_range: float | None = None
    """Range at which the range-dependent loss reaches 1/2, m (logistic in range); None:
    no range-dependent loss."""
    loss_width: float = 100.0
    """Width of the logistic range-dependent loss, m (it rises from 12 % to 88 % over
    4 widths about ``loss_range``)."""
    bit_rate: float | None = None
    """Modem bit rate, bit/s; None: a message takes no time to send (no busy sender, no
    collisions). WHOI Micromodem PSK: 5400; FSK: 80."""
    message_bits: int = 384
    """Length of a state message, bits (10 float32 numbers and an 8-byte header)."""
    collisions: bool = True
    """Whether overlapping receptions at a receiver (and receptions while it transmits)
    are lost (with a ``bit_rate`` only: messages that take no time never overlap)."""
    access: str = "none"
    """Medium access: ``"none"``, a sender transmits as soon as its modem is free;
    ``"tdma"``, follower i (0-based) may start a transmission only at the start of its
    slot, the i-th of a frame of n slots of ``tdma_slot`` (collision-free while the
    slot exceeds the message's duration by the spread of the propagation delays)."""
    tdma_slot: float = 0.1
    """Length of a TDMA slot, s, a whole number of physics steps and at least the message
    duration (0.1 s: a 384-bit message at 5400 bit/s, 71 ms, and a 29 ms guard, 43 m of
    sound)."""

    def __post_init__(self) -> None:
        owner = "ChannelConfig"
        _set_choice(self, "kind", CHANNELS)
        _set_number(self, "sound_speed", *SOUND_SPEED_RANGE, unit="m/s")
        _set_number(self, "max_range", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_number(self, "loss_probability", 0.0, 1.0)
        if self.loss_range is not None:
            _set_number(self, "loss_range", 0.0, LENGTH_LIMIT, unit="m")
        _set_number(self, "loss_width", 1e-3, LENGTH_LIMIT, unit="m")
        if self.bit_rate is not None:
            _set_number(self, "bit_rate", 1e-3, 1e12, low_open=False, unit="bit/s")
        _set_count(self, "message_bits", 1, COUNT_LIMIT)
        _set_flag(self, "collisions")
        _set_choice(self, "access", ACCESS_RULES)
        _set_number(self, "tdma_slot", 0.0, TIME_LIMIT, low_open=True, unit="s")
        if self.kind == "ideal":  # (nothing set is silently ignored)
            for item in dataclasses.fields(self):
                if item.name != "kind" and getattr(self, item.name) != item.default:
                    _fail(
                        owner,
                        item.name,
                        getattr(self, item.name),
                        f'its default, {item.default!r}, with kind = "ideal" (it acts with '
                        'kind = "acoustic" only)',
                    )
            return
        if self.duration > TIME_LIMIT:
            _fail(owner, "bit_rate", self.bit_rate, f"a message duration <= {TIME_LIMIT:g} s")
        if self.access == "tdma" and self.tdma_slot < self.duration:
            _fail(
                owner,
                "tdma_slot",
                self.tdma_slot,
                f">= the message duration message_bits / bit_rate = {self.duration:g} s",
            )

    @property
    def duration(self) -> float:
        """Time to send one message, message_bits / bit_rate, s (0 without a bit rate)."""
        return 0.0 if self.bit_rate is None else self.message_bits / self.bit_rate

    def flight_steps(self, dt: float) -> int:
        """Most physics steps a message is in flight: ceil((max_range / c + duration) /
        dt), plus one (the step it is sent in)."""
        return math.ceil((self.max_range / self.sound_speed + self.duration) / dt) + 1


COMM_MODES = ("event", "periodic", "continuous", "learned")


@dataclass(frozen=True)
class CommsConfig:
    """Intermittent windows (T, omega) and the broadcast rule (28)."""

    mode: str = "event"
    """"event" (trigger (28)), "periodic" (every k steps in windows), "continuous" or "learned"."""
    period: float = 1.0
    """Window period T, s (the paper does not state it: docs/interpretation.md)."""
    window: float = 0.8
    """Active part omega of each period, s; tau < omega <= T. Paper: 0.8."""
    beta1: float = 1e-6
    """Weight beta_1 of Theta_i in (28), dimensionless. Paper: 1e-6."""
    beta2: float = 400.0
    """Threshold scale beta_2 of (28), (m^2 + (m/s)^2). Paper: 400."""
    sigma: float = 0.1
    """Threshold decay rate sigma of (28), 1/s. Paper: 0.1."""
    threshold_divisor: float | None = None
    """Divisor of beta_2 in (28); None means n (the number of followers, literal reading)."""
    threshold_floor: float = 0.0
    """epsilon, added to the threshold of (28): (beta_2 / divisor) exp(-sigma t) + epsilon,
    (m^2 + (m/s)^2). 0 (the paper's trigger) lets the threshold decay to nothing, so the
    broadcasts return to nearly every step late in a run; epsilon > 0 is the mixed trigger
    of the event-triggered literature, which bounds the long-run broadcast rate at the
    cost of a consensus error of order sqrt(epsilon) (docs/reproduction.md, "A floor under
    the threshold"). Acts in modes "event" and "learned" (the trigger's); refused in the
    others."""
    periodic_interval: int = 10
    """Broadcast interval of mode "periodic", physics steps, counted from each window start."""
    force_window_start: bool = True
    """Sample and broadcast at each window start kT (the paper's t_{i,0}^k = kT)."""
    near_obstacle_radius: float = 30.0
    """Within this distance of an obstacle centre, off-windows are suppressed, m (about 2 D_s)."""
    near_obstacle_braking: bool = True
    """Also suppress them while an AUV approaching an obstacle (or another AUV) could not
    stop after coasting through an off-window: coasting T - omega with the approach pushed
    by the drift and the obstacle's acceleration bounds, then braking with the shield's
    sampled-data braking b (:func:`auv_marl.barrier.braking_table`). Keeps the CBF's braking
    assumption true at any speed; at the paper's speeds the radius rule alone decides."""
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    """What the broadcasts travel through: ideal (the paper's) or acoustic."""

    def __post_init__(self) -> None:
        _set_choice(self, "mode", COMM_MODES)
        _instance("CommsConfig", "channel", self.channel, ChannelConfig)
        period = _set_number(self, "period", 0.0, TIME_LIMIT, low_open=True, unit="s")
        window = self.window  # (as given, for the message)
        if _set_number(self, "window", 0.0, TIME_LIMIT, low_open=True, unit="s") > period:
            _fail("CommsConfig", "window", window, f"omega <= T = CommsConfig.period = {period} s")
        for name in ("beta1", "beta2"):
            _set_number(self, name, 0.0, WEIGHT_LIMIT)
        _set_number(self, "sigma", 0.0, RATE_LIMIT, unit="1/s")
        if self.threshold_divisor is not None:
            _set_number(self, "threshold_divisor", 1e-9, 1e9)
        if _set_number(self, "threshold_floor", 0.0, WEIGHT_LIMIT) > 0 and self.mode not in (
            "event",
            "learned",
        ):
            _fail(
                "CommsConfig",
                "threshold_floor",
                self.threshold_floor,
                f'0 with mode = {self.mode!r} (it acts on the trigger (28) of modes "event" '
                'and "learned" only)',
            )
        _set_count(self, "periodic_interval", 1, COUNT_LIMIT)
        _set_number(self, "near_obstacle_radius", 0.0, LENGTH_LIMIT, unit="m")
        for name in ("force_window_start", "near_obstacle_braking"):
            _set_flag(self, name)


@dataclass(frozen=True)
class ObstacleSpec:
    """A spherical obstacle: p(t) = centre + velocity t + amplitude sin(2 pi t / period + phase)."""

    centre: tuple[float, float, float]
    """Centre at t = 0, m."""
    safety_distance: float = 15.0
    """D_s = R_0 + R_o: the AUV-centre to obstacle-centre contact distance, m. Paper: 15."""
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant drift velocity, m/s."""
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Amplitude of a sinusoidal oscillation, m."""
    period: float = 60.0
    """Oscillation period, s."""
    phase: float = 0.0
    """Oscillation phase, rad."""

    def __post_init__(self) -> None:
        _set_vector(self, "centre", 3, LENGTH_LIMIT, "m")
        _set_number(self, "safety_distance", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_vector(self, "velocity", 3, SPEED_LIMIT, "m/s")
        _set_vector(self, "amplitude", 3, LENGTH_LIMIT, "m")
        _set_number(self, "period", 1e-3, TIME_LIMIT, unit="s")
        _set_number(self, "phase", -ANGLE_LIMIT, ANGLE_LIMIT, unit="rad")
        if math.hypot(*self.velocity) > SPEED_LIMIT:
            _fail("ObstacleSpec", "velocity", self.velocity, f"a speed <= {SPEED_LIMIT:g} m/s")
        if self.speed_bound > SPEED_LIMIT or self.acceleration_bound > ACCELERATION_LIMIT:
            _fail(
                "ObstacleSpec",
                "period",
                self.period,
                f"an oscillation of amplitude {self.amplitude} m no faster than "
                f"{SPEED_LIMIT:g} m/s and {ACCELERATION_LIMIT:g} m/s^2 (it reaches "
                f"{self.speed_bound:.3g} m/s and {self.acceleration_bound:.3g} m/s^2)",
            )

    @property
    def speed_bound(self) -> float:
        """v_mo: an upper bound on the obstacle's speed, m/s."""
        omega = 2.0 * math.pi / self.period
        return math.hypot(*self.velocity) + omega * math.hypot(*self.amplitude)

    @property
    def acceleration_bound(self) -> float:
        """u_mo: an upper bound on the obstacle's acceleration, m/s^2."""
        omega = 2.0 * math.pi / self.period
        return omega**2 * math.hypot(*self.amplitude)


@dataclass(frozen=True)
class RandomObstacleFieldConfig:
    """Seeded random obstacles placed along the leader's path at each reset."""

    count: int = 5
    """Number of obstacles (fixed, so the spaces are fixed)."""
    time_range: tuple[float, float] = (8.0, 40.0)
    """Leader times whose positions anchor the obstacles, s."""
    lateral_spread: float = 8.0
    """Standard deviation of the offset from the path, m."""
    safety_distance_range: tuple[float, float] = (8.0, 15.0)
    """Range of D_s, m."""
    max_speed: float = 0.0
    """Maximum drift speed of each obstacle, m/s (0 = static)."""
    start_clearance: float = 12.0
    """Each centre is at least D_s + this from the leader's start, m (AUVs start near it)."""

    def __post_init__(self) -> None:
        owner = "RandomObstacleFieldConfig"
        _set_count(self, "count", 1, OBSTACLE_LIMIT)
        given = self.time_range  # (as given, for the message)
        times = _set_vector(self, "time_range", 2, TIME_LIMIT, "s")
        if not 0 <= times[0] <= times[1]:
            _fail(owner, "time_range", given, "0 <= start <= end")
        _set_number(self, "lateral_spread", 0.0, LENGTH_LIMIT, unit="m")
        given = self.safety_distance_range
        distances = _set_vector(self, "safety_distance_range", 2, LENGTH_LIMIT, "m")
        if not 0 < distances[0] <= distances[1]:
            _fail(owner, "safety_distance_range", given, "0 < low <= high")
        _set_number(self, "max_speed", 0.0, SPEED_LIMIT, unit="m/s")
        _set_number(self, "start_clearance", 0.0, LENGTH_LIMIT, unit="m")


SLOT_ORDERS = ("distance", "barrier")
"""The orders of the observation's obstacle slots (``ObstacleConfig.slot_order``)."""


@dataclass(frozen=True)
class ObstacleConfig:
    """Fixed obstacles, a random field, or both."""

    obstacles: tuple[ObstacleSpec, ...] = ()
    """Fixed obstacles."""
    random_field: RandomObstacleFieldConfig | None = None
    """If set, this many random obstacles are added at each reset."""
    sensing_range: float = 60.0
    """An agent observes obstacles whose centre is within this distance, m."""
    max_observed: int = 3
    """Obstacle slots in each observation (padded with a mask)."""
    slot_order: str = "barrier"
    """Which sensed obstacles fill the slots, and in what order: ``"barrier"`` (the
    default since observation v2), the most critical first, by the barrier value h (75)
    of the agent and the obstacle (lowest first; inside D_s before all), so an obstacle
    approached fast is seen before a nearer one left behind; ``"distance"``, the nearest
    centres first (v1's only order)."""

    def __post_init__(self) -> None:
        owner = "ObstacleConfig"
        specs = _sequence(owner, "obstacles", self.obstacles, "a sequence of ObstacleSpec")
        for k, spec in enumerate(specs):
            _instance(owner, f"obstacles[{k}]", spec, ObstacleSpec)
        _store(self, "obstacles", tuple(specs))
        if self.random_field is not None:
            _instance(owner, "random_field", self.random_field, RandomObstacleFieldConfig)
        if self.count > OBSTACLE_LIMIT:
            raise ConfigError(
                f"ObstacleConfig.obstacles and random_field.count: {self.count} obstacles in "
                f"all is invalid: expected at most {OBSTACLE_LIMIT}"
            )
        _set_number(self, "sensing_range", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_count(self, "max_observed", 0, SLOT_LIMIT)
        _set_choice(self, "slot_order", SLOT_ORDERS)

    @property
    def count(self) -> int:
        """Total number of obstacles m."""
        extra = self.random_field.count if self.random_field is not None else 0
        return len(self.obstacles) + extra


REWARD_FORMS = ("integral", "bounded")
"""How the running terms are formed (docs/tasks.md): ``integral`` (the scenarios of
release 0: time integrals of the raw errors, unbounded), ``bounded`` (the RL tasks of
version 1: per-decision means, the tracking term saturating in [-1, 0])."""


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the per-agent reward terms; each term is reported in infos["reward_<term>"].

    With ``form = "integral"`` running terms are integrated over the decision interval
    (rate x seconds); with ``form = "bounded"`` they are averaged over it (rates), and the
    tracking term is the mean of x / (1 + x), x = ||e_p|| / error_scales[0] + ||e_v|| /
    error_scales[1] + ||e_att|| / error_scales[2], plus ``shaping`` times the
    potential-based shaping gamma Phi(s') - Phi(s), Phi = -x (docs/tasks.md). The broadcast
    cost is per broadcast and the collision penalty per event in both forms.
    """

    tracking: float = 1.0
    """Weight of -||x_i - delta_i - x_0|| - ||v_i - v_0||, per (m or m/s) per second
    (``bounded``: of the saturated error, per decision)."""
    form: str = "integral"
    """One of :data:`REWARD_FORMS`."""
    error_scales: tuple[float, float, float] = (10.0, 5.0, 1.0)
    """(m, m/s, rad): the errors that count as 1 in the bounded tracking term's x."""
    shaping: float = 0.0
    """Weight of the potential-based shaping gamma Phi(s') - Phi(s) (``bounded`` only)."""
    shaping_gamma: float = 0.99
    """The discount in the shaping term: the learner's own gamma keeps the optimal policy
    unchanged (Ng, Harada & Russell 1999)."""
    control_effort: float = 0.01
    """Weight of -||u_i / u_m||^2, per second."""
    broadcast: float = 0.05
    """Cost of one broadcast."""
    charge_forced_broadcasts: bool = True
    """Whether the forced window-start samples (``CommsConfig.force_window_start``) pay the
    broadcast cost too; no policy can avoid them, so False charges only the optional
    broadcasts (the trigger's or the policy's)."""
    collision: float = 100.0
    """Penalty for a collision (d < D_s), once."""
    safety_margin: float = 1.0
    """Weight of -(1 - (d - D_s) / margin) inside the margin, per second."""
    margin: float = 5.0
    """Width of the safety margin beyond D_s, m."""
    shield_correction: float = 0.0
    """Weight of -||u_shielded - u|| / u_m, per second: what the CBF shield changed of the
    policy's input (0 without a shield), so a shielded policy pays for leaning on it."""
    neighbour_tracking: float = 0.0
    """Weight of the mean weighted tracking term of the followers that receive this one's
    broadcasts (its out-neighbours; 0 for a follower nobody listens to): credit for the
    broadcasts a follower makes, which help their tracking, not its own."""

    def __post_init__(self) -> None:
        weights = ("tracking", "control_effort", "broadcast", "collision", "safety_margin")
        for name in (*weights, "shield_correction", "neighbour_tracking"):
            _set_number(self, name, 0.0, WEIGHT_LIMIT)
        _set_number(self, "margin", 0.0, LENGTH_LIMIT, low_open=True, unit="m")
        _set_flag(self, "charge_forced_broadcasts")
        _set_choice(self, "form", REWARD_FORMS)
        valid = f"a sequence of 3 numbers in (0, {LENGTH_LIMIT:g}] (m, m/s, rad)"
        try:
            _set_vector(self, "error_scales", 3, LENGTH_LIMIT)
        except ConfigError:
            _fail("RewardConfig", "error_scales", self.error_scales, valid)
        if not all(scale > 0.0 for scale in self.error_scales):
            _fail("RewardConfig", "error_scales", self.error_scales, valid)
        _set_number(self, "shaping", 0.0, WEIGHT_LIMIT)
        _set_number(self, "shaping_gamma", 0.0, 1.0)
        if self.shaping and self.form != "bounded":
            raise ConfigError(
                f"RewardConfig.shaping = {self.shaping!r} needs form = 'bounded' "
                f"(form = {self.form!r}): the integral form has no potential"
            )


@dataclass(frozen=True)
class InitialStateConfig:
    """Uniform ranges of the followers' initial states (paper Table 2), drawn at each reset."""

    low: tuple[float, ...] = (315.0, -5.0, -1.0, -math.pi / 4, 0.0, 0.0, 0.0, -0.5, -0.2, -0.2)
    """Lower bounds of [x, y, z, theta, psi, u, v, w, q, r] (SI units)."""
    high: tuple[float, ...] = (325.0, 5.0, 0.0, math.pi / 4, math.pi, 5.0, 5.0, 0.0, 0.2, 0.2)
    """Upper bounds of the same (SI units)."""
    relative_to_leader: bool = False
    """If True the bounds are offsets from the leader's state at t = 0."""

    def __post_init__(self) -> None:
        _set_flag(self, "relative_to_leader")
        _set_vector(self, "low", 10, STATE_BOUNDS)
        _set_vector(self, "high", 10, STATE_BOUNDS)
        for k, (lo, hi) in enumerate(zip(self.low, self.high, strict=True)):
            if lo > hi:
                _fail("InitialStateConfig", f"low[{k}]", lo, f"<= high[{k}] = {hi}")


INPUT_BOUNDS = ("box", "norm")


@dataclass(frozen=True)
class CBFConfig:
    """The zeroing-CBF QP filter (75)-(78) of the expert and the shield."""

    alpha: float = 0.1
    """Gain of kappa(h) = alpha h^3 in the ZCBF condition, 1/(m^2/s^2) s^-1. Paper: 0.1."""
    input_bound: str = "box"
    """"box" (|u_k| <= u_m, linear, exact) or "norm" (||u|| <= u_m, by tangent cuts)."""
    agent_share: float = 0.5
    """Share of an AUV-AUV constraint each of the two AUVs takes (Wang-Ames-Egerstedt 2017)."""
    tolerance: float = 1e-6
    """A returned action satisfies every constraint to within this, m^2/s^2 (per unit |dp|)."""
    slack_weight: float = 1e3
    """Weight of the squared slack (m/s^2) in the relaxed QP, used when the QP is infeasible
    (much larger weights leave OSQP's ADMM ill-conditioned: 1e4 took 15k iterations)."""
    max_iter: int = 20000
    """OSQP iteration limit per solve."""
    closed_form: bool = True
    """Solve the QP in closed form when its KKT conditions hold with one active barrier row
    and no active input bound (checked; the result is the QP's exact solution); the solver
    takes every other case. False sends every QP to the solver."""
    solver: str = "auto"
    """The QP backend: "auto" (= "active_set", compiled and batched), "active_set", "osqp",
    or a name registered with :func:`auv_marl.solvers.register`."""
    sampled_data: bool = True
    """Add to every barrier row the condition that the next physics instant is still
    brakeable under the zero-order hold, and bound the input so that no velocity component
    saturates within the step (see :mod:`auv_marl.barrier`; docs/safety.md). Only ever
    tightens (77); False gives the paper's (77) alone."""

    def __post_init__(self) -> None:
        _set_number(self, "alpha", 0.0, RATE_LIMIT, low_open=True)
        _set_choice(self, "input_bound", INPUT_BOUNDS)
        _set_number(self, "agent_share", 0.0, 1.0, low_open=True)
        _set_number(self, "tolerance", 1e-12, 1.0)
        _set_number(self, "slack_weight", 1e-6, 1e12)
        _set_count(self, "max_iter", 1, COUNT_LIMIT)
        _set_flag(self, "closed_form")
        _set_flag(self, "sampled_data")
        _set_choice(self, "solver", solvers.names())


CURRENT_LIMIT = 10.0
"""Fastest ocean current a config takes (its mean, or its deviation), m/s: the strongest
tidal streams run at about 5 m/s."""


@dataclass(frozen=True)
class CurrentConfig:
    """The water's velocity over ground, the same at every AUV (docs/realism.md).

    c(t) = ``mean`` + g(t), with each component of g a first-order Gauss-Markov process
    of stationary standard deviation ``deviation`` and correlation time
    ``correlation_time``: g(t + h) = phi g(t) + deviation sqrt(1 - phi^2) n, phi =
    exp(-h / correlation_time), n standard normal (drawn per env and step from a
    counter-based stream keyed at reset), g(0) drawn from the stationary law. The
    model's rates are the vehicles' velocities through the water, so the positions move
    at v + c over ground (Fossen's relative-velocity form for an irrotational current).
    The default is still water.
    """

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The mean current [north/x, east/y, down/z], m/s, in the world frame."""
    deviation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Stationary standard deviation of each component's Gauss-Markov part, m/s."""
    correlation_time: float = 300.0
    """Correlation time of the Gauss-Markov part, s."""

    def __post_init__(self) -> None:
        _set_vector(self, "mean", 3, CURRENT_LIMIT, "m/s")
        deviation = _set_vector(self, "deviation", 3, CURRENT_LIMIT, "m/s")
        if min(deviation) < 0.0:
            _fail("CurrentConfig", "deviation", self.deviation, "values >= 0 m/s")
        _set_number(self, "correlation_time", 1e-3, TIME_LIMIT, low_open=True, unit="s")
        default = CurrentConfig.__dataclass_fields__["correlation_time"].default
        if not any(deviation) and self.correlation_time != default:  # (nothing ignored)
            _fail(
                "CurrentConfig",
                "correlation_time",
                self.correlation_time,
                f"its default, {default}, without a deviation (it acts on the Gauss-Markov "
                "part only)",
            )

    @property
    def is_still(self) -> bool:
        """Whether there is no current at all (the default)."""
        return not any(self.mean) and not any(self.deviation)

    @property
    def varies(self) -> bool:
        """Whether the current has a random (Gauss-Markov) part."""
        return any(self.deviation)


SUB_CONFIGS: dict[str, type] = {
    "dynamics": DynamicsConfig,
    "trajectory": TrajectoryConfig,
    "topology": TopologyConfig,
    "comms": CommsConfig,
    "obstacles": ObstacleConfig,
    "reward": RewardConfig,
    "initial_state": InitialStateConfig,
    "cbf": CBFConfig,
    "current": CurrentConfig,
}
"""The fields of EnvConfig that hold a sub-config, and the class each holds."""


@dataclass(frozen=True)
class EnvConfig:
    """The whole environment: one config per concern plus the episode's shape."""

    n_agents: int = 5
    """Number of followers n. Paper: 5."""
    max_time: float = 40.0
    """Episode length, s; the episode is truncated at this time."""
    decision_interval: int = 1
    """Physics steps per env step (the action is held over them)."""
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    topology: TopologyConfig = field(default_factory=TopologyConfig)
    comms: CommsConfig = field(default_factory=CommsConfig)
    obstacles: ObstacleConfig = field(default_factory=ObstacleConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    cbf: CBFConfig = field(default_factory=CBFConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)
    formation_offsets: tuple[tuple[float, ...], ...] | None = None
    """(n, 5) offsets delta_i: consensus drives x_i - delta_i to x_0. None = all zero (paper)."""
    agent_collision_distance: float = 0.0
    """AUV-AUV contact distance, m; 0 disables AUV-AUV collisions (paper)."""
    terminate_on_collision: bool = True
    """End the episode for every agent at the first collision."""
    position_scale: float = 10.0
    """Observations divide positions by this, m."""
    velocity_scale: float = 5.0
    """Observations divide velocities by this, m/s."""

    def __post_init__(self) -> None:
        owner = "EnvConfig"
        for name, kind in SUB_CONFIGS.items():
            _instance(owner, name, getattr(self, name), kind)
        _set_count(self, "n_agents", 1, AGENT_LIMIT)
        _set_number(self, "max_time", 0.0, TIME_LIMIT, low_open=True, unit="s")
        _set_count(self, "decision_interval", 1, COUNT_LIMIT)
        _set_flag(self, "terminate_on_collision")
        dt = self.dynamics.dt
        steps = _whole_steps(owner, "max_time", self.max_time, dt)
        if not 1 <= steps <= STEP_LIMIT:
            _fail(
                owner,
                "max_time",
                self.max_time,
                f"between one physics step ({dt} s) and {STEP_LIMIT} steps ({STEP_LIMIT * dt:g} s)",
            )
        _whole_steps("CommsConfig", "period", self.comms.period, dt)
        _whole_steps("CommsConfig", "window", self.comms.window, dt)
        channel = self.comms.channel
        if channel.kind == "acoustic" and channel.flight_steps(dt) > FLIGHT_STEP_LIMIT:
            # (named after the larger part: the propagation over max_range, or the duration)
            name = (
                "message_bits"
                if channel.duration > channel.max_range / channel.sound_speed
                else "max_range"
            )
            _fail(
                "ChannelConfig",
                name,
                getattr(channel, name),
                f"a flight of at most {FLIGHT_STEP_LIMIT} physics steps of {dt} s "
                f"((max_range / sound_speed + message_bits / bit_rate) / dt; it is "
                f"{channel.flight_steps(dt)})",
            )
        if channel.access == "tdma":
            _whole_steps("ChannelConfig", "tdma_slot", channel.tdma_slot, dt)
        if self.dynamics.delay >= self.comms.window:
            _fail(
                "CommsConfig",
                "window",
                self.comms.window,
                f"omega > tau = DynamicsConfig.delay = {self.dynamics.delay} s (the paper "
                "requires tau < omega)",
            )
        if self.formation_offsets is not None:
            offsets = _matrix(owner, "formation_offsets", self.formation_offsets, 5, LENGTH_LIMIT)
            if len(offsets) != self.n_agents:
                _fail(owner, "formation_offsets", self.formation_offsets, f"{self.n_agents} rows")
            _store(self, "formation_offsets", offsets)
        _set_number(self, "agent_collision_distance", 0.0, LENGTH_LIMIT, unit="m")
        for name in ("position_scale", "velocity_scale"):
            _set_number(self, name, *SCALE_RANGE)
        if self.topology.preset == "custom":
            # Shape checks here, graph checks (spanning tree) in topology.py.
            adjacency, pinning = self.topology.adjacency, self.topology.pinning
            assert adjacency is not None and pinning is not None
            if len(adjacency) != self.n_agents or any(len(r) != self.n_agents for r in adjacency):
                _fail(
                    "TopologyConfig",
                    "adjacency",
                    adjacency,
                    f"a {self.n_agents}x{self.n_agents} matrix",
                )
            if len(pinning) != self.n_agents:
                _fail("TopologyConfig", "pinning", pinning, f"{self.n_agents} values")
        if self.dynamics.model == "full":
            self._check_first_step()

    def _check_first_step(self) -> None:
        """Refuse vehicle coefficients under which the full vehicle's first physics step from
        the initial states is not finite (:func:`auv_marl.vehicle.first_step_problem`).

        The vehicle's own kernel decides, so the check cannot disagree with the simulation;
        it is imported here, not at the top, because the vehicle module imports this one.
        """
        from auv_marl.trajectories import Trajectory
        from auv_marl.vehicle import first_step_problem

        init, dynamics = self.initial_state, self.dynamics
        low, high = np.asarray(init.low, dtype=float), np.asarray(init.high, dtype=float)
        if init.relative_to_leader:  # (as a reset draws them)
            leader = np.concatenate(Trajectory(self.trajectory).leader_state(0.0))[:10]
            low, high = low + leader, high + leader
        problem = first_step_problem(
            dynamics.vehicle, dynamics.dt, dynamics.u_max, dynamics.v_max, low, high
        )
        if problem is not None:
            name, value, failed = problem
            alone = "[" in name or name == "restoring"  # (one coefficient is the cause)
            _fail(
                "VehicleConfig",
                name,
                value,
                f"coefficients under which the full vehicle can be integrated: {failed}"
                + (f" (with VehicleConfig.{name} = 0 it is)" if alone else ""),
            )

    @property
    def steps_per_episode(self) -> int:
        """Physics steps in an episode."""
        return round(self.max_time / self.dynamics.dt)

    @property
    def decision_time(self) -> float:
        """Seconds per env step."""
        return self.decision_interval * self.dynamics.dt


CONFIG_CLASSES: tuple[type, ...] = (
    VehicleConfig,
    DynamicsConfig,
    TrajectoryConfig,
    TopologyConfig,
    ChannelConfig,
    CommsConfig,
    ObstacleSpec,
    RandomObstacleFieldConfig,
    ObstacleConfig,
    RewardConfig,
    InitialStateConfig,
    CBFConfig,
    CurrentConfig,
    EnvConfig,
)
"""Every config class, the parts before the whole (for tools that walk every field)."""


def config_from_repr(text: str) -> Any:
    """The config a ``repr`` of one gives back (``repr(EnvConfig(...))``, as train.py stores
    it in a checkpoint's config.json), validated like any config; fields added since it was
    written take their defaults.

    Only what a config's repr holds is read: calls of the classes of
    :data:`CONFIG_CLASSES` with keyword arguments, tuples, numbers (``inf`` and ``nan``
    too), strings, booleans and None; nothing is evaluated.

    Raises:
        ConfigError: text that is not such a repr, naming what is not; or a field out of
            its range (the config's own error).
    """
    import ast

    classes = {kind.__name__: kind for kind in CONFIG_CLASSES}
    names = {"inf": math.inf, "nan": math.nan, "True": True, "False": False, "None": None}

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, type(None))):
            return node.value
        if isinstance(node, ast.Tuple):
            return tuple(value(element) for element in node.elts)
        if isinstance(node, ast.Name) and node.id in names:
            return names[node.id]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            number = value(node.operand)
            if isinstance(number, (int, float)) and not isinstance(number, bool):
                return -number if isinstance(node.op, ast.USub) else number
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in classes
            and not node.args
            and all(keyword.arg is not None for keyword in node.keywords)
        ):
            kind = classes[node.func.id]
            fields = {f.name for f in dataclasses.fields(kind)}
            unknown = [k.arg for k in node.keywords if k.arg not in fields]
            if unknown:
                raise ConfigError(f"{kind.__name__} has no field {unknown[0]!r}")
            given = [k.arg for k in node.keywords]
            if len(set(given)) < len(given):
                twice = next(name for name in given if given.count(name) > 1)
                raise ConfigError(f"{kind.__name__} is given {twice!r} twice")
            return kind(**{str(k.arg): value(k.value) for k in node.keywords})
        raise ConfigError(f"not part of a config's repr: {ast.unparse(node)[:80]!r}")

    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise ConfigError(f"not a config's repr ({err.msg})") from None
    return value(tree.body)
