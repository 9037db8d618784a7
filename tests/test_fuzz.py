"""Fuzzed configs and actions: every input either gives an env whose observations, infos,
state and rewards stay finite over a short shielded episode, or the project's own error
naming the field; no other exception escapes, and nothing takes more than a few seconds.

The examples are derandomized (the same every run); ``HYPOTHESIS_EXPLORE=1`` draws new
ones and ``HYP_EXAMPLES`` sets how many.
"""

from __future__ import annotations

import dataclasses
import os
import re
import warnings
from datetime import timedelta
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pettingzoo.utils import parallel_to_aec

from auv_marl import ActionError, MultiAUVEnv
from auv_marl import config as cfg
from auv_marl.topology import GraphError
from auv_marl.training.sb3_env import AUVVecEnv
from auv_marl.vector import VectorAUVEnv
from auv_marl.wrappers import CBFShield

EXAMPLES = int(os.environ.get("HYP_EXAMPLES", "1000"))
FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=not os.environ.get("HYPOTHESIS_EXPLORE"),
    # Each example builds an env and runs a short episode: a few tens of ms; a stall is
    # what the deadline catches (the kernels are compiled before, in a fixture).
    deadline=timedelta(seconds=10),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

STEPS = 8
"""Env steps of each fuzzed episode."""

OBSTACLE = cfg.ObstacleSpec(centre=(330.0, 8.0, 6.0), safety_distance=6.0)
"""An obstacle near the AUVs' start, so the shield has rows to work on."""


def _base(**changes: Any) -> cfg.EnvConfig:
    """The paper's setting, shortened, with one obstacle near the start."""
    fields = {"max_time": 0.2, "obstacles": cfg.ObstacleConfig(obstacles=(OBSTACLE,))}
    return cfg.EnvConfig(**{**fields, **changes})


# ---------------------------------------------------------------- value strategies
EXTREMES = [0, 1, -1, 0.5, 3, 1e-300, 1e-12, 1e-6, 1e-3, 1e3, 1e6, 1e7, 1e12, 1e300, 10**7]
EXTREMES += [2**70, float("nan"), float("inf"), -float("inf"), -1e300]
EXTREMES += [1e-9, 1e4, 1e9, 1000, 1001, 1024, 1025, 10_000, 10_001]  # at and past the limits

numbers = st.one_of(
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.floats(-1e4, 1e4).map(np.float32),
    st.integers(-100, 100).map(np.int64),
    st.floats(0.01, 100.0).map(np.float64),
)
not_numbers = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=3),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-10, 10), max_size=2),
    st.just(np.bool_(True)),
    st.floats(-10, 10).map(np.array),  # a 0-d array
    st.just(bytearray(b"abc")),
)


def _scalars(valid: Any | None = None) -> st.SearchStrategy[Any]:
    near = [st.just(valid)] if valid is not None else []
    if isinstance(valid, (int, float)) and not isinstance(valid, bool):
        near.append(st.sampled_from([valid * 2, valid / 2, -valid, valid * 1e6, valid * 1e-6]))
    # Valid and nearly valid values as often as the wild ones, so that many examples get
    # past the config and run an episode at extreme but accepted settings.
    return st.one_of(*near, *near, numbers, not_numbers)


def _vectors(valid: tuple[Any, ...]) -> st.SearchStrategy[Any]:
    length = len(valid)
    element = st.one_of(st.floats(-1e3, 1e3), st.sampled_from(EXTREMES), not_numbers)
    return st.one_of(
        st.just(valid),
        st.lists(element, min_size=length, max_size=length).map(tuple),
        st.lists(st.floats(-1e3, 1e3), min_size=max(0, length - 1), max_size=length + 1),
        st.just(np.asarray(valid, dtype=float)),
        st.just(tuple(np.float32(x) for x in valid)),
        numbers,
        not_numbers,
    )


def _flags(valid: bool) -> st.SearchStrategy[Any]:
    return st.one_of(st.booleans(), st.just(np.bool_(valid)), st.sampled_from([0, 1, "yes", None]))


CHOICES = {
    ("DynamicsConfig", "residual"): cfg.RESIDUALS,
    ("TrajectoryConfig", "kind"): cfg.TRAJECTORIES,
    ("TopologyConfig", "preset"): cfg.TOPOLOGIES,
    ("CommsConfig", "mode"): cfg.COMM_MODES,
    ("ChannelConfig", "kind"): cfg.CHANNELS,
    ("ChannelConfig", "access"): cfg.ACCESS_RULES,
    ("DynamicsConfig", "model"): cfg.MODELS,
    ("VehicleConfig", "linearisation"): cfg.LINEARISATIONS,
    ("ObstacleConfig", "slot_order"): cfg.SLOT_ORDERS,
    ("CBFConfig", "input_bound"): cfg.INPUT_BOUNDS,
    ("CBFConfig", "solver"): ("auto", "active_set", "osqp"),
}

