"""The simulation core: a batch of multi-AUV systems stepped on stacked arrays.

Every array has a leading batch axis: positions and velocities are
``(num_envs, n_agents, 5)``. The PettingZoo environment is a thin face over a
batch of one; a batched vector env is another face over the same core. Nothing
here imports gymnasium or pettingzoo.

One physics step of length h (:meth:`Simulation.step`), from instant t_k to t_{k+1}:

1. In ``learned`` mode, agents that asked to broadcast (and are in an active
   window) sample and broadcast their state at t_k.
2. The acceleration a = f(x(t_k - tau), v(t_k - tau)) + h_i(t_k) u is held over
   the step and integrated exactly (dynamics.py); h_i(t_k) = 1 inside an active
   window (or near an obstacle), else 0: the actuators are off.
3. At the new instant t_{k+1} (:func:`_instant`; steps 2 and 3 are one compiled
   call, :func:`_physics_step`, since a physics step costs a few microseconds and
   every call's arguments cost their unboxing): the leader's and the
   obstacles' states, each agent's window flag, the broadcasts of this instant
   (event trigger (28), periodic, continuous, or the forced sample at a window
   start), and collisions. Broadcasts of one instant are decided simultaneously
   from the buffer as it was, then delivered at once (no transmission delay).

So an observation at t_k already contains the broadcasts made at t_k, as the
continuous-time controller (27) assumes. :meth:`reset` places the initial state
at t_0 = 0 and runs step 3 there (every follower's forced first broadcast).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from auv_marl._jit import njit
from auv_marl.barrier import braking_table
from auv_marl.comms import (
    ACOUSTIC,
    CHANNEL_COUNTS,
    EVENT,
    LEARNED,
    MODES,
    ChannelState,
    TriggerTerms,
    channel_parameters,
    decide,
    receive,
    sample,
    send,
    summarise,
    trigger_terms,
)
from auv_marl.config import ConfigError, EnvConfig
from auv_marl.currents import current_bounds, current_model, initial_current, step_current
from auv_marl.dynamics import (
    ATTITUDE,
    COORDINATES,
    DOF,
    POSITION,
    RATES,
    STATE_WIDTH,
    DelayBuffer,
    advance_controlled,
    make_residual,
    residual_rows,
)
from auv_marl.obstacles import (
    MOST_RESET_FAILURES,
    PLACEMENT_ATTEMPTS,
    ObstacleField,
    admissible_share,
    check_placeable,
    reset_failure,
)
from auv_marl.topology import build_graph
from auv_marl.trajectories import Trajectory
from auv_marl.vehicle import advance_full, vehicle_parameters

__all__ = ["Simulation", "Snapshot"]

NO_GAP = np.iinfo(np.int64).max
"""min_inter_event_steps of a follower with fewer than two broadcasts."""
TRANSLATION = POSITION  # (the name the modules reading Simulation's views know)


@dataclass(frozen=True)
class Snapshot:
    """A privileged, read-only view of one env of the batch (world frame; m, m/s, rad).

    Attributes:
        time: s.
        positions, velocities: (n, 3) translational states of the followers.
        leader_position, leader_velocity: (3,).
        obstacle_positions, obstacle_velocities, obstacle_accelerations: (m, 3).
        safety_distances: (m,) D_s per obstacle.
        states, rates: (n, 5) full generalised positions and velocities.
        leader_state, leader_rate: (5,).
        broadcast_states, broadcast_rates: (n, 5) latest broadcasts hat x, hat v.
        trigger_counts: (n,) broadcasts so far this episode.
        window_active: (n,) whether each follower's actuators are on.
        message_ages: (n, n) s since the message follower i holds of follower j was sent
            (row [i, j]; :meth:`Simulation.message_ages`).
    """

    time: float
    positions: np.ndarray
    velocities: np.ndarray
    leader_position: np.ndarray
    leader_velocity: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_velocities: np.ndarray
    obstacle_accelerations: np.ndarray
    safety_distances: np.ndarray
    states: np.ndarray
    rates: np.ndarray
    leader_state: np.ndarray
    leader_rate: np.ndarray
    broadcast_states: np.ndarray
    broadcast_rates: np.ndarray
    trigger_counts: np.ndarray
    window_active: np.ndarray
    message_ages: np.ndarray


MODEL = (
    "mode",
    "residual_kind",
    "damping",
    "drag",
    "restoring",
    "leader_table",
    "threshold_table",
    "table_start",
    "offsets_z",
    "laplacian",
    "pinning",
    "beta1",
    "safety_distances",
    "braking",
    "push",
    "near_radius",
    "braking_rule",
    "coast",
    "pair_braking",
    "pair_push",
    "agent_distance",
    "steps_per_period",
    "window_steps",
    "periodic_interval",
    "force_window_start",
    "channel",
)
"""The last arguments of the instant's kernels, what stays fixed over an episode: the
comms mode, the residual (kind, c, d, k) of :class:`~auv_marl.dynamics.Residual`, the
leader table (S, 15) [x_0, v_0, a_0] per physics step and the threshold table (S,) from
the step table_start[0] on,
offsets_z (n, 10), L (n, n), c (n,), beta_1, D_s (B, m), each obstacle's braking b and
coasting push (B, m) and the proximity rule's parameters (see :func:`_proximity`), the
period and the window in physics steps, the periodic interval (steps),
force_window_start and the channel (:func:`auv_marl.comms.channel_parameters`). Passed
flat: a nested tuple costs the call more than its elements (a physics step is a few
microseconds)."""


DELAY_LINE_BYTES = 2 * 2**30
"""Largest delay line (delay steps x envs x AUVs x 10 states of 8 bytes) a Simulation
builds."""

LOST_PITCH = math.radians(85.0)
"""A full-model vehicle whose pitch reaches this has lost control: its Euler angles near
their singularity (psi' = r / cos(theta)), the episode ends (``Simulation.lost_control``)."""
PITCH_INDEX = ATTITUDE.start

CHANNEL_BYTES = 2 * 2**30
"""Largest acoustic channel state (messages in flight, :class:`auv_marl.comms.ChannelState`)
a Simulation builds."""

TABLE_STEPS = 2**17
"""Most physics steps of the leader and threshold tables (16 MiB; 1310.72 s at the paper's
0.01 s step): a longer episode's tables are filled anew when its steps pass their end."""


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.flags.writeable = False
    return out


@njit
def _cannot_stop(
    rel: np.ndarray,
    dv: np.ndarray,
    distance: float,
    clearance: float,
    coast: float,
    braking: float,
    push: float,
) -> bool:
    """Whether an approach could not be stopped after coasting through an off-window.

    Coasting ``coast`` seconds (T - omega) with the approach pushed by up to ``push``
    (the drift and the obstacle's acceleration at their bounds), from approach speed s:
    s' = s + push coast, c' = clearance - s coast - push coast^2 / 2; then braking at
    ``braking`` (the shield's sampled-data braking b, :func:`auv_marl.barrier.braking_table`)
    must still stop it: s'^2 <= 2 b c' (for s' > 0), with c' > 0.
    """
    approach = -(rel[0] * dv[0] + rel[1] * dv[1] + rel[2] * dv[2]) / max(distance, 1e-12)
    speed = max(approach + push * coast, 0.0)
    left = clearance - approach * coast - 0.5 * push * coast * coast
    return left <= 0.0 or speed * speed > 2.0 * braking * left


@njit
def _proximity(
    z: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    safety_distances: np.ndarray,
    near_radius: float,
    braking_rule: bool,
    coast: float,
    braking: np.ndarray,
    push: np.ndarray,
    pair_braking: float,
    pair_push: float,
    agent_distance: float,
    distances: np.ndarray,
    near: np.ndarray,
    collided: np.ndarray,
) -> None:
    """Obstacle distances, and each follower's near / collided flags (obstacles and AUVs).

    Near an obstacle (off-windows suppressed): its centre within ``near_radius``, or
    (``braking_rule``) an approach that could not be stopped after coasting ``coast``
    seconds (:func:`_cannot_stop`, with each obstacle's ``braking`` and ``push``).
    Collided: closer than D_s. Between followers (when ``agent_distance`` > 0): collided
    closer than it, near within twice it or an approach that the pair's braking could
    not stop after coasting.

    Args:
        z: (B, n, 10).  obstacle_positions, obstacle_velocities: (B, m, 3).
        safety_distances, braking, push: (B, m).  distances: (B, n, m) written, m.
        near, collided: (B, n) written.
    """
    B, n = z.shape[0], z.shape[1]
    m = obstacle_positions.shape[1]
    rel = np.empty(3)
    dv = np.empty(3)
    for b in range(B):
        for i in range(n):
            is_near = False
            is_collided = False
            for o in range(m):
                for k in range(3):
                    rel[k] = z[b, i, k] - obstacle_positions[b, o, k]
                    dv[k] = z[b, i, DOF + k] - obstacle_velocities[b, o, k]
                d = math.sqrt(rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2])
                distances[b, i, o] = d
                clearance = d - safety_distances[b, o]
                is_collided |= clearance < 0.0
                is_near |= d < near_radius
                if braking_rule and not is_near:
                    is_near = _cannot_stop(rel, dv, d, clearance, coast, braking[b, o], push[b, o])
            if agent_distance > 0.0:
                for j in range(n):
                    if j == i:
                        continue
                    for k in range(3):
                        rel[k] = z[b, i, k] - z[b, j, k]
                        dv[k] = z[b, i, DOF + k] - z[b, j, DOF + k]
                    gap = math.sqrt(rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2])
                    clearance = gap - agent_distance
                    is_collided |= clearance < 0.0
                    is_near |= clearance < agent_distance
                    if braking_rule and not is_near:
                        is_near = _cannot_stop(
                            rel, dv, gap, clearance, coast, pair_braking, pair_push
                        )
            near[b, i] = is_near
            collided[b, i] = is_collided


