"""Wall time of one learn run (issue 4): load-unload, FSC-2, p* = 0.5, 200 trials, one core.

Target: <= 20 s.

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
    scarce.learn(env, policy, 3, seed=args.seed)  # compile the kernels first
    t0 = time.perf_counter()
    result = scarce.learn(env, policy, args.samples, seed=args.seed)
    seconds = time.perf_counter() - t0
    print(
        f"learn load-unload FSC-2, {args.samples} trials, seed {args.seed}: {seconds:.1f} s "
        f"(target <= 20 s); exact value of θ* = {result.exact_value:.3f}"
    )


if __name__ == "__main__":
    main()