CLASSES = cfg.CONFIG_CLASSES


GRAPHS = st.lists(st.sampled_from([0.0, 1.0]), min_size=25, max_size=25).map(
    lambda bits: tuple(
        tuple(0.0 if i == j else bits[5 * i + j] for j in range(5)) for i in range(5)
    )
)
"""5 x 5 adjacency matrices of 0 and 1 without self-loops (many without a spanning tree)."""
PINS = st.lists(st.sampled_from([0.0, 1.0]), min_size=5, max_size=5).map(tuple)


def _default(cls: type) -> Any:
    return OBSTACLE if cls is cfg.ObstacleSpec else cls()


def _value_strategy(cls: type, field: dataclasses.Field) -> st.SearchStrategy[Any]:
    valid = getattr(_default(cls), field.name)
    key = (cls.__name__, field.name)
    if key in CHOICES:
        return st.one_of(st.sampled_from(CHOICES[key]), st.text(max_size=4), numbers, not_numbers)
    if field.name in ("adjacency", "pinning"):
        return st.one_of(GRAPHS, PINS, numbers, not_numbers, st.none())
    if field.name == "formation_offsets":
        n = 5
        row = st.lists(
            st.sampled_from([0.0, 1.0, 0.5, 1e300, float("nan")]), min_size=n, max_size=n
        )
        rows = st.lists(row, min_size=n - 1, max_size=n + 1)
        return st.one_of(st.none(), rows, row, numbers, not_numbers)
    if isinstance(valid, bool):
        return _flags(valid)
    if isinstance(valid, tuple) and field.name != "obstacles":
        return _vectors(valid)
    if field.name == "obstacles" and cls is cfg.ObstacleConfig:
        return st.one_of(
            st.just(()),
            st.just([OBSTACLE]),
            st.just((OBSTACLE, cfg.ObstacleSpec(centre=(300.0, 0.0, 5.0)))),
            st.just((5,)),
            numbers,
            not_numbers,
        )
    if field.name == "random_field":
        return st.one_of(st.none(), st.just(cfg.RandomObstacleFieldConfig()), numbers, not_numbers)
    if dataclasses.is_dataclass(valid):
        return st.one_of(st.just(valid), st.just(cfg.CBFConfig()), numbers, not_numbers)
    return _scalars(valid)


FIELDS = [(cls, f) for cls in CLASSES for f in dataclasses.fields(cls)]


steps = st.sampled_from([1e-6, 1e-4, 1e-3, 0.01, 0.05, 0.1, 0.5, 1.0])
multiples = st.sampled_from([1, 2, 3, 7, 10, 100, 999, 1000, 1001, 10**4, 10**6, 10**9])


@st.composite
def timings(draw: st.DrawFn) -> dict[type, dict[str, Any]]:
    """dt, tau, omega, T and the episode drawn together as whole numbers of steps, so
    that the cross-field rules (tau < omega <= T, whole steps) hold often and the sizes
    derived from them (the delay line, the windows, the episode) reach their limits."""
    dt = draw(steps)
    delay, window, period, episode = (draw(multiples) for _ in range(4))
    window += delay  # omega > tau, mostly
    period += window
    return {
        cfg.DynamicsConfig: {"dt": dt, "delay": delay * dt},
        cfg.CommsConfig: {"window": window * dt, "period": period * dt},
        cfg.EnvConfig: {"max_time": min(episode, 30) * dt},
    }


@st.composite
def config_changes(draw: st.DrawFn) -> dict[type, dict[str, Any]]:
    """One to three field changes, each to a field of one of the config classes; or, as
    often, a coordinated timing (:func:`timings`) or a custom graph, with one more."""
    changes: dict[type, dict[str, Any]] = {}
    group = draw(st.sampled_from(["fields", "fields", "timing", "graph"]))
    if group == "timing":
        changes.update(draw(timings()))
    elif group == "graph":
        topology = {f.name: f for f in dataclasses.fields(cfg.TopologyConfig)}
        fuzzed = draw(st.sampled_from([None, None, None, "adjacency", "pinning"]))
        changes[cfg.TopologyConfig] = {
            "preset": "custom",
            "adjacency": draw(GRAPHS),
            "pinning": draw(PINS),
        }
        if fuzzed is not None:  # one of the two fuzzed, now and then
            value = draw(_value_strategy(cfg.TopologyConfig, topology[fuzzed]))
            changes[cfg.TopologyConfig][fuzzed] = value
    for _ in range(draw(st.integers(1 if group == "fields" else 0, 3 if group == "fields" else 1))):
        cls, field = draw(st.sampled_from(FIELDS))
        changes.setdefault(cls, {})[field.name] = draw(_value_strategy(cls, field))
    return changes


