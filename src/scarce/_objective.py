r"""The proxy's hot path in one compiled call: θ → IS/WIS estimate and its gradient.

:meth:`scarce.Proxy.evaluate` with a full-history estimator runs thousands of
times per trial inside L-BFGS. Composed from numpy pieces it paid ~0.1 ms of
interpreter overhead per call, more than the likelihood passes themselves at
a few hundred trials; here the whole chain is one numba function:

1. :math:`\log\pi(a, m' \mid m, o)` from the logits (softmax, floor ε);
2. per (o, a) block matrices scaled by their maxima (:mod:`scarce.policies.kernels`);
3. the forward pass over the distinct histories, scattered to the N trials;
4. the estimator (:func:`scarce.estimators.full_history_kernel`, optionally
   with the standard-error penalty λ);
5. the adjoint pass with the per-history coefficients summed over repeats, and
   the chain rule back to the logits.

The numbers equal the composed path (:func:`scarce.policies.likelihood.forward`,
:func:`~scarce.policies.likelihood.score`) up to rounding; tests compare both
with the paper's naive routine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scarce.estimators import full_history_kernel
from scarce.policies.kernels import _adjoint_full_2, _adjoint_full_body, _forward_full_body

__all__ = ["counts_objective", "marginal_objective"]


@njit(cache=True)
def _log_policy(theta, n_rows, n_choices, floor):  # type: ignore[no-untyped-def]
    """Row-wise log-softmax of the logits with the floor ε mixed in; flat like ``theta``."""
    out = np.empty(theta.shape[0])
    min_p = floor / n_choices
    log_keep = np.log1p(-floor) if floor > 0.0 else 0.0
    log_min = np.log(min_p) if floor > 0.0 else 0.0
    for r in range(n_rows):
        base = r * n_choices
        top = -np.inf
        for k in range(n_choices):
            top = max(top, theta[base + k])
        total = 0.0
        for k in range(n_choices):
            total += np.exp(theta[base + k] - top)
        lse = top + np.log(total)
        for k in range(n_choices):
            lp = theta[base + k] - lse
            if floor > 0.0:
                a = log_keep + lp
                hi = max(a, log_min)
                lp = hi + np.log(np.exp(a - hi) + np.exp(log_min - hi))
            out[base + k] = lp
    return out


@njit(cache=True)
def _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad):  # type: ignore[no-untyped-def]
    r"""``grad`` = dL/dθ from :math:`\xi = \pi \odot \partial L/\partial\pi` (both flat)."""
    min_p = floor / n_choices
    for r in range(n_rows):
        base = r * n_choices
        total = 0.0
        for k in range(n_choices):
            pi = np.exp(log_pi[base + k])
            rho = 1.0 - min_p / pi if floor > 0.0 else 1.0
            total += rho * xi[base + k]
        for k in range(n_choices):
            pi = np.exp(log_pi[base + k])
            if floor > 0.0:
                sigma = (pi - min_p) / (1.0 - floor)
                rho = 1.0 - min_p / pi
            else:
                sigma = pi
                rho = 1.0
            grad[base + k] = rho * xi[base + k] - sigma * total


@njit(cache=True)
def counts_objective(  # type: ignore[no-untyped-def]
    theta, n_rows, n_choices, floor, counts, log_den, returns, weighted, lam, want_grad, grad
):
    """Reactive policies and observed memory: log-likelihoods linear in choice counts.

    ``counts`` ``(N, P)``; returns ``(value, ess, log_mean, se)`` and fills ``grad`` ``(P,)``.
    """
    n, p = counts.shape
    log_pi = _log_policy(theta, n_rows, n_choices, floor)
    loglik = counts @ log_pi
    coef = np.empty(n)
    value, ess, log_mean, se = full_history_kernel(loglik, log_den, returns, weighted, lam, coef)
    if want_grad:
        xi = np.zeros(p)
        for i in range(n):
            c = coef[i]
            if c != 0.0 and loglik[i] > -np.inf:
                for q in range(p):
                    xi[q] += c * counts[i, q]
        _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad)
    return value, ess, log_mean, se


_MARGINAL: dict[int, object] = {}


def marginal_objective(n_mem: int):  # type: ignore[no-untyped-def]
    """The compiled objective for ``n_mem`` memory states (marginalised memory).

    Signature ``(theta, n_obs, n_act, floor, block, lengths, oa_counts, hid,
    log_den, returns, weighted, lam, want_grad, alpha, grad) -> (value, ess,
    log_mean, se)``: ``block``/``lengths``/``oa_counts`` describe the U distinct
    histories, ``hid`` ``(N,)`` maps each trial to its history, ``alpha`` is a
    ``(U, T+1, M)`` workspace and ``grad`` ``(P,)`` receives the gradient.
    """
    fn = _MARGINAL.get(n_mem)
    if fn is None:
        fn = _MARGINAL[n_mem] = _make_marginal(n_mem)
    return fn


def _make_marginal(n_mem: int):  # type: ignore[no-untyped-def]
    # The closure captures only the integer n_mem (the kernels are module-level
    # functions inlined here), so numba can cache it on disk.
    @njit(cache=True)
    def objective(  # type: ignore[no-untyped-def]
        theta, n_obs, n_act, floor, block, lengths, oa_counts, hid, log_den, returns,
        weighted, lam, want_grad, alpha, grad,
    ):  # fmt: skip
        n_choices = n_act * n_mem
        n_rows = n_mem * n_obs
        n_oa = n_obs * n_act
        log_pi = _log_policy(theta, n_rows, n_choices, floor)
        btilde = np.empty((n_oa, n_mem, n_mem))
        logmax = np.empty(n_oa)
        for o in range(n_obs):
            for a in range(n_act):
                j = o * n_act + a
                top = -np.inf
                for m in range(n_mem):
                    for m2 in range(n_mem):
                        top = max(top, log_pi[(m * n_obs + o) * n_choices + a * n_mem + m2])
                logmax[j] = top
                for m in range(n_mem):
                    for m2 in range(n_mem):
                        lp = log_pi[(m * n_obs + o) * n_choices + a * n_mem + m2]
                        btilde[j, m, m2] = np.exp(lp - top)
        n_hist = block.shape[0]
        ll_hist = np.empty(n_hist)
        _forward_full_body(block, lengths, btilde, alpha, ll_hist, n_mem)
        for u in range(n_hist):
            acc = 0.0
            for j in range(n_oa):
                acc += oa_counts[u, j] * logmax[j]
            ll_hist[u] += acc
        n = hid.shape[0]
        loglik = np.empty(n)
        for i in range(n):
            loglik[i] = ll_hist[hid[i]]
        coef = np.empty(n)
        value, ess, log_mean, se = full_history_kernel(
            loglik, log_den, returns, weighted, lam, coef
        )
        if want_grad:
            coef_hist = np.zeros(n_hist)
            for i in range(n):
                coef_hist[hid[i]] += coef[i]
            xi_blocks = np.zeros((n_oa, n_mem, n_mem))
            if n_mem == 2:
                _adjoint_full_2(block, lengths, btilde, alpha, ll_hist, coef_hist, xi_blocks)
            else:
                _adjoint_full_body(
                    block, lengths, btilde, alpha, ll_hist, coef_hist, xi_blocks, n_mem
                )
            xi = np.empty(theta.shape[0])
            for m in range(n_mem):
                for o in range(n_obs):
                    for a in range(n_act):
                        for m2 in range(n_mem):
                            xi[(m * n_obs + o) * n_choices + a * n_mem + m2] = xi_blocks[
                                o * n_act + a, m, m2
                            ]
            _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad)
        return value, ess, log_mean, se

    return objective
