r"""The control-variate term of the doubly-robust per-decision estimator ``pdwis-dr``.

With :math:`\hat Q(o, a)` a table of action values and :math:`\hat\alpha_{i,s}`
the memory belief of history *i* before it acts at step *s* (the scaled forward
variable of :mod:`scarce.policies.kernels`, :math:`\hat\alpha_{i,0} = e_0`),

.. math:: V_{i,s} = \sum_m \hat\alpha_{i,s}(m)\, g(o_{i,s}, m), \qquad
          g(o, m) = \sum_a \hat Q(o, a) \sum_{m'} \pi(a, m' \mid m, o),

is :math:`\mathbb E_\theta[\hat Q(o_s, a_s) \mid h_{i,<s}, o_s]`: the action values
averaged over the controller's own choice at step *s*, memory marginalised.
:func:`control_values` computes ``V`` (shape ``(N, T)``, 0 past each length);
:func:`control_adjoint` the derivative of :math:`\sum_{i,s} \kappa_{i,s} V_{i,s}`
for fixed coefficients κ with respect to π (through α̂ and through *g*).

Arrays: ``block`` ``(N, T)`` int64 ``o·A + a`` (``-1`` past each length),
``lengths`` ``(N,)``, ``pi`` ``(M, O, A, M)`` probabilities, ``g`` ``(O, M)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scarce._types import FloatArray, IntArray

__all__ = ["control_adjoint", "control_values"]


@njit(cache=True)
def _values(block, lengths, pi, g, alpha, values):  # type: ignore[no-untyped-def]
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
                v += alpha[i, s, m] * g[o, m]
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
def _adjoint(block, lengths, pi, g, alpha, kappa, pibar, gbar):  # type: ignore[no-untyped-def]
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
                    nxt[m] += c * g[o, m]
                    gbar[o, m] += c * alpha[i, s, m]
            for m in range(n_mem):
                abar[m] = nxt[m]


def control_values(
    block: IntArray, lengths: IntArray, pi: FloatArray, g: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(V, alpha)``: V shape ``(N, T)``, the beliefs α̂ shape ``(N, T + 1, M)``."""
    n, t = block.shape
    alpha = np.empty((n, t + 1, pi.shape[0]))
    values = np.empty((n, t))
    _values(block, lengths, pi, g, alpha, values)
    return values, alpha


def control_adjoint(
    block: IntArray,
    lengths: IntArray,
    pi: FloatArray,
    q_table: FloatArray,
    g: FloatArray,
    alpha: FloatArray,
    kappa: FloatArray,
) -> FloatArray:
    r""":math:`\partial \sum_{i,s} \kappa_{i,s} V_{i,s} / \partial\pi`, shape ``(M, O, A, M)``.

    ``g`` and ``alpha`` as given to and returned by :func:`control_values`;
    ``q_table`` ``(O, A)`` the table *g* was made from; ``kappa`` ``(N, T)``.
    """
    pibar = np.zeros_like(pi)
    gbar = np.zeros_like(g)
    _adjoint(block, lengths, pi, g, alpha, np.ascontiguousarray(kappa), pibar, gbar)
    pibar += gbar.T[:, :, None, None] * q_table[None, :, :, None]
    return pibar
