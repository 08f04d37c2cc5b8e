r"""``pick_sample``: which policy to try next (paper §3, §4 and §6).

The paper's routine is :class:`UniformExplore` (θ* with probability p*, else a
policy drawn uniformly). The others explore near θ* — Gaussian noise on its
logits (:class:`LocalExplore`), one decision rule redrawn (:class:`RowExplore`)
or changed to each alternative in turn (:class:`CoordinateExplore`, the
default of :func:`scarce.learn`) — or mix and schedule those.
:func:`explorer` builds one by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from scarce._types import FloatArray
from scarce._validate import check_positive, check_positive_int, check_probability
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Proxy

__all__ = [
    "DEFAULT_EXPLORE",
    "EXPLORERS",
    "CoordinateExplore",
    "LocalExplore",
    "MixedExplore",
    "MixtureExplore",
    "PickSample",
    "RowExplore",
    "ScheduledExplore",
    "Stateful",
    "UniformExplore",
    "explorer",
    "reset_routine",
]


@runtime_checkable
class Stateful(Protocol):
    """A strategy that keeps state during a run; the learn loop resets it before each run."""

    def reset(self) -> None: ...


def reset_routine(routine: object) -> None:
    """Reset ``routine`` before a run if it keeps state (:class:`Stateful`); else nothing."""
    if isinstance(routine, Stateful):
        routine.reset()


class PickSample(Protocol):
    """``pick_sample``: the parameters of the next policy to try, and whether it is θ*."""

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]: ...


class _ThetaStarOr:
    """Shared ``pick_sample`` shape: θ* w.p. ``p_star``, else :meth:`explore` (one draw each)."""

    p_star: float

    def __post_init__(self) -> None:
        check_probability("p_star", self.p_star)

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        if rng.random() < self.p_star:
            return theta_star.copy(), True
        return self.explore(policy, theta_star, rng), False

    def explore(
        self, policy: FiniteStateController, theta_star: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        """The parameters of an exploratory trial."""
        raise NotImplementedError


@dataclass(frozen=True)
class UniformExplore(_ThetaStarOr):
    """The paper's ``pick_sample`` (§4): θ* w.p. ``p_star``, else a uniformly random policy."""

    p_star: float = 0.5

    def explore(
        self, policy: FiniteStateController, theta_star: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        return policy.random_params(rng)


@dataclass(frozen=True)
class MixtureExplore:
    """Meuleau's exploration: the table ``p·π(θ*) + (1 − p)·π(random)``, one trial.

    The mixed table is a policy of the same class, so the trial enters the
    proxy with its own parameters and is corrected by the likelihood ratio.
    """

    p_star: float = 0.5

    def __post_init__(self) -> None:
        check_probability("p_star", self.p_star)

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        mixed = self.p_star * policy.probabilities(theta_star) + (1 - self.p_star) * (
            policy.probabilities(policy.random_params(rng))
        )
        return policy.params(mixed), self.p_star == 1.0


def _perturb(
    policy: FiniteStateController, theta_star: FloatArray, scale: float, rng: np.random.Generator
) -> FloatArray:
    """θ* with Gaussian noise of standard deviation ``scale`` on every logit."""
    return theta_star + scale * rng.standard_normal(policy.n_params)


@dataclass(frozen=True)
class LocalExplore(_ThetaStarOr):
    """Local search (paper §6): θ* w.p. ``p_star``, else θ* plus N(0, ``scale``²) on each logit.

    Trials near θ* make the estimate accurate where the optimiser is about to
    move; the perturbed policy enters the mixture denominator like any other.
    """

    p_star: float = 0.5
    scale: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("scale", self.scale)

    def explore(
        self, policy: FiniteStateController, theta_star: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        return _perturb(policy, theta_star, self.scale, rng)


@dataclass(frozen=True)
class RowExplore(_ThetaStarOr):
    r"""Coordinate-wise local search: θ* w.p. ``p_star``, else θ* with one (m, o) row redrawn.

    The redrawn row (two rows w.p. ``p_two``) gets fresh logits from
    :meth:`~FiniteStateController.random_params`; the rest of the controller is
    θ*'s. When θ* is near-deterministic — as WIS maximisation makes it —
    Gaussian noise on its saturated logits changes almost nothing, while
    changing one decision rule consistently shows what that rule is worth: the
    trial follows θ* everywhere else, so it also keeps most of its weight
    under θ* and its neighbours.
    """

    p_star: float = 0.5
    p_two: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability("p_two", self.p_two)

    def explore(
        self, policy: FiniteStateController, theta_star: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        n_rows = policy.n_memory * policy.n_obs
        k = 2 if n_rows > 1 and rng.random() < self.p_two else 1
        rows = rng.choice(n_rows, size=k, replace=False)
        theta = theta_star.reshape(n_rows, policy.n_choices).copy()
        theta[rows] = policy.random_params(rng).reshape(n_rows, policy.n_choices)[rows]
        return theta.reshape(-1)


@dataclass
class CoordinateExplore:
    r"""Coordinate search over decision rules: try every one-rule change of θ*, once.

    Each new θ* is tried once (its trial shows which (memory, observation)
    rows it uses). Then, until θ* changes, every trial is θ* with one *used*
    row replaced by a deterministic choice it does not already prefer (logits
    ±``bound``), in random order (or most promising first: ``kappa``) and
    without repetition; when every such
    neighbour has been tried, :class:`RowExplore` (random redraws) takes over.
    This is policy improvement one decision rule at a time, with the proxy in
    the role of the evaluator: each neighbour's trial follows θ* wherever the
    rules agree, and the optimiser (which starts from the best trial's
    behaviour policy) adopts a neighbour as soon as its trial beats θ*.

    It remembers θ* and the neighbours left; :func:`scarce.learn` calls
    :meth:`reset` at the start of every run, so one instance can serve many.
    ``p_repeat`` is the probability of trying an unchanged θ* again (useful
    when returns are noisy; ``learn(p_star=...)`` sets it). ``kappa`` = κ
    orders the neighbours: None (default) tries them in random order; a
    number tries first, at each trial, the one with the highest
    :math:`\hat V + \kappa\, s / \sqrt{\mathrm{ESS}}` under the proxy (s: the
    spread of the stored returns) — the data's best guess, with a bonus for
    what they know little about (an upper confidence bound). Measured and not
    adopted: on the tuning seeds κ = 1 lifted load-unload's value after 50
    trials from 10.96 to 12.30 (paired +1.34 ± 0.59, 16 seeds) and left the
    mean final score of the eight race problems where it was; on the race's
    report seeds it lost (mean final score 0.69 against 0.73, load-unload
    0.83 against 0.89).
    """

    bound: float = 10.0
    p_repeat: float = 0.0
    kappa: float | None = None
    _reference: FloatArray | None = field(default=None, init=False, repr=False, compare=False)
    _left: list[tuple[int, int]] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_probability("p_repeat", self.p_repeat)
        check_positive("bound", self.bound)
        if self.kappa is not None and not self.kappa >= 0:
            raise ValueError(f"kappa must be >= 0 or None (random order), got {self.kappa!r}")

    def reset(self) -> None:
        """Forget θ* and the neighbours left (a new run starts)."""
        self._reference, self._left = None, None

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        if self._reference is None or not np.array_equal(self._reference, theta_star):
            self._reference, self._left = theta_star.copy(), None
            return theta_star.copy(), True
        if self._left is None:
            self._left = self._neighbours(policy, proxy, theta_star, rng)
        if rng.random() < self.p_repeat:
            return theta_star.copy(), True
        if not self._left:
            return RowExplore(0.0)(policy, proxy, theta_star, i, rng)
        if self.kappa is None or not len(proxy):  # random order (nothing to rank them by yet)
            j = len(self._left) - 1
        else:
            j = self._most_promising(proxy, theta_star)
        row, choice = self._left.pop(j)
        return self._neighbour(theta_star, row, choice, policy.n_choices), False

    def _neighbour(
        self, theta_star: FloatArray, row: int, choice: int, n_choices: int
    ) -> FloatArray:
        theta = theta_star.reshape(-1, n_choices).copy()
        theta[row] = -self.bound
        theta[row, choice] = self.bound
        return theta.reshape(-1)

    def _most_promising(self, proxy: Proxy, theta_star: FloatArray) -> int:
        """Index of the neighbour left with the highest estimate + κ·s/√ESS (s: returns' spread)."""
        assert self._left is not None and self.kappa is not None
        returns = proxy.experience.returns
        spread = float(np.std(returns, ddof=1)) if len(returns) >= 2 else 0.0
        n_choices = proxy.policy.n_choices
        scores = np.empty(len(self._left))
        for j, (row, choice) in enumerate(self._left):
            est = proxy.evaluate(
                self._neighbour(theta_star, row, choice, n_choices), gradient=False
            )
            value = est.value if np.isfinite(est.value) else -np.inf
            scores[j] = value + self.kappa * spread / np.sqrt(max(est.ess, 1e-12))
        return int(len(scores) - 1 - np.argmax(scores[::-1]))  # ties: the random order's next

    @staticmethod
    def _neighbours(
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        rng: np.random.Generator,
    ) -> list[tuple[int, int]]:
        """(row, choice) pairs to try: rows θ*'s newest trial used, choices it does not prefer."""
        n_rows = policy.n_memory * policy.n_obs
        rows = np.arange(n_rows)
        exp = proxy.experience
        if len(exp):
            k = len(exp) - 1  # θ*'s trial: the newest one
            length = int(exp.lengths[k])
            mem, obs = exp.memories[k, :length], exp.observations[k, :length]
            if length and np.all(mem >= 0):
                rows = np.unique(mem * policy.n_obs + obs)
        best = theta_star.reshape(n_rows, policy.n_choices).argmax(axis=1)
        pairs = [(int(r), c) for r in rows for c in range(policy.n_choices) if c != best[r]]
        return [pairs[j] for j in rng.permutation(len(pairs))]


@dataclass(frozen=True)
class MixedExplore(_ThetaStarOr):
    """θ* w.p. ``p_star``; otherwise a local perturbation w.p. ``p_local``, else uniform.

    Local trials refine the neighbourhood of θ*; uniform ones keep the proxy
    informed about the rest of the policy space (and about other optima).
    """

    p_star: float = 0.5
    p_local: float = 0.5
    scale: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability("p_local", self.p_local)
        check_positive("scale", self.scale)

    def explore(
        self, policy: FiniteStateController, theta_star: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        if rng.random() < self.p_local:
            return _perturb(policy, theta_star, self.scale, rng)
        return policy.random_params(rng)


@dataclass(frozen=True)
class ScheduledExplore:
    r"""A p* schedule: from ``start`` at trial 1 to ``end`` at trial ``ramp``, then constant.

    Non-θ* trials are drawn as by :class:`MixedExplore` (``p_local``,
    ``scale``). Exploration is heavy while the proxy knows little and fades
    as trials accumulate.
    """

    start: float = 0.2
    end: float = 0.8
    ramp: int = 50
    p_local: float = 0.5
    scale: float = 1.0

    def __post_init__(self) -> None:
        check_probability("start", self.start)
        check_probability("end", self.end)
        check_probability("p_local", self.p_local)
        check_positive("scale", self.scale)
        check_positive_int("ramp", self.ramp)

    def p_star_at(self, i: int) -> float:
        """p* at trial ``i`` (1-based)."""
        frac = min(max(i - 1, 0) / max(self.ramp - 1, 1), 1.0)
        return self.start + (self.end - self.start) * frac

    def __call__(
        self,
        policy: FiniteStateController,
        proxy: Proxy,
        theta_star: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, bool]:
        inner = MixedExplore(self.p_star_at(i), self.p_local, self.scale)
        return inner(policy, proxy, theta_star, i, rng)


#: ``explore=`` names of :func:`learn` (the paper's is ``uniform``).
#: ``coordinate`` is the default: fastest to 90 % of the optimum in ``benchmarks/race.py``.
EXPLORERS: tuple[str, ...] = ("uniform", "local", "rows", "coordinate", "mixture", "schedule")
DEFAULT_EXPLORE = "coordinate"


def explorer(
    name: str, *, p_star: float | None = None, scale: float = 1.0, bonus: float | None = None
) -> PickSample:
    """The ``pick_sample`` strategy called ``name`` (see :data:`EXPLORERS`).

    ``p_star`` None means each strategy's default: 0.5, and for ``coordinate``
    (whose θ* trials happen when θ* changes) no repeats of an unchanged θ*.
    ``bonus`` is coordinate search's κ (:class:`CoordinateExplore`).
    """
    if name == "coordinate":
        return CoordinateExplore(p_repeat=0.0 if p_star is None else p_star, kappa=bonus)
    p_star = 0.5 if p_star is None else p_star
    if name == "uniform":
        return UniformExplore(p_star)
    if name == "local":
        return LocalExplore(p_star, scale)
    if name == "rows":
        return RowExplore(p_star)
    if name == "mixture":
        return MixedExplore(p_star, 0.5, scale)
    if name == "schedule":
        return ScheduledExplore(start=min(p_star, 0.2), end=max(p_star, 0.8), scale=scale)
    raise ValueError(f"unknown explore strategy {name!r}; choose one of {', '.join(EXPLORERS)}")
