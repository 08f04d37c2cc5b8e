"""Pilot (issue 15): learn by the exact gradient of a POMDP model fitted to the stored trials.

An input-output HMM with ``--states`` hidden states is fitted to every trial so
far by EM (:func:`scarce.fit_model`, warm-started from the last fit); then one
Adam step (lr 0.15, logits boxed to ±5, as learn's defaults) on
:func:`scarce.planning.exact_value_and_gradient` of the FSC-2 in the fitted
model; the next trial runs the new θ. Tuning seeds
(``SeedSequence(k, spawn_key=(7,))``); prints the mean score (the race's
scales) after 10, 25, 50 trials and at the end.

    python benchmarks/model_pilot.py [--problems tiger,paint] [--seeds 3] [--states 8]
        [--trials 50]

Measured (this script with its own copy of the EM, before it moved to
:mod:`scarce.fitting`, whose variance floor follows all trials' reward range
rather than the first's; 3 seeds, 50 trials, 8 states): tiger 0.82 / 0.96 / 0.99 at
10 / 25 / 50 (learn's defaults on the same seeds: 0.63 at 10, 0.89 at 25), but
load-unload −0.16 and loadunload −0.03 at 50 — below uniform, the optimiser exploits the
fitted model's errors. A first scratch version (other initial rewards) gave cheese 0.02,
4x3 0.14, shuttle 0.55, network 0.71, paint 0.73 at 50. Not a learner to ship: the model
became pdwis-dr's control variate instead (``scarce.ModelControl``), kept honest by the weights.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

import scarce
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.experience import Experience
from scarce.fitting import FittedModel, fit_model
from scarce.planning import exact_value_and_gradient

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"


def run(problem: str, seed: int, trials: int, n_states: int) -> np.ndarray:
    """Exact value of θ after each trial, shape ``(trials,)``."""
    env = scarce.make(problem)
    truth = model_of(env)
    assert truth is not None
    horizon = trial_horizon(truth)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)  # type: ignore[attr-defined]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    theta = policy.random_params(rng)
    m, v = np.zeros_like(theta), np.zeros_like(theta)
    episodes, curve = [], []
    fit: FittedModel | None = None
    for i in range(trials):
        episodes.append(scarce.sample(env, policy, theta, rng))
        exp = Experience.from_episodes(episodes)
        n_obs, n_act = policy.n_obs, policy.n_actions
        fit = fit_model(
            exp,
            n_obs,
            n_act,
            n_states=n_states,
            iterations=20 if fit is None else 5,
            rng=rng,
            start=fit,
        )
        steps = int(exp.lengths.max())
        _, g = exact_value_and_gradient(fit.model, policy, theta, steps)
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        step = (m / (1 - 0.9 ** (i + 1))) / (np.sqrt(v / (1 - 0.999 ** (i + 1))) + 1e-12)
        theta = np.clip(theta + 0.15 * step, -5.0, 5.0)
        curve.append(exact_value(truth, policy.probabilities(theta), horizon))
    return np.array(curve)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="tiger,paint")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--states", type=int, default=8)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    problems = args.problems.split(",")
    jobs = [(p, k) for p in problems for k in range(args.seeds)]
    curves = Parallel(n_jobs=args.jobs)(
        delayed(run)(p, k, args.trials, args.states) for p, k in jobs
    )
    marks = [m for m in (10, 25, 50) if m < args.trials] + [args.trials]
    print(f"model pilot: {args.states} states, tuning seeds 0..{args.seeds - 1}")
    print("| problem | " + " | ".join(f"score @{m}" for m in marks) + " |")
    print("|---|" + "---:|" * len(marks))
    for p in problems:
        lo, hi = scales[p][0], scales[p][1]
        score = (np.array([c for (q, _), c in zip(jobs, curves, strict=True) if q == p]) - lo) / (
            hi - lo
        )
        print(f"| {p} | " + " | ".join(f"{score[:, m - 1].mean():.2f}" for m in marks) + " |")


if __name__ == "__main__":
    main()
