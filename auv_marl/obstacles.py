"""Spherical obstacles, static or moving, with known velocity and acceleration.

Each obstacle o moves as p_o(t) = c_o + nu_o t + A_o sin(w_o t + phi_o), so its
velocity and acceleration are known in closed form and bounded by
v_mo = |nu_o| + w_o |A_o| and u_mo = w_o^2 |A_o| (what the CBF of (75)-(77) needs).
Static obstacles have nu_o = A_o = 0.

An :class:`ObstacleField` holds ``(num_envs, m, ...)`` arrays so that every env
of a batch can have its own random field. The paper's five obstacles
(docs/interpretation.md, "Model and scenario"): centres given by the columns of
[314 291 250 105 68; 57 132 198 302 312; 10 22 28 15 18], the third row read as
the centre's depth z, D_s = 15 m.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from auv_marl.config import (
    LENGTH_LIMIT,
    ConfigError,
    ObstacleConfig,
    ObstacleSpec,
    RandomObstacleFieldConfig,
    TrajectoryConfig,
)
from auv_marl.trajectories import Trajectory

__all__ = ["PAPER_OBSTACLES", "ObstacleField", "ObstacleState", "check_placeable"]

PAPER_OBSTACLES: tuple[ObstacleSpec, ...] = tuple(
    ObstacleSpec(centre=(float(x), float(y), float(z)), safety_distance=15.0)
    for x, y, z in zip(
        (314, 291, 250, 105, 68), (57, 132, 198, 302, 312), (10, 22, 28, 15, 18), strict=True
    )
)


@dataclass(frozen=True)
class ObstacleState:
    """Obstacle kinematics at one instant: positions, velocities, accelerations (B, m, 3)."""

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


class ObstacleField:
    """The obstacles of a batch of envs: centres, motions and safety distances (B, m, ...)."""

    def __init__(self, config: ObstacleConfig, num_envs: int) -> None:
        self.config = config
        self.num_envs = num_envs
        m = config.count
        self.centres = np.zeros((num_envs, m, 3))
        self.constant_velocity = np.zeros((num_envs, m, 3))
        """The constant part of each obstacle's velocity, (B, m, 3), m/s (the oscillation
        ``amplitude`` adds the periodic part)."""
        self.amplitude = np.zeros((num_envs, m, 3))
        self.angular_rate = np.ones((num_envs, m))
        self.phase = np.zeros((num_envs, m))
        self.safety_distances = np.zeros((num_envs, m))
        self.speed_bounds = np.zeros((num_envs, m))
        """v_mo per obstacle, (B, m), m/s."""
        self.acceleration_bounds = np.zeros((num_envs, m))
        """u_mo per obstacle, (B, m), m/s^2."""
        self.version = 0
        """Goes up whenever an obstacle is set (at construction, and for each obstacle of a
        new draw of the random part), for callers that cache what they derive from the
        field; writes into the arrays from outside are not counted."""
        for k, spec in enumerate(config.obstacles):
            self._set(slice(None), k, spec)
        self.is_moving = bool(np.any(self.constant_velocity) or np.any(self.amplitude))

    @property
    def count(self) -> int:
        return self.centres.shape[1]

    def _set(self, env: slice | int, k: int, spec: ObstacleSpec) -> None:
        self.version += 1
        self.centres[env, k] = spec.centre
        self.constant_velocity[env, k] = spec.velocity
        self.amplitude[env, k] = spec.amplitude
        self.angular_rate[env, k] = 2.0 * np.pi / spec.period
        self.phase[env, k] = spec.phase
        self.safety_distances[env, k] = spec.safety_distance
        self.speed_bounds[env, k] = spec.speed_bound
        self.acceleration_bounds[env, k] = spec.acceleration_bound

    def randomise_envs(
        self,
        rngs: Sequence[np.random.Generator],
        trajectory: Trajectory,
        env_mask: np.ndarray,
    ) -> None:
        """Draw the random part of the field for each env in ``env_mask`` from its generator."""
        field = self.config.random_field
        if field is None:
            return
        first = len(self.config.obstacles)
        for env in np.flatnonzero(env_mask).tolist():
            for spec_index, spec in enumerate(random_obstacles(field, trajectory, rngs[env])):
                self._set(env, first + spec_index, spec)
        self.is_moving = bool(np.any(self.constant_velocity) or np.any(self.amplitude))

    def state(self, t: np.ndarray) -> ObstacleState:
        """Kinematics at times t (B,), each (B, m, 3)."""
        t = np.asarray(t, dtype=float)[:, None]
        if not self.is_moving:
            zeros = np.zeros_like(self.centres)
            return ObstacleState(self.centres, zeros, zeros)
        arg = (self.angular_rate * t + self.phase)[..., None]
        w = self.angular_rate[..., None]
        drifted = self.centres + self.constant_velocity * t[..., None]
        positions = drifted + self.amplitude * np.sin(arg)
        velocities = self.constant_velocity + self.amplitude * w * np.cos(arg)
        accelerations = -self.amplitude * w * w * np.sin(arg)
        return ObstacleState(positions, velocities, accelerations)


PLACEMENT_ATTEMPTS = 10_000
"""Draws :func:`random_obstacles` makes for each obstacle (and a reset for the AUVs'
initial positions) before it gives up. Redrawing is cheap and every draw that succeeds
is the same draw as before (the first ones), so a large number only turns rare failed
resets, which end a training run, into a few more draws."""

MOST_RESET_FAILURES = 1e-9
"""The largest chance that a reset gives up that a config is built with: a reset fails
then less than once in a billion (a long training run makes millions)."""


def admissible_share(admissible: int, draws: int, z: float = 3.0) -> float:
    """A lower bound on the share of admissible draws, from ``admissible`` of ``draws``
    seeded ones (Wilson's score interval at ``z`` standard errors, 3: 99.9 % one-sided),
    so that a config judged from a few hundred draws is not taken on luck."""
    if draws <= 0:
        return 0.0
    share = admissible / draws
    spread = z * math.sqrt(share * (1.0 - share) / draws + z * z / (4.0 * draws * draws))
    return max(0.0, (share + z * z / (2.0 * draws) - spread) / (1.0 + z * z / draws))


def reset_failure(rate: float, placements: int = 1) -> float:
    """The chance that a reset gives up, when each of ``placements`` placements has
    :data:`PLACEMENT_ATTEMPTS` draws, each admissible with probability ``rate``."""
    miss = (1.0 - rate) ** PLACEMENT_ATTEMPTS
    return -math.expm1(placements * math.log1p(-miss)) if miss < 1.0 else 1.0


def random_obstacles(
    field: RandomObstacleFieldConfig, trajectory: Trajectory, rng: np.random.Generator
) -> list[ObstacleSpec]:
    """Obstacles scattered along the leader's path, all randomness from ``rng``.

    Anchors are the leader's positions at sorted uniform times in ``time_range``;
    each centre is offset from its anchor by an isotropic normal of
    ``lateral_spread`` metres, D_s is uniform in ``safety_distance_range``, and a
    moving obstacle drifts in a uniform random direction at a uniform speed up
    to ``max_speed``. An obstacle whose centre lies closer than
    D_s + ``start_clearance`` to the leader's start (where the AUVs start) is
    drawn again, so no episode starts in a collision.

    Raises:
        ConfigError: if no admissible centre is found in PLACEMENT_ATTEMPTS draws (the
            field's time range and spread leave too little room away from the start;
            :func:`check_placeable` refuses such a field when the env is built).
    """
    start = trajectory.translational(np.zeros(1))[0][0]
    specs = []
    for _ in range(field.count):
        for _attempt in range(PLACEMENT_ATTEMPTS):
            t = rng.uniform(*field.time_range)
            anchor = trajectory.translational(np.array([t]))[0][0]
            centre = anchor + rng.normal(0.0, field.lateral_spread, size=3)
            distance = rng.uniform(*field.safety_distance_range)
            direction = rng.normal(size=3)
            direction /= max(float(np.linalg.norm(direction)), 1e-12)
            velocity = direction * rng.uniform(0.0, field.max_speed)
            if np.linalg.norm(centre - start) >= distance + field.start_clearance:
                break
        else:
            raise ConfigError(
                f"RandomObstacleFieldConfig.start_clearance = {field.start_clearance!r}: no "
                f"obstacle centre at least D_s + start_clearance = "
                f"{distance + field.start_clearance:.1f} m from the start in {PLACEMENT_ATTEMPTS} "
                f"draws; "
                f"move time_range = {field.time_range} later or reduce start_clearance"
            )
        specs.append(
            ObstacleSpec(
                centre=(float(centre[0]), float(centre[1]), float(centre[2])),
                safety_distance=float(distance),
                velocity=(float(velocity[0]), float(velocity[1]), float(velocity[2])),
            )
        )
    return specs


SPREAD_SIGMAS = 8.0
"""How many lateral spreads around the leader's path an obstacle's centre is taken to reach
(a normal draw beyond 8 standard deviations has a chance of about 1e-15)."""


def _check_in_range(field: RandomObstacleFieldConfig, trajectory: Trajectory) -> None:
    """Refuse a field whose obstacles would be drawn beyond the range of a centre, naming
    the lateral spread when it is the larger part of the reach, else the trajectory's
    field whose default would bring the path back the most."""
    times = np.linspace(*field.time_range, 4001)
    spread = SPREAD_SIGMAS * field.lateral_spread

    def extent(config: TrajectoryConfig) -> float:
        return float(np.abs(Trajectory(config).translational(times)[0]).max())

    reach = extent(trajectory.config)
    if reach + spread <= LENGTH_LIMIT:
        return
    valid = f"ObstacleSpec.centre's range of +/- {LENGTH_LIMIT:g} m"
    if spread >= reach:
        raise ConfigError(
            f"RandomObstacleFieldConfig.lateral_spread = {field.lateral_spread!r} is invalid: "
            f"obstacles drawn {SPREAD_SIGMAS:g} spreads around the leader's path (within "
            f"{reach:.6g} m of the origin over time_range = {field.time_range} s) would fall "
            f"outside {valid}; expected at most {(LENGTH_LIMIT - reach) / SPREAD_SIGMAS:.6g} m"
        )
    cfg = trajectory.config
    defaults = TrajectoryConfig()
    reduced = {}
    for f in dataclasses.fields(TrajectoryConfig):
        if f.name != "kind" and getattr(cfg, f.name) != getattr(defaults, f.name):
            changed = dataclasses.replace(cfg, **{f.name: getattr(defaults, f.name)})
            reduced[f.name] = reach - extent(changed)
    name = max(reduced, key=lambda key: reduced[key]) if reduced else "kind"
    value = getattr(cfg, name)
    expected = f"a path within +/- {LENGTH_LIMIT - spread:.6g} m there"
    if isinstance(value, float) and reach - reduced[name] + spread <= LENGTH_LIMIT:
        # (the default brings the path back: the field's own limit, by bisection)
        inside, outside = float(getattr(defaults, name)), value
        for _ in range(60):
            middle: Any = 0.5 * (inside + outside)
            if extent(dataclasses.replace(cfg, **{name: middle})) + spread <= LENGTH_LIMIT:
                inside = middle
            else:
                outside = middle
        side = "at most" if value > inside else "at least"
        expected += f" ({name} {side} about {inside:.6g} with the other settings)"
    raise ConfigError(
        f"TrajectoryConfig.{name} = {value!r} is invalid with a random obstacle field: the "
        f"leader's path within RandomObstacleFieldConfig.time_range = {field.time_range} s "
        f"comes {reach:.6g} m from the origin, so obstacles drawn around it (lateral_spread = "
        f"{field.lateral_spread:g} m) would fall outside {valid}; expected {expected}"
    )


def check_placeable(
    field: RandomObstacleFieldConfig, trajectory: Trajectory, draws: int = 2000
) -> None:
    """Refuse a random field whose obstacles a reset would often fail to place.

    Estimates, from ``draws`` seeded draws of one attempt of :func:`random_obstacles`
    (anchor, offset and D_s), the share of centres at least D_s + ``start_clearance``
    from the leader's start, and from a lower bound of it (:func:`admissible_share`)
    the chance that a reset gives up on one of the ``count`` obstacles
    (:func:`reset_failure`).

    Also refuses a path whose points within ``time_range`` come so near the bound of an
    obstacle's centre (``ObstacleSpec.centre`` within +/- 1e6 m) that obstacles drawn
    around it (``SPREAD_SIGMAS`` lateral spreads) would fall outside it (:func:`_check_in_range`).

    Raises:
        ConfigError: that chance is above :data:`MOST_RESET_FAILURES`, naming
            ``start_clearance``, the share and the chance; or the path leaves the range,
            naming the trajectory's field that takes it there.
    """
    _check_in_range(field, trajectory)
    rng = np.random.default_rng(0)
    start = trajectory.translational(np.zeros(1))[0][0]
    anchors = trajectory.translational(rng.uniform(*field.time_range, size=draws))[0]
    centres = anchors + rng.normal(0.0, field.lateral_spread, size=(draws, 3))
    distances = rng.uniform(*field.safety_distance_range, size=draws)
    gaps = np.linalg.norm(centres - start, axis=-1)
    admissible = int(np.sum(gaps >= distances + field.start_clearance))
    rate = admissible / draws
    failure = reset_failure(admissible_share(admissible, draws), field.count)
    if failure > MOST_RESET_FAILURES:
        raise ConfigError(
            f"RandomObstacleFieldConfig.start_clearance = {field.start_clearance!r} is "
            f"invalid: only {rate:.1%} of the obstacle draws (time_range = "
            f"{field.time_range} s, lateral_spread = {field.lateral_spread} m) lie at least "
            f"D_s + start_clearance from the leader's start, so a reset would fail to place "
            f"one of the {field.count} obstacles in {PLACEMENT_ATTEMPTS} draws with chance "
            f"{failure:.2g}; expected at most {MOST_RESET_FAILURES:g}: move time_range "
            "later, widen lateral_spread or reduce start_clearance"
        )
