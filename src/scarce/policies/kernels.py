r"""Compiled (numba) likelihood kernels for finite-state controllers (DESIGN §3).

Memory is marginalised by a scaled forward pass over memory states. A history
is a sequence of blocks :math:`b_s = o_s A + a_s` (observation, action); with
:math:`B_s[m, m'] = \pi(a_s, m' \mid m, o_s)` and :math:`\hat\alpha_0 = e_0`,

.. math:: u_s = \hat\alpha_{s-1} B_s,\quad z_s = \textstyle\sum u_s,\quad
          \hat\alpha_s = u_s / z_s,\quad \log\Phi_t = \textstyle\sum_{s\le t} \log z_s .

Each block matrix is divided by its largest entry before use (its log is
added back), so policies with probabilities down to 1e-300 neither underflow
nor lose precision. Gradients use reverse-mode differentiation of this
recursion (an adjoint pass, equivalent to forward–backward): for a loss
:math:`L = \sum_s D_s \log z_s` it accumulates :math:`\xi = \pi \odot \partial L/\partial \pi`.

The module ends with the proxy's fused objective (θ → IS/WIS value and
gradient in one call), composed of these kernels.

Arrays: ``block`` ``(N, T)`` int64 (``-1`` past each length), ``btilde``
``(O·A, M, M)``, ``logmax`` ``(O·A,)``, ``alpha`` ``(N, T+1, M)``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from scarce._types import FloatArray, IntArray
from scarce.estimators import full_history_kernel

if TYPE_CHECKING:
    from scarce.policies.fsc import FiniteStateController

__all__ = [
    "DistinctHistories",
    "counts_objective",
    "delta_variance",
    "marginal_adjoint",
    "marginal_adjoint_full",
    "marginal_forward",
    "marginal_forward_full",
    "marginal_loglik_pairs",
    "marginal_objective",
    "per_decision_objective",
    "theta_index",
]


class DistinctHistories(NamedTuple):
    """The U distinct stored histories and the row of each of the N trials.

    ``block`` ``(U, T)`` (o, a) codes, ``lengths`` ``(U,)``, ``counts`` ``(U, O·A)``
    (o, a) counts, ``history_id`` ``(N,)``.
    """

    block: IntArray
    lengths: IntArray
    counts: FloatArray
    history_id: IntArray


#: Lazily rescaled recursions renormalise when their sum leaves [_SMALL, _LARGE].
_SMALL = 1e-150
_LARGE = 1e150


@njit(cache=True, inline="always")
def _forward_full_body(block, lengths, btilde, alpha, out, n_mem):  # type: ignore[no-untyped-def]
    """:func:`marginal_forward_full` for ``n_mem`` states (inlined where it is a constant)."""
    n = block.shape[0]
    for i in range(n):
        for m in range(n_mem):
            alpha[i, 0, m] = 0.0
        alpha[i, 0, 0] = 1.0
        log_scale = 0.0
        total = 1.0
        for s in range(lengths[i]):
            j = block[i, s]
            total = 0.0
            for k in range(n_mem):
                acc = 0.0
                for m in range(n_mem):
                    acc += alpha[i, s, m] * btilde[j, m, k]
                alpha[i, s + 1, k] = acc
                total += acc
            if total < _SMALL or total > _LARGE:
                if total == 0.0:
                    break
                inv = 1.0 / total
                for k in range(n_mem):
                    alpha[i, s + 1, k] *= inv
                log_scale += np.log(total)
                total = 1.0
        out[i] = log_scale + np.log(total) if total > 0.0 else -np.inf


@njit(cache=True, inline="always")
def _adjoint_full_body(block, lengths, btilde, alpha, loglik, coef, xi, n_mem):  # type: ignore[no-untyped-def]
    """:func:`marginal_adjoint_full` for ``n_mem`` states (inlined where it is a constant)."""
    n = block.shape[0]
    beta = np.empty(n_mem)
    nxt = np.empty(n_mem)
    for i in range(n):
        c = coef[i]
        length = lengths[i]
        if length == 0 or loglik[i] == -np.inf or c == 0.0:
            continue
        for k in range(n_mem):
            beta[k] = 1.0
        for s in range(length - 1, -1, -1):
            j = block[i, s]
            den = 0.0
            big = 0.0
            for m in range(n_mem):
                acc = 0.0
                for k in range(n_mem):
                    acc += btilde[j, m, k] * beta[k]
                nxt[m] = acc
                den += alpha[i, s, m] * acc
                big += acc
            scale = c / den
            for m in range(n_mem):
                am = alpha[i, s, m] * scale
                for k in range(n_mem):
                    xi[j, m, k] += am * btilde[j, m, k] * beta[k]
            if big < _SMALL or big > _LARGE:
                inv = 1.0 / big
                for m in range(n_mem):
                    beta[m] = nxt[m] * inv
            else:
                for m in range(n_mem):
                    beta[m] = nxt[m]


def _make_full_kernels(n_mem: int):  # type: ignore[no-untyped-def]
    """Compile the full-history forward and adjoint kernels for ``n_mem`` memory states.

    ``n_mem`` is a compile-time constant inside them (the bodies are inlined),
    so LLVM unrolls the (M × M) inner loops; this roughly halves their cost for
    small M. The closures capture only that integer, so numba's disk cache works.
    """

    @njit(cache=True)
    def forward_full(block, lengths, btilde, alpha, out):  # type: ignore[no-untyped-def]
        _forward_full_body(block, lengths, btilde, alpha, out, n_mem)

    @njit(cache=True)
    def adjoint_full(block, lengths, btilde, alpha, loglik, coef, xi):  # type: ignore[no-untyped-def]
        _adjoint_full_body(block, lengths, btilde, alpha, loglik, coef, xi, n_mem)

    if n_mem == 2:
        return forward_full, _adjoint_full_2
    return forward_full, adjoint_full


@njit(cache=True)
def _adjoint_full_2(block, lengths, btilde, alpha, loglik, coef, xi):  # type: ignore[no-untyped-def]
    """:func:`marginal_adjoint_full` written out for two memory states (β in registers)."""
    n = block.shape[0]
    for i in range(n):
        c = coef[i]
        length = lengths[i]
        if length == 0 or loglik[i] == -np.inf or c == 0.0:
            continue
        b0 = 1.0
        b1 = 1.0
        for s in range(length - 1, -1, -1):
            j = block[i, s]
            p00 = btilde[j, 0, 0] * b0
            p01 = btilde[j, 0, 1] * b1
            p10 = btilde[j, 1, 0] * b0
            p11 = btilde[j, 1, 1] * b1
            n0 = p00 + p01
            n1 = p10 + p11
            a0 = alpha[i, s, 0]
            a1 = alpha[i, s, 1]
            scale = c / (a0 * n0 + a1 * n1)
            a0 *= scale
            a1 *= scale
            xi[j, 0, 0] += a0 * p00
            xi[j, 0, 1] += a0 * p01
            xi[j, 1, 0] += a1 * p10
            xi[j, 1, 1] += a1 * p11
            big = n0 + n1
            if big < _SMALL or big > _LARGE:
                inv = 1.0 / big
                n0 *= inv
                n1 *= inv
            b0 = n0
            b1 = n1


_FULL_KERNELS: dict[int, tuple] = {}


def _full(n_mem: int) -> tuple:
    kernels = _FULL_KERNELS.get(n_mem)
    if kernels is None:
        kernels = _FULL_KERNELS[n_mem] = _make_full_kernels(n_mem)
    return kernels


def marginal_forward_full(block, lengths, btilde, alpha, out):  # type: ignore[no-untyped-def]
    r"""Forward pass with lazy rescaling: the fast path for full-history weights.

    ``alpha[i, s]`` is :math:`\alpha_s` up to a positive factor (rescaled only
    when its sum leaves [1e-150, 1e150], so no division sits on the recursion's
    critical path); ``out[i]`` = :math:`\log \sum_m \alpha_T[m]` plus the logs of
    the rescalings, *without* the per-block log maxima (add them from the
    (o, a) counts). ``-inf`` marks a history of zero likelihood.
    """
    _full(btilde.shape[1])[0](block, lengths, btilde, alpha, out)


def marginal_adjoint_full(block, lengths, btilde, alpha, loglik, coef, xi):  # type: ignore[no-untyped-def]
    r"""Expected choice counts for full-history scores: ``xi[j] += c_i ξ_{i,s}`` over steps.

    Backward pass :math:`\beta_{s-1} = B_s \beta_s` (lazily rescaled) with
    :math:`\xi_s[m, k] = \alpha_{s-1}[m] B_s[m,k] \beta_s[k] / (\alpha_{s-1} \cdot \beta_{s-1})`,
    which is free of every scale factor. ``alpha`` from :func:`marginal_forward_full`;
    ``coef`` shape ``(N,)``; histories whose ``loglik`` is ``-inf`` are skipped.
    """
    _full(btilde.shape[1])[1](block, lengths, btilde, alpha, loglik, coef, xi)


@njit(cache=True)
def marginal_forward(block, lengths, btilde, logmax, alpha, ztilde, logz):  # type: ignore[no-untyped-def]
    r"""Scaled forward pass that also keeps every step's log normaliser.

    As :func:`marginal_forward_full`, and ``logz[i, s]`` = true :math:`\log z_{s+1}`
    (``0`` past the end, ``-inf`` once the likelihood is zero), so prefix
    log-likelihoods are its cumulative sums.
    """
    n, t_max = block.shape
    n_mem = btilde.shape[1]
    u = np.empty(n_mem)
    for i in range(n):
        for m in range(n_mem):
            alpha[i, 0, m] = 0.0
        alpha[i, 0, 0] = 1.0
        dead = False
        for s in range(lengths[i]):
            if dead:
                logz[i, s] = -np.inf
                continue
            j = block[i, s]
            b = btilde[j]
            z = 0.0
            for k in range(n_mem):
                acc = 0.0
                for m in range(n_mem):
                    acc += alpha[i, s, m] * b[m, k]
                u[k] = acc
                z += acc
            ztilde[i, s] = z
            if z > 0.0:
                inv = 1.0 / z
                for k in range(n_mem):
                    alpha[i, s + 1, k] = u[k] * inv
                logz[i, s] = np.log(z) + logmax[j]
            else:
                dead = True
                logz[i, s] = -np.inf
        for s in range(lengths[i], t_max):
            logz[i, s] = 0.0


@njit(cache=True)
def marginal_adjoint(block, lengths, btilde, alpha, ztilde, loglik, coef, xi):  # type: ignore[no-untyped-def]
    r"""Accumulate :math:`\xi \mathrel{+}= \pi \odot \partial L / \partial \pi` into ``xi``.

    :math:`L = \sum_i \sum_s D_{i,s} \log z_{i,s}` with ``coef[i, s]`` = :math:`D_{i,s}`
    (shape ``(N, T)``; a broadcast view is fine). ``alpha`` and ``ztilde`` come
    from a forward pass with the same ``btilde``; histories whose ``loglik`` is
    ``-inf`` are skipped. ``xi`` has the layout of ``btilde``.
    """
    n = block.shape[0]
    n_mem = btilde.shape[1]
    g = np.zeros(n_mem)
    v = np.empty(n_mem)
    for i in range(n):
        length = lengths[i]
        if length == 0 or loglik[i] == -np.inf:
            continue
        for m in range(n_mem):
            g[m] = 0.0
        for s in range(length - 1, -1, -1):
            j = block[i, s]
            b = btilde[j]
            x = xi[j]
            ga = 0.0
            for k in range(n_mem):
                ga += g[k] * alpha[i, s + 1, k]
            d = coef[i, s]
            inv = 1.0 / ztilde[i, s]
            for k in range(n_mem):
                v[k] = (d + g[k] - ga) * inv
            for m in range(n_mem):
                am = alpha[i, s, m]
                acc = 0.0
                for k in range(n_mem):
                    bv = b[m, k] * v[k]
                    x[m, k] += am * bv
                    acc += bv
                g[m] = acc


@njit(cache=True)
def marginal_loglik_pairs(block, lengths, btilde, logmax, pol_index, hist_index, prefix, out):  # type: ignore[no-untyped-def]
    r"""Log-likelihoods of history ``hist_index[q]`` under policy ``pol_index[q]``.

    ``btilde`` has shape ``(U, O·A, M, M)`` and ``logmax`` ``(U, O·A)`` for U
    policies. With ``prefix`` True, ``out[q, t]`` is :math:`\log\Phi` of the prefix
    up to step ``t`` (frozen past the history's end; shape ``(Q, T)``);
    otherwise ``out[q, 0]`` is the full :math:`\log\Phi`.
    """
    n_q = pol_index.shape[0]
    t_max = block.shape[1]
    n_mem = btilde.shape[2]
    alpha = np.empty(n_mem)
    u = np.empty(n_mem)
    for q in range(n_q):
        p = pol_index[q]
        i = hist_index[q]
        for m in range(n_mem):
            alpha[m] = 0.0
        alpha[0] = 1.0
        total = 0.0
        length = lengths[i]
        for s in range(length):
            j = block[i, s]
            if total > -np.inf:
                z = 0.0
                for k in range(n_mem):
                    acc = 0.0
                    for m in range(n_mem):
                        acc += alpha[m] * btilde[p, j, m, k]
                    u[k] = acc
                    z += acc
                if z > 0.0:
                    inv = 1.0 / z
                    for k in range(n_mem):
                        alpha[k] = u[k] * inv
                    total += np.log(z) + logmax[p, j]
                else:
                    total = -np.inf
            if prefix:
                out[q, s] = total
        if prefix:
            for s in range(length, t_max):
                out[q, s] = total
        else:
            out[q, 0] = total


# ----------------------------------------------------------------------------
# The proxy's hot path in one compiled call: θ → IS/WIS estimate and gradient.
#
# Proxy.evaluate with a full-history estimator runs thousands of times per trial
# inside L-BFGS. Composed from numpy pieces it paid ~0.1 ms of interpreter
# overhead per call, more than the likelihood passes themselves at a few hundred
# trials; here the whole chain is one numba function: log π from the logits
# (softmax, floor ε); per (o, a) block matrices scaled by their maxima; the
# forward pass over the distinct histories, scattered to the N trials; the
# estimator (scarce.estimators.full_history_kernel, optionally with the
# standard-error penalty λ); the adjoint pass with per-history coefficients
# summed over repeats, and the chain rule back to the logits. The numbers equal
# the composed path (likelihood.forward / score) up to rounding; tests compare
# both with the paper's naive routine. (fsc.FiniteStateController has the numpy
# form of the floored log-softmax: sampling draws from its rounding, so the two
# stay apart rather than change every stored trajectory.)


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
def _counts_objective(  # type: ignore[no-untyped-def]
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


@njit(cache=True)
def _policy_blocks(theta, n_obs, n_act, n_mem, floor):  # type: ignore[no-untyped-def]
    r"""``(log π, B̃, log max)``: the floored log-policy and its (o, a) block matrices.

    ``btilde[o·A + a, m, m'] = π(a, m' | m, o) / max`` with ``logmax[o·A + a]``
    the log of that block's largest entry (see the module docstring).
    """
    n_choices = n_act * n_mem
    n_oa = n_obs * n_act
    log_pi = _log_policy(theta, n_mem * n_obs, n_choices, floor)
    btilde = np.empty((n_oa, n_mem, n_mem))
    logmax = np.empty(n_oa)
    for o in range(n_obs):
        for a in range(n_act):
            j = o * n_act + a
            top = -np.inf
            for m in range(n_mem):
                for m2 in range(n_mem):
                    top = max(top, log_pi[theta_index(m, o, a, m2, n_obs, n_act, n_mem)])
            logmax[j] = top
            for m in range(n_mem):
                for m2 in range(n_mem):
                    lp = log_pi[theta_index(m, o, a, m2, n_obs, n_act, n_mem)]
                    btilde[j, m, m2] = np.exp(lp - top)
    return log_pi, btilde, logmax


@njit(cache=True)
def _theta_layout(xi_blocks, n_obs, n_act, n_mem):  # type: ignore[no-untyped-def]
    """Block-shaped ``(O·A, M, M)`` values → a flat vector in θ's layout."""
    out = np.empty(n_mem * n_obs * n_act * n_mem)
    for m in range(n_mem):
        for o in range(n_obs):
            for a in range(n_act):
                for m2 in range(n_mem):
                    out[theta_index(m, o, a, m2, n_obs, n_act, n_mem)] = xi_blocks[
                        o * n_act + a, m, m2
                    ]
    return out


_MARGINAL: dict[int, object] = {}


def _marginal_objective(n_mem: int):  # type: ignore[no-untyped-def]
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
        theta,
        n_obs,
        n_act,
        floor,
        block,
        lengths,
        oa_counts,
        hid,
        log_den,
        returns,
        weighted,
        lam,
        want_grad,
        alpha,
        grad,
    ):
        n_choices = n_act * n_mem
        n_rows = n_mem * n_obs
        n_oa = n_obs * n_act
        log_pi, btilde, logmax = _policy_blocks(theta, n_obs, n_act, n_mem, floor)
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
            xi = _theta_layout(xi_blocks, n_obs, n_act, n_mem)
            _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad)
        return value, ess, log_mean, se

    return objective


