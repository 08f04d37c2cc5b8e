r"""A POMDP fitted to trials: an input-output hidden Markov model learned by EM.

The model has ``n_states`` hidden states that need not be the problem's: a
start distribution, a first-observation distribution ``(S, O)``, transitions
``T[a, s, s']``, observations ``O[a, s', o]`` (what is seen after acting *a*
and arriving in *s'*), and the reward as a Gaussian emission with mean
``R[a, s, s']`` and one variance. :func:`fit_model` runs Baum-Welch with the
actions as inputs (Bengio & Frasconi 1995) — the scaled forward-backward pass,
then the expected counts — with a small pseudo-count on every table so no row
is empty. EM never lowers the trials' likelihood (``tests/test_fitting.py``).

The fitted model is not learned *from* (an optimiser would exploit its errors:
``benchmarks/model_pilot.py``): it serves as the doubly-robust control variate
of ``pdwis-dr`` (``Proxy(..., control=ModelControl())``), whose weights keep the
estimate honest however wrong the model is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from scarce._types import FloatArray
from scarce._validate import check_positive_int
from scarce.envs.model import TabularPOMDP
from scarce.experience import Experience

__all__ = ["FittedModel", "ModelControl", "fit_model"]

#: Pseudo-count added to every probability table's expected counts.
PSEUDO = 1e-3


@dataclass(frozen=True)
class ModelControl:
    """``pdwis-dr``'s control variate from a model fitted to the stored trials.

    ``states``: hidden states of the fitted model; ``first_iterations`` EM
    steps on the first fit, ``iterations`` on each refit (warm-started from
    the last fit when trials are added); ``seed``: the random start of the
    first fit; ``weight``: β, the control variate's coefficient (the table's
    is ½).
    """

    states: int = 8
    iterations: int = 5
    first_iterations: int = 20
    seed: int = 0
    weight: float = 1.0

    def __post_init__(self) -> None:
        check_positive_int("states", self.states)
        check_positive_int("iterations", self.iterations)
        check_positive_int("first_iterations", self.first_iterations)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"seed must be an int, got {self.seed!r}")
        if not 0.0 <= self.weight <= 1.0:
            raise ValueError(f"weight must be in [0, 1], got {self.weight!r}")


class FittedModel(NamedTuple):
    """Result of :func:`fit_model`.

    ``model``: the fitted POMDP (``discount`` the trials', ``horizon`` their
    longest length; rewards the same for every next observation);
    ``reward_variance``: the Gaussian reward emission's variance;
    ``log_likelihood``: the trials' log-likelihood under the model as it was
    before the last M step (the reward as a density).
    """

    model: TabularPOMDP
    reward_variance: float
    log_likelihood: float


def _random_start(
    n_states: int, n_obs: int, n_actions: int, rng: np.random.Generator, scale: float
) -> tuple[FloatArray, ...]:
    s, a, o = n_states, n_actions, n_obs
    return (
        rng.dirichlet(np.ones(s)),
        rng.dirichlet(np.ones(o), size=s),
        rng.dirichlet(np.ones(s), size=(a, s)),
        rng.dirichlet(np.ones(o), size=(a, s)),
        0.1 * scale * rng.standard_normal((a, s, s)),
        np.array(scale**2),
    )


def fit_model(
    experience: Experience,
    n_obs: int,
    n_actions: int,
    *,
    n_states: int = 8,
    iterations: int = 20,
    rng: np.random.Generator | None = None,
    start: FittedModel | None = None,
) -> FittedModel:
    r"""Fit an input-output HMM of ``n_states`` states to ``experience`` by ``iterations`` EM steps.

    Starts from ``start`` (a previous fit, e.g. on fewer trials) if given, else
    from random tables drawn with ``rng`` (required then). Observations must be
    in ``[0, n_obs)`` and actions in ``[0, n_actions)``.
    """
    check_positive_int("iterations", iterations)
    obs, act, rew, lengths = (
        experience.observations,
        experience.actions,
        experience.rewards,
        experience.lengths,
    )
    n, t_max = obs.shape
    if n == 0:
        raise ValueError("fit_model needs at least one trial")
    valid = np.arange(t_max)[None, :] < lengths[:, None]
    if obs[valid].max(initial=0) >= n_obs or act[valid].max(initial=0) >= n_actions:
        raise ValueError(
            f"the trials' observations or actions do not fit {n_obs} observations and "
            f"{n_actions} actions"
        )
    scale = float(np.ptp(rew[valid])) + 1.0 if valid.any() else 1.0
    if start is None:
        check_positive_int("n_states", n_states)
        if rng is None:
            raise ValueError("fit_model needs rng for its random start (or a previous fit)")
        tables = _random_start(n_states, n_obs, n_actions, rng, scale)
    else:
        m = start.model
        if m.n_observations != n_obs or m.n_actions != n_actions:
            raise ValueError("start was fitted for other observations or actions")
        n_states = m.n_states
        tables = (
            m.start,
            m.initial_observations,
            np.asarray(m.transitions),
            m.observations,
            m.rewards[..., 0],
            np.array(start.reward_variance),
        )
    first, first_obs, trans, emit_obs, reward, var = (np.array(x, dtype=np.float64) for x in tables)
    min_var = (0.02 * scale) ** 2 + 1e-12
    has_next = np.arange(t_max)[None, :] + 1 < lengths[:, None]
    a = np.maximum(act, 0)
    nxt = np.maximum(np.roll(obs, -1, axis=1), 0)
    o0 = np.maximum(obs[:, 0], 0)
    eye = np.eye(n_states)
    loglik = -np.inf
    for _ in range(iterations):
        emit = np.where(has_next[..., None], emit_obs[a, :, nxt], 1.0)  # (N, T, S')
        log_r = -0.5 * (rew[..., None, None] - reward[a]) ** 2 / var
        shift = log_r.max(axis=(2, 3), keepdims=True)  # per step: no underflow
        f = trans[a] * emit[:, :, None, :] * np.exp(log_r - shift) + 1e-200
        f = np.where(valid[..., None, None], f, eye)  # (N, T, S, S')
        alpha = np.empty((n, t_max + 1, n_states))
        c = np.empty((n, t_max + 1))
        x = first[None] * first_obs[:, o0].T
        c[:, 0] = x.sum(axis=1)
        alpha[:, 0] = x / c[:, :1]
        for t in range(t_max):
            x = np.einsum("ns,nsk->nk", alpha[:, t], f[:, t])
            c[:, t + 1] = x.sum(axis=1) + 1e-300
            alpha[:, t + 1] = x / c[:, t + 1 : t + 2]
        norm = 0.5 * np.log(2 * np.pi * var) * valid.sum()
        loglik = float(np.log(c).sum() + shift[..., 0, 0][valid].sum() - norm)
        beta = np.ones_like(alpha)
        for t in range(t_max - 1, -1, -1):
            beta[:, t] = np.einsum("nsk,nk->ns", f[:, t], beta[:, t + 1]) / c[:, t + 1 : t + 2]
        gamma = alpha * beta  # (N, T + 1, S)
        xi = alpha[:, :-1, :, None] * f * beta[:, 1:, None, :] / c[:, 1:, None, None]
        xi_v, a_v, r_v = xi[valid], a[valid], rew[valid]
        g0 = gamma[:, 0]
        first = (g0.sum(axis=0) + PSEUDO) / (g0.sum() + PSEUDO * n_states)
        counts0 = np.full((n_states, n_obs), PSEUDO)
        np.add.at(counts0.T, o0, g0)
        first_obs = counts0 / counts0.sum(axis=1, keepdims=True)
        counts = np.full((n_actions, n_states, n_states), PSEUDO)
        np.add.at(counts, a_v, xi_v)
        trans = counts / counts.sum(axis=2, keepdims=True)
        seen = np.full((n_actions, n_states, n_obs), PSEUDO)
        later = gamma[:, 1:][has_next]  # (K, S'): the state after each step with a next obs
        a_n, o_n = a[has_next], nxt[has_next]
        for s in range(n_states):
            np.add.at(seen[:, s, :], (a_n, o_n), later[:, s])
        emit_obs = seen / seen.sum(axis=2, keepdims=True)
        weight = np.full((n_actions, n_states, n_states), 1e-9)
        total = np.zeros_like(weight)
        np.add.at(weight, a_v, xi_v)
        np.add.at(total, a_v, xi_v * r_v[:, None, None])
        reward = total / weight
        err = (r_v[:, None, None] - reward[a_v]) ** 2 * xi_v
        var = np.array(max(float(err.sum()) / valid.sum(), min_var))
    model = TabularPOMDP(
        start=first,
        transitions=trans,
        observations=emit_obs,
        rewards=np.broadcast_to(reward[..., None], (*reward.shape, n_obs)).copy(),
        initial_observations=first_obs,
        discount=experience.discount,
        horizon=int(lengths.max()),
        name="fitted",
    )
    return FittedModel(model, float(var), loglik)
