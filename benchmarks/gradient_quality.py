"""What limits ``proxy-gradient`` (issue 15): the optimiser, or the estimated gradient?

Two measurements on an FSC-2 per race problem:

* **exact-gradient Adam**: the learner's Adam steps (β₁ 0.9, β₂ 0.999, lr
  ``--lr``, logits boxed to ±``--bound``) on the *exact* value gradient
  (:func:`scarce.planning.exact_value_and_gradient`) from ``--starts`` starts
  near uniform (``--random-starts``: from ``random_params``, as learn starts);
  prints the mean score (0 uniform, 1 the FSC-2 optimum, the race's scales)
  and the mean value after 25, 50, 100 and ``--steps`` steps, with how many
  starts beat the best memoryless policy. Where these are high and the
  learner's scores after as many trials are not, the optimiser is not what
  limits.
* **gradient direction**: for ``--datasets`` data sets of ``--trials`` trials
  of random stochastic FSC-2s, the cosine between each estimator's gradient
  at a random FSC-2 and the exact gradient there (mean over data sets), and
  the root-mean-square error of its value — for ``pdwis``, ``pdwis-floor`` and
  ``pdwis-dr``.
* **from learn's own starts** (``--learn-starts K``): the exact-gradient Adam
  climb with learn's step (lr 0.15, β₂ 0.9, ±5) from the first θ* learn draws
  on each tuning seed k < K: where a seed's run stalls and this climb does not,
  the estimate led the run astray (4x3's loops; ``stall_restarts``).
* **basins** (``--start-scales s1,s2``): the same climb from ``--basin-starts``
  draws of s · ``random_params`` (the same draws for every s): the final scores,
  how many end at ≥ 0.9 and after how many steps they first pass it. Where the
  exact climb itself ends short of 0.9 from many starts, the true value's local
  optima limit any local learner (4x3's at 0.83 and 0.87, paint's at 0.81).
* **the learner's data against fresh trials** (``--path-seeds`` > 0): learn's
  defaults for ``--path-trials`` trials (tuning seeds,
  ``SeedSequence(k, spawn_key=(7,))``); at the final θ*, the cosine to the exact
  gradient of the learner's own gradient (every trial it stored, ``pdwis-dr``)
  and of the gradient from 30, 100 and 300 *fresh* trials of θ* itself; and the
  per-decision effective sample size of the stored trials at θ* at steps 1, 6
  and 21 (how fast the mixture's weights degenerate along a trial).

    python benchmarks/gradient_quality.py [--problems tiger,cheese] [--starts 4] [--steps 100]
        [--datasets 12] [--trials 40] [--lr 0.1] [--bound 10] [--seed 0]
        [--path-seeds 4] [--path-trials 100] [--learn-starts 16]
        [--start-scales 0.3,1,3] [--basin-starts 12]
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
FRESH = (30, 100, 300)
ESS_STEPS = (0, 5, 20)


def _yardsticks(problem: str) -> tuple[float, float, float]:
    """The uniform controller's, the FSC-2 optimum's and the best memoryless controller's
    values (the race's scales file, whose ``|memoryless`` entry holds all three)."""
    scales = json.loads(SCALES.read_text())
    key = next(k for k in scales if k.startswith(f"{problem}|") and k.endswith("|memoryless"))
    uniform, optimum, memoryless = (float(x) for x in scales[key])
    return uniform, optimum, memoryless


def _scale(problem: str) -> tuple[float, float]:
    uniform, optimum, _ = _yardsticks(problem)
    return uniform, optimum


def _fsc2(problem: str) -> tuple[Any, TabularPOMDP, scarce.FiniteStateController]:
    """The problem's environment, its model and an FSC-2 for it."""
    env = scarce.make(problem)
    model = model_of(env)
    assert model is not None, f"{problem} has no tabular model"
    n_obs, n_act = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    return env, model, scarce.FiniteStateController(n_obs, n_act, 2)


def exact_adam(
    problem: str,
    rng: np.random.Generator,
    steps: int,
    lr: float = 0.1,
    bound: float = 10.0,
    random_start: bool = False,
    start: np.ndarray | None = None,
    beta2: float = 0.999,
) -> np.ndarray:
    """Scores of θ after each of ``steps`` Adam steps on the exact gradient, shape ``(steps,)``,
    from near uniform, (``random_start``) from ``policy.random_params``, or from ``start``
    (shape ``(P,)``); β₂ ``beta2``."""
    _, model, policy = _fsc2(problem)
    horizon = trial_horizon(model)
    lo, hi = _scale(problem)
    if start is not None:
        x = np.array(start, dtype=np.float64)
    elif random_start:
        x = policy.random_params(rng)
    else:
        x = policy.uniform_params() + 0.1 * rng.standard_normal(policy.n_params)
    m, v = np.zeros_like(x), np.zeros_like(x)
    curve = np.empty(steps)
    for t in range(1, steps + 1):
        value, grad = exact_value_and_gradient(model, policy, x, horizon)
        curve[t - 1] = (value - lo) / (hi - lo)
        g = grad / (hi - lo)  # Adam is scale-free; this only keeps the moments tame
        m = 0.9 * m + 0.1 * g
        v = beta2 * v + (1 - beta2) * g * g
        x = np.clip(
            x + lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - beta2**t)) + 1e-12), -bound, bound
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


