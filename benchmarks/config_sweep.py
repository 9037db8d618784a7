"""Every config field set, one at a time, to each of a fixed list of bad or extreme
values: how many give the config's own error, an env that runs finitely, or something
else (another exception, inf or NaN in the env's outputs, a stall).

    python benchmarks/config_sweep.py [--timeout 8] [--list]

Each value builds an ``EnvConfig`` (the paper's defaults, 1 s long, one obstacle near
the start) with that one field changed, then a shielded ``MultiAUVEnv``, and runs 10
env steps of random actions; numpy's RuntimeWarnings count as failures (an overflow on
the way). The outcomes:

- ``config error``: a ``ConfigError``/``GraphError`` when the config or the env is built,
  naming the changed field (``... naming another field``: a field of a cross-field rule,
  e.g. a ``dt`` that ``delay`` is no whole multiple of);
- ``ran finite``: the episode's observations, infos, state and rewards are finite (but
  for ``min_obstacle_distance = inf`` without obstacles, as documented);
- ``non-finite``, ``slow`` (longer than ``--timeout`` s), ``other: <exception>``: what
  the project's validation is there to prevent.

The same list of values is swept on every run: a fixed benchmark, not a fuzzer
(``tests/test_fuzz.py`` is the property test).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import signal
import time
import warnings
from typing import Any

import numpy as np

from auv_marl import MultiAUVEnv
from auv_marl import config as cfg
from auv_marl.topology import GraphError

SCALARS = ["abc", None, True, np.float32(10), np.int64(3), np.float64(2.5), float("nan")]
SCALARS += [float("inf"), -1, 0, 1e-300, 1e300, 1e7, 10**7, 2**70, [1.0], 1 + 2j, 0.5, 3]
SCALARS += [1e-9, 1e9]
VECTORS = [5.0, "abc", None, (1.0, 2.0), (float("nan"),) * 3, (1e300,) * 3, (1e7,) * 3]
VECTORS += [np.zeros(3), [0.0, 0.0, 0.0], ("a", "b", "c"), ((1.0,),) * 3, (np.float32(1),) * 3]
STATE_RANGES = [5.0, "abc", (0.0,) * 9, (1e300,) * 10, (float("nan"),) * 10, np.zeros(10)]
STATE_RANGES += [("a",) * 10]
PAIRS = [5.0, "abc", (1.0,), (1e300, 1e300), (0.0, 1e7), (float("nan"), 1.0)]
PAIRS += [np.array([1.0, 2.0]), ("a", "b")]
MATRICES = [5.0, "abc", ((0.0,) * 5,), ((1e300,) * 5,) * 5, ((float("nan"),) * 5,) * 5]
MATRICES += [np.zeros((5, 5)), (("a",) * 5,) * 5]
STRINGS = [5, None, "zzz", ["helix"], np.str_("box")]
FLAGS = ["abc", None, 1, 0, np.bool_(True), 1.0]
SUB_CONFIGS = ["abc", 5, None, "a CBFConfig"]
OBSTACLE = cfg.ObstacleSpec(centre=(330.0, 10.0, 10.0))
MAX_TIME = 1.0
STEPS = 10


def _values(cls: type, field: dataclasses.Field) -> list[Any]:
    kind = str(field.type)
    if kind in ("float", "int", "float | None"):
        return SCALARS
    if kind == "bool":
        return FLAGS
    if kind == "str":
        return STRINGS
    if kind.startswith("tuple[tuple"):
        return MATRICES
    if kind.startswith("tuple[float"):
        if cls is cfg.InitialStateConfig:
            return STATE_RANGES
        return PAIRS if cls is cfg.RandomObstacleFieldConfig else VECTORS
    if "ObstacleSpec" in kind:
        many = tuple(cfg.ObstacleSpec(centre=(330.0, 10.0 * k, 10.0)) for k in range(10_001))
        return [5, "abc", (5,), [cfg.ObstacleSpec(centre=(1.0, 2.0, 3.0))], many]
    return [cfg.CBFConfig() if v == "a CBFConfig" else v for v in SUB_CONFIGS]


SUB_FIELDS = {kind: name for name, kind in cfg.SUB_CONFIGS.items()}
"""EnvConfig's field of each sub-config class."""