@njit(cache=True, inline="always")
def theta_index(m, o, a, m2, n_obs, n_act, n_mem):  # type: ignore[no-untyped-def]
    r"""Flat index of the logit of :math:`\pi(a, m' \mid m, o)` in θ.

    The layout of :class:`~scarce.FiniteStateController` parameters: C order
    over (m, o, a, m'), i.e. ``theta.reshape(M, O, A, M)`` (see
    :meth:`~scarce.FiniteStateController.probabilities`).
    """
    return ((m * n_obs + o) * n_act + a) * n_mem + m2


def counts_objective(
    theta: FloatArray,
    policy: FiniteStateController,
    counts: FloatArray,
    log_den: FloatArray,
    returns: FloatArray,
    weighted: bool,
    lam: float,
    want_grad: bool,
    grad: FloatArray,
) -> tuple[float, float, float, float]:
    """IS/WIS ``(value, ess, log_mean, se)`` for likelihoods linear in choice counts.

    ``counts`` ``(N, P)``; fills ``grad`` ``(P,)`` when ``want_grad``.
    """
    rows = policy.n_memory * policy.n_obs
    return _counts_objective(
        theta,
        rows,
        policy.n_choices,
        policy.floor,
        counts,
        log_den,
        returns,
        weighted,
        lam,
        want_grad,
        grad,
    )