@njit
def _tracking_errors(
    z: np.ndarray, offsets_z: np.ndarray, leader_z: np.ndarray, out: np.ndarray
) -> None:
    """out (3, B, n): position, translational-velocity and attitude errors to the slot."""
    for b in range(z.shape[0]):
        for i in range(z.shape[1]):
            position = velocity = attitude = 0.0
            for k in range(3):
                e = z[b, i, k] - offsets_z[i, k] - leader_z[b, k]
                position += e * e
                e = z[b, i, DOF + k] - offsets_z[i, DOF + k] - leader_z[b, DOF + k]
                velocity += e * e
            for k in range(ATTITUDE.start, ATTITUDE.stop):
                e = z[b, i, k] - offsets_z[i, k] - leader_z[b, k]
                attitude += e * e
            out[0, b, i] = math.sqrt(position)
            out[1, b, i] = math.sqrt(velocity)
            out[2, b, i] = math.sqrt(attitude)


@njit
def _instant(
    z: np.ndarray,
    delayed: np.ndarray,
    mask: np.ndarray,
    step_index: np.ndarray,
    from_table: bool,
    leader_z: np.ndarray,
    threshold: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    drift: np.ndarray,
    distances: np.ndarray,
    nearest: np.ndarray,
    window_active: np.ndarray,
    errors: np.ndarray,
    collided: np.ndarray,
    broadcast: np.ndarray,
    forced_broadcast: np.ndarray,
    terms: np.ndarray,
    hat_z: np.ndarray,
    trigger_counts: np.ndarray,
    forced_counts: np.ndarray,
    last_broadcast_step: np.ndarray,
    min_inter_event_steps: np.ndarray,
    has_broadcast: np.ndarray,
    heard_z: np.ndarray,
    heard_step: np.ndarray,
    flight_z: np.ndarray,
    flight_step: np.ndarray,
    flight_times: np.ndarray,
    flight_status: np.ndarray,
    flight_bounds: np.ndarray,
    modem: np.ndarray,
    channel_counts: np.ndarray,
    channel_keys: np.ndarray,
    mode: int,
    residual_kind: int,
    damping: float,
    drag: float,
    restoring: float,
    leader_table: np.ndarray,
    threshold_table: np.ndarray,
    table_start: np.ndarray,
    offsets_z: np.ndarray,
    laplacian: np.ndarray,
    pinning: np.ndarray,
    beta1: float,
    safety_distances: np.ndarray,
    braking: np.ndarray,
    push: np.ndarray,
    near_radius: float,
    braking_rule: bool,
    coast: float,
    pair_braking: float,
    pair_push: float,
    agent_distance: float,
    steps_per_period: int,
    window_steps: int,
    periodic_interval: int,
    force_window_start: bool,
    channel: np.ndarray,
) -> bool:
    """Step 3 of the module docstring for the envs in ``mask`` (B,), in place; True if a
    follower of a masked env is in collision.

    Every env gets the leader's state (rows of the episode's tables when ``from_table``,
    else ``leader_z`` and ``threshold`` as the caller wrote them), the drift
    f of its delayed state, its obstacle distances, its window flags (of the phase, or
    near an obstacle or another AUV) and its tracking errors; the masked envs also take
    this instant's collisions, trigger terms (28) (event mode) and broadcasts
    (:func:`auv_marl.comms.decide`), which are decided from what each follower holds
    (with the acoustic channel, after the messages due by now have arrived:
    :func:`auv_marl.comms.receive`), then sent (:func:`auv_marl.comms.send`) and sampled
    (:func:`auv_marl.comms.sample`).

    Args:
        leader_z, threshold: (B, 10), (B,).
        drift, distances, nearest, window_active, errors: (B, n, 5), (B, n, m), (B, n),
            (B, n), (3, B, n) written for all envs (``nearest``: min over the obstacles of
            ``distances``, inf without obstacles).
        collided, broadcast, forced_broadcast (the forced window-start samples among the
            broadcasts), terms (4, B, n), hat_z and the broadcast bookkeeping (trigger and
            forced counts, ...) and the channel's arrays (heard_z ... channel_keys, of
            :class:`auv_marl.comms.ChannelState`; empty with the ideal channel): updated for
            the masked envs only.
        mode ... channel: what stays fixed over an episode (:data:`MODEL`).
    """
    B, n = z.shape[0], z.shape[1]
    if from_table:
        for b in range(B):
            row = leader_table[step_index[b] - table_start[0]]
            for k in range(STATE_WIDTH):
                leader_z[b, k] = row[k]
            threshold[b] = threshold_table[step_index[b] - table_start[0]]
    residual_rows(
        delayed.reshape(B * n, STATE_WIDTH), residual_kind, damping, drag, restoring,
        drift.reshape(B * n, DOF),
    )  # fmt: skip
    near = np.empty((B, n), dtype=np.bool_)
    collided_now = np.empty((B, n), dtype=np.bool_)
    _proximity(
        z,
        obstacle_positions,
        obstacle_velocities,
        safety_distances,
        near_radius,
        braking_rule,
        coast,
        braking,
        push,
        pair_braking,
        pair_push,
        agent_distance,
        distances,
        near,
        collided_now,
    )
    for b in range(B):
        in_window = step_index[b] % steps_per_period < window_steps
        for i in range(n):
            window_active[b, i] = in_window or near[b, i]
            closest = math.inf
            for o in range(distances.shape[2]):
                d = distances[b, i, o]
                if d < closest or math.isnan(d):  # NaN propagates, as in numpy's min
                    closest = d
                    if math.isnan(d):
                        break
            nearest[b, i] = closest
    _tracking_errors(z, offsets_z, leader_z, errors)
    acoustic = channel[0] == ACOUSTIC
    if acoustic:  # the messages due by now arrive before this instant's decisions
        receive(mask, step_index, laplacian, heard_z, heard_step, flight_z, flight_step,
                flight_times, flight_status, flight_bounds, channel_counts)  # fmt: skip
    terms_now = np.empty((4, B, n))
    if mode == EVENT:
        trigger_terms(
            beta1, threshold, z, hat_z, offsets_z, laplacian, pinning, leader_z, acoustic,
            heard_z, terms_now,
        )  # fmt: skip
    fire = np.zeros((B, n), dtype=np.bool_)
    forced = np.zeros((B, n), dtype=np.bool_)
    any_collision = False
    for b in range(B):
        if not mask[b]:
            continue
        decide(b, step_index[b], mode, steps_per_period, window_steps, periodic_interval,
               force_window_start, window_active, terms_now[3], fire, forced)  # fmt: skip
        for i in range(n):
            if mode == EVENT:
                for part in range(4):
                    terms[part, b, i] = terms_now[part, b, i]
            collided[b, i] = collided_now[b, i]
            any_collision |= collided_now[b, i]
    if acoustic:  # (takes the senders that may not transmit out of fire, adds those that may)
        send(mask, fire, forced, step_index, z, channel, heard_z, heard_step, flight_z,
             flight_step, flight_times, flight_status, flight_bounds, modem, channel_counts,
             channel_keys)  # fmt: skip
    for b in range(B):
        if not mask[b]:
            continue
        for i in range(n):
            broadcast[b, i] = fire[b, i]
            is_forced = forced[b, i] and fire[b, i]
            forced_broadcast[b, i] = is_forced
            forced_counts[b, i] += 1 if is_forced else 0
    sample(fire, step_index, z, hat_z, trigger_counts, last_broadcast_step,
           min_inter_event_steps, has_broadcast)  # fmt: skip
    return any_collision


