"""The full 5-DOF vehicle, the paper's (7)-(22), and its feedback linearisation.

Per AUV, eta = [x, y, z, theta, psi] (world frame; roll omitted, as the paper does) and
nu = [u, v, w, q, r], the body-frame velocities through the water::

    eta' = J(eta) nu (+ [c, 0, 0], the current: auv_marl.currents)
    M nu' + C_RB(nu) nu + D(nu) nu + C_A(nu) nu + g(eta) = tau

with J the paper's (7) (the upper block the rotation R = Rz(psi) Ry(theta), then
theta' = q, psi' = r / cos(theta)); M = M_RB + M_A; C_RB(nu) nu = m [q w - r v, r u,
-q u, 0, 0] (the paper's C_R, the centre of gravity under the centre of buoyancy);
the hydrodynamic forces -(D + C_A) nu written, as Prestero (2001) does, as force sums
of quadratic drag (X_u|u| u|u|, ...) and cross terms (X_wq w q, Y_uv u v, ..., which
include the added-mass Coriolis and Munk terms); g(eta) = [0, 0, 0, z_g W sin(theta),
0], the paper's pitch-restoring moment (neutral buoyancy, W = B). The input is the
generalised force tau = [X, Y, Z, M, N] (N, N m): the paper's actuator map B(nu) (props
and fins) is not simulated, so no actuator saturates (docs/realism.md).

The paper's feedback linearisation (22): for a commanded eta'' = u,
tau = M J^{-1} (u - J'(eta, nu) nu) - F(nu) + g(eta), F the force sums above; computed
from the state measured tau_d ago (``DynamicsConfig.delay``), ``linearisation =
"delayed"``, and held over the physics step, it leaves a residual
f = eta'' - u, the f of (23); ``"continuous"`` evaluates it from the true state at every
stage of the integrator, the perfect linearisation, under which the closed loop is the
double integrator (23) with f = 0 (to the integrator's error). In an off-window (h(t) =
0) the linearisation keeps running with u = 0, as (23) puts h(t) on u in the linearised
coordinates: the vehicle holds its rates, up to the residual. ``"bare"``: no input at
all (tau = 0), the hull alone (a coasting vehicle slows).

Integration: classical Runge-Kutta (RK4) on (eta, nu) over the physics step. The
simulation stores z = [eta, eta' - [c, 0, 0]] = [eta, J(eta) nu], the rates of (23), so
the trigger, the observations, the controller and the shield see the same layout
whichever the model.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from auv_marl._jit import inline_njit, njit
from auv_marl.config import VehicleConfig
from auv_marl.dynamics import DOF

__all__ = ["VEHICLE_PARAMETERS", "advance_full", "first_step_problem", "vehicle_parameters"]

# indices into the parameter array of vehicle_parameters()
_MASS = 0
_MODE = 1  # DELAYED, CONTINUOUS or BARE
DELAYED, CONTINUOUS, BARE = 0.0, 1.0, 2.0
_RESTORING = 2
_DRAG = 3  # 9: X_u|u|, Y_v|v|, Y_r|r|, Z_w|w|, Z_q|q|, M_w|w|, M_q|q|, N_v|v|, N_r|r|
_CROSS = 12  # 12: X_wq, X_qq, X_vr, X_rr, Y_uv, Y_ur, Z_uw, Z_uq, M_uw, M_uq, N_uv, N_ur
_M = 24  # 25: M row by row
_M_INV = 49  # 25: M^-1 row by row
_MODES = {"delayed": DELAYED, "continuous": CONTINUOUS, "bare": BARE}
VEHICLE_PARAMETERS = 74
"""Length of :func:`vehicle_parameters`' array."""