def _build(changes: dict[type, dict[str, Any]]) -> cfg.EnvConfig:
    """The base config with ``changes`` applied, every class built (and validated) in turn."""

    def made(cls: type, **extra: Any) -> Any:
        return cls(**{**extra, **changes.get(cls, {})})

    spec = made(cfg.ObstacleSpec, centre=OBSTACLE.centre, safety_distance=OBSTACLE.safety_distance)
    random_field = (
        made(cfg.RandomObstacleFieldConfig) if cfg.RandomObstacleFieldConfig in changes else None
    )
    obstacles = made(cfg.ObstacleConfig, obstacles=(spec,), random_field=random_field)
    # an acoustic channel with a bit rate when its fields are fuzzed, so that they all act
    fuzzed_channel = cfg.ChannelConfig in changes
    channel = made(cfg.ChannelConfig, kind="acoustic", bit_rate=5400.0) if fuzzed_channel else None
    comms = made(cfg.CommsConfig) if channel is None else made(cfg.CommsConfig, channel=channel)
    # the full model when the vehicle's fields are fuzzed
    fuzzed_vehicle = cfg.VehicleConfig in changes
    vehicle = made(cfg.VehicleConfig) if fuzzed_vehicle else None
    dynamics = (
        made(cfg.DynamicsConfig)
        if vehicle is None
        else made(cfg.DynamicsConfig, model="full", vehicle=vehicle)
    )
    built = {"obstacles": obstacles, "comms": comms, "dynamics": dynamics}
    subs = {
        name: built[name] if name in built else made(kind) for name, kind in cfg.SUB_CONFIGS.items()
    }
    return made(cfg.EnvConfig, **{"max_time": 0.2, **subs})


FIELD_NAMED = re.compile(r"\b(\w+Config|ObstacleSpec)\.(\w+)")
FIELD_NAMES = {cls.__name__: {f.name for f in dataclasses.fields(cls)} for cls in CLASSES}


def _names_a_field(message: str) -> bool:
    """Whether ``message`` names a real field of a config class, as ``Class.field``."""
    return any(name in FIELD_NAMES.get(owner, ()) for owner, name in FIELD_NAMED.findall(message))


def _finite(value: Any) -> bool:
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    array = np.asarray(value)
    return array.dtype.kind not in "fc" or bool(np.isfinite(array).all())


def _finite_infos(infos: dict[str, dict[str, Any]], config: cfg.EnvConfig) -> bool:
    """Finite infos, but for the one documented infinity: ``min_obstacle_distance`` is inf
    when there are no obstacles (auv_marl.infos)."""
    for info in infos.values():
        rest = dict(info)
        if config.obstacles.count == 0 and rest.pop("min_obstacle_distance") != np.inf:
            return False
        if not _finite(rest):
            return False
    return True


def _episode(env: MultiAUVEnv, seed: int = 0) -> None:
    config = env.config
    observations, infos = env.reset(seed=seed)
    assert _finite(observations) and _finite_infos(infos, config) and _finite(env.state())
    rng = np.random.default_rng(seed)
    for _ in range(STEPS):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        assert _finite(observations), observations
        assert _finite_infos(infos, config), infos
        assert _finite(env.state()) and _finite(rewards), rewards


@pytest.fixture(scope="module")
def compiled() -> None:
    """Compile the kernels of every face once, before the deadline applies."""
    _episode(MultiAUVEnv(_base(), shield=True))
    _episode(MultiAUVEnv(_base(comms=cfg.CommsConfig(mode="learned")), shield=True))


