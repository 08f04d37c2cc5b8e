"""Rollout speed of the compiled sampler: steps per second on load-unload, FSC-2, one core.

Target (issue 2): >= 1 million steps/s.

    python benchmarks/rollout_speed.py [--episodes 20000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import scarce


def measure(n_episodes: int, repeats: int = 5) -> float:
    """Best steps/s over ``repeats`` runs of ``n_episodes`` 100-step trials (after warm-up)."""
    env = scarce.make("load-unload")
    policy = scarce.FiniteStateController(5, 2, 2)
    rng = np.random.default_rng(0)
    theta = policy.random_params(rng)
    scarce.rollouts(env, policy, theta, 10, rng)  # compile
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        exp = scarce.rollouts(env, policy, theta, n_episodes, rng)
        dt = time.perf_counter() - t0
        best = max(best, int(exp.lengths.sum()) / dt)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20_000)
    args = parser.parse_args()
    rate = measure(args.episodes)
    print(f"load-unload FSC-2 rollouts: {rate / 1e6:.2f} million steps/s (target >= 1.0)")


if __name__ == "__main__":
    main()