def marginal_objective(
    theta: FloatArray,
    policy: FiniteStateController,
    histories: DistinctHistories,
    log_den: FloatArray,
    returns: FloatArray,
    weighted: bool,
    lam: float,
    want_grad: bool,
    alpha: FloatArray | None,
    grad: FloatArray,
) -> tuple[float, float, float, float]:
    """IS/WIS ``(value, ess, log_mean, se)`` with memory marginalised, in one compiled call.

    ``histories``: the distinct histories and each trial's row; ``alpha`` a
    ``(U, T+1, M)`` workspace; fills ``grad`` ``(P,)`` when ``want_grad``.
    """
    fn = _marginal_objective(policy.n_memory)
    h = histories
    return fn(
        theta,
        policy.n_obs,
        policy.n_actions,
        policy.floor,
        h.block,
        h.lengths,
        h.counts,
        h.history_id,
        log_den,
        returns,
        weighted,
        lam,
        want_grad,
        alpha,
        grad,
    )


# ----------------------------------------------------------------------------
# Per-decision estimators in one compiled call: θ → PDIS/PDWIS value, gradient
# and standard error over the distinct histories (prefix likelihoods), with the
# lower-confidence-bound gradient. log w_{i,t} = log Φ_t(h_i|θ) − log Φ'_{i,t}
# (prefix mixture denominators); weights stay at their last value after a
# history ends, where its discounted reward is 0.
#
# The passes stream history by history, with no exp or log per step and trial:
# (A) the forward recursion of one history runs in (T+1, M) row buffers with
# power-of-two rescaling (exact, and rare), so each prefix likelihood is a
# mantissa and a binary exponent; a trial's weight at step t is that mantissa
# times the denominator's (TrialStore.prefix_denominator_parts), shifted by the
# difference of exponents, and each step's sums are kept relative to the
# largest exponent seen so far. (C) The forward row is recomputed for the
# coefficients, and the adjoint runs on it at once. Nothing of size (U, T) or
# (U, T+1, M) is written; the lower bound alone keeps (N, T) coefficients.
# With two memory states both recursions keep their vectors in registers.


