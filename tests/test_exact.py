from __future__ import annotations

import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, ReactivePolicy, exact_value
from tests.helpers import deterministic_reactive, direction_controller


def test_direction_controller_reaches_13() -> None:
    model = scarce.get_model("load-unload")
    assert exact_value(model, direction_controller()) == pytest.approx(13.0, abs=1e-9)


def test_direction_controller_curve_steps() -> None:
    model = scarce.get_model("load-unload")
    curve = scarce.value_curve(model, direction_controller(), 100)
    deliveries = np.flatnonzero(np.diff(np.concatenate([[0.0], curve])) > 0.5) + 1
    np.testing.assert_array_equal(deliveries, np.arange(4, 101, 8))


def test_no_deterministic_reactive_policy_exceeds_one() -> None:
    model = scarce.get_model("load-unload")
    values = [exact_value(model, p) for p in deterministic_reactive(5, 2)]
    assert max(values) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("name", ["bandit-ht", "bandit-hf"])
@pytest.mark.parametrize("p", np.linspace(0.1, 0.9, 9))
def test_bandit_value_is_p(name: str, p: float) -> None:
    model = scarce.get_model(name)
    policy = ReactivePolicy(1, 2, floor=0.2)
    theta = policy.params(np.array([[p, 1 - p]]))
    assert exact_value(model, policy.probabilities(theta)) == pytest.approx(p, abs=1e-12)


def test_infinite_horizon_matches_long_finite_horizon() -> None:
    base = scarce.get_model("load-unload")
    model = base.replace(discount=0.9, horizon=None)
    policy = FiniteStateController(5, 2, 3)
    pi = policy.probabilities(policy.random_params(np.random.default_rng(3)))
    infinite = exact_value(model, pi)
    finite = exact_value(model, pi, horizon=400)
    assert infinite == pytest.approx(finite, rel=1e-12, abs=1e-12)


def test_undiscounted_without_horizon_fails() -> None:
    model = scarce.get_model("load-unload").replace(horizon=None)
    with pytest.raises(ValueError, match="undiscounted and has no horizon"):
        exact_value(model, direction_controller())


def test_horizon_argument_overrides_model() -> None:
    model = scarce.get_model("load-unload")
    assert exact_value(model, direction_controller(), horizon=12) == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (np.ones((2, 5, 2, 3)) / 6, r"must have shape \(M, 5, 2, M\)"),
        (np.ones((2, 4, 2, 2)) / 4, r"must have shape \(M, 5, 2, M\)"),
        (np.ones((2, 5, 2, 2)) / 5, r"probabilities\[0, 0\] sums to 0.8"),
        (
            np.full((1, 5, 2, 1), 0.5) * np.array([3.0, -1.0]).reshape(1, 1, 2, 1),
            r"negative probability",
        ),
    ],
)
def test_bad_tables_are_rejected(table: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        exact_value(scarce.get_model("load-unload"), table)
