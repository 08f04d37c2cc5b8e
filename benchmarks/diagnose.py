"""Why a problem resists (issue 15): a local optimum of the truth, exploration, information
or optimisation?

For each seed, learn for ``--trials`` trials with learn's defaults (or the
options given), then compare θ* with the planned optimum θ_opt
(``exact_optimum``, the race's ceiling), in this order:

* **learned** — θ* scores ≥ 0.9 (0 = the uniform policy, 1 = θ_opt);
* **local optimum of the truth** — L-BFGS-B on the *exact* value from θ*
  (``planning.climb``) ends below 0.9: θ* sits on a hill of the true value
  whose top is short of the bar, so no estimate, however good, lifts it by
  local steps; only a jump does (a restart, a planned challenger);
* **exploration** — no policy tried came within a tenth of the gap to θ*'s
  value above it: the data cannot show anything better;
* **information** — the estimate ranks θ_opt below θ*: the stored trials
  cannot tell that the optimum is better;
* **optimisation** — the estimate prefers θ_opt, yet θ* is worse in truth:
  the optimiser missed a better point of its own objective.

    python benchmarks/diagnose.py 4x3 [--trials 100] [--seeds 8] [--base-seed 0]
        [--algorithm proxy --estimator pdwis-floor --gate 1 --explore coordinate]
        [--model-plans 25,40,60] [--plans]

``--plans`` adds a table of the planned challengers (learn's defaults plan in
a model fitted to the trials, :class:`~scarce.learning.StallRestart`): the
exact values of θ* when each plan is made, of the plan, and of θ* twenty
trials later; a plan worth less than θ* in truth is the fit's error
(information), a better one that θ* does not follow lost its duel.

Seeds: ``SeedSequence(base_seed * 1000 + k, spawn_key=(11,))``, apart from the
race's and the tuning screen's streams.
"""

from __future__ import annotations

import argparse
from typing import Any, NamedTuple
from unittest import mock

import numpy as np

import scarce
from scarce.cli._app import plan_trials
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.learning import LearnConfig, Learner
from scarce.learning import stall as stall_module
from scarce.planning import climb

#: The race's bar on the score.
BAR = 0.9


class Diagnosis(NamedTuple):
    """One seed's figures: exact values ``value`` of θ*, ``climbed`` of the exact climb from
    θ*, ``best_tried`` of the best policy tried; the learner's estimates (and ESS) of θ*
    and of θ_opt."""

    value: float
    climbed: float
    best_tried: float
    estimate_star: float
    ess_star: float
    estimate_opt: float
    ess_opt: float


class PlanSeen(NamedTuple):
    """A planned challenger, after ``trials`` stored trials: the exact values of θ* then
    (``star``), of the plan (``plan``) and of θ* ``later`` trials later (``after``; nan past
    the run's end); ``fit_gain``: the plan's value minus θ*'s in the fit it was planned in;
    ``duel``: whether it became a challenger."""

    trials: int
    star: float
    plan: float
    fit_gain: float
    duel: bool
    after: float


def diagnose(
    problem: str,
    config: LearnConfig,
    trials: int,
    seed: int,
    theta_opt: np.ndarray,
    plans: list[PlanSeen] | None = None,
    later: int = 20,
) -> Diagnosis:
    """Learn ``trials`` trials on ``problem`` from ``seed``; the figures of :class:`Diagnosis`.

    ``plans``: a list to append each planned challenger to (:class:`PlanSeen`)."""
    env = scarce.make(problem)
    model = model_of(env)
    if model is None:
        raise SystemExit(f"{problem} has no model to diagnose against; choose a tabular problem")
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(11,)))
    learner = Learner(policy, config, seed=rng)  # the learn loop, by hand: same numbers
    h = trial_horizon(model)

    def value(theta: np.ndarray) -> float:
        return exact_value(model, policy.probabilities(theta), h)

    made: list[tuple[int, np.ndarray, Any]] = []  # (trials, θ*, plan) as planned
    real = stall_module.fitted_model_plan

    def recorded(proxy: Any, theta: np.ndarray, *args: Any, **kwargs: Any) -> Any:
        plan = real(proxy, theta, *args, **kwargs)
        made.append((len(proxy), np.array(theta), plan))
        return plan

    tried, stars, duels = [], [], []
    with mock.patch.object(stall_module, "fitted_model_plan", recorded):
        for _ in range(trials):
            s = learner.ask()
            before = len(made)
            learner.tell(s.id, scarce.sample(env, policy, s.theta, rng))
            tried.append(s.theta)
            stars.append(learner.theta_star.copy())
            if len(made) > before:
                duels.append(getattr(learner.opt, "challenger", None) is not None)
    if plans is not None:
        for (n, theta, plan), duel in zip(made, duels, strict=True):
            after = value(stars[n + later - 1]) if n + later <= trials else float("nan")
            gain = plan.value - plan.incumbent
            plans.append(PlanSeen(n, value(theta), value(plan.theta), gain, duel, after))

    distinct = {t.tobytes(): t for t in tried}
    star = learner.best()
    _, climbed = climb(model, policy, [star.theta], h, logit_bound=20.0, max_iter=500)
    est_opt = learner.data.evaluate(theta_opt, gradient=False)
    return Diagnosis(
        value=value(star.theta),
        climbed=float(climbed[0]),
        best_tried=max(value(t) for t in distinct.values()),
        estimate_star=star.estimate,
        ess_star=star.ess,
        estimate_opt=est_opt.value,
        ess_opt=est_opt.ess,
    )