_LN2 = math.log(2.0)
#: The exponent of a dead prefix (likelihood 0) and the "no weight" bound for a step's top.
_DEAD = -(1 << 50)
_NONE = -(1 << 49)
#: 2^-k for k < _POW2_LEN; smaller factors are 0.
_POW2_LEN = 1100


#: The lazily rescaled prefix recursion keeps its sum in [2^-100, 2^100].
_LOW = 2.0**-100
_HIGH = 2.0**100


@njit(cache=True)
def _prefix_row(block, lengths, u, bq, emax, a, phi, rho, pe, n_mem):  # type: ignore[no-untyped-def]
    r"""Lazily rescaled forward pass of history ``u`` into row buffers; False once it is dead.

    ``bq[j]`` is the block matrix divided by :math:`2^{e_j}` (``emax[j]``), so
    that :math:`\tilde\alpha_{s+1} = \rho_s \tilde\alpha_s B'_{j_s}` with
    :math:`\rho_s` 1, or a power of two when the sum leaves [2^-100, 2^100]:
    every scale is exact and no division or log sits on the recursion's path.
    Rows: ``a`` ``(T+1, M)`` = :math:`\tilde\alpha`, ``phi`` ``(T,)`` =
    :math:`\tilde\Phi_{s+1} = \sum\tilde\alpha_{s+1}`, ``rho`` ``(T,)`` and
    ``pe`` ``(T,)`` int, so that the prefix likelihood is
    :math:`\Phi_{s+1} = \tilde\Phi_{s+1}\,2^{pe_s}`. ``phi``/``pe`` are frozen
    past the history's end; a dead prefix (likelihood 0) has ``phi`` 0 and ``pe`` ``_DEAD``.
    """
    t_max = block.shape[1]
    length = lengths[u]
    for m in range(n_mem):
        a[0, m] = 0.0
    a[0, 0] = 1.0
    expo = 0
    tot = 1.0
    a0 = 1.0  # two memory states: the recursion in registers
    a1 = 0.0
    for s in range(length):
        if tot > 0.0:
            j = block[u, s]
            if n_mem == 2:
                x0 = a0 * bq[j, 0, 0] + a1 * bq[j, 1, 0]
                x1 = a0 * bq[j, 0, 1] + a1 * bq[j, 1, 1]
                a[s + 1, 0] = x0
                a[s + 1, 1] = x1
                tot = x0 + x1
                a0 = x0
                a1 = x1
            else:
                tot = 0.0
                for k in range(n_mem):
                    x = 0.0
                    for m in range(n_mem):
                        x += a[s, m] * bq[j, m, k]
                    a[s + 1, k] = x
                    tot += x
            expo += emax[j]
            r = 1.0
            if (tot < _LOW or tot > _HIGH) and tot > 0.0:
                mant, e = math.frexp(tot)
                r = math.ldexp(1.0, -e)
                for k in range(n_mem):
                    a[s + 1, k] *= r
                a0 *= r
                a1 *= r
                tot = mant
                expo += e
            rho[s] = r
            phi[s] = tot
            pe[s] = expo if tot > 0.0 else _DEAD
        else:
            phi[s] = 0.0
            pe[s] = _DEAD
    last_phi = phi[length - 1] if length > 0 else 1.0
    last_e = pe[length - 1] if length > 0 else 0
    for s in range(length, t_max):
        phi[s] = last_phi
        pe[s] = last_e
    return tot > 0.0


