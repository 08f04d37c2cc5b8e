r"""Trials in an environment: the paper's ``sample`` routine (Table ``sample``).

Rollouts of tabular models run in a compiled (numba) kernel fed with uniforms
drawn from the caller's generator, so the same generator state gives the same
episodes. Other Gymnasium environments are stepped through their API.
"""

from __future__ import annotations

import weakref
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from scarce._validate import check_non_negative_int, check_positive_int
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import check_policy_fits, model_of
from scarce.experience import Episode, Experience, discounted_return
from scarce.policies.fsc import FiniteStateController

__all__ = ["MonteCarloEstimate", "model_of", "monte_carlo_value", "rollouts", "sample"]

#: Episodes simulated per block (bounds the memory of pre-drawn uniforms).
_BLOCK = 4096


@njit(cache=True)
def _pick(cdf: NDArray[np.float64], u: float) -> int:
    n = cdf.shape[0]
    x = u * cdf[n - 1]
    for k in range(n - 1):
        if x < cdf[k]:
            return k
    return n - 1


@njit(cache=True)
def _pick_row(indptr: NDArray[np.int64], cdf: NDArray[np.float64], row: int, u: float) -> int:
    """Position (into the CSR arrays) of the entry of ``row`` drawn by the uniform ``u``."""
    lo, hi = indptr[row], indptr[row + 1]
    x = u * cdf[hi - 1]
    for k in range(lo, hi - 1):
        if x < cdf[k]:
            return k
    return hi - 1


