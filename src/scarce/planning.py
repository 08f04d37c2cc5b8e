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

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import Bounds, minimize
from threadpoolctl import threadpool_limits

from scarce._types import FloatArray
from scarce._validate import check_non_negative_int, check_positive, check_positive_int
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import check_policy_fits
from scarce.exact import Chain, _check_table, _initial, exact_value
from scarce.policies.fsc import FiniteStateController
from scarce.policies.likelihood import logits_gradient

__all__ = [
    "Optimum",
    "deterministic_table",
    "exact_optimum",
    "exact_value_and_gradient",
    "history_action_values",
    "local_search",
]


class Optimum(NamedTuple):
    """Result of :func:`exact_optimum`: the best parameters found and their exact value.

    ``values``: the value reached from each start, shape ``(starts,)``;
    ``starts``: what each start was (``uniform``, ``random``, ``near-uniform`` or
    ``local-search``:
    a deterministic controller at a local optimum of one-rule changes);
    ``agreed``: how many starts ended within ``1e-6 · max(1, |value|)`` of the
    best — a check on the ceiling, not a proof; ``horizon``: the horizon planned
    for (None: infinite, discounted).
    """

    theta: FloatArray
    value: float
    values: FloatArray
    starts: tuple[str, ...]
    agreed: int
    horizon: int | None


def _check_horizon(model: TabularPOMDP, horizon: int | None) -> int | None:
    """The finite horizon to plan for, or None for the infinite-horizon discounted value."""
    if horizon is not None:
        check_positive_int("horizon", horizon)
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
    check_policy_fits(policy, model, "the model")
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
    return value, logits_gradient(policy, log_pi, xi)


#: Logit scale of the near-uniform random starts (paint's optimum is found from 16 % of
#: them against 3 % of full-scale random starts; 4x3's needs full-scale or local-search ones).
NEAR_UNIFORM = 0.3


@njit(cache=True)
def _history_q(obs, act, lengths, pi, g_t, start, init_obs, trans, emit, q):  # type: ignore[no-untyped-def]
    """q[i, s, a] of :func:`history_action_values`: the (state, memory) belief of each
    history filtered forward, and the action values G_s averaged over it."""
    n = obs.shape[0]
    n_s, n_m, n_a = g_t.shape[1], pi.shape[0], pi.shape[2]
    b = np.empty((n_s, n_m))
    nb = np.empty((n_s, n_m))
    u = np.empty((n_s, n_m))
    for i in range(n):
        length = lengths[i]
        if length == 0:
            continue
        z = 0.0
        for x in range(n_s):
            for m in range(n_m):
                b[x, m] = start[x] * init_obs[x, obs[i, 0]] if m == 0 else 0.0
                z += b[x, m]
        if z <= 0.0:
            continue
        for x in range(n_s):
            b[x, 0] /= z
        for s in range(length):
            o = obs[i, s]
            for a in range(n_a):
                num, den = 0.0, 0.0
                for x in range(n_s):
                    for m in range(n_m):
                        bx = b[x, m]
                        if bx == 0.0:
                            continue
                        for k in range(n_m):
                            p = bx * pi[m, o, a, k]
                            num += p * g_t[s, x, a, k]
                            den += p
                q[i, s, a] = num / den if den > 0.0 else 0.0
            if s + 1 >= length:
                break
            a, o2 = act[i, s], obs[i, s + 1]  # act a_s, see o_{s+1}
            for x in range(n_s):  # u[x, k] = sum_m b[x, m] pi(a, k | m, o)
                for k in range(n_m):
                    acc = 0.0
                    for m in range(n_m):
                        acc += b[x, m] * pi[m, o, a, k]
                    u[x, k] = acc
            z = 0.0
            for y in range(n_s):
                e = emit[a, y, o2]
                for k in range(n_m):
                    acc = 0.0
                    if e > 0.0:
                        for x in range(n_s):
                            acc += u[x, k] * trans[a, x, y]
                    nb[y, k] = acc * e
                    z += nb[y, k]
            if z <= 0.0:  # the model cannot explain the history: keep the last belief
                continue
            for y in range(n_s):
                for k in range(n_m):
                    b[y, k] = nb[y, k] / z