@njit(cache=True)
def _prefix_adjoint_row(block, lengths, u, bq, a, phi, rho, c, xi, h, eta, n_mem):  # type: ignore[no-untyped-def]
    r"""Add :math:`\pi\odot\partial L/\partial\pi` to ``xi``, :math:`L = \sum_t c_t \log\Phi_{t+1}`.

    Reverse mode of :func:`_prefix_row`'s recursion: with
    :math:`\eta_s = \rho_s\,(c_s/\tilde\Phi_{s+1} + B'_{j_{s+1}}\eta_{s+1})`,
    :math:`\xi_{j_s}[m,k] \mathrel{+}= \tilde\alpha_s[m]\,B'_{j_s}[m,k]\,\eta_s[k]`
    (scale-free, as the scaled α and η carry inverse factors). ``c`` ``(T,)``
    holds each step's coefficient, those past the end already added to the last.
    """
    if n_mem == 2:  # in registers
        h0 = 0.0
        h1 = 0.0
        for s in range(lengths[u] - 1, -1, -1):
            j = block[u, s]
            d = c[s] / phi[s]
            r = rho[s]
            e0 = r * (d + h0)
            e1 = r * (d + h1)
            a0 = a[s, 0]
            a1 = a[s, 1]
            p00 = bq[j, 0, 0] * e0
            p01 = bq[j, 0, 1] * e1
            p10 = bq[j, 1, 0] * e0
            p11 = bq[j, 1, 1] * e1
            xi[j, 0, 0] += a0 * p00
            xi[j, 0, 1] += a0 * p01
            xi[j, 1, 0] += a1 * p10
            xi[j, 1, 1] += a1 * p11
            h0 = p00 + p01
            h1 = p10 + p11
        return
    for m in range(n_mem):
        h[m] = 0.0
    for s in range(lengths[u] - 1, -1, -1):
        j = block[u, s]
        d = c[s] / phi[s]
        r = rho[s]
        for k in range(n_mem):
            eta[k] = r * (d + h[k])
        for m in range(n_mem):
            am = a[s, m]
            acc = 0.0
            for k in range(n_mem):
                bv = bq[j, m, k] * eta[k]
                xi[j, m, k] += am * bv
                acc += bv
            h[m] = acc


