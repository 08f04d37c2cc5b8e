r"""The control-variate term of the doubly-robust per-decision estimator ``pdwis-dr``.

With :math:`\hat Q_{i,s}(a)` the action values of history *i* at step *s* (a
table :math:`\hat Q(o_{i,s}, a)`, or a model's value of each action after the
history so far) and :math:`\hat\alpha_{i,s}` the memory belief of history *i*
before it acts at step *s* (the scaled forward variable of
:mod:`scarce.policies.kernels`, :math:`\hat\alpha_{i,0} = e_0`),

.. math:: V_{i,s} = \sum_m \hat\alpha_{i,s}(m)\, g_{i,s}(m), \qquad
          g_{i,s}(m) = \sum_a \hat Q_{i,s}(a) \sum_{m'} \pi(a, m' \mid m, o_{i,s}),

is :math:`\mathbb E_\theta[\hat Q_{i,s}(a_s) \mid h_{i,<s}, o_s]`: the action values
averaged over the controller's own choice at step *s*, memory marginalised.
:func:`control_values` computes ``V`` (shape ``(N, T)``, 0 past each length);
:func:`control_adjoint` the derivative of :math:`\sum_{i,s} \kappa_{i,s} V_{i,s}`
for fixed coefficients κ and fixed :math:`\hat Q` with respect to π (through α̂
and through *g*).

Arrays: ``block`` ``(N, T)`` int64 ``o·A + a`` (``-1`` past each length),
``lengths`` ``(N,)``, ``pi`` ``(M, O, A, M)`` probabilities, ``q`` ``(N, T, A)``
the action values (:func:`table_rows` spreads an ``(O, A)`` table over the steps).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scarce._types import FloatArray, IntArray

__all__ = ["control_adjoint", "control_values", "table_rows"]


@njit(cache=True)
def _g(pi, q, i, s, o, m):  # type: ignore[no-untyped-def]
    """g_{i,s}(m): the action values averaged over the choice in memory m."""
    n_mem, _, n_act, _ = pi.shape
    g = 0.0
    for b in range(n_act):
        qb = q[i, s, b]
        if qb != 0.0:
            pb = 0.0
            for k in range(n_mem):
                pb += pi[m, o, b, k]
            g += qb * pb
    return g


@njit(cache=True)
def _values(block, lengths, pi, q, alpha, values):  # type: ignore[no-untyped-def]
    n, t_max = block.shape
    n_mem, _, n_act, _ = pi.shape
    u = np.empty(n_mem)
    for i in range(n):
        for s in range(t_max + 1):
            for m in range(n_mem):
                alpha[i, s, m] = 0.0
        for s in range(t_max):
            values[i, s] = 0.0
        alpha[i, 0, 0] = 1.0
        for s in range(lengths[i]):
            j = block[i, s]
            o, a = j // n_act, j % n_act
            v = 0.0
            for m in range(n_mem):
                v += alpha[i, s, m] * _g(pi, q, i, s, o, m)
            values[i, s] = v
            z = 0.0
            for k in range(n_mem):
                acc = 0.0
                for m in range(n_mem):
                    acc += alpha[i, s, m] * pi[m, o, a, k]
                u[k] = acc
                z += acc
            if z <= 0.0:  # an action the controller cannot take: nothing after it counts
                break
            for k in range(n_mem):
                alpha[i, s + 1, k] = u[k] / z


@njit(cache=True)
def _adjoint(block, lengths, pi, q, alpha, kappa, pibar):  # type: ignore[no-untyped-def]
    n = block.shape[0]
    n_mem, _, n_act, _ = pi.shape
    abar = np.empty(n_mem)
    nxt = np.empty(n_mem)
    ubar = np.empty(n_mem)
    for i in range(n):
        for m in range(n_mem):
            abar[m] = 0.0
        for s in range(lengths[i] - 1, -1, -1):
            j = block[i, s]
            o, a = j // n_act, j % n_act
            for m in range(n_mem):
                nxt[m] = 0.0
            live = False
            for m in range(n_mem):
                if abar[m] != 0.0:
                    live = True
            if live:  # back through alpha[s + 1] = u / z, u = alpha[s] B_s
                z = 0.0
                for k in range(n_mem):
                    for m in range(n_mem):
                        z += alpha[i, s, m] * pi[m, o, a, k]
                if z > 0.0:
                    dot = 0.0
                    for k in range(n_mem):
                        dot += abar[k] * alpha[i, s + 1, k]
                    for k in range(n_mem):
                        ubar[k] = (abar[k] - dot) / z
                    for m in range(n_mem):
                        acc = 0.0
                        for k in range(n_mem):
                            pibar[m, o, a, k] += alpha[i, s, m] * ubar[k]
                            acc += pi[m, o, a, k] * ubar[k]
                        nxt[m] = acc
            c = kappa[i, s]
            if c != 0.0:
                for m in range(n_mem):
                    nxt[m] += c * _g(pi, q, i, s, o, m)
                    ca = c * alpha[i, s, m]
                    for b in range(n_act):
                        for k in range(n_mem):
                            pibar[m, o, b, k] += ca * q[i, s, b]
            for m in range(n_mem):
                abar[m] = nxt[m]


def table_rows(block: IntArray, q_table: FloatArray) -> FloatArray:
    """The table ``q_table`` ``(O, A)`` as action values per step, ``(N, T, A)`` (0 past each
    length)."""
    n_act = q_table.shape[1]
    rows = q_table[np.maximum(block, 0) // n_act]
    return np.where((block >= 0)[:, :, None], rows, 0.0)


def control_values(
    block: IntArray, lengths: IntArray, pi: FloatArray, q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(V, alpha)``: V shape ``(N, T)``, the beliefs α̂ shape ``(N, T + 1, M)``."""
    n, t = block.shape
    if q.shape != (n, t, pi.shape[2]):
        raise ValueError(f"q must have shape {(n, t, pi.shape[2])}, got {q.shape}")
    alpha = np.empty((n, t + 1, pi.shape[0]))
    values = np.empty((n, t))
    _values(block, lengths, pi, np.ascontiguousarray(q, dtype=np.float64), alpha, values)
    return values, alpha


def control_adjoint(
    block: IntArray,
    lengths: IntArray,
    pi: FloatArray,
    q: FloatArray,
    alpha: FloatArray,
    kappa: FloatArray,
) -> FloatArray:
    r""":math:`\partial \sum_{i,s} \kappa_{i,s} V_{i,s} / \partial\pi`, shape ``(M, O, A, M)``.

    ``q`` ``(N, T, A)`` and ``alpha`` as given to and returned by
    :func:`control_values`; ``kappa`` ``(N, T)``.
    """
    pibar = np.zeros_like(pi)
    q = np.ascontiguousarray(q, dtype=np.float64)
    _adjoint(block, lengths, pi, q, alpha, np.ascontiguousarray(kappa), pibar)
    return pibar
