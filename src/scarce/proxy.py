r"""The proxy environment: stored trials that estimate any policy's value (paper §3).

Every trial is kept with the parameters of the policy that produced it. The
mixture (balance-heuristic) denominator
:math:`\log\Phi'_i = \log \frac1N \sum_j \Phi(h_i|\theta_j)` does not depend on
the policy being evaluated, so it is cached and updated when trials arrive:
the new history under every stored policy and every stored history under the
new policy — O(N) likelihood evaluations per added trial, never N × N.
Identical behaviour parameters are stored once with a multiplicity, and so
are identical histories (the likelihood of a history depends only on its
observations and actions): :meth:`Proxy.evaluate` costs one forward and one
adjoint pass over the distinct histories (paper Table ``evaluate``, with its
inner loop cached away). Exploitation trials of a near-deterministic policy in
a deterministic problem repeat exactly, so this often saves a third or more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scarce._objective import counts_objective, marginal_objective
from scarce.estimators import PER_DECISION, check_estimator, estimate
from scarce.experience import PAD, Episode, Experience
from scarce.policies.fsc import FiniteStateController
from scarce.policies.likelihood import (
    EncodedHistories,
    encode,
    forward,
    log_likelihood_matrix,
    score,
    uses_counts,
)

__all__ = ["Estimate", "Proxy"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Estimate:
    r"""The proxy's estimate of one policy.

    ``value``: estimated expected return; ``gradient``: its derivative with
    respect to ``theta`` (shape ``(P,)``); ``ess``: effective sample size of the
    importance weights; ``n``: number of stored trials used;
    ``log_mean_weight``: :math:`\log \frac1N \sum_i w_i`, the log of the IS
    estimate of 1 — near 0 when the stored trials cover ``theta`` well, very
    negative when ``theta`` lies far from all of them (WIS hides this);
    ``se``: estimated standard error of ``value``
    (:func:`scarce.estimators.standard_error`; NaN for per-decision estimators).
    """

    value: float
    gradient: FloatArray
    ess: float
    n: int
    log_mean_weight: float = 0.0
    se: float = float("nan")

    def lower_bound(self, lam: float) -> float:
        r""":math:`\hat V - \lambda\,\widehat{se}` (the plain value for λ = 0)."""
        return self.value - lam * self.se if lam else self.value


class _Rows:
    """A growable 2-D (or 1-D) array: amortised O(1) appends of row blocks."""

    def __init__(self, width: int | None, dtype: type, fill: float) -> None:
        self.width = width
        self.dtype = dtype
        self.fill = fill
        shape = (8,) if width is None else (8, width)
        self.buf: np.ndarray = np.full(shape, fill, dtype=dtype)
        self.n = 0

    def view(self) -> np.ndarray:
        return self.buf[: self.n]

    def widen(self, width: int) -> None:
        assert self.width is not None
        if width <= self.width:
            return
        new: np.ndarray = np.full((self.buf.shape[0], width), self.fill, dtype=self.dtype)
        new[:, : self.width] = self.buf
        self.buf, self.width = new, width

    def append(self, rows: np.ndarray) -> None:
        k = rows.shape[0]
        if self.n + k > self.buf.shape[0]:
            cap = max(2 * self.buf.shape[0], self.n + k)
            shape = (cap,) if self.width is None else (cap, self.width)
            new: np.ndarray = np.full(shape, self.fill, dtype=self.dtype)
            new[: self.n] = self.buf[: self.n]
            self.buf = new
        if self.width is None:
            self.buf[self.n : self.n + k] = rows
        else:
            self.buf[self.n : self.n + k, : rows.shape[1]] = rows
        self.n += k


class Proxy:
    r"""Stored trials plus cached mixture denominators: estimates of any policy.

    Parameters
    ----------
    policy:
        The policy class whose parameters are evaluated (and which produced
        the trials: behaviour parameters are in the same space).
    estimator:
        ``"wis"`` (default, the paper's), ``"is"``, ``"pdis"`` or ``"pdwis"``
        (per-decision: prefix likelihoods with per-prefix mixture denominators).
    """

    def __init__(self, policy: FiniteStateController, estimator: str = "wis") -> None:
        if not isinstance(policy, FiniteStateController):
            raise TypeError("policy must be a ReactivePolicy or FiniteStateController")
        self.policy = policy
        self.estimator = check_estimator(estimator)
        self._per_decision = estimator in PER_DECISION
        self._counts = uses_counts(policy)
        self._discount: float | None = None
        self._t = 0
        self._obs = _Rows(0, np.int64, PAD)
        self._act = _Rows(0, np.int64, PAD)
        self._mem = _Rows(1, np.int64, PAD)
        self._rew = _Rows(0, np.float64, 0.0)
        self._disc_rew = _Rows(0, np.float64, 0.0)
        self._index = _Rows(0, np.int64, -1)
        self._block = _Rows(0, np.int64, -1)
        width = policy.n_params if self._counts else policy.n_obs * policy.n_actions
        self._counts_rows = _Rows(width, np.float64, 0.0)  # choice or (o, a) counts
        self._lengths = _Rows(None, np.int64, 0)
        self._returns = _Rows(None, np.float64, 0.0)
        self._behaviour = _Rows(None, np.int64, 0)
        self._log_sum = _Rows(None, np.float64, -np.inf)  # log sum_u n_u Phi(h_i|theta_u)
        self._log_sum_prefix = _Rows(0, np.float64, -np.inf)
        # logged trials: their own behaviour log-likelihoods (NaN for scarce's trials)
        self._fixed_den = _Rows(None, np.float64, np.nan)
        self._fixed_den_prefix = _Rows(0, np.float64, np.nan)
        self._n_mix = 0
        self._n_fixed = 0
        self._thetas = _Rows(policy.n_params, np.float64, 0.0)
        self._multiplicity: list[int] = []
        self._lookup: dict[bytes, int] = {}
        self._alpha_buf: FloatArray | None = None
        # Distinct histories (marginal-memory, full-history estimators): the
        # likelihood passes run over these and are scattered to the N trials.
        self._dedup = not self._counts and not self._per_decision
        self._ublock = _Rows(0, np.int64, -1)
        self._ulengths = _Rows(None, np.int64, 0)
        self._ucounts = _Rows(policy.n_obs * policy.n_actions, np.float64, 0.0)
        self._hid = _Rows(None, np.int64, 0)
        self._hkeys: dict[bytes, int] = {}

    # ------------------------------------------------------------- queries
    def __len__(self) -> int:
        return self._lengths.n

    def __repr__(self) -> str:
        return (
            f"Proxy({self.policy.describe()}, estimator={self.estimator!r}, "
            f"n={len(self)}, distinct behaviour policies={len(self._multiplicity)}, "
            f"distinct histories={self.n_distinct_histories})"
        )

    @property
    def experience(self) -> Experience:
        """The stored trials as one :class:`Experience` (a copy)."""
        if len(self) == 0:
            return Experience.empty(self._discount or 1.0)
        return Experience(
            self._obs.view().copy(), self._act.view().copy(), self._rew.view().copy(),
            self._mem.view().copy(), self._lengths.view().copy(), self._returns.view().copy(),
            self._discount or 1.0,
        )  # fmt: skip

    @property
    def behaviour_thetas(self) -> FloatArray:
        """Parameters of the policy that produced each stored trial, shape ``(N, P)``.

        Rows of logged trials (:meth:`extend_logged`) are NaN.
        """
        ids = self._behaviour.view()
        out = np.full((len(ids), self.policy.n_params), np.nan)
        mine = ids >= 0
        out[mine] = self._thetas.view()[ids[mine]]
        return out

    @property
    def n_distinct_histories(self) -> int:
        """Number of histories the likelihood passes run over (distinct ones, when deduplicated)."""
        return self._ulengths.n if self._dedup else len(self)

    @property
    def distinct_thetas(self) -> FloatArray:
        """The distinct behaviour parameters, shape ``(U, P)``."""
        return self._thetas.view().copy()

    @property
    def log_denominators(self) -> FloatArray:
        r"""Cached :math:`\log\Phi'_i = \log\frac1N\sum_j\Phi(h_i|\theta_j)`, shape ``(N,)``."""
        return self._log_den()

    @property
    def log_denominators_prefix(self) -> FloatArray:
        """Per-prefix mixture denominators, shape ``(N, T)`` (per-decision estimators only)."""
        if not self._per_decision:
            raise AttributeError("prefix denominators are kept only for 'pdis' and 'pdwis'")
        return self._log_den_prefix()

    def _workspace(self) -> FloatArray | None:
        """A reusable (N, T+1, M) buffer for the forward pass (marginal path only)."""
        if self._counts:
            return None
        rows = self._ulengths.n if self._dedup else len(self)
        shape = (rows, self._t + 1, self.policy.n_memory)
        buf = self._alpha_buf
        if buf is None or buf.shape[1:] != shape[1:] or buf.shape[0] < shape[0]:
            cap = max(shape[0], 2 * (buf.shape[0] if buf is not None else 0))
            buf = np.empty((cap, *shape[1:]))
            self._alpha_buf = buf
        return buf[: shape[0]]

    def _encoded(self) -> EncodedHistories:
        """The histories the likelihood passes run over (the distinct ones if deduplicated)."""
        if self._dedup:
            return EncodedHistories(
                self._ublock.view(), self._ulengths.view(), None, self._ucounts.view()
            )
        return EncodedHistories(
            self._block.view(), self._lengths.view(),
            self._index.view() if self._counts else None, self._counts_rows.view(),
        )  # fmt: skip

    def _history_index(self) -> np.ndarray | None:
        """Row of :meth:`_encoded` holding each trial's history, ``(N,)``; None without dedup."""
        return self._hid.view() if self._dedup else None

    def _scatter(self, per_row: FloatArray) -> FloatArray:
        """Values per row of :meth:`_encoded` → values per trial."""
        hid = self._history_index()
        return per_row if hid is None else per_row[hid]

    def _gather(self, coef: FloatArray) -> FloatArray:
        """Coefficients per trial → summed per row of :meth:`_encoded`."""
        hid = self._history_index()
        if hid is None:
            return coef
        return np.bincount(hid, weights=coef, minlength=self._ulengths.n).astype(np.float64)

    # ------------------------------------------------------------- updates
    def add(self, theta: ArrayLike, episode: Episode | Experience) -> None:
        """Store one trial produced by the policy ``theta``."""
        theta = self.policy.check_theta(theta)
        if isinstance(episode, Episode):
            exp = Experience.from_episodes([episode])
        elif isinstance(episode, Experience):
            exp = episode
        else:
            raise TypeError("episode must be an Episode (or an Experience of one trial)")
        if len(exp) != 1:
            raise ValueError(f"add takes one trial, got {len(exp)}; use extend for many")
        self.extend(theta[None, :], exp)

    def extend(self, thetas: ArrayLike, experience: Experience) -> None:
        """Store trials ``experience`` produced by ``thetas``.

        ``thetas`` has shape ``(K, P)`` (one row per trial) or ``(P,)`` (one
        policy produced them all).

        All input is checked before anything is stored: a rejected call leaves
        the proxy unchanged.
        """
        if not isinstance(experience, Experience):
            raise TypeError("experience must be a scarce.Experience")
        k = len(experience)
        th = np.asarray(thetas, dtype=np.float64)
        if th.ndim == 1:
            th = np.broadcast_to(th, (k, th.shape[0]))
        if th.ndim != 2 or th.shape != (k, self.policy.n_params):
            raise ValueError(
                f"thetas must have shape ({k}, {self.policy.n_params}) (one row per trial) "
                f"or ({self.policy.n_params},); got {np.shape(thetas)}"
            )
        for row in th:
            self.policy.check_theta(row)
        if self._discount is not None and k and experience.discount != self._discount:
            raise ValueError(
                f"experience has discount {experience.discount}, the proxy holds {self._discount}"
            )
        new = encode(self.policy, experience)  # validates sizes
        if k == 0:
            return
        self._commit(th, experience, new)

    def _commit(self, th: FloatArray, exp: Experience, new: EncodedHistories) -> None:
        k = len(exp)
        n_old = len(self)
        # Distinct behaviour policies after the update, and the multiplicity of new ones.
        ids = np.empty(k, dtype=np.int64)
        added: list[np.ndarray] = []
        mult = list(self._multiplicity)
        lookup = dict(self._lookup)
        for q in range(k):
            key = np.ascontiguousarray(th[q]).tobytes()
            u = lookup.get(key)
            if u is None:
                u = len(mult)
                lookup[key] = u
                mult.append(0)
                added.append(th[q])
            mult[u] += 1
            ids[q] = u
        all_thetas = np.concatenate([self._thetas.view(), np.array(added).reshape(-1, th.shape[1])])
        log_mult = np.log(np.asarray(mult, dtype=np.float64))
        # (1) new histories under every distinct policy.
        t_new = max(new.horizon, self._t)
        pd = self._per_decision
        mat = log_likelihood_matrix(self.policy, all_thetas, new, prefix=pd)
        if pd:
            mat = _pad_prefix(mat, t_new)  # (K, U, T)
            new_sum_prefix = _logsumexp(mat + log_mult[None, :, None], axis=1)
            new_sum = new_sum_prefix[:, -1] if t_new else np.zeros(k)
        else:
            new_sum = _logsumexp(mat + log_mult[None, :], axis=1)
        # (2) stored histories under the behaviour policies of the new trials.
        if n_old:
            uniq, per = np.unique(ids, return_counts=True)
            old = self._encoded()
            n_rows = len(old)
            hist = np.repeat(np.arange(n_rows), uniq.size)
            pol = np.tile(uniq, n_rows)
            extra = log_likelihood_matrix(
                self.policy, all_thetas, old, pairs=(hist, pol), prefix=pd
            )
            log_per = np.tile(np.log(per.astype(np.float64)), n_rows)
            if pd:
                extra = extra.reshape(n_rows, uniq.size, -1)
                extra = extra + log_per.reshape(n_rows, -1)[:, :, None]
                upd_prefix = _logsumexp(extra, axis=1)
            else:
                extra = extra.reshape(n_rows, uniq.size) + log_per.reshape(n_rows, -1)
                upd = self._scatter(_logsumexp(extra, axis=1))
        # --- everything computed: now mutate.
        self._grow(t_new)
        if n_old:
            if pd:
                self._log_sum_prefix.buf[:n_old] = np.logaddexp(
                    self._log_sum_prefix.buf[:n_old], _pad_prefix(upd_prefix, self._t)
                )
                self._log_sum.buf[:n_old] = self._log_sum_prefix.buf[:n_old, -1]
            else:
                self._log_sum.buf[:n_old] = np.logaddexp(self._log_sum.buf[:n_old], upd)
        self._append(exp, new, ids, new_sum, new_sum_prefix if pd else None)
        self._fixed_den.append(np.full(k, np.nan))
        if pd:
            self._fixed_den_prefix.append(np.full((k, 1), np.nan))
        self._n_mix += k
        if added:
            self._thetas.append(np.array(added))
        self._multiplicity = mult
        self._lookup = lookup

    def _grow(self, t_new: int) -> None:
        """Widen the step axis to ``t_new`` (prefix sums frozen at their last value)."""
        if t_new <= self._t:
            return
        n_old = len(self)
        for rows in (self._obs, self._act, self._rew, self._disc_rew, self._index, self._block,
                     self._ublock):  # fmt: skip
            rows.widen(t_new)
        self._mem.widen(t_new + 1)
        if self._per_decision:
            for rows in (self._log_sum_prefix, self._fixed_den_prefix):
                last = rows.buf[:n_old, self._t - 1 : self._t].copy() if self._t else None
                rows.widen(t_new)
                if last is not None and n_old:
                    rows.buf[:n_old, self._t :] = last
        self._t = t_new

    def _append(
        self,
        exp: Experience,
        new: EncodedHistories,
        ids: np.ndarray,
        log_sum: FloatArray,
        log_sum_prefix: FloatArray | None,
    ) -> None:
        self._obs.append(exp.observations)
        self._act.append(exp.actions)
        self._rew.append(exp.rewards)
        self._mem.append(exp.memories)
        steps = np.arange(exp.horizon)
        self._disc_rew.append(exp.rewards * exp.discount ** steps[None, :])
        if self._dedup:  # the likelihood data live in the distinct-history rows only
            self._hid.append(self._history_ids(new))
        else:
            self._block.append(new.block)
            self._counts_rows.append(new.counts)
        if new.index is not None:
            self._index.append(new.index)
        self._lengths.append(exp.lengths)
        self._returns.append(exp.returns)
        self._behaviour.append(ids)
        self._log_sum.append(log_sum)
        if log_sum_prefix is not None:
            self._log_sum_prefix.append(_pad_prefix(log_sum_prefix, self._t))
        self._discount = exp.discount

    def _history_ids(self, new: EncodedHistories) -> np.ndarray:
        """Distinct-history rows of new histories, storing the unseen ones."""
        ids = np.empty(len(new), dtype=np.int64)
        fresh: list[int] = []
        for q in range(len(new)):
            key = new.block[q, : new.lengths[q]].tobytes()
            u = self._hkeys.get(key)
            if u is None:
                u = self._ulengths.n + len(fresh)
                self._hkeys[key] = u
                fresh.append(q)
            ids[q] = u
        if fresh:
            self._ublock.append(new.block[fresh])
            self._ulengths.append(new.lengths[fresh])
            self._ucounts.append(new.counts[fresh])
        return ids

    def extend_logged(self, experience: Experience, log_behaviour: ArrayLike) -> None:
        r"""Store trials logged by another system, with the probabilities it gave its actions.

        ``log_behaviour[i, t]`` is :math:`\log \Pr(a_t \mid \text{history})` under the
        logging policy (shape ``(K, T)``, 0 past each end). Such trials are weighted
        by their own behaviour likelihood, :math:`\Phi(h|\theta)/\Phi_b(h)`, since the
        logging policy cannot be evaluated on other histories; the trials of
        scarce's own policies keep their mixture denominator over scarce's
        policies. Both parts are unbiased, so their union is too.
        """
        if not isinstance(experience, Experience):
            raise TypeError("experience must be a scarce.Experience")
        k = len(experience)
        lb = np.asarray(log_behaviour, dtype=np.float64)
        if lb.shape != (k, experience.horizon):
            raise ValueError(
                f"log_behaviour must have shape ({k}, {experience.horizon}), got {lb.shape}"
            )
        valid = np.arange(experience.horizon)[None, :] < experience.lengths[:, None]
        if np.any(valid & ~(lb <= 0.0)):
            i, t = (int(x) for x in np.argwhere(valid & ~(lb <= 0.0))[0])
            raise ValueError(f"episode {i}, step {t}: log behaviour probability {lb[i, t]} > 0")
        if self._discount is not None and k and experience.discount != self._discount:
            raise ValueError(
                f"experience has discount {experience.discount}, the proxy holds {self._discount}"
            )
        new = encode(self.policy, experience)
        if k == 0:
            return
        prefix = np.cumsum(np.where(valid, lb, 0.0), axis=1)
        self._grow(max(new.horizon, self._t))
        self._append(experience, new, np.full(k, -1, dtype=np.int64), np.full(k, -np.inf),
                     np.full((k, 1), -np.inf) if self._per_decision else None)  # fmt: skip
        self._fixed_den.append(prefix[:, -1] if prefix.shape[1] else np.zeros(k))
        if self._per_decision:
            self._fixed_den_prefix.append(_pad_prefix(prefix, self._t))
        self._n_fixed += k

    def _log_den(self) -> FloatArray:
        den = self._log_sum.view() - np.log(max(self._n_mix, 1))
        if self._n_fixed:
            fixed = self._fixed_den.view()
            den = np.where(np.isnan(fixed), den, fixed)
        return den

    def _log_den_prefix(self) -> FloatArray:
        den = self._log_sum_prefix.view() - np.log(max(self._n_mix, 1))
        if self._n_fixed:
            fixed = self._fixed_den_prefix.view()
            den = np.where(np.isnan(fixed), den, fixed)
        return den

    # ---------------------------------------------------------- evaluation
    def evaluate(self, theta: ArrayLike, *, gradient: bool = True, lcb: float = 0.0) -> Estimate:
        r"""The proxy's estimate of the policy ``theta``: value, gradient, ESS, standard error.

        O(N) in the number of stored trials (one compiled call for ``is`` and
        ``wis``). With ``gradient=False`` the gradient is an empty array and
        only the forward pass runs. With ``lcb`` = λ > 0 the gradient is that
        of the lower confidence bound :math:`\hat V - \lambda\,\widehat{se}`
        (see :func:`scarce.estimators.standard_error`; full-history estimators
        only); ``value`` stays the plain estimate. Raises ``ValueError`` when
        nothing is stored or theta has the wrong length.
        """
        n = len(self)
        if n == 0:
            raise ValueError(
                "the proxy holds no trials yet; add some with proxy.add(theta, episode)"
            )
        if not lcb >= 0.0:
            raise ValueError(f"lcb must be >= 0, got {lcb!r}")
        if self._per_decision:
            if lcb:
                raise ValueError("lcb needs a full-history estimator ('is' or 'wis')")
            return self._evaluate_prefix(theta, gradient)
        policy = self.policy
        theta = policy.check_theta(theta)
        grad = np.zeros(policy.n_params)
        weighted = self.estimator == "wis"
        args = (self._log_den(), self._returns.view(), weighted, float(lcb), gradient)
        if self._counts:
            rows = policy.n_memory * policy.n_obs
            value, ess, log_mean, se = counts_objective(
                theta, rows, policy.n_choices, policy.floor, self._counts_rows.view(), *args, grad
            )
        else:
            fn = marginal_objective(policy.n_memory)
            value, ess, log_mean, se = fn(
                theta, policy.n_obs, policy.n_actions, policy.floor, self._ublock.view(),
                self._ulengths.view(), self._ucounts.view(), self._hid.view(), *args,
                self._workspace(), grad,
            )  # fmt: skip
        return Estimate(
            float(value), grad if gradient else np.zeros(0), float(ess), n, float(log_mean),
            float(se),
        )  # fmt: skip

    def _evaluate_prefix(self, theta: ArrayLike, gradient: bool) -> Estimate:
        """Per-decision estimators: prefix likelihoods and per-step coefficients."""
        fwd = forward(self.policy, theta, self._encoded(), prefix=True, workspace=self._workspace())
        assert fwd.prefix is not None
        log_den = self._log_den_prefix()
        with np.errstate(invalid="ignore"):
            log_w = np.where(np.isfinite(fwd.prefix), fwd.prefix - log_den, -np.inf)
        out = estimate(self.estimator, log_w, self._disc_rew.view())
        log_mean = _log_mean_exp(log_w[:, -1])
        grad = score(fwd, out.coef) if gradient else np.zeros(0)
        return Estimate(out.value, grad, out.ess, len(self), log_mean)

    def log_weights(self, theta: ArrayLike) -> FloatArray:
        r"""Log importance weights :math:`\log\Phi(h_i|\theta) - \log\Phi'_i`, shape ``(N,)``."""
        fwd = forward(self.policy, theta, self._encoded(), prefix=False)
        return self._scatter(fwd.loglik) - self.log_denominators

    def score(self, theta: ArrayLike, coef: ArrayLike) -> FloatArray:
        r""":math:`\sum_i c_i \nabla_\theta \log\Phi(h_i|\theta)` over the stored trials.

        ``coef`` has shape ``(N,)``; the result ``(P,)``.
        """
        c = np.asarray(coef, dtype=np.float64)
        if c.shape != (len(self),):
            raise ValueError(f"coef must have shape ({len(self)},), got {c.shape}")
        return score(forward(self.policy, theta, self._encoded(), prefix=False), self._gather(c))

    def value(self, theta: ArrayLike) -> float:
        """Estimated value only (no gradient)."""
        return self.evaluate(theta, gradient=False).value

    def values(self, thetas: ArrayLike) -> FloatArray:
        """Estimated values of many policies at once, shape ``(G,)`` for ``thetas`` ``(G, P)``.

        Vectorised over policies for full-history estimators (``is``, ``wis``);
        per-decision estimators evaluate one policy at a time.
        """
        th = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        if th.shape[1] != self.policy.n_params:
            raise ValueError(f"thetas must have shape (G, {self.policy.n_params}), got {th.shape}")
        if len(self) == 0:
            raise ValueError(
                "the proxy holds no trials yet; add some with proxy.add(theta, episode)"
            )
        if self._per_decision:
            return np.array([self.value(x) for x in th])
        ll = self._scatter(log_likelihood_matrix(self.policy, th, self._encoded()))  # (N, G)
        log_w = ll - self.log_denominators[:, None]
        top = np.max(log_w, axis=0, keepdims=True)
        top = np.where(np.isfinite(top), top, 0.0)
        w = np.exp(log_w - top)
        r = self._returns.view()
        if self.estimator == "is":
            return (r @ w) * np.exp(top[0]) / len(self)
        total = w.sum(axis=0)
        return np.divide(r @ w, total, out=np.zeros_like(total), where=total > 0)


def _log_mean_exp(x: FloatArray) -> float:
    top = float(np.max(x)) if x.size else -np.inf
    if not np.isfinite(top):
        return -np.inf
    return top + float(np.log(np.mean(np.exp(x - top))))


def _logsumexp(x: FloatArray, axis: int) -> FloatArray:
    top = np.max(x, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.squeeze(top, axis=axis) + np.log(np.sum(np.exp(x - top), axis=axis))


def _pad_prefix(x: FloatArray, t: int) -> FloatArray:
    """Extend prefix log-likelihoods along the last axis to length ``t`` by freezing."""
    if x.shape[-1] >= t:
        return x
    if x.shape[-1] == 0:
        return np.zeros((*x.shape[:-1], t))
    pad = np.repeat(x[..., -1:], t - x.shape[-1], axis=-1)
    return np.concatenate([x, pad], axis=-1)