@njit(cache=True, inline="always")
def _pd_body(  # type: ignore[no-untyped-def]
    theta,
    n_obs,
    n_act,
    n_mem,
    floor,
    block,
    lengths,
    hid,
    den_q,
    den_e,
    rew,
    base_t,
    pooled,
    weighted,
    floor_n,
    lam,
    want_grad,
    work,
    grad,
    ess_t,
):
    r"""PDIS/PDWIS ``(value, ess, log_mean, se)`` of θ, its gradient into ``grad``.

    The prefix denominators come split as :math:`2^{e}/q`
    (``TrialStore.prefix_denominator_parts``), so a weight is a product and a
    shift of its exponent: no exp or log per step and trial. ``ess_t[t]``
    receives the effective sample size of each step's weights (``ess`` is the
    last step's); ``work`` ``(2, ≥N, T)`` is a workspace (used by the lower bound).

    The standard error is the delta-method one, :math:`\widehat{se}^2 =
    \frac{E}{E+1}\sum_i \phi_i^2 + \frac{\sigma_0^2}{(E+1)E}`, with
    :math:`\phi_i` trial i's influence on the estimate (PDWIS: :math:`\sum_t
    p_{i,t}(\tilde r_{i,t} - \hat v_t)`; PDIS: :math:`(y_i - \hat V)/N`), E the
    last step's effective sample size and :math:`\sigma_0^2` the spread of the
    stored returns: as for WIS, an estimate resting on one trajectory is not
    given a zero error. With ``lam`` > 0 the gradient is that of
    :math:`\hat V - \lambda\,\widehat{se}`.

    ``floor_n`` (weighted only): each step's normaliser is
    :math:`D_t = \max(\sum_i w_{i,t}, N)` and the missing mass
    :math:`N - \sum_i w_{i,t}` takes the stored trials' mean reward
    :math:`\bar r_t` at that step, :math:`\hat v_t = \bar r_t + \sum_i
    w_{i,t}(\tilde r_{i,t} - \bar r_t) / D_t`: PDWIS where the step is
    supported, PDIS with the baseline :math:`\bar r_t` where it is not.
    """
    n_choices = n_act * n_mem
    n_rows = n_mem * n_obs
    n_oa = n_obs * n_act
    log_pi, btilde, logmax = _policy_blocks(theta, n_obs, n_act, n_mem, floor)
    n_hist, t_max = block.shape
    n = hid.shape[0]
    w = work[0, :n]  # (lower bound only) the normalised weights (PDIS: shifted ones)
    coef = work[1, :n]  # (lower bound only) each trial's coefficients per step
    # the trials of each history, in increasing index (a counting sort)
    start = np.zeros(n_hist + 1, dtype=np.int64)
    for i in range(n):
        start[hid[i] + 1] += 1
    for u in range(n_hist):
        start[u + 1] += start[u]
    order = np.empty(n, dtype=np.int64)
    fill = start[:n_hist].copy()
    for i in range(n):
        order[fill[hid[i]]] = i
        fill[hid[i]] += 1
    bq = np.empty_like(btilde)  # each block divided by a power of two near its largest entry
    emax = np.empty(n_oa, dtype=np.int64)
    for j in range(n_oa):
        e = int(np.floor(logmax[j] / _LN2)) + 1 if logmax[j] > -np.inf else 0
        emax[j] = e
        q = np.exp(logmax[j] - e * _LN2) if logmax[j] > -np.inf else 0.0
        for m in range(n_mem):
            for k in range(n_mem):
                bq[j, m, k] = btilde[j, m, k] * q
    pow2 = np.empty(_POW2_LEN + 1)  # 2^-k, exact; the last entry (and beyond) 0
    pow2[0] = 1.0
    for q in range(1, _POW2_LEN):
        pow2[q] = pow2[q - 1] * 0.5
    pow2[_POW2_LEN] = 0.0
    a = np.empty((t_max + 1, n_mem))
    lik = np.empty(t_max)  # the scaled prefix likelihoods of one history
    rho = np.empty(t_max)
    row = np.empty(t_max)
    pe = np.empty(t_max, dtype=np.int64)
    alive = np.zeros(n_hist, dtype=np.bool_)
    top_e = np.full(t_max, _DEAD + _DEAD, dtype=np.int64)  # each step's largest weight exponent
    s_t = np.zeros(t_max)  # Σ w, Σ w², Σ w r per step, in units of 2^top_e[t]
    s2_t = np.zeros(t_max)
    num_t = np.zeros(t_max)
    for u in range(n_hist):  # A: prefix likelihoods → weights (mantissa · 2^exponent), sums
        if start[u] == start[u + 1]:
            continue
        alive[u] = _prefix_row(block, lengths, u, bq, emax, a, lik, rho, pe, n_mem)
        for q in range(start[u], start[u + 1]):
            i = order[q]
            for t in range(t_max):
                r = rew[i, t]
                m = lik[t] * den_q[i, t]
                e = pe[t] - den_e[i, t]
                top = top_e[t]
                if e > top and m > 0.0:  # a new largest exponent: rescale the step's sums
                    f = pow2[min(e - top, _POW2_LEN)]
                    s_t[t] *= f
                    s2_t[t] *= f * f
                    num_t[t] *= f
                    top_e[t] = top = e
                x = m * pow2[max(min(top - e, _POW2_LEN), 0)]  # (m = 0 where top < e)
                s_t[t] += x
                s2_t[t] += x * x
                num_t[t] += x * r
    top_t = np.full(t_max, -np.inf)  # the shift of each step's weights, log units
    top_all = -np.inf
    top_all_e = _DEAD
    for t in range(t_max):
        if top_e[t] > _NONE:
            top_t[t] = top_e[t] * _LN2
            if top_t[t] > top_all:
                top_all = top_t[t]
                top_all_e = top_e[t]
    last = t_max - 1
    last_top = top_t[last] if t_max > 0 else -np.inf
    last_e = top_e[last] if t_max > 0 else _DEAD
    for t in range(t_max):  # in each step's own units, so no shift can underflow them
        ess_t[t] = s_t[t] * s_t[t] / s2_t[t] if s2_t[t] > 0.0 else 0.0
    ess = ess_t[last] if t_max > 0 else 0.0
    log_mean = -np.inf
    if last_top > -np.inf and s_t[last] > 0.0:
        log_mean = last_top + np.log(s_t[last] / n)
    if not weighted:  # one shift for all steps
        for t in range(t_max):
            if top_e[t] > _NONE:
                d = top_all_e - top_e[t]
                f = pow2[d] if d < _POW2_LEN else 0.0
                s_t[t] *= f
                s2_t[t] *= f * f
                num_t[t] *= f
            top_t[t] = top_all
            top_e[t] = top_all_e
    if top_all == -np.inf or t_max == 0:
        ess_t[:] = 0.0
        grad[:] = 0.0
        value = base_t.sum() if weighted and floor_n else 0.0  # no support: the baseline
        return value, 0.0, -np.inf, np.inf
    low_t = np.zeros(t_max, dtype=np.bool_)  # steps whose normaliser is the floor N
    den_t = s_t.copy()  # each step's normaliser (shifted units)
    if weighted and floor_n:
        for t in range(t_max):
            cap = n * np.exp(-top_t[t]) if top_t[t] > -np.inf else np.inf
            if s_t[t] < cap:
                low_t[t] = True
                den_t[t] = cap
    scale = math.ldexp(1.0, top_all_e) if top_all > -np.inf else 0.0
    k = scale / n
    phi = np.zeros(n)
    v_t = np.zeros(t_max)
    inv_s = np.zeros(t_max)
    ctr_t = np.zeros(t_max)  # the coefficients' centre: v_t, or the baseline on low steps
    value = 0.0
    if weighted:
        for t in range(t_max):
            inv_s[t] = 1.0 / den_t[t] if 0.0 < den_t[t] < np.inf else 0.0
            if low_t[t]:
                v_t[t] = base_t[t] + (num_t[t] - base_t[t] * s_t[t]) * inv_s[t]
                ctr_t[t] = base_t[t]
            else:
                v_t[t] = num_t[t] * inv_s[t]
                ctr_t[t] = v_t[t]
            value += v_t[t]
    else:
        for t in range(t_max):
            value += num_t[t]
        value *= k
    bound = lam != 0.0
    w_last = np.empty(n if bound else 0)  # the last step's weights (lower bound only)
    fused = want_grad and not bound  # the adjoint runs inside C, one history at a time
    xi_blocks = np.zeros((n_oa, n_mem, n_mem))
    g = np.empty(n_mem)
    v = np.empty(n_mem)
    low_shift = 0.0  # each influence's share of the floored steps' baseline terms
    for t in range(t_max):
        if low_t[t]:
            low_shift += (v_t[t] - base_t[t]) / n
    lik_s = np.empty(t_max)
    shift = np.empty(t_max, dtype=np.int64)
    for u in range(n_hist):  # C: coefficients, influences, and (without the bound) the adjoint
        if start[u] == start[u + 1]:
            continue
        row[:] = 0.0
        _prefix_row(block, lengths, u, bq, emax, a, lik, rho, pe, n_mem)
        for t in range(t_max):  # this history's share of every weight's scale and shift
            lik_s[t] = lik[t] * inv_s[t] if weighted else lik[t]
            shift[t] = top_e[t] - pe[t]
        for q in range(start[u], start[u + 1]):
            i = order[q]
            acc = 0.0
            if weighted and not bound:
                for t in range(t_max):
                    p = _weight(lik_s[t], den_q[i, t], shift[t] + den_e[i, t], pow2)
                    c = p * (rew[i, t] - ctr_t[t])
                    acc += c
                    row[t] += c
                phi[i] = acc - low_shift
            elif weighted:
                for t in range(t_max):
                    p = _weight(lik_s[t], den_q[i, t], shift[t] + den_e[i, t], pow2)
                    c = p * (rew[i, t] - ctr_t[t])
                    acc += c
                    coef[i, t] = c
                    w[i, t] = p
                w_last[i] = w[i, last]
                phi[i] = acc - low_shift
            elif not bound:
                for t in range(t_max):
                    x = _weight(lik_s[t], den_q[i, t], shift[t] + den_e[i, t], pow2)
                    xr = x * rew[i, t]
                    acc += xr
                    row[t] += xr * k
                phi[i] = acc * k - value / n
            else:
                for t in range(t_max):
                    x = _weight(lik_s[t], den_q[i, t], shift[t] + den_e[i, t], pow2)
                    xr = x * rew[i, t]
                    acc += xr
                    coef[i, t] = xr * k
                phi[i] = acc * k - value / n
                # the last step's weights in its own units (for the ESS term)
                w_last[i] = _weight(
                    lik[last], den_q[i, last], last_e - pe[last] + den_e[i, last], pow2
                )
        if fused and alive[u] and lengths[u] > 0:
            _merge_tail(row, lengths[u])
            _prefix_adjoint_row(block, lengths, u, bq, a, lik, rho, row, xi_blocks, g, v, n_mem)
    sphi = 0.0
    for i in range(n):
        sphi += phi[i] * phi[i]
    var = delta_variance(sphi, ess, pooled)
    se = np.sqrt(var)
    if bound and want_grad:
        if var > 0.0:
            _bound_coefficients(
                w, w_last, rew, coef, phi, v_t, low_t, weighted, ess, sphi, pooled, lam, se
            )
        for u in range(n_hist):  # D: the bound's coefficients per history, and the adjoint
            if start[u] == start[u + 1] or not alive[u] or lengths[u] == 0:
                continue
            row[:] = 0.0
            for q in range(start[u], start[u + 1]):
                i = order[q]
                for t in range(t_max):
                    row[t] += coef[i, t]
            _history_gradient(
                block, lengths, u, bq, emax, a, lik, rho, pe, row, xi_blocks, g, v, n_mem
            )
    if want_grad:
        xi = _theta_layout(xi_blocks, n_obs, n_act, n_mem)
        _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad)
    return value, ess, log_mean, se