@njit
def _physics_step(
    u: np.ndarray,
    z: np.ndarray,
    drift: np.ndarray,
    actuators_on: np.ndarray,
    dt: float,
    v_max: float,
    applied: np.ndarray,
    z_next: np.ndarray,
    history: np.ndarray,
    write_slot: int,
    read_slot: int,
    current: np.ndarray,
    current_keys: np.ndarray,
    current_model: np.ndarray,
    water_velocities: np.ndarray,
    vehicle: np.ndarray,
    lost_control: np.ndarray,
    mask: np.ndarray,
    step_index: np.ndarray,
    from_table: bool,
    leader_z: np.ndarray,
    threshold: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    drift_next: np.ndarray,
    distances: np.ndarray,
    nearest: np.ndarray,
    window_active: np.ndarray,
    errors: np.ndarray,
    collided: np.ndarray,
    broadcast: np.ndarray,
    forced_broadcast: np.ndarray,
    terms: np.ndarray,
    hat_z: np.ndarray,
    trigger_counts: np.ndarray,
    forced_counts: np.ndarray,
    last_broadcast_step: np.ndarray,
    min_inter_event_steps: np.ndarray,
    has_broadcast: np.ndarray,
    heard_z: np.ndarray,
    heard_step: np.ndarray,
    flight_z: np.ndarray,
    flight_step: np.ndarray,
    flight_times: np.ndarray,
    flight_status: np.ndarray,
    flight_bounds: np.ndarray,
    modem: np.ndarray,
    channel_counts: np.ndarray,
    channel_keys: np.ndarray,
    mode: int,
    residual_kind: int,
    damping: float,
    drag: float,
    restoring: float,
    leader_table: np.ndarray,
    threshold_table: np.ndarray,
    table_start: np.ndarray,
    offsets_z: np.ndarray,
    laplacian: np.ndarray,
    pinning: np.ndarray,
    beta1: float,
    safety_distances: np.ndarray,
    braking: np.ndarray,
    push: np.ndarray,
    near_radius: float,
    braking_rule: bool,
    coast: float,
    pair_braking: float,
    pair_push: float,
    agent_distance: float,
    steps_per_period: int,
    window_steps: int,
    periodic_interval: int,
    force_window_start: bool,
    channel: np.ndarray,
) -> bool:
    """Steps 2 and 3 of the module docstring in one call (a physics step costs a few
    microseconds, so the calls themselves would dominate): the held step
    (:func:`~auv_marl.dynamics.advance_controlled`) from ``z`` to ``z_next``, the state
    ``z`` stored in the delay history (``history[write_slot]``), the current's drift of
    the positions and its step (``current`` (B, 3), :mod:`auv_marl.currents`; the
    obstacles' velocities in the water, ``water_velocities`` (B, m, 3), written), the step
    counters, and the new instant (:func:`_instant`, delayed state ``history[read_slot]``,
    the obstacles' velocities relative to the water). True if a follower is in collision
    at the new instant.

    The full vehicle's loss of control (``lost_control`` (B, n), updated): a pitch that
    reaches LOST_PITCH, or a state that is no longer finite. An env where a vehicle has
    lost control is frozen from then on, until its reset: its followers keep their state
    (the last finite one: a step that blows a state up is not taken), nothing is applied,
    no drift acts, they take no broadcast, no collision and no window (``window_active``
    False from the instant of the loss, so no shield filters it); its time, leader and
    obstacles go on. So no kernel reads a blown-up state."""
    B, n = z.shape[0], z.shape[1]
    full = vehicle.shape[0] > 0
    realised = np.empty((B if full else 0, n, DOF))
    frozen = np.zeros(B if full else 0, dtype=np.bool_)
    instant_mask = mask
    if full:  # (history[write_slot] still holds the delayed state of this instant)
        for b in range(B):
            for i in range(n):
                frozen[b] |= lost_control[b, i]
        advance_full(z, history[write_slot], u, actuators_on, dt, vehicle, frozen, applied,
                     z_next, realised)  # fmt: skip
        instant_mask = mask.copy()
        for b in range(B):
            if not frozen[b]:
                frozen[b] = _lose_control(z, z_next, realised, applied, lost_control, b)
            instant_mask[b] &= not frozen[b]
    else:
        advance_controlled(z, drift, u, actuators_on, dt, v_max, applied, z_next)
    relative_velocities = obstacle_velocities
    if current_model[0] != 0.0:  # the water carries every AUV: c held over the step
        for b in range(B):
            if full and frozen[b]:
                continue
            for i in range(n):
                for k in range(POSITION.start, POSITION.stop):
                    z_next[b, i, k] += current[b, k] * dt
        step_current(current_model, current_keys, step_index, current)
        for b in range(obstacle_velocities.shape[0]):
            for o in range(obstacle_velocities.shape[1]):
                for k in range(3):
                    water_velocities[b, o, k] = obstacle_velocities[b, o, k] - current[b, k]
        relative_velocities = water_velocities
    history[write_slot] = z
    for b in range(step_index.shape[0]):
        step_index[b] += 1
    any_collision = _instant(
        z_next, history[read_slot], instant_mask, step_index, from_table, leader_z, threshold,
        obstacle_positions, relative_velocities, drift_next, distances, nearest,
        window_active, errors, collided, broadcast, forced_broadcast, terms, hat_z,
        trigger_counts, forced_counts, last_broadcast_step, min_inter_event_steps,
        has_broadcast, heard_z, heard_step, flight_z, flight_step, flight_times, flight_status,
        flight_bounds, modem, channel_counts, channel_keys, mode, residual_kind, damping, drag,
        restoring, leader_table, threshold_table, table_start, offsets_z, laplacian, pinning,
        beta1, safety_distances, braking, push, near_radius, braking_rule, coast, pair_braking,
        pair_push, agent_distance, steps_per_period, window_steps, periodic_interval,
        force_window_start, channel,
    )  # fmt: skip
    if full:  # the full model's drift: the residual its last step realised
        drift_next[:] = realised
        for b in range(B):
            lost = False
            for i in range(n):
                lost |= lost_control[b, i]
            for i in range(n):
                if frozen[b]:  # (not advanced: nothing was broadcast at this instant)
                    broadcast[b, i] = forced_broadcast[b, i] = False
                if lost:  # (frozen from the next step on: no actuators over it)
                    window_active[b, i] = False
    return any_collision