@njit(cache=True)
def row_cumsum(indptr: NDArray[np.int64], data: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative sums of each CSR row, in entry order (the same floats as a dense cumsum)."""
    out = np.empty_like(data)
    for r in range(indptr.shape[0] - 1):
        acc = 0.0
        for k in range(indptr[r], indptr[r + 1]):
            acc += data[k]
            out[k] = acc
    return out


@njit(cache=True)
def _rollout_kernel(  # type: ignore[no-untyped-def]
    cdf_start,
    cdf_init,
    indptr,
    indices,
    cdf_trans,
    cdf_obs,
    entry_rewards,
    terminal,
    cdf_pi,
    n_memory,
    horizon,
    discount,
    uniforms,
    obs,
    act,
    rew,
    mem,
    lengths,
    returns,
):
    n = uniforms.shape[0]
    n_s = cdf_start.shape[0]
    for i in range(n):
        s = _pick(cdf_start, uniforms[i, 0, 0])
        o = _pick(cdf_init[s], uniforms[i, 0, 1])
        m = 0
        mem[i, 0] = 0
        total = 0.0
        scale = 1.0
        length = horizon
        for t in range(horizon):
            k = _pick(cdf_pi[m, o], uniforms[i, t + 1, 2])
            a = k // n_memory
            m2 = k % n_memory
            entry = _pick_row(indptr, cdf_trans, a * n_s + s, uniforms[i, t + 1, 0])
            s2 = indices[entry]
            o2 = _pick(cdf_obs[a, s2], uniforms[i, t + 1, 1])
            r = entry_rewards[entry, o2]
            obs[i, t] = o
            act[i, t] = a
            rew[i, t] = r
            mem[i, t + 1] = m2
            total += scale * r
            scale *= discount
            s, o, m = s2, o2, m2
            if terminal[s2]:
                length = t + 1
                break
        for t in range(length, horizon):
            obs[i, t] = -1
            act[i, t] = -1
            rew[i, t] = 0.0
            mem[i, t + 1] = -1
        lengths[i] = length
        returns[i] = total


class _Tables(NamedTuple):
    """A model's cumulative distributions, as the rollout kernel reads them."""

    cdf_start: NDArray[np.float64]
    cdf_init: NDArray[np.float64]
    indptr: NDArray[np.int64]
    indices: NDArray[np.int64]
    cdf_trans: NDArray[np.float64]
    cdf_obs: NDArray[np.float64]


_TABLES: weakref.WeakKeyDictionary[TabularPOMDP, _Tables] = weakref.WeakKeyDictionary()


def _tables(model: TabularPOMDP) -> _Tables:
    """The cumulative tables of ``model``, built once per model (models are immutable)."""
    tables = _TABLES.get(model)
    if tables is None:
        csr = model.transition_matrix
        indptr, indices = csr.indptr.astype(np.int64), csr.indices.astype(np.int64)
        tables = _Tables(
            np.cumsum(model.start),
            np.cumsum(model.initial_observations, axis=-1),
            indptr,
            indices,
            row_cumsum(indptr, csr.data),
            np.cumsum(model.observations, axis=-1),
        )
        _TABLES[model] = tables
    return tables


def _tabular_rollouts(
    model: TabularPOMDP,
    policy: FiniteStateController,
    theta: ArrayLike,
    n: int,
    rng: np.random.Generator,
    horizon: int,
) -> Experience:
    check_policy_fits(policy, model)
    pi = policy.probabilities(theta).reshape(policy.shape)
    cdf_pi = np.cumsum(pi, axis=-1)
    cdf_start, cdf_init, indptr, indices, cdf_trans, cdf_obs = _tables(model)
    obs = np.empty((n, horizon), dtype=np.int64)
    act = np.empty((n, horizon), dtype=np.int64)
    rew = np.empty((n, horizon))
    mem = np.empty((n, horizon + 1), dtype=np.int64)
    returns = np.empty(n)
    lengths = np.empty(n, dtype=np.int64)
    for lo in range(0, n, _BLOCK):
        hi = min(n, lo + _BLOCK)
        uniforms = rng.random((hi - lo, horizon + 1, 3))
        _rollout_kernel(
            cdf_start,
            cdf_init,
            indptr,
            indices,
            cdf_trans,
            cdf_obs,
            model.entry_rewards,
            model.terminal,
            cdf_pi,
            policy.n_memory,
            horizon,
            model.discount,
            uniforms,
            obs[lo:hi],
            act[lo:hi],
            rew[lo:hi],
            mem[lo:hi],
            lengths[lo:hi],
            returns[lo:hi],
        )
    return Experience(obs, act, rew, mem, lengths, returns, model.discount)


def _gym_episode(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    theta: ArrayLike,
    rng: np.random.Generator,
    max_steps: int | None,
    discount: float,
) -> Episode:
    pi = policy.probabilities(theta).reshape(policy.shape)
    o, _ = env.reset(seed=int(rng.integers(2**63 - 1)))
    env.action_space.seed(int(rng.integers(2**63 - 1)))
    m = 0
    obs: list[int] = []
    act: list[int] = []
    rew: list[float] = []
    mem = [0]
    t = 0
    while max_steps is None or t < max_steps:
        o = int(o)
        if not 0 <= o < policy.n_obs:
            raise ValueError(f"step {t}: observation {o} is outside 0..{policy.n_obs - 1}")
        k = int(rng.choice(policy.n_choices, p=pi[m, o]))
        a, m2 = divmod(k, policy.n_memory)
        o2, r, terminated, truncated, _ = env.step(a)
        obs.append(o)
        act.append(a)
        rew.append(float(r))
        mem.append(m2)
        m, o = m2, o2
        t += 1
        if terminated or truncated:
            break
    return Episode(obs, act, rew, mem, discounted_return(rew, discount), discount)  # type: ignore[arg-type]


def _horizon_for(model: TabularPOMDP, horizon: int | None) -> int:
    h = horizon if horizon is not None else model.horizon
    if h is None:
        raise ValueError(
            f"model {model.name!r} has no horizon; pass horizon=H or make(..., horizon=H)"
        )
    check_positive_int("horizon", h)
    return int(h)


def rollouts(
    env: gym.Env[Any, Any] | TabularPOMDP,
    policy: FiniteStateController,
    theta: ArrayLike,
    n: int,
    rng: np.random.Generator,
    *,
    horizon: int | None = None,
) -> Experience:
    """``n`` independent trials of the policy ``theta``, as one padded :class:`Experience`.

    Tabular models (``env.unwrapped.model``) run in compiled code, ``horizon``
    steps each (default ``model.horizon``) or until a terminal state. Other
    environments are stepped until they terminate or truncate (or ``horizon``
    steps, when given).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (np.random.default_rng(seed))")
    check_non_negative_int("n", n)
    theta = policy.check_theta(theta)
    model = model_of(env)
    if model is not None:
        return _tabular_rollouts(model, policy, theta, int(n), rng, _horizon_for(model, horizon))
    assert not isinstance(env, TabularPOMDP)
    check_policy_fits(policy, env)
    episodes = [_gym_episode(env, policy, theta, rng, horizon, 1.0) for _ in range(int(n))]
    return Experience.from_episodes(episodes, discount=1.0)


def sample(
    env: gym.Env[Any, Any] | TabularPOMDP,
    policy: FiniteStateController,
    theta: ArrayLike,
    rng: np.random.Generator,
    *,
    horizon: int | None = None,
) -> Episode:
    """One trial of the policy ``theta`` (the paper's ``sample``): an :class:`Episode`."""
    return rollouts(env, policy, theta, 1, rng, horizon=horizon).episode(0)


class MonteCarloEstimate(NamedTuple):
    """Mean return of ``n`` fresh trials and its standard error."""

    mean: float
    se: float
    n: int


def monte_carlo_value(
    env: gym.Env[Any, Any] | TabularPOMDP,
    policy: FiniteStateController,
    theta: ArrayLike,
    n: int,
    rng: np.random.Generator,
    *,
    horizon: int | None = None,
) -> MonteCarloEstimate:
    """Value of ``theta`` by ``n`` new trials: for environments without a model."""
    if int(n) != n or n < 2:
        raise ValueError(f"n must be an integer >= 2 for a standard error, got {n!r}")
    returns = rollouts(env, policy, theta, int(n), rng, horizon=horizon).returns
    return MonteCarloEstimate(
        float(returns.mean()), float(returns.std(ddof=1) / np.sqrt(returns.size)), int(n)
    )
