"""Reference trajectories of the virtual leader (node 0).

Each trajectory gives the translational position, velocity, acceleration and
jerk in closed form; the leader's pitch and yaw follow from its velocity
direction, with their rates and accelerations from the chain rule:

    psi   = atan2(v_y, v_x)                          (yaw, continuous: unwrapped
                                                      around a per-trajectory reference)
    theta = atan2(-v_z, sqrt(v_x^2 + v_y^2))         (pitch, z positive down, so a
                                                      descending leader pitches nose-down)

The leader's 5-DOF state is x_0 = [x, y, z, theta, psi], v_0 = its time
derivative, a_0 = the second derivative (all SI units). Every function accepts
times of any shape ``S`` and returns arrays of shape ``S + (5,)``.

Kinds:
- ``helix``: the paper's (57), x = R cos(2 pi t / P), y = R sin(2 pi t / P),
  z = z_0 + c t (R = 320 m, P = 500 s, c = 0.06 m/s, z_0 = +10 m, docs/interpretation.md).
- ``transect``: a straight line at constant speed along ``heading``, climbing at c.
- ``lawnmower``: a boustrophedon survey: legs of length R joined by half-circle
  turns of diameter ``lane_spacing``, at constant speed (acceleration jumps at the
  joints, as on a real survey).
- ``figure_eight``: x = R sin(w t), y = (R / 2) sin(2 w t), w = 2 pi / P.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from auv_marl.config import TrajectoryConfig

__all__ = ["LeaderState", "Trajectory"]

_MIN_HORIZONTAL_SPEED = 1e-9


class LeaderState(NamedTuple):
    """The leader's generalised state; each field is ``S + (5,)``."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _angle_derivatives(
    X: np.ndarray, Y: np.ndarray, dX: np.ndarray, dY: np.ndarray, ddX: np.ndarray, ddY: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi = atan2(Y, X) and its first two time derivatives."""
    r2 = np.maximum(X * X + Y * Y, _MIN_HORIZONTAL_SPEED)
    cross = X * dY - Y * dX
    phi = np.arctan2(Y, X)
    dphi = cross / r2
    ddphi = (X * ddY - Y * ddX) / r2 - 2.0 * (X * dX + Y * dY) * cross / (r2 * r2)
    return phi, dphi, ddphi


def _wrap_near(angle: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The representative of ``angle`` (mod 2 pi) within pi of ``reference``."""
    return reference + (angle - reference + np.pi) % (2.0 * np.pi) - np.pi


