"""Large POMDP files: parse speed and peak memory; exact values and trials on sparse models.

Targets (issue 13): parse tag, fourth and RockSample(5,6) at >= 5 MB/s in <= 500 MB
peak each; the exact value of a random FSC-2 on RockSample(5,6) in <= 2 s.

    python benchmarks/large_models.py [--repeats 3]

Time is the best of ``--repeats`` parses; peak memory is traced (``tracemalloc``,
which counts numpy buffers) in a separate parse, since tracing slows Python down.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

import scarce
from scarce.envs.registry import benchmark_path


def parse_figures(name: str, repeats: int) -> tuple[float, float, float]:
    """(best seconds, MB/s, peak MB) of :func:`scarce.read_pomdp` on a shipped file."""
    path = benchmark_path(name)
    megabytes = path.stat().st_size / 1e6
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        scarce.read_pomdp(path)
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    scarce.read_pomdp(path)
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return best, megabytes / best, peak


def exact_figures(name: str) -> tuple[float, float, float, float]:
    """(infinite-horizon value, its seconds, H-step value, its seconds) of a random FSC-2."""
    model = scarce.get_model(name)
    policy = scarce.FiniteStateController(model.n_observations, model.n_actions, 2)
    table = policy.probabilities(policy.random_params(np.random.default_rng(0)))
    scarce.exact_value(model, table, 2)  # compile the kernel
    t0 = time.perf_counter()
    v_inf = scarce.exact_value(model, table)
    t_inf = time.perf_counter() - t0
    t0 = time.perf_counter()
    v_h = scarce.exact_value(model, table, model.horizon)
    return v_inf, t_inf, v_h, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print("| file | MB | parse s | MB/s | peak MB | sparse |")
    print("|---|---:|---:|---:|---:|---|")
    for name in ("tag", "fourth", "rocksample-5-6", "mit", "hallway"):
        seconds, rate, peak = parse_figures(name, args.repeats)
        size = benchmark_path(name).stat().st_size / 1e6
        sparse = scarce.get_model(name).is_sparse
        print(f"| {name} | {size:.2f} | {seconds:.3f} | {rate:.1f} | {peak:.0f} | {sparse} |")
    print("\n| model | V∞ random FSC-2 | s | V_H | s |")
    print("|---|---:|---:|---:|---:|")
    for name in ("rocksample-5-6", "tag", "fourth"):
        v_inf, t_inf, v_h, t_h = exact_figures(name)
        print(f"| {name} | {v_inf:.4f} | {t_inf:.2f} | {v_h:.4f} | {t_h:.2f} |")


if __name__ == "__main__":
    main()
