r"""Learning that weighs evidence (paper §6, the variance of the estimate).

Maximising an importance-sampling estimate adopts a policy on one lucky
return: a trial of a neighbour that happened to score well is, for WIS, a
policy whose estimate is that return, with a standard error near zero (one
weight carries everything, so the weighted spread vanishes). Two routines
guard against that and gather the evidence that separates the two policies:

* :class:`EvidenceGate` wraps an ``optimize`` routine: its candidate replaces
  θ* only if the estimated gain exceeds ``z`` standard errors of the
  difference, with the noise of one trial taken from repeated trials of the
  same policy (:func:`trial_noise`) rather than from the weights; a candidate
  that falls short becomes the *challenger*;
* :class:`ChallengeExplore` wraps a ``pick_sample`` routine: while there is a
  challenger, with probability ``p_challenge`` it tries whichever of the
  challenger and θ* has the smaller effective sample size, so the evidence
  for or against the challenger grows until the gate decides.

On a deterministic problem repeated trials of one policy return the same
value, the noise is 0 and the gate is open; on noisy ones it closes by
itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scarce._types import FloatArray
from scarce._validate import check_probability
from scarce.learning.optimize import Optimize
from scarce.learning.pick_sample import PickSample, Stateful
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy

__all__ = ["ChallengeExplore", "EvidenceGate", "NoiseSwitch", "pooled_noise", "trial_noise"]


def trial_noise(
    thetas: FloatArray, returns: FloatArray, n_choices: int | None = None, sure: float = 0.95
) -> float:
    r"""Standard deviation of one trial's return about its policy's mean.

    Pooled over the groups of trials run with the same policy (rows of
    ``thetas``, shape ``(N, P)``; ``returns`` shape ``(N,)``):
    :math:`\sqrt{\sum_g \sum_{i\in g} (R_i - \bar R_g)^2 / \sum_g (n_g - 1)}`
    (:func:`pooled_noise`). The same policy means identical parameters; with
    ``n_choices`` (logits per decision rule), also the same deterministic
    skeleton for policies whose every rule gives its preferred choice
    probability ≥ ``sure`` — maximising an estimate makes θ* near-deterministic,
    and its successive versions differ in rounding only. Rows with NaN (logged
    trials) are left out. Without any repeated policy it falls back to the
    spread of all returns (an upper bound: it also holds the differences
    between policies), and to ``inf`` below two trials.
    """
    sigma, dof = pooled_noise(thetas, returns, n_choices, sure)
    if dof:
        return sigma
    returns = np.asarray(returns, dtype=np.float64)
    return float(np.std(returns, ddof=1)) if len(returns) >= 2 else float("inf")


def pooled_noise(
    thetas: FloatArray, returns: FloatArray, n_choices: int | None = None, sure: float = 0.95
) -> tuple[float, int]:
    """The pooled standard deviation of :func:`trial_noise` and its degrees of freedom
    (σ NaN and 0 when no policy was tried twice)."""
    thetas = np.asarray(thetas, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if thetas.ndim != 2 or returns.shape != (thetas.shape[0],):
        raise ValueError(
            f"thetas must be (N, P) and returns (N,), got {thetas.shape} and {returns.shape}"
        )
    known = np.all(np.isfinite(thetas), axis=1)
    keys = thetas[known]
    if len(keys) < 2:
        return float("nan"), 0
    if n_choices is not None:
        rows = keys.reshape(len(keys), -1, n_choices)
        z = rows - rows.max(axis=2, keepdims=True)
        top = 1.0 / np.exp(z).sum(axis=2)  # probability of each rule's preferred choice
        sure_rows = np.all(top >= sure, axis=1)
        n_rules = rows.shape[1]
        # key: (is sure, skeleton padded with zeros) for sure policies, (0, θ) otherwise
        padded = np.zeros((len(keys), keys.shape[1] + 1))
        padded[:, 0] = sure_rows
        padded[~sure_rows, 1:] = keys[~sure_rows]
        padded[sure_rows, 1 : 1 + n_rules] = rows[sure_rows].argmax(axis=2)
        keys = padded
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.reshape(-1)
    r = returns[known]
    counts = np.bincount(group)
    dof = int(np.sum(counts - 1))
    if dof == 0:
        return float("nan"), 0
    means = np.bincount(group, weights=r) / counts
    return float(np.sqrt(np.sum((r - means[group]) ** 2) / dof)), dof


@dataclass
class EvidenceGate:
    r"""Adopt the inner optimiser's candidate only when the data separate it from θ*.

    With :math:`\hat V_c, \hat V_*` the estimates of the candidate and of θ*,
    :math:`n_c, n_*` their effective sample sizes and σ the noise of one trial
    (:func:`trial_noise` of the stored trials, near-deterministic policies
    grouped by their skeleton), the candidate becomes θ* iff

    .. math:: \hat V_c - \hat V_* > z\,\sigma\,\sqrt{1/n_c + 1/n_*}.

    Otherwise θ* stays and the candidate is kept as :attr:`challenger` (for
    :class:`ChallengeExplore`). ``z`` = 0 adopts every strict improvement. The
    optimisation before the run's first trial (``i`` = 0: offline learning on
    stored or logged trials) always adopts its result — θ* is then only the
    random starting point.
    """

    inner: Optimize
    z: float = 1.0
    challenger: FloatArray | None = field(default=None, init=False, repr=False, compare=False)
    #: effective sample sizes of the challenger and of θ* at the last decision
    duel_ess: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.z >= 0:
            raise ValueError(f"z must be >= 0, got {self.z!r}")

    def reset(self) -> None:
        """Forget the challenger (a new run starts) and reset the inner routine."""
        self.challenger = None
        if isinstance(self.inner, Stateful):
            self.inner.reset()

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        theta, est = self.inner(proxy, theta_star, i, rng)
        if i == 0 or np.array_equal(theta, theta_star) or not np.all(np.isfinite(theta_star)):
            return theta, est  # i = 0: the optimisation before any trial (offline learning)
        star = proxy.evaluate(theta_star)
        exp = proxy.experience
        sigma = trial_noise(proxy.behaviour_thetas, exp.returns, proxy.policy.n_choices)
        tiny = 1e-12
        margin = self.z * sigma * np.sqrt(1 / max(est.ess, tiny) + 1 / max(star.ess, tiny))
        if self.z == 0 or est.value - star.value > margin:
            self.challenger = None
            return theta, est
        self.challenger = theta.copy()
        self.duel_ess = (est.ess, star.ess)
        return theta_star.copy(), star


@dataclass
class ChallengeExplore:
    """While the gate has a challenger, duel w.p. ``p_challenge``; else ask ``inner``.

    A duel trial is the challenger or θ*, whichever has the smaller effective
    sample size (the one whose estimate more trials would sharpen most). No
    random number is drawn while there is no challenger, so without one the
    trials are exactly ``inner``'s.
    """

    inner: PickSample
    gate: EvidenceGate
    p_challenge: float = 0.5

    def __post_init__(self) -> None:
        check_probability("p_challenge", self.p_challenge)

    def reset(self) -> None:
        """Reset the inner routine (the gate is reset as the optimiser)."""
        if isinstance(self.inner, Stateful):
            self.inner.reset()

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        challenger = self.gate.challenger
        if challenger is not None and rng.random() < self.p_challenge:
            ess_challenger, ess_star = self.gate.duel_ess
            if ess_star < ess_challenger:
                return theta_star.copy(), True
            return challenger.copy(), False
        return self.inner(policy, proxy, theta_star, i, rng)


@dataclass
class NoiseSwitch:
    r"""Choose the estimator by whether the environment is stochastic, then optimise.

    Per-decision weighting (``noisy``, PDWIS by default) pays off when the
    environment's responses vary: each reward is weighted only by the
    decisions before it. In a deterministic environment its per-step
    normalisation only splices the steps of different trajectories into
    returns no policy achieves, and the full-history estimator (``quiet``,
    WIS) is better. The environment counts as stochastic from the first time
    two stored trials with the same observations and actions up to a step
    got a different reward, or a different next observation (the test sees
    the environment, not the policy's own randomness). Until then ``quiet``
    is used. The proxy must keep prefix denominators (made with a
    per-decision estimator).
    """

    inner: Optimize
    noisy: str = "pdwis"
    quiet: str = "wis"
    stochastic: bool = field(default=False, init=False, compare=False)
    _seen: dict[int, tuple[float, int]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    _n_seen: int = field(default=0, init=False, repr=False, compare=False)

    def reset(self) -> None:
        """Forget what was seen (a new run starts) and reset the inner routine."""
        self.stochastic, self._seen, self._n_seen = False, {}, 0
        if isinstance(self.inner, Stateful):
            self.inner.reset()

    def _look(self, proxy: Proxy) -> None:
        exp = proxy.experience
        n = len(exp)
        new = range(n - max(1, n - self._n_seen), n) if self._n_seen else range(n)
        self._n_seen = max(self._n_seen, n)
        for i in new:
            length = int(exp.lengths[i])
            obs, act = exp.observations[i], exp.actions[i]
            key = 0
            for t in range(length):
                key = hash((key, int(obs[t]), int(act[t])))
                after = (float(exp.rewards[i, t]), int(obs[t + 1]) if t + 1 < length else -1)
                before = self._seen.setdefault(key, after)
                if before != after and (t + 1 < length or before[0] != after[0]):
                    self.stochastic = True
                    return

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        if not self.stochastic and len(proxy):
            self._look(proxy)
        proxy.use(self.noisy if self.stochastic else self.quiet)
        return self.inner(proxy, theta_star, i, rng)
