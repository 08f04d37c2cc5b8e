r"""A fresh start against a stalled run, tried beside θ* and kept only if the trials prefer it.

A ``proxy-gradient`` run can settle within a few dozen trials on a
near-deterministic local optimum whose trials all say the same: on 4x3 a loop
that never reaches a terminal, worth −0.8, where the true gradient is about 0,
while the exact-gradient climb from a fresh random start gets past it (issue
15; paper §6 names exploration as the open question). :class:`StallRestart`
(the ``optimize`` routine) notices the stall and climbs a *challenger* from a
fresh start with its own Adam moments; :class:`StallExplore` (the
``pick_sample`` routine) runs the challenger's trials. θ* — the learner's
answer, whose value the curve records — goes on climbing from where it
stalled (on the challenger's trials too) until the estimate prefers the
challenger, so a fresh start that leads nowhere costs trials, never the
answer.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from scarce._types import FloatArray
from scarce._validate import check_non_negative_int, check_positive, check_positive_int
from scarce.learning.optimize import AdamStep
from scarce.learning.pick_sample import PickSample, reset_routine
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy

__all__ = ["JUDGES", "StallExplore", "StallRestart"]

#: What :class:`StallRestart` can hold a challenger's estimate against.
JUDGES: tuple[str, ...] = ("returns", "estimate")


@dataclass
class StallRestart:
    r"""Climb a challenger from a fresh start where θ*'s trials have stalled (``optimize``).

    Wraps ``inner``, the run's :class:`~scarce.learning.AdamStep`. When the last
    ``alike`` returns agree (their spread at most 1 % of every stored return's)
    and fall short of the best return before them, and fewer than ``until``
    trials are stored, a challenger starts from ``scale`` times
    ``policy.random_params(rng)`` (learn's own first θ*), climbed by a fresh copy
    of ``inner``; its trials are run by :class:`StallExplore` in θ*'s place.
    From the challenger's ``early``-th trial on it is dropped as soon as its
    estimate falls more than ``z`` of its standard errors below θ*'s (on
    tiger a fresh start is worth −500 against always-listen's −20: it lasts two
    trials); after ``trials`` of its trials the higher estimate is θ* and goes on
    with its own moments. At most ``limit`` challengers a run. Every trial stays
    in the proxy, so each informs both. θ* takes its own step after each of the
    challenger's trials too (a stall may be a slow climb), unless ``hold``: then
    it waits where it is. ``judge``: what the challenger's estimate is held
    against — ``"estimate"``, θ*'s estimate at the time, or ``"returns"``, the
    mean of the ``alike`` stalled returns, θ*'s own trials: the climb has selected
    θ*'s estimate upward (on a 4x3 stall it read −0.40 ± 0.38 where θ* is worth
    −0.8), its trials have not.
    """

    inner: AdamStep
    scale: float = 1.0
    limit: int = 2
    alike: int = 5
    trials: int = 15
    until: int = 50
    z: float = 3.0
    early: int = 2
    hold: bool = False
    judge: str = "estimate"
    _challenger: tuple[FloatArray, AdamStep] | None = field(
        default=None, init=False, repr=False, compare=False
    )
    _since: int = field(default=0, init=False, repr=False, compare=False)
    _count: int = field(default=0, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.inner, AdamStep):
            raise TypeError(
                f"StallRestart wraps an AdamStep (proxy-gradient's steps), got "
                f"{type(self.inner).__name__}"
            )
        check_positive("scale", self.scale)
        check_non_negative_int("limit", self.limit)
        check_positive_int("alike", self.alike)
        check_positive_int("trials", self.trials)
        check_positive_int("until", self.until)
        if not self.z >= 0.0:
            raise ValueError(f"z must be >= 0 (a number of standard errors), got {self.z!r}")
        check_positive_int("early", self.early)
        if self.judge not in JUDGES:
            raise ValueError(
                f"judge must be 'estimate' (θ*'s estimate now) or 'returns' (the mean of the "
                f"stalled returns), got {self.judge!r}"
            )
        if self.early > self.trials:
            raise ValueError(
                f"early={self.early} must not exceed trials={self.trials}: the challenger "
                "is judged at the latest after its trials"
            )

    @property
    def challenger(self) -> FloatArray | None:
        """The challenger's parameters while one is tried, shape ``(P,)``; else None."""
        return None if self._challenger is None else self._challenger[0].copy()

    @property
    def challengers(self) -> int:
        """Challengers started so far in this run."""
        return self._count

    @property
    def alphas(self) -> tuple[float, ...]:
        """θ*'s :class:`~scarce.learning.AdamStep` :attr:`~scarce.learning.AdamStep.alphas`."""
        return self.inner.alphas

    def reset(self) -> None:
        """Forget the moments, the challenger and the count (a new run starts)."""
        self.inner.reset()
        self._challenger, self._since, self._count = None, 0, 0

    def _stalled(self, returns: FloatArray) -> bool:
        """The last ``alike`` returns agree and fall short of the best before them."""
        n = len(returns)
        if self._count >= self.limit or n >= self.until or n <= self.alike:
            return False
        if n - self._since < self.alike:  # each of them after the last challenger
            return False
        last, before = returns[-self.alike :], returns[: -self.alike]
        spread = float(np.ptp(returns))
        return float(np.ptp(last)) <= 0.01 * spread and float(last.mean()) < float(before.max())

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        returns = np.asarray(proxy.experience.returns, dtype=np.float64)  # no copy: (N,)
        n = len(returns)
        if self._challenger is None and self._stalled(returns):
            step = copy.deepcopy(self.inner)
            step.reset()
            self._challenger = (self.scale * proxy.policy.random_params(rng), step)
            self._since, self._count = n, self._count + 1
            return self._climb_challenger(proxy, theta_star, i, rng)
        if self._challenger is not None:
            theta, step = self._challenger
            if n - self._since >= self.early:
                mine = proxy.evaluate(theta, gradient=False)
                if self.judge == "returns":  # θ*'s own trials that fired the restart
                    theirs = float(returns[self._since - self.alike : self._since].mean())
                else:
                    theirs = proxy.evaluate(theta_star, gradient=False).value
                if n - self._since >= self.trials or theirs - mine.value > self.z * mine.se:
                    self._challenger = None
                    if mine.value > theirs:  # the challenger is θ*, with its own moments
                        self.inner = step
                        return self.inner(proxy, theta, i, rng)
                    self._since = n
                    return self.inner(proxy, theta_star, i, rng)
            return self._climb_challenger(proxy, theta_star, i, rng)
        return self.inner(proxy, theta_star, i, rng)

    def _climb_challenger(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        """One step of the challenger; θ* stays where it is unless it does not ``hold``."""
        assert self._challenger is not None
        theta, step = self._challenger
        theta, _ = step(proxy, theta, i, rng)
        self._challenger = (theta, step)
        if not self.hold:
            return self.inner(proxy, theta_star, i, rng)
        theta_star = np.array(theta_star, dtype=np.float64)
        return theta_star, proxy.evaluate(theta_star, gradient=False)


@dataclass(frozen=True)
class StallExplore:
    """``inner``'s trial, or :class:`StallRestart`'s challenger while it has one (``pick_sample``).

    ``inner`` is asked every time, so its random draws do not depend on whether a
    challenger runs; the challenger's trials are not θ*'s (``exploit`` False).
    """

    inner: PickSample
    restart: StallRestart

    def reset(self) -> None:
        """Reset the inner routine (the restart is reset as the optimiser)."""
        reset_routine(self.inner)

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        theta, exploit = self.inner(policy, proxy, theta_star, i, rng)
        challenger = self.restart.challenger
        return (theta, exploit) if challenger is None else (challenger, False)
