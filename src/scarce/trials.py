r"""Stored trials: buffers, de-duplication and the cached mixture denominators (paper §3).

Every trial is kept with the parameters of the policy that produced it. The
mixture (balance-heuristic) denominator
:math:`\log\Phi'_i = \log \frac1N \sum_j \Phi(h_i|\theta_j)` does not depend on
the policy being evaluated, so it is cached and updated when trials arrive:
the new history under every stored policy and every stored history under the
new policy — O(N) likelihood evaluations per added trial, never N × N.
Identical behaviour parameters are stored once with a multiplicity, and so
are identical histories (the likelihood of a history depends only on its
observations and actions), so estimation costs one pass over the distinct
histories. Exploitation trials of a near-deterministic policy in a
deterministic problem repeat exactly, so this often saves a third or more.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from scarce._buffers import Rows as _Rows
from scarce._types import FloatArray
from scarce.experience import PAD, Episode, Experience
from scarce.policies.fsc import FiniteStateController
from scarce.policies.kernels import _LN2, DistinctHistories
from scarce.policies.likelihood import (
    EncodedHistories,
    encode,
    log_likelihood_matrix,
    uses_counts,
)

__all__ = ["TrialStore", "window_differences"]


class TrialStore:
    r"""Every stored trial, de-duplicated, with the cached mixture denominators.

    Parameters
    ----------
    policy:
        The policy class that produced the trials (behaviour parameters live
        in its parameter space) and whose likelihoods are cached.
    per_decision:
        Also keep per-prefix mixture denominators (for ``pdis``/``pdwis``);
        otherwise identical histories are stored once.

    The proxy (:class:`scarce.Proxy`) estimates from it; it is a separate
    object so that what is stored and how it is weighed stay apart.
    """

    def __init__(self, policy: FiniteStateController, per_decision: bool = False) -> None:
        if not isinstance(policy, FiniteStateController):
            raise TypeError("policy must be a ReactivePolicy or FiniteStateController")
        self.policy = policy
        self._per_decision = bool(per_decision)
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
        self._version = 0  # bumped by every change to the trials (keys the caches below)
        self._den_parts: tuple[int, FloatArray, np.ndarray] | None = None
        self._window_den: tuple[int, int, FloatArray] | None = None
        self._reward_summary: tuple[int, FloatArray, float] | None = None
        self._thetas = _Rows(policy.n_params, np.float64, 0.0)
        self._multiplicity: list[int] = []
        self._lookup: dict[bytes, int] = {}
        self._alpha_buf: FloatArray | None = None
        # Distinct histories (marginal-memory, full-history estimators): the
        # likelihood passes run over these and are scattered to the N trials.
        self._dedup = not self._counts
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
            f"TrialStore({self.policy.describe()}, n={len(self)}, "
            f"distinct behaviour policies={self.n_behaviour_policies}, "
            f"distinct histories={self.n_distinct_histories})"
        )

    @property
    def per_decision(self) -> bool:
        """Whether per-prefix denominators are kept (per-decision estimators)."""
        return self._per_decision

    @property
    def uses_counts(self) -> bool:
        """Whether likelihoods are linear in choice counts (reactive policies)."""
        return self._counts

    @property
    def n_behaviour_policies(self) -> int:
        """Number of distinct behaviour parameters stored."""
        return len(self._multiplicity)

    @property
    def returns(self) -> FloatArray:
        """Return of each stored trial, ``(N,)`` (a read-only view)."""
        return _readonly(self._returns.view())

    @property
    def discount(self) -> float:
        """The stored trials' discount γ (1.0 before the first trial)."""
        return self._discount or 1.0

    @property
    def discounted_rewards(self) -> FloatArray:
        r"""``γ^t r_t`` of each stored trial, ``(N, T)`` (a read-only view)."""
        return _readonly(self._disc_rew.view())

    @property
    def experience(self) -> Experience:
        """The stored trials as one :class:`Experience` (a copy)."""
        if len(self) == 0:
            return Experience.empty(self._discount or 1.0)
        return Experience(
            self._obs.view().copy(),
            self._act.view().copy(),
            self._rew.view().copy(),
            self._mem.view().copy(),
            self._lengths.view().copy(),
            self._returns.view().copy(),
            self._discount or 1.0,
        )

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

    def workspace(self) -> FloatArray | None:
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

    def encoded(self) -> EncodedHistories:
        """The histories the likelihood passes run over (the distinct ones if deduplicated)."""
        if self._dedup:
            return EncodedHistories(
                self._ublock.view(), self._ulengths.view(), None, self._ucounts.view()
            )
        return EncodedHistories(
            self._block.view(),
            self._lengths.view(),
            self._index.view() if self._counts else None,
            self._counts_rows.view(),
        )

    def distinct_histories(self) -> DistinctHistories:
        """The distinct histories and each trial's row among them (marginal path, no prefix)."""
        assert self._dedup
        return DistinctHistories(
            self._ublock.view(), self._ulengths.view(), self._ucounts.view(), self._hid.view()
        )

    def choice_counts(self) -> FloatArray:
        """Choice counts of each trial, ``(N, P)`` (counts path)."""
        return self._counts_rows.view()

    def _history_index(self) -> np.ndarray | None:
        """Row of :meth:`_encoded` holding each trial's history, ``(N,)``; None without dedup."""
        return self._hid.view() if self._dedup else None

    def scatter(self, per_row: FloatArray) -> FloatArray:
        """Values per row of :meth:`_encoded` → values per trial."""
        hid = self._history_index()
        return per_row if hid is None else per_row[hid]

    def gather(self, coef: FloatArray) -> FloatArray:
        """Coefficients per trial, ``(N,)`` or ``(N, T)`` → summed per row of :meth:`_encoded`."""
        hid = self._history_index()
        if hid is None:
            return coef
        if coef.ndim == 2:
            out = np.zeros((self._ulengths.n, coef.shape[1]))
            np.add.at(out, hid, coef)
            return out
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
            old = self.encoded()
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
                upd_prefix = self.scatter(_logsumexp(extra, axis=1))
            else:
                extra = extra.reshape(n_rows, uniq.size) + log_per.reshape(n_rows, -1)
                upd = self.scatter(_logsumexp(extra, axis=1))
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
        self._version += 1

    def _grow(self, t_new: int) -> None:
        """Widen the step axis to ``t_new`` (prefix sums frozen at their last value)."""
        if t_new <= self._t:
            return
        n_old = len(self)
        for rows in (
            self._obs,
            self._act,
            self._rew,
            self._disc_rew,
            self._index,
            self._block,
            self._ublock,
        ):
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
        self._append(
            experience,
            new,
            np.full(k, -1, dtype=np.int64),
            np.full(k, -np.inf),
            np.full((k, 1), -np.inf) if self._per_decision else None,
        )
        self._fixed_den.append(prefix[:, -1] if prefix.shape[1] else np.zeros(k))
        if self._per_decision:
            self._fixed_den_prefix.append(_pad_prefix(prefix, self._t))
        self._n_fixed += k
        self._version += 1

    def log_denominators(self) -> FloatArray:
        r"""Cached :math:`\log\Phi'_i = \log\frac1N\sum_j\Phi(h_i|\theta_j)`, shape ``(N,)``.

        Logged trials (:meth:`extend_logged`) have their own behaviour likelihood.
        """
        den = self._log_sum.view() - np.log(max(self._n_mix, 1))
        if self._n_fixed:
            fixed = self._fixed_den.view()
            den = np.where(np.isnan(fixed), den, fixed)
        return den

    def log_denominators_prefix(self) -> FloatArray:
        """Per-prefix mixture denominators, shape ``(N, T)`` (``per_decision`` stores only)."""
        if not self._per_decision:
            raise AttributeError("prefix denominators are kept only for per-decision estimators")
        den = self._log_sum_prefix.view() - np.log(max(self._n_mix, 1))
        if self._n_fixed:
            fixed = self._fixed_den_prefix.view()
            den = np.where(np.isnan(fixed), den, fixed)
        return den

    def log_denominators_window(self, window: int) -> FloatArray:
        r"""Mixture denominators of the last ``window`` decisions, shape ``(N, T)``.

        :math:`\log\frac1N\sum_j \Phi_{t-w+1:t}(h_i|\theta_j)`, where
        :math:`\Phi_{s:t} = \Phi_t / \Phi_{s-1}` is the likelihood of the actions
        at steps s..t given the history before them (all of them while
        ``t < window``): the denominators of :func:`window_log_weights`. Logged
        trials use their own behaviour's ratio. Recomputed (one likelihood pass
        per distinct behaviour policy over every stored history, O(N·U·T)) when
        the trials change; ``per_decision`` stores only.
        """
        if not self._per_decision:
            raise AttributeError("window denominators are kept only for per-decision estimators")
        cached = self._window_den
        if cached is not None and cached[:2] == (self._version, window):
            return cached[2]
        thetas = self._thetas.view()
        n, t = len(self), self._t
        den = np.full((n, t), -np.inf)
        if len(thetas):
            mat = log_likelihood_matrix(self.policy, thetas, self.encoded(), prefix=True)
            mat = _pad_prefix(mat, t)  # (U, K, T)
            log_mult = np.log(np.asarray(self._multiplicity, dtype=np.float64))
            sums = _logsumexp(window_differences(mat, window) + log_mult[None, :, None], axis=1)
            den = self.scatter(sums) - np.log(max(self._n_mix, 1))
        if self._n_fixed:
            fixed = self._fixed_den_prefix.view()
            with np.errstate(invalid="ignore"):
                den = np.where(np.isnan(fixed), den, window_differences(fixed, window))
        den = _readonly(den)
        self._window_den = (self._version, window, den)
        return den

    def prefix_denominator_parts(self) -> tuple[FloatArray, np.ndarray]:
        r"""The prefix denominators split as :math:`\Phi'_{i,t} = 2^{e_{i,t}} / q_{i,t}`.

        Returns ``(q, e)``, both ``(N, T)``: ``q`` in (1, 2] (0 where a
        denominator is 0, i.e. the trial gets no weight) and ``e`` int32. The
        per-decision kernel multiplies by ``q`` and shifts by ``e`` instead of
        taking an ``exp`` of every log weight. Cached until the trials change.
        """
        cached = self._den_parts
        if cached is not None and cached[0] == self._version:
            return cached[1], cached[2]
        log_den = self.log_denominators_prefix()
        finite = np.isfinite(log_den)
        with np.errstate(invalid="ignore"):
            e = np.where(finite, np.floor(log_den / _LN2) + 1.0, 0.0)
            q = np.where(finite, np.exp(e * _LN2 - log_den), 0.0)
        parts = (_readonly(q), _readonly(e.astype(np.int32)))
        self._den_parts = (self._version, *parts)
        return parts

    def reward_summary(self) -> tuple[FloatArray, float]:
        """The stored trials' mean discounted reward at each step ``(T,)`` and the variance
        of their discounted returns (0 when empty). Cached until the trials change."""
        cached = self._reward_summary
        if cached is not None and cached[0] == self._version:
            return cached[1], cached[2]
        rew = self.discounted_rewards
        if len(rew):
            mean_t, spread = rew.mean(axis=0), float(rew.sum(axis=1).var())
        else:
            mean_t, spread = np.zeros(rew.shape[1]), 0.0
        self._reward_summary = (self._version, _readonly(mean_t), spread)
        return self._reward_summary[1], spread


