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


@njit(cache=True)
def _pd_estimate(pre, hid, log_den, rew, weighted, floor, lam, w, coef, ess_t):  # type: ignore[no-untyped-def]
    r"""PDIS/PDWIS from prefix log-likelihoods ``pre`` (U, T) of the distinct histories.

    Returns ``(value, ess, log_mean, se)``; fills ``coef[i, t]`` =
    :math:`\partial(\hat V - \lambda\,\widehat{se})/\partial \ell_{i,t}` and
    ``ess_t[t]`` (the effective sample size of each step's weights; ``ess`` is
    the last step's). ``w`` (N, T) is a workspace. Every pass runs over trials,
    then steps, in memory order.

    The standard error is the delta-method one, :math:`\widehat{se}^2 =
    \frac{E}{E+1}\sum_i \phi_i^2 + \frac{\sigma_0^2}{(E+1)E}`, with
    :math:`\phi_i` trial i's influence on the estimate (PDWIS: :math:`\sum_t
    p_{i,t}(\tilde r_{i,t} - \hat v_t)`; PDIS: :math:`(y_i - \hat V)/N`), E the
    last step's effective sample size and :math:`\sigma_0^2` the spread of the
    stored returns: as for WIS, an estimate resting on one trajectory is not
    given a zero error.

    ``floor`` (weighted only): each step's normaliser is
    :math:`D_t = \max(\sum_i w_{i,t}, N)` and the missing mass
    :math:`N - \sum_i w_{i,t}` takes the stored trials' mean reward
    :math:`\bar r_t` at that step, :math:`\hat v_t = \bar r_t + \sum_i
    w_{i,t}(\tilde r_{i,t} - \bar r_t) / D_t`: PDWIS where the step is
    supported, PDIS with the baseline :math:`\bar r_t` where it is not.
    """
    n, t_max = log_den.shape
    top_t = np.full(t_max, -np.inf)
    totals = np.zeros(n)
    base_t = np.zeros(t_max)  # the floor's baseline: the mean stored reward of each step
    for i in range(n):  # A: log weights, their maxima, the returns, the rewards per step
        u = hid[i]
        acc = 0.0
        for t in range(t_max):
            lw = pre[u, t] - log_den[i, t]
            if not lw > -np.inf:  # -inf or NaN (a dead prefix): no weight
                lw = -np.inf
            w[i, t] = lw
            if lw > top_t[t]:
                top_t[t] = lw
            acc += rew[i, t]
            base_t[t] += rew[i, t]
        totals[i] = acc
    if n > 0:
        for t in range(t_max):
            base_t[t] /= n
    top_all = -np.inf
    for t in range(t_max):
        top_all = max(top_all, top_t[t])
    if top_all == -np.inf or t_max == 0:
        coef[:] = 0.0
        ess_t[:] = 0.0
        value = base_t.sum() if weighted and floor else 0.0  # no support: the baseline
        return value, 0.0, -np.inf, np.inf
    last = t_max - 1
    last_top = top_t[last]
    if not weighted:
        for t in range(t_max):
            top_t[t] = top_all
    s_t = np.zeros(t_max)
    s2_t = np.zeros(t_max)
    num_t = np.zeros(t_max)
    y = np.zeros(n)
    for i in range(n):  # B: shifted weights and their sums
        acc = 0.0
        for t in range(t_max):
            top = top_t[t]
            x = np.exp(w[i, t] - top) if top > -np.inf else 0.0
            w[i, t] = x
            s_t[t] += x
            s2_t[t] += x * x
            xr = x * rew[i, t]
            num_t[t] += xr
            acc += xr
        y[i] = acc
    for t in range(t_max):
        ess_t[t] = s_t[t] * s_t[t] / s2_t[t] if s2_t[t] > 0.0 else 0.0
    low_t = np.zeros(t_max, dtype=np.bool_)  # steps whose normaliser is the floor N
    den_t = s_t.copy()  # each step's normaliser (shifted units)
    if weighted and floor:
        for t in range(t_max):
            cap = n * np.exp(-top_t[t]) if top_t[t] > -np.inf else np.inf
            if s_t[t] < cap:
                low_t[t] = True
                den_t[t] = cap
    ess = ess_t[last]
    log_mean = top_t[last] + np.log(s_t[last] / n) if s_t[last] > 0.0 else -np.inf
    if last_top == -np.inf:
        log_mean = -np.inf
    mean_r = 0.0
    for i in range(n):
        mean_r += totals[i]
    mean_r /= n
    pooled = 0.0
    for i in range(n):
        pooled += (totals[i] - mean_r) ** 2
    pooled /= n
    scale = np.exp(top_all)
    phi = np.zeros(n)
    v_t = np.zeros(t_max)
    inv_s = np.zeros(t_max)
    value = 0.0
    if weighted:
        ctr_t = np.zeros(t_max)  # the coefficients' centre: v_t, or the baseline on low steps
        for t in range(t_max):
            inv_s[t] = 1.0 / den_t[t] if 0.0 < den_t[t] < np.inf else 0.0
            if low_t[t]:
                v_t[t] = base_t[t] + (num_t[t] - base_t[t] * s_t[t]) * inv_s[t]
                ctr_t[t] = base_t[t]
            else:
                v_t[t] = num_t[t] * inv_s[t]
                ctr_t[t] = v_t[t]
            value += v_t[t]
        for i in range(n):  # C: normalised weights, influences, coefficients
            acc = 0.0
            for t in range(t_max):
                p = w[i, t] * inv_s[t]
                w[i, t] = p
                c = p * (rew[i, t] - ctr_t[t])
                coef[i, t] = c
                acc += c
                if low_t[t]:
                    acc -= (v_t[t] - base_t[t]) / n
            phi[i] = acc
    else:
        k = scale / n
        for i in range(n):
            phi[i] = y[i] * k
            value += phi[i]
            for t in range(t_max):
                coef[i, t] = rew[i, t] * w[i, t] * k
        for i in range(n):
            phi[i] -= value / n
    sphi = 0.0
    for i in range(n):
        sphi += phi[i] * phi[i]
    prior = pooled / ((ess + 1.0) * ess) if ess > 0.0 else 0.0
    var = ess / (ess + 1.0) * sphi + prior
    se = np.sqrt(var)
    if lam == 0.0 or not var > 0.0:
        return value, ess, log_mean, se
    # the lower bound: d(V − λ se)/dℓ = dV/dℓ − λ/(2 se) · d(var)/dℓ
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
        s_last += w[i, last]
        s2_last += w[i, last] * w[i, last]
    f_ess = sphi / (ess + 1.0) ** 2 - pooled * (2.0 * ess + 1.0) / ((ess + 1.0) * ess) ** 2
    k_phi = ess / (ess + 1.0)
    g = lam / (2.0 * se)
    for i in range(n):  # D: the bound's coefficients
        f = phi[i]
        for t in range(t_max):
            x = w[i, t]
            if weighted and not low_t[t]:
                d_sphi = 2.0 * x * ((f - b_t[t]) * (rew[i, t] - v_t[t]) - a_t[t])
            else:  # PDIS, or a step at the floor: dφ_j/dℓ_i = c_i (δ_ij − 1/N), Σ_j φ_j = 0
                d_sphi = 2.0 * f * coef[i, t]
            d_var = k_phi * d_sphi
            if t == last and s2_last > 0.0:
                # the last step's ESS (Σw)²/Σw²: d/dℓ_i = 2 E (w_i/Σw − w_i²/Σw²)
                d_var += f_ess * 2.0 * ess * (x / s_last - x * x / s2_last)
            coef[i, t] -= g * d_var
    return value, ess, log_mean, se


