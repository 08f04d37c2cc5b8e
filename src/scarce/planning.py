r"""Model-based planning: the best controller of a class, by gradient ascent on the exact value.

This is the ceiling every learning curve is measured against (issue 8). The
value of a controller is propagated through the chain over (state s, memory m,
observation o) as in :mod:`scarce.exact`; its gradient comes from the adjoint
(backward) recursion over the same chain, no autodiff:

.. math::
    G_t(s, a, m') = \bar r(a, s) + \gamma \sum_{s', o'} T(s' | s, a)\, O(o' | a, s')\,
                    v_{t+1}(s', m', o'), \qquad
    v_t(s, m, o) = \sum_{a, m'} \pi(a, m' | m, o)\, G_t(s, a, m'),

    \frac{\partial V}{\partial \pi(a, m' | m, o)}
        = \sum_t \gamma^t \sum_s d_t(s, m, o)\, G_t(s, a, m'),

with :math:`d_t` the forward occupancy and :math:`v_H = 0`. For the
infinite-horizon discounted value the sums over t become one linear solve
each way. L-BFGS on the logits from several starts gives :func:`exact_optimum`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import Bounds, minimize

from scarce.envs.model import TabularPOMDP
from scarce.exact import Chain, _initial
from scarce.policies.fsc import FiniteStateController
from scarce.policies.likelihood import _logits_gradient

__all__ = ["Optimum", "exact_optimum", "exact_value_and_gradient"]

FloatArray = NDArray[np.float64]


class Optimum(NamedTuple):
    """Result of :func:`exact_optimum`: the best parameters found and their exact value.

    ``values``: the value reached from each start, shape ``(restarts,)``.
    """

    theta: FloatArray
    value: float
    values: FloatArray


def _check_horizon(model: TabularPOMDP, horizon: int | None) -> int | None:
    """The finite horizon to plan for, or None for the infinite-horizon discounted value."""
    if horizon is not None:
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        return int(horizon)
    if model.discount < 1.0:
        return None
    if model.horizon is None:
        raise ValueError(
            "the model is undiscounted and has no horizon: its value is undefined; pass horizon=H"
        )
    return int(model.horizon)


def exact_value_and_gradient(
    model: TabularPOMDP,
    policy: FiniteStateController,
    theta: ArrayLike,
    horizon: int | None = None,
) -> tuple[float, FloatArray]:
    r"""Exact value of ``theta`` and its gradient with respect to ``theta`` (shape ``(P,)``).

    ``horizon`` as in :func:`scarce.exact_value`: H steps if given, else the
    infinite-horizon discounted value (discount < 1) or ``model.horizon`` steps.
    """
    if (policy.n_obs, policy.n_actions) != (model.n_observations, model.n_actions):
        raise ValueError(
            f"policy sizes (O={policy.n_obs}, A={policy.n_actions}) do not match the model "
            f"(O={model.n_observations}, A={model.n_actions})"
        )
    theta = policy.check_theta(theta)
    log_pi = policy._log_probabilities(theta)
    pi = np.exp(log_pi)  # (M, O, A, M')
    h = _check_horizon(model, horizon)
    n_s, n_o, n_m = model.n_states, model.n_observations, policy.n_memory
    chain = Chain(model, pi)
    d0 = _initial(model, n_m)  # (S, M, O)

    def dpi_of(occupancy: FloatArray, g: FloatArray) -> FloatArray:
        # dV/dπ[m, o, a, m'] = Σ_s occupancy[s, m, o] G[s, a, m']
        return (occupancy.reshape(n_s, n_m * n_o).T @ g.reshape(n_s, -1)).reshape(pi.shape)

    if h is None:
        v = chain.solve(chain.rewards())
        u = chain.solve(d0, transpose=True)  # discounted occupancy
        value = float(np.sum(d0 * v))
        dpi = dpi_of(u, chain.q_values(v))
    else:
        occ = np.empty((h, n_s, n_m, n_o))
        d = d0
        for t in range(h):
            occ[t] = d
            d = chain.forward(d)
        v = np.zeros((n_s, n_m, n_o))
        dpi = np.zeros_like(pi)
        scale = model.discount ** np.arange(h)
        for t in range(h - 1, -1, -1):
            g = chain.q_values(v)
            dpi += scale[t] * dpi_of(occ[t], g)
            v = chain.average(g)
        value = float(np.sum(d0 * v))
    xi = (pi * dpi).reshape(policy.shape)
    return value, _logits_gradient(policy, log_pi, xi)


def exact_optimum(
    model: TabularPOMDP,
    policy: FiniteStateController,
    *,
    horizon: int | None = None,
    restarts: int = 10,
    seed: int | np.random.Generator = 0,
    max_iter: int = 500,
    logit_bound: float = 20.0,
) -> Optimum:
    """The best controller of ``policy``'s class on ``model``, by multi-start gradient ascent.

    L-BFGS-B on the logits (boxed to ``±logit_bound``) from the uniform policy
    and ``restarts - 1`` random policies (:meth:`~FiniteStateController.random_params`);
    the best exact value wins. A local method: more restarts make finding the
    global optimum likelier, never certain. ``horizon`` as in :func:`scarce.exact_value`.
    """
    if int(restarts) != restarts or restarts < 1:
        raise ValueError(f"restarts must be a positive integer, got {restarts!r}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    if not logit_bound > 0:
        raise ValueError(f"logit_bound must be > 0, got {logit_bound!r}")
    _check_horizon(model, horizon)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    starts = [policy.uniform_params()] + [policy.random_params(rng) for _ in range(restarts - 1)]
    # break the symmetry of the uniform start (its memory gradient is zero)
    starts[0] = starts[0] + 1e-3 * rng.standard_normal(policy.n_params)

    def objective(x: FloatArray) -> tuple[float, FloatArray]:
        value, grad = exact_value_and_gradient(model, policy, x, horizon)
        return -value, -grad

    bounds = Bounds(np.full(policy.n_params, -logit_bound), np.full(policy.n_params, logit_bound))
    best_theta, best_value = starts[0], -np.inf
    values = np.empty(len(starts))
    for k, x0 in enumerate(starts):
        res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": int(max_iter), "ftol": 1e-12, "gtol": 1e-9})  # fmt: skip
        values[k] = -float(res.fun)
        if values[k] > best_value:
            best_theta, best_value = np.asarray(res.x, dtype=np.float64), values[k]
    return Optimum(best_theta, float(best_value), values)
