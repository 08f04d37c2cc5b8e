r"""Policy factors :math:`\Phi(h \mid \theta)` of histories and their scores (DESIGN §3).

:math:`\Phi(h|\theta) = \prod_t \Pr(a_t \mid o_1..o_t, \theta)` is the agent's part
of a history's probability; the environment's part cancels from every ratio
(paper §2.2). Two code paths:

* **counts** — reactive policies and ``memory="observed"`` controllers: the
  log-likelihood is linear in the counts of (m, o, a, m') choices,
  :math:`\log\Phi = \sum n \log\pi`.
* **marginal** — controllers with ``memory="marginal"``: the compiled scaled
  forward pass of :mod:`scarce.policies.kernels`.

Gradients are with respect to the logits ``theta``. For a row with logits
:math:`z`, :math:`\sigma = \mathrm{softmax}(z)` and
:math:`\pi = (1-\varepsilon)\sigma + \varepsilon/K`, a loss whose sensitivity
to the probabilities is :math:`\xi = \pi \odot \partial L/\partial\pi` has
:math:`\partial L/\partial z_j = \rho_j\xi_j - \sigma_j\sum_k \rho_k\xi_k` with
:math:`\rho = (1-\varepsilon)\sigma/\pi` (for counts, :math:`\xi = n`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from scarce._types import FloatArray, IntArray
from scarce.experience import Experience
from scarce.policies.fsc import FiniteStateController
from scarce.policies.kernels import (
    marginal_adjoint,
    marginal_adjoint_full,
    marginal_forward,
    marginal_forward_full,
    marginal_loglik_pairs,
)

__all__ = [
    "EncodedHistories",
    "ForwardPass",
    "action_entropy",
    "encode",
    "forward",
    "log_likelihood",
    "log_likelihood_matrix",
    "logits_gradient",
    "score",
    "weighted_score",
]


@dataclass(frozen=True, eq=False)
class EncodedHistories:
    """Histories in the form the likelihood code of one policy class needs.

    ``block[i, t]`` = ``o * A + a`` at step ``t`` (``-1`` past the end), shape
    ``(N, T)``; ``lengths``: ``(N,)``. For the counts path, ``index[i, t]`` is
    the flat index into the ``(M, O, K)`` logits of the choice made at step
    ``t`` (``-1`` past the end) and ``counts`` is ``(N, P)``. For the marginal
    path ``counts`` holds the (o, a) counts, shape ``(N, O·A)``.
    """

    block: IntArray
    lengths: IntArray
    index: IntArray | None
    counts: FloatArray

    def __len__(self) -> int:
        return int(self.block.shape[0])

    @property
    def horizon(self) -> int:
        """Padded length T."""
        return int(self.block.shape[1])


def uses_counts(policy: FiniteStateController) -> bool:
    """True when the log-likelihood is linear in choice counts (reactive or observed memory)."""
    return policy.n_memory == 1 or policy.memory == "observed"


def encode(policy: FiniteStateController, experience: Experience) -> EncodedHistories:
    """Check ``experience`` against the policy's sizes and encode it.

    Raises ``ValueError`` naming the episode and step of the first observation,
    action (or, for ``memory="observed"``, memory state) outside the policy.
    """
    observed = policy.n_memory > 1 and policy.memory == "observed"
    experience.check_sizes(policy.n_obs, policy.n_actions, policy.n_memory if observed else None)
    n, t = experience.observations.shape
    obs = experience.observations
    act = experience.actions
    lengths = np.ascontiguousarray(experience.lengths)
    valid = np.arange(t)[None, :] < lengths[:, None]
    rows = np.broadcast_to(np.arange(n)[:, None], (n, t))
    block = np.where(valid, obs * policy.n_actions + act, -1).astype(np.int64)
    if not uses_counts(policy):
        oa = np.zeros((n, policy.n_obs * policy.n_actions))
        np.add.at(oa, (rows[valid], block[valid]), 1.0)
        return EncodedHistories(block, lengths, None, oa)
    n_mem, n_obs, k = policy.shape
    if observed:
        m_now = experience.memories[:, :t]
        m_next = experience.memories[:, 1 : t + 1]
    else:
        m_now = np.zeros((n, t), dtype=np.int64)
        m_next = np.zeros((n, t), dtype=np.int64)
    flat = (m_now * n_obs + obs) * k + act * n_mem + m_next
    index = np.where(valid, flat, -1).astype(np.int64)
    counts = np.zeros((n, policy.n_params))
    np.add.at(counts, (rows[valid], index[valid]), 1.0)
    return EncodedHistories(block, lengths, index, counts)


def _blocks(log_pi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(btilde, logmax)``: per (o, a) block of shape (M, M), scaled by its max.

    ``log_pi`` ``(..., M, O, A, M)`` gives ``btilde`` ``(..., O·A, M, M)`` and
    ``logmax`` ``(..., O·A)``.
    """
    nd = log_pi.ndim
    axes = (*range(nd - 4), nd - 3, nd - 2, nd - 4, nd - 1)
    lp = log_pi.transpose(axes)  # (..., O, A, M, M)
    lead = lp.shape[:-4]
    n_oa = lp.shape[-4] * lp.shape[-3]
    lp = lp.reshape(*lead, n_oa, lp.shape[-2], lp.shape[-1])
    logmax = lp.max(axis=(-2, -1))
    btilde = np.exp(lp - logmax[..., None, None])
    return np.ascontiguousarray(btilde), np.ascontiguousarray(logmax)


