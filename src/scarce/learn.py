r"""The ``learn`` loop (paper §3, Table ``learn``; DESIGN §1) and its REINFORCE instances.

.. code-block:: text

    learn(N):  D = (), θ* = random policy
               for i in 1..N:
                   θ  = pick_sample(D, θ*)
                   R,h = sample(θ)
                   D  = add_data(D, (θ, R, h))
                   θ* = optimize(D, θ*)

The three routines are replaceable strategies:

* :class:`UniformExplore` — the paper's ``pick_sample``: θ* with probability
  p*, otherwise a policy drawn uniformly from the policy space;
* :func:`keep_all` / :func:`keep_last` — ``add_data``;
* :class:`FullOptimizer` — full optimisation of the proxy estimate (L-BFGS,
  warm start plus restarts); :class:`GradientStep` — one step (REINFORCE).

``algorithm="reinforce"`` is Williams' REINFORCE: pick θ*, keep the newest
trial only, one IS-gradient step of decreasing size. ``"reinforce-explore"``
is Meuleau et al.'s variant: the trial comes from a mixture of θ* and a random
policy and the step is corrected by the likelihood ratio.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import check_discrete
from scarce.estimators import PER_DECISION, check_estimator
from scarce.exact import exact_value, trial_horizon
from scarce.experience import Episode
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy
from scarce.sampling import model_of, sample

__all__ = [
    "ALGORITHMS",
    "DEFAULT_EXPLORE",
    "EXPLORERS",
    "CoordinateExplore",
    "FullOptimizer",
    "GradientStep",
    "GridSearch",
    "LearnResult",
    "LocalExplore",
    "MixedExplore",
    "MixtureExplore",
    "RowExplore",
    "ScheduledExplore",
    "TrialRecord",
    "UniformExplore",
    "explorer",
    "iter_learn",
    "keep_all",
    "keep_last",
    "learn",
]

FloatArray = NDArray[np.float64]
ALGORITHMS: tuple[str, ...] = ("proxy", "reinforce", "reinforce-explore")


# --------------------------------------------------------------------- results
@dataclass(frozen=True)
class TrialRecord:
    """What happened at trial ``i`` (1-based) of a learn run.

    ``theta``: parameters of the policy tried; ``ret``: its return;
    ``exploit``: whether ``pick_sample`` chose θ*; ``theta_star``: the best
    policy after optimising; ``estimate``/``ess``: the proxy's estimate of it;
    ``exact_value``: its true value when the environment has a model, else
    None — over the trials' horizon, the basis of ``estimate`` too.
    """

    i: int
    theta: FloatArray
    ret: float
    exploit: bool
    theta_star: FloatArray
    estimate: float
    ess: float
    exact_value: float | None
    seconds: float


@dataclass(frozen=True)
class LearnResult:
    """Outcome of :func:`learn`: the final θ*, its estimate and value, and every trial."""

    theta: FloatArray
    estimate: float
    ess: float
    exact_value: float | None
    records: tuple[TrialRecord, ...]
    policy: FiniteStateController
    algorithm: str
    seconds: float

    @property
    def curve(self) -> FloatArray:
        """Exact value of θ* after each trial, shape ``(N,)`` (NaN without a model)."""
        return np.array([np.nan if r.exact_value is None else r.exact_value for r in self.records])

    @property
    def returns(self) -> FloatArray:
        """Return of each trial, shape ``(N,)``."""
        return np.array([r.ret for r in self.records])


# ----------------------------------------------------------------- strategies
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


class Optimize(Protocol):
    """``optimize``: the new θ* and the proxy's estimate of it."""

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]: ...


AddData = Callable[[Proxy, FloatArray, Episode], Proxy]


class _ThetaStarOr:
    """Shared ``pick_sample`` shape: θ* w.p. ``p_star``, else :meth:`explore` (one draw each)."""

    p_star: float

    def __post_init__(self) -> None:
        _check_probability("p_star", self.p_star)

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
        _check_probability("p_star", self.p_star)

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


