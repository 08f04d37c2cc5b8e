"""Sample-efficiency race (issue 8): trials to 90 % of the exact optimum, per problem and strategy.

Problems: load-unload and five shipped benchmarks (tiger, shuttle, cheese, 4x3,
loadunload), FSC-2 controllers. Configurations:
:data:`scarce.experiments.race.CONFIGS` (the paper's; REINFORCE; local, rows, coordinate,
mixture and schedule exploration; the LCB optimiser). The exact value of θ*
is recorded after every trial and scored 0 (uniform controller) .. 1
(:func:`scarce.exact_optimum`). Prints a Markdown table and writes
``OUT/race.md``, ``OUT/race.png``, ``OUT/results.csv`` and ``OUT/race.json``.
Resumable: rerunning the same command skips finished runs; ``--from-json``
redoes the tables and figure of a finished race from ``OUT/race.json`` alone
(recurrent-PPO curves come from ``OUT/ppo/``, trained only where missing).

    python benchmarks/race.py [--seeds 20] [--trials 100] [--pomdp-trials 300]
                              [--base-seed 0] [--jobs 2] [--out DIR]

Settings are chosen on one seed set (``--base-seed 0``) and reported on another
(``--base-seed 1``): the runs of different base seeds are independent.
``--paired`` rows (``CONFIG+crn``) meet common random numbers: run *r* of every
paired row on a problem starts from the same learner seed and sees the same
noise at every trial, so two paired rows differ by their configurations alone
(an unpaired row's streams follow its name: two of them differ by ±0.03 a problem
on twenty seeds from the streams alone).
Besides the score, the table gives the fraction of the gap from the best
memoryless (reactive) policy to the optimum that θ* closes.
        [--problems load-unload,tiger.95] [--configs paper,rows]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scarce.experiments import plots
from scarce.experiments.race import (
    CONFIGS,
    DEFAULTS_ROW,
    PAIRED_SUFFIX,
    Problem,
    RaceLine,
    Scale,
    analyse,
    default_problems,
    format_table,
    paired_table,
    ppo_comparison,
    race_series,
    scales,
)
from scarce.experiments.sweep import run_sweep

T = TypeVar("T")


def _select(
    parser: argparse.ArgumentParser, kind: str, text: str, named: dict[str, T]
) -> tuple[T, ...]:
    """The items named in the comma-separated ``text`` (all if empty); unknown names fail."""
    if not text:
        return tuple(named.values())
    unknown = set(text.split(",")) - set(named)
    if unknown:
        parser.error(f"unknown {kind} {sorted(unknown)}")
    return tuple(item for name, item in named.items() if name in text.split(","))


def run_ppo(problems: tuple[Problem, ...], args: argparse.Namespace) -> dict[str, list]:
    """Recurrent-PPO curves per problem and seed, in parallel; each cached as a JSON file."""
    from joblib import Parallel, delayed

    from scarce.experiments.baselines import ppo_fingerprint, recurrent_ppo_curve

    folder = args.out / "ppo"
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(p.env, s) for p in problems for s in range(args.ppo_seeds)]

    def one(env: str, seed: int) -> list:
        settings: dict[str, int | float] = {
            "seed": seed + 1000 * args.base_seed,
            "episodes": args.ppo_episodes,
            "every": args.ppo_every,
        }
        if args.ppo_lr is not None:  # only when given: the default's cached curves keep their keys
            settings["learning_rate"] = args.ppo_lr
        # keyed by everything the curve depends on: settings and package versions
        key = ppo_fingerprint(env_name=env, **settings)
        path = folder / f"{env}-{settings['seed']}-{args.ppo_episodes}-{key}.json"
        if path.exists():
            return json.loads(path.read_text())
        points = recurrent_ppo_curve(env, **settings)  # type: ignore[arg-type]
        curve = [[p.episodes, p.value] for p in points]
        path.write_text(json.dumps(curve) + "\n")
        return curve

    curves = Parallel(n_jobs=args.jobs)(delayed(one)(env, s) for env, s in jobs)
    out: dict[str, list] = {}
    for (env, _), curve in zip(jobs, curves, strict=True):
        out.setdefault(env, []).append(curve)
    return out


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--trials", type=int, default=100, help="trials on load-unload")
    parser.add_argument(
        "--pomdp-trials", type=int, default=300, help="trials on the shipped .POMDP benchmarks"
    )
    parser.add_argument(
        "--base-seed",
        type=int,
        default=0,
        help="seed set: choose settings on one (e.g. 0), report on another (e.g. 1)",
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--plan-restarts", type=int, default=30, help="random starts of the exact optima (scales)"
    )
    parser.add_argument("--backend", default="loky")
    parser.add_argument("--out", type=Path, default=Path("results/race"))
    parser.add_argument(
        "--problems",
        default="",
        help="comma-separated labels (default: all; with --from-json: the lines kept)",
    )
    parser.add_argument(
        "--configs",
        default="",
        help="comma-separated names (default: all; with --from-json: the lines kept, a name "
        "without +crn keeps its paired line too)",
    )
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument(
        "--paired",
        action="store_true",
        help="common random numbers: every configuration's run r on a problem meets the same "
        "noise at every trial (rows named CONFIG+crn), so rows differ by their "
        "configurations, not their streams",
    )
    parser.add_argument(
        "--ppo-seeds", type=int, default=0, help="recurrent-PPO seeds per problem (0: no baseline)"
    )
    parser.add_argument("--ppo-episodes", type=int, default=1000)
    parser.add_argument(
        "--ppo-every", type=int, default=50, help="episodes between PPO checkpoints"
    )
    parser.add_argument(
        "--ppo-lr",
        type=float,
        default=None,
        help="recurrent PPO's learning rate (default: sb3's 3e-4, the issue's baseline)",
    )
    parser.add_argument(
        "--from-json",
        action="store_true",
        help="no runs: redo the tables, the PPO comparison (training only uncached curves) "
        "and the figure from OUT/race.json",
    )
    parser.add_argument(
        "--merge",
        type=Path,
        default=None,
        help="with --from-json: first add the lines of DIR/race.json (a race of other "
        "configurations on the same seeds), replacing any of the same problem and configuration",
    )
    args = parser.parse_args(argv)
    if args.merge is not None and not args.from_json:
        parser.error("--merge goes with --from-json")
    if args.from_json:
        return rerender(args)
    all_problems = {p.label: p for p in default_problems()}
    problems = _select(parser, "problems", args.problems, all_problems)
    configs = _select(parser, "configurations", args.configs, {c.name: c for c in CONFIGS})
    t0 = time.perf_counter()
    scale = scales(problems, cache=args.out / "scales.json", restarts=args.plan_restarts)
    t_plan = time.perf_counter() - t0
    series = race_series(problems, configs, args.trials, args.pomdp_trials, args.paired)
    progress = Progress(
        TextColumn("[bold]race[/]"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with progress:
        task = progress.add_task("race", total=len(series) * args.seeds)
        result = run_sweep(
            series,
            args.seeds,
            args.out,
            base_seed=args.base_seed,
            jobs=args.jobs,
            backend=args.backend,
            on_run=lambda done, total: progress.update(task, completed=done),
        )
    seconds = time.perf_counter() - t0
    lines = analyse(result.rows, scale)
    suffix = PAIRED_SUFFIX if args.paired else ""
    order = {c.name + suffix: k for k, c in enumerate(configs)}
    labels = [p.label for p in problems]
    lines.sort(key=lambda ln: (labels.index(ln.problem), order[ln.config]))
    table = format_table(lines, scale)
    if args.paired and len(configs) > 1:  # the same runs' noise: differences per run
        table += "\n\n" + paired_table(result.rows, scale, configs[0].name + suffix)
    print(table)
    print(
        f"\n{len(series) * args.seeds} runs ({result.ran} now) in {seconds:.0f} s "
        f"(planning {t_plan:.0f} s), {args.jobs} jobs"
    )
    ppo = run_ppo(problems, args) if args.ppo_seeds else {}
    if ppo:
        comparison = ppo_comparison(lines, scale, ppo)
        print("\n" + comparison)
        table += "\n\n" + comparison
    (args.out / "race.md").write_text(table + "\n")
    doc = {
        "seeds": args.seeds,
        "base_seed": args.base_seed,
        "trials": args.trials,
        "pomdp_trials": args.pomdp_trials,
        "jobs": args.jobs,
        "seconds": seconds,
        "scales": {k: v._asdict() for k, v in scale.items()},
        "ppo": ppo,
        "lines": [{**ln._asdict(), "mean_curve": ln.mean_curve.round(4).tolist()} for ln in lines],
    }
    (args.out / "race.json").write_text(json.dumps(doc, indent=1) + "\n")
    if not args.no_plot:
        plots.plot_race(args.out / "race.png", lines, highlight=DEFAULTS_ROW)
    return table


def _same_scale(a: dict[str, float], b: dict[str, float]) -> bool:
    """The same yardsticks to a relative 1e-6 (NaN, not computed, equal to NaN)."""
    return a.keys() == b.keys() and all(
        bool(np.isclose(a[k], b[k], rtol=1e-6, equal_nan=True)) for k in a
    )


def merged_lines(doc: dict[str, Any], other: dict[str, Any]) -> list[dict[str, Any]]:
    """``doc``'s race lines with ``other``'s added (same seeds, trials and scales, to 1e-6,
    required);
    a line of ``other`` replaces ``doc``'s of the same problem and configuration."""
    for key in ("seeds", "base_seed", "trials", "pomdp_trials"):
        if doc[key] != other[key]:
            raise SystemExit(f"cannot merge: {key} is {other[key]} there, {doc[key]} here")
    for name, sc in other["scales"].items():
        # recomputed on another machine the optima agree to rounding, not to the last bit
        if name in doc["scales"] and not _same_scale(doc["scales"][name], sc):
            raise SystemExit(f"cannot merge: the scales of {name} differ")
    new = {(ln["problem"], ln["config"]): ln for ln in other["lines"]}
    kept = [ln for ln in doc["lines"] if (ln["problem"], ln["config"]) not in new]
    problems = list(dict.fromkeys(ln["problem"] for ln in doc["lines"]))
    lines = kept + list(new.values())
    lines.sort(key=lambda ln: problems.index(ln["problem"]) if ln["problem"] in problems else 99)
    return lines