def mass_matrix(vehicle: VehicleConfig) -> np.ndarray:
    """M = M_RB + M_A (5, 5) of (7), for [u, v, w, q, r], with M_RB = diag(m, m, m, I_y,
    I_z): the centre of gravity's offset below the centre of buoyancy (z_g = 1.96 cm for
    the REMUS-100) enters the restoring moment only; its couplings m z_g between surge
    and pitch (0.6 kg m against I_y - M_q. = 8.3 kg m^2) are neglected, as the paper's
    M and C_R do."""
    m = vehicle.mass
    Iy, Iz = vehicle.inertia
    Xud, Yvd, Yrd, Zwd, Zqd, Mwd, Mqd, Nvd, Nrd = vehicle.added_mass
    return np.array(
        [
            [m - Xud, 0.0, 0.0, 0.0, 0.0],
            [0.0, m - Yvd, 0.0, 0.0, -Yrd],
            [0.0, 0.0, m - Zwd, -Zqd, 0.0],
            [0.0, 0.0, -Mwd, Iy - Mqd, 0.0],
            [0.0, -Nvd, 0.0, 0.0, Iz - Nrd],
        ]
    )


def vehicle_parameters(vehicle: VehicleConfig) -> np.ndarray:
    """The vehicle as the kernel reads it, (VEHICLE_PARAMETERS,) float64."""
    M = mass_matrix(vehicle)
    return np.concatenate(
        [
            [vehicle.mass, _MODES[vehicle.linearisation], vehicle.restoring],
            vehicle.quadratic_drag,
            vehicle.cross_terms,
            M.ravel(),
            np.linalg.inv(M).ravel(),
        ]
    )


@inline_njit
def _forces(p: np.ndarray, theta: float, nu: np.ndarray, out: np.ndarray) -> None:
    """The forces on the right of M nu' = tau + F(nu) - g(eta): the hydrodynamic force
    sums, the rigid-body Coriolis -C_RB(nu) nu and the restoring -g(eta), into out (5,)."""
    u, v, w, q, r = nu[0], nu[1], nu[2], nu[3], nu[4]
    m = p[_MASS]
    d, c = p[_DRAG : _DRAG + 9], p[_CROSS : _CROSS + 12]
    out[0] = d[0] * u * abs(u) + c[0] * w * q + c[1] * q * q + c[2] * v * r + c[3] * r * r
    out[0] += m * (v * r - w * q)
    out[1] = d[1] * v * abs(v) + d[2] * r * abs(r) + c[4] * u * v + c[5] * u * r - m * u * r
    out[2] = d[3] * w * abs(w) + d[4] * q * abs(q) + c[6] * u * w + c[7] * u * q + m * u * q
    out[3] = d[5] * w * abs(w) + d[6] * q * abs(q) + c[8] * u * w + c[9] * u * q
    out[3] -= p[_RESTORING] * math.sin(theta)
    out[4] = d[7] * v * abs(v) + d[8] * r * abs(r) + c[10] * u * v + c[11] * u * r


@inline_njit
def _to_world(eta: np.ndarray, nu: np.ndarray, out: np.ndarray) -> None:
    """eta' = J(eta) nu into out (5,) (the paper's J, roll zero)."""
    ct, st = math.cos(eta[3]), math.sin(eta[3])
    cp, sp = math.cos(eta[4]), math.sin(eta[4])
    u, v, w = nu[0], nu[1], nu[2]
    out[0] = cp * ct * u - sp * v + cp * st * w
    out[1] = sp * ct * u + cp * v + sp * st * w
    out[2] = -st * u + ct * w
    out[3] = nu[3]
    out[4] = nu[4] / ct


@inline_njit
def _to_body(eta: np.ndarray, rates: np.ndarray, out: np.ndarray) -> None:
    """nu = J(eta)^-1 eta' into out (5,) (R^T for the translation)."""
    ct, st = math.cos(eta[3]), math.sin(eta[3])
    cp, sp = math.cos(eta[4]), math.sin(eta[4])
    x, y, z = rates[0], rates[1], rates[2]
    out[0] = cp * ct * x + sp * ct * y - st * z
    out[1] = -sp * x + cp * y
    out[2] = cp * st * x + sp * st * y + ct * z
    out[3] = rates[3]
    out[4] = rates[4] * ct


