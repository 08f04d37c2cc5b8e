from __future__ import annotations

import numpy as np
import pytest

import scarce
from scarce import FiniteStateController, exact_value, rollouts, sample
from tests.helpers import direction_controller


def test_same_seed_same_episodes() -> None:
    env = scarce.make("load-unload")
    policy = FiniteStateController(5, 2, 2)
    theta = policy.random_params(np.random.default_rng(0))
    a = rollouts(env, policy, theta, 30, np.random.default_rng(7))
    b = rollouts(env, policy, theta, 30, np.random.default_rng(7))
    for key in ("observations", "actions", "rewards", "memories", "returns"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    c = rollouts(env, policy, theta, 30, np.random.default_rng(8))
    assert not np.array_equal(a.actions, c.actions)


def test_episode_fields_and_consistency() -> None:
    env = scarce.make("load-unload", horizon=20)
    policy = FiniteStateController(5, 2, 2)
    ep = sample(env, policy, policy.params(direction_controller()), np.random.default_rng(0))
    assert len(ep) == 20 and ep.memories.shape == (21,)
    assert ep.ret == ep.rewards.sum() == 3.0  # deliveries at steps 4, 12 and 20
    np.testing.assert_array_equal(ep.observations[:6], [0, 1, 2, 3, 4, 3])
    np.testing.assert_array_equal(ep.actions[:6], [1, 1, 1, 1, 0, 0])
    assert ep.memories[0] == 0 and ep.memories[5] == 1


def test_memory_and_observations_follow_the_model() -> None:
    env = scarce.make("load-unload")
    policy = FiniteStateController(5, 2, 3)
    exp = rollouts(
        env, policy, policy.random_params(np.random.default_rng(1)), 50, np.random.default_rng(2)
    )
    assert exp.observations[:, 0].max() == 0  # every trial starts at position 0
    moves = np.diff(exp.observations, axis=1)
    assert np.all(np.abs(moves) <= 1)
    assert exp.memories.min() >= 0 and exp.memories.max() < 3
    np.testing.assert_allclose(exp.returns, exp.rewards.sum(axis=1))


@pytest.mark.parametrize("name", ["load-unload", "bandit-ht", "bandit-hf"])
@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_monte_carlo_matches_exact_value(name: str, m: int) -> None:
    env = scarce.make(name)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    n_o, n_a = model.n_observations, model.n_actions
    policy = FiniteStateController(n_o, n_a, m, floor=0.1)
    seed = 1000 * m + len(name)
    theta = policy.random_params(np.random.default_rng(seed))
    exp = rollouts(env, policy, theta, 20_000, np.random.default_rng(seed + 1))
    mean = exp.returns.mean()
    se = exp.returns.std(ddof=1) / np.sqrt(len(exp))
    exact = exact_value(model, policy.probabilities(theta))
    assert abs(mean - exact) <= 4 * se, (mean, exact, se)


def test_discounted_returns() -> None:
    model = scarce.get_model("load-unload").replace(discount=0.9)
    policy = FiniteStateController(5, 2, 2)
    exp = rollouts(
        model,
        policy,
        policy.params(direction_controller()),
        1,
        np.random.default_rng(0),
        horizon=12,
    )
    assert exp.returns[0] == pytest.approx(0.9**3 + 0.9**11)


def test_generic_gym_path_matches_model() -> None:
    # A gym env without a model attribute is stepped through its API.
    import gymnasium as gym

    class Hidden(gym.Wrapper):  # type: ignore[type-arg]
        @property
        def unwrapped(self):  # type: ignore[no-untyped-def]
            return self

    env = Hidden(scarce.make("load-unload", horizon=20))
    policy = FiniteStateController(5, 2, 2)
    exp = rollouts(env, policy, policy.params(direction_controller()), 3, np.random.default_rng(0))
    np.testing.assert_array_equal(exp.lengths, [20, 20, 20])
    np.testing.assert_array_equal(exp.returns, [3.0, 3.0, 3.0])


def test_bad_inputs() -> None:
    env = scarce.make("load-unload")
    with pytest.raises(ValueError, match=r"policy sizes \(O=4, A=2\) do not match"):
        rollouts(env, FiniteStateController(4, 2, 2), np.zeros(32), 1, np.random.default_rng(0))
    policy = FiniteStateController(5, 2, 2)
    with pytest.raises(ValueError, match="theta must be a vector of length 40"):
        rollouts(env, policy, np.zeros(3), 1, np.random.default_rng(0))
    with pytest.raises(TypeError, match=r"numpy\.random\.Generator"):
        rollouts(env, policy, np.zeros(40), 1, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="has no horizon"):
        rollouts(
            scarce.get_model("load-unload").replace(horizon=None),
            policy,
            np.zeros(40),
            1,
            np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="outside the action space"):
        env.reset(seed=0)
        env.step(2)