class PathData(NamedTuple):
    """At a learner's final θ*: cosines to the exact gradient, and the stored trials' ESS."""

    learner: float  # the learner's gradient, from every trial it stored
    fresh: tuple[float, ...]  # from FRESH[k] new trials of θ*
    ess: tuple[float, ...]  # pdwis effective sample size at the steps ESS_STEPS


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    norm = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b) / norm if norm > 0 else 0.0


def path_against_fresh(problem: str, seed: int, trials: int) -> PathData:
    """The learner's gradient after ``trials`` trials against fresh trials' (module doc)."""
    env, model, policy = _fsc2(problem)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    learner = scarce.Learner(policy, scarce.LearnConfig(), seed=rng)
    learner.start()
    for _ in range(trials):
        suggestion = learner.ask()
        learner.tell(suggestion.id, scarce.sample(env, policy, suggestion.theta, learner.rng))
    theta = learner.theta_star
    _, g_exact = exact_value_and_gradient(model, policy, theta, trial_horizon(model))
    data = learner.data
    own = _cosine(data.evaluate(theta).gradient, g_exact)
    data.control = "table"  # the model control is pdwis-dr's alone
    data.use("pdwis")
    steps = data.evaluate(theta, gradient=False).ess_steps
    assert steps is not None
    ess = tuple(float(steps[min(k, len(steps) - 1)]) for k in ESS_STEPS)
    fresh = scarce.Proxy(policy, "pdwis-dr")
    cosines = []
    for n in range(1, max(FRESH) + 1):
        fresh.add(theta, scarce.sample(env, policy, theta, rng))
        if n in FRESH:
            cosines.append(_cosine(fresh.evaluate(theta).gradient, g_exact))
    return PathData(own, tuple(cosines), ess)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default=",".join(p.env for p in default_problems()))
    parser.add_argument("--starts", type=int, default=4, help="0: no exact-gradient table")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--datasets", type=int, default=12, help="0: no direction table")
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--lr", type=float, default=0.1)
    parser.add_argument("--bound", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--random-starts",
        action="store_true",
        help="exact-gradient Adam from random_params (learn's first θ*), not near uniform",
    )
    parser.add_argument(
        "--learn-starts",
        type=int,
        default=0,
        help="K > 0: the exact-gradient climb from learn's own first θ* of tuning seeds 0..K-1",
    )
    parser.add_argument(
        "--start-scales",
        default="",
        help="s1,s2,...: the exact-gradient climb with learn's step from --basin-starts "
        "draws of s times random_params each (which basins a start of that boldness finds)",
    )
    parser.add_argument("--basin-starts", type=int, default=12)
    parser.add_argument("--path-seeds", type=int, default=0)
    parser.add_argument("--path-trials", type=int, default=100)
    args = parser.parse_args(argv)
    problems = args.problems.split(",")
    if args.starts:
        exact_table(problems, args)
    if args.datasets:
        direction_table(problems, args)
    if args.learn_starts:
        learn_start_table(problems, args)
    if args.start_scales:
        basin_table(problems, args)
    if args.path_seeds:
        path_table(problems, args)


def exact_table(problems: list[str], args: argparse.Namespace) -> None:
    """Print the exact-gradient Adam table."""
    where = "random starts" if args.random_starts else "starts near uniform"
    print(f"exact-gradient Adam (lr {args.lr}, box ±{args.bound}, {args.starts} {where})")
    checkpoints = sorted({*CHECKPOINTS, args.steps})
    heads = [f"score @{c}" for c in checkpoints]
    heads += [f"value @{c} (beat memoryless)" for c in checkpoints]
    print("| problem | " + " | ".join(heads) + " |")
    print("|---|" + "---:|" * len(heads))
    for problem in problems:
        rng = np.random.default_rng([args.seed, zlib.crc32(problem.encode())])
        curves = np.array(
            [
                exact_adam(problem, rng, args.steps, args.lr, args.bound, args.random_starts)
                for _ in range(args.starts)
            ]
        )
        mean = curves.mean(axis=0)
        at = [min(c, args.steps) - 1 for c in checkpoints]
        cells = [f"{mean[k]:.2f}" for k in at]
        lo, hi, reactive = _yardsticks(problem)
        values = lo + curves * (hi - lo)
        cells += [f"{values[:, k].mean():.4g} ({int((values[:, k] > reactive).sum())})" for k in at]
        print(f"| {problem} | " + " | ".join(cells) + " |")


