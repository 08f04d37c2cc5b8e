"""Ask/tell: the same numbers as learn, asks ahead, tells out of order, clear misuse errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, Learner
from scarce.learning import trial_rng


@pytest.mark.parametrize(
    "options",
    [
        {"algorithm": "proxy"},
        {"algorithm": "proxy", "explore": "uniform", "p_star": 0.5, "gate": 0.0},
        {"algorithm": "proxy", "estimator": "pdwis", "lcb": 1.0},
        {"algorithm": "reinforce", "lr": 0.2},
        {"algorithm": "proxy-gradient", "estimator": "pdwis-floor", "lr": 0.1},
        {},
    ],
    ids=["coordinate", "paper", "pdwis-lcb", "reinforce", "proxy-gradient", "defaults"],
)
def test_ask_tell_gives_learns_numbers_bit_for_bit(
    short_env: gym.Env[Any, Any], options: dict[str, Any]
) -> None:
    policy = FiniteStateController(5, 2, 2)
    result = scarce.learn(short_env, policy, 15, seed=4, **options)
    rng = np.random.default_rng(4)  # the learner and the 'system' share it, as learn does
    learner = Learner(policy, seed=rng, **options)
    for record in result.records:
        s = learner.ask()
        assert np.array_equal(s.theta, record.theta) and s.exploit == record.exploit
        est = learner.tell(s.id, scarce.sample(short_env, policy, s.theta, rng))
        assert np.array_equal(learner.theta_star, record.theta_star)
        assert est.value == record.estimate and est.ess == record.ess
    best = learner.best()
    assert np.array_equal(best.theta, result.theta) and best.n_trials == result.n_trials


def test_ask_tell_with_trial_seed_gives_learns_numbers(short_env: gym.Env[Any, Any]) -> None:
    # with trial_seed the learner's generator serves the learner alone; trial i its own
    policy = FiniteStateController(5, 2, 2)
    result = scarce.learn(short_env, policy, 12, seed=4, trial_seed=9)
    learner = Learner(policy, seed=4, trial_seed=9)
    for i, record in enumerate(result.records, 1):
        s = learner.ask()
        assert np.array_equal(s.theta, record.theta)
        learner.tell(s.id, scarce.sample(short_env, policy, s.theta, trial_rng(9, i)))
        assert np.array_equal(learner.theta_star, record.theta_star)


def test_suggestions_asked_ahead_and_told_out_of_order(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    learner = Learner(policy, seed=0, explore="uniform", p_star=0.3)
    rng = np.random.default_rng(1)
    first, second, third = (learner.ask() for _ in range(3))
    assert [first.id, second.id, third.id] == [1, 2, 3] and learner.pending == (1, 2, 3)
    learner.tell(third.id, scarce.sample(short_env, policy, third.theta, rng))
    learner.tell(first.id, scarce.sample(short_env, policy, first.theta, rng))
    assert learner.pending == (2,) and learner.best().n_trials == 2
    # the untold suggestion never entered the data: the stored policies are 3's and 1's
    stored = learner.data.behaviour_thetas
    assert np.array_equal(stored[0], third.theta) and np.array_equal(stored[1], first.theta)
    with pytest.raises(ValueError, match=r"suggestion 1 was never asked or is already told"):
        learner.tell(first.id, scarce.sample(short_env, policy, first.theta, rng))
    with pytest.raises(ValueError, match=r"suggestion 9 was never asked.*pending: \[2\]"):
        learner.tell(9, scarce.sample(short_env, policy, first.theta, rng))


def test_a_rejected_trial_can_be_told_again(short_env: gym.Env[Any, Any]) -> None:
    policy = FiniteStateController(5, 2, 2)
    learner = Learner(policy, seed=0)
    s = learner.ask()
    wrong = scarce.sample(
        scarce.make("tiger"), FiniteStateController(3, 3, 2), np.zeros(36), np.random.default_rng(0)
    )
    with pytest.raises(ValueError):
        learner.tell(s.id, wrong)
    assert learner.pending == (s.id,)
    learner.tell(s.id, scarce.sample(short_env, policy, s.theta, np.random.default_rng(0)))
    assert learner.best().n_trials == 1


def test_best_before_any_trial_and_bad_options() -> None:
    learner = Learner(FiniteStateController(5, 2, 2), seed=3)
    best = learner.best()
    assert np.isnan(best.estimate) and best.n_trials == 0 and best.theta.shape == (40,)
    with pytest.raises(ValueError, match=r"p_star must be in \[0, 1\]"):
        Learner(FiniteStateController(5, 2, 2), p_star=2.0)


def test_the_readme_ask_tell_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("<!-- ask-tell-example -->", 1)[1].split("```python", 1)[1]
    exec(compile(block.split("```", 1)[0], "README ask-tell example", "exec"), {})
    out = capsys.readouterr().out
    assert "θ* estimate" in out and "40 trials" in out


def test_a_starting_proxy_is_estimated_with_the_configured_estimator() -> None:
    env = scarce.make("load-unload", horizon=12)
    policy = scarce.FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(6)
    thetas = [policy.random_params(rng) for _ in range(6)]
    full, per_step = scarce.Proxy(policy, "wis"), scarce.Proxy(policy, "pdwis")
    for theta in thetas:
        episode = scarce.sample(env, policy, theta, rng)
        full.add(theta, episode)
        per_step.add(theta, episode)
    with pytest.raises(
        ValueError,
        match=r"estimator='pdwis-dr' weights each step by its prefix, so a starting proxy "
        r"must keep prefix denominators: make it with Proxy\(policy, 'pdwis-dr'\), or learn "
        r"with estimator='wis'",
    ):
        scarce.Learner(policy, seed=0, proxy=full)
    scarce.Learner(policy, seed=0, proxy=per_step, estimator="wis")
    assert per_step.estimator == "wis"  # the configuration decides, not the proxy's maker
    scarce.Learner(policy, seed=0, proxy=per_step)
    assert per_step.estimator == "pdwis-dr"  # proxy-gradient's own
    scarce.Learner(policy, seed=0, proxy=per_step, algorithm="proxy")
    assert per_step.estimator == "pdwis-floor"  # the proxy's own
