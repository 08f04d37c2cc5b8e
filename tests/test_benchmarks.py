"""The shipped standard benchmarks: names, sizes, round trips, sparse models on large files."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from scipy import sparse
from typer.testing import CliRunner

import scarce
from scarce import FiniteStateController, TabularPOMDP, exact_value, read_pomdp, write_pomdp
from scarce.cli import app
from scarce.envs import pomdp_file
from scarce.envs.registry import BENCHMARKS, benchmark_path
from scarce.exact import Chain
from tests.env_contract import EnvContract

LARGE = ("tag", "fourth", "rocksample-5-6")
SMALL = tuple(name for name in BENCHMARKS if name not in LARGE)


@contextmanager
def sparse_reading() -> Iterator[None]:
    """Read every file as a sparse model (the reward rules applied to stored entries)."""
    old = pomdp_file.DENSE_LIMIT
    pomdp_file.DENSE_LIMIT = 0
    try:
        yield
    finally:
        pomdp_file.DENSE_LIMIT = old


def random_fsc(model: TabularPOMDP, seed: int = 0) -> tuple[FiniteStateController, np.ndarray]:
    policy = FiniteStateController(model.n_observations, model.n_actions, 2)
    return policy, policy.random_params(np.random.default_rng(seed))


def same_model(a: TabularPOMDP, b: TabularPOMDP) -> None:
    for key in ("start", "observations", "initial_observations", "rewards"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    ta, tb = a.transition_matrix, b.transition_matrix
    assert a.is_sparse == b.is_sparse
    for key in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(ta, key), getattr(tb, key), err_msg=key)
    assert (a.discount, a.state_names, a.action_names, a.observation_names) == (
        b.discount,
        b.state_names,
        b.action_names,
        b.observation_names,
    )


@pytest.mark.parametrize("name", BENCHMARKS)
def test_every_benchmark_parses_with_the_listed_sizes(name: str) -> None:
    b = BENCHMARKS[name]
    m = scarce.get_model(name)
    assert (m.n_states, m.n_actions, m.n_observations, m.discount) == (
        b.n_states,
        b.n_actions,
        b.n_observations,
        b.discount,
    )
    assert m.is_sparse == (name in LARGE)
    assert m.name == name and m.horizon == (90 if b.discount == 0.95 else 459)
    rows = m.transition_matrix.sum(axis=1)
    np.testing.assert_allclose(rows, 1.0, atol=1e-5)
    np.testing.assert_allclose(m.observations.sum(-1), 1.0, atol=1e-5)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_round_trip_is_bit_identical(tmp_path: Path, name: str) -> None:
    m = read_pomdp(benchmark_path(name))
    path = write_pomdp(m, tmp_path / "x.POMDP")
    same_model(m, read_pomdp(path))
    # compact: never more than 3x the published file (dense matrices were 10-200x)
    assert path.stat().st_size < 3 * benchmark_path(name).stat().st_size


def test_sparse_round_trip_of_a_forced_sparse_model(tmp_path: Path) -> None:
    with sparse_reading():
        m = read_pomdp(benchmark_path("hallway"))
        assert m.is_sparse
        same_model(m, read_pomdp(write_pomdp(m, tmp_path / "x.POMDP")))


@pytest.mark.parametrize("name", SMALL)
def test_sparse_and_dense_readings_agree(name: str) -> None:
    dense = read_pomdp(benchmark_path(name), horizon=30)
    with sparse_reading():
        sparse_model = read_pomdp(benchmark_path(name), horizon=30)
    assert not dense.is_sparse and sparse_model.is_sparse
    np.testing.assert_allclose(
        sparse_model.expected_rewards(), dense.expected_rewards(), rtol=0, atol=1e-12
    )
    policy, theta = random_fsc(dense)
    pi = policy.probabilities(theta)
    for horizon in (None, 30):
        assert exact_value(sparse_model, pi, horizon) == pytest.approx(
            exact_value(dense, pi, horizon), abs=1e-10
        )
    # the same stored transitions and rewards: the same trials, bit for bit
    a = scarce.rollouts(dense, policy, theta, 50, np.random.default_rng(1))
    b = scarce.rollouts(sparse_model, policy, theta, 50, np.random.default_rng(1))
    np.testing.assert_array_equal(a.rewards, b.rewards)
    np.testing.assert_array_equal(a.observations, b.observations)
    # and the dense model rebuilt from the sparse one
    rebuilt = sparse_model.to_dense()
    assert exact_value(rebuilt, pi) == pytest.approx(exact_value(dense, pi), abs=1e-10)


@pytest.mark.parametrize("name", ["cheese", "4x3", "network"])
def test_iterative_chain_solve_matches_dense_solve(name: str, monkeypatch: Any) -> None:
    m = scarce.get_model(name)
    policy, theta = random_fsc(m, seed=3)
    pi = policy.probabilities(theta)
    chain = Chain(m, pi)
    dense = chain.solve(chain.rewards())
    dense_t = chain.solve(chain.rewards(), transpose=True)
    monkeypatch.setattr("scarce.exact.DENSE_CHAIN", 0)
    np.testing.assert_allclose(chain.solve(chain.rewards()), dense, rtol=0, atol=1e-10)
    np.testing.assert_allclose(
        chain.solve(chain.rewards(), transpose=True), dense_t, rtol=0, atol=1e-10
    )


@pytest.mark.parametrize("name", LARGE)
def test_exact_value_of_a_large_model_matches_monte_carlo(name: str) -> None:
    m = scarce.get_model(name)
    policy, theta = random_fsc(m, seed=0)
    exact = exact_value(m, policy.probabilities(theta), m.horizon)
    returns = scarce.rollouts(m, policy, theta, 4000, np.random.default_rng(7)).returns
    se = returns.std(ddof=1) / np.sqrt(returns.size)
    assert abs(returns.mean() - exact) < 4 * se
    # the infinite-horizon value differs from the H-step one by at most γ^H · max|V|
    bound = m.discount**m.horizon * max(abs(r) for r in m.reward_range()) / (1 - m.discount)
    assert abs(exact_value(m, policy.probabilities(theta)) - exact) <= bound


def test_gradient_on_a_sparse_model_matches_finite_differences() -> None:
    m = scarce.get_model("rocksample-5-6")
    policy, theta = random_fsc(m, seed=2)
    _, grad = scarce.exact_value_and_gradient(m, policy, theta)
    h = 1e-6
    for k in np.random.default_rng(0).choice(policy.n_params, 6, replace=False):
        step = np.zeros(policy.n_params)
        step[k] = h
        up = exact_value(m, policy.probabilities(theta + step))
        down = exact_value(m, policy.probabilities(theta - step))
        assert grad[k] == pytest.approx((up - down) / (2 * h), rel=1e-4, abs=1e-7)


class TestRockSampleContract(EnvContract):
    """The Gymnasium env runs a sparse model like a dense one."""

    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("rocksample-5-6", horizon=20)


class TestTigerContract(EnvContract):
    def make_env(self) -> gym.Env[Any, Any]:
        return scarce.make("tiger")


def test_gym_env_on_a_sparse_model_matches_its_exact_value() -> None:
    env = scarce.make("rocksample-5-6", horizon=15)
    m = env.unwrapped.model  # type: ignore[attr-defined]
    rng = np.random.default_rng(0)
    policy = FiniteStateController(m.n_observations, m.n_actions, 1)
    theta = policy.uniform_params()
    returns = [scarce.sample(env, policy, theta, rng).ret for _ in range(600)]
    se = np.std(returns, ddof=1) / np.sqrt(len(returns))
    assert abs(np.mean(returns) - exact_value(m, policy.probabilities(theta), 15)) < 4 * se


def test_make_and_get_model_by_name() -> None:
    env = scarce.make("tiger", horizon=7)
    assert env.unwrapped.model.horizon == 7  # type: ignore[attr-defined]
    assert scarce.get_model("tiger") is not scarce.get_model("tiger", horizon=5)
    with pytest.raises(
        ValueError, match=r"unknown option\(s\) length for 'tiger'; accepted: horizon"
    ):
        scarce.get_model("tiger", length=3)


def test_envs_lists_every_builtin_with_its_source() -> None:
    result = CliRunner().invoke(app, ["envs", "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["name"]: r for r in json.loads(result.stdout)}
    assert set(BENCHMARKS) | {"bandit-ht", "bandit-hf", "load-unload"} == set(rows)
    assert rows["tag"]["n_states"] == 870 and "sarsop" in rows["tag"]["source"]
    assert rows["mit"]["horizon"] == 459
    table = CliRunner().invoke(app, ["envs"], env={"COLUMNS": "200"})
    assert "rocksample-5-6" in table.stdout and "source" in table.stdout


def test_from_sparse_builds_a_valid_model_and_checks_its_input() -> None:
    t = [sparse.csr_array(np.array([[0.5, 0.5], [0.0, 1.0]])), sparse.identity(2, format="csr")]
    m = TabularPOMDP.from_sparse(
        start=[1.0, 0.0],
        transitions=t,
        observations=np.ones((2, 2, 1)),
        rewards=lambda a, s, s2: (s2 == 1).astype(float),
        initial_observations=np.ones((2, 1)),
        discount=0.5,
    )
    assert m.is_sparse and m.transition_matrix.nnz == 5
    np.testing.assert_allclose(m.expected_rewards(), [[0.5, 1.0], [0.0, 1.0]])
    assert m.to_sparse() is m
    dense = m.to_dense()
    np.testing.assert_array_equal(dense.transitions[0], [[0.5, 0.5], [0.0, 1.0]])
    table = np.ones((1, 1, 2, 1)) / 2
    assert exact_value(m, table) == pytest.approx(exact_value(dense, table), abs=1e-12)
    bad = sparse.csr_array(np.array([[0.5, 0.5], [0.0, 1.0], [1.0, 0.0], [0.2, 0.2]]))
    with pytest.raises(ValueError, match=r"transitions\[1, 1\] sums to 0.4, not 1"):
        TabularPOMDP(
            start=[1.0, 0.0],
            transitions=bad,
            observations=np.ones((2, 2, 1)),
            rewards=np.zeros((bad.nnz, 1)),
            initial_observations=np.ones((2, 1)),
        )
    with pytest.raises(ValueError, match=r"rewards has shape \(3, 1\), expected \(6, 1\)"):
        TabularPOMDP(
            start=[1.0, 0.0],
            transitions=bad,
            observations=np.ones((2, 2, 1)),
            rewards=np.zeros((3, 1)),
            initial_observations=np.ones((2, 1)),
        )


def test_learn_reports_estimate_and_exact_value_on_the_trials_horizon() -> None:
    result = CliRunner().invoke(
        app, ["learn", "tiger", "--samples", "3", "--horizon", "12", "--json", "--infinite"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["horizon"] == 12
    m = scarce.get_model("tiger")
    policy = FiniteStateController(m.n_observations, m.n_actions, 2)
    pi = policy.probabilities(np.array(out["theta"]))
    assert out["exact_value"] == pytest.approx(exact_value(m, pi, 12), abs=1e-12)
    assert out["exact_value_infinite"] == pytest.approx(exact_value(m, pi), abs=1e-12)
    assert out["exact_value"] != pytest.approx(out["exact_value_infinite"], abs=1e-3)
    table = CliRunner().invoke(app, ["learn", "tiger", "--samples", "2"], env={"COLUMNS": "200"})
    assert table.exit_code == 0 and "values over 90 steps" in table.stdout
    bad = CliRunner().invoke(app, ["learn", "load-unload", "--samples", "2", "--infinite"])
    assert bad.exit_code != 0 and "--infinite needs a model with a discount below 1" in bad.output


@pytest.mark.parametrize("name", ["hallway", "tag"])
def test_learn_runs_on_large_benchmarks(name: str) -> None:
    result = CliRunner().invoke(app, ["learn", name, "--samples", "12", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    m = scarce.get_model(name)
    policy = FiniteStateController(m.n_observations, m.n_actions, 2)
    pi = policy.probabilities(np.array(out["theta"]))
    # on tag θ* is valued every 10th trial during the run, and always at the end
    assert out["exact_value"] == pytest.approx(exact_value(m, pi, m.horizon), abs=1e-9)
