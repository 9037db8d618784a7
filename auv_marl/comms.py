"""Intermittent communication windows and the event trigger (28).

Time is cut into periods [kT, (k+1)T); control and communication are active on
[kT, kT + omega) and off on [kT + omega, (k+1)T) (h(t) = 1, then 0). Near an
obstacle an agent's off-windows are suppressed (it stays active), as the
paper's obstacle-avoidance simulation does.

Broadcast, not request-response: at an event a follower samples its own state
and sends it once to all its out-neighbours. Since every receiver of a message
gets the same message at once, the broadcast buffer is one array of each
sender's latest broadcast, ``hat_x, hat_v`` (B, n, 5): follower i's own latest
sample is row i, and what it holds of an in-neighbour j is row j.

Event trigger (28), with measurement errors e_x = hat x_i - x_i(t),
e_v = hat v_i - v_i(t), and formation offsets delta (zero in the paper)::

    Theta_i = || sum_j a_ij (tx_i - tx_j) + c_i (tx_i - x_0(t)) ||^2
            + || sum_j a_ij (hat v_i - hat v_j) + c_i (hat v_i - v_0(t)) ||^2,
            tx = hat x - delta
    g_i = ||e_x||^2 + ||e_v||^2 - beta_1 Theta_i - (beta_2 / divisor) exp(-sigma t) - epsilon

with epsilon = ``CommsConfig.threshold_floor`` (0, the paper's trigger, by default).
Follower i broadcasts when g_i > 0 inside an active window, and at every window
start kT (``force_window_start``).

The channel (``ChannelConfig``; docs/communication.md). ``ideal``, the paper's: every
broadcast reaches every receiver at the instant it is sent, so one buffer of each
sender's latest sample serves all receivers. ``acoustic``: each receiver holds what it
last *heard* from each sender, ``heard_z`` (B, n, n, 10) (row [i, j]: receiver i's
latest message from j) and its send step ``heard_step``; a message sent at step k
from a sender at distance d (at step k) starts to arrive at k + d / (c h) and is
complete D / h later (D = message_bits / bit_rate), delivered at the first physics
instant at or after that, ceil(k + (d / c + D) / h) (at least k + 1). It is lost
beyond ``max_range`` and else with the range-dependent chance of
:func:`loss_chance`, drawn from a counter-based generator keyed per env
(:func:`channel_uniform`: the same key, step, sender and receiver give the same
draw, whatever the batch). With collisions, receptions that overlap at a receiver
are all lost, and so is one that overlaps the receiver's own transmission (half
duplex). A sender whose modem is busy (for D after it starts sending) or, with
TDMA (``access = "tdma"``), is not at the start of its slot cannot transmit: a
broadcast due then waits (counted as blocked) and goes at the first instant it may,
with the state of that instant. Per link, messages
arrive in the order they were sent (their delays change by at most 2 v_m / c of a
step per step); a message older than the one held is not taken.

Both channels share the trigger and the per-mode decisions (:func:`decide`) and the
sampling bookkeeping (:func:`sample`); the acoustic channel adds :func:`send` and
:func:`receive`. All the functions here work on stacked arrays; the simulation core
calls them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from auv_marl._jit import inline_njit, njit
from auv_marl.config import ChannelConfig
from auv_marl.dynamics import POSITION, STATE_WIDTH
from auv_marl.streams import uniform

__all__ = [
    "CHANNEL_COUNTS",
    "CHANNEL_PARAMETERS",
    "MODES",
    "ChannelState",
    "TriggerTerms",
    "channel_parameters",
    "channel_uniform",
    "consensus_disagreement",
    "decide",
    "loss_chance",
    "receive",
    "sample",
    "send",
    "summarise",
    "trigger_terms",
]

MODES = ("event", "periodic", "continuous", "learned")
EVENT, PERIODIC, CONTINUOUS, LEARNED = range(len(MODES))
IDEAL, ACOUSTIC = range(2)
CHANNEL_PARAMETERS = (
    "kind",
    "metres_per_step",
    "max_range",
    "loss_probability",
    "loss_range",
    "loss_width",
    "duration_steps",
    "collisions",
    "tdma",
    "slot_steps",
)
"""The entries of :func:`channel_parameters`' array, in order (kind 0 ideal, 1 acoustic;
c h, m per physics step; loss_range inf without range-dependent loss; the message
duration in physics steps; collisions and tdma 0 or 1; the TDMA slot in physics steps)."""
(
    KIND,
    METRES_PER_STEP,
    MAX_RANGE,
    LOSS,
    LOSS_RANGE,
    LOSS_WIDTH,
    DURATION,
    COLLISIONS,
    TDMA,
    SLOT_STEPS,
) = range(len(CHANNEL_PARAMETERS))
CHANNEL_COUNTS = ("delivered", "lost", "collided", "blocked")
"""The per-follower channel counters, (B, n, 4): messages from in-neighbours delivered to
it, lost (out of range or by the loss chance) and collided; and its own broadcasts
that had to wait for the modem (busy, or outside its TDMA slot)."""
DELIVERED, LOST, COLLIDED, BLOCKED = range(len(CHANNEL_COUNTS))
WAITING, WAITING_FORCED = 1.0, 2.0
"""``ChannelState.modem[..., 2]`` of a sender whose broadcast waits: an optional one, or a
forced window-start sample (which stays forced when it goes)."""
NONE, IN_FLIGHT, FADED, JAMMED, OUT_OF_RANGE = range(5)
"""A message's state at one receiver: no message, in flight, lost by the loss chance
(its sound still occupies the receiver), collided, beyond max_range."""
_ARRIVAL_TOLERANCE = 1e-9  # steps: an arrival at k + 1e-12 is at step k


@njit
def _disagreement(
    laplacian: np.ndarray,
    pinning: np.ndarray,
    tz: np.ndarray,
    leader_z: np.ndarray,
    out: np.ndarray,
) -> None:
    B, n, width = tz.shape
    for b in range(B):
        for i in range(n):
            for k in range(width):
                s = pinning[i] * (tz[b, i, k] - leader_z[b, k])
                for j in range(n):
                    if laplacian[i, j] != 0.0:
                        s += laplacian[i, j] * tz[b, j, k]
                out[b, i, k] = s


@njit
def _disagreement_heard(
    laplacian: np.ndarray,
    pinning: np.ndarray,
    tz: np.ndarray,
    heard_tz: np.ndarray,
    leader_z: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`_disagreement` with each follower's own broadcast tz (B, n, 10) and what it
    heard of the others, heard_tz (B, n, n, 10) (row [i, j]: of j, at i)."""
    B, n, width = tz.shape
    for b in range(B):
        for i in range(n):
            for k in range(width):
                s = pinning[i] * (tz[b, i, k] - leader_z[b, k]) + laplacian[i, i] * tz[b, i, k]
                for j in range(n):
                    if j != i and laplacian[i, j] != 0.0:
                        s += laplacian[i, j] * heard_tz[b, i, j, k]
                out[b, i, k] = s


