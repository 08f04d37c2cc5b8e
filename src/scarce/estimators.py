r"""Likelihood-ratio estimators as pure functions of log weights (paper §2.2, DESIGN §2).

Every function takes log importance weights :math:`\ell_i = \log\Phi(h_i|\theta) -
\log\Phi'_i` (never the weights themselves: with T = 100 the likelihoods reach
1e-60) and returns an :class:`EstimatorOutput`: the value, the coefficients
``coef`` such that the gradient is :math:`\sum_i c_i \nabla_\theta \ell_i`
(per step for the per-decision estimators, where :math:`\ell_{i,t}` is the
prefix log weight), and the effective sample size. All shift by the largest
log weight before exponentiating.

* IS: :math:`\hat V = \frac1N \sum_i R_i w_i`.
* WIS: :math:`\hat V = \sum_i R_i w_i / \sum_i w_i`, gradient
  :math:`\sum_i w_i (R_i - \hat V)\nabla\ell_i / \sum_i w_i` (paper Table ``evaluate``).
* PDIS: :math:`\hat V = \frac1N \sum_i \sum_t \gamma^t r_{i,t} w_{i,t}` with prefix weights.
* PDWIS: :math:`\hat V = \sum_t \sum_i \gamma^t r_{i,t} w_{i,t} / \sum_i w_{i,t}`.
* PDWIS-floor: PDWIS with each step's normaliser at least N and the missing
  mass at the stored trials' mean reward of that step,
  :math:`\hat V = \sum_t \bar r_t + \sum_i w_{i,t}(\gamma^t r_{i,t} - \bar r_t)
  / \max(\sum_i w_{i,t}, N)`. PDWIS trusts a step whose weights are all
  tiny as fully as a well-supported one, so an optimiser finds policies
  whose late steps rest on one lucky trial; the floor makes such a step
  fall back to the data's average.
* PDWIS-DR: PDWIS with a control variate (weighted doubly robust, Thomas &
  Brunskill 2016), :math:`\hat V = \sum_t \sum_i [\bar w_{i,t-1} \gamma^t \beta V_{i,t} +
  \bar w_{i,t}(\gamma^t r_{i,t} - \gamma^t \beta \hat Q(o_{i,t}, a_{i,t}))]` with
  :math:`\bar w` the per-step normalised weights (:math:`\bar w_{i,-1} = 1/N`),
  :math:`\hat Q(o, a)` the stored trials' mean discounted return after (o, a),
  :math:`V_{i,t}` its mean under θ's own choice at step t and β = 1/2. It needs
  the policy (:class:`scarce.Proxy` computes it; :func:`estimate` cannot).
* ESS: :math:`(\sum w)^2 / \sum w^2`.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from scarce._types import FloatArray

__all__ = [
    "ESTIMATORS",
    "MIN_RELIABLE_ESS",
    "EstimatorName",
    "EstimatorOutput",
    "effective_sample_size",
    "estimate",
    "floored_per_decision_importance_sampling",
    "importance_sampling",
    "log_mixture_denominator",
    "per_decision_importance_sampling",
    "reliability_warnings",
    "standard_error",
    "step_weights",
    "weighted_importance_sampling",
    "weighted_per_decision_importance_sampling",
]

#: The estimators by name (see :data:`SPECS`).
EstimatorName = Literal["is", "wis", "pdis", "pdwis", "pdwis-floor", "pdwis-dr"]


class EstimatorSpec(NamedTuple):
    """What an estimator is: its ``name``, whether it normalises its weights
    (``weighted``), whether it weights each reward by its prefix (``per_decision``),
    whether a step's normaliser is floored at N (``floor``) and the weight β of
    its doubly-robust control variate (``control``, 0 for none)."""

    name: EstimatorName
    weighted: bool
    per_decision: bool
    floor: bool = False
    control: float = 0.0


#: Every estimator by name: the one place that says what each is.
SPECS: dict[str, EstimatorSpec] = {
    "is": EstimatorSpec("is", weighted=False, per_decision=False),
    "wis": EstimatorSpec("wis", weighted=True, per_decision=False),
    "pdis": EstimatorSpec("pdis", weighted=False, per_decision=True),
    "pdwis": EstimatorSpec("pdwis", weighted=True, per_decision=True),
    "pdwis-floor": EstimatorSpec("pdwis-floor", weighted=True, per_decision=True, floor=True),
    "pdwis-dr": EstimatorSpec("pdwis-dr", weighted=True, per_decision=True, control=0.5),
}
ESTIMATORS: tuple[str, ...] = tuple(SPECS)
PER_DECISION: frozenset[str] = frozenset(k for k, s in SPECS.items() if s.per_decision)


class EstimatorOutput(NamedTuple):
    """Value, gradient coefficients on the log weights, and effective sample size."""

    value: float
    coef: FloatArray
    ess: float


def spec(name: str) -> EstimatorSpec:
    """The :class:`EstimatorSpec` of ``name``, else a ``ValueError`` listing the estimators."""
    found = SPECS.get(name)
    if found is None:
        raise ValueError(f"unknown estimator {name!r}; choose one of {', '.join(ESTIMATORS)}")
    return found


def check_estimator(name: str) -> EstimatorName:
    """``name`` if it is a known estimator, else a ``ValueError`` listing them."""
    return spec(name).name


#: Below this effective sample size an estimate is flagged as unreliable.
MIN_RELIABLE_ESS = 5.0


def reliability_warnings(
    ess: float, *, min_ess: float = MIN_RELIABLE_ESS, remedy: str | None = None
) -> tuple[str, ...]:
    """Warnings for an estimate whose importance weights rest on too few effective trials.

    Empty when ``ess >= min_ess``; otherwise one message with the remedy
    (paper §6: the estimate's variance is the open problem; WIS is then close
    to the return of the one or two trajectories the policy reproduces).
    ``remedy`` replaces the default advice ("sample more, use --lcb, or a
    per-decision estimator") where part of it does not apply.
    """
    if ess >= min_ess:
        return ()
    advice = "sample more, use --lcb, or a per-decision estimator" if remedy is None else remedy
    return (
        f"the estimate rests on ESS {ess:.1f} < {min_ess:g} effective trials: it is close to "
        "the return of the few trajectories this policy reproduces and may be far from its "
        f"value; {advice}",
    )


def log_mixture_denominator(log_lik: ArrayLike) -> FloatArray:
    r""":math:`\log \frac1J \sum_j \Phi(h_i|\theta_j)` from ``log_lik[i, j]`` (shape ``(N, J)``).

    The balance-heuristic denominator: the mixture of all behaviour policies.
    """
    x = np.asarray(log_lik, dtype=np.float64)
    top = x.max(axis=1, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return (top[:, 0] + np.log(np.exp(x - top).sum(axis=1))) - np.log(x.shape[1])


def _shifted(log_w: FloatArray, axis: int | None = None) -> tuple[FloatArray, FloatArray]:
    """``(exp(log_w - max), max)`` with the max taken over ``axis`` (0 if all -inf)."""
    top = np.max(log_w, axis=axis, keepdims=True) if log_w.size else np.zeros((1,) * log_w.ndim)
    top = np.where(np.isfinite(top), top, 0.0)
    return np.exp(log_w - top), top


def _check(log_w: ArrayLike, values: ArrayLike, ndim: int) -> tuple[FloatArray, FloatArray]:
    lw = np.asarray(log_w, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if lw.ndim != ndim or lw.shape != v.shape:
        kind = "(N,)" if ndim == 1 else "(N, T)"
        raise ValueError(
            f"log weights and returns must both have shape {kind}; got {lw.shape} and {v.shape}"
        )
    if not np.all(lw < np.inf):  # catches NaN and +inf in one pass
        raise ValueError("log weights must be finite or -inf (zero weight)")
    return lw, v


def effective_sample_size(log_w: ArrayLike) -> float:
    r"""Kish's effective sample size :math:`(\sum_i w_i)^2 / \sum_i w_i^2`.

    Zero when every weight is zero.
    """
    lw = np.asarray(log_w, dtype=np.float64).reshape(-1)
    if lw.size == 0:
        return 0.0
    w, _ = _shifted(lw)
    s2 = float(np.sum(w * w))
    return float(np.sum(w)) ** 2 / s2 if s2 > 0 else 0.0


def importance_sampling(log_w: ArrayLike, returns: ArrayLike) -> EstimatorOutput:
    r"""IS: :math:`\frac1N\sum_i R_i w_i`; ``coef[i]`` = :math:`R_i w_i / N`. Unbiased."""
    lw, r = _check(log_w, returns, 1)
    n = lw.shape[0]
    if n == 0:
        return EstimatorOutput(0.0, np.zeros(0), 0.0)
    w, top = _shifted(lw)
    scale = np.exp(top[0])
    coef = r * w * (scale / n)
    return EstimatorOutput(float(coef.sum()), coef, effective_sample_size(lw))


def weighted_importance_sampling(log_w: ArrayLike, returns: ArrayLike) -> EstimatorOutput:
    r"""WIS: :math:`\sum_i R_i w_i / \sum_i w_i`.

    ``coef[i]`` = :math:`w_i (R_i - \hat V)/\sum_j w_j` (paper Table ``evaluate``).
    """
    lw, r = _check(log_w, returns, 1)
    if lw.shape[0] == 0:
        return EstimatorOutput(0.0, np.zeros(0), 0.0)
    w, _ = _shifted(lw)
    total = w.sum()
    if total <= 0:
        return EstimatorOutput(0.0, np.zeros_like(w), 0.0)
    p = w / total
    value = float(p @ r)
    return EstimatorOutput(value, p * (r - value), effective_sample_size(lw))


def per_decision_importance_sampling(
    log_w_prefix: ArrayLike, rewards: ArrayLike
) -> EstimatorOutput:
    r"""PDIS: :math:`\frac1N\sum_i\sum_t \tilde r_{i,t} w_{i,t}`.

    ``log_w_prefix[i, t]`` is the log weight of the prefix up to step ``t``;
    ``rewards[i, t]`` the discounted reward :math:`\gamma^t r_{i,t}` (0 past
    the end). ``coef`` has shape ``(N, T)``. ESS is that of the last prefix.
    """
    lw, r = _check(log_w_prefix, rewards, 2)
    n, t = lw.shape
    if n == 0 or t == 0:
        return EstimatorOutput(0.0, np.zeros((n, t)), float(n > 0) * n)
    w, top = _shifted(lw)
    coef = r * w * (np.exp(top) / n)
    return EstimatorOutput(float(coef.sum()), coef, effective_sample_size(lw[:, -1]))


def step_weights(log_w_prefix: FloatArray) -> FloatArray:
    r"""Each step's weights normalised over the trials, :math:`w_{i,t} / \sum_j w_{j,t}`.

    ``log_w_prefix`` ``(N, T)``; a step whose weights are all 0 gets 0s. The
    weights of PDWIS, and of ``pdwis-dr``'s control variate one step back.
    """
    w, _ = _shifted(log_w_prefix, axis=0)
    total = w.sum(axis=0, keepdims=True)
    return np.divide(w, total, out=np.zeros_like(w), where=total > 0)


def weighted_per_decision_importance_sampling(
    log_w_prefix: ArrayLike, rewards: ArrayLike
) -> EstimatorOutput:
    r"""PDWIS: :math:`\sum_t \sum_i \tilde r_{i,t} w_{i,t} / \sum_i w_{i,t}`, normalised per step.

    Shapes as in :func:`per_decision_importance_sampling`; after a history ends
    its weight stays at its final value and its reward at 0.
    """
    lw, r = _check(log_w_prefix, rewards, 2)
    n, t = lw.shape
    if n == 0 or t == 0:
        return EstimatorOutput(0.0, np.zeros((n, t)), float(n))
    p = step_weights(lw)
    v_t = (p * r).sum(axis=0, keepdims=True)
    coef = p * (r - v_t)
    return EstimatorOutput(float(v_t.sum()), coef, effective_sample_size(lw[:, -1]))


def floored_per_decision_importance_sampling(
    log_w_prefix: ArrayLike, rewards: ArrayLike
) -> EstimatorOutput:
    r"""PDWIS-floor: :math:`\sum_t \bar r_t + \sum_i w_{i,t}(\tilde r_{i,t} - \bar r_t) / D_t`.

    :math:`D_t = \max(\sum_i w_{i,t}, N)`, :math:`\bar r_t` the mean of
    ``rewards[:, t]``: PDWIS on the steps the weights support (their sum
    reaches N, its expectation under the mixture), PDIS with the baseline
    :math:`\bar r_t` on the others. Shapes as in :func:`per_decision_importance_sampling`.
    """
    lw, r = _check(log_w_prefix, rewards, 2)
    n, t = lw.shape
    if n == 0 or t == 0:
        return EstimatorOutput(0.0, np.zeros((n, t)), float(n))
    w, top = _shifted(lw, axis=0)  # w = exp(lw - top) with top per step
    total = w.sum(axis=0, keepdims=True)
    with np.errstate(over="ignore"):
        cap = np.where(np.isfinite(top), n * np.exp(-top), np.inf)
    low = total < cap
    den = np.where(low, cap, total)
    p = np.divide(w, den, out=np.zeros_like(w), where=(den > 0) & np.isfinite(den))
    base = r.mean(axis=0, keepdims=True)
    v_t = base + (p * (r - base)).sum(axis=0, keepdims=True)
    coef = p * (r - np.where(low, base, v_t))
    return EstimatorOutput(float(v_t.sum()), coef, effective_sample_size(lw[:, -1]))


@njit(cache=True)
def full_history_kernel(loglik, log_den, returns, weighted, lam, coef):  # type: ignore[no-untyped-def]
    r"""One pass for IS/WIS: ``(value, ess, log mean weight, se)``; fills ``coef``.

    ``coef[i]`` = :math:`\partial(\hat V - \lambda\,\widehat{se})/\partial\ell_i` with
    ``lam`` = λ (0: the plain estimate). See :func:`standard_error` for ``se``.
    """
    n = loglik.shape[0]
    top = -np.inf
    for i in range(n):
        lw = loglik[i] - log_den[i]
        coef[i] = lw
        if lw > top:
            top = lw
    if top == -np.inf:
        for i in range(n):
            coef[i] = 0.0
        return 0.0, 0.0, -np.inf, np.inf
    s = 0.0
    s2 = 0.0
    num = 0.0
    for i in range(n):
        w = np.exp(coef[i] - top)
        coef[i] = w
        s += w
        s2 += w * w
        num += w * returns[i]
    ess = s * s / s2
    log_mean = top + np.log(s / n)
    if weighted:
        value = num / s
        mean_r = 0.0
        for i in range(n):
            mean_r += returns[i]
        mean_r /= n
        pooled = 0.0
        spread = 0.0
        for i in range(n):
            pooled += (returns[i] - mean_r) ** 2
            spread += coef[i] / s * (returns[i] - value) ** 2
        pooled /= n
        big = spread * ess + pooled
        var = big / ((ess + 1.0) * ess)
        se = np.sqrt(var)
        for i in range(n):
            p = coef[i] / s
            d = returns[i] - value
            g = p * d
            if lam != 0.0 and var > 0.0:
                d_ess = 2.0 * ess * (p - coef[i] * coef[i] / s2)
                d_spread = p * (d * d - spread)
                d_log_var = (
                    (ess * d_spread + spread * d_ess) / big - d_ess / (ess + 1.0) - d_ess / ess
                )
                g -= lam * 0.5 * se * d_log_var
            coef[i] = g
    else:
        scale = np.exp(top) / n
        value = num * scale
        m2 = 0.0
        for i in range(n):
            x = coef[i] * returns[i] * scale * n
            m2 += x * x
        var = max(m2 / n - value * value, 0.0) / n
        se = np.sqrt(var)
        for i in range(n):
            x = coef[i] * returns[i] * scale * n
            g = x / n
            if lam != 0.0 and var > 0.0:
                g -= lam * x * (x - value) / (n * n * se)
            coef[i] = g
    return value, ess, log_mean, se


def standard_error(name: str, log_w: ArrayLike, returns: ArrayLike) -> float:
    r"""Estimated standard error of the IS or WIS estimate (for lower confidence bounds).

    IS: the sample standard deviation of :math:`w_i R_i` over :math:`\sqrt N`.
    WIS: :math:`\sqrt{\hat\sigma^2 / \text{ESS}}`, where the weighted spread of
    returns :math:`s^2 = \sum_i \tilde w_i (R_i - \hat V)^2` is shrunk towards the
    spread of all stored returns :math:`\sigma_0^2` by one pseudo-trial,
    :math:`\hat\sigma^2 = (\text{ESS}\, s^2 + \sigma_0^2) / (\text{ESS} + 1)`: an
    estimate resting on one trajectory (ESS ≈ 1, :math:`s^2 = 0`) gets
    :math:`\sigma_0/\sqrt2`, not zero (paper §6: use the proxy's variance).
    """
    lw, r = _check(log_w, returns, 1)
    kind = spec(name)
    if kind.per_decision:
        raise ValueError(f"standard errors are for 'is' and 'wis', got {name!r}")
    if lw.shape[0] == 0:
        return float("inf")
    coef = np.empty(lw.shape[0])
    return float(full_history_kernel(lw, np.zeros_like(lw), r, kind.weighted, 0.0, coef)[3])


def full_history_estimate(
    name: str, loglik: FloatArray, log_den: FloatArray, returns: FloatArray
) -> tuple[EstimatorOutput, float]:
    r"""Compiled IS/WIS from :math:`\log\Phi` and :math:`\log\Phi'` in one pass.

    The same numbers as :func:`importance_sampling` and
    :func:`weighted_importance_sampling` on ``loglik - log_den``, plus
    :math:`\log\frac1N\sum_i w_i`; the proxy's hot path.
    """
    coef = np.empty(loglik.shape[0])
    value, ess, log_mean, _ = full_history_kernel(
        loglik, log_den, returns, spec(name).weighted, 0.0, coef
    )
    return EstimatorOutput(float(value), coef, float(ess)), float(log_mean)


def estimate(name: str, log_w: ArrayLike, returns_or_rewards: ArrayLike) -> EstimatorOutput:
    """Dispatch by estimator name (``is``, ``wis``, ``pdis``, ``pdwis``, ``pdwis-floor``).

    ``pdwis-dr`` needs the policy, not only log weights: a ``ValueError`` (use
    :class:`scarce.Proxy`).
    """
    if spec(name).control:
        raise ValueError(
            f"{name!r} needs the policy's action probabilities, not only log weights; "
            f"use scarce.Proxy(policy, {name!r}).evaluate(theta)"
        )
    fn = {
        "is": importance_sampling,
        "wis": weighted_importance_sampling,
        "pdis": per_decision_importance_sampling,
        "pdwis": weighted_per_decision_importance_sampling,
        "pdwis-floor": floored_per_decision_importance_sampling,
    }[check_estimator(name)]
    return fn(log_w, returns_or_rewards)