def _check_scale(scale: float) -> None:
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale!r}")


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
        _check_scale(self.scale)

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
        _check_probability("p_two", self.p_two)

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
    ±``bound``), in random order and without repetition; when every such
    neighbour has been tried, :class:`RowExplore` (random redraws) takes over.
    This is policy improvement one decision rule at a time, with the proxy in
    the role of the evaluator: each neighbour's trial follows θ* wherever the
    rules agree, and the optimiser (which starts from the best trial's
    behaviour policy) adopts a neighbour as soon as its trial beats θ*.

    Stateful (it remembers θ* and the neighbours left): use one instance per
    learn run. ``p_repeat`` is the probability of trying an unchanged θ*
    again (useful when returns are noisy; ``learn(p_star=...)`` sets it).
    """

    bound: float = 10.0
    p_repeat: float = 0.0
    _reference: FloatArray | None = field(default=None, repr=False, compare=False)
    _left: list[tuple[int, int]] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_probability("p_repeat", self.p_repeat)
        if not self.bound > 0:
            raise ValueError(f"bound must be > 0, got {self.bound!r}")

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
        row, choice = self._left.pop()
        theta = theta_star.reshape(-1, policy.n_choices).copy()
        theta[row] = -self.bound
        theta[row, choice] = self.bound
        return theta.reshape(-1), False

    @staticmethod
    def _neighbours(
        policy: FiniteStateController, proxy: Proxy, theta_star: FloatArray,
        rng: np.random.Generator,
    ) -> list[tuple[int, int]]:  # fmt: skip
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
        _check_probability("p_local", self.p_local)
        _check_scale(self.scale)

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
        _check_probability("start", self.start)
        _check_probability("end", self.end)
        _check_probability("p_local", self.p_local)
        _check_scale(self.scale)
        if int(self.ramp) != self.ramp or self.ramp < 1:
            raise ValueError(f"ramp must be a positive integer, got {self.ramp!r}")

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


def explorer(name: str, *, p_star: float | None = None, scale: float = 1.0) -> PickSample:
    """The ``pick_sample`` strategy called ``name`` (see :data:`EXPLORERS`).

    ``p_star`` None means each strategy's default: 0.5, and for ``coordinate``
    (whose θ* trials happen when θ* changes) no repeats of an unchanged θ*.
    """
    if name == "coordinate":
        return CoordinateExplore(p_repeat=0.0 if p_star is None else p_star)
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


def keep_all(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of the paper's algorithm: remember every trial."""
    proxy.add(theta, episode)
    return proxy