def kept_lines(lines: list[dict[str, Any]], problems: str, configs: str) -> list[dict[str, Any]]:
    """The race lines of the comma-separated ``problems`` and ``configs`` (all where empty);
    a configuration named without :data:`PAIRED_SUFFIX` keeps its paired line too."""
    wanted = {
        "problems": set(problems.split(",")) - {""},
        "configurations": set(configs.split(",")) - {""},
    }
    have = {
        "problems": {ln["problem"] for ln in lines},
        "configurations": {ln["config"].removesuffix(PAIRED_SUFFIX) for ln in lines}
        | {ln["config"] for ln in lines},
    }
    for kind, names in wanted.items():
        if names - have[kind]:
            raise SystemExit(f"race.json has no lines of the {kind} {sorted(names - have[kind])}")
    return [
        ln
        for ln in lines
        if (not wanted["problems"] or ln["problem"] in wanted["problems"])
        and (
            not wanted["configurations"]
            or {ln["config"], ln["config"].removesuffix(PAIRED_SUFFIX)} & wanted["configurations"]
        )
    ]


def rerender(args: argparse.Namespace) -> str:
    """``--from-json``: the tables, PPO comparison and figure of a finished race, again."""
    doc = json.loads((args.out / "race.json").read_text())
    if doc["base_seed"] != args.base_seed:
        raise SystemExit(
            f"{args.out}/race.json is of --base-seed {doc['base_seed']}, not {args.base_seed}: "
            "the PPO seeds follow the base seed"
        )
    if args.merge is not None:
        doc["lines"] = merged_lines(doc, json.loads((args.merge / "race.json").read_text()))
    doc["lines"] = kept_lines(doc["lines"], args.problems, args.configs)
    scale = {k: Scale(**v) for k, v in doc["scales"].items()}
    lines = [
        RaceLine(**{**ln, "mean_curve": np.asarray(ln["mean_curve"], dtype=float)})
        for ln in doc["lines"]
    ]
    table = format_table(lines, scale)
    labels = list(dict.fromkeys(ln.problem for ln in lines))
    known = {p.label: p for p in default_problems()}
    ppo = run_ppo(tuple(known[name] for name in labels), args) if args.ppo_seeds else {}
    if ppo:
        table += "\n\n" + ppo_comparison(lines, scale, ppo)
    print(table)
    (args.out / "race.md").write_text(table + "\n")
    doc["ppo"] = ppo
    doc.pop("ppo_rerun", None)
    (args.out / "race.json").write_text(json.dumps(doc, indent=1) + "\n")
    if not args.no_plot:
        plots.plot_race(args.out / "race.png", lines, highlight=DEFAULTS_ROW)
    return table


if __name__ == "__main__":
    main()
