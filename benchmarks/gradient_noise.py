"""Does ``Proxy.gradient_noise`` read the ``pdwis-dr`` gradient's noise right? (issue 15)

For each problem: one random FSC-2 as the behaviour policy and a target near it
(its logits plus N(0, 0.5²) noise); ``--datasets`` independent data sets of
``--trials`` trials of the behaviour policy, each in a ``pdwis-dr`` proxy
(table control; the environments' own trial horizon). Prints the empirical
trace of the target gradient's covariance over the data sets, the mean of the
sandwich estimate ``gradient_noise(...).trace`` (``--draws`` sign vectors) and
their ratio (1 = calibrated; < 1 = the estimate reads the noise low), and the
CPU seconds of one ``gradient_noise`` call over one ``evaluate`` (same run).

    python benchmarks/gradient_noise.py [--problems tiger,cheese] [--datasets 200]
        [--trials 30] [--draws 8] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import scarce


def measure(
    problem: str, datasets: int, trials: int, draws: int, seed: int
) -> tuple[float, float, float]:
    """(empirical trace, mean estimated trace, seconds of gradient_noise / evaluate)."""
    env = scarce.make(problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(seed)
    behaviour = policy.random_params(rng)
    target = behaviour + rng.normal(0.0, 0.5, size=behaviour.shape)
    grads, traces, t_eval, t_noise = [], [], 0.0, 0.0
    for _ in range(datasets):
        proxy = scarce.Proxy(policy, "pdwis-dr")
        proxy.extend(behaviour, scarce.rollouts(env, policy, behaviour, trials, rng))
        t0 = time.process_time()
        grads.append(proxy.evaluate(target).gradient)
        t1 = time.process_time()
        traces.append(proxy.gradient_noise(target, rng, draws=draws).trace)
        t_eval, t_noise = t_eval + t1 - t0, t_noise + time.process_time() - t1
    g = np.array(grads)
    empirical = float(((g - g.mean(axis=0)) ** 2).sum(axis=1).mean() * datasets / (datasets - 1))
    return empirical, float(np.mean(traces)), t_noise / max(t_eval, 1e-12)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="tiger,cheese,4x3,shuttle")
    parser.add_argument("--datasets", type=int, default=200)
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--draws", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(
        f"{args.datasets} data sets of {args.trials} trials, {args.draws} sign vectors, "
        f"seed {args.seed}"
    )
    print("| problem | tr Cov (empirical) | mean tr Σ̂ (sandwich) | ratio | CPU noise / evaluate |")
    print("|---|---:|---:|---:|---:|")
    for problem in args.problems.split(","):
        emp, est, cost = measure(problem, args.datasets, args.trials, args.draws, args.seed)
        print(f"| {problem} | {emp:.4g} | {est:.4g} | {est / emp:.2f} | {cost:.1f} |")


if __name__ == "__main__":
    main()