@inline_njit
def _rate_terms(eta: np.ndarray, nu: np.ndarray, out: np.ndarray) -> None:
    """J'(eta, nu) nu into out (5,), with theta' = q and psi' = r / cos(theta)."""
    ct, st = math.cos(eta[3]), math.sin(eta[3])
    cp, sp = math.cos(eta[4]), math.sin(eta[4])
    u, v, w, q, r = nu[0], nu[1], nu[2], nu[3], nu[4]
    dtheta, dpsi = q, r / ct
    out[0] = (-sp * dpsi * ct - cp * st * dtheta) * u - cp * dpsi * v
    out[0] += (-sp * dpsi * st + cp * ct * dtheta) * w
    out[1] = (cp * dpsi * ct - sp * st * dtheta) * u - sp * dpsi * v
    out[1] += (cp * dpsi * st + sp * ct * dtheta) * w
    out[2] = -ct * dtheta * u - st * dtheta * w
    out[3] = 0.0
    out[4] = r * st / (ct * ct) * dtheta


@inline_njit
def _linearising_force(
    p: np.ndarray,
    eta: np.ndarray,
    nu: np.ndarray,
    u_cmd: np.ndarray,
    scratch: np.ndarray,
    tau: np.ndarray,
) -> None:
    """tau = M J^-1 (u - J' nu) - F(nu) + g(eta), the input giving eta'' = u at (eta, nu)."""
    want, body, forces = scratch[0], scratch[1], scratch[2]
    _rate_terms(eta, nu, want)
    for k in range(DOF):
        want[k] = u_cmd[k] - want[k]
    _to_body(eta, want, body)  # J^-1 (u - J' nu): J^-1 is R^T and diag(1, cos theta)
    _forces(p, eta[3], nu, forces)
    for k in range(DOF):
        s = 0.0
        for j in range(DOF):
            s += p[_M + DOF * k + j] * body[j]
        tau[k] = s - forces[k]


@inline_njit
def _derivative(
    p: np.ndarray,
    eta: np.ndarray,
    nu: np.ndarray,
    tau: np.ndarray,
    u_cmd: np.ndarray,
    continuous: bool,
    scratch: np.ndarray,
    d_eta: np.ndarray,
    d_nu: np.ndarray,
) -> None:
    """(eta', nu') of the vehicle at (eta, nu) under tau (or, ``continuous``, under the
    linearising force of that very state)."""
    if continuous:
        _linearising_force(p, eta, nu, u_cmd, scratch, tau)
    _to_world(eta, nu, d_eta)
    forces = scratch[3]
    _forces(p, eta[3], nu, forces)
    for k in range(DOF):
        s = 0.0
        for j in range(DOF):
            s += p[_M_INV + DOF * k + j] * (tau[j] + forces[j])
        d_nu[k] = s


STIFFNESS_STEP = 0.05
"""Largest product of a substep and the stiffest rate of the drag, lambda h, as the
diagonal estimate of :func:`_substeps` gives it (RK4 is stable up to 2.78 on the real
axis; the true largest eigenvalue of the Jacobian, sampled, reaches 1.4 times the
estimate, so 0.07 at most, 40 times inside): the quadratic drag's rate 2 |d| |nu| / M
grows with the speed (about 200 1/s for a REMUS-100 sliding sideways at 5 m/s), so a
physics step is cut into as many substeps as it takes. A step agrees with scipy's
adaptive integration to 1e-9 (tests/test_vehicle.py)."""
MOST_SUBSTEPS = 1000
"""The most substeps of a physics step (a vehicle this stiff, sliding at thousands of m/s,
has lost control long before: ``Simulation.lost_control``)."""


@inline_njit
def _substeps(p: np.ndarray, nu: np.ndarray, dt: float) -> int:
    """RK4 substeps of a physics step at velocities nu: ceil(lambda dt / STIFFNESS_STEP),
    lambda the largest rate 2 |d_k| |nu_k| / M_kk (+ |cross terms| |u| / M_kk)."""
    d, c = p[_DRAG : _DRAG + 9], p[_CROSS : _CROSS + 12]
    u = abs(nu[0])
    rates = (
        2.0 * abs(d[0] * nu[0]),
        2.0 * abs(d[1] * nu[1]) + abs(c[4] * u),
        2.0 * abs(d[8] * nu[4]) + abs(c[11] * u),
        2.0 * abs(d[3] * nu[2]) + abs(c[6] * u),
        2.0 * abs(d[6] * nu[3]) + abs(c[9] * u),
    )
    diagonal = (0, 1, 4, 2, 3)
    stiffest = 0.0
    for k in range(5):
        stiffest = max(stiffest, rates[k] / abs(p[_M + DOF * diagonal[k] + diagonal[k]]))
    steps = math.ceil(stiffest * dt / STIFFNESS_STEP)
    if not steps >= 1:  # (NaN velocities: one step, which keeps them NaN)
        return 1
    return min(steps, MOST_SUBSTEPS)


