from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from scarce import FiniteStateController, ReactivePolicy, exact_value
from scarce.cli import app
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import get_model
from scarce.planning import exact_optimum, exact_value_and_gradient


def brute_force_deterministic(model: TabularPOMDP, n_memory: int) -> float:
    """Best value over every deterministic controller of a deterministic model, by simulation.

    Independent of :mod:`scarce.exact`: all (A·M)^(M·O) controllers are
    simulated at once, one integer state per controller.
    """
    assert set(np.unique(model.transitions)) <= {0.0, 1.0}
    assert set(np.unique(model.observations)) <= {0.0, 1.0}
    n_o, n_a, n_m = model.n_observations, model.n_actions, n_memory
    rows, choices = n_m * n_o, n_a * n_m
    count = choices**rows
    code = np.arange(count, dtype=np.int64)
    table = np.empty((count, rows), dtype=np.int8)  # choice k = a*M + m' per (m, o)
    for r in range(rows):
        table[:, r] = code % choices
        code //= choices
    nxt = np.argmax(model.transitions, axis=2)  # (A, S)
    obs = np.argmax(model.observations, axis=2)  # (A, S')
    reward = model.expected_rewards()  # (A, S)
    s0 = int(np.argmax(model.start))
    state = np.full(count, s0)
    o = np.full(count, int(np.argmax(model.initial_observations[s0])))
    m = np.zeros(count, dtype=np.int64)
    total = np.zeros(count)
    assert model.horizon is not None
    for t in range(model.horizon):
        k = table[np.arange(count), m * n_o + o].astype(np.int64)
        a, m = k // n_m, k % n_m
        total += model.discount**t * reward[a, state]
        state = nxt[a, state]
        o = obs[a, state]
    return float(total.max())


def test_gradient_matches_finite_differences_finite_and_infinite_horizon() -> None:
    tiger = get_model("tiger")
    load = get_model("load-unload")
    for model, horizon in ((load, None), (tiger, None), (tiger, 6)):
        policy = FiniteStateController(model.n_observations, model.n_actions, 2, floor=0.1)
        theta = policy.random_params(np.random.default_rng(0))
        value, grad = exact_value_and_gradient(model, policy, theta, horizon)
        assert value == pytest.approx(exact_value(model, policy.probabilities(theta), horizon))
        h = 1e-6
        fd = np.array(
            [
                (
                    exact_value(model, policy.probabilities(theta + h * e), horizon)
                    - exact_value(model, policy.probabilities(theta - h * e), horizon)
                )
                / (2 * h)
                for e in np.eye(policy.n_params)
            ]
        )
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def test_load_unload_optimum_equals_brute_force_enumeration() -> None:
    model = get_model("load-unload")
    best = brute_force_deterministic(model, 2)
    assert best == pytest.approx(13.0)
    opt = exact_optimum(model, FiniteStateController(5, 2, 2), restarts=6, seed=0)
    assert opt.value == pytest.approx(best, abs=1e-6)
    n_starts = len(opt.starts)
    assert opt.starts[:12] == ("uniform",) + ("random",) * 5 + ("near-uniform",) * 6
    assert set(opt.starts[12:]) == {"local-search"} and opt.horizon == 100 and n_starts > 12
    assert opt.values.shape == (n_starts,) and opt.value == pytest.approx(opt.values.max())
    assert 1 <= opt.agreed <= n_starts
    assert exact_value(model, FiniteStateController(5, 2, 2).probabilities(opt.theta)) == (
        pytest.approx(opt.value)
    )
    # reactive: the best of the 32 deterministic policies delivers once (value 1); a
    # stochastic memoryless policy does better (Singh, Jaakkola & Jordan 1994)
    assert brute_force_deterministic(model, 1) == pytest.approx(1.0)
    reactive = exact_optimum(model, ReactivePolicy(5, 2), restarts=4)
    assert 3.0 < reactive.value < 13.0


def test_tiger_optimum_beats_every_deterministic_reactive_policy() -> None:
    tiger = get_model("tiger")
    policy = ReactivePolicy(tiger.n_observations, tiger.n_actions)
    best_det = max(
        exact_value(tiger, np.eye(tiger.n_actions)[list(choice)])
        for choice in itertools.product(range(tiger.n_actions), repeat=tiger.n_observations)
    )
    opt = exact_optimum(tiger, policy, restarts=4, seed=1)
    assert opt.value >= best_det - 1e-6