def history_action_values(
    model: TabularPOMDP,
    probabilities: ArrayLike,
    observations: ArrayLike,
    actions: ArrayLike,
    lengths: ArrayLike,
    horizon: int | None = None,
) -> FloatArray:
    r"""The controller's action values after each step's history, in ``model``: ``(N, T, A)``.

    .. math:: Q_{i,s}(a) = \mathbb E_\pi\Big[\sum_{k \ge s} \gamma^{k-s} r_k \Bigm|
              o_{i,0:s}, a_{i,0:s-1}, a_s = a\Big],

    the expectation over the model's state and the controller's memory (both
    filtered from the history, the memory under π's own choices) and over
    what follows under π, for the ``horizon - s`` steps left (``horizon``:
    ``model.horizon``, else the longest length). ``probabilities`` is
    :math:`\pi(a, m' \mid m, o)` ``(M, O, A, M)``; ``observations`` and
    ``actions`` ``(N, T)`` as in :class:`~scarce.experience.Experience`,
    ``lengths`` ``(N,)``; 0 past each length. This is ``pdwis-dr``'s control
    variate when the model is fitted to the trials (:mod:`scarce.fitting`).
    """
    pi = _check_table(model, probabilities)
    obs = np.asarray(observations, dtype=np.int64)
    act = np.asarray(actions, dtype=np.int64)
    n_len = np.asarray(lengths, dtype=np.int64)
    if obs.ndim != 2 or act.shape != obs.shape or n_len.shape != (obs.shape[0],):
        raise ValueError(
            f"observations and actions must share a shape (N, T) and lengths be (N,); got "
            f"{obs.shape}, {act.shape}, {n_len.shape}"
        )
    n, t_max = obs.shape
    n_m, n_a = pi.shape[0], pi.shape[2]
    steps = max(int(horizon or model.horizon or t_max), t_max)
    chain = Chain(model, pi)
    g_t = np.empty((t_max, model.n_states, n_a, n_m))  # G_s(x, a, m'), s < T
    v = np.zeros(chain.shape)
    for t in range(steps - 1, -1, -1):
        g = chain.q_values(v)
        if t < t_max:
            g_t[t] = g
        v = chain.average(g)
    q = np.zeros((n, t_max, n_a))
    _history_q(
        np.ascontiguousarray(obs), np.ascontiguousarray(act), n_len, pi, g_t,
        np.asarray(model.start, dtype=np.float64), np.asarray(model.initial_observations),
        np.ascontiguousarray(model.dense_transitions()), np.asarray(model.observations), q,
    )  # fmt: skip
    return q


def deterministic_table(policy: FiniteStateController, choice: ArrayLike) -> FloatArray:
    """The table (M, O, A, M) of the deterministic controller ``choice[m, o] = a·M + m'``.

    ``choice``: integers in ``[0, A·M)``, shape ``(M, O)`` (as :func:`local_search`
    returns); the table is what :func:`scarce.exact_value` takes.
    """
    choice = np.asarray(choice)
    shape = (policy.n_memory, policy.n_obs)
    if choice.shape != shape or not np.issubdtype(choice.dtype, np.integer):
        raise ValueError(
            f"choice must be integers of shape {shape}, got {choice.dtype} {choice.shape}"
        )
    if choice.size and (choice.min() < 0 or choice.max() >= policy.n_choices):
        raise ValueError(
            f"choice must lie in [0, {policy.n_choices}) (action·M + next memory), "
            f"got values in [{choice.min()}, {choice.max()}]"
        )
    rows = np.zeros((policy.n_memory, policy.n_obs, policy.n_choices))
    np.put_along_axis(rows, choice[:, :, None], 1.0, axis=-1)
    return rows.reshape(policy.n_memory, policy.n_obs, policy.n_actions, policy.n_memory)


def local_search(
    model: TabularPOMDP,
    policy: FiniteStateController,
    rng: np.random.Generator,
    horizon: int | None = None,
    max_steps: int = 100,
) -> tuple[NDArray[np.int64], float]:
    """A deterministic controller no single-rule change improves, from a random one.

    Steepest ascent over ``choice[m, o]`` (one decision rule changed at a time,
    exact values), from a uniformly drawn deterministic controller. Returns the
    choices (M, O) and their exact value.
    """
    n_m, n_o, n_k = policy.n_memory, policy.n_obs, policy.n_choices
    choice = rng.integers(0, n_k, size=(n_m, n_o))

    def value(c: NDArray[np.int64]) -> float:
        return exact_value(model, deterministic_table(policy, c), horizon)

    best = value(choice)
    for _ in range(max_steps):
        top, move = best, None
        for m in range(n_m):
            for o in range(n_o):
                for k in range(n_k):
                    if k == choice[m, o]:
                        continue
                    trial = choice.copy()
                    trial[m, o] = k
                    v = value(trial)
                    if v > top + 1e-12 * max(1.0, abs(top)):
                        top, move = v, (m, o, k)
        if move is None:
            break
        choice[move[0], move[1]] = move[2]
        best = top
    return choice, best


