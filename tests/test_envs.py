from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import scarce
from tests.env_contract import EnvContract


class TestLoadUnloadContract(EnvContract):
    n_steps = 250

    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("load-unload")


class TestShortLoadUnloadContract(EnvContract):
    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("load-unload", horizon=7)


class TestBanditHTContract(EnvContract):
    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("bandit-ht")


class TestBanditHFContract(EnvContract):
    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("bandit-hf")


def test_list_envs_has_the_builtins() -> None:
    names = {e.name for e in scarce.list_envs()}
    assert {"bandit-ht", "bandit-hf", "load-unload"} <= names


def test_unknown_env_lists_known_ones() -> None:
    with pytest.raises(
        ValueError,
        match=r"unknown environment 'nope'; known environments: "
        r"4x3, 4x4, bandit-hf, bandit-ht, cheese, fourth, hallway, hallway2, load-unload, "
        r"loadunload, mit, network, paint, rocksample-5-6, shuttle, tag, tiger, tiger-grid$",
    ):
        scarce.make("nope")


def test_unknown_option_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"unknown option\(s\) colour for 'load-unload'"):
        scarce.make("load-unload", colour=3)


def test_model_on_unwrapped_and_horizon_option() -> None:
    env = scarce.make("load-unload", horizon=12)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    assert isinstance(model, scarce.TabularPOMDP)
    assert model.horizon == 12
    assert (model.n_states, model.n_actions, model.n_observations) == (10, 2, 5)


def test_load_unload_dynamics() -> None:
    env = scarce.make("load-unload")
    obs, info = env.reset(seed=0)
    assert obs == 0 and info["state"] == 0  # position 0, loaded
    rewards = []
    for _ in range(4):
        obs, r, *_ = env.step(1)
        rewards.append(r)
    assert obs == 4 and rewards == [0.0, 0.0, 0.0, 1.0]
    obs, r, *_ = env.step(1)  # blocked at the end: stays, already unloaded
    assert obs == 4 and r == 0.0
    for _ in range(4):
        obs, r, *_ = env.step(0)
        assert r == 0.0
    assert obs == 0
    obs, r, *_ = env.step(0)  # blocked at the left end
    assert obs == 0


@pytest.mark.parametrize(
    ("name", "outcomes"),
    [
        ("bandit-ht", {0: {-10.0: 0.99, 1090.0: 0.01}, 1: {0.0: 1.0}}),
        ("bandit-hf", {0: {1.0: 1.0}, 1: {10.0: 0.99, -990.0: 0.01}}),
    ],
)
def test_bandit_payoff_frequencies(name: str, outcomes: dict[int, dict[float, float]]) -> None:
    env = scarce.make(name)
    n = 20000
    for action, dist in outcomes.items():
        counts: dict[float, int] = {}
        env.reset(seed=action)
        for _ in range(n):
            _, r, terminated, truncated, _ = env.step(action)
            assert terminated and not truncated
            counts[r] = counts.get(r, 0) + 1
            env.reset()
        assert set(counts) == set(dist)
        for reward, p in dist.items():
            se = np.sqrt(p * (1 - p) / n) + 1e-12
            assert abs(counts[reward] / n - p) <= 4 * se + 1e-12
