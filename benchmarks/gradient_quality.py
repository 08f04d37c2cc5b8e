"""What limits ``proxy-gradient`` (issue 15): the optimiser, or the estimated gradient?

Two measurements on an FSC-2 per race problem:

* **exact-gradient Adam**: the learner's Adam steps (β₁ 0.9, β₂ 0.999, lr
  ``--lr``, logits boxed to ±``--bound``) on the *exact* value gradient
  (:func:`scarce.planning.exact_value_and_gradient`) from ``--starts`` starts
  near uniform; prints the mean score (0 uniform, 1 the FSC-2 optimum, the
  race's scales) after 25, 50 and 100 steps. Where these are high and the
  learner's scores after as many trials are not, the optimiser is not what
  limits.
* **gradient direction**: for ``--datasets`` data sets of ``--trials`` trials
  of random stochastic FSC-2s, the cosine between each estimator's gradient
  at a random FSC-2 and the exact gradient there (mean over data sets), and
  the root-mean-square error of its value — for ``pdwis``, ``pdwis-floor`` and
  ``pdwis-dr``.

    python benchmarks/gradient_quality.py [--problems tiger,cheese] [--starts 4] [--steps 100]
        [--datasets 12] [--trials 40] [--lr 0.1] [--bound 10] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import zlib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import scarce
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import model_of
from scarce.exact import trial_horizon
from scarce.experiments.race import default_problems
from scarce.planning import exact_value_and_gradient

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"
ESTIMATORS = ("pdwis", "pdwis-floor", "pdwis-dr")
CHECKPOINTS = (25, 50, 100)


def _scale(problem: str) -> tuple[float, float]:
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    return float(scales[problem][0]), float(scales[problem][1])


def _fsc2(problem: str) -> tuple[Any, TabularPOMDP, scarce.FiniteStateController]:
    """The problem's environment, its model and an FSC-2 for it."""
    env = scarce.make(problem)
    model = model_of(env)
    assert model is not None, f"{problem} has no tabular model"
    n_obs, n_act = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    return env, model, scarce.FiniteStateController(n_obs, n_act, 2)


def exact_adam(
    problem: str, rng: np.random.Generator, steps: int, lr: float = 0.1, bound: float = 10.0
) -> np.ndarray:
    """Scores of θ after each of ``steps`` Adam steps on the exact gradient, shape ``(steps,)``."""
    _, model, policy = _fsc2(problem)
    horizon = trial_horizon(model)
    lo, hi = _scale(problem)
    x = policy.uniform_params() + 0.1 * rng.standard_normal(policy.n_params)
    m, v = np.zeros_like(x), np.zeros_like(x)
    curve = np.empty(steps)
    for t in range(1, steps + 1):
        value, grad = exact_value_and_gradient(model, policy, x, horizon)
        curve[t - 1] = (value - lo) / (hi - lo)
        g = grad / (hi - lo)  # Adam is scale-free; this only keeps the moments tame
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        x = np.clip(
            x + lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-12), -bound, bound
        )
    return curve


class Direction(NamedTuple):
    """Per estimator: mean cosine to the exact gradient and RMSE of the value."""

    cosine: dict[str, float]
    rmse: dict[str, float]
    exact: float  # the exact value at the evaluated θ


def gradient_direction(
    problem: str, rng: np.random.Generator, datasets: int, trials: int
) -> Direction:
    """Each estimator's gradient against the exact one at one random FSC-2 (see module doc)."""
    env, model, policy = _fsc2(problem)
    theta = policy.random_params(rng)
    exact, g_exact = exact_value_and_gradient(model, policy, theta, trial_horizon(model))
    cosines: dict[str, list[float]] = {e: [] for e in ESTIMATORS}
    errors: dict[str, list[float]] = {e: [] for e in ESTIMATORS}
    for _ in range(datasets):
        proxy = scarce.Proxy(policy, "pdwis")
        for _ in range(trials):
            behaviour = policy.random_params(rng)
            proxy.add(behaviour, scarce.sample(env, policy, behaviour, rng))
        for name in ESTIMATORS:
            proxy.use(name)
            est = proxy.evaluate(theta)
            norm = np.linalg.norm(est.gradient) * np.linalg.norm(g_exact)
            cosines[name].append(float(est.gradient @ g_exact / norm) if norm > 0 else 0.0)
            errors[name].append(est.value - exact)
    return Direction(
        {e: float(np.mean(c)) for e, c in cosines.items()},
        {e: float(np.sqrt(np.mean(np.square(r)))) for e, r in errors.items()},
        float(exact),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default=",".join(p.env for p in default_problems()))
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--datasets", type=int, default=12)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--lr", type=float, default=0.1)
    parser.add_argument("--bound", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    problems = args.problems.split(",")
    print(f"exact-gradient Adam (lr {args.lr}, box ±{args.bound}, {args.starts} starts)")
    print("| problem | " + " | ".join(f"score @{c}" for c in CHECKPOINTS) + " |")
    print("|---|" + "---:|" * len(CHECKPOINTS))
    for problem in problems:
        rng = np.random.default_rng([args.seed, zlib.crc32(problem.encode())])
        curves = np.array(
            [exact_adam(problem, rng, args.steps, args.lr, args.bound) for _ in range(args.starts)]
        )
        mean = curves.mean(axis=0)
        cells = [f"{mean[min(c, args.steps) - 1]:.2f}" for c in CHECKPOINTS]
        print(f"| {problem} | " + " | ".join(cells) + " |")
    print(
        f"\ngradient direction: {args.datasets} data sets of {args.trials} trials of random "
        "FSC-2s, one random FSC-2 evaluated"
    )
    heads = " | ".join(f"{e}: cos / value RMSE" for e in ESTIMATORS)
    print(f"| problem | exact value | {heads} |")
    print("|---|---:|" + "---:|" * len(ESTIMATORS))
    for problem in problems:
        rng = np.random.default_rng([args.seed, zlib.crc32(problem.encode()), 1])
        d = gradient_direction(problem, rng, args.datasets, args.trials)
        cells = [f"{d.cosine[e]:.2f} / {d.rmse[e]:.3g}" for e in ESTIMATORS]
        print(f"| {problem} | {d.exact:.4g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