class Trajectory:
    """A leader trajectory built from a :class:`TrajectoryConfig`."""

    def __init__(self, config: TrajectoryConfig) -> None:
        self.config = config
        self._origin = np.asarray(config.origin, dtype=float)

    def translational(self, t: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """(p, p', p'', p''') at times t, each ``S + (3,)``, m and m/s^k."""
        t = np.asarray(t, dtype=float)
        cfg = self.config
        kind = cfg.kind
        if kind == "helix":
            w = 2.0 * np.pi / cfg.period
            c, s = np.cos(w * t), np.sin(w * t)
            R = cfg.radius
            zero = np.zeros_like(t)
            p = np.stack([R * c, R * s, cfg.depth_offset + cfg.climb_rate * t], axis=-1)
            dp = np.stack([-R * w * s, R * w * c, zero + cfg.climb_rate], axis=-1)
            ddp = np.stack([-R * w * w * c, -R * w * w * s, zero], axis=-1)
            dddp = np.stack([R * w**3 * s, -R * w**3 * c, zero], axis=-1)
        elif kind == "figure_eight":
            w = 2.0 * np.pi / cfg.period
            R = cfg.radius
            zero = np.zeros_like(t)
            s1, c1 = np.sin(w * t), np.cos(w * t)
            s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
            p = np.stack([R * s1, 0.5 * R * s2, cfg.depth_offset + cfg.climb_rate * t], axis=-1)
            dp = np.stack([R * w * c1, R * w * c2, zero + cfg.climb_rate], axis=-1)
            ddp = np.stack([-R * w * w * s1, -2 * R * w * w * s2, zero], axis=-1)
            dddp = np.stack([-R * w**3 * c1, -4 * R * w**3 * c2, zero], axis=-1)
        elif kind == "transect":
            direction = np.array([np.cos(cfg.heading), np.sin(cfg.heading), 0.0])
            climb = np.array([0.0, 0.0, cfg.climb_rate])
            velocity = cfg.speed * direction + climb
            tt = t[..., None]
            p = np.array([0.0, 0.0, cfg.depth_offset]) + velocity * tt
            dp = np.broadcast_to(velocity, p.shape).copy()
            ddp = np.zeros_like(p)
            dddp = np.zeros_like(p)
        else:
            p, dp, ddp, dddp = self._lawnmower(t)
        return p + self._origin, dp, ddp, dddp

    def _lawnmower(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        cfg = self.config
        speed, length, r = cfg.speed, cfg.radius, 0.5 * cfg.lane_spacing
        t_leg, t_turn = length / speed, np.pi * r / speed
        cycle = 2.0 * (t_leg + t_turn)
        n_cycle = np.floor(t / cycle)
        tc = t - n_cycle * cycle
        # Local frame: a = along-track, b = cross-track; four pieces per cycle.
        piece = np.select(
            [tc < t_leg, tc < t_leg + t_turn, tc < 2 * t_leg + t_turn], [0, 1, 2], default=3
        )
        tau = tc - np.choose(piece, [0.0, t_leg, t_leg + t_turn, 2 * t_leg + t_turn])
        phi = speed * tau / r
        sp, cp = np.sin(phi), np.cos(phi)
        k1, k2, k3 = speed, speed**2 / r, speed**3 / r**2
        zero = np.zeros_like(t)
        a = np.choose(piece, [speed * tau, length + r * sp, length - speed * tau, -r * sp])
        b = np.choose(piece, [zero, r - r * cp, zero + 2 * r, 3 * r - r * cp])
        da = np.choose(piece, [zero + k1, k1 * cp, zero - k1, -k1 * cp])
        db = np.choose(piece, [zero, k1 * sp, zero, k1 * sp])
        dda = np.choose(piece, [zero, -k2 * sp, zero, k2 * sp])
        ddb = np.choose(piece, [zero, k2 * cp, zero, k2 * cp])
        ddda = np.choose(piece, [zero, -k3 * cp, zero, k3 * cp])
        dddb = np.choose(piece, [zero, -k3 * sp, zero, -k3 * sp])
        b = b + n_cycle * 4.0 * r
        ch, sh = np.cos(cfg.heading), np.sin(cfg.heading)

        def world(along: np.ndarray, cross: np.ndarray, z: np.ndarray) -> np.ndarray:
            return np.stack([ch * along - sh * cross, sh * along + ch * cross, z], axis=-1)

        return (
            world(a, b, cfg.depth_offset + cfg.climb_rate * t),
            world(da, db, zero + cfg.climb_rate),
            world(dda, ddb, zero),
            world(ddda, dddb, zero),
        )

    def heading_reference(self, t: np.ndarray) -> np.ndarray:
        """A continuous reference the yaw is unwrapped around (within pi of the true yaw)."""
        cfg = self.config
        if cfg.kind == "helix":
            return 2.0 * np.pi * t / cfg.period + 0.5 * np.pi
        if cfg.kind == "figure_eight":
            return np.full_like(t, -0.5 * np.pi)
        if cfg.kind == "lawnmower":
            return np.full_like(t, cfg.heading + 0.5 * np.pi)
        return np.full_like(t, cfg.heading)

    def leader_state(self, t: np.ndarray | float) -> LeaderState:
        """The leader's 5-DOF position, velocity and acceleration at times t."""
        t = np.asarray(t, dtype=float)
        p, dp, ddp, dddp = self.translational(t)
        vx, vy, vz = dp[..., 0], dp[..., 1], dp[..., 2]
        ax, ay, az = ddp[..., 0], ddp[..., 1], ddp[..., 2]
        jx, jy, jz = dddp[..., 0], dddp[..., 1], dddp[..., 2]
        psi, dpsi, ddpsi = _angle_derivatives(vx, vy, ax, ay, jx, jy)
        psi = _wrap_near(psi, self.heading_reference(t))
        vh = np.sqrt(np.maximum(vx * vx + vy * vy, _MIN_HORIZONTAL_SPEED))
        dvh = (vx * ax + vy * ay) / vh
        ddvh = (ax * ax + ay * ay + vx * jx + vy * jy) / vh - dvh * dvh / vh
        theta, dtheta, ddtheta = _angle_derivatives(vh, -vz, dvh, -az, ddvh, -jz)
        position = np.concatenate([p, theta[..., None], psi[..., None]], axis=-1)
        velocity = np.concatenate([dp, dtheta[..., None], dpsi[..., None]], axis=-1)
        acceleration = np.concatenate([ddp, ddtheta[..., None], ddpsi[..., None]], axis=-1)
        return LeaderState(position, velocity, acceleration)
