r"""One validated configuration of the learn loop, shared by ``learn``, ``iter_learn``,
the CLI and the sweeps.

:class:`LearnConfig` holds every named option of :func:`scarce.learn` and
checks them when it is built; :meth:`LearnConfig.routines` turns it into the
loop's three routines (fresh instances for each run).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal, NamedTuple, TypedDict

import numpy as np

from scarce._types import FloatArray
from scarce._validate import (
    check_non_negative_int,
    check_positive,
    check_positive_int,
    check_probability,
    check_trial_counts,
)
from scarce.estimators import ESTIMATORS, EstimatorName, spec
from scarce.fitting import ModelControl, check_history, check_lean
from scarce.learning.add_data import AddData, KeepRelevant, keep_all, keep_last
from scarce.learning.evidence import ChallengeExplore, EvidenceGate, NoiseSwitch
from scarce.learning.optimize import (
    AdamStep,
    FullOptimizer,
    GradientStep,
    GridSearch,
    Optimize,
    is_one_dimensional,
)
from scarce.learning.pick_sample import (
    DEFAULT_EXPLORE,
    MixtureExplore,
    PickSample,
    UniformExplore,
    explorer,
)
from scarce.learning.stall import JUDGES as STALL_JUDGES
from scarce.learning.stall import StallExplore, StallRestart
from scarce.policies.fsc import FiniteStateController
from scarce.proxy import check_window

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_DEFAULTS",
    "DEFAULT_ALGORITHM",
    "LEARN_ESTIMATORS",
    "AlgorithmDefaults",
    "LearnConfig",
    "LearnOptions",
    "Routines",
    "resolve_config",
]

#: ``algorithm=`` names: the paper's proxy learner, Adam steps on the same proxy, and two
#: REINFORCE baselines.
ALGORITHMS: tuple[str, ...] = ("proxy", "proxy-gradient", "reinforce", "reinforce-explore")


#: ``control=`` names of :func:`scarce.learn`: pdwis-dr's control variate.
CONTROLS: tuple[str, ...] = ("table", "model")

#: ``estimator=`` names of :func:`scarce.learn`: the estimators, and ``auto``.
LEARN_ESTIMATORS: tuple[str, ...] = (*ESTIMATORS, "auto")


class AlgorithmDefaults(NamedTuple):
    """What ``estimator``, ``lr``, ``gate``, ``window``, ``control``, ``init_scale``,
    ``beta2``, ``model_test``, ``model_fallback``, ``stall_restarts``, ``stall_judge``,
    ``model_plans``, ``model_plan_restarts``, ``model_plan_iter`` and ``model_plan_history``
    left at None mean for one algorithm (``model_test`` and ``model_plans`` only with the
    fitted model's control, ``model_fallback`` only with ``model_test``,
    ``model_plan_restarts`` only with ``model_plans``: 0 or none otherwise;
    ``model_plan_iter`` and ``model_plan_history`` act only with ``model_plan_restarts``)."""

    estimator: EstimatorName
    lr: float
    gate: float
    window: int = 0
    control: str = "table"
    init_scale: float = 1.0
    beta2: float = 0.999
    model_test: float = 0.0
    model_fallback: float = 0.0
    stall_restarts: int = 0
    stall_judge: str = "estimate"
    model_plans: tuple[int, ...] = ()
    model_plan_restarts: int = 0
    model_plan_iter: int = 50
    model_plan_history: int = 0


#: ``learn``'s algorithm when none is named: chosen on the race's tuning seeds (issue 15).
DEFAULT_ALGORITHM = "proxy-gradient"

#: Each algorithm's own ``estimator``, ``lr`` and ``gate``. ``proxy-gradient``'s were
#: chosen on the race's tuning seeds (``benchmarks/tuning.py``: the best mean score over
#: eight problems after 100 trials) and reported on the disjoint report seeds (README);
#: ``pdwis-dr`` is not ``proxy``'s: optimised fully, its control variate is exploited.
ALGORITHM_DEFAULTS: dict[str, AlgorithmDefaults] = {
    "proxy-gradient": AlgorithmDefaults(
        "pdwis-dr",
        0.15,
        0.0,
        control="model",
        init_scale=0.3,
        beta2=0.9,
        model_test=3.0,
        model_fallback=1.5,
        stall_restarts=2,
        stall_judge="returns",
        model_plans=(25, 40, 60, 70, 80),
        model_plan_restarts=10,
        model_plan_history=2,
    ),
    "proxy": AlgorithmDefaults("pdwis-floor", 0.1, 1.0),
    "reinforce": AlgorithmDefaults("is", 0.1, 0.0),
    "reinforce-explore": AlgorithmDefaults("is", 0.1, 0.0),
}


class Routines(NamedTuple):
    """The loop's routines for one run, and the estimator the proxy uses."""

    pick_sample: PickSample
    add_data: AddData
    optimize: Optimize
    estimator: EstimatorName
    window: int | None = None  # the proxy's (None: every decision)
    control: str | ModelControl = "table"  # pdwis-dr's control variate


