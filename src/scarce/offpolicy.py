r"""Off-policy evaluation: what a policy would have earned on trials logged by others.

:func:`add_to_proxy` stores logged trials in a :class:`~scarce.Proxy` — with the
logging system's own action probabilities, or, when a ``behavior`` column
names a saved policy, with its parameters so that they join the mixture
denominator. :func:`evaluate_logged` gives the estimate of a policy with its
effective sample size, standard error and a bootstrap interval over episodes.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from scarce._validate import check_non_negative_int
from scarce.estimators import MIN_RELIABLE_ESS, check_estimator, reliability_warnings
from scarce.logged import LoggedExperience
from scarce.policies.fsc import FiniteStateController
from scarce.policy_io import load_policy
from scarce.proxy import Proxy

__all__ = ["OffPolicyEstimate", "add_to_proxy", "check_policy_fits_data", "evaluate_logged"]


class OffPolicyEstimate(NamedTuple):
    """A policy's estimated value from logged trials.

    ``value``, ``ess`` and ``se`` as in :class:`~scarce.Estimate`; ``episodes``:
    trials used; ``ci95``: the 2.5 % and 97.5 % quantiles of the estimate over
    ``bootstrap`` resamples of the episodes (None without resamples, or when
    the estimate rests on too few effective trials for resampling to mean
    anything); ``warnings``: what makes the estimate unreliable, with remedies.
    """

    value: float
    ess: float
    se: float
    episodes: int
    ci95: tuple[float, float] | None
    bootstrap: int
    warnings: tuple[str, ...] = ()


def add_to_proxy(
    proxy: Proxy, logged: LoggedExperience, index: NDArray[np.int64] | None = None
) -> None:
    """Store logged trials (or those at ``index``) in a :class:`scarce.Proxy`.

    ``action_prob`` trials go in with their own logging probabilities
    (:meth:`~scarce.Proxy.extend_logged`); ``behavior`` trials with the saved
    policy's parameters (:meth:`~scarce.Proxy.extend`), so they join the mixture.
    The saved policies must be of the proxy's policy class.
    """
    idx = np.arange(len(logged)) if index is None else np.asarray(index, dtype=np.int64)
    exp = logged.experience.subset(idx)
    if logged.behaviour is None:
        proxy.extend_logged(exp, logged.log_behaviour[idx, : exp.horizon])
        return
    cache: dict[str, NDArray[np.float64]] = {}
    thetas = []
    for i in idx:
        name = logged.behaviour[int(i)]
        assert name is not None
        if name not in cache:
            path = Path(name) if logged.base is None else logged.base / name
            saved = load_policy(path)
            if saved.policy != proxy.policy:
                raise ValueError(
                    f"episode {logged.episode_ids[int(i)]}: behavior {name} is a "
                    f"{saved.policy.describe()}, the proxy evaluates {proxy.policy.describe()}"
                )
            cache[name] = saved.theta
        thetas.append(cache[name])
    proxy.extend(np.array(thetas), exp)


def check_policy_fits_data(
    policy: FiniteStateController,
    logged: LoggedExperience,
    *,
    policy_from: str = "the policy",
    data_from: str = "the data",
) -> None:
    """One error naming both sizes, and where each came from, if the data do not fit the policy."""
    exp = logged.experience
    valid = exp.observations >= 0
    if not valid.any():
        return
    o_max, a_max = int(exp.observations[valid].max()), int(exp.actions[valid].max())
    if o_max >= policy.n_obs or a_max >= policy.n_actions:
        raise ValueError(
            f"the policy and the data come from different problems: {policy_from} has "
            f"O={policy.n_obs} observations and A={policy.n_actions} actions, {data_from} "
            f"has observations up to {o_max} and actions up to {a_max} "
            f"(O >= {o_max + 1}, A >= {a_max + 1})"
        )


def evaluate_logged(
    policy: FiniteStateController,
    theta: ArrayLike,
    logged: LoggedExperience,
    *,
    estimator: str = "wis",
    bootstrap: int = 200,
    seed: int | np.random.Generator = 0,
) -> OffPolicyEstimate:
    """The ``estimator`` estimate of ``theta`` from ``logged``, with a bootstrap interval.

    Each of the ``bootstrap`` resamples draws the episodes with replacement
    (from ``seed``) and re-estimates; 0 gives no interval. Below
    :data:`~scarce.estimators.MIN_RELIABLE_ESS` effective trials no interval is
    computed (resampling one effective trial gives a spread of zero, not an
    interval) and ``warnings`` says so.
    """
    estimator = check_estimator(estimator)
    check_non_negative_int("bootstrap", bootstrap)
    if len(logged) == 0:
        raise ValueError("the logged data hold no trials")

    def estimate_on(index: NDArray[np.int64]) -> tuple[float, float, float]:
        proxy = Proxy(policy, estimator)
        add_to_proxy(proxy, logged, index)
        est = proxy.evaluate(theta, gradient=False)
        return est.value, est.ess, est.se

    n = len(logged)
    value, ess, se = estimate_on(np.arange(n))
    warnings = reliability_warnings(ess)
    if warnings and bootstrap:
        warnings += (f"no bootstrap interval: it needs ESS >= {MIN_RELIABLE_ESS:g}, got {ess:.1f}",)
        return OffPolicyEstimate(value, ess, se, n, None, 0, warnings)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    boots = [estimate_on(rng.integers(0, n, n))[0] for _ in range(int(bootstrap))]
    ci = None
    if boots:
        lo, hi = np.quantile(boots, [0.025, 0.975])
        ci = (float(lo), float(hi))
    return OffPolicyEstimate(value, ess, se, n, ci, int(bootstrap), warnings)
