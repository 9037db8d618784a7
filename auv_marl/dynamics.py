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

from collections.abc import Callable

import numpy as np

from auv_marl.config import DynamicsConfig

__all__ = ["DelayBuffer", "Residual", "integrate_held_acceleration", "make_residual"]

Residual = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""f(x_delayed, v_delayed) -> acceleration, all (..., 5), SI units."""

PITCH = 3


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
    if config.residual == "zero":

        def zero(x: np.ndarray, v: np.ndarray) -> np.ndarray:
            return np.zeros_like(v)

        return zero
    c = config.damping
    if config.residual == "damping":

        def damping(x: np.ndarray, v: np.ndarray) -> np.ndarray:
            return -c * v

        return damping
    d, k = config.drag, config.restoring

    def nonlinear(x: np.ndarray, v: np.ndarray) -> np.ndarray:
        out = -c * v - d * np.tanh(v)
        out[..., PITCH] -= k * np.sin(x[..., PITCH])
        return out

    return nonlinear


def integrate_held_acceleration(
    x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float, v_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate dx/dt = v, dv/dt = a over dt with a held, exactly, under |v_k| <= v_max.

    Args:
        x: (..., 5) positions at the start of the step.
        v: (..., 5) velocities at the start of the step, |v_k| <= v_max.
        a: (..., 5) held acceleration.
        dt: step length, s.
        v_max: per-component velocity bound.

    Returns:
        (x_next, v_next), both (..., 5), new arrays.
    """
    v_free = v + a * dt
    x_free = x + v * dt + 0.5 * a * dt * dt
    if np.all(np.abs(v_free) <= v_max):
        return x_free, v_free
    # A component that crosses the bound does so at t* = (bound - v) / a in (0, dt];
    # it moves with the held acceleration until then and at the bound afterwards.
    bound = np.copysign(v_max, v_free)
    saturated = np.abs(v_free) > v_max
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(saturated, (bound - v) / np.where(a == 0, 1.0, a), dt)
    t_star = np.clip(t_star, 0.0, dt)
    x_sat = x + v * t_star + 0.5 * a * t_star * t_star + bound * (dt - t_star)
    return np.where(saturated, x_sat, x_free), np.where(saturated, bound, v_free)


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
        self._z[self._head] = z
        self._head = (self._head + 1) % self.delay_steps