@dataclass(frozen=True)
class LearnConfig:
    r"""Every named option of the learn loop, validated on construction.

    ``algorithm``: ``proxy-gradient`` (the default: every trial from θ*, then
    one Adam step of size ``lr`` up the proxy's estimate,
    :class:`~scarce.learning.AdamStep`), ``proxy`` (the paper's: optimise the
    estimate fully after each trial), ``reinforce`` or ``reinforce-explore``
    (these two use ``is`` on the last trial only). ``estimator``, ``lr`` and
    ``gate`` left at None take the algorithm's own
    (:data:`scarce.learning.config.ALGORITHM_DEFAULTS`, chosen on the race's
    tuning seeds, issue 15): ``proxy-gradient`` —
    ``pdwis-dr`` (per-decision WIS with a doubly-robust control variate, see
    :mod:`scarce.estimators`), ``lr=0.15``; ``proxy`` — ``pdwis-floor``
    (per-decision WIS whose per-step normaliser never falls below N) and the
    evidence gate ``gate=1``; REINFORCE — ``lr=0.1``. Other estimators:
    ``wis`` (the paper's), ``is``, ``pdis``, ``pdwis`` or ``auto`` (WIS until
    the environment shows itself stochastic, then PDWIS:
    :class:`~scarce.learning.NoiseSwitch`).

    ``p_star``: probability of trying θ* (None: the strategy's default — 1 for
    ``proxy-gradient``, see :func:`scarce.learning.explorer` for ``proxy``);
    ``restarts``, ``max_iter``, ``tol``: random restarts, L-BFGS iterations and
    relative tolerance of each optimisation; ``lr``: the step size of
    REINFORCE and of ``proxy-gradient``; ``baseline``: REINFORCE's
    running-mean baseline; ``explore``, ``explore_scale``:
    ``pick_sample`` by name and the logit noise of local trials (``proxy``);
    ``explore_bonus``: κ of coordinate search (None, the default: neighbours
    in random order; a number: the one with the highest estimate + κ·s/√ESS
    first, see :class:`~scarce.learning.CoordinateExplore`); ``lcb``: λ of
    the lower-confidence-bound optimiser (maximise the estimate − λ·se;
    ``proxy`` only); ``horizon``: steps per trial (None: the model's);
    ``exact_every``: record θ*'s exact value after every ``exact_every``-th
    trial (and the last); ``gate``: z of the :class:`~scarce.learning.EvidenceGate`
    (``proxy`` only; 0: off, the paper's — every improvement of the estimate
    is adopted); ``p_challenge``: probability of trying the gate's challenger
    (:class:`~scarce.learning.ChallengeExplore`); ``max_trials``: keep at most
    this many trials (:class:`~scarce.learning.KeepRelevant`; None: all, the
    paper's); ``window``: the proxy's per-decision ratios cover each step's
    last ``window`` decisions (:class:`scarce.Proxy`; 0: all of them, the
    consistent estimator; None: the algorithm's own; ``proxy`` and
    ``proxy-gradient`` with a per-decision estimator only); ``control``:
    where ``pdwis-dr``'s control variate comes from — ``"table"`` (the
    stored returns-to-go per observation and action) or ``"model"`` (a POMDP
    of ``model_states`` hidden states, 12, fitted to the trials by EM,
    :class:`scarce.ModelControl`, ``model_restarts`` random starts each time
    it fits afresh, leaning by ``model_lean`` to one observation per state, or
    with ``model_history`` d > 0 from the trials' histories clustered by their
    last d steps — the plans' fits too, :func:`scarce.fitting.fit_models`); None: the
    algorithm's own — ``model`` for
    ``proxy-gradient`` with ``pdwis-dr``, else ``table``; ``model_gradient``:
    α, the share of the fitted model's exact gradient in each Adam step
    (``proxy-gradient`` with ``control="model"`` only; 0: the estimate's
    gradient alone, the default; see :class:`~scarce.learning.AdamStep`);
    ``snr``: c, each logit's Adam step scaled by its gradient's share of
    signal, g² / (g² + c·var) from :meth:`scarce.Proxy.gradient_noise`
    (``proxy-gradient`` with ``pdwis-dr`` only; 0: off, the default);
    ``init_scale``: s, the first θ* is s times a policy drawn uniformly from
    the policy space (``policy.random_params``; s < 1 moves it toward the
    uniform controller, whose memory states are interchangeable: s must be
    > 0); None: the algorithm's own — 0.3 for ``proxy-gradient`` (chosen on
    the tuning seeds, issue 15), else 1, the draw itself; ``beta2``: β₂ of
    ``proxy-gradient``'s Adam steps, the decay of its second moment (in [0, 1);
    None: the algorithm's own — 0.9 for ``proxy-gradient``, chosen on the tuning seeds
    with ``model_test`` — else 0.999, Kingma and Ba's); ``model_test``: z, the
    fitted model's exact gradient proposes each Adam step and is taken where the trials
    confirm the estimate rises along it by z standard errors, else the estimate's own
    step (:class:`~scarce.learning.AdamStep`; ``proxy-gradient`` with ``control="model"``
    only, not with ``model_gradient`` or ``snr``; 0: off; None: the algorithm's own — 3
    for ``proxy-gradient`` with the model control, chosen on the tuning seeds, else 0);
    ``model_fallback``: c, with ``model_test`` the model's step is taken also where the
    test fails for want of power — the estimate's gradient short next to its noise
    (‖ĝ‖² ≤ c·tr Σ̂) and its slope along the model's step not negative (0: off; None:
    the algorithm's own — 1.5 for ``proxy-gradient`` with ``model_test``, chosen on
    the tuning seeds, else 0);
    ``noise_draws``: the random sign vectors behind the gradient's noise estimate that
    ``model_test`` and ``snr`` read (:meth:`scarce.Proxy.gradient_noise`; more: a
    sharper test at more CPU); ``stall_restarts``: at most this many challengers a run
    where θ*'s trials have stalled — the last five returns alike and short of the best
    before them — each a fresh start whose trials run while θ* steps on, θ* only if its
    estimate beats the bar of ``stall_judge`` (:class:`~scarce.learning.StallRestart`,
    :class:`~scarce.learning.StallExplore`; ``proxy-gradient`` only; 0: off; None: the
    algorithm's own — 2 for ``proxy-gradient``, chosen on the tuning seeds, else 0);
    ``stall_judge``: what a challenger's estimate is held against — ``"returns"``, the
    mean of the stalled returns, θ*'s own trials, or ``"estimate"``, θ*'s estimate, which
    the climb has selected upward (None: the algorithm's own — ``"returns"`` for
    ``proxy-gradient``, chosen on the tuning seeds, else ``"estimate"``; it acts only with
    ``stall_restarts``); ``model_plans``: after how many trials a challenger is planned
    in the fitted model — the best controller the fit knows, from θ* and three fresh
    starts, tried where the fit rates it above θ* by half the returns' spread, turn about
    with θ* and adopted only when its own returns beat θ*'s by two standard errors
    (:class:`~scarce.learning.StallRestart`'s ``plan_at``; ``proxy-gradient`` with
    ``control="model"`` only; ``()``: none; None: the algorithm's own — after 25, 40, 60,
    70 and 80 trials for ``proxy-gradient`` with the model control, chosen on the tuning
    seeds, else none);
    ``model_plan_restarts``: the plans are made in the likelier of the proxy's fit and a
    fresh one from this many random starts of ``model_plan_iter`` EM steps
    (``StallRestart``'s ``plan_fit_restarts``; 0: in the proxy's own fit; it acts only with
    ``model_plans``; None: the algorithm's own where plans are made — 10 for
    ``proxy-gradient``, chosen on the tuning seeds, else 0); ``model_plan_iter``: EM steps
    from each of those starts (``StallRestart``'s ``plan_fit_iter``; None: the algorithm's
    own, 50); ``model_plan_history``: d > 0 starts those fits from the trials' histories
    clustered by their last d steps instead of the model control's starts
    (``StallRestart``'s ``plan_history``, :func:`scarce.fitting.fit_models`; 0: the
    control's random, leaning or history starts; None: the algorithm's own — 2 for
    ``proxy-gradient``, chosen on the tuning seeds, else 0);
    ``trial_seed``: where the trials' noise comes from — None (the
    default), the run's generator, interleaved with the learner's own draws; an int ≥ 0,
    trial *i*'s own generator :func:`~scarce.learning.trial_rng` (``trial_seed``, *i*),
    apart from every draw of the learner, so that runs of two configurations with the same
    ``trial_seed`` meet the same noise at every trial (common random numbers: their
    difference is the configurations', not the streams'; the race's ``--paired`` rows).
    """

    p_star: float | None = None
    estimator: EstimatorName | Literal["auto"] | None = None
    algorithm: str = DEFAULT_ALGORITHM
    restarts: int = 2
    max_iter: int = 60
    tol: float = 1e-8
    lr: float | None = None
    baseline: bool = True
    explore: str = DEFAULT_EXPLORE
    explore_scale: float = 1.0
    explore_bonus: float | None = None
    lcb: float = 0.0
    horizon: int | None = None
    exact_every: int = 1
    gate: float | None = None
    p_challenge: float = 0.5
    max_trials: int | None = None
    window: int | None = None
    control: str | None = None
    model_states: int = 12
    model_restarts: int = 3
    model_lean: float = 0.0
    model_history: int = 0
    model_gradient: float = 0.0
    snr: float = 0.0
    init_scale: float | None = None
    beta2: float | None = None
    model_test: float | None = None
    model_fallback: float | None = None
    noise_draws: int = 8
    stall_restarts: int | None = None
    stall_judge: str | None = None
    model_plans: tuple[int, ...] | None = None
    model_plan_restarts: int | None = None
    model_plan_iter: int | None = None
    model_plan_history: int | None = None
    trial_seed: int | None = None

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        own = ALGORITHM_DEFAULTS[self.algorithm]
        if self.algorithm != "proxy":
            for name, value, default in (("gate", self.gate, 0.0), ("lcb", self.lcb, 0.0)):
                if value is not None and value > default:  # a negative one is refused below
                    raise ValueError(
                        f"{name}={value!r} applies to algorithm='proxy' only (the full "
                        f"optimiser); {self.algorithm} takes no {name}: leave it unset or "
                        "pass algorithm='proxy'"
                    )
        # None: the algorithm's own (frozen, so set through object.__setattr__)
        control_given, beta2_given = self.control is not None, self.beta2 is not None
        test_given = self.model_test is not None
        for name in ("estimator", "lr", "gate", "window", "control", "init_scale", "beta2"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, getattr(own, name))
        if not control_given and self.estimator != "pdwis-dr":
            object.__setattr__(self, "control", "table")  # the model needs pdwis-dr
        if not test_given:  # the model's test needs the model, and takes no blend of it
            quiet = self.control != "model" or self.model_gradient or self.snr
            object.__setattr__(self, "model_test", 0.0 if quiet else own.model_test)
        if self.model_fallback is None:  # the fallback needs the test
            fallback = own.model_fallback if self.model_test else 0.0
            object.__setattr__(self, "model_fallback", fallback)
        if self.stall_restarts is None:
            object.__setattr__(self, "stall_restarts", own.stall_restarts)
        check_non_negative_int("stall_restarts", self.stall_restarts)
        if self.stall_judge is None:
            object.__setattr__(self, "stall_judge", own.stall_judge)
        if self.stall_judge not in STALL_JUDGES:
            raise ValueError(
                f"unknown stall_judge {self.stall_judge!r}; choose one of {', '.join(STALL_JUDGES)}"
            )
        self._resolve_plans(own.model_plans, own.model_plan_restarts)
        if self.model_plan_iter is None:
            object.__setattr__(self, "model_plan_iter", own.model_plan_iter)
        check_positive_int("model_plan_iter", self.model_plan_iter)
        history = self.model_plan_history
        if history is None:
            history = own.model_plan_history
            object.__setattr__(self, "model_plan_history", history)
        check_history("model_plan_history", history)
        if self.stall_restarts and self.algorithm != "proxy-gradient":
            raise ValueError(
                f"stall_restarts={self.stall_restarts!r} restarts proxy-gradient's Adam climb; "
                f"{self.algorithm} takes no Adam steps: pass stall_restarts=0 or "
                "algorithm='proxy-gradient'"
            )
        if self.p_star is not None:
            check_probability("p_star", self.p_star)
        if self.estimator not in LEARN_ESTIMATORS:
            raise ValueError(
                f"unknown estimator {self.estimator!r}; choose one of {', '.join(LEARN_ESTIMATORS)}"
            )
        check_positive_int("exact_every", self.exact_every)
        seed = self.trial_seed
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(
                f"trial_seed must be None or an integer >= 0 (the seed of each trial's own "
                f"noise), got {seed!r}"
            )
        check_positive_int("noise_draws", self.noise_draws)
        if self.horizon is not None:
            check_positive_int("horizon", self.horizon)
        check_positive("lr", self.step_size)
        check_probability("p_challenge", self.p_challenge)
        if self.max_trials is not None:
            check_positive_int("max_trials", self.max_trials)
        if self.explore_bonus is not None and not self.explore_bonus >= 0:
            raise ValueError(
                f"explore_bonus must be >= 0 or None (random order), got {self.explore_bonus!r}"
            )
        self._check_window()
        self._check_control()
        # (AdamStep checks beta2's range when the routines are built below)
        if beta2_given and self.algorithm != "proxy-gradient" and self.beta2 != own.beta2:
            raise ValueError(
                f"beta2={self.beta2!r} is the decay of proxy-gradient's Adam steps; "
                f"{self.algorithm} takes no Adam steps: leave it unset"
            )
        if not self.evidence_z >= 0:
            raise ValueError(f"gate must be >= 0 (a number of standard errors), got {self.gate!r}")
        # the proxy's routines check the rest (restarts, max_iter, tol, lcb, explore, scale);
        # the other algorithms do not build them, so they are checked here: a typo fails anyway
        if self.algorithm != "proxy":
            FullOptimizer(self.restarts, self.max_iter, tol=self.tol, lcb=self.lcb)
            explorer(
                self.explore, p_star=self.p_star, scale=self.explore_scale, bonus=self.explore_bonus
            )
        self.routines(None)

    def _resolve_plans(self, own: tuple[int, ...], own_fits: int) -> None:
        """``model_plans`` as a tuple of trial counts (None: the algorithm's own with the
        fitted model's control, else none), refused where there is no model to plan in;
        ``model_plan_restarts`` (None: the algorithm's own where plans are made, else 0;
        inert without plans), refused where there is no model to fit."""
        plans = self.model_plans
        if plans is None:
            plans = own if self.control == "model" else ()
        plans = check_trial_counts("model_plans", plans)
        object.__setattr__(self, "model_plans", plans)
        if plans and (self.algorithm != "proxy-gradient" or self.control != "model"):
            raise ValueError(
                f"model_plans={plans!r} plans in the fitted model of proxy-gradient's control "
                f"variate: pass algorithm='proxy-gradient' with control='model' (and "
                f"estimator='pdwis-dr'), or model_plans=()"
            )
        fits = self.model_plan_restarts
        if fits is None:
            fits = own_fits if plans else 0
        check_non_negative_int("model_plan_restarts", fits)
        object.__setattr__(self, "model_plan_restarts", fits)
        if fits and (self.algorithm != "proxy-gradient" or self.control != "model"):
            raise ValueError(
                f"model_plan_restarts={fits!r} fits the model that proxy-gradient's plans are "
                "made in: it needs algorithm='proxy-gradient' with control='model' (estimator "
                "pdwis-dr); pass model_plan_restarts=0 otherwise"
            )

    def _check_window(self) -> None:
        w = self.window
        if isinstance(w, bool) or not isinstance(w, int) or w < 0:
            raise ValueError(
                f"window must be a number of decisions >= 0 (0: all of them), got {w!r}"
            )
        if w and self.algorithm not in ("proxy", "proxy-gradient"):
            raise ValueError(
                f"window={w} applies to the proxy's estimators; {self.algorithm} estimates "
                "from the last trial with is: leave it unset"
            )
        if w and self.estimator == "auto":  # it may switch to wis, which takes no window
            raise ValueError(
                "window needs a per-decision estimator (pdis, pdwis, pdwis-floor or "
                "pdwis-dr), not 'auto'; pass window=0 or another estimator"
            )
        if w:  # the proxy's own check
            check_window(w, spec(str(self.estimator)).per_decision, str(self.estimator))

    def _check_control(self) -> None:
        if self.control not in CONTROLS:
            raise ValueError(
                f"unknown control {self.control!r}; choose one of {', '.join(CONTROLS)}"
            )
        check_positive_int("model_states", self.model_states)
        check_non_negative_int("model_restarts", self.model_restarts)
        check_lean("model_lean", self.model_lean)
        check_history("model_history", self.model_history, self.model_lean)
        check_probability("model_gradient", self.model_gradient)
        # the fitted model's gradient in the Adam steps: proxy-gradient with the model only
        # (AdamStep checks the rest — model_test's range, and that it takes no blend)
        for name, use in (
            ("model_gradient", "blends the fitted model's gradient into"),
            ("model_test", "tests the fitted model's gradient in"),
            ("model_fallback", "takes the fitted model's untested gradient in"),
        ):
            value = getattr(self, name)
            if value and (self.algorithm != "proxy-gradient" or self.control != "model"):
                raise ValueError(
                    f"{name}={value!r} {use} proxy-gradient's Adam steps: it needs "
                    "algorithm='proxy-gradient' with control='model' (estimator pdwis-dr); "
                    f"pass {name}=0 otherwise"
                )
        if not self.snr >= 0.0:
            raise ValueError(f"snr must be >= 0, got {self.snr!r}")
        if not 0.0 < self.scale_of_start < float("inf"):
            raise ValueError(
                f"init_scale must be a positive number, got {self.init_scale!r} (the uniform "
                "controller, 0, is a saddle: its memory states cannot be told apart)"
            )
        if self.snr and (self.algorithm != "proxy-gradient" or self.estimator != "pdwis-dr"):
            raise ValueError(
                f"snr={self.snr!r} weighs proxy-gradient's Adam steps by the pdwis-dr "
                "gradient's noise: it needs algorithm='proxy-gradient' with "
                "estimator='pdwis-dr'; pass snr=0 otherwise"
            )
        if self.control == "model" and (
            self.estimator != "pdwis-dr" or self.algorithm not in ("proxy", "proxy-gradient")
        ):
            raise ValueError(
                "control='model' is pdwis-dr's control variate: pass estimator='pdwis-dr' "
                "(algorithm proxy or proxy-gradient), or control='table'"
            )

    @property
    def effective_estimator(self) -> EstimatorName:
        """The estimator the proxy uses (REINFORCE's variants use ``is``)."""
        return self.routines(None).estimator

    @property
    def scale_of_start(self) -> float:
        """``init_scale`` as resolved (never None after construction)."""
        assert self.init_scale is not None
        return self.init_scale

    def first_theta(self, policy: FiniteStateController, rng: np.random.Generator) -> FloatArray:
        """A first θ*: ``init_scale`` times ``policy.random_params(rng)``, shape ``(P,)``."""
        return self.scale_of_start * policy.random_params(rng)

    @property
    def adam_beta2(self) -> float:
        """``beta2`` as resolved (never None after construction)."""
        assert self.beta2 is not None
        return self.beta2

    @property
    def test_z(self) -> float:
        """``model_test`` as resolved (never None after construction)."""
        assert self.model_test is not None
        return self.model_test

    @property
    def fallback_c(self) -> float:
        """``model_fallback`` as resolved (never None after construction)."""
        assert self.model_fallback is not None
        return self.model_fallback

    @property
    def step_size(self) -> float:
        """``lr`` as resolved (never None after construction)."""
        assert self.lr is not None
        return self.lr

    @property
    def evidence_z(self) -> float:
        """``gate`` as resolved (never None after construction)."""
        assert self.gate is not None
        return self.gate

    def routines(self, policy: FiniteStateController | None) -> Routines:
        """Fresh (pick_sample, add_data, optimize, estimator) for one run on ``policy``.

        One-dimensional policy spaces (the bandits) are optimised by
        :class:`~scarce.learning.GridSearch`.
        """
        if self.algorithm in ("proxy", "proxy-gradient"):
            add: AddData = keep_all if self.max_trials is None else KeepRelevant(self.max_trials)
            assert self.estimator is not None  # resolved in __post_init__
            estimator: EstimatorName = "pdwis" if self.estimator == "auto" else self.estimator
            pick: PickSample
            optimizer: Optimize
            if self.algorithm == "proxy-gradient":  # every trial θ*'s, one Adam step after it
                pick = UniformExplore(1.0 if self.p_star is None else self.p_star)
                optimizer = AdamStep(
                    self.step_size,
                    model_gradient=self.model_gradient,
                    snr=self.snr,
                    beta2=self.adam_beta2,
                    model_test=self.test_z,
                    model_fallback=self.fallback_c,
                    noise_draws=self.noise_draws,
                )
                if self.stall_restarts or self.model_plans:  # a challenger's trials, beside θ*
                    restart = StallRestart(
                        optimizer,
                        scale=self.scale_of_start,
                        limit=int(self.stall_restarts or 0),
                        judge=str(self.stall_judge),
                        plan_at=tuple(self.model_plans or ()),
                        plan_fit_restarts=int(self.model_plan_restarts or 0),
                        plan_fit_iter=int(self.model_plan_iter or 50),
                        plan_history=self.model_plan_history or None,
                    )
                    optimizer, pick = restart, StallExplore(pick, restart)
            else:
                optimizer = FullOptimizer(self.restarts, self.max_iter, tol=self.tol, lcb=self.lcb)
                if policy is not None and is_one_dimensional(policy):
                    optimizer = GridSearch()
                pick = explorer(
                    self.explore,
                    p_star=self.p_star,
                    scale=self.explore_scale,
                    bonus=self.explore_bonus,
                )
                if self.evidence_z > 0:
                    gate = EvidenceGate(optimizer, self.evidence_z)
                    pick = ChallengeExplore(pick, gate, self.p_challenge)
                    optimizer = gate
            if self.estimator == "auto":
                optimizer = NoiseSwitch(optimizer)
            control: str | ModelControl = "table"
            if self.control == "model":
                control = ModelControl(
                    states=self.model_states,
                    restarts=self.model_restarts,
                    lean=self.model_lean,
                    history=self.model_history,
                )
            return Routines(pick, add, optimizer, estimator, self.window or None, control)
        step = GradientStep(self.step_size, self.baseline)
        if self.algorithm == "reinforce":
            return Routines(UniformExplore(1.0), keep_last, step, "is")
        mix = MixtureExplore(0.5 if self.p_star is None else self.p_star)
        return Routines(mix, keep_last, step, "is")


