r"""Learning that weighs evidence (paper §6, the variance of the estimate).

Maximising an importance-sampling estimate adopts a policy on one lucky
return: a trial of a neighbour that happened to score well is, for WIS, a
policy whose estimate is that return, with a standard error near zero (one
weight carries everything, so the weighted spread vanishes). Two routines
guard against that and gather the evidence that separates the two policies:

* :class:`EvidenceGate` wraps an ``optimize`` routine: its candidate replaces
  θ* only if the estimated gain exceeds ``z`` standard errors of the
  difference, with the noise of one trial taken from repeated trials of the
  same policies (:func:`trial_noise`, pooled; or each policy's own,
  :func:`policy_noise`) rather than from the weights — also the trials a
  capped store has forgotten (``Proxy.forgotten``); a candidate that falls
  short becomes the *challenger*;
* :class:`ChallengeExplore` wraps a ``pick_sample`` routine: while there is a
  challenger, with probability ``p_challenge`` it tries whichever of the
  challenger and θ* has the less certain estimate, so the evidence
  for or against the challenger grows until the gate decides.

On a deterministic problem repeated trials of one policy return the same
value, the noise is 0 and the gate is open; on noisy ones it closes by
itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from scarce._types import FloatArray
from scarce._validate import check_probability
from scarce.learning.optimize import Optimize
from scarce.learning.pick_sample import PickSample, reset_routine
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy, ReturnGroups, combine_groups, group_returns

__all__ = [
    "ChallengeExplore",
    "EvidenceGate",
    "NoiseSwitch",
    "policy_noise",
    "pooled_noise",
    "trial_noise",
]


def trial_noise(
    thetas: FloatArray,
    returns: FloatArray,
    n_choices: int | None = None,
    sure: float = 0.95,
    forgotten: ReturnGroups | None = None,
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
    trials) are left out. ``forgotten`` (a proxy's :attr:`~scarce.Proxy.forgotten`)
    adds the trials it no longer stores. Without any repeated policy it falls
    back to the spread of the stored returns (an upper bound: it also holds the
    differences between policies), and to ``inf`` below two trials.
    """
    sigma, dof = pooled_noise(thetas, returns, n_choices, sure, forgotten)
    if dof:
        return sigma
    returns = np.asarray(returns, dtype=np.float64)
    return float(np.std(returns, ddof=1)) if len(returns) >= 2 else float("inf")


def _policy_keys(thetas: FloatArray, n_choices: int | None, sure: float) -> FloatArray:
    """One row per policy, equal for trials of the same policy (see :func:`trial_noise`)."""
    if n_choices is None:
        return thetas
    rows = thetas.reshape(len(thetas), -1, n_choices)
    z = rows - rows.max(axis=2, keepdims=True)
    top = 1.0 / np.exp(z).sum(axis=2)  # probability of each rule's preferred choice
    sure_rows = np.all(top >= sure, axis=1)
    n_rules = rows.shape[1]
    # key: (is sure, skeleton padded with zeros) for sure policies, (0, θ) otherwise
    keys = np.zeros((len(thetas), thetas.shape[1] + 1))
    keys[:, 0] = sure_rows
    keys[~sure_rows, 1:] = thetas[~sure_rows]
    keys[sure_rows, 1 : 1 + n_rules] = rows[sure_rows].argmax(axis=2)
    return keys