@njit
def advance_full(
    z: np.ndarray,
    delayed: np.ndarray,
    u: np.ndarray,
    active: np.ndarray,
    dt: float,
    p: np.ndarray,
    frozen: np.ndarray,
    applied: np.ndarray,
    out: np.ndarray,
    residual: np.ndarray,
) -> None:
    """One physics step of the full vehicle for a batch: the linearising force of the
    commanded input h(t) u (from the delayed state, held over the step; or at every stage;
    or none, for the bare hull), RK4 on (eta, nu), and the residual the step realised.

    Args:
        z: (B, n, 10) states [eta, J(eta) nu].  delayed: (B, n, 10) the states tau_d ago.
        u: (B, n, 5) commanded eta''.  active: (B, n) actuators on.
        p: the vehicle (:func:`vehicle_parameters`).
        frozen: (B,) envs not advanced (a vehicle lost control there): ``out`` is ``z``,
            nothing applied, no residual.
        applied: (B, n, 5) written: h(t) u.  out: (B, n, 10) written: the next states.
        residual: (B, n, 5) written: f = (eta'(t + h) - eta'(t)) / h - h(t) u, m/s^2 and
            rad/s^2, the mean of eta'' - u over the step (the linearisation's residual).
    """
    continuous = p[_MODE] == CONTINUOUS
    delayed_mode = p[_MODE] == DELAYED
    scratch = np.empty((4, DOF))
    eta, nu, tau = np.empty(DOF), np.empty(DOF), np.empty(DOF)
    stage_eta, stage_nu = np.empty(DOF), np.empty(DOF)
    k_eta, k_nu = np.empty((4, DOF)), np.empty((4, DOF))
    delayed_eta, delayed_nu = np.empty(DOF), np.empty(DOF)
    for b in range(z.shape[0]):
        if frozen[b]:
            for i in range(z.shape[1]):
                for k in range(DOF):
                    applied[b, i, k] = residual[b, i, k] = 0.0
                for k in range(2 * DOF):
                    out[b, i, k] = z[b, i, k]
            continue
        for i in range(z.shape[1]):
            on = active[b, i]
            for k in range(DOF):
                applied[b, i, k] = u[b, i, k] if on else 0.0
                eta[k] = z[b, i, k]
                delayed_eta[k] = delayed[b, i, k]
            _to_body(eta, z[b, i, DOF:], nu)
            _to_body(delayed_eta, delayed[b, i, DOF:], delayed_nu)
            if delayed_mode:
                _linearising_force(p, delayed_eta, delayed_nu, applied[b, i], scratch, tau)
            else:
                tau[:] = 0.0  # (continuous: each stage sets it; bare: no input)
            substeps = _substeps(p, nu, dt)
            h = dt / substeps
            for _ in range(substeps):
                for stage in range(4):
                    share = 0.0 if stage == 0 else (0.5 if stage < 3 else 1.0)
                    for k in range(DOF):
                        stage_eta[k] = eta[k] + share * h * (k_eta[stage - 1, k] if stage else 0.0)
                        stage_nu[k] = nu[k] + share * h * (k_nu[stage - 1, k] if stage else 0.0)
                    _derivative(p, stage_eta, stage_nu, tau, applied[b, i], continuous,
                                scratch, k_eta[stage], k_nu[stage])  # fmt: skip
                for k in range(DOF):
                    eta[k] += (
                        h / 6.0 * (k_eta[0, k] + 2 * k_eta[1, k] + 2 * k_eta[2, k] + k_eta[3, k])
                    )
                    nu[k] += h / 6.0 * (k_nu[0, k] + 2 * k_nu[1, k] + 2 * k_nu[2, k] + k_nu[3, k])
            rates = scratch[0]
            _to_world(eta, nu, rates)
            for k in range(DOF):
                out[b, i, k] = eta[k]
                out[b, i, DOF + k] = rates[k]
                residual[b, i, k] = (rates[k] - z[b, i, DOF + k]) / dt - applied[b, i, k]