@FUZZ
@given(
    changes=config_changes(),
    shield=st.booleans(),
    seed=st.one_of(st.just(0), st.integers(0, 2**31 - 1)),
)
def test_a_fuzzed_config_gives_a_finite_env_or_names_the_field(compiled, changes, shield, seed):
    with warnings.catch_warnings():
        # The shield's warnings (an approach too fast to brake at the start) are its
        # report, not a failure; numpy's overflow warnings are turned into errors so
        # an inf on the way is caught even where it is clipped away afterwards.
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("error", RuntimeWarning)
        try:  # a config is refused where it, or the env, is built; never later
            env = MultiAUVEnv(_build(changes), shield=shield)
        except (cfg.ConfigError, GraphError) as error:
            assert _names_a_field(str(error)), f"{error} names no field"
            event(f"refused ({type(error).__name__})")
            return
        _episode(env, seed)
        event("ran a finite episode")


# ------------------------------------------------------------------------- actions
DTYPES = ["float16", "float32", "float64", "int8", "int64", "uint8", "bool", "complex128"]
DTYPES += ["U3", "S3", "object"] + ["float32", "float64"] * 4  # the usual ones more often

action_values = st.one_of(
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 0.0]),
)


@st.composite
def action_arrays(draw: st.DrawFn, shape: tuple[int, ...]) -> Any:
    """An action of ``shape``, or one of another shape, of a fuzzed dtype and values."""
    if draw(st.integers(0, 9)) == 0:
        shape = tuple(draw(st.lists(st.integers(0, 7), max_size=3)))
    values = np.array(
        draw(st.lists(action_values, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
    )
    values = values.reshape(shape)
    dtype = draw(st.sampled_from(DTYPES))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if dtype in ("U3", "S3", "object"):
            return values.astype(dtype)
        if dtype in ("bool", "complex128") or dtype.startswith("float"):
            return values.astype(dtype)
        return np.nan_to_num(values, posinf=0.0, neginf=0.0).astype(dtype)


def _check_step(step: Any, state: Any) -> None:
    """Run ``step``: either it is applied, and what it returns and ``state()`` after it are
    finite, or it raises ActionError and leaves ``state()`` as it was."""
    before = np.array(state(), copy=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)  # float32 casts of 1e300 on the SB3 face
        try:
            result = step()
        except ActionError:
            event("refused (ActionError)")
            np.testing.assert_array_equal(state(), before)  # nothing applied
            return
    event("applied")
    assert _finite(result)
    assert _finite(state())


CONFIG = _base(comms=cfg.CommsConfig(mode="learned"), max_time=5.0)


@FUZZ
@given(data=st.data())
def test_fuzzed_actions_are_applied_finitely_or_refused_on_every_face(compiled, data):
    face = data.draw(st.sampled_from(["parallel", "wrapper", "aec", "vector", "sb3"]))
    n, dim = CONFIG.n_agents, 6
    if face in ("parallel", "wrapper"):
        env = (
            MultiAUVEnv(CONFIG, shield=True)
            if face == "parallel"
            else CBFShield(MultiAUVEnv(CONFIG))
        )
        env.reset(seed=0)
        # one agent's action fuzzed, the others' ordinary, so many steps are applied
        actions: Any = {a: np.full(dim, 0.3, dtype=np.float32) for a in env.agents}
        actions[data.draw(st.sampled_from(env.agents))] = data.draw(action_arrays((dim,)))
        extra = data.draw(st.sampled_from([None, None, None, "missing", "unknown"]))
        if extra == "missing":
            actions.pop("auv_1")
        elif extra == "unknown":
            actions["auv_9"] = np.zeros(dim)
        _check_step(lambda: env.step(actions), env.unwrapped.state)
    elif face == "aec":
        env = parallel_to_aec(MultiAUVEnv(CONFIG, shield=True))
        env.reset(seed=0)
        fuzzed = data.draw(st.sampled_from(list(env.possible_agents)))
        action = data.draw(action_arrays((dim,)))

        def one_cycle() -> Any:  # every agent acts once; the physics steps after the last
            for agent in env.agent_iter(len(env.possible_agents)):
                env.step(action if agent == fuzzed else np.full(dim, 0.3, dtype=np.float32))
            return env.last()[0]

        _check_step(one_cycle, env.unwrapped.state)
    elif face == "vector":
        vector = VectorAUVEnv(CONFIG, 2, shield=True)
        vector.reset([0, 1])
        batch = data.draw(action_arrays((2, n, dim)))
        _check_step(lambda: vector.step(batch), lambda: vector.sim.z)
    else:
        vec = AUVVecEnv(CONFIG, copies=2, shield=True)
        vec.seed(0)
        vec.reset()
        batch = data.draw(action_arrays((2 * n, dim)))
        _check_step(lambda: vec.step(batch), lambda: vec.vector.sim.z)
