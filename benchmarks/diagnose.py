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

Seeds: ``SeedSequence(base_seed * 1000 + k, spawn_key=(11,))``, apart from the
race's and the tuning screen's streams.
"""

from __future__ import annotations

import argparse
from typing import Any, NamedTuple

import numpy as np

import scarce
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.learning import LearnConfig, Learner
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


def diagnose(
    problem: str, config: LearnConfig, trials: int, seed: int, theta_opt: np.ndarray
) -> Diagnosis:
    """Learn ``trials`` trials on ``problem`` from ``seed``; the figures of :class:`Diagnosis`."""
    env = scarce.make(problem)
    model = model_of(env)
    if model is None:
        raise SystemExit(f"{problem} has no model to diagnose against; choose a tabular problem")
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(11,)))
    learner = Learner(policy, config, seed=rng)  # the learn loop, by hand: same numbers
    tried = []
    for _ in range(trials):
        s = learner.ask()
        learner.tell(s.id, scarce.sample(env, policy, s.theta, rng))
        tried.append(s.theta)
    h = trial_horizon(model)

    def value(theta: np.ndarray) -> float:
        return exact_value(model, policy.probabilities(theta), h)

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


def reading(d: Diagnosis, uniform: float, optimum: float) -> str:
    """What holds θ* back (see the module docstring), from ``d`` and the problem's scale."""

    def score(v: float) -> float:
        return (v - uniform) / (optimum - uniform)

    if score(d.value) >= BAR:
        return "learned"
    if score(d.climbed) < BAR:
        return f"local optimum of the truth: the exact climb from θ* ends at {score(d.climbed):.2f}"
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
    parser.add_argument("--restarts", type=int, default=10, help="starts of the planned optimum")
    args = parser.parse_args(argv)
    env = scarce.make(args.problem)
    model = model_of(env)
    if model is None:
        parser.error(f"{args.problem} has no model to diagnose against; choose a tabular problem")
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    h = trial_horizon(model)
    opt = scarce.exact_optimum(model, policy, horizon=h, restarts=args.restarts, seed=0)
    uniform = exact_value(model, policy.probabilities(policy.uniform_params()), h)
    given = {"algorithm": args.algorithm, "estimator": args.estimator, "gate": args.gate}
    given["explore"] = args.explore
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
    for k in range(args.seeds):
        seed = args.base_seed * 1000 + k
        d = diagnose(args.problem, config, args.trials, seed, opt.theta)
        score = (d.value - uniform) / (opt.value - uniform)
        print(
            f"| {seed} | {score:.2f} | {d.value:.4g} | {d.climbed:.4g} | {d.best_tried:.4g} | "
            f"{d.estimate_star:.4g} ({d.ess_star:.1f}) | {d.estimate_opt:.4g} "
            f"({d.ess_opt:.1f}) | {reading(d, uniform, opt.value)} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