def resolve_config(config: LearnConfig | None, options: LearnOptions) -> LearnConfig:
    """``config``, or a :class:`LearnConfig` of the keyword ``options`` (not both)."""
    if config is not None and options:
        raise ValueError(
            f"pass either config or keyword options, not both (got {', '.join(sorted(options))})"
        )
    return config if config is not None else LearnConfig(**options)


class LearnOptions(TypedDict, total=False):
    """The keyword arguments of :func:`scarce.learn` that make a :class:`LearnConfig`."""

    p_star: float | None
    estimator: EstimatorName | Literal["auto"] | None
    algorithm: str
    restarts: int
    max_iter: int
    tol: float
    lr: float | None
    baseline: bool
    explore: str
    explore_scale: float
    explore_bonus: float | None
    lcb: float
    horizon: int | None
    exact_every: int
    gate: float | None
    p_challenge: float
    max_trials: int | None
    window: int | None
    control: str | None
    model_states: int
    model_restarts: int
    model_lean: float
    model_history: int
    model_gradient: float
    snr: float
    init_scale: float | None
    beta2: float | None
    model_test: float | None
    model_fallback: float | None
    noise_draws: int
    stall_restarts: int | None
    stall_judge: str | None
    model_plans: tuple[int, ...] | None
    model_plan_restarts: int | None
    model_plan_iter: int | None
    model_plan_history: int | None
    trial_seed: int | None


#: The names :class:`LearnOptions` must list (a test keeps the two in step).
CONFIG_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(LearnConfig))