def _config(cls: type, name: str, value: Any) -> cfg.EnvConfig:
    """The base config with ``cls``'s field ``name`` set to ``value``."""
    fixed = cfg.ObstacleConfig(obstacles=(OBSTACLE,))
    if cls is cfg.EnvConfig:
        return cfg.EnvConfig(**{"max_time": MAX_TIME, "obstacles": fixed, name: value})
    if cls is cfg.ObstacleSpec:
        spec = cfg.ObstacleSpec(**{"centre": OBSTACLE.centre, name: value})
        return cfg.EnvConfig(max_time=MAX_TIME, obstacles=cfg.ObstacleConfig(obstacles=(spec,)))
    if cls is cfg.RandomObstacleFieldConfig:
        field = cfg.RandomObstacleFieldConfig(**{name: value})
        return cfg.EnvConfig(max_time=MAX_TIME, obstacles=cfg.ObstacleConfig(random_field=field))
    if cls is cfg.ObstacleConfig:
        obstacles = cfg.ObstacleConfig(**{"obstacles": (OBSTACLE,), name: value})
        return cfg.EnvConfig(max_time=MAX_TIME, obstacles=obstacles)
    if cls is cfg.VehicleConfig:  # the full model, so every field acts
        dynamics = cfg.DynamicsConfig(model="full", vehicle=cfg.VehicleConfig(**{name: value}))
        return cfg.EnvConfig(max_time=MAX_TIME, obstacles=fixed, dynamics=dynamics)
    if cls is cfg.ChannelConfig:  # an acoustic channel with a bit rate, so every field acts
        channel = cfg.ChannelConfig(**{"kind": "acoustic", "bit_rate": 5400.0, name: value})
        comms = cfg.CommsConfig(channel=channel)
        return cfg.EnvConfig(max_time=MAX_TIME, obstacles=fixed, comms=comms)
    return cfg.EnvConfig(
        max_time=MAX_TIME, obstacles=fixed, **{SUB_FIELDS[cls]: cls(**{name: value})}
    )


def _finite(value: Any) -> bool:
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    if isinstance(value, (bool, str, type(None))):
        return True
    array = np.asarray(value)
    return array.dtype.kind not in "fc" or bool(np.isfinite(array).all())


def _finite_infos(infos: dict[str, dict[str, Any]], obstacles: int) -> bool:
    rest = [
        {k: v for k, v in info.items() if not (obstacles == 0 and k == "min_obstacle_distance")}
        for info in infos.values()
    ]
    return _finite(rest)


def _episode(config: cfg.EnvConfig) -> bool:
    env = MultiAUVEnv(config, shield=True)
    observations, infos = env.reset(seed=0)
    count = config.obstacles.count
    finite = _finite(observations) and _finite_infos(infos, count) and _finite(env.state())
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        finite = finite and _finite(observations) and _finite_infos(infos, count)
        finite = finite and _finite(env.state()) and _finite(rewards)
    return finite


class _SlowError(Exception):
    pass


def _alarm(signum: int, frame: object) -> None:
    raise _SlowError


def _outcome(cls: type, field: dataclasses.Field, value: Any, timeout: int) -> str:
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(timeout)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the shield's reports
            warnings.simplefilter("error", RuntimeWarning)
            try:
                config = _config(cls, field.name, value)
                MultiAUVEnv(config, shield=True)
            except (cfg.ConfigError, GraphError) as error:
                named = f"{cls.__name__}.{field.name}" in str(error)
                if not named and cls is cfg.EnvConfig:  # its sub-config's own field
                    named = f".{field.name}" in str(error)
                return "config error" if named else "config error naming another field"
            return "ran finite" if _episode(config) else "non-finite"
    except _SlowError:
        return "slow"
    except Exception as error:  # what the sweep is there to find
        return f"other: {type(error).__name__}"
    finally:
        signal.alarm(0)


CLASSES = cfg.CONFIG_CLASSES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timeout", type=int, default=8, help="seconds before 'slow'")
    parser.add_argument("--list", action="store_true", help="print every value not refused")
    args = parser.parse_args()
    _episode(cfg.EnvConfig(max_time=MAX_TIME))  # compiled before the clock runs
    counts: collections.Counter[str] = collections.Counter()
    start = time.perf_counter()
    for cls in CLASSES:
        for field in dataclasses.fields(cls):
            for value in _values(cls, field):
                outcome = _outcome(cls, field, value, args.timeout)
                counts[outcome] += 1
                bad = outcome not in ("config error", "ran finite")
                if args.list and (bad or outcome == "ran finite"):
                    print(f"{outcome:35s} {cls.__name__}.{field.name} = {value!r:.60}")
    total = sum(counts.values())
    print(f"\n{total} values in {time.perf_counter() - start:.0f} s")
    print("| outcome | values |\n|---|---|")
    for outcome, count in counts.most_common():
        print(f"| {outcome} | {count} |")


if __name__ == "__main__":
    main()
