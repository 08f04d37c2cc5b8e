r"""Exact expected return of a controller on a tabular model (DESIGN §5).

The joint distribution over (state s, memory m, current observation o) is
propagated through the product chain. The observation is part of the chain
state because it depends on the last action and the arrival state. One step
costs :math:`O(|S|^2 |A| |M|^2 |O|)`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from scarce.envs.model import TabularPOMDP, check_distribution

__all__ = ["exact_value", "value_curve"]

FloatArray = NDArray[np.float64]


def _check_table(model: TabularPOMDP, probabilities: ArrayLike) -> FloatArray:
    pi = np.asarray(probabilities, dtype=np.float64)
    n_o, n_a = model.n_observations, model.n_actions
    if pi.ndim == 2 and pi.shape == (n_o, n_a):
        pi = pi.reshape(1, n_o, n_a, 1)
    if pi.ndim != 4 or pi.shape[1:3] != (n_o, n_a) or pi.shape[0] != pi.shape[3]:
        raise ValueError(
            f"probabilities must have shape (M, {n_o}, {n_a}, M) — (memory, observation, "
            f"action, next memory) for this model — got {pi.shape}"
        )
    m = pi.shape[0]
    check_distribution("probabilities", pi.reshape(m, n_o, n_a * m), tolerance=1e-9)
    return pi


def _initial(model: TabularPOMDP, n_memory: int) -> FloatArray:
    d = np.zeros((model.n_states, n_memory, model.n_observations))
    d[:, 0, :] = model.start[:, None] * model.initial_observations
    return d


def value_curve(model: TabularPOMDP, probabilities: ArrayLike, horizon: int) -> FloatArray:
    r"""Expected discounted return accumulated after each step, shape ``(horizon,)``.

    Entry ``t`` is :math:`\mathbb{E} \sum_{u \le t} \gamma^u r_u`; the last entry is
    the ``horizon``-step value.
    """
    pi = _check_table(model, probabilities)
    if int(horizon) != horizon or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    reward_sa = np.ascontiguousarray(model.expected_rewards().T)  # (S, A)
    to = _transition_observation(model)
    d0 = _initial(model, pi.shape[0])
    return _curve_kernel(d0, np.ascontiguousarray(pi), reward_sa, to, model.discount, int(horizon))


@njit(cache=True)
def _curve_kernel(
    d0: FloatArray,
    pi: FloatArray,
    reward_sa: FloatArray,
    to: FloatArray,
    discount: float,
    horizon: int,
) -> FloatArray:  # pragma: no cover - compiled
    """Forward pass of the (s, m, o) chain; ``d0`` (S, M, O), ``to`` (A, S, S·O)."""
    n_s, n_m, n_o = d0.shape
    n_a = pi.shape[2]
    d = d0.copy()
    q = np.empty((n_s, n_a, n_m))
    out = np.empty(horizon)
    total = 0.0
    scale = 1.0
    for t in range(horizon):
        # q[s, a, n] = P(state s, action a, next memory n) at step t
        q[:] = 0.0
        for s in range(n_s):
            for m in range(n_m):
                for o in range(n_o):
                    w = d[s, m, o]
                    if w == 0.0:
                        continue
                    for a in range(n_a):
                        for n in range(n_m):
                            q[s, a, n] += w * pi[m, o, a, n]
        step = 0.0
        for s in range(n_s):
            for a in range(n_a):
                acc = 0.0
                for n in range(n_m):
                    acc += q[s, a, n]
                step += acc * reward_sa[s, a]
        total += scale * step
        out[t] = total
        d[:] = 0.0
        for s in range(n_s):
            for a in range(n_a):
                for n in range(n_m):
                    w = q[s, a, n]
                    if w == 0.0:
                        continue
                    for s2 in range(n_s):
                        for o2 in range(n_o):
                            d[s2, n, o2] += w * to[a, s, s2 * n_o + o2]
        scale *= discount
    return out


def _transition_observation(model: TabularPOMDP) -> FloatArray:
    """``TO[a, s, (s', o')]`` = T(s'|s, a) O(o'|a, s'), shape ``(A, S, S·O)``."""
    to = model.transitions[:, :, :, None] * model.observations[:, None, :, :]
    return to.reshape(model.n_actions, model.n_states, model.n_states * model.n_observations)


def exact_value(model: TabularPOMDP, probabilities: ArrayLike, horizon: int | None = None) -> float:
    r"""Expected return of the controller ``probabilities`` on ``model``.

    ``probabilities`` is the table :math:`\pi(a, m' \mid m, o)` of shape
    ``(M, O, A, M)`` (as from ``policy.probabilities(theta)``); a reactive
    ``(O, A)`` table is accepted too. Memory starts in state 0.

    * ``horizon`` given: the ``horizon``-step return, discounted by ``model.discount``.
    * ``horizon=None`` and ``model.discount < 1``: the infinite-horizon discounted
      value, by one linear solve over (state, memory, observation).
    * ``horizon=None`` and discount 1: ``model.horizon`` steps (error if None).
    """
    pi = _check_table(model, probabilities)
    if horizon is not None:
        return float(value_curve(model, pi, horizon)[-1])
    if model.discount < 1.0:
        return _infinite_horizon(model, pi)
    if model.horizon is None:
        raise ValueError(
            "the model is undiscounted and has no horizon: its value is undefined; pass horizon=H"
        )
    return float(value_curve(model, pi, model.horizon)[-1])


def _infinite_horizon(model: TabularPOMDP, pi: FloatArray) -> float:
    n_s, n_o = model.n_states, model.n_observations
    n_m = pi.shape[0]
    reward_as = model.expected_rewards()
    # r[s, m, o] = sum_{a, m'} pi[m, o, a, m'] ER[a, s]
    r = np.einsum("moan,as->smo", pi, reward_as)
    # P[s, m, o, s', m', o'] = sum_a pi[m,o,a,m'] T[a,s,s'] O[a,s',o']
    p = np.einsum("moan,ast,atp->smotnp", pi, model.transitions, model.observations)
    size = n_s * n_m * n_o
    a_mat = np.eye(size) - model.discount * p.reshape(size, size)
    v = np.linalg.solve(a_mat, r.reshape(size))
    return float(_initial(model, n_m).reshape(size) @ v)
