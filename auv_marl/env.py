"""The PettingZoo parallel environment: a thin face over a batch of one of the core."""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from auv_marl._jit import njit
from auv_marl.actions import REAL_KINDS, ActionError, real_array
from auv_marl.config import CBFConfig, EnvConfig
from auv_marl.dynamics import DOF, POSITION, STATE_WIDTH
from auv_marl.observations import (
    ObservationBuilder,
    ObservationLayout,
    build_state,
    state_size,
)
from auv_marl.rewards import BROADCAST, TERMS, RewardAccumulator
from auv_marl.shield import Shield
from auv_marl.simulation import Simulation, Snapshot

__all__ = ["ActionError", "MultiAUVEnv"]

RENDER_MODES = ("rgb_array", "human")
RESET_OPTIONS = ("initial_state",)


StepResult = tuple[
    dict[str, np.ndarray],
    dict[str, float],
    dict[str, bool],
    dict[str, bool],
    dict[str, dict[str, Any]],
]
"""(observations, rewards, terminations, truncations, infos) of a parallel step."""

ActionFilter = Callable[[Simulation, np.ndarray], np.ndarray]
"""Maps the commanded u (1, n, 5), already bounded, to the u applied over the next physics step."""


@njit
def _scale_actions(
    actions: np.ndarray, u_max: float, u: np.ndarray, request: np.ndarray, clipped: np.ndarray
) -> bool:
    """Clip actions (n, dim) to [-1, 1], flag the clipped rows (n,) in ``clipped``, write
    u = clipped [:5] * u_max (1, n, 5) and (dim 6) the broadcast request [5] > 0 (1, n);
    False (nothing written) if any entry is NaN or infinite."""
    for i in range(actions.shape[0]):
        for k in range(actions.shape[1]):
            if not math.isfinite(actions[i, k]):
                return False
    for i in range(actions.shape[0]):
        clipped[i] = False
        for k in range(actions.shape[1]):
            value = actions[i, k]
            if value > 1.0 or value < -1.0:
                clipped[i] = True
                value = 1.0 if value > 1.0 else -1.0
            if k < 5:
                u[0, i, k] = value * u_max
            else:
                request[0, i] = value > 0
    return True


