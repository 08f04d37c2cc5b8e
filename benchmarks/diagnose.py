"""Why a problem resists (issue 15): information, optimisation or exploration?

For each seed, learn for ``--trials`` trials, then compare with the planned
optimum θ_opt (``exact_optimum``, the race's ceiling):

* **exploration** — the best exact value among the policies *tried*: if no
  trial came near the optimum, the data cannot show it;
* **information** — the proxy's estimate of θ_opt and of θ* (and their ESS):
  if the estimate ranks θ_opt below θ*, the stored trials cannot tell the
  optimum is better, however well one optimises;
* **optimisation** — if the estimate ranks θ_opt above θ* and θ* is worse in
  truth, the optimiser missed a better point of its own objective;
* **optimism** — estimate of θ* minus its exact value (the winner's curse).

    python benchmarks/diagnose.py cheese [--trials 100] [--seeds 8] [--base-seed 0]
        [--estimator pdwis-floor] [--gate 1] [--explore coordinate]
"""

from __future__ import annotations

import argparse

import numpy as np

import scarce
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.learning import LearnConfig, Learner


def diagnose(
    problem: str, config: LearnConfig, trials: int, seed: int, theta_opt: np.ndarray
) -> dict[str, float]:
    """One seed's figures (see the module docstring)."""
    env = scarce.make(problem)
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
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
    best_tried = max(value(t) for t in distinct.values())
    star = learner.best()
    est_opt = learner.data.evaluate(theta_opt, gradient=False)
    return {
        "value": value(star.theta),
        "best_tried": best_tried,
        "estimate_star": star.estimate,
        "ess_star": star.ess,
        "estimate_opt": est_opt.value,
        "ess_opt": est_opt.ess,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--base-seed", type=int, default=0)
    parser.add_argument("--estimator", default=LearnConfig.estimator)
    parser.add_argument("--gate", type=float, default=1.0)
    parser.add_argument("--explore", default="coordinate")
    parser.add_argument("--restarts", type=int, default=10, help="starts of the planned optimum")
    args = parser.parse_args(argv)
    env = scarce.make(args.problem)
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    opt = scarce.exact_optimum(
        model, policy, horizon=trial_horizon(model), restarts=args.restarts, seed=0
    )
    config = LearnConfig(
        algorithm="proxy",
        estimator=args.estimator,  # type: ignore[arg-type]
        gate=args.gate,
        explore=args.explore,
    )
    print(
        f"{args.problem}: FSC-2 optimum {opt.value:.3f}; {args.trials} trials, "
        f"{args.estimator}, gate {args.gate}, {args.explore}"
    )
    print("| seed | V(θ*) | best V tried | V̂(θ*) (ESS) | V̂(θ_opt) (ESS) | reading |")
    print("|---:|---:|---:|---:|---:|---|")
    for k in range(args.seeds):
        seed = args.base_seed * 1000 + k
        d = diagnose(args.problem, config, args.trials, seed, opt.theta)
        if d["best_tried"] < d["value"] + 0.1 * (opt.value - d["value"]):
            reading = "exploration: nothing better was tried"
        elif d["estimate_opt"] < d["estimate_star"]:
            reading = "information: the data rank θ_opt below θ*"
        else:
            reading = "optimisation: the estimate prefers θ_opt"
        print(
            f"| {seed} | {d['value']:.3f} | {d['best_tried']:.3f} | {d['estimate_star']:.3f} "
            f"({d['ess_star']:.1f}) | {d['estimate_opt']:.3f} ({d['ess_opt']:.1f}) | {reading} |"
        )


if __name__ == "__main__":
    main()
