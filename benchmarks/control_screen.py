"""Screen pdwis-dr's control variate in learn's defaults (issue 15), on the *tuning* seeds.

Each run is ``scarce.learn`` (``proxy-gradient``, ``pdwis-dr``, lr 0.15) with an
FSC-2, seeded ``SeedSequence(k, spawn_key=(7,))`` as ``benchmarks/tuning.py``,
with one control variate:

* ``table`` — Q̂(o, a), the stored returns-to-go per observation and action,
  weight ½ (the default before this screen);
* ``model:S`` (``model:S:W`` for weight W, default 1) — a POMDP of S hidden
  states fitted to the trials by EM (:class:`scarce.ModelControl`; ``model:8``
  is learn's default now, ``control="model"``);
* ``true`` (``true:W``) — the problem's own model (``ModelControl(model=truth)``):
  not a learner (it knows the dynamics), the ceiling of what a fitted model
  can give this estimator.

Prints per problem the mean score (0 uniform, 1 the FSC-2 optimum) after the
last trial, the 8-problem mean at 25, 50 and the end, the per-seed paired
difference against the first control, collapses (below 0.5 after passing
0.9) and the seconds per run.

    python benchmarks/control_screen.py [--controls table,model:8,true] [--seeds 8]
        [--first-seed 0] [--trials 100] [--problems load-unload,tiger]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

import scarce
from scarce.envs.registry import model_of
from scarce.experiments.race import default_problems
from scarce.learning.optimize import Optimize
from scarce.proxy import Estimate, Proxy

SCALES = Path(__file__).resolve().parents[1] / "docs" / "figures" / "race" / "scales.json"


class WithControl:
    """``optimize`` that gives the proxy ``control`` first (a known model, which learn's
    options cannot name), then steps as ``inner``."""

    def __init__(self, inner: Optimize, control: scarce.ModelControl) -> None:
        self.inner, self.control = inner, control

    def reset(self) -> None:
        self.inner.reset()  # type: ignore[attr-defined]

    def __call__(
        self, proxy: Proxy, theta_star: np.ndarray, i: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, Estimate]:
        if proxy.control is not self.control:
            proxy.control = self.control
        return self.inner(proxy, theta_star, i, rng)


def run(problem: str, control: str, seed: int, trials: int) -> tuple[np.ndarray, float]:
    """Scores after each trial, shape ``(trials,)``, and the run's seconds."""
    env = scarce.make(problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)  # type: ignore[attr-defined]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    kind, *args = control.split(":")
    config = scarce.LearnConfig(exact_every=1, control="table")
    routines = config.routines(policy)
    optimize: Optimize = routines.optimize
    if kind == "model":
        states = int(args[0]) if args else 8
        weight = float(args[1]) if len(args) > 1 else 1.0
        optimize = WithControl(optimize, scarce.ModelControl(states=states, weight=weight))
    elif kind == "true":
        truth = model_of(env)
        weight = float(args[0]) if args else 1.0
        optimize = WithControl(optimize, scarce.ModelControl(weight=weight, model=truth))
    elif kind != "table":
        raise SystemExit(f"unknown control {control!r}: table, model:S[:W] or true[:W]")
    t0 = time.perf_counter()
    res = scarce.learn(env, policy, trials, config, seed=rng, optimize=optimize)
    seconds = time.perf_counter() - t0
    scales = {k.split("|")[0]: v for k, v in json.loads(SCALES.read_text()).items()}
    lo, hi = scales[problem][:2]
    return (res.curve - lo) / (hi - lo), seconds


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controls", default="table,model:8,true")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--problems", default=",".join(p.env for p in default_problems()))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    controls, problems = args.controls.split(","), args.problems.split(",")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(p, c, k) for c in controls for p in problems for k in seeds]
    out = Parallel(n_jobs=args.jobs)(delayed(run)(p, c, k, args.trials) for p, c, k in jobs)
    curves: dict[tuple[str, str], list[np.ndarray]] = {}
    secs: dict[str, list[float]] = {}
    for (p, c, _), (curve, s) in zip(jobs, out, strict=True):
        curves.setdefault((c, p), []).append(curve)
        secs.setdefault(c, []).append(s)
    print(f"tuning seeds {seeds.start}..{seeds.stop - 1}, {args.trials} trials")
    marks = [m for m in (25, 50) if m < args.trials]
    head = ["control", *problems, "mean", *(f"@{m}" for m in marks), "paired", "collapses", "s/run"]
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    first = None
    for c in controls:
        score = np.array([curves[(c, p)] for p in problems])  # (P, seeds, trials)
        per_seed = score[:, :, -1].mean(axis=0)
        paired = ""
        if first is None:
            first = per_seed
        else:
            d = per_seed - first
            paired = f"{d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)):.3f}"
        passed = np.maximum.accumulate(score, axis=2) >= 0.9
        collapses = int(np.any(passed & (score < 0.5), axis=2).sum())
        cells = [f"{x:.2f}" for x in score[:, :, -1].mean(axis=1)]
        cells += [f"{score[:, :, -1].mean():.3f}"]
        cells += [f"{score[:, :, m - 1].mean():.3f}" for m in marks]
        cells += [paired, str(collapses), f"{np.mean(secs[c]):.1f}"]
        print(f"| {c} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
