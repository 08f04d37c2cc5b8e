r"""A recurrent PPO baseline for the race (sb3-contrib's ``RecurrentPPO``), as an optional extra.

Install it with ``pip install -e ".[baselines]"`` (a CPU build of torch is
enough). The agent sees the observation one-hot encoded, uses the model's
discount, collects ``rollout_episodes`` episodes per update (sb3's other
defaults: minibatches of 128 steps, 10 epochs) and runs on one torch thread.
After every ``every`` training episodes its policy (sampling actions, with its
LSTM state) is valued by Monte Carlo over ``eval_episodes`` fresh episodes of a
separately seeded environment, so the curve is of the same quantity as
scarce's exact values: the expected discounted return over the trials' horizon.
The evaluation draws its actions under a forked torch generator, so how many
episodes it runs does not change the training that follows; sb3 seeds torch's
(and numpy's) global generators from ``seed``, so a curve is reproducible in a
fresh process. :func:`ppo_fingerprint` names everything a curve depends on (the
settings and the package versions), for caches of curves.
"""

from __future__ import annotations

import hashlib
import json
from importlib.metadata import PackageNotFoundError, version
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from scarce.envs.registry import make, model_of

__all__ = ["PPOPoint", "baselines_available", "ppo_fingerprint", "recurrent_ppo_curve"]


class PPOPoint(NamedTuple):
    """The baseline's value after ``episodes`` training episodes: mean ± se over fresh ones."""

    episodes: int
    value: float
    se: float


def baselines_available() -> bool:
    """Whether sb3-contrib (and torch) are installed."""
    try:
        import sb3_contrib  # noqa: F401
    except ImportError:
        return False
    return True


class _OneHot(gym.ObservationWrapper[Any, Any, Any]):
    """Discrete observations as one-hot float vectors (what an MLP/LSTM policy takes)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        n = int(env.observation_space.n)  # type: ignore[attr-defined]
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        self._eye = np.eye(n, dtype=np.float32)

    def observation(self, observation: Any) -> Any:
        return self._eye[int(observation)]


_PACKAGES = ("scarce", "sb3-contrib", "stable-baselines3", "torch", "gymnasium", "numpy")


def ppo_fingerprint(**settings: object) -> str:
    """A short hash of ``settings`` (the keyword arguments of :func:`recurrent_ppo_curve`)
    and the versions of the packages a curve depends on: a cache key that changes
    whenever the curve could."""
    versions: dict[str, str | None] = {}
    for name in _PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    text = json.dumps({"settings": settings, "versions": versions}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _mc_value(
    agent: Any, env: gym.Env[Any, Any], episodes: int, discount: float, seed: int
) -> tuple[float, float]:
    import torch

    with torch.random.fork_rng(devices=[]):  # evaluation leaves training's generator alone
        return _mc_returns(agent, env, episodes, discount, seed)


def _mc_returns(
    agent: Any, env: gym.Env[Any, Any], episodes: int, discount: float, seed: int
) -> tuple[float, float]:
    returns = np.empty(episodes)
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        state, start = None, np.ones((1,), dtype=bool)
        total, scale, done = 0.0, 1.0, False
        while not done:
            action, state = agent.predict(obs, state=state, episode_start=start)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            start = np.zeros((1,), dtype=bool)
            total += scale * float(reward)
            scale *= discount
            done = terminated or truncated
        returns[k] = total
    return float(returns.mean()), float(returns.std(ddof=1) / np.sqrt(episodes))


def recurrent_ppo_curve(
    env_name: str,
    *,
    seed: int,
    episodes: int = 1000,
    every: int = 50,
    eval_episodes: int = 100,
    rollout_episodes: int = 5,
    learning_rate: float = 3e-4,
) -> list[PPOPoint]:
    """Train ``RecurrentPPO`` (``MlpLstmPolicy``) on ``env_name`` and value it every ``every``
    episodes; returns one :class:`PPOPoint` per checkpoint (``every``, ``2·every``, …).
    ``learning_rate``: Adam's step (sb3's default 3e-4)."""
    if not baselines_available():
        raise ImportError('the PPO baseline needs sb3-contrib: pip install -e ".[baselines]"')
    import torch
    from sb3_contrib import RecurrentPPO

    torch.set_num_threads(1)
    train = make(env_name)
    model = model_of(train)
    if model is None or model.horizon is None:
        raise ValueError(f"{env_name!r} needs a model with a horizon for the baseline")
    horizon, discount = model.horizon, model.discount
    agent = RecurrentPPO(
        "MlpLstmPolicy",
        _OneHot(train),
        n_steps=rollout_episodes * horizon,
        gamma=discount,
        learning_rate=learning_rate,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    test = _OneHot(make(env_name))
    points = []
    for done in range(every, episodes + 1, every):
        agent.learn(total_timesteps=every * horizon, reset_num_timesteps=False)
        value, se = _mc_value(agent, test, eval_episodes, discount, seed=10_000 * (seed + 1))
        points.append(PPOPoint(done, value, se))
    return points