@njit(cache=True)
def _suffix_in_place(c):  # type: ignore[no-untyped-def]
    """``c[u, s] ← Σ_{t ≥ s} c[u, t]`` row by row."""
    n, t_max = c.shape
    for u in range(n):
        acc = 0.0
        for s in range(t_max - 1, -1, -1):
            acc += c[u, s]
            c[u, s] = acc


@njit(cache=True)
def _pd_objective(  # type: ignore[no-untyped-def]
    theta,
    n_obs,
    n_act,
    n_mem,
    floor,
    block,
    lengths,
    hid,
    log_den,
    rew,
    weighted,
    floor_n,
    lam,
    want_grad,
    alpha,
    work,
    grad,
    ess_t,
):
    n_choices = n_act * n_mem
    n_rows = n_mem * n_obs
    n_oa = n_obs * n_act
    log_pi, btilde, logmax = _policy_blocks(theta, n_obs, n_act, n_mem, floor)
    n_hist, t_max = block.shape
    n = hid.shape[0]
    ztilde = work[0, :n_hist]
    pre = work[1, :n_hist]  # log z per step, then its running sum in place
    w = work[2, :n]
    coef = work[3, :n]
    marginal_forward(block, lengths, btilde, logmax, alpha, ztilde, pre)
    loglik = np.empty(n_hist)
    for u in range(n_hist):
        acc = 0.0
        for t in range(t_max):
            acc += pre[u, t]
            pre[u, t] = acc
        loglik[u] = acc
    value, ess, log_mean, se = _pd_estimate(
        pre, hid, log_den, rew, weighted, floor_n, lam, w, coef, ess_t
    )
    if want_grad:
        per_step = work[1, :n_hist]  # the coefficients per history, then their suffix sums
        per_step[:] = 0.0
        for i in range(n):
            u = hid[i]
            for t in range(t_max):
                per_step[u, t] += coef[i, t]
        _suffix_in_place(per_step)
        xi_blocks = np.zeros((n_oa, n_mem, n_mem))
        marginal_adjoint(block, lengths, btilde, alpha, ztilde, loglik, per_step, xi_blocks)
        xi = _theta_layout(xi_blocks, n_obs, n_act, n_mem)
        _logits_chain(log_pi, xi, n_rows, n_choices, floor, grad)
    return value, ess, log_mean, se


