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
``lengths`` ``(N,)``, ``pi`` ``(M, O, A, M)`` probabilities, ``q`` the action
values: per step ``(N, T, A)``, or a table ``(O, A)`` read at each step's
observation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from scarce._types import FloatArray, IntArray

__all__ = ["control_adjoint", "control_values"]


@njit(cache=True)
def _row(per_step, t_max, i, s, o):  # type: ignore[no-untyped-def]
    """The row of ``q`` that holds step s of history i: its own, or its observation's."""
    return i * t_max + s if per_step else o


@njit(cache=True)
def _g(pa, q, r, o, m):  # type: ignore[no-untyped-def]
    """g(m) for the action values ``q[r]``: averaged over the choice in memory m
    (``pa[m, o, b]`` = π(b | m, o), the next memory summed out)."""
    g = 0.0
    for b in range(pa.shape[2]):
        g += q[r, b] * pa[m, o, b]
    return g


@njit(cache=True)
def _values(block, lengths, pi, q, per_step, alpha, values):  # type: ignore[no-untyped-def]
    n, t_max = block.shape
    n_mem, _, n_act, _ = pi.shape
    pa = pi.sum(axis=3)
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
            r = _row(per_step, t_max, i, s, o)
            v = 0.0
            for m in range(n_mem):
                v += alpha[i, s, m] * _g(pa, q, r, o, m)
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
def _adjoint(block, lengths, pi, q, per_step, alpha, kappa, pibar):  # type: ignore[no-untyped-def]
    n, t_max = block.shape
    n_mem, n_obs, n_act, _ = pi.shape
    pa = pi.sum(axis=3)
    pabar = np.zeros((n_mem, n_obs, n_act))  # through g: the same for every next memory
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
                r = _row(per_step, t_max, i, s, o)
                for m in range(n_mem):
                    ca = c * alpha[i, s, m]
                    g = 0.0
                    for b in range(n_act):
                        qb = q[r, b]
                        g += qb * pa[m, o, b]
                        pabar[m, o, b] += ca * qb
                    nxt[m] += c * g
            for m in range(n_mem):
                abar[m] = nxt[m]
    for m in range(n_mem):
        for o in range(n_obs):
            for b in range(n_act):
                for k in range(n_mem):
                    pibar[m, o, b, k] += pabar[m, o, b]


def _rows(block: IntArray, pi: FloatArray, q: FloatArray) -> tuple[FloatArray, bool]:
    """``q`` as the kernels read it, ``(rows, A)``, and whether its rows are steps."""
    n, t = block.shape
    n_obs, n_act = pi.shape[1], pi.shape[2]
    if q.shape == (n_obs, n_act):
        return np.ascontiguousarray(q, dtype=np.float64), False
    if q.shape == (n, t, n_act):
        return np.ascontiguousarray(q, dtype=np.float64).reshape(n * t, n_act), True
    raise ValueError(
        f"q must be a table ({n_obs}, {n_act}) or per step ({n}, {t}, {n_act}), got {q.shape}"
    )


def control_values(
    block: IntArray, lengths: IntArray, pi: FloatArray, q: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(V, alpha)``: V shape ``(N, T)``, the beliefs α̂ shape ``(N, T + 1, M)``."""
    n, t = block.shape
    rows, per_step = _rows(block, pi, q)
    alpha = np.empty((n, t + 1, pi.shape[0]))
    values = np.empty((n, t))
    _values(block, lengths, pi, rows, per_step, alpha, values)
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
    rows, per_step = _rows(block, pi, q)
    _adjoint(block, lengths, pi, rows, per_step, alpha, np.ascontiguousarray(kappa), pibar)
    return pibar
