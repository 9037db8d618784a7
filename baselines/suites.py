"""Scenario suites: which scenarios, how long, which seeds, and what counts as success.

=====  ======  ===================================================================
suite  seeds   cases (scenario at episode length)
=====  ======  ===================================================================
quick  2       paper 30 s, random_field 30 s, moving_obstacles 30 s, dense_swarm 20 s
full   20      paper 120 s, random_field 60 s, moving_obstacles 60 s, dense_swarm 60 s
tasks  10      consensus_rl_v1 20 s, obstacles_rl_v1 30 s: the RL tasks, on the
               evaluation seeds 10000-10009 (no training episode starts from them)
=====  ======  ===================================================================

The seed of a cell is the episode's seed: it draws the initial states and, where
the scenario has one, the random obstacle field. Every policy meets the same
seeds, so the rows of a table are paired comparisons.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import auv_marl
from auv_marl.config import EnvConfig

__all__ = ["SUITES", "Case", "Suite", "UnknownSuiteError", "get", "names"]

CONSENSUS_TOLERANCE = 2.0
"""Success needs the team's consensus error at the end below this, m: the bound the
trigger (28) keeps the sampling error under after convergence (sqrt(beta_2 / n
e^(-sigma t)) = 2.0 m at t = 30 s, see docs/reproduction.md)."""


class UnknownSuiteError(KeyError):
    """No suite of that name."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class Case:
    """One scenario of a suite.

    Attributes:
        scenario: a registered scenario name (``auv-marl scenarios``).
        max_time: episode length, s (None: the scenario's own).
        tolerance: the consensus error at the end below which an episode without a
            collision is a success, m.
    """

    scenario: str
    max_time: float | None = None
    tolerance: float = CONSENSUS_TOLERANCE

    def __post_init__(self) -> None:
        auv_marl.scenarios.make(self.scenario)  # an unknown name fails here, eagerly
        if self.max_time is not None and not self.max_time > 0:
            raise ValueError(f"max_time = {self.max_time!r} is invalid: expected > 0 s")
        if not self.tolerance > 0:
            raise ValueError(f"tolerance = {self.tolerance!r} is invalid: expected > 0 m")

    def config(self) -> EnvConfig:
        """The scenario's config at this case's episode length."""
        config = auv_marl.scenarios.make(self.scenario)
        if self.max_time is None:
            return config
        return dataclasses.replace(config, max_time=self.max_time)


@dataclass(frozen=True)
class Suite:
    """Cases and seeds.

    Attributes:
        name: the suite's name.  cases: its scenarios.  seeds: the episode seeds of every cell.
    """

    name: str
    cases: tuple[Case, ...]
    seeds: tuple[int, ...]

    def __post_init__(self) -> None:
        if not self.cases:
            raise ValueError(f"suite {self.name!r} has no cases")
        if not self.seeds:
            raise ValueError(f"suite {self.name!r} has no seeds")
        scenarios = [case.scenario for case in self.cases]
        if len(set(scenarios)) != len(scenarios):
            raise ValueError(f"suite {self.name!r} lists a scenario twice: {scenarios}")

    def select(self, scenarios: list[str] | None = None, seeds: int | None = None) -> Suite:
        """This suite restricted to ``scenarios`` (any registered, at the suite's length
        where it has the case) and/or with seeds 0 .. ``seeds`` - 1."""
        cases = self.cases
        if scenarios is not None:
            known = {case.scenario: case for case in self.cases}
            cases = tuple(known.get(name) or Case(name) for name in scenarios)
        if seeds is not None and (
            isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1
        ):
            raise ValueError(f"seeds = {seeds!r} is invalid: expected an integer >= 1")
        chosen = tuple(range(seeds)) if seeds is not None else self.seeds
        return Suite(self.name, cases, chosen)


SUITES: dict[str, Suite] = {
    "quick": Suite(
        "quick",
        (
            Case("paper", max_time=30.0),
            Case("random_field", max_time=30.0),
            Case("moving_obstacles", max_time=30.0),
            Case("dense_swarm", max_time=20.0),
        ),
        seeds=(0, 1),
    ),
    "full": Suite(
        "full",
        (
            Case("paper"),
            Case("random_field"),
            Case("moving_obstacles"),
            Case("dense_swarm"),
        ),
        seeds=tuple(range(20)),
    ),
    "tasks": Suite(
        "tasks",
        (Case("consensus_rl_v1"), Case("obstacles_rl_v1")),
        seeds=tuple(range(10_000, 10_010)),
    ),
}


def names() -> list[str]:
    return list(SUITES)


def get(name: str) -> Suite:
    """The suite ``name``.

    Raises:
        UnknownSuiteError: the message lists the suites.
    """
    if name not in SUITES:
        raise UnknownSuiteError(f"unknown suite {name!r}: expected one of {names()}")
    return SUITES[name]