@njit
def _lose_control(
    z: np.ndarray,
    z_next: np.ndarray,
    realised: np.ndarray,
    applied: np.ndarray,
    lost_control: np.ndarray,
    b: int,
) -> bool:
    """Env b's losses of control over the step from ``z`` to ``z_next`` (each follower
    whose pitch reached LOST_PITCH or whose state is not finite is marked in
    ``lost_control``); where a state is not finite, the env keeps ``z`` (the step is not
    taken: nothing applied, no residual) and True is returned (frozen at once)."""
    blown_up = False
    for i in range(z.shape[1]):
        finite = True
        for k in range(STATE_WIDTH):
            finite &= math.isfinite(z_next[b, i, k])
        if not finite or abs(z_next[b, i, PITCH_INDEX]) >= LOST_PITCH:
            lost_control[b, i] = True
        blown_up |= not finite
    if blown_up:
        for i in range(z.shape[1]):
            for k in range(STATE_WIDTH):
                z_next[b, i, k] = z[b, i, k]
            for k in range(DOF):
                realised[b, i, k] = applied[b, i, k] = 0.0
    return blown_up


def _check_spacing(config: EnvConfig, pair_budget: int = 4 * 10**7) -> None:
    """Refuse initial-state ranges in which a reset would often fail to draw positions
    that keep every pair of followers ``agent_collision_distance`` apart.

    Estimates the share of admissible draws from seeded draws (400, fewer for large
    teams: as many as keep the pairs computed under ``pair_budget``, 20 at least; one
    draw at a time, so the memory is n x n) and, from a lower bound of it
    (:func:`~auv_marl.obstacles.admissible_share`), the chance that a reset's
    :data:`~auv_marl.obstacles.PLACEMENT_ATTEMPTS` draws all fail.

    Raises:
        ConfigError: that chance is above
            :data:`~auv_marl.obstacles.MOST_RESET_FAILURES`, naming the distance.
    """
    n, distance = config.n_agents, config.agent_collision_distance
    if distance <= 0 or n < 2:
        return
    draws = max(20, min(400, pair_budget // (n * n)))
    init = config.initial_state
    rng = np.random.default_rng(0)
    low, high = np.asarray(init.low)[TRANSLATION], np.asarray(init.high)[TRANSLATION]
    admissible = 0
    for _ in range(draws):
        p = rng.uniform(low, high, size=(n, 3))
        squared = np.sum(p * p, axis=1)
        gaps = squared[:, None] + squared[None, :] - 2.0 * (p @ p.T)  # squared distances
        np.fill_diagonal(gaps, np.inf)
        # (the expansion loses precision near 0: a margin of 1e-9 of the box's scale)
        admissible += bool(gaps.min() >= distance**2 * (1.0 - 1e-9))
    rate = admissible / draws
    failure = reset_failure(admissible_share(admissible, draws))
    if failure > MOST_RESET_FAILURES:
        raise ConfigError(
            f"EnvConfig.agent_collision_distance = {distance!r} is invalid: only {rate:.1%} "
            f"of {draws} draws of {n} initial positions in InitialStateConfig's ranges keep "
            f"every pair of AUVs {distance} m apart, so a reset would fail in "
            f"{PLACEMENT_ATTEMPTS} draws with chance {failure:.2g}; expected at most "
            f"{MOST_RESET_FAILURES:g}: widen the position ranges of "
            "InitialStateConfig.low/high or lower the distance"
        )


class Simulation:
    """A batch of ``num_envs`` independent multi-AUV systems sharing one configuration.

    The state of follower i is stored as one row z_i = [x_i, v_i] (10 numbers), so
    that the trigger, the delay buffer and the broadcast buffer each work on one
    array; ``x``, ``v``, ``hat_x``, ``hat_v`` are views of it. A step replaces the
    arrays (it does not write into them), so a reference taken earlier keeps its values.

    Public arrays (read them, do not write them):
        step_index: (B,) physics step of each env; time = step_index * h.
        z, x, v: (B, n, 10), (B, n, 5), (B, n, 5) follower states.
        hat_z, hat_x, hat_v: the same for the latest broadcasts.
        leader_z, leader_x, leader_v: (B, 10), (B, 5) x 2: the leader now.
        offsets, offsets_z: (n, 5) formation offsets delta, and [delta, 0] (n, 10).
        window_active: (B, n) actuators on over the next step.
        broadcast: (B, n) broadcasts made during the last physics step (or at reset).
        forced_broadcast: (B, n) the followers whose broadcasts of the last physics step
            were forced window-start samples only (``CommsConfig.force_window_start``;
            event and learned modes), which no policy can avoid.
        trigger_counts: (B, n) broadcasts this episode.
        forced_counts: (B, n) the forced window-start samples among them (event and
            learned modes); the rest, ``trigger_counts - forced_counts``, are optional.
        last_broadcast_step: (B, n) physics step of each follower's latest broadcast.
        min_inter_event_steps: (B, n) shortest gap between two broadcasts this episode,
            physics steps (NO_GAP before the second broadcast).
        obstacle_distances: (B, n, m) follower to obstacle-centre distances, m.
        nearest_obstacle_distance: (B, n) the least of them (inf without obstacles), m.
        collided: (B, n) follower closer than D_s to an obstacle (or another follower).
        any_collision: whether ``collided`` holds anywhere (see the property).
        lost_control: (B, n) a full-model vehicle whose pitch reached LOST_PITCH (85 deg)
            or whose state is not finite (always False with model (23)); the faces end
            its episode, and the core freezes its env until the reset (see
            :func:`_physics_step`: the followers keep their last finite state).
        applied_u: (B, n, 5) the control applied over the last step (zero off-window).
        trigger_terms: the parts of g_i (28) at the current instant (event mode), or None.
    """

    def __init__(self, config: EnvConfig, num_envs: int = 1) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid: expected an integer >= 1")
        self.config = config
        self.num_envs = num_envs
        n = config.n_agents
        self.n_agents = n
        dyn, comms = config.dynamics, config.comms
        self.dt = dyn.dt
        self._v_max = float(dyn.v_max)
        self.graph = build_graph(config.topology, n)
        self.laplacian = self.graph.laplacian
        self.pinning = self.graph.pinning
        # in_neighbours[i, j] = 1 if follower i receives j's broadcasts (a_ij != 0)
        self._in_neighbours = (self.laplacian != 0).astype(np.int64)
        np.fill_diagonal(self._in_neighbours, 0)
        self.trajectory = Trajectory(config.trajectory)
        if config.obstacles.random_field is not None:
            check_placeable(config.obstacles.random_field, self.trajectory)
        _check_spacing(config)
        self.residual = make_residual(dyn)
        self._full = dyn.model == "full"
        self.lost_control = np.zeros((num_envs, n), dtype=bool)
        self.any_lost_control = False  # (whether lost_control holds anywhere)
        self._vehicle = vehicle_parameters(dyn.vehicle) if self._full else np.zeros(0)
        current = config.current
        self._has_current = not current.is_still
        self._current_model = current_model(current, dyn.dt)
        self._current_speed, self._current_acceleration = current_bounds(current, dyn.dt)
        self.current = np.zeros((num_envs, 3))  # the water's velocity over ground now, m/s
        self._current_keys = np.zeros(num_envs, dtype=np.uint64)
        self.obstacles = ObstacleField(config.obstacles, num_envs)
        self.offsets = (
            np.zeros((n, DOF))
            if config.formation_offsets is None
            else np.asarray(config.formation_offsets, dtype=float)
        )
        self.offsets_z = np.concatenate([self.offsets, np.zeros((n, DOF))], axis=1)
        self.steps_per_period = round(comms.period / dyn.dt)
        self.window_steps = round(comms.window / dyn.dt)
        self.threshold_divisor = float(comms.threshold_divisor or n)
        # The leader and the trigger threshold depend on time only: tabulate them on the
        # episode's grid ([x_0, v_0, a_0] per step), at most TABLE_STEPS + 1 rows so that
        # memory does not grow with max_time; a longer episode's tables are filled anew
        # from the batch's earliest step when it passes their end (_new_leader_rows).
        grid = np.arange(min(config.steps_per_episode, TABLE_STEPS) + 1) * dyn.dt
        self._leader_table, self._threshold_table = self._time_rows(grid)
        self._leader_origin = self._leader_table[0].copy()  # the leader at t = 0
        self._table_start = np.zeros(1, dtype=np.int64)  # the tables' first step
        self._start = 0  # (the same as a Python int, for the per-step check)
        shape = (num_envs, n, STATE_WIDTH)
        self.step_index = np.zeros(num_envs, dtype=np.int64)
        self.z = np.zeros(shape)
        self.hat_z = np.zeros(shape)
        line = dyn.delay_steps * num_envs * n * STATE_WIDTH * 8  # bytes of the delay line
        if line > DELAY_LINE_BYTES:
            raise ConfigError(
                f"DynamicsConfig.delay = {dyn.delay!r} is invalid for {num_envs} envs of {n} "
                f"AUVs: expected a delay line ({dyn.delay_steps} steps x {num_envs} x {n} "
                f"states, {line / 2**30:.1f} GiB) of at most {DELAY_LINE_BYTES / 2**30:g} GiB"
            )
        self.buffer = DelayBuffer(dyn.delay_steps, shape)
        self.window_active = np.ones((num_envs, n), dtype=bool)
        self.broadcast = np.zeros((num_envs, n), dtype=bool)
        self.forced_broadcast = np.zeros((num_envs, n), dtype=bool)
        self.trigger_counts = np.zeros((num_envs, n), dtype=np.int64)
        self.forced_counts = np.zeros((num_envs, n), dtype=np.int64)
        self.last_broadcast_step = np.zeros((num_envs, n), dtype=np.int64)
        self.min_inter_event_steps = np.full((num_envs, n), NO_GAP, dtype=np.int64)
        self.collided = np.zeros((num_envs, n), dtype=bool)
        self._has_broadcast = np.zeros((num_envs, n), dtype=bool)
        self.applied_u = np.zeros((num_envs, n, DOF))
        self._terms = np.zeros((4, num_envs, n))
        self._every_env = np.ones(num_envs, dtype=np.bool_)
        self._mode = MODES.index(comms.mode)
        self._channel_parameters = channel_parameters(comms.channel, dyn.dt)
        self._acoustic = comms.channel.kind == "acoustic"
        # Each sender sends at most two messages a step (a learned request before the step,
        # a forced sample at its instant), each in flight for at most flight_steps.
        capacity = 2 * comms.channel.flight_steps(dyn.dt) + 2 if self._acoustic else 0
        channel_bytes = ChannelState.nbytes(num_envs, n, capacity) if self._acoustic else 0
        if channel_bytes > CHANNEL_BYTES:
            raise ConfigError(
                f"ChannelConfig.max_range = {comms.channel.max_range!r} is invalid for "
                f"{num_envs} envs of {n} AUVs: expected messages in flight of at most "
                f"{CHANNEL_BYTES / 2**30:g} GiB ({capacity} per sender and receiver, "
                f"{channel_bytes / 2**30:.1f} GiB): a shorter max_range, a shorter message "
                "(message_bits / bit_rate), fewer AUVs or fewer envs"
            )
        self._channel_state = (
            ChannelState(num_envs, n, capacity) if self._acoustic else ChannelState(0, 0, 0)
        )
        pair_braking, pair_push = braking_table(
            config, np.zeros(1), np.zeros(1), np.array([config.agent_collision_distance]), 2.0
        )
        self._pair_braking = float(pair_braking[0])
        self._pair_push = float(pair_push[0])
        self._braking, self._push = self._braking_tables()
        self._errors = np.zeros((3, num_envs, n))  # tracking errors of the current instant
        self._any_collision = False
        self._obstacle_positions = self.obstacles.centres
        self._still = np.zeros_like(self.obstacles.centres)  # the motion of still obstacles
        self._water_velocities = self._still
        self._obstacle_velocities = self._obstacle_accelerations = self._still
        self.obstacle_distances = np.zeros((num_envs, n, self.obstacles.count))
        self.nearest_obstacle_distance = np.full((num_envs, n), np.inf)
        self.drift = np.zeros((num_envs, n, DOF))
        self._set_model()
        self._sampled = False  # no instant yet (the first reset samples t = 0)
        if self._new_leader_rows(0):  # the leader at t = 0 until then
            self.leader_z[:] = self._leader_table[0, :STATE_WIDTH]
            self._threshold_now[:] = self._threshold_table[0]

    # ------------------------------------------------------------- state views
    @property
    def x(self) -> np.ndarray:
        """(B, n, 5) generalised positions [x, y, z, theta, psi], m and rad."""
        return self.z[..., COORDINATES]

    @property
    def v(self) -> np.ndarray:
        """(B, n, 5) generalised velocities [u, v, w, q, r], m/s and rad/s."""
        return self.z[..., RATES]

    @property
    def hat_x(self) -> np.ndarray:
        """(B, n, 5) latest broadcast positions."""
        return self.hat_z[..., COORDINATES]

    @property
    def hat_v(self) -> np.ndarray:
        """(B, n, 5) latest broadcast velocities."""
        return self.hat_z[..., RATES]

    @property
    def leader_x(self) -> np.ndarray:
        """(B, 5) the leader's position now."""
        return self.leader_z[:, COORDINATES]

    @property
    def leader_v(self) -> np.ndarray:
        """(B, 5) the leader's velocity now."""
        return self.leader_z[:, RATES]

    # ------------------------------------------------------------------ time
    @property
    def time(self) -> np.ndarray:
        """(B,) current time, s."""
        return self.step_index * self.dt

    def _time_rows(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What depends on time only, at times t (S,): the leader's [x_0, v_0, a_0] (S, 15)
        and the trigger's threshold beta_2 / divisor e^{-sigma t} + epsilon (S,) of (28)
        (epsilon: ``CommsConfig.threshold_floor``)."""
        comms = self.config.comms
        threshold = (comms.beta2 / self.threshold_divisor) * np.exp(-comms.sigma * t)
        threshold += comms.threshold_floor
        return np.concatenate(self.trajectory.leader_state(t), axis=-1), threshold

    def _new_leader_rows(self, ahead: int) -> bool:
        """New leader arrays for the instant ``ahead`` (0 or 1) steps after ``step_index``;
        True if they are to be read from the tables (by the instant's kernel), False if
        they are written here, from the trajectory.

        The tables hold the steps from ``_start`` on; when the batch's instants leave
        them but span at most half the steps they hold, they are filled anew (in place,
        from the earliest instant; so a refill serves at least that many steps), else
        (envs far apart in their episodes) the instants are computed here. Both compute
        what the trajectory gives at ``step * dt``.
        """
        B = self.num_envs
        self.leader_z = np.empty((B, STATE_WIDTH))
        self._threshold_now = np.empty(B)
        # (a Python int: numpy scalar arithmetic costs a step more than the rest of this)
        last = (self.step_index.item(0) if B == 1 else int(self.step_index.max())) + ahead
        rows = len(self._leader_table)
        if self._start == 0 and last < rows:  # (the common case, without the batch's min)
            return True
        first = (self.step_index.item(0) if B == 1 else int(self.step_index.min())) + ahead
        if self._start <= first and last < self._start + rows:
            return True
        if last - first <= rows // 2:  # (a refill then lasts at least rows / 2 steps)
            self._leader_table[:], self._threshold_table[:] = self._time_rows(
                (first + np.arange(rows)) * self.dt
            )
            self._table_start[0] = self._start = first
            return True
        row, self._threshold_now[:] = self._time_rows((self.step_index + ahead) * self.dt)
        self.leader_z[:] = row[:, :STATE_WIDTH]
        return False

    # ----------------------------------------------------------------- reset
    def reset(
        self,
        rngs: Sequence[np.random.Generator],
        env_mask: np.ndarray | None = None,
        initial_state: np.ndarray | None = None,
    ) -> None:
        """Start new episodes at t = 0 for the envs in ``env_mask`` (all by default).

        Args:
            rngs: one generator per env of the batch; only those of reset envs are drawn from.
            env_mask: (B,) bool.
            initial_state: (B, n, 10) [x, v] replacing the random draw of the reset envs
                (the generators are drawn from all the same, so the obstacle field does
                not depend on it).
        """
        mask = np.ones(self.num_envs, dtype=bool) if env_mask is None else np.asarray(env_mask)
        init = self.config.initial_state
        low, high = np.asarray(init.low), np.asarray(init.high)
        z = self.z.copy()
        for env in np.flatnonzero(mask).tolist():
            draw = self._draw_initial_state(rngs[env], low, high)
            if init.relative_to_leader:
                draw += self._leader_origin[:STATE_WIDTH]
            if initial_state is not None:
                draw = np.asarray(initial_state[env], dtype=float)
            z[env] = draw
        v_max = self.config.dynamics.v_max
        np.clip(z[..., RATES], -v_max, v_max, out=z[..., RATES])
        self.z = z
        self.obstacles.randomise_envs(rngs, self.trajectory, mask)
        if self.obstacles.config.random_field is not None:
            self._braking, self._push = self._braking_tables()
            self._set_model()
        if self._acoustic:  # (after every other draw: the ideal channel draws nothing)
            keys = np.zeros(self.num_envs, dtype=np.uint64)
            for env in np.flatnonzero(mask).tolist():
                keys[env] = rngs[env].integers(0, 2**64, dtype=np.uint64)
            self._channel_state.reset(self.z, mask, keys)
        if self._has_current:
            current = self.config.current
            mean, deviation = np.asarray(current.mean), np.asarray(current.deviation)
            self.current = self.current.copy()
            for env in np.flatnonzero(mask).tolist():
                if current.varies:  # (a key only for a varying current; after the channel's)
                    self._current_keys[env] = rngs[env].integers(0, 2**64, dtype=np.uint64)
                initial_current(mean, deviation, self._current_keys[env], self.current[env])
        self.step_index[mask] = 0
        self.lost_control = self.lost_control.copy()
        self.lost_control[mask] = False
        self.any_lost_control = bool(self.lost_control.any())
        self.buffer.reset(self.z, None if env_mask is None else mask)
        self.hat_z = np.where(mask[:, None, None], self.z, self.hat_z)
        self.trigger_counts[mask] = 0
        self.forced_counts[mask] = 0
        self.last_broadcast_step[mask] = 0
        self.min_inter_event_steps[mask] = NO_GAP
        self._has_broadcast[mask] = False
        self.applied_u[mask] = 0.0
        self.broadcast[mask] = False
        self.forced_broadcast[mask] = False
        self._sample_instant(mask)

    @property
    def off_window_braking(self) -> np.ndarray:
        """(B, m) the braking b the off-window rule (and the shield) assume per obstacle."""
        return self._braking

    @property
    def pair_braking(self) -> float:
        """The braking b assumed for an AUV pair."""
        return self._pair_braking

    def _braking_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """(braking, push) (B, m) of the off-window rule, from each obstacle's bounds."""
        if not self.obstacles.count:
            empty = np.zeros((self.num_envs, 0))
            return empty, empty
        return braking_table(
            self.config,
            self.obstacle_acceleration_bounds,
            self.obstacle_speed_bounds,
            self.obstacles.safety_distances,
            1.0,
        )

    def _draw_initial_state(
        self, rng: np.random.Generator, low: np.ndarray, high: np.ndarray
    ) -> np.ndarray:
        """Uniform initial states (n, 10); redrawn while two followers would start in contact.

        Raises:
            ConfigError: if PLACEMENT_ATTEMPTS (10,000) draws all put two followers closer than
                ``agent_collision_distance`` (the ranges are too narrow for it).
        """
        distance = self.config.agent_collision_distance
        for _ in range(PLACEMENT_ATTEMPTS):
            draw = rng.uniform(low, high, size=(self.n_agents, STATE_WIDTH))
            if distance <= 0 or self.n_agents < 2:
                return draw
            p = draw[:, TRANSLATION]
            gap = np.linalg.norm(p[:, None] - p[None], axis=-1)
            np.fill_diagonal(gap, np.inf)
            if gap.min() >= distance:
                return draw
        raise ConfigError(
            f"EnvConfig.agent_collision_distance = {distance} m: {PLACEMENT_ATTEMPTS} draws of "
            "the initial states all put two AUVs in contact; widen InitialStateConfig's "
            "position ranges"
        )

    # ------------------------------------------------------------------ step
    def step(self, u: np.ndarray, broadcast_request: np.ndarray | None = None) -> None:
        """Advance every env of the batch by one physics step.

        Args:
            u: (B, n, 5) commanded accelerations, already within +/- u_m.
            broadcast_request: (B, n) bool, used in ``learned`` mode only.
        """
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != self.applied_u.shape:  # before anything changes (the kernel cannot tell)
            raise ValueError(f"u has shape {u.shape}: expected {self.applied_u.shape} (B, n, 5)")
        requested = None
        if self._mode == LEARNED and broadcast_request is not None:
            # (False in an env frozen by a loss of control)
            requested = broadcast_request & self.window_active
            self._deliver(requested)
        applied: np.ndarray = np.empty(u.shape)
        z, z_next = self.z, np.empty_like(self.z)
        drift, actuators_on = self.drift, self.window_active
        write_slot, read_slot = self.buffer.advance()
        current = self.current.copy() if self._has_current else self.current
        water = np.empty_like(self._obstacle_positions) if self._has_current else self._still
        lost = self.lost_control.copy() if self._full else self.lost_control  # (never written)
        self.z = z_next
        self._sampled = True
        self._any_collision = _physics_step(
            u,
            z,
            drift,
            actuators_on,
            self.dt,
            self._v_max,
            applied,
            z_next,
            self.buffer.history,
            write_slot,
            read_slot,
            current,
            self._current_keys,
            self._current_model,
            water,
            self._vehicle,
            lost,
            *self._instant_arguments(self._every_env, 1),
        )
        self.current = current
        if self._has_current:
            self._water_velocities = water
        self.applied_u = applied
        if self._full:  # (it stays lost, and its env frozen, until the reset)
            self.lost_control = lost
            self.any_lost_control = bool(lost.any())
        if requested is not None:
            self.broadcast |= requested
            self.forced_broadcast &= ~requested  # a requested broadcast is optional

    def _deliver(self, fire: np.ndarray) -> None:
        """Sample and broadcast the current state of the followers in ``fire`` (B, n), in
        place (with the acoustic channel, a follower whose modem is busy is taken out)."""
        if not fire.any():
            return
        # new arrays, not writes into the old ones (see the class docstring)
        self.hat_z = self.hat_z.copy()
        self.trigger_counts = self.trigger_counts.copy()
        self.last_broadcast_step = self.last_broadcast_step.copy()
        self.min_inter_event_steps = self.min_inter_event_steps.copy()
        if self._acoustic:
            state = self._channel_state
            state.heard_z = state.heard_z.copy()
            state.heard_step = state.heard_step.copy()
            state.counts = state.counts.copy()
            optional = np.zeros_like(fire)  # (a requested broadcast is optional)
            send(self._every_env, fire, optional, self.step_index, self.z,
                 self._channel_parameters, *state.arrays())  # fmt: skip
        sample(
            fire,
            self.step_index,
            self.z,
            self.hat_z,
            self.trigger_counts,
            self.last_broadcast_step,
            self.min_inter_event_steps,
            self._has_broadcast,
        )

    def _sample_instant(self, mask: np.ndarray | None) -> None:
        """Leader, obstacles, windows, broadcasts and collisions at the current instant.

        With ``mask`` (a partial reset), only the masked envs take this instant's
        broadcasts and collisions: the others already sampled it.
        """
        self._sampled = True
        previous = self.drift
        self._any_collision = _instant(
            self.z,
            self.buffer.delayed(),
            *self._instant_arguments(
                self._every_env if mask is None else np.asarray(mask, dtype=np.bool_), 0
            ),
        )
        if self._full:  # the full model's drift is its last step's residual: 0 at a reset,
            # and what it was in the envs a partial reset leaves alone
            self.drift[:] = 0.0
            if mask is not None:
                kept = ~np.asarray(mask, dtype=bool)
                self.drift[kept] = previous[kept]

    def _instant_arguments(self, mask: np.ndarray, ahead: int) -> tuple:  # type: ignore[type-arg]
        """The arguments of :func:`_instant` after the state and the delayed state, for the
        instant ``ahead`` (0 or 1) steps after ``step_index`` (the step's kernel counts the
        step). Every array the instant changes is replaced by a new one (see the class
        docstring)."""
        B, n = self.num_envs, self.n_agents
        from_table = self._new_leader_rows(ahead)
        if self.obstacles.is_moving:
            state = self.obstacles.state((self.step_index + ahead) * self.dt)
            self._obstacle_positions = state.positions
            self._obstacle_velocities = state.velocities
            self._obstacle_accelerations = state.accelerations
        else:  # (a field drawn again may have stopped moving)
            self._obstacle_positions = self.obstacles.centres
            self._obstacle_velocities = self._obstacle_accelerations = self._still
        relative = self._obstacle_velocities  # (the step's kernel subtracts its own current)
        if self._has_current and ahead == 0:
            self._water_velocities = self._obstacle_velocities - self.current[:, None]
            relative = self._water_velocities
        self.drift = np.empty((B, n, DOF))
        self.obstacle_distances = np.empty((B, n, self.obstacles.count))
        self.nearest_obstacle_distance = np.empty((B, n))
        self.window_active = np.empty((B, n), dtype=np.bool_)
        self._errors = np.empty((3, B, n))
        self.collided = self.collided.copy()
        self.broadcast = self.broadcast.copy()
        self.forced_broadcast = self.forced_broadcast.copy()
        self._terms = self._terms.copy()
        self.hat_z = self.hat_z.copy()
        self.trigger_counts = self.trigger_counts.copy()
        self.forced_counts = self.forced_counts.copy()
        self.last_broadcast_step = self.last_broadcast_step.copy()
        self.min_inter_event_steps = self.min_inter_event_steps.copy()
        if self._acoustic:  # (the public ones; the messages in flight are private)
            channel = self._channel_state
            channel.heard_z = channel.heard_z.copy()
            channel.heard_step = channel.heard_step.copy()
            channel.counts = channel.counts.copy()
        return (
            mask,
            self.step_index,
            from_table,
            self.leader_z,
            self._threshold_now,
            self._obstacle_positions,
            relative,
            self.drift,
            self.obstacle_distances,
            self.nearest_obstacle_distance,
            self.window_active,
            self._errors,
            self.collided,
            self.broadcast,
            self.forced_broadcast,
            self._terms,
            self.hat_z,
            self.trigger_counts,
            self.forced_counts,
            self.last_broadcast_step,
            self.min_inter_event_steps,
            self._has_broadcast,
            *self._channel_state.arrays(),
            *self._model,
        )

    def _set_model(self) -> None:
        """The arguments of :func:`_instant` that stay fixed over an episode (:data:`MODEL`),
        set anew when a reset draws the obstacle field again."""
        config, comms, residual = self.config, self.config.comms, self.residual
        values = {
            "mode": self._mode,
            "residual_kind": residual.kind,
            "damping": residual.c,
            "drag": residual.d,
            "restoring": residual.k,
            "leader_table": self._leader_table,
            "threshold_table": self._threshold_table,
            "table_start": self._table_start,
            "offsets_z": self.offsets_z,
            "laplacian": self.laplacian,
            "pinning": self.pinning,
            "beta1": float(comms.beta1),
            "safety_distances": self.obstacles.safety_distances,
            "braking": self._braking,
            "push": self._push,
            "near_radius": float(comms.near_obstacle_radius),
            "braking_rule": bool(comms.near_obstacle_braking),
            "coast": float(comms.period - comms.window),
            "pair_braking": self._pair_braking,
            "pair_push": self._pair_push,
            "agent_distance": float(config.agent_collision_distance) if self.n_agents > 1 else 0.0,
            "steps_per_period": self.steps_per_period,
            "window_steps": self.window_steps,
            "periodic_interval": int(comms.periodic_interval),
            "force_window_start": bool(comms.force_window_start),
            "channel": self._channel_parameters,
        }
        self._model = tuple(values[name] for name in MODEL)

    @property
    def trigger_terms(self) -> TriggerTerms | None:
        """The parts of g_i (28) at the current instant (event mode), each (B, n); None in
        the other modes and before the first reset. Views of arrays a step replaces."""
        if self._mode != EVENT or not self._sampled:
            return None
        terms = self._terms
        return TriggerTerms(terms[0], terms[1], terms[2], terms[3])

    @property
    def any_collision(self) -> bool:
        """Whether a follower is in collision at the current instant: of any env after a
        step or a full reset; of the reset envs only after a partial reset."""
        return self._any_collision

    # ------------------------------------------------------------- lookahead
    def predict(self, u: np.ndarray, agents: np.ndarray) -> np.ndarray:
        """The states (P, 10) the next physics step gives the followers ``agents`` (P,) (flat
        indices b * n + i) under inputs ``u`` (P, 5), without taking the step: what
        :meth:`step` computes for them, bit for bit (the full vehicle's kernel from the same
        state, delayed state and actuator flags; positions carried by the current; a frozen
        env's followers keep their state). For the shield's lookahead
        (:mod:`auv_marl.lookahead`); the full model only (model (23)'s step is what the
        shield's rows already assume).

        Inputs that are not finite give states that are not (the lookahead counts such a
        prediction as a failed check).

        Raises:
            ValueError: model (23); ``agents`` not flat indices in [0, B n); ``u`` not
                (P, 5).
        """
        if not self._full:
            raise ValueError("Simulation.predict is for DynamicsConfig.model = 'full'")
        size = self.num_envs * self.n_agents
        agents = np.asarray(agents)
        if (
            agents.ndim != 1
            or agents.dtype.kind not in "iu"
            or (len(agents) and (agents.min() < 0 or agents.max() >= size))
        ):
            raise ValueError(
                f"Simulation.predict: agents = {agents!r} is invalid: expected a 1-D array of "
                f"flat indices b * n + i in [0, {size})"
            )
        agents = agents.astype(np.int64)
        P = len(agents)
        inputs = np.ascontiguousarray(u, dtype=float)
        if inputs.shape != (P, DOF):  # (the kernel cannot tell)
            raise ValueError(
                f"u has shape {inputs.shape}: expected ({P}, {DOF}), one input an agent"
            )
        flat = (size, STATE_WIDTH)
        z = self.z.reshape(flat)[agents][None]
        delayed = self.buffer.delayed().reshape(flat)[agents][None]
        on = self.window_active.reshape(-1)[agents][None]
        applied, out = np.empty((1, P, DOF)), np.empty((1, P, STATE_WIDTH))
        residual = np.empty((1, P, DOF))
        advance_full(z, delayed, inputs[None], on, self.dt, self._vehicle, np.array([False]),
                     applied, out, residual)  # fmt: skip
        if self._has_current:  # (as the step's kernel: c held over the step)
            out[0, :, POSITION] += self.current[agents // self.n_agents] * self.dt
        frozen = np.any(self.lost_control, axis=1)[agents // self.n_agents]
        out[0, frozen] = z[0, frozen]
        return out[0]

    def next_objects(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the next physics instant holds for the lookahead: the obstacles' positions
        and velocities over ground (B, m, 3) and the current (B, 3), as :meth:`step` will
        compute them, without taking the step."""
        if self.obstacles.is_moving:
            state = self.obstacles.state((self.step_index + 1) * self.dt)
            positions, velocities = state.positions, state.velocities
        else:
            positions, velocities = self.obstacles.centres, self._still
        current = self.current.copy()
        if self._has_current:
            step_current(self._current_model, self._current_keys, self.step_index, current)
        return positions, velocities, current

    # -------------------------------------------------------------- readouts
    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, attitude) errors to the formation slot, each (B, n).

        Position: ||p_i - delta_i - p_0|| (m); velocity: ||v_i - v_0|| (translational, m/s);
        attitude: ||[theta, psi]_i - delta_i - [theta, psi]_0|| (rad).
        """
        errors = self.tracking_error_array()
        return errors[0], errors[1], errors[2]

    def tracking_error_array(self) -> np.ndarray:
        """:meth:`tracking_errors` stacked, (3, B, n), computed at each instant."""
        return self._errors

    # ---------------------------------------------------------------- channel
    @property
    def acoustic(self) -> bool:
        """Whether the broadcasts travel through the acoustic channel."""
        return self._acoustic

    @property
    def heard_z(self) -> np.ndarray:
        """(B, n, n, 10) what each follower holds of each sender's latest broadcast, row
        [i, j]: of j, at i (row [i, i]: its own, ``hat_z[:, i]``). With the ideal channel
        every receiver holds ``hat_z`` (a read-only broadcast view)."""
        if self._acoustic:
            return self._channel_state.heard_z
        B, n = self.num_envs, self.n_agents
        return np.broadcast_to(self.hat_z[:, None], (B, n, n, STATE_WIDTH))

    @property
    def heard_step(self) -> np.ndarray:
        """(B, n, n) int: the physics step the message of ``heard_z`` was sent at."""
        if self._acoustic:
            return self._channel_state.heard_step
        B, n = self.num_envs, self.n_agents
        return np.broadcast_to(self.last_broadcast_step[:, None], (B, n, n))

    def message_ages(self) -> np.ndarray:
        """(B, n, n) seconds since the message each follower holds of each sender was
        sent, row [i, j]: of j, at i."""
        return (self.step_index[:, None, None] - self.heard_step) * self.dt

    def channel_summary(self) -> tuple[np.ndarray, np.ndarray]:
        """Per follower: :meth:`channel_counts` (B, n, 4) int and the age of the oldest message
        it holds of an in-neighbour (B, n), s (what the infos report; one compiled call)."""
        B, n = self.num_envs, self.n_agents
        counts = np.empty((B, n, len(CHANNEL_COUNTS)), dtype=np.int64)
        ages = np.empty((B, n))
        state = self._channel_state
        summarise(self._acoustic, self.step_index, self._in_neighbours, state.heard_step,
                  state.counts, self.last_broadcast_step, self.trigger_counts, self.dt,
                  counts, ages)  # fmt: skip
        return counts, ages

    def channel_counts(self) -> np.ndarray:
        """(B, n, 4) int, this episode's :data:`auv_marl.comms.CHANNEL_COUNTS` per follower:
        the messages from its in-neighbours delivered to it, lost and collided, and its own
        broadcasts blocked by a busy modem (messages still in flight are not counted yet).
        With the ideal channel every broadcast is delivered at once and nothing is lost."""
        if self._acoustic:
            return self._channel_state.counts
        counts = np.zeros((self.num_envs, self.n_agents, len(CHANNEL_COUNTS)), dtype=np.int64)
        counts[..., 0] = self.trigger_counts @ self._in_neighbours.T
        return counts

    def delayed_drift(self) -> np.ndarray:
        """(B, n, 5) f(x(t - tau), v(t - tau)) that the next step will apply; with the full
        vehicle model, the residual its last step realised (0 after a reset)."""
        return self.drift

    @property
    def obstacle_positions(self) -> np.ndarray:
        """(B, m, 3) obstacle centres now, m."""
        return self._obstacle_positions

    @property
    def obstacle_velocities(self) -> np.ndarray:
        """(B, m, 3) obstacle velocities now, m/s."""
        return self._obstacle_velocities

    @property
    def has_current(self) -> bool:
        """Whether the water moves (``EnvConfig.current`` is not still water)."""
        return self._has_current

    @property
    def obstacle_water_velocities(self) -> np.ndarray:
        """(B, m, 3) obstacle velocities relative to the water, w - c, m/s: how the AUVs,
        whose rates are velocities through the water, see the obstacles move (the
        shield, the off-window rule and the observations use them). ``obstacle_velocities``
        without a current."""
        return self._water_velocities if self._has_current else self._obstacle_velocities

    @property
    def obstacle_speed_bounds(self) -> np.ndarray:
        """(B, m) bounds of the obstacles' speeds relative to the water, m/s: their own plus
        the current's (:func:`auv_marl.currents.current_bounds`)."""
        return self.obstacles.speed_bounds + self._current_speed

    @property
    def obstacle_acceleration_bounds(self) -> np.ndarray:
        """(B, m) bounds of the obstacles' accelerations relative to the water, m/s^2: their
        own plus the current's."""
        return self.obstacles.acceleration_bounds + self._current_acceleration

    @property
    def obstacle_accelerations(self) -> np.ndarray:
        """(B, m, 3) obstacle accelerations now, m/s^2."""
        return self._obstacle_accelerations

    def snapshot(self, env: int = 0) -> Snapshot:
        """A read-only copy of env ``env``'s state."""
        return Snapshot(
            time=float(self.time[env]),
            positions=_frozen(self.x[env, :, TRANSLATION]),
            velocities=_frozen(self.v[env, :, TRANSLATION]),
            leader_position=_frozen(self.leader_x[env, TRANSLATION]),
            leader_velocity=_frozen(self.leader_v[env, TRANSLATION]),
            obstacle_positions=_frozen(self._obstacle_positions[env]),
            obstacle_velocities=_frozen(self._obstacle_velocities[env]),
            obstacle_accelerations=_frozen(self._obstacle_accelerations[env]),
            safety_distances=_frozen(self.obstacles.safety_distances[env]),
            states=_frozen(self.x[env]),
            rates=_frozen(self.v[env]),
            leader_state=_frozen(self.leader_x[env]),
            leader_rate=_frozen(self.leader_v[env]),
            broadcast_states=_frozen(self.hat_x[env]),
            broadcast_rates=_frozen(self.hat_v[env]),
            trigger_counts=_frozen(self.trigger_counts[env]),
            window_active=_frozen(self.window_active[env]),
            message_ages=_frozen(self.message_ages()[env]),
        )
