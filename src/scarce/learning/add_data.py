"""``add_data``: what the learner keeps of each trial (paper §3).

The paper's algorithm keeps every trial (:func:`keep_all`); REINFORCE keeps
only the newest (:func:`keep_last`); :class:`KeepRelevant` keeps at most a cap,
forgetting the trials that weigh least under the recent policies (paper §6:
what to forget, so that long runs cost a bounded amount per trial).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.special import logsumexp

from scarce._types import FloatArray
from scarce._validate import check_positive, check_positive_int
from scarce.experience import Episode
from scarce.proxy import Proxy

__all__ = ["AddData", "KeepRelevant", "keep_all", "keep_last"]

#: ``add_data(proxy, theta, episode) -> proxy``: store (or forget) trials after each trial.
AddData = Callable[[Proxy, FloatArray, Episode], Proxy]


def keep_all(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of the paper's algorithm: remember every trial."""
    proxy.add(theta, episode)
    return proxy


def keep_last(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of REINFORCE: forget everything but the newest trial."""
    fresh = Proxy(proxy.policy, proxy.estimator, window=proxy.window, control=proxy.control)
    fresh.add(theta, episode)
    return fresh


@dataclass
class KeepRelevant:
    r"""``add_data`` with a cap: forget the trials least relevant to the recent policies (§6).

    Every trial is stored; when more than ``cap × (1 + slack)`` are held, the
    store is cut back to ``cap``. A trial's relevance is how near it is to one
    of the last ``recent`` distinct policies tried (θ* and the trials near it
    — the policies the optimiser is about to compare). ``rule="policy"``
    (default) ranks a trial by its *behaviour policy* alone:
    :math:`-\min_k D(\theta_k, \theta_j)`, with :math:`D` the total-variation
    distance of the decision rules :math:`\pi(\cdot|m, o)` averaged over the
    (memory, observation) rows; trials of one policy go in the order they
    came. The trials kept are then, given their behaviour policies, a sample
    whatever they saw, and the mixture estimator over them stays valid.
    ``rule="weight"`` ranks by the trial's largest log weight :math:`\max_k
    \log w_i(\theta_k)` and ``rule="share"`` by its largest share of a
    policy's summed weight, :math:`\max_k w_i(\theta_k) / \sum_j
    w_j(\theta_k)`: both select on the histories (of two trials of one
    policy, the one whose tiger was heard on the left may stay and its twin
    go), which biases the estimate. The least relevant go, the newest trial
    always stays.

    The kept trials are re-stored (:meth:`~scarce.proxy.Proxy.keep`), so the
    mixture denominator is over the behaviour policies of exactly the trials
    kept; the returns of the dropped ones stay in ``proxy.forgotten``, so the
    noise of a trial (:func:`~scarce.learning.trial_noise`, the evidence
    gate's) is still measured on every trial — the kept ones are mostly θ*'s,
    and on tiger always-listen's zero spread alone would open the gate.
    Cutting in batches (``slack``) makes the re-storing, O(cap²) likelihoods,
    cost O(cap) per trial on average: the cost per trial stays bounded as
    trials accumulate. Trials read from logs (no behaviour parameters) cannot
    be re-stored and are refused.

    On the tuning seeds of ``benchmarks/long_runs.py`` (tiger, ``learn``'s
    defaults, 1000 trials, cap 500, seeds 100–109) ``"policy"`` ended at
    −19.55 ± 0.45 and ``"weight"`` at −19.06 ± 1.48 (one seed at −31.3)
    against the full proxy's −19.34 ± 0.15.
    """

    cap: int
    slack: float = 0.25
    recent: int = 20
    rule: Literal["share", "weight", "policy"] = "policy"
    _recent: list[FloatArray] = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_positive_int("cap", self.cap)
        check_positive_int("recent", self.recent)
        check_positive("slack", self.slack)
        if self.rule not in ("share", "weight", "policy"):
            raise ValueError(f"rule must be 'share', 'weight' or 'policy', got {self.rule!r}")

    def reset(self) -> None:
        """Forget the recent policies (a new run starts)."""
        self._recent = []

    def __call__(self, proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
        proxy.add(theta, episode)
        theta = np.asarray(theta, dtype=np.float64)
        if not any(np.array_equal(theta, t) for t in self._recent):
            self._recent = [*self._recent, theta.copy()][-self.recent :]
        if len(proxy) <= self.cap * (1 + self.slack):
            return proxy
        if not np.all(np.isfinite(proxy.behaviour_thetas)):
            raise ValueError("KeepRelevant cannot drop logged trials; keep them all (keep_all)")
        if self.rule == "policy":
            relevance = _policy_relevance(proxy, np.array(self._recent))
        else:
            logw = np.array([proxy.log_weights(t) for t in self._recent])  # (K, N)
            if self.rule == "share":
                logw = logw - logsumexp(logw, axis=1, keepdims=True)
            relevance = logw.max(axis=0)
        relevance[-1] = np.inf  # the newest trial stays
        return proxy.keep(np.argsort(-relevance, kind="stable")[: self.cap])


def _policy_relevance(proxy: Proxy, recent: FloatArray) -> FloatArray:
    """Minus the distance of each trial's behaviour policy to the nearest of ``recent``
    (shape ``(K, P)``), shape ``(N,)`` (see :class:`KeepRelevant`)."""
    policy = proxy.policy
    n_rows = policy.n_memory * policy.n_obs
    distinct, which = np.unique(proxy.behaviour_thetas, axis=0, return_inverse=True)

    def tables(thetas: FloatArray) -> FloatArray:  # (L, rows, choices)
        return np.array([policy.probabilities(t).reshape(n_rows, -1) for t in thetas])

    near, far = tables(recent), tables(distinct)
    tv = 0.5 * np.abs(near[:, None] - far[None]).sum(axis=3)  # (K, U, rows)
    distance = tv.mean(axis=2).min(axis=0)  # (U,)
    return np.asarray(-distance[which.reshape(-1)], dtype=np.float64)