def keep_last(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of REINFORCE: forget everything but the newest trial."""
    fresh = Proxy(proxy.policy, proxy.estimator)
    fresh.add(theta, episode)
    return fresh


@dataclass(frozen=True)
class FullOptimizer:
    r"""Full optimisation of the proxy estimate (paper §3): L-BFGS-B on the logits.

    Starts from the previous θ*, from the behaviour policy of the best return
    seen, and from ``restarts`` uniformly random policies; the best estimate
    wins (the previous θ* is kept unless beaten). Each climb stops after
    ``max_iter`` iterations or when an iteration gains less than ``tol``
    relative to the estimate (scipy's ``ftol``). Logits are boxed to
    ``[-logit_bound, logit_bound]`` so near-deterministic policies stay finite.

    A candidate replaces θ* if its estimate is higher by more than
    ``improvement × max(1, |estimate of θ*|)``, or, within that margin, if it
    puts more absolute weight on the data (larger ``log_mean_weight``). The WIS
    estimate has plateaus — every policy that reproduces the best stored
    trajectories, however unlikely in absolute terms, scores their return —
    and comparing raw estimates lets rounding noise walk θ* along them to
    policies that are far worse in truth; the tie-break walks towards the
    policies that reproduce those trajectories most reliably.

    Two guards against the other failure mode of WIS, an estimate that rests
    on one or two trajectories (paper §6):

    * ``lcb`` = λ > 0 maximises the lower confidence bound
      :math:`\hat V - \lambda\,\widehat{se}` instead of :math:`\hat V`
      (:func:`scarce.estimators.standard_error`); λ = 0 is the paper's optimiser;
    * ``min_ess`` (off by default): a candidate must also have an effective
      sample size of at least ``min(min_ess, ESS of θ*)``.
    """

    restarts: int = 2
    max_iter: int = 60
    logit_bound: float = 10.0
    tol: float = 1e-8
    min_ess: float = 0.0
    improvement: float = 1e-6
    lcb: float = 0.0

    def __post_init__(self) -> None:
        if int(self.restarts) != self.restarts or self.restarts < 0:
            raise ValueError(f"restarts must be a non-negative integer, got {self.restarts!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if not self.logit_bound > 0:
            raise ValueError(f"logit_bound must be > 0, got {self.logit_bound!r}")
        if not 0 < self.tol < 1:
            raise ValueError(f"tol must be in (0, 1), got {self.tol!r}")
        if not self.lcb >= 0:
            raise ValueError(f"lcb must be >= 0, got {self.lcb!r}")

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        policy = proxy.policy
        b = self.logit_bound
        starts = [np.clip(theta_star, -b, b)]
        returns = proxy.experience.returns
        if len(returns):
            best = proxy.behaviour_thetas[int(np.argmax(returns))]
            # logged trials (NaN rows) have no parameters to start from
            if np.all(np.isfinite(best)) and not np.array_equal(best, theta_star):
                starts.append(np.clip(best, -b, b))
        starts += [np.clip(policy.random_params(rng), -b, b) for _ in range(self.restarts)]
        # the old (lo, hi) form: scipy converts a Bounds object to it element by element
        bounds = [(-b, b)] * policy.n_params

        lam = self.lcb

        def objective(x: FloatArray) -> tuple[float, FloatArray]:
            est = proxy.evaluate(x, lcb=lam)
            return -est.lower_bound(lam), -est.gradient

        best_theta = starts[0]
        best_est = proxy.evaluate(best_theta, gradient=False)
        ess_floor = min(self.min_ess, best_est.ess)
        for x0 in starts:
            res = minimize(
                objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                options={"maxiter": self.max_iter, "ftol": self.tol, "gtol": 1e-10},
            )  # fmt: skip
            theta = np.asarray(res.x, dtype=np.float64)
            est = proxy.evaluate(theta, gradient=False)
            top, new = best_est.lower_bound(lam), est.lower_bound(lam)
            margin = self.improvement * max(1.0, abs(top))
            better = new > top + margin or (
                new >= top - margin and est.log_mean_weight > best_est.log_mean_weight + 1e-9
            )
            if better and est.ess >= ess_floor:
                best_theta, best_est = theta, est
        return best_theta, proxy.evaluate(best_theta)


@dataclass(frozen=True)
class GridSearch:
    """Exhaustive optimisation for one-dimensional policy spaces (one observation, two actions).

    The policy is then one number p = P(a1) in [ε/2, 1 − ε/2]; the proxy is
    evaluated on ``points`` evenly spaced values including both ends, and the
    first point within ``1e-9 × max(1, |best|)`` of the best value wins (so a
    flat estimate gives the lowest p, not a point picked by rounding noise).
    For horizon-1 problems (the paper's bandits) the WIS estimate is a ratio
    of functions linear in p, so its maximum lies at an end and the search is
    exact.
    """

    points: int = 101

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        policy = proxy.policy
        if not is_one_dimensional(policy):
            raise ValueError("GridSearch needs a one-observation, two-action reactive policy")
        thetas = _grid(policy, self.points)
        values = proxy.values(thetas)
        best = first_near_max(values)
        return thetas[best], proxy.evaluate(thetas[best])


def first_near_max(values: FloatArray, rtol: float = 1e-9) -> int:
    """Index of the first value within ``rtol × max(1, |max|)`` of the maximum."""
    top = float(np.max(values))
    return int(np.flatnonzero(values >= top - rtol * max(1.0, abs(top)))[0])


@functools.lru_cache(maxsize=16)
def _grid(policy: FiniteStateController, points: int) -> FloatArray:
    lo = policy.min_probability
    p = np.linspace(lo, 1 - lo, points)
    grid = np.stack([policy.params(np.array([[q, 1 - q]])) for q in p])
    grid.setflags(write=False)
    return grid


def is_one_dimensional(policy: FiniteStateController) -> bool:
    """True for a reactive policy with one observation and two actions (the bandits)."""
    return policy.n_memory == 1 and policy.n_obs == 1 and policy.n_actions == 2


@dataclass(frozen=True)
class GradientStep:
    r"""One step of gradient ascent on the IS estimate (REINFORCE's ``optimize``).

    Step size :math:`\text{lr} / \sqrt{i}`. With ``baseline`` the returns are
    centred on the running mean of all returns seen so far (state kept in
    ``history``), which lowers the variance without biasing the gradient.
    """

    lr: float = 0.1
    baseline: bool = True
    history: list[float] = field(default_factory=list, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr!r}")

    def __call__(
        self, proxy: Proxy, theta_star: FloatArray, i: int, rng: np.random.Generator
    ) -> tuple[FloatArray, Estimate]:
        exp = proxy.experience
        self.history.extend(float(r) for r in exp.returns[-1:])
        b = float(np.mean(self.history[:-1])) if self.baseline and len(self.history) > 1 else 0.0
        est = proxy.evaluate(theta_star)
        # IS weight of each stored trial for θ*: Φ(h|θ*) / Φ'(h)
        w = np.exp(proxy.log_weights(theta_star))
        grad = proxy.score(theta_star, w * (exp.returns - b) / len(exp))
        step = self.lr / np.sqrt(i)
        return theta_star + step * grad, Estimate(
            est.value, grad, est.ess, est.n, est.log_mean_weight
        )


# ------------------------------------------------------------------- the loop
def _check_probability(name: str, value: float) -> None:
    if not (0.0 <= float(value) <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")


def _check_env(env: gym.Env[Any, Any], policy: FiniteStateController) -> TabularPOMDP | None:
    model = model_of(env)
    if model is not None:
        n_obs, n_act = model.n_observations, model.n_actions
    else:
        n_obs, n_act = check_discrete(env)
    if (policy.n_obs, policy.n_actions) != (n_obs, n_act):
        raise ValueError(
            f"policy sizes (O={policy.n_obs}, A={policy.n_actions}) do not match the "
            f"environment (O={n_obs}, A={n_act})"
        )
    return model


def strategies(
    algorithm: str,
    *,
    p_star: float | None,
    restarts: int,
    max_iter: int,
    lr: float,
    baseline: bool,
    explore: str = DEFAULT_EXPLORE,
    explore_scale: float = 1.0,
    lcb: float = 0.0,
    tol: float = 1e-8,
) -> tuple[PickSample, AddData, Optimize, str]:
    """The (pick_sample, add_data, optimize, estimator override) of a named algorithm."""
    if algorithm == "proxy":
        optimizer: Optimize = FullOptimizer(restarts, max_iter, tol=tol, lcb=lcb)
        return explorer(explore, p_star=p_star, scale=explore_scale), keep_all, optimizer, ""
    if algorithm == "reinforce":
        return UniformExplore(1.0), keep_last, GradientStep(lr, baseline), "is"
    if algorithm == "reinforce-explore":
        mix = MixtureExplore(0.5 if p_star is None else p_star)
        return mix, keep_last, GradientStep(lr, baseline), "is"
    raise ValueError(f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")


def iter_learn(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    *,
    p_star: float | None = None,
    estimator: str = "wis",
    seed: int | np.random.Generator = 0,
    algorithm: str = "proxy",
    restarts: int = 2,
    max_iter: int = 60,
    tol: float = 1e-8,
    lr: float = 0.1,
    baseline: bool = True,
    explore: str = DEFAULT_EXPLORE,
    explore_scale: float = 1.0,
    lcb: float = 0.0,
    horizon: int | None = None,
    exact_every: int = 1,
    pick_sample: PickSample | None = None,
    add_data: AddData | None = None,
    optimize: Optimize | None = None,
    proxy: Proxy | None = None,
) -> Iterator[TrialRecord]:
    r"""Run the learn loop, yielding a :class:`TrialRecord` after every trial.

    Arguments are checked when it is called; the trials run as the returned
    iterator is consumed.

    Parameters
    ----------
    env:
        A Gymnasium environment with ``Discrete`` spaces (tabular models run in
        compiled code and report exact values of θ*).
    policy:
        The policy class searched.
    n_samples:
        Number of trials N in the environment.
    p_star:
        Probability of trying θ* rather than an exploratory policy (§4); None:
        the strategy's default (0.5; for ``coordinate``, θ* is tried whenever
        it changes and ``p_star`` is the probability of trying it again).
    estimator:
        ``wis`` (the paper's), ``is``, ``pdis`` or ``pdwis``.
    seed:
        Seed or generator; everything random is drawn from it.
    algorithm:
        ``proxy`` (the paper's), ``reinforce`` or ``reinforce-explore``.
    restarts, max_iter, tol:
        Random restarts, L-BFGS iterations and relative tolerance (``ftol``)
        per optimisation (``proxy``).
    explore, explore_scale:
        ``pick_sample`` by name (``proxy``): ``uniform`` (the paper's),
        ``local`` (:class:`LocalExplore`), ``rows`` (:class:`RowExplore`),
        ``coordinate`` (:class:`CoordinateExplore`; ignores ``p_star``),
        ``mixture`` (:class:`MixedExplore`, local or uniform with probability
        ½ each), ``schedule`` (:class:`ScheduledExplore`, p* rising from
        min(p*, 0.2) to max(p*, 0.8) over 50 trials); ``explore_scale`` is the
        logit noise of local trials.
    lcb:
        λ of the variance-aware optimiser (:class:`FullOptimizer`): maximise
        WIS − λ·se; 0 is the paper's optimiser.
    lr, baseline:
        Step size and running-mean baseline (REINFORCE variants).
    horizon:
        Steps per trial (default: the model's horizon).
    exact_every:
        Compute the exact value of θ* after every ``exact_every``-th trial (and
        the last); other records carry None. 1 records the whole curve.
    pick_sample, add_data, optimize:
        Replace the algorithm's routines.
    proxy:
        Start from stored trials (logged data); a new empty proxy by default.
    """
    if int(n_samples) != n_samples or n_samples < 0:
        raise ValueError(f"n_samples must be a non-negative integer, got {n_samples!r}")
    if p_star is not None:
        _check_probability("p_star", p_star)
    check_estimator(estimator)
    if lcb and estimator in PER_DECISION:
        raise ValueError(f"lcb needs a full-history estimator ('is' or 'wis'), not {estimator!r}")
    if int(exact_every) != exact_every or exact_every < 1:
        raise ValueError(f"exact_every must be a positive integer, got {exact_every!r}")
    pick, add, opt, forced = strategies(
        algorithm, p_star=p_star, restarts=restarts, max_iter=max_iter, lr=lr, baseline=baseline,
        explore=explore, explore_scale=explore_scale, lcb=lcb, tol=tol,
    )  # fmt: skip
    if algorithm == "proxy" and is_one_dimensional(policy):
        opt = GridSearch()
    pick = pick_sample or pick
    add = add_data or add
    opt = optimize or opt
    model = _check_env(env, policy)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if proxy is not None and proxy.policy != policy:
        raise ValueError("the proxy's policy class differs from the policy being learned")
    return _limited(env, policy, int(n_samples), model, rng, pick, add, opt,
                    proxy, estimator, forced, horizon, exact_every)  # fmt: skip


def _limited(*args: Any) -> Iterator[TrialRecord]:
    # The loop's matrix products are tiny: BLAS threads only add overhead and,
    # in parallel sweeps, oversubscribe the cores.
    with threadpool_limits(limits=1, user_api="blas"):
        yield from _loop(*args)


def _loop(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    model: TabularPOMDP | None,
    rng: np.random.Generator,
    pick: PickSample,
    add: AddData,
    opt: Optimize,
    proxy: Proxy | None,
    estimator: str,
    forced: str,
    horizon: int | None,
    exact_every: int,
) -> Iterator[TrialRecord]:
    data = proxy if proxy is not None else Proxy(policy, forced or estimator)
    theta_star = policy.random_params(rng)
    if len(data):
        theta_star, _ = opt(data, theta_star, 0, rng)
    known: tuple[bytes, float] | None = None  # θ* often survives a trial: value it once
    for i in range(1, int(n_samples) + 1):
        t0 = time.perf_counter()
        theta, exploit = pick(policy, data, theta_star, i, rng)
        episode = sample(env, policy, theta, rng, horizon=horizon)
        data = add(data, theta, episode)
        theta_star, est = opt(data, theta_star, i, rng)
        due = i % exact_every == 0 or i == n_samples
        exact = None
        if model is not None and due:
            key = theta_star.tobytes()
            if known is None or known[0] != key:
                steps = trial_horizon(model, horizon)
                known = (key, exact_value(model, policy.probabilities(theta_star), steps))
            exact = known[1]
        yield TrialRecord(
            i, theta, episode.ret, exploit, theta_star.copy(), est.value, est.ess, exact,
            time.perf_counter() - t0,
        )  # fmt: skip


def learn(
    env: gym.Env[Any, Any],
    policy: FiniteStateController,
    n_samples: int,
    *,
    p_star: float | None = None,
    estimator: str = "wis",
    seed: int | np.random.Generator = 0,
    algorithm: str = "proxy",
    restarts: int = 2,
    max_iter: int = 60,
    tol: float = 1e-8,
    lr: float = 0.1,
    baseline: bool = True,
    explore: str = DEFAULT_EXPLORE,
    explore_scale: float = 1.0,
    lcb: float = 0.0,
    horizon: int | None = None,
    exact_every: int = 1,
    pick_sample: PickSample | None = None,
    add_data: AddData | None = None,
    optimize: Optimize | None = None,
    proxy: Proxy | None = None,
    callback: Callable[[TrialRecord], None] | None = None,
) -> LearnResult:
    """Run the learn loop to the end; see :func:`iter_learn` for the parameters.

    ``callback`` is called with each :class:`TrialRecord` (for progress bars).
    With ``n_samples=0`` and a ``proxy`` of logged trials, learning is purely
    offline: one full optimisation of the proxy, no new trials.
    """
    t0 = time.perf_counter()
    if n_samples == 0 and proxy is not None and len(proxy):
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        opt = optimize or FullOptimizer(restarts, max_iter, tol=tol, lcb=lcb)
        model = _check_env(env, policy)
        with threadpool_limits(limits=1, user_api="blas"):
            theta, est = opt(proxy, policy.random_params(rng), 0, rng)
        exact = (
            exact_value(model, policy.probabilities(theta), trial_horizon(model, horizon))
            if model is not None
            else None
        )
        return LearnResult(theta, est.value, est.ess, exact, (), policy, algorithm,
                           time.perf_counter() - t0)  # fmt: skip
    records = []
    for record in iter_learn(
        env, policy, n_samples, p_star=p_star, estimator=estimator, seed=seed,
        algorithm=algorithm, restarts=restarts, max_iter=max_iter, tol=tol, lr=lr,
        baseline=baseline, explore=explore, explore_scale=explore_scale, lcb=lcb, horizon=horizon,
        exact_every=exact_every, pick_sample=pick_sample, add_data=add_data, optimize=optimize,
        proxy=proxy,
    ):  # fmt: skip
        records.append(record)
        if callback is not None:
            callback(record)
    if not records:
        raise ValueError("n_samples must be >= 1 to learn anything")
    last = records[-1]
    return LearnResult(
        last.theta_star, last.estimate, last.ess, last.exact_value, tuple(records), policy,
        algorithm, time.perf_counter() - t0,
    )  # fmt: skip
