from __future__ import annotations

import numpy as np
import pytest

import scarce
from scarce import TabularPOMDP


def tiny(**changes: object) -> TabularPOMDP:
    arrays: dict[str, object] = {
        "start": np.array([1.0, 0.0]),
        "transitions": np.array([[[0.5, 0.5], [0.0, 1.0]]]),
        "observations": np.array([[[1.0, 0.0], [0.0, 1.0]]]),
        "rewards": np.zeros((1, 2, 2, 2)),
        "initial_observations": np.array([[1.0, 0.0], [0.0, 1.0]]),
        "horizon": 3,
    }
    arrays.update(changes)
    return TabularPOMDP(**arrays)  # type: ignore[arg-type]


def test_valid_model_is_frozen_and_readonly() -> None:
    m = tiny()
    assert (m.n_states, m.n_actions, m.n_observations) == (2, 1, 2)
    assert m.state_names == ("s0", "s1")
    with pytest.raises(ValueError):
        m.transitions[0, 0, 0] = 2.0
    with pytest.raises(AttributeError):
        m.discount = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"start": np.array([0.5, 0.6])}, r"start\[\] sums to 1.1, not 1"),
        ({"transitions": np.array([[[0.5, 0.4], [0.0, 1.0]]])}, r"transitions\[0, 0\] sums to 0.9"),
        (
            {"transitions": np.array([[[1.5, -0.5], [0.0, 1.0]]])},
            r"transitions\[0, 0\] has a negative probability -0.5",
        ),
        (
            {"observations": np.ones((1, 2, 3)) / 3, "rewards": np.zeros((1, 2, 2, 3))},
            r"initial_observations has shape \(2, 2\), expected \(2, 3\)",
        ),
        (
            {"terminal": np.array([True, False])},
            r"terminal state 0 must be absorbing with zero reward",
        ),
        ({"rewards": np.zeros((1, 2, 2))}, r"rewards must have 4 dimensions"),
        (
            {"rewards": np.zeros((2, 2, 2, 2))},
            r"rewards has shape \(2, 2, 2, 2\), expected \(1, 2, 2, 2\)",
        ),
        (
            {"initial_observations": np.array([[1.0, 0.0], [0.3, 0.3]])},
            r"initial_observations\[1\] sums to 0.6",
        ),
        ({"discount": 0.0}, r"discount must be in \(0, 1\]"),
        ({"horizon": 0}, r"horizon must be a positive integer"),
        ({"state_names": ("a",)}, r"state_names has 1 names, expected 2"),
    ],
)
def test_bad_models_raise_clear_errors(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tiny(**changes)


def test_file_tolerance_accepts_small_errors() -> None:
    start = np.array([0.5, 0.500001])
    with pytest.raises(ValueError, match="sums to"):
        tiny(start=start)
    m = tiny(start=start, row_tolerance=1e-5)
    assert m.start[1] == pytest.approx(0.500001)


def test_expected_rewards_bandit() -> None:
    ht = scarce.get_model("bandit-ht")
    np.testing.assert_allclose(ht.expected_rewards()[:, 0], [1.0, 0.0], atol=1e-12)
    hf = scarce.get_model("bandit-hf")
    np.testing.assert_allclose(hf.expected_rewards()[:, 0], [1.0, 0.0], atol=1e-12)
