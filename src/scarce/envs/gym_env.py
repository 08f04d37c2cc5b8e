"""A Gymnasium environment that runs any :class:`TabularPOMDP`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from scarce.envs.model import TabularPOMDP

__all__ = ["TabularPOMDPEnv"]


def _draw(rng: np.random.Generator, probabilities: np.ndarray) -> int:
    """Index drawn from a probability row by inverse CDF (one uniform)."""
    cdf = np.cumsum(probabilities)
    return int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), cdf.size - 1))


class TabularPOMDPEnv(gym.Env[np.int64, np.int64]):
    """Gymnasium view of a tabular POMDP.

    Observations and actions are ``spaces.Discrete``. ``reset(seed=...)`` seeds
    the environment's generator; ``step`` returns ``truncated=True`` once
    ``model.horizon`` steps have been taken (never, for ``horizon=None``) and
    ``terminated=True`` on arrival in a terminal state of the model.
    ``info["state"]`` is the hidden state, for debugging only. The model is
    on ``env.unwrapped.model``.
    """

    metadata: dict[str, Any] = {"render_modes": ["ansi"]}  # noqa: RUF012

    def __init__(self, model: TabularPOMDP, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.model = model
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(model.n_observations)
        self.action_space = spaces.Discrete(model.n_actions)
        self._state = 0
        self._obs = 0
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        m = self.model
        self._state = _draw(self.np_random, m.start)
        self._obs = _draw(self.np_random, m.initial_observations[self._state])
        self._t = 0
        return np.int64(self._obs), {"state": self._state}

    def step(self, action: Any) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(
                f"action {action!r} is outside the action space {self.action_space} "
                f"(valid actions: 0..{self.model.n_actions - 1})"
            )
        a = int(action)
        m = self.model
        s = self._state
        csr = m.transition_matrix
        lo, hi = csr.indptr[a * m.n_states + s], csr.indptr[a * m.n_states + s + 1]
        entry = lo + _draw(self.np_random, csr.data[lo:hi])  # the stored transitions only
        s2 = int(csr.indices[entry])
        o2 = _draw(self.np_random, m.observations[a, s2])
        reward = float(m.entry_rewards[entry, o2])
        self._state, self._obs = s2, o2
        self._t += 1
        assert m.terminal is not None
        terminated = bool(m.terminal[s2])
        truncated = not terminated and m.horizon is not None and self._t >= m.horizon
        return np.int64(o2), reward, terminated, truncated, {"state": s2}

    def render(self) -> str | None:
        if self.render_mode == "ansi":
            m = self.model
            return (
                f"t={self._t} state={m.state_names[self._state]} "
                f"observation={m.observation_names[self._obs]}"
            )
        return None