class MultiAUVEnv(ParallelEnv):
    """n AUVs follow a virtual leader under intermittent, event-triggered communication.

    Leader-following consensus of the feedback-linearised 5-DOF AUV model with an
    inner state delay (Sun & Lin 2025, eq. (23)): dx_i/dt = v_i,
    dv_i/dt = f(x_i(t - tau), v_i(t - tau)) + h_i(t) u_i, with x_i = [x, y, z, theta, psi]
    (m, m, m, rad, rad). Control and communication are possible only inside the
    windows [kT, kT + omega) (h_i = 1; off-windows are suppressed near obstacles);
    followers broadcast their sampled state to their out-neighbours when the
    communication rule fires. Spherical obstacles, static or moving, may lie on the path.

    ## Agents
    ``auv_1 .. auv_n`` (the leader is node 0 and is not an agent).

    ## Action Space
    ``Box(-1, 1, (5,), float32)`` per agent: the commanded acceleration
    [u_x, u_y, u_z, u_theta, u_psi] divided by u_m (m/s^2, rad/s^2). Values outside
    [-1, 1] are clipped (``infos[agent]["action_clipped"]`` says so); NaN or infinite
    values, a wrong shape, an unknown or a missing agent raise :class:`ActionError`
    and leave the environment unchanged. In ``learned`` communication mode the
    space is ``(6,)`` and component 5 > 0 asks to broadcast now (possible only in an
    active window). In off-windows the actuators are off and the action has no
    effect (``infos[agent]["window_active"]`` is False). The action is held for
    ``decision_interval`` physics steps of h = ``dynamics.dt`` seconds.

    ## Observation Space
    ``Box(-inf, inf, (size,), float32)``, decentralised: own velocity and attitude,
    own measurement errors, own delayed drift, the leader's state relative to the
    own broadcast (pinned followers only), the in-neighbours' latest broadcasts
    relative to the own, the nearest obstacles within sensing range, the window
    phase and the time since the own last broadcast. The layout, with units and
    scales, is ``env.observation_layout`` (``describe()`` prints it;
    ``decode(obs)`` returns SI values by name); see :mod:`auv_marl.observations`.
    ``env.state()`` / ``env.state_space`` give the global state for centralised critics.

    ## Rewards
    Per agent, the sum of the terms ``infos[agent]["reward_<term>"]``, weighted by
    :class:`~auv_marl.config.RewardConfig` (see :mod:`auv_marl.rewards`):

    ================  ==============================================================
    tracking          -(position + velocity + attitude error), integrated over the step
    control_effort    -||u_applied / u_m||^2, integrated over the step
    broadcast         -1 per physics step with a broadcast (the forced window-start
                      samples too, unless ``RewardConfig.charge_forced_broadcasts``
                      is False)
    collision         -1 for a step with a collision of this agent
    safety_margin     -(1 - (d - D_s) / margin) while d < D_s + margin, integrated
    shield_correction -||u_shielded - u|| / u_m, integrated (0 without a shield)
    neighbour_        the mean tracking term of the followers receiving this one's
    tracking          broadcasts (weight 0 by default)
    ================  ==============================================================

    ## Episode End
    Termination (all agents) at the first collision: an AUV centre closer than D_s
    to an obstacle centre (or than ``agent_collision_distance`` to another AUV),
    when ``terminate_on_collision``; and, with the full vehicle model, when a vehicle
    loses control (its pitch at 85 deg, or a state that blew up). Truncation (all
    agents) at ``max_time``.

    ## Infos (per agent, at reset and every step: flat, numeric, the same keys)
    ``triggered`` (broadcast during this step), ``trigger_count`` (this episode),
    ``window_active``, ``position_error`` (m), ``velocity_error`` (m/s),
    ``attitude_error`` (rad) to the formation slot, ``min_obstacle_distance`` (m, to
    centres; inf without obstacles), ``collision``, ``lost_control``, ``action_clipped``,
    the channel's ``messages_delivered``, ``messages_lost``, ``messages_collided``,
    ``broadcasts_blocked`` and ``message_age`` (s), ``time`` (s),
    ``reward_<term>`` for each reward term (0.0 at reset); with the shield also
    ``shield_active``, ``shield_correction`` (m/s^2), ``shield_status`` (an integer
    code) and ``shield_unguarded`` (a step outside the guarantee). The table, and
    helpers that give back the reward terms as a dict and the status's name:
    :mod:`auv_marl.infos`.

    ## Arguments
    - ``config``: an :class:`~auv_marl.config.EnvConfig` (default: the paper's values).
    - ``render_mode``: None, ``"rgb_array"`` (a 3-D view as an (H, W, 3) uint8 image)
      or ``"human"`` (a matplotlib window).
    - ``shield``: filter every action with the CBF shield (:class:`~auv_marl.shield.Shield`,
      with ``config.cbf``) at every physics step; True, or a
      :class:`~auv_marl.config.CBFConfig` for other filter settings. Configurations
      under which no filter can guarantee D_s are refused (``ConfigError``).

    The environment pickles and deep-copies (a copy continues exactly as the original).

    ``reset(seed=None, options=None)``: ``options={"initial_state": array (n, 10)}``
    replaces the random initial states [x (5), v (5)] (SI units).

    ## Version History
    - v0: first release.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - PettingZoo reads a plain class dict
        "render_modes": list(RENDER_MODES),
        "name": "auv_marl_v0",
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        shield: bool | CBFConfig = False,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode = {render_mode!r} is invalid: expected None or one of {RENDER_MODES}"
            )
        self.config = config if config is not None else EnvConfig()
        if not isinstance(self.config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(self.config).__name__}")
        self.render_mode = render_mode
        self._sim = Simulation(self.config, num_envs=1)
        n = self.config.n_agents
        self.possible_agents = [f"auv_{i + 1}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.observation_layout = ObservationLayout(self.config, self._sim.graph.max_in_degree)
        self._observer = ObservationBuilder(self._sim, self.observation_layout)
        self._rewards = RewardAccumulator(self.config.reward, self._sim)
        self.action_dim = 6 if self.config.comms.mode == "learned" else 5
        self._u_max = float(self.config.dynamics.u_max)
        self._observation_spaces = {
            agent: spaces.Box(-np.inf, np.inf, (self.observation_layout.size,), np.float32)
            for agent in self.possible_agents
        }
        self._action_spaces = {
            agent: spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
            for agent in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, (state_size(self.config),), np.float32)
        self._rng: np.random.Generator | None = None
        self._action_filters: list[ActionFilter] = []
        if isinstance(shield, np.bool_):
            shield = bool(shield)
        if not isinstance(shield, (bool, CBFConfig)):
            raise TypeError(f"shield must be a bool or a CBFConfig, got {type(shield).__name__}")
        self._shield: Shield | None = None
        if shield is not False:
            cbf = shield if isinstance(shield, CBFConfig) else self.config.cbf
            self._shield = Shield(self.config, 1, cbf)
        self._lent_shield: Shield | None = None  # a CBFShield's stage, during its own calls
        self._renderer: Any = None
        self._trail: list[np.ndarray] = []

    # ----------------------------------------------------------------- spaces
    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ActionError(f"unknown agent {agent!r}: expected one of {self.possible_agents}")

    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._action_spaces[agent]

    # ------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        initial_state = None
        for key in options or {}:
            if key not in RESET_OPTIONS:
                warnings.warn(
                    f"reset option {key!r} is not used by {type(self).__name__}: "
                    f"known options are {RESET_OPTIONS}",
                    stacklevel=2,
                )
        if options and "initial_state" in options:
            initial_state = np.asarray(options["initial_state"], dtype=float)
            expected = (self.config.n_agents, STATE_WIDTH)
            if initial_state.shape != expected or not np.all(np.isfinite(initial_state)):
                raise ValueError(
                    f"options['initial_state'] has shape {initial_state.shape}: "
                    f"expected finite values of shape {expected} ([x (5), v (5)] per AUV)"
                )
        self._sim.reset(
            [self._rng], initial_state=None if initial_state is None else initial_state[None]
        )
        self.agents = self.possible_agents[:]
        shield = self.shield_stage
        if shield is not None:
            shield.reset_envs(sim=self._sim)
        self._trail = [self._sim.x[0, :, POSITION].copy()]
        if self._renderer is not None:
            self._renderer.new_episode()  # the view is fixed per episode
        observations = self._observations()
        infos = self._infos(self._sim.broadcast[0], None, np.zeros(self.config.n_agents, bool))
        return observations, infos

    # ------------------------------------------------------------------- step
    def _parse_actions(
        self, actions: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Validate and stack: (u (1, n, 5), broadcast request (1, n) or None, clipped (n,))."""
        if not isinstance(actions, dict):
            raise ActionError(
                f"actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        n, dim = self.config.n_agents, self.action_dim
        stacked = None
        if len(actions) == n:
            # Fast path (all agents alive, arrays of real numbers): one conversion; anything
            # else (lists, other dtypes, missing agents) goes to the checks
            try:
                values = [actions[a] for a in self.possible_agents]
            except KeyError:
                values = []
            shape = (dim,)
            if values and all(
                type(v) is np.ndarray and v.dtype.kind in REAL_KINDS and v.shape == shape
                for v in values
            ):
                stacked = np.array(values, dtype=float)
        clipped = np.empty(n, dtype=np.bool_)
        u, request = np.empty((1, n, DOF)), np.empty((1, n), dtype=np.bool_)
        u_max = self._u_max
        if stacked is None or not _scale_actions(stacked, u_max, u, request, clipped):
            stacked = self._checked_actions(actions)  # raises on what the fast path refused
            _scale_actions(stacked, u_max, u, request, clipped)
        return u, request if dim == 6 else None, clipped

    def _checked_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """Stack the actions agent by agent, raising ActionError on the first problem."""
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ActionError(f"unknown agents {unknown}: expected agents among {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ActionError(f"missing actions for agents {missing}: every live agent must act")
        dim = self.action_dim
        stacked = np.zeros((self.config.n_agents, dim))
        for agent, action in actions.items():
            value = real_array(action, f"action of {agent}")
            if value.shape != (dim,):
                raise ActionError(
                    f"action of {agent} has shape {value.shape}: expected ({dim},) in [-1, 1]"
                )
            if not np.isfinite(value).all():
                raise ActionError(
                    f"action of {agent} contains NaN or infinite values: {value.tolist()}; "
                    "expected finite values in [-1, 1]"
                )
            stacked[self._index[agent]] = value
        return stacked

    def step(self, actions: dict[str, Any]) -> StepResult:
        if not self.agents:
            raise RuntimeError(
                "step() called before reset() or after the episode ended: call reset()"
            )
        u, request, clipped = self._parse_actions(actions)
        cfg, sim, accumulator = self.config, self._sim, self._rewards
        shield = self.shield_stage
        if shield is not None:
            shield.start_step()
        accumulator.start()
        counts_before = sim.trigger_counts  # (a step replaces it, so this one stays)
        steps_left = cfg.steps_per_episode - sim.step_index.item(0)
        collision = False
        for substep in range(min(cfg.decision_interval, steps_left)):
            shielded = u if shield is None else shield(sim, u)
            applied = shielded
            for action_filter in self._action_filters:
                applied = action_filter(sim, applied)
            sim.step(applied, request if substep == 0 else None)
            if shield is None:
                accumulator.add_physics_step()
            else:
                accumulator.add_physics_step(None, u, shielded)
            steps_left -= 1
            if sim.any_collision:
                collision = True
                if cfg.terminate_on_collision:
                    break  # the episode ends at the collision instant
            if sim.any_lost_control:
                break  # a full-model vehicle lost control: the episode ends there
        terminated = (cfg.terminate_on_collision and collision) or sim.any_lost_control
        terms, reward = accumulator.weighted(np.array([terminated]))
        raw = accumulator.raw
        truncated = not terminated and steps_left <= 0
        observations = self._observations()
        # broadcasts during the decision: the raw term counts them, unless it leaves the
        # uncharged forced samples out
        if cfg.reward.charge_forced_broadcasts:
            triggered = raw[BROADCAST, 0] > 0
        else:
            triggered = sim.trigger_counts[0] > counts_before[0]
        infos = self._infos(triggered, terms[:, 0], clipped)
        agents = self.agents
        rewards = dict(zip(agents, reward[0].tolist(), strict=False))  # n each; strict costs
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode is not None:
            self._trail.append(sim.x[0, :, POSITION].copy())
            if self.render_mode == "human":
                self.render()
        return observations, rewards, terminations, truncations, infos

    def add_action_filter(self, action_filter: ActionFilter) -> None:
        """Run ``action_filter(simulation, u)`` before every physics step, after the shield
        (a probe sees the input that is applied, also inside a decision interval)."""
        self._action_filters.append(action_filter)

    def remove_action_filter(self, action_filter: ActionFilter) -> None:
        """Stop running ``action_filter`` (one added by :meth:`add_action_filter`).

        Raises:
            ValueError: a filter that was not added.
        """
        for k, added in enumerate(self._action_filters):
            if added is action_filter:
                del self._action_filters[k]
                return
        raise ValueError(f"action_filter = {action_filter!r} was not added to this env")

    # ------------------------------------------------------------------ shield
    @property
    def shield_stage(self) -> Shield | None:
        """The shield that filters this env's steps: its own (``shield=True``), or the
        stage a :class:`~auv_marl.wrappers.CBFShield` lends it for the wrapper's calls."""
        return self._shield if self._shield is not None else self._lent_shield

    @contextlib.contextmanager
    def lend_shield(self, shield: Shield) -> Iterator[None]:
        """Filter this env's steps with ``shield`` inside the ``with`` block only (how
        :class:`~auv_marl.wrappers.CBFShield` shields an env without changing it)."""
        if self._shield is not None:
            raise ValueError("this environment has its own shield (shield=True)")
        previous, self._lent_shield = self._lent_shield, shield
        try:
            yield
        finally:
            self._lent_shield = previous

    def episode_statistics(self) -> dict[str, Any]:
        """This episode's figures of the env's own shield (see :meth:`Shield.statistics`).

        Raises:
            RuntimeError: the env was built without ``shield=True``.
        """
        if self._shield is None:
            raise RuntimeError("episode_statistics() needs an env built with shield=True")
        return self._shield.statistics(0, self.possible_agents)

    # ------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a matplotlib figure; drawn anew on the next render()
        state["_lent_shield"] = None
        return state

    # ---------------------------------------------------------------- readouts
    def _observations(self) -> dict[str, np.ndarray]:
        shield = self.shield_stage
        obs = self._observer.build(None if shield is None else shield.last_correction)[0]
        return dict(zip(self.possible_agents, obs, strict=False))  # n each (strict is slower)

    def _infos(
        self,
        triggered: np.ndarray,
        terms: np.ndarray | None,
        clipped: np.ndarray,
    ) -> dict[str, dict[str, Any]]:
        """Per-agent infos; ``terms`` (len(TERMS), n) weighted reward terms (None at reset)."""
        sim = self._sim
        pos_err, vel_err, att_err = sim.tracking_error_array()[:, 0].tolist()
        min_distance = sim.nearest_obstacle_distance[0].tolist()
        time = sim.step_index.item(0) * sim.dt  # a Python int: numpy scalar arithmetic is slow
        fired, counts = triggered.tolist(), sim.trigger_counts[0].tolist()
        active, collision = sim.window_active[0].tolist(), sim.collided[0].tolist()
        lost_control = sim.lost_control[0].tolist()
        clip = clipped.tolist()
        counts_, ages = sim.channel_summary()
        delivered, lost, collided, blocked = counts_[0].T.tolist()
        age = ages[0].tolist()
        # a literal flat dict per agent, the reward terms in TERMS order: the fastest to
        # build (tests/test_env.py holds its keys to auv_marl.infos.BASE_KEYS)
        n = len(self.possible_agents)
        rows = terms.T.tolist() if terms is not None else [[0.0] * len(TERMS)] * n
        infos = {}
        for i, agent in enumerate(self.possible_agents):
            tracking, effort, broadcast, hit, margin, shielded, neighbours = rows[i]
            infos[agent] = {
                "triggered": fired[i],
                "trigger_count": counts[i],
                "window_active": active[i],
                "position_error": pos_err[i],
                "velocity_error": vel_err[i],
                "attitude_error": att_err[i],
                "min_obstacle_distance": min_distance[i],
                "collision": collision[i],
                "lost_control": lost_control[i],
                "action_clipped": clip[i],
                "messages_delivered": delivered[i],
                "messages_lost": lost[i],
                "messages_collided": collided[i],
                "broadcasts_blocked": blocked[i],
                "message_age": age[i],
                "time": time,
                "reward_tracking": tracking,
                "reward_control_effort": effort,
                "reward_broadcast": broadcast,
                "reward_collision": hit,
                "reward_safety_margin": margin,
                "reward_shield_correction": shielded,
                "reward_neighbour_tracking": neighbours,
            }
        if self._shield is not None:
            for info, extra in zip(infos.values(), self._shield.info(0), strict=False):
                info.update(extra)
        return infos

    @property
    def raw_reward_terms(self) -> np.ndarray:
        """The unweighted reward terms of the last step, (len(TERMS), n), in TERMS order
        (see :mod:`auv_marl.rewards`: e.g. ``control_effort`` is sum_k h ||u / u_m||^2)."""
        return self._rewards.raw[:, 0].copy()

    def state(self) -> np.ndarray:
        """The global state (see :func:`auv_marl.observations.build_state`), float32."""
        return build_state(self._sim, self.observation_layout)[0]

    def snapshot(self) -> Snapshot:
        """A privileged, read-only copy of the current state, for analysis (world frame, SI)."""
        return self._sim.snapshot(0)

    @property
    def simulation(self) -> Simulation:
        """The core (a batch of one), for analysis and the analytic policies' tests."""
        return self._sim

    # --------------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            warnings.warn(
                "render() called with render_mode=None: pass render_mode='rgb_array' or 'human'",
                stacklevel=2,
            )
            return None
        from auv_marl.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(
                self.config, self._sim.graph, human=self.render_mode == "human"
            )
        sweep = None
        field = self._sim.obstacles
        if self._renderer.needs_view and field.count and field.is_moving:
            # where the moving obstacles go this episode, for the episode's fixed view
            times = np.linspace(0.0, self.config.max_time, 61)
            sweep = np.stack([field.state(np.full(field.num_envs, t)).positions[0] for t in times])
        frame = self._renderer.draw(
            self._sim.snapshot(0), np.array(self._trail), self._sim.broadcast[0], sweep
        )
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