_COEFFICIENTS = ("restoring", "added_mass", "quadratic_drag", "cross_terms")
"""The VehicleConfig fields :func:`first_step_problem` may blame, in the config's order."""


def _first_steps_finite(
    vehicle: VehicleConfig, dt: float, u_max: float, starts: np.ndarray
) -> np.ndarray | None:
    """None if the first physics step from every start (S, 10) under u = 0 and u = +/- u_max
    is finite, else the first start from which it is not."""
    p = vehicle_parameters(vehicle)
    S = len(starts)
    z = np.ascontiguousarray(starts, dtype=float)[:, None, :]
    on = np.ones((S, 1), dtype=np.bool_)
    frozen = np.zeros(S, dtype=np.bool_)
    applied, out, residual = np.empty((S, 1, DOF)), np.empty((S, 1, 2 * DOF)), np.empty((S, 1, DOF))
    for sign in (0.0, 1.0, -1.0):
        u = np.full((S, 1, DOF), sign * u_max)
        advance_full(z, z, u, on, dt, p, frozen, applied, out, residual)
        bad = ~np.isfinite(out).all(axis=(1, 2))
        if bad.any():
            return starts[int(np.argmax(bad))]
    return None


def first_step_problem(
    vehicle: VehicleConfig, dt: float, u_max: float, v_max: float, low: np.ndarray, high: np.ndarray
) -> tuple[str, Any, str] | None:
    """Whether the full vehicle's first physics step leaves some start in the box [low, high]
    (10,) with a state that is not finite: (the VehicleConfig field to blame, its value, what
    failed), or None.

    Tried: every corner of the attitude and the rates (theta, psi and the five rates, 128,
    clipped at v_max as a reset clips them) and the centre, each under u = 0 and u = +/- u_max
    on every component, from a constant history (a reset's). The field blamed is the
    coefficient, largest first, whose removal (set to 0) makes every such step finite;
    where no one coefficient does, the field (all of it) that holds the largest.
    """
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    varied = (3, 4, 5, 6, 7, 8, 9)
    corners = np.array(np.meshgrid(*[(0.0, 1.0)] * len(varied), indexing="ij")).reshape(7, -1).T
    starts = np.repeat(0.5 * (low + high)[None], len(corners) + 1, axis=0)
    starts[1:, varied] = low[list(varied)] + corners * (high - low)[list(varied)]
    np.clip(starts[:, DOF:], -v_max, v_max, out=starts[:, DOF:])
    start = _first_steps_finite(vehicle, dt, u_max, starts)
    if start is None:
        return None
    failed = (
        f"the first physics step (dt = {dt:g} s, u = 0 or +/-{u_max:g} on every component) "
        "from the initial state "
        f"{np.round(start, 4).tolist()} is not finite"
    )
    candidates = []
    for name in _COEFFICIENTS:
        values = np.atleast_1d(np.asarray(getattr(vehicle, name), dtype=float))
        candidates += [(abs(v), name, k, values) for k, v in enumerate(values.tolist()) if v]
    for _, name, k, values in sorted(candidates, key=lambda c: -c[0]):
        trial = values.copy()
        trial[k] = 0.0
        changed: Any = float(trial[0]) if name == "restoring" else tuple(trial.tolist())
        try:
            candidate = dataclasses.replace(vehicle, **{name: changed})
        except ValueError:  # (the change made the mass matrix invalid)
            continue
        if _first_steps_finite(candidate, dt, u_max, starts) is None:
            return (name if name == "restoring" else f"{name}[{k}]"), float(values[k]), failed
    # no one coefficient is the cause: the field that holds the largest of them
    _, name, _, values = max(candidates, key=lambda c: c[0])
    value = float(values[0]) if name == "restoring" else tuple(values.tolist())
    return name, value, failed
