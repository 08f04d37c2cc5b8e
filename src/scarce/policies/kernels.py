r"""Compiled (numba) likelihood kernels for finite-state controllers (DESIGN §3).

Memory is marginalised by a scaled forward pass over memory states. For a
history with observations :math:`o_s` and actions :math:`a_s`, let
:math:`B_s[m, m'] = \pi(a_s, m' \mid m, o_s)`. With :math:`\hat\alpha_0 = e_0`,

.. math:: u_s = \hat\alpha_{s-1} B_s,\quad z_s = \textstyle\sum u_s,\quad
          \hat\alpha_s = u_s / z_s,\quad \log\Phi_t = \textstyle\sum_{s\le t} \log z_s .

Each :math:`B_s` is divided by its largest entry before use (its log is added
back), so policies with probabilities down to 1e-300 neither underflow nor
lose precision. Gradients use reverse-mode differentiation of this recursion
(an adjoint pass equivalent to forward–backward): for a loss
:math:`L = \sum_s D_s \log z_s` it returns :math:`\xi = \pi \odot \partial L/\partial \pi`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["marginal_adjoint", "marginal_forward", "marginal_loglik_pairs"]


@njit(cache=True)
def marginal_forward(obs, act, lengths, btilde, logmax, alpha, logz):  # type: ignore[no-untyped-def]
    r"""Scaled forward pass over N histories for one policy.

    ``btilde[o, a, m, m']`` is :math:`\pi/\max` per (o, a) block, ``logmax[o, a]`` the
    log of that max. Writes ``alpha[i, s, :]`` (:math:`\hat\alpha_s`, shape ``(N, T+1, M)``)
    and ``logz[i, s]`` (true :math:`\log z_{s+1}`, shape ``(N, T)``); ``-inf`` marks a
    history of zero likelihood. Returns nothing.
    """
    n, t_max = obs.shape
    n_mem = btilde.shape[2]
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
            o = obs[i, s]
            a = act[i, s]
            z = 0.0
            for k in range(n_mem):
                acc = 0.0
                for m in range(n_mem):
                    acc += alpha[i, s, m] * btilde[o, a, m, k]
                u[k] = acc
                z += acc
            if z > 0.0:
                inv = 1.0 / z
                for k in range(n_mem):
                    alpha[i, s + 1, k] = u[k] * inv
                logz[i, s] = np.log(z) + logmax[o, a]
            else:
                dead = True
                logz[i, s] = -np.inf
                for k in range(n_mem):
                    alpha[i, s + 1, k] = 0.0
        for s in range(lengths[i], t_max):
            logz[i, s] = 0.0


@njit(cache=True)
def marginal_adjoint(obs, act, lengths, btilde, alpha, loglik, coef, xi):  # type: ignore[no-untyped-def]
    r"""Accumulate :math:`\xi \mathrel{+}= \pi \odot \partial L / \partial \pi`.

    ``xi`` has the layout of ``btilde``: ``(O, A, M, M')``.

    :math:`L = \sum_i \sum_s D_{i,s} \log z_{i,s}` with ``coef[i, s]`` = :math:`D_{i,s}`
    (shape ``(N, T)``). ``alpha`` comes from :func:`marginal_forward` with the
    same ``btilde``; histories whose ``loglik`` is ``-inf`` are skipped.
    """
    n = obs.shape[0]
    n_mem = btilde.shape[2]
    g = np.zeros(n_mem)
    v = np.empty(n_mem)
    for i in range(n):
        length = lengths[i]
        if length == 0:
            continue
        if loglik[i] == -np.inf:
            continue
        for m in range(n_mem):
            g[m] = 0.0
        for s in range(length - 1, -1, -1):
            o = obs[i, s]
            a = act[i, s]
            # z~ recomputed from alpha (cheaper than storing it).
            z = 0.0
            for k in range(n_mem):
                acc = 0.0
                for m in range(n_mem):
                    acc += alpha[i, s, m] * btilde[o, a, m, k]
                z += acc
            ga = 0.0
            for k in range(n_mem):
                ga += g[k] * alpha[i, s + 1, k]
            d = coef[i, s]
            inv = 1.0 / z
            for k in range(n_mem):
                v[k] = (d + g[k] - ga) * inv
            for m in range(n_mem):
                am = alpha[i, s, m]
                acc = 0.0
                for k in range(n_mem):
                    bv = btilde[o, a, m, k] * v[k]
                    xi[o, a, m, k] += am * bv
                    acc += bv
                g[m] = acc


@njit(cache=True)
def marginal_loglik_pairs(obs, act, lengths, btilde, logmax, pol_index, hist_index, prefix, out):  # type: ignore[no-untyped-def]
    r"""Log-likelihoods of history ``hist_index[q]`` under policy ``pol_index[q]``.

    ``btilde`` has shape ``(U, O, A, M, M)`` and ``logmax`` ``(U, O, A)`` for U policies.
    With ``prefix`` True, ``out[q, t]`` is :math:`\log\Phi_{t+1}` (prefix up to step
    ``t``, frozen past the history's end; shape ``(Q, T)``); otherwise ``out[q, 0]``
    is the full :math:`\log\Phi`.
    """
    n_q = pol_index.shape[0]
    t_max = obs.shape[1]
    n_mem = btilde.shape[3]
    alpha = np.empty(n_mem)
    u = np.empty(n_mem)
    for q in range(n_q):
        j = pol_index[q]
        i = hist_index[q]
        for m in range(n_mem):
            alpha[m] = 0.0
        alpha[0] = 1.0
        total = 0.0
        length = lengths[i]
        for s in range(length):
            o = obs[i, s]
            a = act[i, s]
            if total > -np.inf:
                z = 0.0
                for k in range(n_mem):
                    acc = 0.0
                    for m in range(n_mem):
                        acc += alpha[m] * btilde[j, o, a, m, k]
                    u[k] = acc
                    z += acc
                if z > 0.0:
                    inv = 1.0 / z
                    for k in range(n_mem):
                        alpha[k] = u[k] * inv
                    total += np.log(z) + logmax[j, o, a]
                else:
                    total = -np.inf
            if prefix:
                out[q, s] = total
        if prefix:
            for s in range(length, t_max):
                out[q, s] = total
        else:
            out[q, 0] = total