def consensus_disagreement(
    laplacian: np.ndarray, pinning: np.ndarray, tz: np.ndarray, leader_z: np.ndarray
) -> np.ndarray:
    """The two sums of (27)/(28) for all followers at once, positions and velocities together.

    Args:
        laplacian: (n, n) L = D - A.
        pinning: (n,) c_i.
        tz: (B, n, 10) broadcasts [hat x - delta, hat v].
        leader_z: (B, 10) the leader's current [x_0, v_0].

    Returns:
        (B, n, 10): [sum_j a_ij (tx_i - tx_j) + c_i (tx_i - x_0), the same in v].
    """
    tz = np.ascontiguousarray(tz, dtype=float)
    out = np.empty_like(tz)
    _disagreement(
        np.asarray(laplacian, dtype=float),
        np.asarray(pinning, dtype=float),
        tz,
        np.ascontiguousarray(leader_z, dtype=float),
        out,
    )
    return out


class TriggerTerms(NamedTuple):
    """The parts of g_i (28), each (B, n): value = error_sq - beta_1 theta - threshold."""

    error_sq: np.ndarray
    theta: np.ndarray
    threshold: np.ndarray
    value: np.ndarray


@njit
def trigger_terms(
    beta1: float,
    threshold: np.ndarray,
    z: np.ndarray,
    hat_z: np.ndarray,
    offsets_z: np.ndarray,
    laplacian: np.ndarray,
    pinning: np.ndarray,
    leader_z: np.ndarray,
    heard: bool,
    heard_z: np.ndarray,
    out: np.ndarray,
) -> None:
    """Evaluate g_i of (28) for every follower, into out (4, B, n): TriggerTerms' fields.

    Args:
        beta1: beta_1.
        threshold: (B,) (beta_2 / divisor) exp(-sigma t) + epsilon.
        z: (B, n, 10) current states [x, v].
        hat_z: (B, n, 10) latest broadcasts (before this instant's events).
        offsets_z: (n, 10) [delta, 0].
        laplacian, pinning: (n, n) L and (n,) c_i.
        leader_z: (B, 10) the leader's current [x_0, v_0].
        heard: whether the neighbours' broadcasts are what each follower heard of them,
            ``heard_z`` (B, n, n, 10) (the acoustic channel), else ``hat_z`` (the ideal).
    """
    B, n, width = z.shape
    tz = hat_z - offsets_z
    disagreement = np.empty_like(tz)
    if heard:
        _disagreement_heard(laplacian, pinning, tz, heard_z - offsets_z, leader_z, disagreement)
    else:
        _disagreement(laplacian, pinning, tz, leader_z, disagreement)
    for b in range(B):
        for i in range(n):
            error_sq = 0.0
            theta = 0.0
            for k in range(width):
                e = hat_z[b, i, k] - z[b, i, k]
                error_sq += e * e
                theta += disagreement[b, i, k] * disagreement[b, i, k]
            out[0, b, i] = error_sq
            out[1, b, i] = theta
            out[2, b, i] = threshold[b]
            out[3, b, i] = error_sq - beta1 * theta - threshold[b]