@dataclass(frozen=True, eq=False)
class ForwardPass:
    r"""Result of one forward pass of a policy over a batch of histories.

    ``loglik``: :math:`\log\Phi(h_i|\theta)`, shape ``(N,)``; ``prefix``:
    :math:`\log\Phi_t(h_i|\theta)` after each step (frozen past the end), shape
    ``(N, T)``, or None when not asked for. The rest is kept for :func:`score`.
    """

    policy: FiniteStateController
    theta: FloatArray
    data: EncodedHistories
    loglik: FloatArray
    prefix: FloatArray | None
    log_pi: FloatArray
    btilde: FloatArray | None
    alpha: FloatArray | None
    ztilde: FloatArray | None


def forward(
    policy: FiniteStateController,
    theta: ArrayLike,
    data: EncodedHistories,
    *,
    prefix: bool = True,
    workspace: FloatArray | None = None,
) -> ForwardPass:
    """Log-likelihoods of every history under ``theta`` (and of every prefix, if asked).

    ``workspace``, if given, is a C-contiguous float array of shape
    ``(N, T + 1, M)`` reused for the forward variables (saves allocating and
    faulting in a large array on every call in an optimisation loop).
    """
    theta = policy.check_theta(theta)
    log_pi = policy._log_probabilities(theta)
    n, t = data.block.shape
    if data.index is not None:
        flat = log_pi.reshape(-1)
        pre = None
        if prefix:
            steps = np.where(data.index >= 0, flat[np.maximum(data.index, 0)], 0.0)
            pre = np.cumsum(steps, axis=1) if t else np.zeros((n, 0))
        loglik = data.counts @ flat
        return ForwardPass(policy, theta, data, loglik, pre, log_pi, None, None, None)
    btilde, logmax = _blocks(log_pi)
    shape = (n, t + 1, policy.n_memory)
    if workspace is not None and workspace.shape == shape and workspace.flags.c_contiguous:
        alpha = workspace
    else:
        alpha = np.empty(shape)
    if prefix:
        ztilde = np.empty((n, t))
        logz = np.empty((n, t))
        marginal_forward(data.block, data.lengths, btilde, logmax, alpha, ztilde, logz)
        with np.errstate(invalid="ignore"):
            pre = np.cumsum(logz, axis=1) if t else np.zeros((n, 0))
        loglik = pre[:, -1].copy() if t else np.zeros(n)
        return ForwardPass(policy, theta, data, loglik, pre, log_pi, btilde, alpha, ztilde)
    loglik = np.empty(n)
    marginal_forward_full(data.block, data.lengths, btilde, alpha, loglik)
    loglik += data.counts @ logmax
    return ForwardPass(policy, theta, data, loglik, None, log_pi, btilde, alpha, None)


