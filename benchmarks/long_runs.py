"""Long runs in bounded memory (issue 17, part 3): cost per trial and value with a cap.

Two measurements, each in one run (ratios, not absolute times, are the point):

* ``timing``: CPU seconds per trial in blocks of ``--block`` trials of one
  run of ``--trials`` trials with ``max_trials=--cap``, against the same run
  without a cap up to ``--full-trials``. Target: the block at 4000–5000
  within 2x of the block at 400–500.
* ``value``: the exact value of θ* after ``--value-trials`` trials on each
  problem, mean ± standard error over ``--seeds`` seeds, with and without the
  cap. Target: the capped mean within the full proxy's standard error.

``--learner paper`` (default) is the paper's (uniform exploration, p* = 0.5,
WIS, no gate), as in the issue; ``--learner default`` is ``learn``'s defaults
(``proxy-gradient``) and ``--learner coordinate`` the coordinate learner with the
gate (``algorithm="proxy"``, the defaults before it).

    python benchmarks/long_runs.py timing [--trials 5000] [--cap 500] [--full-trials 1000]
        [--learner paper|default|coordinate]
    python benchmarks/long_runs.py value [--seeds 20] [--value-trials 1000] [--jobs 2]
        [--rule share|weight|policy] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed

import scarce

SETTINGS: dict[str, Any] = {
    "algorithm": "proxy",
    "explore": "uniform",
    "p_star": 0.5,
    "estimator": "wis",
    "gate": 0.0,
}
#: The learners measured: the paper's (``SETTINGS``), ``learn``'s defaults, the coordinate one.
LEARNERS: dict[str, dict[str, Any]] = {
    "paper": SETTINGS,
    "default": {},
    "coordinate": {"algorithm": "proxy"},
}


def block_times(
    problem: str, trials: int, cap: int | None, block: int, seed: int = 3, learner: str = "paper"
) -> dict[int, float]:
    """CPU seconds per trial in each block of ``block`` trials, keyed by the block's end."""
    env = scarce.make(problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    out: dict[int, float] = {}
    last = time.process_time()
    runs = scarce.iter_learn(
        env, policy, trials, seed=seed, max_trials=cap, exact_every=block, **LEARNERS[learner]
    )
    for record in runs:
        if record.i % block == 0:
            now = time.process_time()
            out[record.i] = (now - last) / block
            last = now
    return out


def final_value(
    problem: str,
    trials: int,
    cap: int | None,
    seed: int,
    rule: str = "policy",
    learner: str = "paper",
) -> float:
    """Exact value of θ* after ``trials`` trials (seed ``seed``; ``rule`` of KeepRelevant)."""
    env = scarce.make(problem)
    policy = scarce.FiniteStateController(env.observation_space.n, env.action_space.n, 2)
    keep = None if cap is None else scarce.KeepRelevant(cap, rule=rule)  # type: ignore[arg-type]
    result = scarce.learn(
        env, policy, trials, seed=seed, add_data=keep, exact_every=trials, **LEARNERS[learner]
    )
    assert result.exact_value is not None
    return result.exact_value


def cached_value(
    out: Path | None,
    problem: str,
    trials: int,
    cap: int | None,
    seed: int,
    rule: str,
    learner: str = "paper",
) -> float:
    """:func:`final_value`, read from / written to ``out`` (one JSON file per run) if given."""
    tag = "" if learner == "paper" else f"{learner}-"
    name = f"{tag}{problem}-{trials}-{'full' if cap is None else f'{rule}{cap}'}-{seed}.json"
    if out is not None and (out / name).exists():
        return float(json.loads((out / name).read_text())["value"])
    v = final_value(problem, trials, cap, seed, rule, learner)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(json.dumps({"value": v}))
    return v


def timing(args: argparse.Namespace) -> None:
    capped = block_times(args.problem, args.trials, args.cap, args.block, learner=args.learner)
    full = block_times(args.problem, args.full_trials, None, args.block, learner=args.learner)
    print(
        f"{args.problem}, CPU ms per trial by block of {args.block} (seed 3, "
        f"learner {args.learner!r})"
    )
    print("| trials | full proxy | cap " + str(args.cap) + " |")
    print("|---:|---:|---:|")
    for end in sorted(set(capped) | set(full)):
        f = f"{1000 * full[end]:.1f}" if end in full else ""
        c = f"{1000 * capped[end]:.1f}" if end in capped else ""
        print(f"| {end - args.block + 1}–{end} | {f} | {c} |")
    early = 500
    late = [c for end, c in capped.items() if end > args.trials - 1000]
    if early in capped and late:
        ratio = float(np.mean(late)) / capped[early]
        print(
            f"cap {args.cap}: trials {max(args.trials - 999, 1)}–{args.trials} / trials 401–500 = "
            f"{ratio:.2f} (target: at most 2)"
        )


def value(args: argparse.Namespace) -> None:
    seeds = range(args.base_seed, args.base_seed + args.seeds)
    print(
        f"exact value after {args.value_trials} trials, seeds {seeds.start}–{seeds.stop - 1}, "
        f"rule {args.rule!r}, learner {args.learner!r}"
    )
    print(
        f"| problem | full proxy | cap {args.cap} | difference / se(full) "
        "| paired difference ± se |"
    )
    print("|---|---:|---:|---:|---:|")
    for problem in args.problems.split(","):
        # full and capped run of each seed side by side, so a partial (cached) run gives pairs
        jobs = [(cap, s) for s in seeds for cap in (None, args.cap)]
        values = Parallel(n_jobs=args.jobs)(
            delayed(cached_value)(
                args.out, problem, args.value_trials, cap, s, args.rule, args.learner
            )
            for cap, s in jobs
        )
        full = np.array(values[0::2])
        capped = np.array(values[1::2])
        se = full.std(ddof=1) / np.sqrt(len(full))
        se_c = capped.std(ddof=1) / np.sqrt(len(capped))
        diff = (capped.mean() - full.mean()) / se if se > 0 else float("nan")
        paired = capped - full
        se_p = paired.std(ddof=1) / np.sqrt(len(paired))
        print(
            f"| {problem} | {full.mean():.3f} ± {se:.3f} | {capped.mean():.3f} ± {se_c:.3f} "
            f"| {diff:+.2f} | {paired.mean():+.3f} ± {se_p:.3f} |"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("timing", "value"))
    parser.add_argument("--problem", default="load-unload")
    parser.add_argument("--problems", default="load-unload,tiger")
    parser.add_argument("--trials", type=int, default=5000)
    parser.add_argument("--full-trials", type=int, default=1000)
    parser.add_argument("--block", type=int, default=100)
    parser.add_argument("--cap", type=int, default=500)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--base-seed", type=int, default=100)
    parser.add_argument("--value-trials", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rule", choices=("share", "weight", "policy"), default="policy")
    parser.add_argument("--learner", choices=tuple(LEARNERS), default="paper")
    parser.add_argument("--out", type=Path, default=None, help="cache one JSON per run here")
    args = parser.parse_args(argv)
    (timing if args.what == "timing" else value)(args)


if __name__ == "__main__":
    main()
