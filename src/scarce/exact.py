r"""Exact expected return of a controller on a tabular model (DESIGN §5).

The joint distribution over (state s, memory m, current observation o) is
propagated through the product chain. The observation is part of the chain
state because it depends on the last action and the arrival state. One step
visits every stored transition once per memory pair, :math:`O(\mathrm{nnz}(TO)\,
|M|^2)` with ``TO`` the model's :attr:`~scarce.TabularPOMDP.transition_observation`
matrix, so sparse models (tag, RockSample) cost what they store, not :math:`S^2`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import linalg as splinalg

from scarce._types import FloatArray
from scarce._validate import check_positive_int
from scarce.envs.model import TabularPOMDP, check_distribution

__all__ = ["Chain", "exact_value", "trial_horizon", "value_curve"]


#: Probabilities below this are not propagated by :func:`value_curve`: they never
#: change a sum of order 1e-30 or more in float64, and their products, subnormal
#: numbers, would slow every step down ~2x (tag, a learned controller).
_NEGLIGIBLE = 1e-280

#: Largest chain (S·M·O states) solved densely; larger ones iteratively.
DENSE_CHAIN = 3000


def _check_table(model: TabularPOMDP, probabilities: ArrayLike) -> FloatArray:
    pi = np.asarray(probabilities, dtype=np.float64)
    n_o, n_a = model.n_observations, model.n_actions
    if pi.ndim == 2 and pi.shape == (n_o, n_a):
        pi = pi.reshape(1, n_o, n_a, 1)
    if pi.ndim != 4 or pi.shape[1:3] != (n_o, n_a) or pi.shape[0] != pi.shape[3]:
        raise ValueError(
            f"probabilities must have shape (M, {n_o}, {n_a}, M) — (memory, observation, "
            f"action, next memory) for this model — got {pi.shape}"
        )
    m = pi.shape[0]
    check_distribution("probabilities", pi.reshape(m, n_o, n_a * m), tolerance=1e-9)
    return pi


def _initial(model: TabularPOMDP, n_memory: int) -> FloatArray:
    d = np.zeros((model.n_states, n_memory, model.n_observations))
    d[:, 0, :] = model.start[:, None] * model.initial_observations
    return d


def value_curve(model: TabularPOMDP, probabilities: ArrayLike, horizon: int) -> FloatArray:
    r"""Expected discounted return accumulated after each step, shape ``(horizon,)``.

    Entry ``t`` is :math:`\mathbb{E} \sum_{u \le t} \gamma^u r_u`; the last entry is
    the ``horizon``-step value.
    """
    pi = _check_table(model, probabilities)
    check_positive_int("horizon", horizon)
    reward_sa = np.ascontiguousarray(model.expected_rewards().T)  # (S, A)
    to = model.transition_observation
    d0 = _initial(model, pi.shape[0])
    # the (s, o) pairs the chain can ever occupy, as CSR over s: the forward pass
    # visits those only (tag: 1.7 % of S·O), in the order of the full loop
    reach = np.zeros(model.n_states * model.n_observations, dtype=bool)
    reach[to.indices] = True
    reach |= d0[:, 0, :].ravel() > 0
    s_of, o_of = np.divmod(np.flatnonzero(reach), model.n_observations)
    support_ptr = np.searchsorted(s_of, np.arange(model.n_states + 1)).astype(np.int64)
    col_s, col_o = np.divmod(to.indices.astype(np.int64), model.n_observations)
    return _curve_kernel(
        d0,
        np.ascontiguousarray(pi),
        reward_sa,
        to.indptr.astype(np.int64),
        col_s,
        col_o,
        to.data,
        support_ptr,
        o_of.astype(np.int64),
        model.discount,
        int(horizon),
    )


@njit(cache=True)
def _curve_kernel(
    d0: FloatArray,
    pi: FloatArray,
    reward_sa: FloatArray,
    indptr: NDArray[np.int64],
    col_s: NDArray[np.int64],
    col_o: NDArray[np.int64],
    data: FloatArray,
    support_ptr: NDArray[np.int64],
    support_o: NDArray[np.int64],
    discount: float,
    horizon: int,
) -> FloatArray:  # pragma: no cover - compiled
    """Forward pass of the (s, m, o) chain; ``d0`` (S, M, O); TO as CSR (A·S, S·O)
    with each column split into its state ``col_s`` and observation ``col_o``.

    ``support_o[support_ptr[s]:support_ptr[s + 1]]`` lists the observations
    state ``s`` can be seen with; ``d`` is zero elsewhere.
    """
    n_s, n_m = d0.shape[0], d0.shape[1]
    n_a = pi.shape[2]
    d = d0.copy()
    q = np.zeros((n_s, n_a, n_m))  # zero again after each step's scatter
    out = np.empty(horizon)
    total = 0.0
    scale = 1.0
    for t in range(horizon):
        # q[s, a, n] = P(state s, action a, next memory n) at step t
        for s in range(n_s):
            for m in range(n_m):
                for j in range(support_ptr[s], support_ptr[s + 1]):
                    o = support_o[j]
                    w = d[s, m, o]
                    if w < _NEGLIGIBLE:
                        continue
                    for a in range(n_a):
                        for n in range(n_m):
                            q[s, a, n] += w * pi[m, o, a, n]
        step = 0.0
        for s in range(n_s):
            for a in range(n_a):
                acc = 0.0
                for n in range(n_m):
                    acc += q[s, a, n]
                step += acc * reward_sa[s, a]
        total += scale * step
        out[t] = total
        for s in range(n_s):
            for j in range(support_ptr[s], support_ptr[s + 1]):
                for m in range(n_m):
                    d[s, m, support_o[j]] = 0.0
        for s in range(n_s):
            for a in range(n_a):
                row = a * n_s + s
                for n in range(n_m):
                    w = q[s, a, n]
                    q[s, a, n] = 0.0
                    if w < _NEGLIGIBLE:
                        continue
                    for k in range(indptr[row], indptr[row + 1]):
                        d[col_s[k], n, col_o[k]] += w * data[k]
        scale *= discount
    return out


class Chain:
    r"""The (s, m, o) chain of a model under a controller table ``pi`` (M, O, A, M).

    Arrays over chain states have shape ``(S, M, O)``; the chain matrix is
    :math:`P[(s,m,o), (s',m',o')] = \sum_a \pi(a, m' | m, o)\, T(s'|s,a)\, O(o'|a,s')`.
    Only products with ``P`` and its transpose are formed (cost
    :math:`O(\mathrm{nnz}(TO)\, M + S M^2 O A)`), except for small chains, which
    are solved densely.
    """

    def __init__(self, model: TabularPOMDP, pi: FloatArray) -> None:
        self.model = model
        self.pi = pi
        self.n_s, self.n_o, self.n_a = model.n_states, model.n_observations, model.n_actions
        self.n_m = pi.shape[0]
        self.shape = (self.n_s, self.n_m, self.n_o)
        self.size = self.n_s * self.n_m * self.n_o
        self.to = model.transition_observation
        self.pi_mat = pi.reshape(self.n_m * self.n_o, self.n_a * self.n_m)
        self.reward = model.expected_rewards()  # (A, S)
        self._system: FloatArray | None = None

    def act(self, d: FloatArray) -> FloatArray:
        """``q[s, a, m']`` = Σ_{m,o} d[s, m, o] π[m, o, a, m'], from (S, M, O) to (S, A, M)."""
        return (d.reshape(self.n_s, -1) @ self.pi_mat).reshape(self.n_s, self.n_a, self.n_m)

    def average(self, g: FloatArray) -> FloatArray:
        """``v[s, m, o]`` = Σ_{a,m'} π[m, o, a, m'] g[s, a, m'], from (S, A, M) to (S, M, O)."""
        return (g.reshape(self.n_s, -1) @ self.pi_mat.T).reshape(self.shape)

    def forward(self, d: FloatArray) -> FloatArray:
        """One step of the occupancy, :math:`P^T d`: (S, M, O) to (S, M, O)."""
        q = self.act(d).transpose(1, 0, 2).reshape(self.n_a * self.n_s, self.n_m)
        nxt = self.model.observation_transition @ q  # (S·O, M)
        return nxt.reshape(self.n_s, self.n_o, self.n_m).transpose(0, 2, 1)

    def lookahead(self, v: FloatArray) -> FloatArray:
        """``f[s, a, m']`` = Σ_{s',o'} TO[(a, s), (s', o')] v[s', m', o'], (S, M, O) → (S, A, M)."""
        vq = v.transpose(0, 2, 1).reshape(self.n_s * self.n_o, self.n_m)
        return (self.to @ vq).reshape(self.n_a, self.n_s, self.n_m).transpose(1, 0, 2)

    def q_values(self, v: FloatArray) -> FloatArray:
        """``G[s, a, m']`` = r(a, s) + γ lookahead(v): the value of acting, (S, A, M)."""
        return self.reward.T[:, :, None] + self.model.discount * self.lookahead(v)

    def rewards(self) -> FloatArray:
        """Expected reward of each chain state, (S, M, O)."""
        return self.average(
            np.broadcast_to(self.reward.T[:, :, None], (self.n_s, self.n_a, self.n_m))
        )

    def _dense_system(self) -> FloatArray:
        r""":math:`I - \gamma P` as a dense array (small chains; built once per chain)."""
        if self._system is None:
            to = self.to.toarray().reshape(self.n_a, self.n_s, self.n_s, self.n_o)
            p = np.einsum("moan,astp->smotnp", self.pi, to, optimize=True)
            p = p.reshape(self.size, self.size)
            self._system = np.eye(self.size) - self.model.discount * p
        return self._system

    def solve(self, rhs: FloatArray, transpose: bool = False) -> FloatArray:
        r"""Solve :math:`(I - \gamma P) x = b` (or with :math:`P^T`); ``rhs`` and result (S, M, O).

        Dense LU up to :data:`DENSE_CHAIN` unknowns, else matrix-free BiCGSTAB
        (the system is diagonally dominant for :math:`\gamma < 1`) to a relative
        residual of 1e-13, with LGMRES as the fallback.
        """
        gamma = self.model.discount
        b = np.ascontiguousarray(rhs).ravel()
        if self.size <= DENSE_CHAIN:
            a_mat = self._dense_system()
            x = np.linalg.solve(a_mat.T if transpose else a_mat, b)
            return np.asarray(x, dtype=np.float64).reshape(self.shape)
        step = self.forward if transpose else (lambda v: self.average(self.lookahead(v)))
        op = splinalg.LinearOperator(
            (self.size, self.size),
            matvec=lambda x: x - gamma * step(x.reshape(self.shape)).ravel(),
            dtype=np.float64,
        )
        x, info = splinalg.bicgstab(op, b, rtol=1e-13, atol=0.0, maxiter=10 * self.size)
        if info != 0:  # pragma: no cover - not seen on the shipped benchmarks
            x, info = splinalg.lgmres(op, b, rtol=1e-13, atol=0.0, maxiter=1000)
            if info != 0:
                raise RuntimeError(f"the chain's linear system did not converge (info {info})")
        return np.asarray(x, dtype=np.float64).reshape(self.shape)


def trial_horizon(model: TabularPOMDP, horizon: int | None = None) -> int | None:
    """The number of steps a trial lasts: ``horizon`` if given, else the model's.

    Exact values reported beside estimates from trials use this horizon, so the
    two are on the same basis (an infinite-horizon value only on request).
    """
    return horizon if horizon is not None else model.horizon


def exact_value(model: TabularPOMDP, probabilities: ArrayLike, horizon: int | None = None) -> float:
    r"""Expected return of the controller ``probabilities`` on ``model``.

    ``probabilities`` is the table :math:`\pi(a, m' \mid m, o)` of shape
    ``(M, O, A, M)`` (as from ``policy.probabilities(theta)``); a reactive
    ``(O, A)`` table is accepted too. Memory starts in state 0.

    * ``horizon`` given: the ``horizon``-step return, discounted by ``model.discount``.
    * ``horizon=None`` and ``model.discount < 1``: the infinite-horizon discounted
      value, by one linear solve over (state, memory, observation).
    * ``horizon=None`` and discount 1: ``model.horizon`` steps (error if None).
    """
    pi = _check_table(model, probabilities)
    if horizon is not None:
        return float(value_curve(model, pi, horizon)[-1])
    if model.discount < 1.0:
        return _infinite_horizon(model, pi)
    if model.horizon is None:
        raise ValueError(
            "the model is undiscounted and has no horizon: its value is undefined; pass horizon=H"
        )
    return float(value_curve(model, pi, model.horizon)[-1])


def _infinite_horizon(model: TabularPOMDP, pi: FloatArray) -> float:
    chain = Chain(model, pi)
    return float(np.sum(_initial(model, pi.shape[0]) * chain.solve(chain.rewards())))
