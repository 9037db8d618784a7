"""Every registered scenario's trajectory under three policies matches the recorded one
(tests/golden.py, tests/data/golden.npz): the net under issue 15's refactors, which must
change no trajectory. To 1e-9 m here, as machines differ in the last bits of numpy's
sin and cos; ``python tests/golden.py --check`` compares every bit."""

import numpy as np
import pytest

import auv_marl
from tests.golden import GOLDEN, POLICIES, SCENARIOS, run

STORED = np.load(GOLDEN)


def test_every_built_in_scenario_and_policy_is_recorded():
    built_in = [name for name in auv_marl.scenarios.names() if not name.startswith("test_")]
    assert sorted(built_in) == sorted(SCENARIOS)  # a new scenario is added to the record
    expected = {f"{s}/{p}/{kind}" for s in SCENARIOS for p in POLICIES
                for kind in ("states", "counts")}  # fmt: skip
    assert set(STORED.files) == expected


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("policy", POLICIES)
def test_the_trajectory_is_the_recorded_one(scenario, policy):
    states, counts = run(scenario, policy)
    np.testing.assert_allclose(states, STORED[f"{scenario}/{policy}/states"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(counts, STORED[f"{scenario}/{policy}/counts"])