def learn_step_climb(
    problem: str, rng: np.random.Generator, steps: int, start: np.ndarray
) -> np.ndarray:
    """Exact-gradient Adam from ``start`` (shape ``(P,)``) with learn's step (lr, β₂, the ±5
    box of :class:`scarce.AdamStep`): scores, shape ``(steps,)``."""
    config = scarce.LearnConfig()
    bound = scarce.AdamStep().bound
    return exact_adam(
        problem, rng, steps, config.step_size, bound, start=start, beta2=config.adam_beta2
    )


def learn_start_curve(problem: str, seed: int, steps: int) -> np.ndarray:
    """:func:`learn_step_climb` from learn's own first θ* of tuning seed ``seed``."""
    _, _, policy = _fsc2(problem)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    return learn_step_climb(problem, rng, steps, scarce.LearnConfig().first_theta(policy, rng))


def learn_start_table(problems: list[str], args: argparse.Namespace) -> None:
    """Print each tuning seed's exact-gradient climb from learn's own first θ*."""
    k = args.learn_starts
    print(
        f"\nexact-gradient Adam from learn's own first θ* (tuning seeds 0..{k - 1}, learn's lr "
        f"and β₂, {args.steps} steps): score after 10, 25 and {args.steps} steps per seed"
    )
    print("| problem | seed: @10 / @25 / @end | mean @end |")
    print("|---|---|---:|")
    for problem in problems:
        curves = [learn_start_curve(problem, seed, args.steps) for seed in range(k)]
        at = [min(c, args.steps) - 1 for c in (10, 25, args.steps)]
        cells = " ".join(
            f"{seed}: " + " / ".join(f"{c[j]:.2f}" for j in at) for seed, c in enumerate(curves)
        )
        print(f"| {problem} | {cells} | {np.mean([c[-1] for c in curves]):.2f} |")


class Basins(NamedTuple):
    """Exact-gradient climbs from ``s · random_params`` starts (see :func:`basins`)."""

    final: np.ndarray  # (starts,) each climb's last score
    first: np.ndarray  # (starts,) the first step whose score is >= ``level``; -1: never


def basins(problem: str, scale: float, starts: int, steps: int, level: float = 0.9) -> Basins:
    """Exact-gradient Adam with learn's step (lr, β₂, the ±5 box) from ``starts`` draws of
    ``scale`` times ``policy.random_params`` (seeded by the problem and the start's index,
    so every scale uses the same draws, only scaled): where a start of that boldness ends."""
    _, _, policy = _fsc2(problem)
    final, first = np.empty(starts), np.empty(starts, dtype=np.int64)
    for k in range(starts):
        rng = np.random.default_rng([k, zlib.crc32(problem.encode()), 2])
        curve = learn_step_climb(problem, rng, steps, scale * policy.random_params(rng))
        hit = np.flatnonzero(curve >= level)
        final[k], first[k] = curve[-1], (int(hit[0]) + 1 if len(hit) else -1)
    return Basins(final, first)


def basin_table(problems: list[str], args: argparse.Namespace) -> None:
    """Print, per start scale, where the exact-gradient climbs end and how fast they pass 0.9."""
    print(
        f"\nexact-gradient Adam with learn's step from {args.basin_starts} draws of "
        f"s · random_params, {args.steps} steps: final scores, and steps to reach 0.9"
    )
    print("| problem | s | final scores | ≥ 0.9 at the end | steps to 0.9 (those that do) |")
    print("|---|---:|---|---:|---|")
    for problem in problems:
        for scale in (float(x) for x in args.start_scales.split(",")):
            b = basins(problem, scale, args.basin_starts, args.steps)
            ends = " ".join(f"{x:.2f}" for x in b.final)
            fast = " ".join(str(x) for x in sorted(b.first[b.first > 0])) or "—"
            good = int((b.final >= 0.9).sum())
            print(f"| {problem} | {scale:g} | {ends} | {good} of {len(b.final)} | {fast} |")


def direction_table(problems: list[str], args: argparse.Namespace) -> None:
    """Print each estimator's gradient direction and value error."""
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


def path_table(problems: list[str], args: argparse.Namespace) -> None:
    """Print the learner's gradient against fresh trials' (and the stored trials' ESS)."""
    print(
        f"\nthe learner's data against fresh trials: learn's defaults, {args.path_trials} "
        f"trials, tuning seeds 0..{args.path_seeds - 1}; means"
    )
    fresh = " | ".join(f"{n} fresh" for n in FRESH)
    ess = " | ".join(f"ESS step {k + 1}" for k in ESS_STEPS)
    print(f"| problem | learner's cos | {fresh} | {ess} |")
    print("|---|---:|" + "---:|" * (len(FRESH) + len(ESS_STEPS)))
    for problem in problems:
        seeds = range(args.path_seeds)
        runs = [path_against_fresh(problem, k, args.path_trials) for k in seeds]
        cells = [f"{np.mean([r.learner for r in runs]):.2f}"]
        cells += [f"{np.mean([r.fresh[j] for r in runs]):.2f}" for j in range(len(FRESH))]
        cells += [f"{np.mean([r.ess[j] for r in runs]):.1f}" for j in range(len(ESS_STEPS))]
        print(f"| {problem} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