_PD: dict[int, object] = {}


def _pd_objective(n_mem: int):  # type: ignore[no-untyped-def]
    """The compiled per-decision objective for ``n_mem`` memory states (:func:`_pd_body`).

    ``n_mem`` is a compile-time constant inside it, so the (M × M) loops of the
    forward and adjoint rows unroll; the closure captures only that integer, so
    numba's disk cache works.
    """
    fn = _PD.get(n_mem)
    if fn is None:
        fn = _PD[n_mem] = _make_pd(n_mem)
    return fn


def _make_pd(n_mem: int):  # type: ignore[no-untyped-def]
    @njit(cache=True)
    def objective(  # type: ignore[no-untyped-def]
        theta,
        n_obs,
        n_act,
        floor,
        block,
        lengths,
        hid,
        den_q,
        den_e,
        rew,
        base_t,
        pooled,
        weighted,
        floor_n,
        lam,
        want_grad,
        work,
        grad,
        ess_t,
    ):
        return _pd_body(
            theta,
            n_obs,
            n_act,
            n_mem,
            floor,
            block,
            lengths,
            hid,
            den_q,
            den_e,
            rew,
            base_t,
            pooled,
            weighted,
            floor_n,
            lam,
            want_grad,
            work,
            grad,
            ess_t,
        )

    return objective


@njit(cache=True)
def _history_gradient(block, lengths, u, bq, emax, a, phi, rho, pe, row, xi, h, eta, n_mem):  # type: ignore[no-untyped-def]
    """Run history ``u``'s adjoint into ``xi`` for its per-step coefficients ``row`` ``(T,)``."""
    _merge_tail(row, lengths[u])
    _prefix_row(block, lengths, u, bq, emax, a, phi, rho, pe, n_mem)
    _prefix_adjoint_row(block, lengths, u, bq, a, phi, rho, row, xi, h, eta, n_mem)


