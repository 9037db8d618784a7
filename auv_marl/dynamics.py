"""The feedback-linearised 5-DOF AUV model with an inner state delay, eq. (23)/(25).

Per follower i, with generalised position x_i = [x, y, z, theta, psi] and
velocity v_i = [u, v, w, q, r]::

    dx_i/dt = v_i
    dv_i/dt = f(x_i(t - tau), v_i(t - tau)) + h(t) u_i(t)

Arrays are stacked with a leading batch axis: positions and velocities are
``(num_envs, n_agents, 5)``. Nothing here imports gymnasium or pettingzoo.

Integration: the acceleration a = f(delayed state) + h u is held over a physics
step of length dt (a zero-order hold, which is how a digital controller and the
paper's h = 0.01 s simulation apply it), and the step is integrated exactly:
x+ = x + v dt + a dt^2 / 2, v+ = v + a dt. The velocity bound |v_k| <= v_m is
applied per component, also exactly: a component that reaches the bound inside
the step stays there for the rest of it (and its position integrates
accordingly). The actuator bound |u_k| <= u_m is applied by the caller (the
environment clips the scaled action) before the acceleration is formed.

The history before t = 0 is the initial state (the initial function of the
delay equation is the constant phi(s) = x(0), v(0) for s in [-tau, 0]).
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import njit
from auv_marl.config import DynamicsConfig

__all__ = [
    "ATTITUDE",
    "COORDINATES",
    "DOF",
    "POSITION",
    "RATES",
    "STATE_WIDTH",
    "DelayBuffer",
    "Residual",
    "advance_controlled",
    "integrate_held_acceleration",
    "make_residual",
]

DOF = 5
"""Generalised coordinates of an AUV, x = [x, y, z, theta, psi] (m, m, m, rad, rad); its
rates v = [u, v, w, q, r] and inputs u have as many components."""
STATE_WIDTH = 2 * DOF
"""Numbers of a stacked state row z = [x, v]: the coordinates, then their rates."""
COORDINATES = slice(0, DOF)
"""x within a state row."""
RATES = slice(DOF, STATE_WIDTH)
"""v within a state row."""
POSITION = slice(0, 3)
"""The translational part, [x, y, z], of x (and [u, v, w] of v, of u)."""
ATTITUDE = slice(3, DOF)
"""The attitude part, [theta, psi], of x (and [q, r] of v, of u)."""
PITCH = 3
ZERO, DAMPING, NONLINEAR = range(3)
_KINDS = {"zero": ZERO, "damping": DAMPING, "nonlinear": NONLINEAR}


@njit
def residual_rows(z: np.ndarray, kind: int, c: float, d: float, k: float, out: np.ndarray) -> None:
    """f of (23) row by row: z (R, 10) states [x, v] -> out (R, 5), m/s^2 and rad/s^2."""
    for r in range(z.shape[0]):
        for j in range(DOF):
            v = z[r, DOF + j]
            if kind == ZERO:
                out[r, j] = 0.0
            elif kind == DAMPING:
                out[r, j] = -c * v
            else:
                out[r, j] = -c * v - d * math.tanh(v)
        if kind == NONLINEAR:
            out[r, PITCH] -= k * math.sin(z[r, PITCH])


class Residual:
    """The residual f of (23), built from the config by :func:`make_residual`.

    ``f(x, v)`` takes delayed positions and velocities (..., 5) and returns the
    acceleration (..., 5); :meth:`of_states` takes stacked states (..., 10).
    ``kind, c, d, k`` are the parameters the compiled kernels read.
    """

    def __init__(self, config: DynamicsConfig) -> None:
        self.kind = _KINDS[config.residual]
        self.c = config.damping if self.kind != ZERO else 0.0
        self.d = config.drag if self.kind == NONLINEAR else 0.0
        self.k = config.restoring if self.kind == NONLINEAR else 0.0

    def of_states(self, z: np.ndarray) -> np.ndarray:
        """f of stacked states z (..., 10) -> (..., 5), a new array."""
        rows = np.ascontiguousarray(z, dtype=float).reshape(-1, STATE_WIDTH)
        out = np.empty((rows.shape[0], DOF))
        residual_rows(rows, self.kind, self.c, self.d, self.k, out)
        return out.reshape(*np.shape(z)[:-1], DOF)

    def __call__(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.of_states(np.concatenate(np.broadcast_arrays(x, v), axis=-1))


def make_residual(config: DynamicsConfig) -> Residual:
    """Build the residual f of (23) from the config.

    - ``"zero"``: f = 0.
    - ``"damping"``: f = -c v(t - tau)  (alpha_f = 0, beta_f = c).
    - ``"nonlinear"``: f = -c v(t - tau) - d tanh(v(t - tau)) - k sin(theta(t - tau)) e_theta,
      a linear-plus-saturating drag and a hydrostatic pitch-restoring moment
      (the g(eta) term of the full model). Lipschitz with alpha_f = k and
      beta_f = c + d, and f(0, 0) = 0, as Assumption 2 requires. Reading the
      state tau ago makes the damping act late, which is what lets the delay
      matter (tests show the trajectories differ from the undelayed ones).
    """
    return Residual(config)


@njit
def _held(x: float, v: float, acc: float, dt: float, v_max: float) -> tuple[float, float]:
    """One component over one step with the acceleration held, exactly, under |v| <= v_max."""
    v_free = v + acc * dt
    if abs(v_free) <= v_max:
        return x + v * dt + 0.5 * acc * dt * dt, v_free
    # The component crosses the bound at t* = (bound - v) / a in (0, dt]; it moves with
    # the held acceleration until then and at the bound afterwards.
    bound = math.copysign(v_max, v_free)
    t_star = (bound - v) / acc if acc != 0.0 else dt
    t_star = min(max(t_star, 0.0), dt)
    return x + v * t_star + 0.5 * acc * t_star * t_star + bound * (dt - t_star), bound


@njit
def advance_controlled(
    z: np.ndarray,
    drift: np.ndarray,
    u: np.ndarray,
    active: np.ndarray,
    dt: float,
    v_max: float,
    applied: np.ndarray,
    out: np.ndarray,
) -> None:
    """One physics step of (23) for a batch, the core's kernel: applied = h(t) u, and
    each component integrated exactly with a = f + applied held (:func:`_held`).

    Args:
        z: (B, n, 10) states.  drift: (B, n, 5) f of the delayed states.
        u: (B, n, 5) commanded inputs.  active: (B, n) actuators on (h = 1).
        applied: (B, n, 5) written: the input that acts.  out: (B, n, 10) written.
    """
    for b in range(z.shape[0]):
        for i in range(z.shape[1]):
            on = 1.0 if active[b, i] else 0.0
            for j in range(DOF):
                applied[b, i, j] = u[b, i, j] * on
                out[b, i, j], out[b, i, DOF + j] = _held(
                    z[b, i, j], z[b, i, DOF + j], drift[b, i, j] + applied[b, i, j], dt, v_max
                )


@njit
def _held_flat(
    x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float, v_max: float, out: np.ndarray
) -> None:
    for i in range(x.shape[0]):
        out[0, i], out[1, i] = _held(x[i], v[i], a[i], dt, v_max)


def integrate_held_acceleration(
    x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float, v_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate dx/dt = v, dv/dt = a over dt with a held, exactly, under |v_k| <= v_max.

    Args:
        x, v, a: positions, velocities (|v_k| <= v_max) and held accelerations, same shape.
        dt: step length, s.  v_max: per-component velocity bound.

    Returns:
        (x_next, v_next), new arrays of the same shape.
    """
    x, v, a = np.broadcast_arrays(*(np.asarray(arr, dtype=float) for arr in (x, v, a)))
    out = np.empty((2, x.size))
    _held_flat(x.ravel(), v.ravel(), a.ravel(), float(dt), float(v_max), out)
    return out[0].reshape(x.shape), out[1].reshape(x.shape)


