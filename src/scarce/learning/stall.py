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
answer. At set trial counts a challenger is also planned in the fitted model and
duels θ*, turn about, until their returns tell them apart.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from scarce._types import FloatArray
from scarce._validate import (
    check_non_negative_int,
    check_positive,
    check_positive_int,
    check_trial_counts,
)
from scarce.envs.model import TabularPOMDP
from scarce.experience import Experience
from scarce.fitting import FittedModel, ModelControl, check_history, check_lean, fit_models
from scarce.learning.optimize import AdamStep, control_model, fitted_model_plan, fitted_value
from scarce.learning.pick_sample import PickSample, reset_routine
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import Estimate, Proxy

__all__ = ["JUDGES", "StallExplore", "StallRestart"]

#: What :class:`StallRestart` can hold a challenger's estimate against.
JUDGES: tuple[str, ...] = ("returns", "estimate")

#: How :class:`StallRestart` picks among the plans of several fits (``plan_models`` > 1).
PLAN_PICKS: tuple[str, ...] = ("least", "most")


def pessimistic(fit: FittedModel, weight: float) -> TabularPOMDP:
    r"""``fit.model`` with each step's reward lowered by
    :math:`w / \sqrt{n(a, s) + 1}` (``weight`` *w*, :math:`n` = ``fit.visits`` ``(A, S)``)."""
    if fit.visits is None:
        raise ValueError("a pessimistic plan needs the fit's visits (a FittedModel of fit_models)")
    model = fit.model
    rewards = np.array(model.rewards, dtype=np.float64)  # (A, S, S', O)
    penalty = weight / np.sqrt(np.asarray(fit.visits, dtype=np.float64) + 1.0)  # (A, S)
    return model.replace(rewards=rewards - penalty[:, :, None, None])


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

    ``plan_at``: after these many stored trials (while no challenger runs) a challenger
    is also *planned* in the proxy's fitted model (:func:`~scarce.learning.fitted_model_plan`:
    L-BFGS-B on the fit's exact value from θ* and ``plan_starts`` fresh starts,
    ``plan_iter`` iterations each, logits boxed to ±``plan_bound``: 3, chosen on the
    tuning seeds against the Adam step's 5, so that a plan stays soft enough to climb
    from) and tried where the fit rates it above θ* by ``plan_margin`` times the
    standard deviation of the stored returns. The fit knows more than the estimate
    near the data and nothing far from it: from 25 trials of a near-uniform cheese
    controller a plan scores 0.99 on one fit and 0.22 on another. So a planned challenger
    takes turns with θ* (its own trial first) and is judged by the two runs' own
    returns in the duel: after ``plan_early`` trials each it is θ* as soon as its mean
    return beats θ*'s by ``plan_z`` standard errors of the difference (Welch's), dropped
    as soon as it falls that far behind or the two say exactly the same, and dropped
    after ``trials`` trials of the duel without a clear win — θ* keeps a tie.
    ``plan_fit_restarts`` > 0 plans instead in the likelier of the proxy's fit and a fresh
    one from that many random starts of ``plan_fit_iter`` EM steps (0, the default: the
    proxy's own fit; more starts find the good fits more often, at more CPU).
    ``plan_models`` > 1 (with ``plan_fit_restarts``) plans in each of that many likeliest of
    those fits instead and tries the plan whose *least* gain over θ* across them is the
    largest, where that least gain beats the margin: a plan one fit overrates (the
    diagnosis of issue 15: by up to 3.7 in score) must convince the others too
    (measured with 3 on the tuning seeds: −0.013 ± 0.012 over 4x3, paint, cheese and
    loadunload at 1.5–2.5× the CPU; not the defaults, ``docs/tuning-history.md``);
    ``plan_pick="most"`` tries instead the plan whose *largest* gain in any fit is the
    largest (optimism where the fits disagree: a trial where the model is least sure;
    measured: −0.009 ± 0.019, cheese 0.93 against 0.98; not the defaults either).
    ``plan_from_star`` False climbs the plan from the fresh starts only, not from θ*: a plan
    off θ*'s hill of the fit (the diagnosis: plans climbed from θ* too stay on its hill of
    the truth, most within ±0.08 of it), still judged against θ* (measured on the tuning
    seeds: −0.008 against the defaults' plans over the four problems above; not the
    defaults). Measured on the same tuning seeds and problems, none the defaults
    (``docs/tuning-history.md``): ``plan_scale``, the plan's fresh starts at this scale
    instead of ``scale`` (1.0: −0.013); ``plan_fit_states``, the plan's fits of this many
    states (the proxy's fit then does not compete: 4 with ``plan_fit_iter=300``, −0.024;
    paint's four states lift paint to 0.85, 4x3 falls to 0.66); ``plan_trials``, the duel's
    own limit instead of ``trials`` (30: −0.021; on paint a plan worth 1.5 against θ*'s
    0.35 clears two standard errors within 15 trials about one time in four, yet longer
    duels or ``plan_z=1`` did not help); ``plan_z_final``, the lead in standard errors a
    plan needs when the duel reaches its limit instead of ``plan_z`` (0: the higher mean
    return wins, so a plan that leads without a clear win is kept; early verdicts keep
    ``plan_z``); ``plan_anneal``, L2 weights times the returns'
    standard deviation that each of the plan's climbs passes through first
    (:func:`~scarce.planning.climb`: (0.03, 0.01, 0.003) finds the true 4x3 model's
    optimum from 10 of 10 near-uniform starts against 0 of 10, ``benchmarks/anneal_pilot.py``;
    in the loop −0.011, 4x3's runs spread wider: the fit's best hill is not the truth's).
    ``plan_bootstrap`` (with ``plan_fit_restarts``): each of the ``plan_models`` fits is the
    likeliest of ``plan_fit_restarts`` starts on its own bootstrap resample of the stored
    trials (as many, drawn with replacement) and the proxy's fit does not compete — a draw
    from the fits the trials allow rather than the likeliest one, so that successive plans
    try different hills (posterior sampling by the bootstrap) and, with ``plan_models`` > 1
    and ``plan_pick="most"``, the trial goes where the resamples' fits disagree (measured on
    the tuning seeds and problems above: −0.027 ± 0.016, 4x3 0.67 against 0.77; three
    resamples, ``"most"``: −0.038 ± 0.011, 4x3 0.62 — a resample's fit is a worse fit, and
    its plans are worse in truth; not the defaults). ``plan_lean``: the plan's fresh fits'
    random starts lean so far to one observation per state
    (:func:`~scarce.fitting.fit_models`; None: the model control's ``lean``);
    ``plan_history``: d > 0 starts them from the trials' histories clustered by their last
    d steps instead (None: the model control's ``history``). Given here, either one
    replaces both of the control's (a history start does not lean).
    ``plan_pessimism`` λ > 0 plans (and rates the plan and θ*) in each fit with every
    step's reward lowered by :math:`\lambda\,\Delta r / \sqrt{n(a, s) + 1}`, where
    :math:`n(a, s)` is the fit's expected count of action *a* in hidden state *s*
    (:attr:`~scarce.fitting.FittedModel.visits`) and :math:`\Delta r` the range of the
    stored rewards: a plan must not profit from the rows the trials say little about
    (MOPO's uncertainty penalty; the diagnosis of issue 15: the fit rates most plans
    0.3–5 above θ* that are no better in truth); λ < 0 raises them instead, a bonus for
    the trials that teach the fit most (optimism in the face of uncertainty, MBIE-EB).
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
    plan_at: tuple[int, ...] = ()
    plan_starts: int = 3
    plan_margin: float = 0.5
    plan_iter: int = 100
    plan_bound: float = 3.0
    plan_z: float = 2.0
    plan_early: int = 3
    plan_fit_restarts: int = 0
    plan_fit_iter: int = 50
    plan_models: int = 1
    plan_pick: str = "least"
    plan_from_star: bool = True
    plan_scale: float | None = None
    plan_fit_states: int | None = None
    plan_trials: int | None = None
    plan_z_final: float | None = None
    plan_anneal: tuple[float, ...] = ()
    plan_bootstrap: bool = False
    plan_lean: float | None = None
    plan_history: int | None = None
    plan_pessimism: float = 0.0
    _planned: bool = field(default=False, init=False, repr=False, compare=False)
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
        self.plan_at = check_trial_counts("plan_at", self.plan_at)
        check_non_negative_int("plan_starts", self.plan_starts)
        if not self.plan_margin >= 0.0:
            raise ValueError(f"plan_margin must be >= 0, got {self.plan_margin!r}")
        check_positive_int("plan_iter", self.plan_iter)
        check_positive("plan_bound", self.plan_bound)
        if not self.plan_z >= 0.0:
            raise ValueError(
                f"plan_z must be >= 0 (a number of standard errors), got {self.plan_z!r}"
            )
        if (
            isinstance(self.plan_early, bool)
            or not isinstance(self.plan_early, int)
            or self.plan_early < 2
        ):
            raise ValueError(
                f"plan_early must be an integer >= 2 (trials each before a duel's verdict: a "
                f"standard error needs two), got {self.plan_early!r}"
            )
        check_non_negative_int("plan_fit_restarts", self.plan_fit_restarts)
        check_positive_int("plan_fit_iter", self.plan_fit_iter)
        check_positive_int("plan_models", self.plan_models)
        if self.plan_pick not in PLAN_PICKS:
            raise ValueError(
                f"plan_pick must be 'least' (the plan every fit rates above θ*) or 'most' "
                f"(the plan some fit rates highest), got {self.plan_pick!r}"
            )
        if self.plan_scale is not None:
            check_positive("plan_scale", self.plan_scale)
        if self.plan_fit_states is not None:
            check_positive_int("plan_fit_states", self.plan_fit_states)
        if self.plan_trials is not None:
            check_positive_int("plan_trials", self.plan_trials)
        if self.plan_z_final is not None and not self.plan_z_final >= 0.0:
            raise ValueError(
                f"plan_z_final must be >= 0 (standard errors the plan must lead by when the "
                f"duel ends; 0: the higher mean return wins) or None (plan_z), got "
                f"{self.plan_z_final!r}"
            )
        self.plan_anneal = tuple(float(w) for w in self.plan_anneal)
        if any(not w > 0.0 for w in self.plan_anneal):
            raise ValueError(
                f"plan_anneal must hold L2 weights > 0 (times the returns' standard "
                f"deviation), got {self.plan_anneal!r}"
            )
        if not self.plan_from_star and self.plan_starts == 0:
            raise ValueError("plan_from_star=False climbs from fresh starts only: plan_starts >= 1")
        if not np.isfinite(self.plan_pessimism):
            raise ValueError(
                f"plan_pessimism must be a finite number (0: plan in the fit as it is; < 0: "
                f"a bonus where the trials say little), got {self.plan_pessimism!r}"
            )
        if self.plan_lean is not None:
            check_lean("plan_lean", self.plan_lean)
        if self.plan_history is not None:
            check_history("plan_history", self.plan_history, self.plan_lean or 0.0)
        if self.plan_bootstrap and not self.plan_fit_restarts:
            raise ValueError(
                "plan_bootstrap fits fresh models to resamples of the trials: "
                "plan_fit_restarts >= 1"
            )
        if (
            not self.plan_bootstrap
            and self.plan_models > 1
            and self.plan_models > self.plan_fit_restarts + 1
        ):
            raise ValueError(
                f"plan_models={self.plan_models} needs as many fits: the proxy's and "
                f"plan_fit_restarts={self.plan_fit_restarts} fresh ones"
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
        self._challenger, self._since, self._count, self._planned = None, 0, 0, False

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
        if self._challenger is None and n in self.plan_at:  # skipped while a challenger runs
            scale = self.scale if self.plan_scale is None else self.plan_scale
            starts = [scale * proxy.policy.random_params(rng) for _ in range(self.plan_starts)]
            sd = float(np.std(returns)) if n > 1 else 0.0
            anneal = tuple(w * sd for w in self.plan_anneal)  # in the returns' units
            models = self._plan_models(proxy)
            if len(models) == 1:
                plan = fitted_model_plan(
                    proxy,
                    theta_star,
                    starts,
                    self.plan_bound,
                    self.plan_iter,
                    models[0],
                    from_theta=self.plan_from_star,
                    anneal=anneal,
                )
                chosen = plan.theta if plan.value > plan.incumbent + self.plan_margin * sd else None
            else:
                chosen = self._agreed_plan(
                    proxy,
                    theta_star,
                    starts,
                    models,
                    self.plan_margin * sd,
                    anneal,
                )
            if chosen is not None:
                step = copy.deepcopy(self.inner)
                step.reset()
                self._challenger = (chosen, step)
                self._since, self._planned = n, True
                return self._climb_challenger(proxy, theta_star, i, rng)
        if self._challenger is not None and self._planned:
            return self._duel(proxy, theta_star, returns, i, rng)
        if self._challenger is None and self._stalled(returns):
            step = copy.deepcopy(self.inner)
            step.reset()
            self._challenger = (self.scale * proxy.policy.random_params(rng), step)
            self._since, self._count, self._planned = n, self._count + 1, False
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

    def _duel(
        self,
        proxy: Proxy,
        theta_star: FloatArray,
        returns: FloatArray,
        i: int,
        rng: np.random.Generator,
    ) -> tuple[FloatArray, Estimate]:
        """A planned challenger against θ*, turn about, judged by their own returns."""
        assert self._challenger is not None
        theta, step = self._challenger
        mine, theirs = returns[self._since :: 2], returns[self._since + 1 :: 2]
        if len(theirs) >= self.plan_early:
            diff = float(mine.mean() - theirs.mean())
            se = float(np.sqrt(mine.var(ddof=1) / len(mine) + theirs.var(ddof=1) / len(theirs)))
            limit = self.trials if self.plan_trials is None else self.plan_trials
            done = len(mine) + len(theirs) >= limit
            if done or abs(diff) > self.plan_z * se or se == 0.0:
                self._challenger = None
                z = self.plan_z if self.plan_z_final is None or not done else self.plan_z_final
                if diff > z * se:  # a clear win only: θ* keeps a tie
                    self.inner = step
                    return self.inner(proxy, theta, i, rng)
                return self.inner(proxy, theta_star, i, rng)
        return self._climb_challenger(proxy, theta_star, i, rng)

    def _plan_models(self, proxy: Proxy) -> list[TabularPOMDP | None]:
        """The models to plan in (:meth:`_fits`), each lowered by ``plan_pessimism``."""
        models = self._fits(proxy)
        if not self.plan_pessimism:
            return [None if fit is None else fit.model for fit in models]
        exp = proxy.experience
        live = np.arange(exp.rewards.shape[1])[None, :] < exp.lengths[:, None]
        spread = float(np.ptp(exp.rewards[live])) if live.any() else 0.0
        return [
            None if fit is None else pessimistic(fit, self.plan_pessimism * spread)
            for fit in models
        ]

    def _fits(self, proxy: Proxy) -> list[FittedModel | None]:
        """The fits to plan in: [None] (the proxy's own fit; the fit itself where
        ``plan_pessimism`` needs its visits) unless ``plan_fit_restarts``,
        then the ``plan_models`` likeliest of that fit and the fits from ``plan_fit_restarts``
        random starts of ``plan_fit_iter`` EM steps (their draws from the control's seed and
        the trial count, apart from the learner's); with ``plan_bootstrap`` the likeliest fit
        of each of ``plan_models`` bootstrap resamples of the trials (drawn alike)."""
        if not self.plan_fit_restarts and not self.plan_pessimism:
            return [None]
        control = proxy.control
        if not isinstance(control, ModelControl) or control.model is not None:
            return [None]
        control_model(proxy, "planning needs the proxy's model control (control='model')")
        own = proxy.fitted_model
        assert own is not None
        if not self.plan_fit_restarts:
            return [own]
        n = len(proxy)
        states = control.states if self.plan_fit_states is None else self.plan_fit_states
        rng = np.random.default_rng([control.seed, n, 7])

        lean, history = control.lean, control.history
        if self.plan_lean is not None or self.plan_history is not None:  # given: both replaced
            lean, history = self.plan_lean or 0.0, self.plan_history or 0

        def fits_to(experience: Experience) -> tuple[FittedModel, ...]:
            return fit_models(
                experience,
                proxy.policy.n_obs,
                proxy.policy.n_actions,
                n_states=states,
                iterations=self.plan_fit_iter,
                rng=rng,
                restarts=self.plan_fit_restarts,
                lean=lean,
                history=history,
            )

        if self.plan_bootstrap:  # one resample each, then its fits' random starts
            return [
                fits_to(proxy.experience.subset(rng.integers(0, n, size=n)))[0]
                for _ in range(self.plan_models)
            ]
        fresh = fits_to(proxy.experience)
        # the proxy's fit competes only as a fit of as many states (likelihoods of fits of
        # other sizes are not comparable: more states fit the same trials better)
        mine = (own,) if states == control.states else ()
        fits = sorted((*mine, *fresh), key=lambda fit: fit.log_likelihood, reverse=True)
        return list(fits[: self.plan_models])

    def _agreed_plan(
        self,
        proxy: Proxy,
        theta_star: FloatArray,
        starts: list[FloatArray],
        models: list[TabularPOMDP | None],
        margin: float,
        anneal: tuple[float, ...] = (),
    ) -> FloatArray | None:
        """The plan (one per model) whose least (``plan_pick="most"``: largest) gain over θ*
        in the models is the largest, if that gain exceeds ``margin``; else None."""
        plans = [
            fitted_model_plan(
                proxy,
                theta_star,
                starts,
                self.plan_bound,
                self.plan_iter,
                m,
                from_theta=self.plan_from_star,
                anneal=anneal,
            ).theta
            for m in models
        ]
        incumbent = np.array([fitted_value(proxy, m, theta_star) for m in models])
        gains = np.array([[fitted_value(proxy, m, p) for m in models] for p in plans]) - incumbent
        # (plans, models)
        gain = gains.min(axis=1) if self.plan_pick == "least" else gains.max(axis=1)
        best = int(np.argmax(gain))
        return plans[best] if gain[best] > margin else None

    def runs(self, n: int) -> FloatArray | None:
        """The challenger's parameters if it runs the trial after ``n`` stored ones, else None.

        A planned challenger takes turns with θ* (its trials first); a fresh start runs
        every trial until its verdict."""
        if self._challenger is None or (self._planned and (n - self._since) % 2 == 1):
            return None
        return self._challenger[0].copy()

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
        challenger = self.restart.runs(len(proxy))
        return (theta, exploit) if challenger is None else (challenger, False)
