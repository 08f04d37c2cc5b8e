"""The ceiling of coordinate search (issue 15): one-rule moves judged by the exact value.

The default learner is coordinate search over deterministic decision rules
(:class:`scarce.learning.CoordinateExplore`): it tries θ*, then θ* with one
used rule changed, and adopts a neighbour whose trial beats θ*. This script runs
the same search with a perfect judge — each candidate's *exact* value instead
of one noisy trial — to separate what the search class can reach from what the
evidence lets the learner reach:

* a trial is spent on each new θ* (once) and on each neighbour that differs
  from θ* in a rule θ* reaches with positive probability within the horizon
  (the learner changes only rules θ*'s trial showed);
* neighbours in random order, the first that improves is adopted (first
  improvement, as the learner); when no neighbour improves, θ* is a local
  optimum of one-rule moves and the search stops.

Prints, per problem, the mean score (0 uniform, 1 the FSC-2 optimum, the race's
scales) after 25, 50, 100 and 300 oracle trials, the mean score at the end of
the budget, how many starts end ≥ 0.9 and how many stopped at a local optimum;
and the best *deterministic* FSC-2 — every controller when there are at most
``--enumerate`` of them, else the best of ``--local`` local searches
(:func:`scarce.planning.local_search`, a lower bound). Coordinate search
adopts deterministic controllers only, so that score is its ceiling: where it
is below 0.9, or below a target value, no gate, estimator or neighbour order
of this search reaches the target.

    python benchmarks/oracle_search.py [--starts 20] [--budget 300] [--problems cheese,4x3]
        [--seed 0] [--enumerate 300000] [--local 40]
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

import scarce
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import model_of
from scarce.exact import exact_value, trial_horizon
from scarce.experiments.race import default_problems
from scarce.planning import deterministic_table, local_search

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"
CHECKPOINTS = (25, 50, 100, 300)


def used_rules(model: TabularPOMDP, table: np.ndarray, horizon: int | None) -> np.ndarray:
    """(M, O) booleans: the rules a controller ``table`` (M, O, A, M) reaches within ``horizon``.

    Exact forward pass of the (state, memory, observation) occupancy; a rule is
    used when its occupancy is positive at some step (infinite horizon: within
    the model's state count times the memory count, after which the reachable
    set no longer grows).
    """
    n_s, n_o, n_a = model.n_states, model.n_observations, model.n_actions
    n_m = table.shape[0]
    to = model.transition_observation.toarray().reshape(n_a, n_s, n_s, n_o)
    d = np.zeros((n_s, n_m, n_o))
    d[:, 0, :] = model.start[:, None] * model.initial_observations
    seen = np.zeros((n_m, n_o), dtype=bool)
    steps = horizon if horizon is not None else n_s * n_m * n_o
    for _ in range(steps):
        seen |= d.sum(axis=0) > 0
        q = np.einsum("smo,moan->san", d, table)  # P(state, action, next memory)
        d = np.einsum("san,aspx->pnx", q, to)
        d[d < 1e-300] = 0.0
    return seen


class OracleRun(NamedTuple):
    """One oracle search: θ*'s exact value after each trial, whether it stopped, its rules."""

    curve: list[float]  # (budget,)
    stopped: bool  # at a local optimum of one-rule moves before the budget ran out
    choice: np.ndarray  # (M, O): the rule of θ* at the end, a·M + m'