def test_bad_arguments() -> None:
    model = get_model("load-unload")
    policy = FiniteStateController(5, 2, 2)
    with pytest.raises(ValueError, match="restarts must be a positive integer, got 0"):
        exact_optimum(model, policy, restarts=0)
    with pytest.raises(ValueError, match=r"policy sizes \(O=3, A=2\) do not match the model"):
        exact_value_and_gradient(model, FiniteStateController(3, 2, 2), np.zeros(24))
    with pytest.raises(ValueError, match="horizon must be a positive integer, got 0"):
        exact_optimum(model, policy, horizon=0)


def test_cli_optimum_json() -> None:
    result = CliRunner().invoke(
        app, ["optimum", "load-unload", "--policy", "fsc:2", "--restarts", "3", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["value"] == pytest.approx(13.0, abs=1e-6)
    assert out["policy"] == "fsc:2" and len(out["theta"]) == 40


def test_paint_ceiling_is_the_stochastic_optimum_and_starts_agree() -> None:
    # paint's best FSC-2 mixes two decision rules (0.78 / 0.22): one start in 30 finds
    # it from full-scale random logits, one in 6 from near-uniform ones
    model = get_model("paint")
    opt = exact_optimum(model, FiniteStateController(model.n_observations, 4, 2), seed=0)
    assert opt.value >= 1.70 and opt.agreed >= 2 and opt.horizon is None
    assert opt.value == pytest.approx(1.7015, abs=1e-4)


def test_cli_optimum_names_its_horizon() -> None:
    result = CliRunner().invoke(app, ["optimum", "tiger", "--restarts", "2", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert (
        out["horizon"] is None and out["agreed"] >= 1 and len(out["starts"]) == len(out["values"])
    )
    result = CliRunner().invoke(app, ["optimum", "tiger", "--restarts", "2", "--horizon", "5"])
    assert result.exit_code == 0 and "5 steps" in result.output


@pytest.mark.parametrize(
    ("choice", "message"),
    [
        (
            np.zeros((2, 4), dtype=np.int64),
            r"choice must be integers of shape \(2, 5\), got int64 \(2, 4\)",
        ),
        (np.zeros((2, 5)), r"choice must be integers of shape \(2, 5\), got float64 \(2, 5\)"),
        (
            np.full((2, 5), 4),
            r"choice must lie in \[0, 4\) \(action·M \+ next memory\), got values in \[4, 4\]",
        ),
    ],
)
def test_deterministic_table_refuses_bad_choices(choice: np.ndarray, message: str) -> None:
    from scarce.planning import deterministic_table

    with pytest.raises(ValueError, match=message):
        deterministic_table(FiniteStateController(5, 2, 2), choice)


def test_deterministic_table_is_the_controller_it_names() -> None:
    from scarce.planning import deterministic_table

    policy = FiniteStateController(5, 2, 2)
    choice = np.arange(10).reshape(2, 5) % 4  # a·M + m'
    table = deterministic_table(policy, choice)
    assert table.shape == (2, 5, 2, 2) and np.all(table.sum(axis=(2, 3)) == 1.0)
    m, o = 1, 2
    a, m_next = divmod(int(choice[m, o]), 2)
    assert table[m, o, a, m_next] == 1.0


def test_an_annealed_climb_passes_through_the_penalised_values_first() -> None:
    from scarce.planning import climb

    model = get_model("paint")
    policy = FiniteStateController(model.n_observations, model.n_actions, 2)
    start = 2.0 * policy.random_params(np.random.default_rng(4))
    plain, plain_values = climb(model, policy, [start], None, 3.0, 60)
    again, _ = climb(model, policy, [start], None, 3.0, 60, anneal=())
    np.testing.assert_array_equal(again, plain)  # no weights: the plain climb, bit for bit
    # a weight so large that its stage ends at the uniform controller (θ = 0): the climb is
    # then the plain climb from θ = 0, not from start
    huge, huge_values = climb(model, policy, [start], None, 3.0, 60, anneal=(1e6,))
    centre, centre_values = climb(model, policy, [np.zeros(policy.n_params)], None, 3.0, 60)
    assert huge_values[0] == pytest.approx(centre_values[0], abs=1e-5)
    np.testing.assert_allclose(huge, centre, atol=1e-3)
    assert abs(huge_values[0] - plain_values[0]) > 1e-3  # the start mattered without it
