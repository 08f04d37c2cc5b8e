r"""The proxy environment: estimates of any policy from the stored trials (paper §3).

:class:`Proxy` pairs a :class:`~scarce.trials.TrialStore` (every trial, with
cached mixture denominators) with an estimator. :meth:`Proxy.evaluate` costs
one forward and one adjoint pass over the distinct histories (paper Table
``evaluate``, with its inner loop cached away); for ``is`` and ``wis`` it is
one compiled call (:func:`scarce.policies.kernels.marginal_objective`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from scarce._types import FloatArray, IntArray
from scarce._validate import check_positive_int
from scarce.estimators import (
    estimate,
    spec,
    step_weights,
    weighted_per_decision_importance_sampling,
)
from scarce.experience import Episode, Experience
from scarce.fitting import RESTART_GROWTH, FittedModel, ModelControl, fit_model
from scarce.planning import history_action_values
from scarce.policies.control import control_adjoint, control_values
from scarce.policies.fsc import FiniteStateController
from scarce.policies.kernels import (
    counts_objective,
    delta_variance,
    marginal_objective,
    per_decision_objective,
)
from scarce.policies.likelihood import forward, log_likelihood_matrix, logits_gradient, score
from scarce.trials import TrialStore, window_differences

__all__ = ["Estimate", "GradientNoise", "Proxy", "ReturnGroups", "combine_groups", "group_returns"]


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
    (:func:`scarce.estimators.standard_error`; per-decision estimators: the
    delta-method error of :func:`scarce.policies.kernels.per_decision_objective`,
    for ``pdwis-dr`` in the same form with each trial's influence through the
    control term added);
    ``ess_steps``: per-decision estimators' effective sample size of each step's
    weights, shape ``(T,)`` (None otherwise).
    """

    value: float
    gradient: FloatArray
    ess: float
    n: int
    log_mean_weight: float = 0.0
    se: float = float("nan")
    ess_steps: FloatArray | None = None

    def lower_bound(self, lam: float) -> float:
        r""":math:`\hat V - \lambda\,\widehat{se}` (the plain value for λ = 0)."""
        return self.value - lam * self.se if lam else self.value


@dataclass(frozen=True)
class GradientNoise:
    r"""The proxy's gradient at one policy and its noise (:meth:`Proxy.gradient_noise`).

    ``gradient``: the estimate's gradient, shape ``(P,)``; ``signed``: each
    random sign vector's signed sum of the trials' influences
    :math:`\sum_i s_i\phi_i`, shape ``(draws, P)``, from which the sampling
    covariance :math:`\hat\Sigma` is estimated (:attr:`variance`, :meth:`along`).
    """

    gradient: FloatArray
    signed: FloatArray

    @property
    def draws(self) -> int:
        """The number of random sign vectors."""
        return int(self.signed.shape[0])

    @property
    def variance(self) -> FloatArray:
        r"""The diagonal of :math:`\hat\Sigma`, shape ``(P,)``."""
        return np.asarray(np.mean(self.signed * self.signed, axis=0))

    @property
    def trace(self) -> float:
        r""":math:`\mathrm{tr}\,\hat\Sigma`: the expected squared distance of the gradient
        from its mean."""
        return float(self.variance.sum())

    def along(self, direction: ArrayLike) -> float:
        r""":math:`d^\top\hat\Sigma d`: the variance of the gradient's component along
        ``direction`` ``(P,)`` (the mean of :math:`(d\cdot\sum_i s_i\phi_i)^2`)."""
        d = np.asarray(direction, dtype=np.float64)
        if d.shape != self.gradient.shape:
            raise ValueError(f"direction must have shape {self.gradient.shape}, got {d.shape}")
        return float(np.mean((self.signed @ d) ** 2))


class _DRPieces(NamedTuple):
    """What ``pdwis-dr``'s value and gradient are assembled from (all per trial)."""

    fwd: Any  # the prefix forward pass
    log_w: FloatArray  # (N, T) log weights after each decision
    out: Any  # the PDWIS output for the rewards less the control
    p: FloatArray  # (N, T) step weights before each decision
    disc: FloatArray  # (T,) discounts
    v_bar: FloatArray  # (T,) the control term per step
    control: FloatArray  # (N, T) each trial's influence through the control term
    coef: FloatArray  # (N, T) coefficients on the prefix log-likelihoods
    pi: FloatArray  # the policy's probabilities
    q: FloatArray  # the control's action values
    alpha: FloatArray  # control_values' beliefs


