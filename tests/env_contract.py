"""A reusable contract test for environments (in the spirit of dm_env's test mixin).

Subclass :class:`EnvContract` in a ``Test*`` class and implement ``make_env``;
every test below then runs against that environment.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env


class EnvContract:
    """Checks every environment must pass: spaces, seeding, truncation, check_env."""

    n_steps: int = 50

    def make_env(self) -> gym.Env[Any, Any]:
        raise NotImplementedError

    def _trajectory(self, seed: int) -> list[tuple[Any, ...]]:
        env = self.make_env()
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out: list[tuple[Any, ...]] = [(int(obs),)]
        for _ in range(self.n_steps):
            action = env.action_space.sample()
            obs, reward, terminated, truncated, _ = env.step(action)
            out.append((int(action), int(obs), float(reward), terminated, truncated))
            if terminated or truncated:
                obs, _ = env.reset()
                out.append((int(obs),))
        return out

    def test_passes_gymnasium_check_env(self) -> None:
        # the environment's own implementation: gymnasium's wrappers are its concern
        check_env(self.make_env().unwrapped, skip_render_check=True)

    def test_spaces_are_discrete(self) -> None:
        env = self.make_env()
        assert isinstance(env.observation_space, gym.spaces.Discrete)
        assert isinstance(env.action_space, gym.spaces.Discrete)

    def test_same_seed_same_trajectory(self) -> None:
        assert self._trajectory(123) == self._trajectory(123)

    def test_different_seeds_eventually_differ_or_env_is_deterministic(self) -> None:
        a, b = self._trajectory(1), self._trajectory(2)
        # Action sampling differs across seeds as soon as there are >= 2 actions.
        if self.make_env().action_space.n > 1:  # type: ignore[attr-defined]
            assert a != b

    def test_observations_stay_in_space(self) -> None:
        env = self.make_env()
        obs, _ = env.reset(seed=0)
        env.action_space.seed(0)
        assert env.observation_space.contains(obs)
        for _ in range(self.n_steps):
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
            assert np.isfinite(reward)
            if terminated or truncated:
                obs, _ = env.reset()

    def test_rejects_action_outside_space(self) -> None:
        env = self.make_env()
        env.reset(seed=0)
        n = env.action_space.n  # type: ignore[attr-defined]
        for bad in (n, -1):
            try:
                env.step(bad)
            except (ValueError, AssertionError, LookupError):
                continue
            raise AssertionError(f"action {bad} outside the space was accepted")

    def test_truncates_at_horizon(self) -> None:
        env = self.make_env()
        model = getattr(env.unwrapped, "model", None)
        horizon = getattr(model, "horizon", None)
        if horizon is None:
            return
        env.reset(seed=0)
        for t in range(1, horizon + 1):
            _, _, terminated, truncated, _ = env.step(0)
            assert not (terminated and truncated)
            if terminated:
                return
            assert truncated == (t == horizon)