def channel_parameters(channel: ChannelConfig, dt: float) -> np.ndarray:
    """The channel as the kernels read it, (len(CHANNEL_PARAMETERS),) float64."""
    values = {
        "kind": float(channel.kind == "acoustic"),
        "metres_per_step": channel.sound_speed * dt,
        "max_range": channel.max_range,
        "loss_probability": channel.loss_probability,
        "loss_range": math.inf if channel.loss_range is None else channel.loss_range,
        "loss_width": channel.loss_width,
        "duration_steps": channel.duration / dt,
        "collisions": float(channel.collisions and channel.duration > 0.0),
        "tdma": float(channel.access == "tdma"),
        "slot_steps": float(round(channel.tdma_slot / dt)),
    }
    return np.array([values[name] for name in CHANNEL_PARAMETERS])


class ChannelState:
    """What the acoustic channel holds for a batch (the ideal channel holds nothing: its
    arrays have no rows and are never read).

    Attributes:
        heard_z: (B, n, n, 10) receiver i's latest message from sender j (row [i, j];
            row [i, i]: its own latest broadcast).
        heard_step: (B, n, n) the physics step that message was sent at.
        flight_z: (B, n, K, 10) each sender's ring of messages (message m in slot m % K).
        flight_step: (B, n, K) their send steps.
        flight_times: (B, n, K, n, 2) per receiver, when each starts and ends arriving,
            physics steps (fractional).
        flight_status: (B, n, K, n) per receiver: none, in flight, faded, collided or
            out of range (the module's NONE ... OUT_OF_RANGE).
        flight_bounds: (B, n, 2) [first message still in flight, next message], counts.
        modem: (B, n, 3) each sender's latest transmission [start, end] (physics steps) and
            whether a broadcast of it waits for the modem: 0.0 none, WAITING (an optional
            one) or WAITING_FORCED (a forced window-start sample).
        counts: (B, n, 4) the counters of :data:`CHANNEL_COUNTS`, this episode.
        keys: (B,) uint64, each env's key for :func:`channel_uniform` (drawn at reset).
    """

    def __init__(self, num_envs: int, n: int, capacity: int) -> None:
        B, K = num_envs, capacity
        self.capacity = K
        self.heard_z = np.zeros((B, n, n, STATE_WIDTH))
        self.heard_step = np.zeros((B, n, n), dtype=np.int64)
        self.flight_z = np.zeros((B, n, K, STATE_WIDTH))
        self.flight_step = np.zeros((B, n, K), dtype=np.int64)
        self.flight_times = np.zeros((B, n, K, n, 2))
        self.flight_status = np.zeros((B, n, K, n), dtype=np.int8)
        self.flight_bounds = np.zeros((B, n, 2), dtype=np.int64)
        self.modem = np.zeros((B, n, 3))
        self.counts = np.zeros((B, n, len(CHANNEL_COUNTS)), dtype=np.int64)
        self.keys = np.zeros(B, dtype=np.uint64)

    @staticmethod
    def nbytes(num_envs: int, n: int, capacity: int) -> int:
        """Bytes the arrays of a batch take (for the simulation's memory check)."""
        per_message = n * (STATE_WIDTH * 8 + 8 + n * (2 * 8 + 1))  # z, step, times, status
        return num_envs * (capacity * per_message + n * n * (STATE_WIDTH * 8 + 8) + n * 72 + 8)

    def reset(self, z: np.ndarray, mask: np.ndarray, keys: np.ndarray) -> None:
        """Start the masked envs' episodes: every receiver has heard every sender's state z
        (B, n, 10) at step 0 (the team starts knowing each other's initial states); nothing
        in flight, every modem free, the counters zero, the envs' keys (B,) set."""
        self.heard_z[mask] = z[mask][:, None, :, :]
        self.heard_step[mask] = 0
        self.flight_status[mask] = NONE
        self.flight_bounds[mask] = 0
        self.modem[mask] = 0.0
        self.counts[mask] = 0
        self.keys[mask] = keys[mask]

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays in the order the kernels take them."""
        return (
            self.heard_z,
            self.heard_step,
            self.flight_z,
            self.flight_step,
            self.flight_times,
            self.flight_status,
            self.flight_bounds,
            self.modem,
            self.counts,
            self.keys,
        )


@njit
def channel_uniform(key: np.uint64, step: int, sender: int, receiver: int) -> float:
    """A uniform draw in [0, 1) for one message on one link: a counter-based hash of the
    env's key, the send step and the link (:func:`auv_marl.streams.uniform`), so the draw
    does not depend on the batch, the order of the calls or anything else the env drew."""
    return uniform(key, step, sender, receiver)


@njit
def loss_chance(distance: float, probability: float, loss_range: float, width: float) -> float:
    """The chance that a message within range is lost: 1 - (1 - p)(1 - s), where s =
    1 / (1 + exp(-(d - loss_range) / width)) is the logistic range-dependent part (0 with
    loss_range = inf)."""
    exponent = -(distance - loss_range) / width
    ranged = 0.0 if exponent > 700.0 else 1.0 / (1.0 + math.exp(exponent))
    return 1.0 - (1.0 - probability) * (1.0 - ranged)


@njit
def decide(
    b: int,
    step: int,
    mode: int,
    steps_per_period: int,
    window_steps: int,
    periodic_interval: int,
    force_window_start: bool,
    window_active: np.ndarray,
    trigger_value: np.ndarray,
    fire: np.ndarray,
    forced: np.ndarray,
) -> None:
    """Env b's broadcasts of this instant by mode, into fire (B, n) and forced (B, n) (the
    forced window-start samples among them, event and learned modes): event, g_i > 0
    (``trigger_value`` (B, n)) inside an active window or the forced sample at a window
    start; periodic, every active follower on a beat of ``periodic_interval`` steps;
    continuous, every active follower; learned, the forced samples only (the agents'
    requests are delivered by the simulation before its step)."""
    phase = step % steps_per_period
    starts = phase == 0 and force_window_start
    on_beat = mode == PERIODIC and phase % periodic_interval == 0
    for i in range(fire.shape[1]):
        active = window_active[b, i]
        at_start = starts and active
        if mode == EVENT:
            fire[b, i] = at_start or (active and trigger_value[b, i] > 0.0)
        elif mode == PERIODIC:
            fire[b, i] = active and on_beat
        elif mode == CONTINUOUS:
            fire[b, i] = active
        else:
            fire[b, i] = at_start
        forced[b, i] = at_start and mode in (EVENT, LEARNED)  # (a forced sample fires)


@njit
def sample(
    fire: np.ndarray,
    step_index: np.ndarray,
    z: np.ndarray,
    hat_z: np.ndarray,
    trigger_counts: np.ndarray,
    last_broadcast_step: np.ndarray,
    min_inter_event_steps: np.ndarray,
    has_broadcast: np.ndarray,
) -> None:
    """The senders' side of the broadcasts in ``fire`` (B, n), in place: each samples its
    current state into hat_z and counts the broadcast and its inter-event gap."""
    for b in range(fire.shape[0]):
        for i in range(fire.shape[1]):
            if not fire[b, i]:
                continue
            if has_broadcast[b, i]:
                gap = step_index[b] - last_broadcast_step[b, i]
                min_inter_event_steps[b, i] = min(min_inter_event_steps[b, i], gap)
            has_broadcast[b, i] = True
            hat_z[b, i] = z[b, i]
            trigger_counts[b, i] += 1
            last_broadcast_step[b, i] = step_index[b]


@inline_njit
def _overlap(start: float, end: float, other_start: float, other_end: float) -> bool:
    """Whether two intervals (physics steps) overlap by more than the tolerance: receptions
    that only touch, to within rounding, do not collide."""
    return start < other_end - _ARRIVAL_TOLERANCE and other_start < end - _ARRIVAL_TOLERANCE


@njit
def _jam_receptions(
    b: int,
    receiver: int,
    start: float,
    end: float,
    flight_times: np.ndarray,
    flight_status: np.ndarray,
    flight_bounds: np.ndarray,
    skip_sender: int,
    skip_message: int,
) -> bool:
    """Mark collided every reception at ``receiver`` of env b that overlaps [start, end]
    (but the message ``skip_message`` of ``skip_sender``); True if there was one."""
    K = flight_status.shape[2]
    jammed = False
    for s in range(flight_status.shape[1]):
        for m in range(flight_bounds[b, s, 0], flight_bounds[b, s, 1]):
            if s == skip_sender and m == skip_message:
                continue
            slot = m % K
            status = flight_status[b, s, slot, receiver]
            if IN_FLIGHT <= status <= JAMMED:  # (its sound reaches the receiver)
                times = flight_times[b, s, slot, receiver]
                if _overlap(start, end, times[0], times[1]):
                    jammed = True
                    if status == IN_FLIGHT:
                        flight_status[b, s, slot, receiver] = JAMMED
    return jammed


@njit
def send(
    mask: np.ndarray,
    fire: np.ndarray,
    forced: np.ndarray,
    step_index: np.ndarray,
    z: np.ndarray,
    params: np.ndarray,
    heard_z: np.ndarray,
    heard_step: np.ndarray,
    flight_z: np.ndarray,
    flight_step: np.ndarray,
    flight_times: np.ndarray,
    flight_status: np.ndarray,
    flight_bounds: np.ndarray,
    modem: np.ndarray,
    counts: np.ndarray,
    keys: np.ndarray,
) -> None:
    """The acoustic channel's side of the broadcasts in ``fire`` (B, n) of the envs in
    ``mask`` (B,), in place.

    A broadcast is due when it fires or waits. A sender that may not transmit now (its
    modem busy, its ring full, or with TDMA outside the start of its slot) is taken out of
    ``fire`` and its broadcast waits (counted as blocked once; a waiting forced
    window-start sample, ``forced`` (B, n), stays forced); a sender that may puts it in
    ``fire`` (and a forced one that waited in ``forced``) and its message in flight to
    every other follower, with its arrival times, its fate (out of range, faded by the
    loss chance, or in flight) and, with collisions, the collisions it makes with the
    receptions it overlaps and with the receivers' transmissions. A message out of range
    is counted lost at the next instant (it occupies no receiver and no slot for long)."""
    duration = params[DURATION]
    collisions = params[COLLISIONS] != 0.0
    tdma = params[TDMA] != 0.0
    slot_steps = int(params[SLOT_STEPS])
    K = flight_status.shape[2]
    n = fire.shape[1]
    for b in range(fire.shape[0]):
        if not mask[b]:
            continue
        step = step_index[b]
        for i in range(n):
            waiting = modem[b, i, 2]  # 0 none, 1 an optional broadcast, 2 a forced one
            if not (fire[b, i] or waiting != 0.0):
                continue
            is_forced = waiting == WAITING_FORCED or (fire[b, i] and forced[b, i])
            free = step >= modem[b, i, 1] - _ARRIVAL_TOLERANCE
            free = free and flight_bounds[b, i, 1] - flight_bounds[b, i, 0] < K
            if tdma:
                free = free and step % (n * slot_steps) == i * slot_steps
            if not free:
                if waiting == 0.0:
                    counts[b, i, BLOCKED] += 1
                modem[b, i, 2] = WAITING_FORCED if is_forced else WAITING
                fire[b, i] = False
                continue
            fire[b, i] = True  # (a broadcast that waited goes now)
            forced[b, i] = is_forced
            modem[b, i, 2] = 0.0
            message = flight_bounds[b, i, 1]
            slot = message % K
            flight_bounds[b, i, 1] = message + 1
            flight_z[b, i, slot] = z[b, i]
            flight_step[b, i, slot] = step
            heard_z[b, i, i] = z[b, i]  # (row [i, i]: the sender's own latest message)
            heard_step[b, i, i] = step
            if collisions:  # its own receptions overlapping its transmission (half duplex)
                _jam_receptions(b, i, step, step + duration, flight_times, flight_status,
                                flight_bounds, -1, -1)  # fmt: skip
            modem[b, i, 0] = step
            modem[b, i, 1] = step + duration
            for r in range(n):
                if r == i:
                    flight_status[b, i, slot, r] = NONE
                    continue
                distance = 0.0
                for k in range(POSITION.start, POSITION.stop):
                    gap = z[b, r, k] - z[b, i, k]
                    distance += gap * gap
                distance = math.sqrt(distance)
                start = step + distance / params[METRES_PER_STEP]
                end = start + duration
                flight_times[b, i, slot, r, 0] = start
                flight_times[b, i, slot, r, 1] = end
                if not distance <= params[MAX_RANGE]:  # (NaN too): lost at the next instant
                    flight_times[b, i, slot, r, 0] = flight_times[b, i, slot, r, 1] = step
                    flight_status[b, i, slot, r] = OUT_OF_RANGE
                    continue
                chance = loss_chance(distance, params[LOSS], params[LOSS_RANGE], params[LOSS_WIDTH])
                faded = channel_uniform(keys[b], step, i, r) < chance
                status = FADED if faded else IN_FLIGHT
                if collisions:
                    busy = _overlap(start, end, modem[b, r, 0], modem[b, r, 1])
                    others = _jam_receptions(b, r, start, end, flight_times, flight_status,
                                             flight_bounds, i, message)  # fmt: skip
                    if (busy or others) and status == IN_FLIGHT:
                        status = JAMMED
                flight_status[b, i, slot, r] = status


@njit
def receive(
    mask: np.ndarray,
    step_index: np.ndarray,
    laplacian: np.ndarray,
    heard_z: np.ndarray,
    heard_step: np.ndarray,
    flight_z: np.ndarray,
    flight_step: np.ndarray,
    flight_times: np.ndarray,
    flight_status: np.ndarray,
    flight_bounds: np.ndarray,
    counts: np.ndarray,
) -> None:
    """Deliver the messages due by now to the envs in ``mask`` (B,), in place: a message
    in flight that has wholly arrived replaces what its receiver holds of its sender
    (unless that is newer); each due message of an in-neighbour link (a_ij != 0) is
    counted at the receiver as delivered, lost (faded or out of range) or collided."""
    K = flight_status.shape[2]
    n = flight_status.shape[1]
    for b in range(mask.shape[0]):
        if not mask[b]:
            continue
        step = step_index[b]
        for s in range(n):
            head = flight_bounds[b, s, 0]
            for m in range(head, flight_bounds[b, s, 1]):
                slot = m % K
                pending = False
                for r in range(n):
                    status = flight_status[b, s, slot, r]
                    if status == NONE:
                        continue
                    due = max(  # at least one step in flight
                        math.ceil(flight_times[b, s, slot, r, 1] - _ARRIVAL_TOLERANCE),
                        flight_step[b, s, slot] + 1,
                    )
                    if due > step:
                        pending = True
                        continue
                    if status == IN_FLIGHT and flight_step[b, s, slot] >= heard_step[b, r, s]:
                        heard_z[b, r, s] = flight_z[b, s, slot]
                        heard_step[b, r, s] = flight_step[b, s, slot]
                    if laplacian[r, s] != 0.0:
                        if status == IN_FLIGHT:
                            counts[b, r, DELIVERED] += 1
                        elif status == JAMMED:
                            counts[b, r, COLLIDED] += 1
                        else:
                            counts[b, r, LOST] += 1
                    flight_status[b, s, slot, r] = NONE
                if not pending and m == head:
                    head += 1
            flight_bounds[b, s, 0] = head


@njit
def summarise(
    heard: bool,
    step_index: np.ndarray,
    in_neighbours: np.ndarray,
    heard_step: np.ndarray,
    counts: np.ndarray,
    last_broadcast_step: np.ndarray,
    trigger_counts: np.ndarray,
    dt: float,
    out: np.ndarray,
    ages: np.ndarray,
) -> None:
    """Per follower, into out (B, n, 4) int the four :data:`CHANNEL_COUNTS`, and into ages
    (B, n) the age of the oldest message it holds of an in-neighbour, s (0 without one).

    With ``heard`` (the acoustic channel) from the channel's ``heard_step`` (B, n, n) and
    ``counts`` (B, n, 4); else (the ideal channel: every broadcast delivered at once) from
    the senders' ``last_broadcast_step`` and ``trigger_counts`` (B, n).
    ``in_neighbours`` (n, n): 1 where follower i receives j's broadcasts.
    """
    B, n = out.shape[0], out.shape[1]
    for b in range(B):
        for i in range(n):
            oldest = 0
            delivered = 0
            for j in range(n):
                if in_neighbours[i, j] == 0:
                    continue
                sent = heard_step[b, i, j] if heard else last_broadcast_step[b, j]
                oldest = max(oldest, step_index[b] - sent)
                delivered += trigger_counts[b, j]
            if heard:
                for k in range(4):
                    out[b, i, k] = counts[b, i, k]
            else:
                out[b, i, 0] = delivered
                for k in range(1, 4):
                    out[b, i, k] = 0
            ages[b, i] = oldest * dt
