"""Coverage of ``scarce evaluate``'s 95 % bootstrap interval (issue 16).

On-policy case: a reactive policy (floor 0.2) on load-unload with 20-step trials
logs ``--episodes`` trials with its action probabilities; the interval of its WIS
estimate from those trials should contain its exact value in >= 90 % of
``--reps`` seeded repetitions (ESS is N here, far above 50).

    python benchmarks/evaluate_coverage.py [--reps 100] [--episodes 200] [--bootstrap 200]
"""

from __future__ import annotations

import argparse

import numpy as np

import scarce
from scarce.logged import LoggedExperience


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--bootstrap", type=int, default=200)
    args = parser.parse_args()
    env = scarce.make("load-unload", horizon=20)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    policy = scarce.ReactivePolicy(5, 2, floor=0.2)
    theta = policy.random_params(np.random.default_rng(0))
    table = policy.probabilities(theta)[0, :, :, 0]
    truth = scarce.exact_value(model, policy.probabilities(theta), 20)
    covered, ess = 0, []
    for rep in range(args.reps):
        rng = np.random.default_rng(1000 + rep)
        exp = scarce.rollouts(env, policy, theta, args.episodes, rng)
        prob = np.where(exp.actions >= 0, table[exp.observations, exp.actions], 1.0)
        logged = LoggedExperience(exp, np.log(prob), tuple(str(i) for i in range(len(exp))))
        est = scarce.evaluate_logged(policy, theta, logged, bootstrap=args.bootstrap, seed=rep)
        assert est.ci95 is not None
        covered += est.ci95[0] <= truth <= est.ci95[1]
        ess.append(est.ess)
    print(
        f"exact value {truth:.4f}; ESS {min(ess):.0f}..{max(ess):.0f}; 95% interval covers it "
        f"in {covered}/{args.reps} repetitions (target >= 90 %)"
    )


if __name__ == "__main__":
    main()