class DelayBuffer:
    """Ring buffer of the last ``delay_steps`` states, so f can read x(t - tau), v(t - tau).

    Holds ``(delay_steps, num_envs, n_agents, 10)`` stacked states [x, v]. After
    :meth:`reset` every slot holds the initial state (constant history). At
    physics step k, :meth:`delayed` returns the state of step k - delay_steps;
    :meth:`push` then stores the state of step k in that same slot.
    """

    def __init__(self, delay_steps: int, shape: tuple[int, ...]) -> None:
        if delay_steps < 1:
            raise ValueError(f"delay_steps = {delay_steps} is invalid: expected an integer >= 1")
        self.delay_steps = delay_steps
        self._z = np.zeros((delay_steps, *shape))
        self._head = 0

    def reset(self, z: np.ndarray, env_mask: np.ndarray | None = None) -> None:
        """Fill the history with z; with ``env_mask`` (num_envs,) only those envs."""
        if env_mask is None:
            self._z[:] = z
            self._head = 0
        else:
            self._z[:, env_mask] = z[env_mask]

    def delayed(self) -> np.ndarray:
        """z(t - tau), a view of shape (num_envs, n_agents, 10)."""
        return self._z[self._head]

    def push(self, z: np.ndarray) -> None:
        """Store the current state (overwriting the oldest, already read) and advance."""
        write_slot, _ = self.advance()
        self._z[write_slot] = z

    @property
    def history(self) -> np.ndarray:
        """The ring itself, (delay_steps, num_envs, n_agents, 10), for compiled callers."""
        return self._z

    def advance(self) -> tuple[int, int]:
        """Advance the ring for a caller that writes it itself: (the slot to store the
        current state in, the slot that holds the delayed state of the next instant)."""
        write_slot = self._head
        self._head = (write_slot + 1) % self.delay_steps
        return write_slot, self._head
