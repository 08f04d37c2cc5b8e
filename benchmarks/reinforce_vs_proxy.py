"""REINFORCE vs the proxy on load-unload with an FSC-2 (issue 4; paper §5.2, Figure 5).

Runs the proxy (p* = 0.5, WIS, full optimisation) for ``--proxy-trials`` trials and
REINFORCE (running-mean baseline) for ``--reinforce-trials`` trials at each step
size of a small grid, over the same seeds, and prints the mean exact value of
θ* at checkpoints side by side. It then reports how many trials the best
REINFORCE step size needs to reach the proxy's mean at 150 trials (the claim:
at least 10x as many).

    python benchmarks/reinforce_vs_proxy.py [--seeds 10] [--reinforce-trials 3000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import scarce


def curves(algorithm: str, n: int, seeds: int, every: int, **kwargs: float) -> np.ndarray:
    """Exact values of θ* every ``every`` trials, shape (seeds, n // every)."""
    env = scarce.make("load-unload")
    policy = scarce.FiniteStateController(5, 2, 2)
    out = []
    for seed in range(seeds):
        result = scarce.learn(
            env, policy, n, algorithm=algorithm, seed=seed, exact_every=every, **kwargs
        )  # type: ignore[arg-type]
        out.append(result.curve[every - 1 :: every])
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--proxy-trials", type=int, default=150)
    parser.add_argument("--reinforce-trials", type=int, default=3000)
    parser.add_argument("--lr-grid", type=str, default="0.01,0.03,0.1,0.3")
    args = parser.parse_args()
    every = 10
    t0 = time.perf_counter()
    proxy = curves("proxy", args.proxy_trials, args.seeds, every)
    t_proxy = time.perf_counter() - t0
    target = proxy[:, -1].mean()
    rows = {}
    for lr in (float(x) for x in args.lr_grid.split(",")):
        t0 = time.perf_counter()
        rows[lr] = curves("reinforce", args.reinforce_trials, args.seeds, every, lr=lr)
        print(f"REINFORCE lr={lr:g}: {time.perf_counter() - t0:.0f} s", flush=True)
    best_lr = max(rows, key=lambda lr: rows[lr].mean(axis=0)[-1])
    best = rows[best_lr].mean(axis=0)

    print(f"\nmean exact value of θ* over {args.seeds} seeds (proxy: {t_proxy:.0f} s)")
    print(f"{'trials':>7} {'proxy':>8} " + " ".join(f"{'lr=' + format(lr, 'g'):>9}" for lr in rows))
    checkpoints = [10, 25, 50, 100, 150, 300, 500, 1000, 1500, 2000, 3000, 5000, 10000]
    for n in checkpoints:
        if n > args.reinforce_trials:
            break
        k = n // every - 1
        p = f"{proxy[:, k].mean():8.3f}" if n <= args.proxy_trials else f"{'':>8}"
        r = " ".join(f"{rows[lr][:, k].mean():9.3f}" for lr in rows)
        print(f"{n:>7} {p} {r}")
    reached = np.flatnonzero(best >= target)
    need = (reached[0] + 1) * every if reached.size else None
    print(f"\nproxy mean at {args.proxy_trials} trials: {target:.3f}")
    if need is None:
        print(
            f"best REINFORCE (lr={best_lr:g}) does not reach it within {args.reinforce_trials} "
            f"trials: > {args.reinforce_trials / args.proxy_trials:.0f}x as many (claim: >= 10x)"
        )
    else:
        print(
            f"best REINFORCE (lr={best_lr:g}) reaches it after {need} trials: "
            f"{need / args.proxy_trials:.1f}x as many (claim: >= 10x)"
        )


if __name__ == "__main__":
    main()
