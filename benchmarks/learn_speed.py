"""Time of one learn run on one core (issues 4 and 15): FSC-2, the paper's learner and the defaults.

Times the paper's learner (full optimisation, uniform exploration, p* = 0.5;
issue 4's target on load-unload, 200 trials: <= 20 s wall) and learn's
defaults (issue 15's target on tiger, 100 trials: <= 10 s). Prints wall and
CPU seconds (``time.process_time``: not inflated by other processes) and θ*'s
exact value, for each seed.

    python benchmarks/learn_speed.py [--problem load-unload] [--samples 200] [--seeds 0,1,2]
        [--only defaults]
    python benchmarks/learn_speed.py --problem tiger --samples 100 --seeds 0,1,2 --only defaults
        [--model-plans 25,40,60,70,80] [--model-plan-iter 300] [--model-plan-history 0]

A first run of 30 trials (past the first planned challenger) loads every cached
kernel before the clock starts: a run's steady cost, not the first import's.
"""

from __future__ import annotations

import argparse
import time

from threadpoolctl import threadpool_limits

import scarce
from scarce.cli._app import plan_trials


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="load-unload")
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--seeds", default="0", help="comma-separated")
    parser.add_argument("--only", choices=("paper", "defaults"), default=None)
    parser.add_argument(
        "--model-plans", type=plan_trials, default=None, help="the defaults with these plans"
    )
    parser.add_argument(
        "--model-plan-iter", type=int, default=None, help="and these EM steps per plan fit start"
    )
    parser.add_argument(
        "--model-plan-history",
        type=int,
        default=None,
        help="and the plan fits' starts (0: the control's random ones)",
    )
    args = parser.parse_args(argv)
    env = scarce.make(args.problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    paper = scarce.LearnConfig(algorithm="proxy", explore="uniform", p_star=0.5, gate=0.0)
    configs = {
        "paper": paper,
        "defaults": scarce.LearnConfig(
            model_plans=args.model_plans,
            model_plan_iter=args.model_plan_iter,
            model_plan_history=args.model_plan_history,
        ),
    }
    with threadpool_limits(1):
        for name, config in configs.items():
            if args.only not in (None, name):
                continue
            scarce.learn(env, policy, 30, config, seed=0)  # load every kernel first
            for seed in (int(s) for s in args.seeds.split(",")):
                t0, c0 = time.perf_counter(), time.process_time()
                result = scarce.learn(env, policy, args.samples, config, seed=seed)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                print(
                    f"learn {args.problem} FSC-2, {name}, {args.samples} trials, seed {seed}: "
                    f"{wall:.1f} s wall, {cpu:.1f} s CPU; exact value of θ* = "
                    f"{result.exact_value:.3f}"
                )


if __name__ == "__main__":
    main()
