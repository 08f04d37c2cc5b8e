"""Wall time of one learn run (issue 4): load-unload, FSC-2, 200 trials, one core.

Times the paper's learner (full optimisation, uniform exploration, p* = 0.5;
issue 4's target: <= 20 s) and learn's defaults (proxy-gradient, pdwis-dr).

    python benchmarks/learn_speed.py [--samples 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import scarce


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = scarce.make("load-unload")
    policy = scarce.FiniteStateController(5, 2, 2)
    paper = scarce.LearnConfig(algorithm="proxy", explore="uniform", p_star=0.5, gate=0.0)
    for name, config in (("paper's", paper), ("defaults", scarce.LearnConfig())):
        scarce.learn(env, policy, 3, config, seed=args.seed)  # compile the kernels first
        t0 = time.perf_counter()
        result = scarce.learn(env, policy, args.samples, config, seed=args.seed)
        seconds = time.perf_counter() - t0
        print(
            f"learn load-unload FSC-2, {name}, {args.samples} trials, seed {args.seed}: "
            f"{seconds:.1f} s (target <= 20 s); exact value of θ* = {result.exact_value:.3f}"
        )


if __name__ == "__main__":
    main()