def exact_optimum(
    model: TabularPOMDP,
    policy: FiniteStateController,
    *,
    horizon: int | None = None,
    restarts: int = 30,
    local_starts: int | None = None,
    seed: int | np.random.Generator = 0,
    max_iter: int = 500,
    logit_bound: float = 20.0,
) -> Optimum:
    """The best controller of ``policy``'s class on ``model``, by multi-start gradient ascent.

    L-BFGS-B on the logits (boxed to ``±logit_bound``) from the uniform policy,
    ``restarts - 1`` random policies (:meth:`~FiniteStateController.random_params`),
    ``restarts`` near-uniform ones (those logits times :data:`NEAR_UNIFORM`) and
    ``local_starts`` (default ``restarts // 2``, at least 1; 0 for none)
    deterministic controllers found by :func:`local_search`, softened so that the
    gradient can leave them; the best exact value wins. A local method: the more starts agree
    (:attr:`Optimum.agreed`), the likelier the global optimum, never certain.
    ``horizon`` as in :func:`scarce.exact_value`.
    """
    check_positive_int("restarts", restarts)
    n_local = max(1, restarts // 2) if local_starts is None else local_starts
    check_non_negative_int("local_starts", n_local)
    check_positive_int("max_iter", max_iter)
    check_positive("logit_bound", logit_bound)
    h = _check_horizon(model, horizon)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    # BLAS threads make each small solve and L-BFGS step ~10x slower (measured on 4x3)
    with threadpool_limits(limits=1, user_api="blas"):
        return _optimum(model, policy, h, restarts, int(n_local), rng, max_iter, logit_bound)


def _optimum(
    model: TabularPOMDP,
    policy: FiniteStateController,
    horizon: int | None,
    restarts: int,
    n_local: int,
    rng: np.random.Generator,
    max_iter: int,
    logit_bound: float,
) -> Optimum:
    h = horizon
    starts = [policy.uniform_params()] + [policy.random_params(rng) for _ in range(restarts - 1)]
    # break the symmetry of the uniform start (its memory gradient is zero)
    starts[0] = starts[0] + 1e-3 * rng.standard_normal(policy.n_params)
    starts += [NEAR_UNIFORM * policy.random_params(rng) for _ in range(restarts)]
    kinds = ["uniform"] + ["random"] * (restarts - 1) + ["near-uniform"] * restarts
    seen: set[bytes] = set()
    for _ in range(n_local):
        choice, _ = local_search(model, policy, rng, h)
        if choice.tobytes() in seen:
            continue
        seen.add(choice.tobytes())
        soft = 0.9 * deterministic_table(policy, choice) + 0.1 / policy.n_choices
        floor = policy.min_probability
        starts.append(policy.params((1 - policy.floor) * soft + floor))
        kinds.append("local-search")

    tight = {"ftol": 1e-12, "gtol": 1e-9}
    best_theta, values = climb(model, policy, starts, horizon, logit_bound, max_iter, tight)
    best_value = float(values.max())
    agreed = int(np.sum(values >= best_value - 1e-6 * max(1.0, abs(best_value))))
    return Optimum(best_theta, best_value, values, tuple(kinds), agreed, h)


#: Share of ``max_iter`` each annealing stage of :func:`climb` may take.
ANNEAL_SHARE = 0.4


def climb(
    model: TabularPOMDP,
    policy: FiniteStateController,
    starts: Sequence[FloatArray],
    horizon: int | None,
    logit_bound: float,
    max_iter: int,
    options: Mapping[str, float] | None = None,
    anneal: Sequence[float] = (),
) -> tuple[FloatArray, FloatArray]:
    r"""L-BFGS-B on the exact value from each of ``starts`` (clipped to ±``logit_bound``),
    ``max_iter`` iterations each (scipy's ``options`` besides): the best end, shape ``(P,)``,
    and the value each start reached, shape ``(len(starts),)``.

    ``anneal``: L2 weights :math:`\lambda_1 > \lambda_2 > \dots`; each start first climbs
    :math:`V(\theta) - \lambda_k \lVert\theta\rVert^2` for each in turn (``ANNEAL_SHARE``
    of ``max_iter`` iterations each), then V itself — a homotopy from soft controllers that
    passes by the narrow hills of V: on the true 4x3 model 10 of 10 starts at 0.3 times a
    random FSC-2 end on the optimum's hill with (0.03, 0.01, 0.003), none without."""

    def objective(x: FloatArray, weight: float = 0.0) -> tuple[float, FloatArray]:
        value, grad = exact_value_and_gradient(model, policy, x, horizon)
        if weight:
            return -(value - weight * float(x @ x)), -(grad - 2.0 * weight * x)
        return -value, -grad

    bounds = Bounds(np.full(policy.n_params, -logit_bound), np.full(policy.n_params, logit_bound))
    best_theta, best_value = starts[0], -np.inf
    values = np.empty(len(starts))
    stage = max(1, int(ANNEAL_SHARE * max_iter))
    # (weight, iterations) of each climb in turn: the annealed ones, then V itself
    stages = [(float(w), stage) for w in anneal] + [(0.0, int(max_iter))]
    for k, x0 in enumerate(starts):
        x = np.clip(x0, -logit_bound, logit_bound)
        for weight, iterations in stages:
            res = minimize(
                objective,
                x,
                args=(weight,),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": iterations, **(options or {})},
            )
            x = res.x
        values[k] = -float(res.fun)
        if values[k] > best_value:
            best_theta, best_value = np.asarray(res.x, dtype=np.float64), values[k]
    return np.asarray(best_theta, dtype=np.float64), values
