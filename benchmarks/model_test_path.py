"""Along learn's own path: how good is the fitted model's gradient, and how often is it taken?

At every Adam step of a ``learn`` run with the model's test (``model_test``), the
cosine to the *exact* gradient in the true model of the fitted model's gradient
and of the estimate's (``pdwis-dr`` over every stored trial), and which step was
taken: the model's, confirmed by the test; the model's, by ``model_fallback``; or
the estimate's. Printed as means over the steps of each phase of the run (trials
1–30, 31–70, 71–100 by default) for each problem and tuning seed
(``SeedSequence(k, spawn_key=(7,))``, as ``benchmarks/tuning.py``). Where the
model's cosine is high and the estimate's low while the test rarely confirms, the
test lacks power (issue 15: what ``model_fallback`` answers).

    python benchmarks/model_test_path.py [--problems 4x3,network] [--seeds 0,1]
        [--trials 100] [--model-fallback 0]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple, cast

import numpy as np

import scarce
from scarce._types import FloatArray
from scarce.envs.model import TabularPOMDP
from scarce.envs.registry import model_of
from scarce.learning import AdamStep, StallExplore, StallRestart, fitted_model_gradient
from scarce.planning import exact_value_and_gradient

PHASES = ((0, 30), (30, 70), (70, 100))


class Step(NamedTuple):
    """One Adam step: the trials behind it, the two cosines, the model's share taken."""

    trials: int
    cos_model: float
    cos_estimate: float
    share: float


def _cos(a: FloatArray, b: FloatArray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b) / (na * nb) if na > 0 and nb > 0 else float("nan")


@dataclass
class _Recording(AdamStep):
    """:class:`AdamStep` that records each tested step against the true model's gradient."""

    truth: TabularPOMDP | None = field(default=None, repr=False, compare=False)
    record: list[Step] = field(default_factory=list, repr=False, compare=False)

    def _tested_gradient(
        self, proxy: scarce.Proxy, theta: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        g = super()._tested_gradient(proxy, theta, rng)
        assert self.truth is not None
        horizon = int(proxy.experience.lengths.max())
        exact = exact_value_and_gradient(self.truth, proxy.policy, theta, horizon)[1]
        model = fitted_model_gradient(proxy, theta)
        estimate = proxy.evaluate(theta).gradient
        share = self._alphas[-1]
        self.record.append(
            Step(len(proxy.experience), _cos(model, exact), _cos(estimate, exact), share)
        )
        return g


def path(problem: str, seed: int, trials: int, fallback: float | None) -> tuple[list[Step], float]:
    """The recorded steps of one run and θ*'s final exact value."""
    env = scarce.make(problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    truth = model_of(env)
    if truth is None:
        raise SystemExit(f"{problem} has no model to take the exact gradient in")
    config = scarce.LearnConfig(exact_every=trials, model_fallback=fallback)
    routines = config.routines(policy)
    base, pick = routines.optimize, routines.pick_sample
    restart = base if isinstance(base, StallRestart) else None
    adam = base if restart is None else restart.inner
    assert isinstance(adam, AdamStep) and adam.model_test > 0
    step = _Recording(**{f.name: getattr(adam, f.name) for f in fields(AdamStep) if f.init})
    step.truth = truth
    optimize: AdamStep | StallRestart = step
    if restart is not None:  # learn's stall restarts, around the recording step
        restart = replace(restart, inner=step)
        optimize, pick = restart, StallExplore(cast(StallExplore, pick).inner, restart)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    result = scarce.learn(
        env,
        policy,
        trials,
        config,
        seed=rng,
        pick_sample=pick,
        add_data=routines.add_data,
        optimize=optimize,
    )
    assert result.exact_value is not None
    # the steps of the θ* the run ended with (a challenger adopted took its own record along)
    final = restart.inner if restart is not None else step
    assert isinstance(final, _Recording)
    return final.record, result.exact_value


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="4x3,network")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--model-fallback", type=float, default=None, help="default: learn's own")
    args = parser.parse_args(argv)
    print(f"tuning seeds SeedSequence(k, spawn_key=(7,)), {args.trials} trials")
    print(
        "| problem | seed | trials | cos(model, exact) | cos(estimate, exact) | confirmed "
        "| by the fallback | final value |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    phases = [(lo, min(hi, args.trials)) for lo, hi in PHASES if lo < args.trials]
    for problem in args.problems.split(","):
        for seed in (int(k) for k in args.seeds.split(",")):
            steps, final = path(problem, seed, args.trials, args.model_fallback)
            rows = np.array(steps, dtype=np.float64).reshape(-1, 4)
            for lo, hi in phases:
                part = rows[(rows[:, 0] > lo) & (rows[:, 0] <= hi)]
                if not len(part):
                    continue
                cm, ce = np.nanmean(part[:, 1]), np.nanmean(part[:, 2])
                confirmed, fallback = np.mean(part[:, 3] == 1.0), np.mean(part[:, 3] == 0.5)
                print(
                    f"| {problem} | {seed} | {lo + 1}–{hi} | {cm:.2f} | {ce:.2f} | "
                    f"{confirmed:.2f} | {fallback:.2f} | {final:.4g} |"
                )


if __name__ == "__main__":
    main()
