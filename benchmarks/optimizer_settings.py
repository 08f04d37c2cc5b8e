"""CPU time and learning curve of FullOptimizer settings, with common seeds (issue 5).

The paper's configuration on load-unload (uniform exploration, p* = 0.5, WIS);
every variant runs the same seeds, so differences are the settings' own.
Prints CPU seconds per run (``time.process_time``: not inflated by other
processes or by hypervisor steal) and the mean exact value of θ* at 50, 100
and the last trial, ± its standard error over seeds.

    python benchmarks/optimizer_settings.py --memory 2 --seeds 24 --first-seed 124 \\
        --variant r2:2:1e-8 --variant r2-tol1e-4:2:1e-4 [--trials 300] [--jobs 2]

A variant is ``NAME:RESTARTS:TOL``.
"""

from __future__ import annotations

import argparse
import time
from typing import NamedTuple

import numpy as np
from joblib import Parallel, delayed


class Variant(NamedTuple):
    name: str
    restarts: int
    tol: float


def parse_variant(text: str) -> Variant:
    """``NAME:RESTARTS:TOL`` → :class:`Variant`."""
    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"variant must be NAME:RESTARTS:TOL, got {text!r}")
    return Variant(parts[0], int(parts[1]), float(parts[2]))


def run(variant: Variant, memory: int, trials: int, seed: int) -> tuple[float, np.ndarray]:
    """CPU seconds and the exact-value curve of one learn run."""
    from threadpoolctl import threadpool_limits

    import scarce
    from scarce.learning import FullOptimizer

    with threadpool_limits(1):
        t0 = time.process_time()
        result = scarce.learn(
            scarce.make("load-unload"),
            scarce.FiniteStateController(5, 2, memory),
            trials,
            seed=seed,
            algorithm="proxy",
            explore="uniform",
            p_star=0.5,
            optimize=FullOptimizer(restarts=variant.restarts, tol=variant.tol),
        )
        return time.process_time() - t0, result.curve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variant", type=parse_variant, action="append", required=True)
    parser.add_argument("--memory", type=int, default=2)
    parser.add_argument("--trials", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=24)
    parser.add_argument("--first-seed", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    tasks = [(v, s) for s in seeds for v in args.variant]
    out = Parallel(n_jobs=args.jobs)(delayed(run)(v, args.memory, args.trials, s) for v, s in tasks)
    marks = [n for n in (50, 100) if n < args.trials] + [args.trials]
    print(f"FSC-{args.memory}, {args.trials} trials, seeds {seeds.start}..{seeds.stop - 1}")
    for v in args.variant:
        mine = [o for (w, _), o in zip(tasks, out, strict=True) if w == v]
        cpu = np.mean([c for c, _ in mine])
        curves = np.array([curve for _, curve in mine])
        cols = []
        for n in marks:
            x = curves[:, n - 1]
            cols.append(f"V@{n} {x.mean():.2f} ± {x.std(ddof=1) / np.sqrt(len(x)):.2f}")
        print(f"{v.name:14s} cpu {cpu:5.1f} s/run  " + "  ".join(cols))


if __name__ == "__main__":
    main()