def logits_gradient(
    policy: FiniteStateController, log_pi: FloatArray, xi: FloatArray
) -> FloatArray:
    """Map :math:`\\xi = \\pi \\odot \\partial L/\\partial\\pi` (``(M, O, K)``) to ``dL/dtheta``.

    The chain through the softmax (and the probability floor) that every
    gradient in :mod:`scarce` ends with: likelihood scores, the exact value's
    gradient (:mod:`scarce.planning`) and ``pdwis-dr``'s control variate.
    """
    shape = policy.shape
    xi = xi.reshape(shape)
    lp = log_pi.reshape(shape)
    if policy.floor > 0.0:
        # sigma = (pi - eps/K) / (1 - eps); rho = (1 - eps) sigma / pi = 1 - (eps/K) / pi
        pi = np.exp(lp)
        sigma = (pi - policy.min_probability) / (1.0 - policy.floor)
        rho = 1.0 - policy.min_probability / pi
    else:
        sigma = np.exp(lp)
        rho = np.ones_like(sigma)
    rx = rho * xi
    grad = rx - sigma * rx.sum(axis=-1, keepdims=True)
    return grad.reshape(-1)


def action_entropy(policy: FiniteStateController, theta: ArrayLike) -> tuple[float, FloatArray]:
    r"""Mean entropy of the action choice over the controller's rows, and its gradient.

    .. math:: H(\theta) = \frac{1}{MO}\sum_{m,o} -\sum_a p(a|m,o)\log p(a|m,o), \quad
              p(a|m,o) = \sum_{m'} \pi(a, m'|m, o),

    the entropy of the action alone (the next memory's choice stays free to be
    deterministic, as a memory must be to carry information); gradient shape
    ``(P,)``.
    """
    log_pi = policy.log_probabilities(theta)  # (M, O, A, M)
    pi = np.exp(log_pi)
    p_a = pi.sum(axis=-1)  # (M, O, A)
    log_pa = np.log(np.maximum(p_a, 1e-300))
    rows = policy.n_memory * policy.n_obs
    h = float(-(p_a * log_pa).sum()) / rows
    xi = pi * (-(log_pa[..., None] + 1.0)) / rows  # pi * dH/dpi
    return h, logits_gradient(policy, log_pi, xi)


def score(fwd: ForwardPass, coef: ArrayLike) -> FloatArray:
    r"""Weighted score :math:`\sum_i c_i \nabla_\theta \log\Phi(h_i|\theta)`, shape ``(P,)``.

    ``coef`` of shape ``(N,)`` weights full-history scores. Shape ``(N, T)``
    gives :math:`\sum_{i,t} c_{i,t} \nabla \log\Phi_t(h_i|\theta)` over prefixes
    (per-decision estimators). No ``N × P`` Jacobian is formed on the marginal path.
    """
    c = np.asarray(coef, dtype=np.float64)
    data = fwd.data
    n, t = data.block.shape
    policy = fwd.policy
    if c.shape not in ((n,), (n, t)):
        raise ValueError(f"coef must have shape ({n},) or ({n}, {t}), got {c.shape}")
    alive = np.isfinite(fwd.loglik)
    if data.index is not None:
        if c.ndim == 1:
            xi = np.where(alive, c, 0.0) @ data.counts
        else:
            per_step = _suffix_sums(c)
            valid = data.index >= 0
            xi = np.bincount(
                data.index[valid], weights=per_step[valid], minlength=policy.n_params
            ).astype(np.float64)
        return logits_gradient(policy, fwd.log_pi, xi)
    c = np.where(alive if c.ndim == 1 else alive[:, None], c, 0.0)
    assert fwd.btilde is not None and fwd.alpha is not None
    xi_blocks = np.zeros_like(fwd.btilde)
    if fwd.ztilde is None:
        if c.ndim == 2:
            raise ValueError("per-prefix coefficients need forward(..., prefix=True)")
        marginal_adjoint_full(
            data.block, data.lengths, fwd.btilde, fwd.alpha, fwd.loglik, c, xi_blocks
        )
    else:
        per_step = np.broadcast_to(c[:, None], (n, t)) if c.ndim == 1 else _suffix_sums(c)
        marginal_adjoint(
            data.block,
            data.lengths,
            fwd.btilde,
            fwd.alpha,
            fwd.ztilde,
            fwd.loglik,
            per_step,
            xi_blocks,
        )
    n_mem = policy.n_memory
    xi_oamk = xi_blocks.reshape(policy.n_obs, policy.n_actions, n_mem, n_mem)
    xi = np.moveaxis(xi_oamk, -2, -4)  # (O, A, M, M') -> (M, O, A, M')
    return logits_gradient(policy, fwd.log_pi, np.ascontiguousarray(xi))


