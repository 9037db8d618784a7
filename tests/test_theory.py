"""Theorem 1's conditions (auv_marl.theory) on cases computed by hand."""

import dataclasses
import math

import numpy as np
import pytest

import auv_marl
from auv_marl.config import CommsConfig, DynamicsConfig, EnvConfig, TopologyConfig
from auv_marl.theory import PAPER_GAIN, check_stability, evaluate

BETA1 = 1e-6


def test_single_pinned_follower_by_hand():
    """n = 1, Kg = [1], K = 2 I: S = 4 I, P = [[4, 1], [1, 1]] (x) I, f = 0."""
    nu = (1.0, 1e-3, 1e-3)
    report = evaluate(np.array([[1.0]]), (2.0,) * 5, BETA1, 400.0, (0.0, 0.0), 0.03, 0.8, 1.0, nu)
    q = report.quantities
    theta_1 = (1.0 + 1.0 / nu[0]) / (1.0 / BETA1 - nu[0] - 1.0)
    rho = 2.0 * (theta_1 + nu[1]) * 2.0 + 1.0 + nu[2]
    lambda_min_P, lambda_max_P = (5 - math.sqrt(13)) / 2, (5 + math.sqrt(13)) / 2
    a_1 = (4.0 - 2.0 * rho) / lambda_max_P
    a_3 = 2.0 * (nu[2] + 0.5 + 0.5 * math.sqrt(17.0)) / lambda_min_P
    assert q["theta_1"] == pytest.approx(theta_1, rel=1e-12)
    assert q["rho"] == pytest.approx(rho, rel=1e-12)
    assert q["lambda_min_P"] == pytest.approx(lambda_min_P, rel=1e-9)
    assert q["lambda_max_P"] == pytest.approx(lambda_max_P, rel=1e-9)
    assert q["a_1"] == pytest.approx(a_1, rel=1e-9)
    assert q["a_2"] == 0.0
    assert q["a_3"] == pytest.approx(a_3, rel=1e-9)
    assert q["r"] == pytest.approx(a_1, rel=1e-9)  # r + 0 * exp(r tau) <= a_1
    assert q["gamma"] == pytest.approx(a_3, rel=1e-12)
    assert q["Delta"] == pytest.approx(a_1 * 0.77 - a_3 * 0.2, rel=1e-9)
    assert report.condition_1 and not report.condition_2  # off-windows of 0.2 s are too long
    assert not report.verdict


def test_delayed_growth_rate_solves_its_inequality():
    report = evaluate(
        np.array([[1.0]]), (2.0,) * 5, BETA1, 400.0, (0.0, 0.1), 0.03, 1.0, 1.0, (1.0, 1e-3, 0.5)
    )
    q = report.quantities
    assert q["a_2"] == pytest.approx(2 * 0.01 / (0.5 * q["lambda_min_P"]))
    assert q["r"] + q["a_2"] * math.exp(q["r"] * 0.03) == pytest.approx(q["a_1"], rel=1e-9)
    assert report.verdict  # no off-window: Delta = r (omega - tau) > 0


def _single(window: float) -> EnvConfig:
    return EnvConfig(
        n_agents=1,
        topology=TopologyConfig(preset="all_pinned"),
        comms=CommsConfig(period=1.0, window=window),
        dynamics=DynamicsConfig(residual="zero"),
    )


def test_check_stability_searches_the_free_constants():
    always_on = check_stability(_single(1.0), gain=(2.0,) * 5)
    assert always_on.verdict and always_on.quantities["Delta"] > 0
    # the paper's gain has K = 1 on the attitudes: lambda_min(S) = 2 < 2 rho for any nu
    paper_gain = check_stability(_single(1.0))
    assert paper_gain.quantities["lambda_min_S"] == pytest.approx(2.0)
    assert not paper_gain.condition_1
    assert "fails" in paper_gain.describe()


def test_paper_scenario_is_reported_not_guaranteed():
    report = check_stability(auv_marl.scenarios.make("paper"))
    assert not report.verdict  # conservative: the simulation converges (test_policies)
    assert report.quantities["lambda_min_S"] < 2 * report.quantities["rho"]


def test_bad_constants_are_errors():
    with pytest.raises(ValueError, match="nu"):
        evaluate(np.eye(1), (2.0,) * 5, BETA1, 400.0, (0.0, 0.0), 0.03, 0.8, 1.0, (0.0, 1.0, 1.0))


def test_topologies_change_the_symmetric_part():
    base = auv_marl.scenarios.make("paper")
    values = {
        preset: check_stability(
            dataclasses.replace(base, topology=TopologyConfig(preset=preset))
        ).quantities["lambda_min_S"]
        for preset in ("all_pinned", "chain", "mixed_tree")
    }
    assert values["all_pinned"] == pytest.approx(2.0)  # Kg = I: the gain's smallest 1, times 2
    assert values["chain"] < values["mixed_tree"] < values["all_pinned"]


def test_a_failing_condition_is_explained_in_words_with_what_would_change_it():
    paper = check_stability(auv_marl.scenarios.make("paper"))
    text = paper.describe()
    assert "nan" not in text and "inf" not in text  # undefined quantities read "n/a"
    reasons = paper.reasons()
    assert any("not a Lyapunov function" in r and "exceeds 1" in r for r in reasons)
    (scaled,) = [r for r in reasons if r.startswith("condition (1) fails")]
    factor = float(scaled.split("scaled by ", 1)[1].split()[0])
    # the printed scale itself satisfies (1) (it is rounded up), and 0.5 % less does not
    base = np.asarray(PAPER_GAIN)
    paper_config = auv_marl.scenarios.make("paper")
    assert check_stability(paper_config, tuple(base * factor)).condition_1
    assert not check_stability(paper_config, tuple(base * factor * 0.995)).condition_1
    strong = check_stability(paper_config, tuple(base * 40))
    assert strong.condition_1 and not strong.condition_2
    (window,) = strong.reasons()
    assert "decay inside a window" in window and "effectively continuous" in window
    assert check_stability(_single(1.0), gain=(2.0,) * 5).reasons() == []
