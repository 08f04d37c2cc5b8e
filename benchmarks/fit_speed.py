"""Time of the model fit's EM (issue 15: the plans' fresh fits are most of a learn run's time).

Fits the 12-state input-output HMM of ``pdwis-dr``'s control to 100 trials of a
random FSC-2 on each problem (3 random starts, 50 EM steps, as
``fit_model(..., restarts=3)``) and prints the best of five CPU times and the
cost of one EM step per trial step.

    python benchmarks/fit_speed.py [--problems tiger,4x3,paint] [--trials 100] [--states 12]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

import scarce
from scarce.sampling import rollouts


def fit(
    trials: scarce.Experience, n_obs: int, n_act: int, states: int, iterations: int, seed: int
) -> scarce.FittedModel:
    """The fit timed: ``states`` hidden states, 3 random starts of ``iterations`` EM steps."""
    rng = np.random.default_rng(seed)
    return scarce.fit_model(
        trials, n_obs, n_act, n_states=states, iterations=iterations, rng=rng, restarts=3
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="tiger,4x3,paint,network,cheese,load-unload")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--states", type=int, default=12)
    parser.add_argument("--iterations", type=int, default=50)
    args = parser.parse_args(argv)
    with threadpool_limits(1):
        for name in args.problems.split(","):
            env = scarce.make(name)
            n_obs, n_act = env.observation_space.n, env.action_space.n
            policy = scarce.FiniteStateController(n_obs, n_act, 2)
            rng = np.random.default_rng(0)
            trials = rollouts(env, policy, policy.random_params(rng), args.trials, rng)

            fit(trials, n_obs, n_act, args.states, 1, seed=1)  # load the kernels first
            times = []
            for _ in range(5):
                c0 = time.process_time()
                fitted = fit(trials, n_obs, n_act, args.states, args.iterations, seed=1)
                times.append(time.process_time() - c0)
            steps = int(trials.lengths.sum())
            per = min(times) / (steps * 3 * args.iterations) * 1e9
            print(
                f"{name}: {args.trials} trials, {steps} steps, {args.states} states: "
                f"{min(times):.3f} s CPU for 3 x {args.iterations} EM steps, "
                f"{per:.0f} ns per step; log-likelihood {fitted.log_likelihood:.6f}"
            )


if __name__ == "__main__":
    main()