def _suffix_sums(c: FloatArray) -> FloatArray:
    """:math:`D_{i,s} = \\sum_{t \\ge s} c_{i,t}` (a prefix's score counts every step before it)."""
    return np.cumsum(c[:, ::-1], axis=1)[:, ::-1]


def log_likelihood(
    policy: FiniteStateController, theta: ArrayLike, experience: Experience
) -> FloatArray:
    r""":math:`\log\Phi(h_i|\theta)` for every trial in ``experience``, shape ``(N,)``."""
    return forward(policy, theta, encode(policy, experience)).loglik


def weighted_score(
    policy: FiniteStateController, theta: ArrayLike, experience: Experience, coef: ArrayLike
) -> FloatArray:
    r""":math:`\sum_i c_i \nabla_\theta \log\Phi(h_i|\theta)`, shape ``(P,)``.

    ``coef`` of shape ``(N,)`` or ``(N, T)`` as in :func:`score`.
    """
    return score(forward(policy, theta, encode(policy, experience)), coef)


def log_likelihood_matrix(
    policy: FiniteStateController,
    thetas: ArrayLike,
    data: EncodedHistories,
    *,
    pairs: tuple[ArrayLike, ArrayLike] | None = None,
    prefix: bool = False,
) -> FloatArray:
    r"""Log-likelihoods of histories under several policies at once.

    ``thetas`` has shape ``(U, P)``. Without ``pairs``: the full ``(N, U)``
    matrix :math:`\log\Phi(h_i|\theta_u)` (or ``(N, U, T)`` with ``prefix``).
    With ``pairs=(hist_index, pol_index)``: only those ``Q`` entries, shape
    ``(Q,)`` (or ``(Q, T)``).
    """
    th = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    if th.shape[1] != policy.n_params:
        raise ValueError(f"thetas must have shape (U, {policy.n_params}), got {th.shape}")
    n, t = data.block.shape
    n_u = th.shape[0]
    if pairs is None:
        hist = np.repeat(np.arange(n), n_u)
        pol = np.tile(np.arange(n_u), n)
    else:
        hist = np.asarray(pairs[0], dtype=np.int64).reshape(-1)
        pol = np.asarray(pairs[1], dtype=np.int64).reshape(-1)
    if not np.all(np.isfinite(th)):
        raise ValueError("thetas contain non-finite values")
    log_pi = policy._log_probabilities(th)  # (U, M, O, A, M)
    if data.index is not None and pairs is None and not prefix:
        return data.counts @ log_pi.reshape(n_u, -1).T  # (N, U)
    if data.index is not None:
        flat = log_pi.reshape(n_u, -1)
        if prefix:
            steps = np.where(
                data.index[hist] >= 0, flat[pol[:, None], np.maximum(data.index[hist], 0)], 0.0
            )
            out = np.cumsum(steps, axis=1)
        else:
            assert data.counts is not None
            out = np.einsum("qp,qp->q", data.counts[hist], flat[pol])
    else:
        btilde, logmax = _blocks(log_pi)
        out2 = np.empty((hist.shape[0], t if prefix else 1))
        marginal_loglik_pairs(data.block, data.lengths, btilde, logmax, pol, hist, prefix, out2)
        out = out2 if prefix else out2[:, 0]
    if pairs is None:
        return out.reshape((n, n_u, t) if prefix else (n, n_u))
    return out
