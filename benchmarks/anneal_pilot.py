"""Pilot (issue 15): does an annealed climb (or one from the uniform controller) find the
optimum's hill where a plain one does not?

Climbs the *true* model's exact value of an FSC-2 by L-BFGS-B as a plan does
(:func:`scarce.planning.climb`: logits boxed to ±3, 100 iterations, the
infinite-horizon discounted value), from ``--starts`` near-uniform controllers
(0.3 times learn's random ones, as the plans' fresh starts), once plainly and once
through ``V − λ·|θ|²`` for each λ of ``--anneal`` first, and plainly from the
uniform controller (all logits 0: its memory gradient is zero, so the climb never
learns to use the memory — why a uniform plan start was no jump). Prints each end's
race score (0: uniform, 1: the FSC-2 optimum, from ``exact_optimum`` with
``--optimum-restarts`` starts, 30) and how many ends score above 0.9, then the score
of the best controller within the plan's box (``exact_optimum(logit_bound=3)``).

    python benchmarks/anneal_pilot.py [--problems 4x3,paint,cheese] [--starts 10]
        [--anneal 0.03,0.01,0.003]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

import scarce
from scarce.envs.registry import model_of
from scarce.planning import climb


def ends(
    model: scarce.TabularPOMDP,
    policy: scarce.FiniteStateController,
    starts: list[np.ndarray],
    anneal: tuple[float, ...],
) -> np.ndarray:
    """The exact value each start's climb ends at, shape ``(len(starts),)``."""
    return np.array(
        [climb(model, policy, [x], None, 3.0, 100, anneal=anneal)[1][0] for x in starts]
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="4x3,paint,cheese")
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--anneal", default="0.03,0.01,0.003")
    parser.add_argument("--optimum-restarts", type=int, default=30, help="the score's ceiling")
    args = parser.parse_args(argv)
    anneal = tuple(float(w) for w in args.anneal.split(","))
    with threadpool_limits(1):
        for name in args.problems.split(","):
            model = model_of(scarce.make(name))
            assert model is not None
            policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
            uniform = scarce.exact_value(model, policy.probabilities(policy.uniform_params()))
            top = scarce.exact_optimum(model, policy, restarts=args.optimum_restarts, seed=0).value
            starts = [
                0.3 * policy.random_params(np.random.default_rng([j, 1]))
                for j in range(args.starts)
            ]
            flat = [policy.uniform_params()]
            for label, points, weights in (
                ("plain", starts, ()),
                (f"annealed {anneal}", starts, anneal),
                ("from the uniform controller", flat, ()),
            ):
                c0 = time.process_time()
                score = (ends(model, policy, points, weights) - uniform) / (top - uniform)
                print(
                    f"{name} {label}: {np.array2string(score, precision=2)}; "
                    f"{int(np.sum(score > 0.9))} of {len(points)} above 0.9; "
                    f"{time.process_time() - c0:.0f} s CPU"
                )
            boxed = scarce.exact_optimum(
                model, policy, restarts=args.optimum_restarts, seed=0, logit_bound=3.0
            ).value
            print(f"{name} best within ±3: {(boxed - uniform) / (top - uniform):.3f}")


if __name__ == "__main__":
    main()