def _readonly(a: np.ndarray) -> np.ndarray:
    out = a.view()
    out.setflags(write=False)
    return out


def _logsumexp(x: FloatArray, axis: int) -> FloatArray:
    top = np.max(x, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.squeeze(top, axis=axis) + np.log(np.sum(np.exp(x - top), axis=axis))


def window_differences(prefix: FloatArray, window: int) -> FloatArray:
    r"""``prefix[..., t] - prefix[..., t - window]`` (``prefix[..., t]`` while ``t < window``).

    Turns prefix log-likelihoods :math:`\log\Phi_t` (last axis: the step) into
    those of the last ``window`` decisions, :math:`\log\Phi_t - \log\Phi_{t-w}`.
    ``-inf`` minus ``-inf`` is ``-inf`` (a history the policy cannot produce).
    """
    out = np.array(prefix, dtype=np.float64)
    if window < out.shape[-1]:
        late, early = out[..., window:], prefix[..., : out.shape[-1] - window]
        with np.errstate(invalid="ignore"):
            diff = late - early
        out[..., window:] = np.where(np.isneginf(late), -np.inf, diff)
    return out


def _pad_prefix(x: FloatArray, t: int) -> FloatArray:
    """Extend prefix log-likelihoods along the last axis to length ``t`` by freezing."""
    if x.shape[-1] >= t:
        return x
    if x.shape[-1] == 0:
        return np.zeros((*x.shape[:-1], t))
    pad = np.repeat(x[..., -1:], t - x.shape[-1], axis=-1)
    return np.concatenate([x, pad], axis=-1)