def per_decision_objective(
    theta: FloatArray,
    policy: FiniteStateController,
    histories: DistinctHistories,
    log_den_prefix: FloatArray,
    discounted_rewards: FloatArray,
    weighted: bool,
    lam: float,
    want_grad: bool,
    alpha: FloatArray,
    grad: FloatArray,
    ess_steps: FloatArray,
    work: FloatArray | None = None,
    support_floor: bool = False,
) -> tuple[float, float, float, float]:
    """PDIS/PDWIS ``(value, ess, log_mean, se)`` with memory marginalised, in one compiled call.

    ``log_den_prefix`` and ``discounted_rewards`` are ``(N, T)``; ``alpha`` a
    ``(U, T+1, M)`` workspace and ``work`` a ``(4, N, T)`` one (allocated if
    None); fills ``grad`` ``(P,)`` (when ``want_grad``) and ``ess_steps`` ``(T,)``,
    the effective sample size of each step's weights. ``support_floor``
    (weighted only): PDWIS with each step's normaliser at least N, the missing
    mass at the stored trials' mean reward (``"pdwis-floor"``).
    """
    h = histories
    n, t = discounted_rewards.shape
    if work is None or work.shape[0] < 4 or work.shape[1] < n or work.shape[2] != t:
        work = np.empty((4, n, t))
    value, ess, log_mean, se = _pd_objective(
        theta,
        policy.n_obs,
        policy.n_actions,
        policy.n_memory,
        policy.floor,
        h.block,
        h.lengths,
        h.history_id,
        log_den_prefix,
        discounted_rewards,
        weighted,
        bool(support_floor and weighted),
        lam,
        want_grad,
        alpha,
        work,
        grad,
        ess_steps,
    )
    return float(value), float(ess), float(log_mean), float(se)