def oracle_curve(
    problem: str, rng: np.random.Generator, budget: int, start: str = "learner"
) -> OracleRun:
    """Exact value of θ* after each oracle trial (``budget`` of them), and whether it stopped.

    ``start``: ``learner`` — the rules θ* prefers after the learner's first
    trial (``scarce.Learner`` with the defaults: one trial of the uniform
    controller, then the proxy's optimum), the same start as the learner;
    ``random`` — a uniformly drawn deterministic FSC-2. The second output is
    True when θ* reached a local optimum of one-rule moves before the budget ran out.
    """
    env = scarce.make(problem)
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    h = trial_horizon(model)
    n_m, n_o, n_k = policy.n_memory, policy.n_obs, policy.n_choices

    def value(c: np.ndarray) -> float:
        return exact_value(model, deterministic_table(policy, c), h)

    if start == "random":
        choice = rng.integers(0, n_k, size=(n_m, n_o))
    else:
        learner = scarce.Learner(policy, seed=rng, algorithm="proxy")
        first = learner.ask()
        learner.tell(first.id, scarce.sample(env, policy, first.theta, rng))
        choice = learner.best().theta.reshape(n_m, n_o, n_k).argmax(axis=-1)
    best = value(choice)
    curve = [best]  # the first trial: the start itself
    while len(curve) < budget:
        moves = [(m, o, k) for m in range(n_m) for o in range(n_o) for k in range(n_k)]
        used = used_rules(model, deterministic_table(policy, choice), h)
        improved = False
        for j in rng.permutation(len(moves)):
            m, o, k = moves[j]
            if k == choice[m, o] or not used[m, o]:
                continue  # nor does the learner spend a trial on a rule θ* never uses
            trial = choice.copy()
            trial[m, o] = k
            v = value(trial)
            curve.append(best)  # the neighbour's trial; θ* is what it was
            if v > best:
                choice, best, improved = trial, v, True
                curve[-1] = best
                if len(curve) < budget:
                    curve.append(best)  # the new θ* is tried once
                break
            if len(curve) >= budget:
                break
        if not improved:
            return OracleRun((curve + [best] * budget)[:budget], len(curve) < budget, choice)
    return OracleRun(curve[:budget], False, choice)


def best_deterministic(
    problem: str, rng: np.random.Generator, limit: int, local: int, n_memory: int = 2
) -> tuple[float, str]:
    """The best deterministic FSC's exact value (``n_memory`` memories), and how it was found.

    All ``K ** (M·O)`` controllers when that is at most ``limit`` ("enumerated"),
    else the best of ``local`` local optima of one-rule moves ("local search").
    """
    env = scarce.make(problem)
    model = model_of(env)
    assert model is not None
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, n_memory)
    h = trial_horizon(model)
    n_m, n_o, n_k = policy.n_memory, policy.n_obs, policy.n_choices
    if n_k ** (n_m * n_o) <= limit:
        best = max(
            exact_value(model, deterministic_table(policy, np.reshape(c, (n_m, n_o))), h)
            for c in itertools.product(range(n_k), repeat=n_m * n_o)
        )
        return best, "enumerated"
    return max(local_search(model, policy, rng, h)[1] for _ in range(local)), "local search"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--budget", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", choices=("learner", "random"), default="learner")
    parser.add_argument("--problems", default=",".join(p.env for p in default_problems()))
    parser.add_argument("--enumerate", type=int, default=300_000, help="enumerate up to this many")
    parser.add_argument("--local", type=int, default=40, help="local searches otherwise")
    args = parser.parse_args(argv)
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    print(f"oracle coordinate search, {args.starts} starts ({args.start}), seed {args.seed}")
    head = " | ".join(f"@{c}" for c in CHECKPOINTS)
    print(
        f"| problem | {head} | at the end | ≥ 0.9 | stopped | best deterministic: score (value) |"
    )
    print("|---|" + "---:|" * (len(CHECKPOINTS) + 4))
    for problem in args.problems.split(","):
        lo, hi = scales[problem][:2]
        rng = np.random.default_rng(np.random.SeedSequence(args.seed, spawn_key=(13,)))
        runs = [oracle_curve(problem, rng, args.budget, args.start) for _ in range(args.starts)]
        score = (np.array([r.curve for r in runs]) - lo) / (hi - lo)
        at = " | ".join(f"{score[:, min(c, args.budget) - 1].mean():.2f}" for c in CHECKPOINTS)
        final = score[:, -1]
        stopped = sum(r.stopped for r in runs)
        det, how = best_deterministic(problem, rng, args.enumerate, args.local)
        print(
            f"| {problem} | {at} | {final.mean():.2f} | {int(np.sum(final >= 0.9))} "
            f"| {stopped} of {args.starts} | {(det - lo) / (hi - lo):.3f} ({det:.4g}, {how}) |"
        )


if __name__ == "__main__":
    main()