def _groups(
    thetas: FloatArray,
    returns: FloatArray,
    n_choices: int | None,
    sure: float,
    forgotten: ReturnGroups | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """Distinct policies of the trials: (keys, counts, mean returns, sums of squares, their sum).

    The stored trials (``thetas``, ``returns``) and the ``forgotten`` ones.
    """
    thetas = np.asarray(thetas, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if thetas.ndim != 2 or returns.shape != (thetas.shape[0],):
        raise ValueError(
            f"thetas must be (N, P) and returns (N,), got {thetas.shape} and {returns.shape}"
        )
    known = np.all(np.isfinite(thetas), axis=1)
    width = thetas.shape[1] + (0 if n_choices is None else 1)
    keys, counts, means = np.zeros((0, width)), np.zeros(0), np.zeros(0)
    squares, total = np.zeros(0), 0.0
    if np.any(known):
        r = returns[known]
        keys, group, counts, means, squares = group_returns(
            _policy_keys(thetas[known], n_choices, sure), r
        )
        total = float(np.sum((r - means[group]) ** 2))  # summed in trial order, as always
    if forgotten is not None and len(forgotten.counts):
        fkeys, fcounts, fmeans, fsquares, index = _keyed(forgotten, n_choices, sure)
        hit = np.array([index.get(row.tobytes(), -1) for row in keys], dtype=np.intp)
        mine, theirs = np.flatnonzero(hit >= 0), hit[hit >= 0]
        if len(mine):  # policies both stored and forgotten: merge the pairs exactly
            # (combine_groups' formula for two groups, without re-sorting every group)
            n_a, n_b = counts[mine], fcounts[theirs]
            n = n_a + n_b
            mean = (n_a * means[mine] + n_b * fmeans[theirs]) / n
            squares = squares.copy()
            squares[mine] += (
                fsquares[theirs]
                + n_a * (means[mine] - mean) ** 2
                + n_b * (fmeans[theirs] - mean) ** 2
            )
            counts, means = counts.copy(), means.copy()
            counts[mine], means[mine] = n, mean
        rest = np.ones(len(fkeys), dtype=bool)
        rest[theirs] = False
        keys = np.vstack([keys, fkeys[rest]])
        counts = np.concatenate([counts, fcounts[rest]])
        means = np.concatenate([means, fmeans[rest]])
        squares = np.concatenate([squares, fsquares[rest]])
        total = float(np.sum(squares))
    return keys, counts, means, squares.astype(np.float64), total


def _keyed(
    forgotten: ReturnGroups, n_choices: int | None, sure: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, dict[bytes, int]]:
    """``forgotten`` grouped by :func:`_policy_keys`, with an index of the keys (cached on it)."""
    tag = ("policy keys", n_choices, sure)
    if tag not in forgotten.cache:
        keys, counts, means, squares = combine_groups(
            _policy_keys(forgotten.thetas, n_choices, sure),
            forgotten.counts,
            forgotten.means,
            forgotten.squares,
        )
        index = {row.tobytes(): i for i, row in enumerate(keys)}
        forgotten.cache[tag] = (keys, counts, means, squares, index)
    cached: tuple[FloatArray, FloatArray, FloatArray, FloatArray, dict[bytes, int]]
    cached = forgotten.cache[tag]
    return cached


def pooled_noise(
    thetas: FloatArray,
    returns: FloatArray,
    n_choices: int | None = None,
    sure: float = 0.95,
    forgotten: ReturnGroups | None = None,
) -> tuple[float, int]:
    """The pooled standard deviation of :func:`trial_noise` and its degrees of freedom
    (σ NaN and 0 when no policy was tried twice)."""
    _, counts, _, _, total = _groups(thetas, returns, n_choices, sure, forgotten)
    dof = round(float(np.sum(counts - 1)))
    if dof == 0:
        return float("nan"), 0
    return float(np.sqrt(total / dof)), dof


def policy_noise(
    thetas: FloatArray,
    returns: FloatArray,
    query: FloatArray,
    n_choices: int | None = None,
    sure: float = 0.95,
    strength: float = 2.0,
    forgotten: ReturnGroups | None = None,
) -> FloatArray:
    r"""Standard deviation of one trial's return for each policy in ``query``, shape ``(K,)``.

    Noise differs between policies (on tiger, always-listen's return never
    varies while a policy that opens a door spreads over ±100), so one pooled
    σ, dominated by the policy tried most, understates the noise of a
    challenger tried once. Here each queried policy has its own variance,
    shrunk towards a shared prior with the weight of ``strength`` trials:

    .. math:: \sigma_q^2 = rac{(n_q - 1)\,s_q^2 + \kappa\,\sigma_0^2}{n_q - 1 + \kappa},

    with :math:`n_q, s_q` the number of stored trials of policy q (grouped as
    in :func:`trial_noise`; ``query`` has shape ``(K, P)``) and their spread,
    κ = ``strength``, and :math:`\sigma_0^2` the mean over the policies tried
    at least twice of their variances, each policy counting once (the noise
    of a typical policy, not of the one tried most); without such a policy,
    the spread of all returns, and ``inf`` below two trials. A policy tried
    once or never has :math:`\sigma_0`; one tried often, its own spread.
    ``forgotten`` adds trials no longer stored, as in :func:`trial_noise`.
    """
    if not strength > 0:
        raise ValueError(f"strength must be > 0 (a number of trials), got {strength!r}")
    keys, counts, _, squares, _ = _groups(thetas, returns, n_choices, sure, forgotten)
    query = np.atleast_2d(np.asarray(query, dtype=np.float64))
    repeated = counts >= 2
    if np.any(repeated):
        prior = float(np.mean(squares[repeated] / (counts[repeated] - 1)))
    else:
        r = np.asarray(returns, dtype=np.float64)
        prior = float(np.var(r, ddof=1)) if len(r) >= 2 else float("inf")
    out = np.full(len(query), prior)
    if len(keys) and np.isfinite(prior):
        qkeys = _policy_keys(query, n_choices, sure)
        for k, key in enumerate(qkeys):
            hit = np.flatnonzero(np.all(keys == key, axis=1))
            if len(hit):
                dof = counts[hit[0]] - 1
                out[k] = (squares[hit[0]] + strength * prior) / (dof + strength)
    return np.sqrt(out)


def _square(se: float) -> float:
    """se², 0 where the estimator gives no standard error (NaN)."""
    return float(se) ** 2 if np.isfinite(se) else 0.0


@dataclass
class EvidenceGate:
    r"""Adopt the inner optimiser's candidate only when the data separate it from θ*.

    With :math:`\hat V_c, \hat V_*` the estimates of the candidate and of θ*,
    :math:`n_c, n_*` their effective sample sizes and :math:`\sigma_c,
    \sigma_*` the noise of one trial of each, the candidate becomes θ* iff

    .. math:: \hat V_c - \hat V_* > z\,\sqrt{\sigma_c^2/n_c + \sigma_*^2/n_*}.

    ``noise="pooled"`` (default) takes one σ for both, :func:`trial_noise`
    (pooled over repeated policies). ``noise="policy"`` takes each policy's
    own (:func:`policy_noise`: its repeated trials, shrunk towards the typical
    policy's), and, where trials vary at all, each variance :math:`\sigma^2/n`
    is at least the estimator's own squared standard error. The pooled σ is
    dominated by the policy tried most: on tiger, always-listen's zero spread
    lets a challenger's one lucky return through on long runs; with
    ``"policy"`` a challenger tried once is judged by a typical policy's
    spread (on a deterministic problem σ = 0 either way and the gate is
    open). On the tuning seeds the two tie at 100 trials (mean score 0.733
    pooled, 0.729 policy over 16 seeds), so the default stays. Near-deterministic
    policies are grouped by their skeleton.
    Otherwise θ* stays and the candidate is kept as :attr:`challenger` (for
    :class:`ChallengeExplore`). ``z`` = 0 adopts every strict improvement. The
    optimisation before the run's first trial (``i`` = 0: offline learning on
    stored or logged trials) always adopts its result — θ* is then only the
    random starting point.
    """

    inner: Optimize
    z: float = 1.0
    noise: Literal["pooled", "policy"] = "pooled"
    challenger: FloatArray | None = field(default=None, init=False, repr=False, compare=False)
    #: effective sample sizes of the challenger and of θ* at the last decision
    duel_ess: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False, compare=False)
    #: variances σ²/n of the challenger's and θ*'s estimates at the last decision
    duel_variance: tuple[float, float] = field(
        default=(0.0, 0.0), init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if not self.z >= 0:
            raise ValueError(f"z must be >= 0, got {self.z!r}")
        if self.noise not in ("policy", "pooled"):
            raise ValueError(f"noise must be 'policy' or 'pooled', got {self.noise!r}")

    def reset(self) -> None:
        """Forget the challenger (a new run starts) and reset the inner routine."""
        self.challenger = None
        reset_routine(self.inner)

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        theta, est = self.inner(proxy, theta_star, i, rng)
        if i == 0 or np.array_equal(theta, theta_star) or not np.all(np.isfinite(theta_star)):
            return theta, est  # i = 0: the optimisation before any trial (offline learning)
        star = proxy.evaluate(theta_star)
        thetas, returns = proxy.behaviour_thetas, proxy.experience.returns
        n_choices, forgotten = proxy.policy.n_choices, proxy.forgotten
        if self.noise == "policy":
            sigma_c, sigma_star = policy_noise(
                thetas, returns, np.stack([theta, theta_star]), n_choices, forgotten=forgotten
            )
        else:
            sigma_c = sigma_star = trial_noise(thetas, returns, n_choices, forgotten=forgotten)
        tiny = 1e-12
        n_c, n_star = max(est.ess, tiny), max(star.ess, tiny)
        var_c, var_star = sigma_c**2 / n_c, sigma_star**2 / n_star
        if self.noise == "policy":
            if max(sigma_c, sigma_star) > 0:
                # on a noisy problem, nor less than the estimator's own standard error
                var_c, var_star = max(var_c, _square(est.se)), max(var_star, _square(star.se))
            margin = self.z * np.sqrt(var_c + var_star)
        else:
            margin = self.z * sigma_c * np.sqrt(1 / n_c + 1 / n_star)
        if self.z == 0 or est.value - star.value > margin:
            self.challenger = None
            return theta, est
        self.challenger = theta.copy()
        self.duel_ess = (est.ess, star.ess)
        self.duel_variance = (float(var_c), float(var_star))
        return theta_star.copy(), star


@dataclass
class ChallengeExplore:
    """While the gate has a challenger, duel w.p. ``p_challenge``; else ask ``inner``.

    A duel trial is the challenger or θ*, whichever estimate has the larger
    variance σ²/n (the one more trials would sharpen most; with one pooled σ,
    the smaller effective sample size). No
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
        reset_routine(self.inner)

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
            var_challenger, var_star = self.gate.duel_variance
            ess_challenger, ess_star = self.gate.duel_ess
            if var_star > var_challenger or (
                var_star == var_challenger and ess_star < ess_challenger
            ):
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
        reset_routine(self.inner)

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