@njit(cache=True)
def _merge_tail(row, length):  # type: ignore[no-untyped-def]
    """Add the coefficients past a history's end (its prefix is frozen there) to its last step."""
    acc = 0.0
    for s in range(length, row.shape[0]):
        acc += row[s]
    row[length - 1] += acc


@njit(cache=True)
def _weight(lik, q, shift, pow2):  # type: ignore[no-untyped-def]
    r"""A weight :math:`\tilde\Phi\,q\,2^{-shift}` (0 past the table, and where ``lik·q`` is 0)."""
    return lik * q * pow2[max(min(shift, _POW2_LEN), 0)]


@njit(cache=True)
def delta_variance(sphi: float, ess: float, pooled: float) -> float:
    r"""The per-decision estimators' delta-method variance
    :math:`\frac{E}{E+1}\sum_i \phi_i^2 + \frac{\sigma_0^2}{(E+1)E}`.

    ``sphi``: :math:`\sum_i \phi_i^2`, the squared influences of the trials;
    ``ess``: E, the effective sample size; ``pooled``: :math:`\sigma_0^2`, the
    spread of the stored returns (an estimate resting on one trajectory is not
    given a zero error). Shared by the compiled objective and ``pdwis-dr``.
    """
    prior = pooled / ((ess + 1.0) * ess) if ess > 0.0 else 0.0
    return ess / (ess + 1.0) * sphi + prior


@njit(cache=True)
def _bound_coefficients(  # type: ignore[no-untyped-def]
    w, w_last, rew, coef, phi, v_t, low_t, weighted, ess, sphi, pooled, lam, se
):
    r"""Turn ``coef`` (N, T) from the estimate's coefficients into the lower bound's.

    :math:`\partial(\hat V - \lambda se)/\partial\ell = \partial\hat V/\partial\ell
    - \lambda/(2 se)\,\partial\,\mathrm{var}/\partial\ell`; ``w`` holds the
    normalised weights (PDWIS; unused by PDIS), ``w_last`` the last step's in
    any common units (its ESS term is scale-free).
    """
    n, t_max = coef.shape
    last = t_max - 1
    a_t = np.zeros(t_max)
    b_t = np.zeros(t_max)
    if weighted:
        for i in range(n):
            f = phi[i]
            for t in range(t_max):
                a_t[t] += f * coef[i, t]
                b_t[t] += f * w[i, t]
    s_last = 0.0
    s2_last = 0.0
    for i in range(n):
        s_last += w_last[i]
        s2_last += w_last[i] * w_last[i]
    f_ess = sphi / (ess + 1.0) ** 2 - pooled * (2.0 * ess + 1.0) / ((ess + 1.0) * ess) ** 2
    k_phi = ess / (ess + 1.0)
    g = lam / (2.0 * se)
    for i in range(n):
        f = phi[i]
        for t in range(t_max):
            if weighted and not low_t[t]:
                d_sphi = 2.0 * w[i, t] * ((f - b_t[t]) * (rew[i, t] - v_t[t]) - a_t[t])
            else:  # PDIS, or a step at the floor: dφ_j/dℓ_i = c_i (δ_ij − 1/N), Σ_j φ_j = 0
                d_sphi = 2.0 * f * coef[i, t]
            d_var = k_phi * d_sphi
            if t == last and s2_last > 0.0:
                # the last step's ESS (Σw)²/Σw²: d/dℓ_i = 2 E (w_i/Σw − w_i²/Σw²)
                x = w_last[i]
                d_var += f_ess * 2.0 * ess * (x / s_last - x * x / s2_last)
            coef[i, t] -= g * d_var


def per_decision_objective(
    theta: FloatArray,
    policy: FiniteStateController,
    histories: DistinctHistories,
    den_parts: tuple[FloatArray, IntArray],
    discounted_rewards: FloatArray,
    reward_summary: tuple[FloatArray, float],
    weighted: bool,
    lam: float,
    want_grad: bool,
    grad: FloatArray,
    ess_steps: FloatArray,
    work: FloatArray | None = None,
    support_floor: bool = False,
) -> tuple[float, float, float, float]:
    """PDIS/PDWIS ``(value, ess, log_mean, se)`` with memory marginalised, in one compiled call.

    ``den_parts`` = ``(q, e)``, the prefix denominators :math:`2^{e}/q`
    (:meth:`scarce.trials.TrialStore.prefix_denominator_parts`), and
    ``discounted_rewards`` are ``(N, T)``; ``reward_summary`` their mean per
    step ``(T,)`` and the variance of their sums (θ-independent:
    :meth:`~scarce.trials.TrialStore.reward_summary`); ``work`` a ``(2, ≥N, T)`` workspace
    for the lower bound's coefficients (used only when ``lam`` ≠ 0, allocated if
    None); fills ``grad`` ``(P,)`` (when
    ``want_grad``) and ``ess_steps`` ``(T,)``, the effective sample size of each
    step's weights. ``support_floor`` (weighted only): PDWIS with each step's
    normaliser at least N, the missing mass at the stored trials' mean reward
    (``"pdwis-floor"``).
    """
    h = histories
    n, t = discounted_rewards.shape
    if not lam:  # the workspace holds the lower bound's coefficients only
        work = np.empty((2, 0, t))
    elif work is None or work.shape[0] < 2 or work.shape[1] < n or work.shape[2] != t:
        work = np.empty((2, n, t))
    value, ess, log_mean, se = _pd_objective(policy.n_memory)(
        theta,
        policy.n_obs,
        policy.n_actions,
        policy.floor,
        h.block,
        h.lengths,
        h.history_id,
        den_parts[0],
        den_parts[1],
        discounted_rewards,
        reward_summary[0],
        float(reward_summary[1]),
        weighted,
        bool(support_floor and weighted),
        lam,
        want_grad,
        work,
        grad,
        ess_steps,
    )
    return float(value), float(ess), float(log_mean), float(se)
