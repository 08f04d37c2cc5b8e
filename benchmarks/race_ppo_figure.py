"""The race's learner against recurrent PPO in one figure: mean score per trial / episode.

Reads finished races (``race.json``, as ``benchmarks/race.py`` writes them): the
learner's mean curves of one configuration from ``--race`` (and, drawn after them,
from each ``--long`` race, e.g. a 300-trial rerun of the problems that resist), and
the recurrent-PPO curves stored in each ``--ppo LABEL=DIR``'s ``race.json``.

    python benchmarks/race_ppo_figure.py --race docs/figures/race \\
        --config proxy-gradient-dr-init-s12-test-b2-fb-sr-ret-plan-fit10-p70-80-ph2 \\
        --long docs/figures/race300-hist \\
        --ppo "PPO, lr 3e-4=docs/figures/race" --ppo "PPO, lr 1e-3=docs/figures/race-ppo-lr" \\
        --out docs/figures/race-ppo-lr/scarce-vs-ppo.png
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from scarce.experiments import plots
from scarce.experiments.race import PAIRED_SUFFIX, labelled_ppo, read_race


def _curves(doc: dict[str, Any], config: str) -> dict[str, np.ndarray]:
    """The mean score curve of ``config`` (with or without the paired suffix) per problem."""
    return {
        ln["problem"]: np.asarray(ln["mean_curve"], dtype=float)
        for ln in doc["lines"]
        if ln["config"] in (config, config + PAIRED_SUFFIX)
    }


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--race", type=Path, required=True, help="the learner's race folder")
    parser.add_argument("--config", required=True, help="the learner's configuration")
    parser.add_argument(
        "--long", type=Path, action="append", default=[], help="a longer race of the same row"
    )
    parser.add_argument(
        "--ppo",
        action="append",
        default=[],
        metavar="LABEL=DIR",
        help="a race folder whose race.json holds PPO curves, and its legend label",
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    try:
        doc = read_race(args.race)
        longer = [read_race(folder) for folder in args.long]
        found = [labelled_ppo(item) for item in args.ppo]
    except (FileNotFoundError, ValueError) as error:
        parser.error(str(error))
    first = _curves(doc, args.config)
    if not first:
        have = sorted({ln["config"] for ln in doc["lines"]})
        parser.error(f"{args.race}/race.json has no lines of {args.config!r}; it has {have}")
    learner: dict[str, list[np.ndarray]] = {p: [c] for p, c in first.items()}
    for other in longer:
        for problem, curve in _curves(other, args.config).items():
            learner.setdefault(problem, []).append(curve)
    ppo: dict[str, Any] = dict(found)
    scale = {p: (s["uniform"], s["optimum"]) for p, s in doc["scales"].items()}
    out: Path = plots.plot_race_ppo(args.out, learner, ppo, scale)
    print(out)
    return out


if __name__ == "__main__":
    main()
