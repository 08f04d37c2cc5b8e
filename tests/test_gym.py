from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from scarce import ReactivePolicy, monte_carlo_value
from tests.env_contract import EnvContract


class TestFrozenLakeContract(EnvContract):
    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("gym:FrozenLake-v1")


def test_unsupported_spaces_and_ids() -> None:
    with pytest.raises(ValueError, match=r"unsupported observation space Box"):
        scarce.make("gym:CartPole-v1")
    with pytest.raises(ValueError, match=r"gymnasium cannot make 'Nope-v0'"):
        scarce.make("gym:Nope-v0")


def test_early_termination_gives_variable_lengths() -> None:
    env = scarce.make("gym:FrozenLake-v1")
    policy = ReactivePolicy(16, 4)
    exp = scarce.rollouts(env, policy, policy.uniform_params(), 30, np.random.default_rng(0))
    assert len(set(exp.lengths.tolist())) > 1 and exp.lengths.max() <= 100
    mc = monte_carlo_value(env, policy, policy.uniform_params(), 50, np.random.default_rng(1))
    assert mc.n == 50 and mc.se >= 0


def test_frozen_lake_learns_above_the_uniform_policy() -> None:
    # Slippery FrozenLake, reactive policy with a probability floor, the paper's uniform
    # exploration with p* = 0.8, 200 trials,
    # seeds 0-3: the mean Monte-Carlo value of the learned policies beats the uniform
    # policy's by > 3 standard errors, and at least 3 of the 4 seeds beat it.
    env = scarce.make("gym:FrozenLake-v1")
    policy = ReactivePolicy(16, 4, floor=0.2)
    uniform = monte_carlo_value(
        env, policy, policy.uniform_params(), 4000, np.random.default_rng(1)
    )
    learned = []
    for seed in range(4):
        result = scarce.learn(env, policy, 200, p_star=0.8, seed=seed, explore="uniform")
        assert result.exact_value is None
        learned.append(
            monte_carlo_value(env, policy, result.theta, 2000, np.random.default_rng(100 + seed))
        )
    means = np.array([m.mean for m in learned])
    se = np.sqrt(np.sum([m.se**2 for m in learned])) / len(learned)
    assert means.mean() - uniform.mean > 3 * np.hypot(se, uniform.se), (means, uniform)
    assert np.sum(means > uniform.mean) >= 3, (means, uniform)


def test_cli_reports_null_exact_value_and_a_monte_carlo_estimate() -> None:
    import json

    from typer.testing import CliRunner

    from scarce.cli import app

    result = CliRunner().invoke(
        app,
        [
            "learn",
            "gym:FrozenLake-v1",
            "--policy",
            "reactive",
            "--samples",
            "3",
            "--mc-episodes",
            "50",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["exact_value"] is None and doc["mc_episodes"] == 50
    assert 0.0 <= doc["mc_value"] <= 1.0 and doc["mc_se"] >= 0.0
