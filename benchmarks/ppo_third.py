"""Issue 15's third-of-PPO check: does the learner need at most a third of PPO's episodes?

Reads finished races (``race.json``, as ``benchmarks/race.py`` writes them): the
learner's mean curves of one configuration from ``--race``, and the recurrent-PPO
curves of each ``--ppo LABEL=DIR``. Several ``--ppo`` with the same label are runs
of the same PPO seeds and settings (e.g. a rerun with finer checkpoints) and are
merged (:func:`scarce.experiments.race.merge_ppo_curves`). For each trial count of
``--trials``, the learner's mean value then, the training episodes after which each
PPO race's mean curve first reaches it, and the verdict against the faster race
(:func:`scarce.experiments.race.ppo_third`). Prints a Markdown table.

    python benchmarks/ppo_third.py --race docs/figures/race \\
        --config proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2 \\
        --ppo "PPO, lr 3e-4=docs/figures/race" --ppo "PPO, lr 1e-3=docs/figures/race-ppo-lr" \\
        [--trials 33,50,100] [--problems tiger,4x3]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from scarce.experiments.race import (
    PAIRED_SUFFIX,
    PPOCurves,
    Scale,
    labelled_ppo,
    merge_ppo_curves,
    ppo_third,
    ppo_third_table,
    read_race,
)


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--race", type=Path, required=True, help="the learner's race folder")
    parser.add_argument("--config", required=True, help="the learner's configuration")
    parser.add_argument(
        "--ppo",
        action="append",
        default=[],
        metavar="LABEL=DIR",
        help="a race folder whose race.json holds PPO curves, and its label (repeat a label "
        "to merge reruns of the same seeds)",
    )
    parser.add_argument("--trials", default="33,50,100", help="the learner's trial counts")
    parser.add_argument("--problems", default="", help="only these problems (default: all)")
    args = parser.parse_args(argv)
    try:
        trials = tuple(int(n) for n in args.trials.split(","))
    except ValueError:
        parser.error(f"--trials must be comma-separated integers, got {args.trials!r}")
    if not args.ppo:
        parser.error("give at least one --ppo LABEL=DIR")
    try:
        doc = read_race(args.race)
        found = [labelled_ppo(item) for item in args.ppo]
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    curves = {  # race.json rounds the mean curve to 4 places; its last point is "final"
        ln["problem"]: [*ln["mean_curve"][:-1], ln["final"]]
        for ln in doc["lines"]
        if ln["config"] in (args.config, args.config + PAIRED_SUFFIX)
    }
    if not curves:
        have = sorted({ln["config"] for ln in doc["lines"]})
        parser.error(f"{args.race}/race.json has no lines of {args.config!r}; it has {have}")
    runs: dict[str, list[PPOCurves]] = {}
    for label, ppo in found:
        runs.setdefault(label, []).append(ppo)
    races = {label: merge_ppo_curves(*found) for label, found in runs.items()}
    wanted = [p for p in args.problems.split(",") if p] or list(curves)
    missing = [p for p in wanted if p not in curves or any(p not in r for r in races.values())]
    if missing:
        parser.error(f"no learner's curve or no PPO curves of {missing}")
    checks = [
        ppo_third(p, curves[p], Scale(**doc["scales"][p]), list(races.values()), trials)
        for p in wanted
    ]
    table = ppo_third_table(checks, list(races))
    print(table)
    return table


if __name__ == "__main__":
    main()