def group_returns(
    keys: FloatArray, returns: FloatArray
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """Returns grouped by equal ``keys`` rows: ``(keys, group, counts, means, squares)``.

    Inputs: ``keys`` shape ``(N, K)``, ``returns`` ``(N,)``. Outputs: the
    distinct keys ``(G, K)``, each return's group ``(N,)``, and per group the
    number of returns, their mean and their sum of squared deviations from it
    (``(G,)`` each).
    """
    out_keys, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.reshape(-1)
    counts = np.bincount(group).astype(np.float64)
    means = np.bincount(group, weights=returns) / counts
    squares = np.bincount(group, weights=(returns - means[group]) ** 2, minlength=len(counts))
    return out_keys, group, counts, means, squares.astype(np.float64)


def combine_groups(
    keys: FloatArray, counts: FloatArray, means: FloatArray, squares: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    r"""Merge groups of returns with equal ``keys`` rows: ``(keys, counts, means, squares)``.

    Inputs: ``keys`` shape ``(G, K)``, the rest ``(G,)``: each group's number
    of returns, their mean and their sum of squared deviations from it. The
    merged group's sum of squares is :math:`\sum_j S_j + \sum_j n_j (ar R_j
    - ar R)^2` (exact: returns that never vary stay at 0).
    """
    out_keys, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = np.bincount(inv, weights=counts).astype(np.float64)
    mean = np.bincount(inv, weights=counts * means) / n
    sq = np.bincount(inv, weights=squares + counts * (means - mean[inv]) ** 2)
    return out_keys, n, mean, sq.astype(np.float64)


@dataclass(frozen=True)
class ReturnGroups:
    r"""The returns of trials a proxy no longer stores, by behaviour parameters.

    Forgetting trials (:meth:`Proxy.keep`) must not forget what they said
    about the noise of a trial: :func:`scarce.learning.trial_noise` pools the
    spread of repeated policies over the stored trials *and* these. ``thetas``
    shape ``(G, P)``: distinct behaviour parameters; ``counts``, ``means``,
    ``squares`` shape ``(G,)``: number of trials, mean return and sum of
    squared deviations from it.
    """

    thetas: FloatArray
    counts: FloatArray
    means: FloatArray
    squares: FloatArray
    #: groupings of these trials by other keys, computed once (see ``trial_noise``)
    cache: dict[Any, Any] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def empty(cls, n_params: int) -> ReturnGroups:
        """No trials."""
        none = np.zeros(0)
        return cls(np.zeros((0, n_params)), none, none, none)

    @classmethod
    def of(cls, thetas: ArrayLike, returns: ArrayLike) -> ReturnGroups:
        """The trials ``thetas`` (``(N, P)``, finite) and ``returns`` (``(N,)``), grouped."""
        thetas = np.asarray(thetas, dtype=np.float64)
        returns = np.asarray(returns, dtype=np.float64)
        if thetas.ndim != 2 or returns.shape != (len(thetas),):
            raise ValueError(
                f"thetas must be (N, P) and returns (N,), got {thetas.shape} and {returns.shape}"
            )
        if not len(thetas):
            return cls.empty(thetas.shape[1])
        keys, _, counts, means, squares = group_returns(thetas, returns)
        return cls(keys, counts, means, squares)

    def merge(self, other: ReturnGroups) -> ReturnGroups:
        """Both sets of trials, groups with equal parameters merged."""
        if not len(other.counts):
            return self
        if not len(self.counts):
            return other
        return ReturnGroups(
            *combine_groups(
                np.vstack([self.thetas, other.thetas]),
                np.concatenate([self.counts, other.counts]),
                np.concatenate([self.means, other.means]),
                np.concatenate([self.squares, other.squares]),
            )
        )

    @property
    def n_trials(self) -> int:
        """Number of trials summarised."""
        return int(self.counts.sum())


class Proxy:
    r"""Stored trials and an estimator: estimates of any policy's value (paper §3).

    Parameters
    ----------
    policy:
        The policy class whose parameters are evaluated (and which produced
        the trials: behaviour parameters are in the same space).
    estimator:
        ``"wis"`` (default, the paper's), ``"is"``, ``"pdis"``, ``"pdwis"``,
        ``"pdwis-floor"`` or ``"pdwis-dr"`` (per-decision: prefix likelihoods
        with per-prefix mixture denominators; ``pdwis-dr`` adds a control
        variate from :meth:`action_values`; see :mod:`scarce.estimators`).
    window:
        Per-decision estimators only: weigh each step's reward by the
        likelihood ratio of the last ``window`` decisions instead of all of
        them (:math:`w_{i,t} = \Phi_{t-w+1:t}(h_i|\theta) / \frac1N\sum_j
        \Phi_{t-w+1:t}(h_i|\theta_j)`). ``None`` (default): every decision, the
        consistent estimator. A window is biased — it ignores how the policy
        changed what was seen before the window — but its weights do not
        degenerate along a long trial, which is what limits the gradient of
        the full weights once the behaviour policies have moved (issue 15;
        ``benchmarks/gradient_quality.py``).
    control:
        ``pdwis-dr`` only: where its control variate's action values come
        from. ``"table"`` (default): :meth:`action_values`, the stored
        returns-to-go averaged per (observation, action), weight ½. A
        :class:`~scarce.fitting.ModelControl`: a POMDP fitted to the stored
        trials by EM (refitted, warm-started, when trials are added) and the
        action values after each history in it under the newest trial's
        behaviour policy (:meth:`model_action_values`). Either way the
        estimator stays consistent; a better model only lowers its variance.

    The trials live in a :class:`~scarce.trials.TrialStore` (``proxy.store``).
    """

    def __init__(
        self,
        policy: FiniteStateController,
        estimator: str = "wis",
        *,
        window: int | None = None,
        control: str | ModelControl = "table",
    ) -> None:
        self.spec = spec(estimator)
        self.estimator = self.spec.name
        self._window = check_window(window, self.spec.per_decision, self.estimator)
        self._control = check_control(control, self.estimator)
        self._fit: FittedModel | None = None  # the model control's last fit
        self._fresh_at = 0  # trials at its last fit from random starts
        self._q_model: tuple[int, FloatArray] | None = None  # (trials, rows (H, T, A))
        self._store = TrialStore(policy, per_decision=self.spec.per_decision)
        self.policy = policy
        self._pd_work: FloatArray | None = None  # per-decision lower bound's, (2, N, T)
        self._forgotten = ReturnGroups.empty(policy.n_params)
        self._q_table: tuple[int, FloatArray] | None = None  # (trials it was fitted on, Q)

    def use(self, estimator: str) -> None:
        """Estimate with ``estimator`` from now on (the stored trials stay).

        A proxy made for a per-decision estimator keeps the prefix
        denominators too, so it can switch between all four; one made for
        ``is``/``wis`` cannot switch to ``pdis``/``pdwis``.
        """
        new = spec(estimator)
        if new.per_decision and not self._store.per_decision:
            raise ValueError(
                f"this proxy keeps no prefix denominators, so it cannot use {estimator!r}; "
                "make it with a per-decision estimator (pdis, pdwis or pdwis-floor)"
            )
        check_window(self._window, new.per_decision, new.name)
        check_control(self.control, new.name)
        self.spec, self.estimator = new, new.name

    @property
    def window(self) -> int | None:
        """Decisions each step's likelihood ratio covers (None: all of them)."""
        return self._window

    @window.setter
    def window(self, window: int | None) -> None:
        self._window = check_window(window, self.spec.per_decision, self.estimator)

    @property
    def control(self) -> str | ModelControl:
        """``pdwis-dr``'s control variate: ``"table"`` or a :class:`~scarce.ModelControl`."""
        return self._control

    @control.setter
    def control(self, control: str | ModelControl) -> None:
        new = check_control(control, self.estimator)
        if new is not self._control:
            self._fit, self._q_model = None, None  # another control: fit (or read) afresh
        self._control = new

    @property
    def fitted_model(self) -> FittedModel | None:
        """The model control's current fit (None before one is needed, or with a known model
        or the table); refitted by :meth:`model_action_values` when trials were added."""
        return self._fit

    # ------------------------------------------------------------- queries
    def __len__(self) -> int:
        return len(self._store)

    def __repr__(self) -> str:
        return (
            f"Proxy({self.policy.describe()}, estimator={self.estimator!r}, "
            f"n={len(self)}, distinct behaviour policies={self._store.n_behaviour_policies}, "
            f"distinct histories={self.n_distinct_histories})"
        )

    @property
    def store(self) -> TrialStore:
        """The stored trials."""
        return self._store

    @property
    def experience(self) -> Experience:
        """The stored trials as one :class:`Experience` (a copy)."""
        return self._store.experience

    @property
    def behaviour_thetas(self) -> FloatArray:
        """Parameters of the policy that produced each stored trial, shape ``(N, P)``.

        Rows of logged trials (:meth:`extend_logged`) are NaN.
        """
        return self._store.behaviour_thetas

    @property
    def forgotten(self) -> ReturnGroups:
        """Returns of the trials :meth:`keep` dropped from this proxy or its predecessors."""
        return self._forgotten

    @property
    def n_distinct_histories(self) -> int:
        """Number of histories the likelihood passes run over (distinct ones, when deduplicated)."""
        return self._store.n_distinct_histories

    @property
    def distinct_thetas(self) -> FloatArray:
        """The distinct behaviour parameters, shape ``(U, P)``."""
        return self._store.distinct_thetas

    @property
    def log_denominators(self) -> FloatArray:
        r"""Cached :math:`\log\Phi'_i = \log\frac1N\sum_j\Phi(h_i|\theta_j)`, shape ``(N,)``."""
        return self._store.log_denominators()

    @property
    def log_denominators_prefix(self) -> FloatArray:
        """Per-prefix mixture denominators, shape ``(N, T)`` (per-decision estimators only)."""
        return self._store.log_denominators_prefix()

    # ------------------------------------------------------------- updates
    def add(self, theta: ArrayLike, episode: Episode | Experience) -> None:
        """Store one trial produced by the policy ``theta``."""
        self._store.add(theta, episode)

    def extend(self, thetas: ArrayLike, experience: Experience) -> None:
        """Store trials ``experience`` produced by ``thetas`` (``(K, P)`` or ``(P,)``).

        All input is checked before anything is stored: a rejected call leaves
        the proxy unchanged.
        """
        self._store.extend(thetas, experience)

    def keep(self, index: ArrayLike) -> Proxy:
        """A new proxy of the stored trials at ``index`` (distinct integers), the rest forgotten.

        The kept trials are re-stored, so the mixture denominator is over the
        behaviour policies of exactly those trials and every estimator stays
        what it was, on fewer trials; the same estimator is in use. The
        returns of the dropped trials go to :attr:`forgotten` (with this
        proxy's own). Trials read from logs (no behaviour parameters) cannot
        be re-stored: a ``ValueError``.
        """
        idx = np.asarray(index)
        n = len(self)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"index must be a 1-D array of integers, got {idx.dtype} {idx.shape}")
        if np.any((idx < 0) | (idx >= n)) or len(np.unique(idx)) != len(idx):
            raise ValueError(f"index must hold distinct trial numbers in [0, {n}), got {idx}")
        thetas = self.behaviour_thetas
        if not np.all(np.isfinite(thetas)):
            raise ValueError(
                "cannot re-store trials read from logs (no behaviour parameters); keep them all"
            )
        idx = np.sort(idx)
        fresh = Proxy(self.policy, "pdwis" if self._store.per_decision else self.estimator)
        fresh.use(self.estimator)  # the same kind of store, the same estimator in use
        fresh.window = self.window
        fresh.control = self.control
        fresh.extend(thetas[idx], self.experience.subset(idx))
        dropped = np.setdiff1d(np.arange(n), idx)
        returns = self._store.experience.returns
        fresh._forgotten = self._forgotten.merge(ReturnGroups.of(thetas[dropped], returns[dropped]))
        return fresh

    def extend_logged(self, experience: Experience, log_behaviour: ArrayLike) -> None:
        r"""Store trials logged by another system, with the probabilities it gave its actions.

        ``log_behaviour[i, t]`` is :math:`\log \Pr(a_t \mid \text{history})` under the
        logging policy (shape ``(K, T)``, 0 past each end); see
        :meth:`scarce.trials.TrialStore.extend_logged`.
        """
        self._store.extend_logged(experience, log_behaviour)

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
        self._require_trials()
        if not lcb >= 0.0:
            raise ValueError(f"lcb must be >= 0, got {lcb!r}")
        if self.spec.control:
            return self._evaluate_dr(theta, gradient, float(lcb))
        if self.window is not None:
            if lcb:
                raise ValueError("lcb is not available with a window; pass window=None")
            return self._evaluate_steps(theta, gradient)
        if self.spec.per_decision:
            return self._evaluate_prefix(theta, gradient, float(lcb))
        policy = self.policy
        theta = policy.check_theta(theta)
        grad = np.zeros(policy.n_params)
        weighted = self.spec.weighted
        args = (self._store.log_denominators(), self._store.returns, weighted, float(lcb), gradient)
        if self._store.uses_counts:
            value, ess, log_mean, se = counts_objective(
                theta, policy, self._store.choice_counts(), *args, grad
            )
        else:
            value, ess, log_mean, se = marginal_objective(
                theta,
                policy,
                self._store.distinct_histories(),
                *args,
                self._store.workspace(),
                grad,
            )
        return Estimate(
            float(value),
            grad if gradient else np.zeros(0),
            float(ess),
            n,
            float(log_mean),
            float(se),
        )

    def _evaluate_prefix(self, theta: ArrayLike, gradient: bool, lcb: float) -> Estimate:
        """Per-decision estimators: prefix likelihoods and per-step coefficients.

        Controllers with marginalised memory run in one compiled call over the
        distinct histories; likelihoods linear in counts (reactive policies)
        compose the numpy pieces (:meth:`_evaluate_steps`).
        """
        store = self._store
        policy = self.policy
        if not store.uses_counts:
            theta = policy.check_theta(theta)
            grad = np.zeros(policy.n_params)
            n, t = store.discounted_rewards.shape
            ess_steps = np.empty(t)
            work = self._pd_work  # only the lower bound keeps (N, T) coefficients
            if lcb and (work is None or work.shape[1] < n or work.shape[2] != t):
                cap = max(n, 2 * (work.shape[1] if work is not None else 0))
                work = self._pd_work = np.empty((2, cap, t))
            value, ess, log_mean, se = per_decision_objective(
                theta,
                policy,
                store.distinct_histories(),
                store.prefix_denominator_parts(),
                store.discounted_rewards,
                store.reward_summary(),
                self.spec.weighted,
                lcb,
                gradient,
                grad,
                ess_steps,
                work,
                support_floor=self.spec.floor,
            )
            g = grad if gradient else np.zeros(0)
            return Estimate(value, g, ess, len(self), log_mean, se, ess_steps)
        if lcb:
            raise ValueError("lcb with a per-decision estimator needs a finite-state controller")
        return self._evaluate_steps(theta, gradient)

    def _prefix_log_weights(self, fwd: Any) -> FloatArray:
        """Per-step log weights ``(N, T)``: every decision's, or the last ``window``'s."""
        store = self._store
        prefix = store.scatter(fwd.prefix)  # per distinct history -> per trial
        if self.window is None:
            log_den = store.log_denominators_prefix()
        else:
            prefix = window_differences(prefix, self.window)
            log_den = store.log_denominators_window(self.window)
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(prefix), prefix - log_den, -np.inf)

    def _prefix_coefficients(self, coef: FloatArray) -> FloatArray:
        """Coefficients on the log weights ``(N, T)`` -> on the prefix log-likelihoods."""
        w = self.window
        if w is None or w >= coef.shape[1]:
            return coef
        out = coef.copy()
        out[:, : coef.shape[1] - w] -= coef[:, w:]  # log Φ_{t-w} enters step t's weight as −
        return out

    def _evaluate_steps(self, theta: ArrayLike, gradient: bool) -> Estimate:
        """Per-decision estimators from the numpy pieces: over the last ``window`` decisions,
        or all of them (reactive policies)."""
        store = self._store
        theta = self.policy.check_theta(theta)
        fwd = forward(self.policy, theta, store.encoded(), prefix=True, workspace=store.workspace())
        log_w = self._prefix_log_weights(fwd)
        out = estimate(self.estimator, log_w, store.discounted_rewards)
        log_mean = _log_mean_exp(log_w[:, -1]) if log_w.shape[1] else 0.0
        phi = out.coef.sum(axis=1)  # each trial's influence on the estimate
        if not self.spec.weighted:
            phi = phi - out.value / len(self)
        se = _delta_se(phi, out.ess, store)
        if not gradient:
            return Estimate(out.value, np.zeros(0), out.ess, len(self), log_mean, se)
        grad = score(fwd, store.gather(self._prefix_coefficients(out.coef)))
        return Estimate(out.value, grad, out.ess, len(self), log_mean, se)

    def action_values(self) -> FloatArray:
        r""":math:`\hat Q(o, a)`: the stored trials' mean return after (o, a), ``(O, A)``.

        The model of ``pdwis-dr``'s control variate: the return-to-go
        :math:`\sum_{k \ge t} \gamma^{k-t} r_k` averaged over every stored step
        with that observation and action (0 where there is none); refitted
        when trials are added.
        """
        n = len(self)
        if self._q_table is None or self._q_table[0] != n:
            exp = self._store.experience
            rewards, lengths = exp.rewards, exp.lengths
            togo = np.zeros_like(rewards)
            acc = np.zeros(len(rewards))
            for t in range(rewards.shape[1] - 1, -1, -1):
                acc = rewards[:, t] + exp.discount * acc * (t + 1 < lengths)
                togo[:, t] = acc
            valid = np.arange(rewards.shape[1])[None, :] < lengths[:, None]
            policy = self.policy
            code = exp.observations[valid] * policy.n_actions + exp.actions[valid]
            size = policy.n_obs * policy.n_actions
            total = np.bincount(code, weights=togo[valid], minlength=size)
            count = np.bincount(code, minlength=size)
            q = np.divide(total, count, out=np.zeros(size), where=count > 0)
            self._q_table = (n, q.reshape(policy.n_obs, policy.n_actions))
        return self._q_table[1]

    def model_action_values(self) -> FloatArray:
        r""":math:`\hat Q_{i,s}(a)` of the model control, per distinct history ``(H, T, A)``.

        A POMDP of ``control.states`` hidden states fitted to the stored trials
        (:func:`scarce.fitting.fit_model`; refitted from the last fit when
        trials were added; or ``control.model`` if given) and the newest
        trial's behaviour policy's action values after each history in it
        (:func:`scarce.planning.history_action_values`; the uniform policy
        if that trial came from logs). Rows follow ``proxy.store.encoded()``.
        """
        control = self.control
        if not isinstance(control, ModelControl):
            raise ValueError("model_action_values needs control=ModelControl(...)")
        n = len(self)
        self._require_trials()
        if self._q_model is None or self._q_model[0] != n:
            policy, store = self.policy, self._store
            model = control.model
            if model is None:
                model = self._refit(control, n).model
            theta = store.behaviour_thetas[-1]
            if not np.all(np.isfinite(theta)):  # a logged trial: no behaviour parameters
                theta = policy.uniform_params()
            data = store.encoded()
            block = data.block
            live = block >= 0
            q = history_action_values(
                model,
                policy.probabilities(theta),
                np.where(live, block // policy.n_actions, 0),
                np.where(live, block % policy.n_actions, 0),
                data.lengths,
            )
            self._q_model = (n, q)
        return self._q_model[1]

    def _refit(self, control: ModelControl, n: int) -> FittedModel:
        """The model control's fit to the ``n`` stored trials: warm-started from the last
        fit, and from ``control.restarts`` random starts on the first trial and whenever
        the trials have grown by half since the last fresh fit (the likeliest kept)."""
        exp, n_obs, n_actions = self._store.experience, self.policy.n_obs, self.policy.n_actions
        fits = []
        if self._fit is not None:
            fits.append(
                fit_model(exp, n_obs, n_actions, iterations=control.iterations, start=self._fit)
            )
        if self._fit is None or (control.restarts and n >= RESTART_GROWTH * self._fresh_at):
            rng = np.random.default_rng(control.seed if self._fit is None else [control.seed, n])
            fresh = fit_model(
                exp,
                n_obs,
                n_actions,
                n_states=control.states,
                iterations=control.first_iterations,
                rng=rng,
                restarts=max(control.restarts, 1),
                lean=control.lean,
                history=control.history,
            )
            fits.append(fresh)
            self._fresh_at = n
        self._fit = max(fits, key=lambda fit: fit.log_likelihood)
        return self._fit

    def _control_q(self) -> FloatArray:
        """β·Q̂ from the chosen control: per distinct history and step ``(H, T, A)``, or the
        table ``(O, A)``."""
        if isinstance(self.control, ModelControl):
            return self.control.weight * self.model_action_values()
        return self.spec.control * self.action_values()

    def _dr_pieces(self, theta: ArrayLike) -> _DRPieces:
        """The forward pass and per-trial pieces of ``pdwis-dr`` at ``theta``."""
        policy = self.policy
        if policy.n_memory > 1 and policy.memory == "observed":
            raise ValueError('pdwis-dr needs memory="marginal" (or a reactive policy)')
        theta = policy.check_theta(theta)
        store = self._store
        data = store.encoded()
        fwd = forward(policy, theta, data, prefix=True, workspace=store.workspace())
        assert fwd.prefix is not None
        n, t = store.discounted_rewards.shape
        log_w = self._prefix_log_weights(fwd)
        block = data.block
        q = self._control_q()
        disc = np.asarray(store.discount ** np.arange(t), dtype=np.float64)
        if q.ndim == 2:  # the table, read at each step's (o, a)
            q_taken_rows = np.where(block >= 0, q.reshape(-1)[np.maximum(block, 0)], 0.0)
        else:
            act = (np.maximum(block, 0) % policy.n_actions)[..., None]
            q_taken_rows = np.take_along_axis(q, act, axis=2)[..., 0]
        q_taken = store.scatter(q_taken_rows) * disc
        out = weighted_per_decision_importance_sampling(log_w, store.discounted_rewards - q_taken)
        pi = np.exp(fwd.log_pi)
        v_rows, alpha = control_values(block, data.lengths, pi, q)
        v = store.scatter(v_rows)  # (N, T): E_theta[Q(o_t, a_t) | h_<t, o_t]
        p = step_weights(np.concatenate([np.zeros((n, 1)), log_w[:, :-1]], axis=1))  # before a_t
        v_bar = (p * v).sum(axis=0)
        control = disc * p * (v - v_bar)  # each trial's influence through the control term
        coef = out.coef.copy()
        coef[:, :-1] += control[:, 1:]  # through the weights before a_t
        return _DRPieces(fwd, log_w, out, p, disc, v_bar, control, coef, pi, q, alpha)

    def _dr_gradient(self, pieces: _DRPieces, coef: FloatArray, kappa: FloatArray) -> FloatArray:
        r""":math:`\sum_{i,t} c_{i,t}\nabla\log\Phi_{i,t} + \sum_{i,t}\kappa_{i,t}\nabla V_{i,t}`,
        ``coef`` and ``kappa`` per trial ``(N, T)``."""
        policy, store = self.policy, self._store
        data = store.encoded()
        fwd = pieces.fwd
        pibar = control_adjoint(
            data.block, data.lengths, pieces.pi, pieces.q, pieces.alpha, store.gather(kappa)
        )
        xi = (pieces.pi * pibar).reshape(policy.shape)
        grad = score(fwd, store.gather(self._prefix_coefficients(coef)))
        return grad + logits_gradient(policy, fwd.log_pi, xi)

    def _evaluate_dr(self, theta: ArrayLike, gradient: bool, lcb: float) -> Estimate:
        r"""``pdwis-dr``: PDWIS of :math:`\gamma^t(r - \beta\hat Q)` plus the control
        variate :math:`\sum_t \sum_i \bar w_{i,t-1}\gamma^t\beta V_{i,t}`
        (:mod:`scarce.policies.control`; see :mod:`scarce.estimators`)."""
        if lcb:
            raise ValueError("lcb is not available with pdwis-dr; use pdwis or pdwis-floor")
        pieces = self._dr_pieces(theta)
        out, n = pieces.out, len(self)
        value = out.value + float(pieces.disc @ pieces.v_bar)
        log_w = pieces.log_w
        log_mean = _log_mean_exp(log_w[:, -1]) if log_w.shape[1] else 0.0
        se = _delta_se(out.coef.sum(axis=1) + pieces.control.sum(axis=1), out.ess, self._store)
        if not gradient:
            return Estimate(value, np.zeros(0), out.ess, n, log_mean, se)
        grad = self._dr_gradient(pieces, pieces.coef, pieces.disc * pieces.p)
        return Estimate(value, grad, out.ess, n, log_mean, se)

    def _signed_influence(self, pieces: _DRPieces, p_now: FloatArray, s: FloatArray) -> FloatArray:
        r""":math:`\sum_j s_j\phi_j` ``(P,)``: the derivative of the ``pdwis-dr`` gradient along
        trial weights :math:`u = 1 + \epsilon s`, ``s`` ``(N,)``; the control's model fixed;
        ``p_now`` ``(N, T)``: the step weights after each decision."""
        # coef's column t carries step t's weights: the estimate's at a_t and the
        # control term's of step t + 1, whose weights are those before a_{t+1};
        # d/du_j of sum_i u_i w_i y_i / sum_i u_i w_i per step, its gradient signed and summed
        c = pieces.coef
        signed = s[:, None] * c - (s @ p_now)[None, :] * c - (s @ c)[None, :] * p_now
        kappa = pieces.disc * pieces.p * (s[:, None] - (s @ pieces.p)[None, :])
        return self._dr_gradient(pieces, signed, kappa)

    def trial_influences(self, theta: ArrayLike) -> FloatArray:
        r"""Each stored trial's influence :math:`\phi_i` on the ``pdwis-dr`` gradient, ``(N, P)``.

        :math:`\phi_i = \partial\nabla\hat V / \partial u_i` at :math:`u = 1`, where
        :math:`u_i` is the weight trial i carries in every step's weighted sums
        (the mixture denominators and the control's model held fixed). One
        gradient pass per trial; :meth:`gradient_noise` needs only a few.
        """
        self._check_dr("trial_influences")
        pieces = self._dr_pieces(theta)
        p_now = step_weights(pieces.log_w)
        return np.stack([self._signed_influence(pieces, p_now, e) for e in np.eye(len(self))])

    def _require_trials(self) -> None:
        if len(self) == 0:
            raise ValueError(
                "the proxy holds no trials yet; add some with proxy.add(theta, episode)"
            )

    def _check_dr(self, name: str) -> None:
        if self.estimator != "pdwis-dr":
            raise ValueError(
                f"{name} is for estimator='pdwis-dr', not {self.estimator!r}; "
                "call proxy.use('pdwis-dr') first"
            )
        self._require_trials()

    def gradient_noise(
        self, theta: ArrayLike, rng: np.random.Generator, *, draws: int = 8
    ) -> GradientNoise:
        r"""The ``pdwis-dr`` gradient at ``theta`` and the diagonal of its sampling covariance.

        The gradient is a smooth function of the weight each stored trial
        carries; linearised around equal weights (the sandwich, or
        infinitesimal-jackknife, covariance), its covariance is
        :math:`\Sigma = \sum_i \phi_i\phi_i^\top` over the trials' influences
        :math:`\phi_i` ``(P,)`` on it. ``draws`` Rademacher sign vectors
        :math:`s` give its diagonal unbiasedly as the mean of
        :math:`(\sum_i s_i\phi_i)^2`, each for the price of one more
        gradient pass (the control variate's model held fixed). The
        linearisation understates small-sample noise (by 19–32 % at 30 trials
        on tiger, cheese, 4x3 and shuttle: ``benchmarks/gradient_noise.py``);
        :class:`~scarce.AdamStep` can weigh its steps by it.
        """
        self._check_dr("gradient_noise")
        check_positive_int("draws", draws)
        pieces = self._dr_pieces(theta)
        grad = self._dr_gradient(pieces, pieces.coef, pieces.disc * pieces.p)
        p_now = step_weights(pieces.log_w)
        signed = np.stack(
            [
                self._signed_influence(
                    pieces, p_now, rng.choice(np.array([-1.0, 1.0]), size=len(self))
                )
                for _ in range(draws)
            ]
        )
        return GradientNoise(grad, signed)

    def log_weights(self, theta: ArrayLike) -> FloatArray:
        r"""Log importance weights :math:`\log\Phi(h_i|\theta) - \log\Phi'_i`, shape ``(N,)``."""
        fwd = forward(self.policy, theta, self._store.encoded(), prefix=False)
        return self._store.scatter(fwd.loglik) - self._store.log_denominators()

    def score(self, theta: ArrayLike, coef: ArrayLike) -> FloatArray:
        r""":math:`\sum_i c_i \nabla_\theta \log\Phi(h_i|\theta)` over the stored trials.

        ``coef`` has shape ``(N,)``; the result ``(P,)``.
        """
        c = np.asarray(coef, dtype=np.float64)
        if c.shape != (len(self),):
            raise ValueError(f"coef must have shape ({len(self)},), got {c.shape}")
        fwd = forward(self.policy, theta, self._store.encoded(), prefix=False)
        return score(fwd, self._store.gather(c))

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
        self._require_trials()
        if self.spec.per_decision:
            return np.array([self.value(x) for x in th])
        store = self._store
        ll = store.scatter(log_likelihood_matrix(self.policy, th, store.encoded()))  # (N, G)
        log_w = ll - self._store.log_denominators()[:, None]
        top = np.max(log_w, axis=0, keepdims=True)
        top = np.where(np.isfinite(top), top, 0.0)
        w = np.exp(log_w - top)
        r = self._store.returns
        if not self.spec.weighted:
            return (r @ w) * np.exp(top[0]) / len(self)
        total = w.sum(axis=0)
        return np.divide(r @ w, total, out=np.zeros_like(total), where=total > 0)


def _delta_se(phi: FloatArray, ess: float, store: TrialStore) -> float:
    """The per-decision kernel's delta-method error from the trials' influences ``phi``
    ``(N,)`` and the effective sample size (:func:`scarce.policies.kernels.delta_variance`)."""
    return float(np.sqrt(delta_variance(float(phi @ phi), ess, store.reward_summary()[1])))


def check_control(control: str | ModelControl, estimator: str) -> str | ModelControl:
    """``control`` if ``estimator`` can use it, else an error that says what can."""
    if isinstance(control, ModelControl):
        if estimator != "pdwis-dr":
            raise ValueError(
                f"a model control variate needs estimator='pdwis-dr', not {estimator!r}; "
                "set proxy.control = 'table' before using another estimator"
            )
        return control
    if control != "table":
        raise ValueError(f"control must be 'table' or a scarce.ModelControl(...), got {control!r}")
    return control


def check_window(window: int | None, per_decision: bool, estimator: str) -> int | None:
    """``window`` if it is None or a positive int that ``estimator`` can use, else an error."""
    if window is None:
        return None
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be None or a positive number of decisions, got {window!r}")
    if not per_decision:
        raise ValueError(
            f"window weighs each step by its last decisions, so it needs a per-decision "
            f"estimator (pdis, pdwis, pdwis-floor or pdwis-dr), not {estimator!r}"
        )
    return int(window)


def _log_mean_exp(x: FloatArray) -> float:
    top = float(np.max(x)) if x.size else -np.inf
    if not np.isfinite(top):
        return -np.inf
    return top + float(np.log(np.mean(np.exp(x - top))))