def score(value: float, uniform: float, optimum: float) -> float:
    """The race's score: 0 = the uniform policy, 1 = the planned optimum."""
    return (value - uniform) / (optimum - uniform)


def reading(d: Diagnosis, uniform: float, optimum: float) -> str:
    """What holds θ* back (see the module docstring), from ``d`` and the problem's scale."""
    climbed = score(d.climbed, uniform, optimum)
    if score(d.value, uniform, optimum) >= BAR:
        return "learned"
    if climbed < BAR:
        return f"local optimum of the truth: the exact climb from θ* ends at {climbed:.2f}"
    if d.best_tried < d.value + 0.1 * (optimum - d.value):
        return "exploration: nothing better was tried"
    if d.estimate_opt < d.estimate_star:
        return "information: the data rank θ_opt below θ*"
    return "optimisation: the estimate prefers θ_opt"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--base-seed", type=int, default=0)
    parser.add_argument("--algorithm", default=None, help="learn's default if not given")
    parser.add_argument("--estimator", default=None, help="the algorithm's own if not given")
    parser.add_argument("--gate", type=float, default=None, help="algorithm proxy only")
    parser.add_argument("--explore", default=None)
    parser.add_argument(
        "--model-plans",
        type=plan_trials,
        default=None,
        help="e.g. 25,40,60 (none: no plans); learn's if not given",
    )
    parser.add_argument("--restarts", type=int, default=10, help="starts of the planned optimum")
    parser.add_argument("--plans", action="store_true", help="a table of the planned challengers")
    args = parser.parse_args(argv)
    env = scarce.make(args.problem)
    model = model_of(env)
    if model is None:
        parser.error(f"{args.problem} has no model to diagnose against; choose a tabular problem")
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    h = trial_horizon(model)
    opt = scarce.exact_optimum(model, policy, horizon=h, restarts=args.restarts, seed=0)
    uniform = exact_value(model, policy.probabilities(policy.uniform_params()), h)
    given: dict[str, Any] = {"algorithm": args.algorithm, "estimator": args.estimator}
    given["gate"] = args.gate
    given["explore"] = args.explore
    given["model_plans"] = args.model_plans
    options: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    config = LearnConfig(**options)
    print(
        f"{args.problem}: uniform {uniform:.4g}, FSC-2 optimum {opt.value:.4g}; "
        f"{args.trials} trials, {config.algorithm}, {config.estimator}"
        + "".join(f", {k} {v}" for k, v in options.items() if k not in ("algorithm", "estimator"))
    )
    print(
        "| seed | score | V(θ*) | V climbed from θ* | best V tried | V̂(θ*) (ESS) "
        "| V̂(θ_opt) (ESS) | reading |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---|")
    seen: list[tuple[int, PlanSeen]] = []
    for k in range(args.seeds):
        seed = args.base_seed * 1000 + k
        plans: list[PlanSeen] | None = [] if args.plans else None
        d = diagnose(args.problem, config, args.trials, seed, opt.theta, plans)
        seen += [(seed, p) for p in plans or []]
        print(
            f"| {seed} | {score(d.value, uniform, opt.value):.2f} | {d.value:.4g} | "
            f"{d.climbed:.4g} | {d.best_tried:.4g} | {d.estimate_star:.4g} ({d.ess_star:.1f}) "
            f"| {d.estimate_opt:.4g} ({d.ess_opt:.1f}) | {reading(d, uniform, opt.value)} |",
            flush=True,
        )
    if args.plans:
        print("\nplanned challengers (scores in truth)\n")
        print("| seed | after trials | θ* | plan | plan − θ* in the fit | duel | θ* 20 trials on |")
        print("|---:|---:|---:|---:|---:|---|---:|")
        for seed, p in seen:
            print(
                f"| {seed} | {p.trials} | {score(p.star, uniform, opt.value):.2f} | "
                f"{score(p.plan, uniform, opt.value):.2f} | {p.fit_gain:.3g} | "
                f"{'yes' if p.duel else 'no'} | {score(p.after, uniform, opt.value):.2f} |"
            )


if __name__ == "__main__":
    main()
