"""benchmarks/duel_noise_pilot.py: the action-noise control variate is unbiased and lowers
the variance of a stochastic controller's returns."""

from __future__ import annotations

import re

import numpy as np
import pytest

import scarce
from scarce.planning import history_action_values
from tests.helpers import benchmark_script


def test_the_correction_has_mean_zero_and_removes_the_action_noise() -> None:
    pilot = benchmark_script("duel_noise_pilot")
    model = scarce.get_model("tiger")
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    theta = policy.uniform_params()  # the most action noise
    exp = scarce.rollouts(model, policy, theta, 4000, np.random.default_rng(3))
    plain, fixed = np.asarray(exp.returns), pilot.corrected_returns(model, policy, theta, exp)
    value = scarce.exact_value(model, policy.probabilities(theta))
    # unbiased: both means within four standard errors of the exact value
    for x in (plain, fixed):
        assert abs(x.mean() - value) < 4 * x.std() / np.sqrt(len(x))
    assert fixed.var() < 0.9 * plain.var()
    # at the uniform controller pi(a | h) = 1/A whatever the memory: the correction is the
    # discounted sum of each step's mean action value less the taken one's
    q = history_action_values(
        model, policy.probabilities(theta), exp.observations, exp.actions, exp.lengths
    )
    t = q.shape[1]
    live = np.arange(t)[None, :] < exp.lengths[:, None]
    taken = np.take_along_axis(q, exp.actions[:, :, None], axis=2)[:, :, 0]
    step = np.where(live, q.mean(axis=2) - taken, 0.0) * model.discount ** np.arange(t)
    np.testing.assert_allclose(fixed - plain, step.sum(axis=1), atol=1e-9)


def test_the_pilot_prints_one_line_per_controller(capsys: pytest.CaptureFixture[str]) -> None:
    pilot = benchmark_script("duel_noise_pilot")
    pilot.main(["--problems", "tiger", "--trials", "50", "--optimum-restarts", "2"])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "tiger optimum",
        "tiger optimum clipped to ±3",
        "tiger 0.3 × optimum",
        "tiger random",
    ]
    for line in lines:
        share = float(re.search(r"variance share (\S+)", line).group(1))  # type: ignore[union-attr]
        assert 0.0 <= share <= 1.5
    with pytest.raises(SystemExit):
        pilot.main(["--trials", "1"])
