"""Where an estimator's optimism comes from (issue 15): the pilot behind ``pdwis-floor``.

Learn for ``--trials`` trials with coordinate search and the gate
(``algorithm="proxy"``) and the estimator ``--estimator`` (``auto``, the
default before ``pdwis-floor``, as in the pilot; tuning seed
``SeedSequence(k, spawn_key=(7,))``), then rank every policy the run tried or
adopted by each estimator on the final data and report, for each estimator's
favourite: its estimate, its exact value, and the smallest step support
:math:`\\min_t \\sum_i w_{i,t} / N` (0: some step rests on weights that sum to
almost nothing). Also the correlation of each estimator with the truth over
those policies.

    python benchmarks/optimism.py cheese [--trials 40] [--seed 0] [--estimator auto]
"""

from __future__ import annotations

import argparse

import numpy as np

import scarce
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.policies.likelihood import encode, log_likelihood_matrix

ESTIMATORS = ("pdwis", "pdwis-floor", "pdis")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem")
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--estimator", default="auto", help="the learner's estimator")
    args = parser.parse_args(argv)
    env = scarce.make(args.problem)
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    rng = np.random.default_rng(np.random.SeedSequence(args.seed, spawn_key=(7,)))
    learner = scarce.Learner(policy, seed=rng, algorithm="proxy", estimator=args.estimator)
    candidates: dict[bytes, np.ndarray] = {}
    for _ in range(args.trials):
        s = learner.ask()
        learner.tell(s.id, scarce.sample(env, policy, s.theta, learner.rng))
        for t in (s.theta, learner.theta_star):
            candidates.setdefault(t.tobytes(), t.copy())
    proxy = learner.data
    data = encode(policy, proxy.experience)
    n = len(proxy)
    steps = trial_horizon(model)
    rows = []
    for theta in candidates.values():
        pre = log_likelihood_matrix(policy, theta[None], data, prefix=True)[:, 0]
        support = np.exp(pre - proxy.log_denominators_prefix).sum(axis=0).min() / n
        estimates = []
        for name in ESTIMATORS:
            proxy.use(name)
            estimates.append(proxy.evaluate(theta, gradient=False).value)
        truth = exact_value(model, policy.probabilities(theta), steps)
        rows.append((truth, support, *estimates))
    table = np.array(rows)
    print(
        f"{args.problem}, seed {args.seed}: {n} trials, {len(table)} policies tried or adopted; "
        f"best true value among them {table[:, 0].max():.3f}"
    )
    print("| estimator | corr. with truth | favourite's estimate | its value | its min support |")
    print("|---|---:|---:|---:|---:|")
    for j, name in enumerate(ESTIMATORS, start=2):
        best = int(np.argmax(table[:, j]))
        corr = np.corrcoef(table[:, 0], table[:, j])[0, 1]
        print(
            f"| {name} | {corr:.2f} | {table[best, j]:.3f} | {table[best, 0]:.3f} "
            f"| {table[best, 1]:.2f} |"
        )


if __name__ == "__main__":
    main()
