"""``scarce new``, ``ask``, ``tell`` and ``best``: a study driven from outside Python.

A person or a script runs each trial on the real system: ``scarce ask STUDY``
writes the policy to try (a saved-policy file) and prints its id; ``scarce
tell STUDY ID EPISODE`` hands back what happened; ``scarce best STUDY`` shows
θ*. Every command resumes the study from its log (see
:mod:`scarce.learning.storage`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.table import Table

import scarce
from scarce.cli._app import app, choice, console, friendly_errors
from scarce.envs.registry import env_sizes, model_of
from scarce.experience import Episode
from scarce.learning import (
    ALGORITHMS,
    DEFAULT_EXPLORE,
    EXPLORERS,
    LEARN_ESTIMATORS,
    LearnConfig,
    Learner,
)
from scarce.learning.config import DEFAULT_ALGORITHM
from scarce.learning.storage import TrialLog
from scarce.policies import parse_policy
from scarce.policy_io import save_policy

STUDY = typer.Argument(..., metavar="STUDY", help="The study folder.")


@app.command("new")
@friendly_errors
def new_cmd(
    study: Path = STUDY,
    env_name: str | None = typer.Option(
        None, "--env", help="Take sizes and discount from a built-in environment."
    ),
    n_obs: int | None = typer.Option(None, "--obs", help="Number of observations (no --env)."),
    n_actions: int | None = typer.Option(None, "--actions", help="Number of actions (no --env)."),
    discount: float | None = typer.Option(None, "--discount", help="Discount (default 1)."),
    policy_spec: str = typer.Option("fsc:2", "--policy", help="reactive or fsc:M."),
    algorithm: str = typer.Option(
        DEFAULT_ALGORITHM, "--algorithm", help=f"{', '.join(ALGORITHMS)}."
    ),
    estimator: str | None = typer.Option(
        None,
        "--estimator",
        help=f"{', '.join(LEARN_ESTIMATORS)} (default: the algorithm's own).",
    ),
    lr: float | None = typer.Option(None, "--lr", help="Step size (default: the algorithm's)."),
    explore: str = typer.Option(
        DEFAULT_EXPLORE, "--explore", help="pick_sample strategy (--algorithm proxy)."
    ),
    p_star: float | None = typer.Option(None, "--p-star", help="Probability of trying θ*."),
    gate: float | None = typer.Option(
        None, "--gate", help="z of the evidence gate (--algorithm proxy; default 1, 0: off)."
    ),
    window: int | None = typer.Option(
        None, "--window", help="Decisions per likelihood ratio (0: all; default: the algorithm's)."
    ),
    control: str | None = typer.Option(
        None, "--control", help="pdwis-dr's control variate: table or model (fitted by EM)."
    ),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
) -> None:
    """Start a study: the policy class and learning settings, for trials run elsewhere."""
    log = TrialLog(study)
    if log.exists():
        raise ValueError(f"{study} already holds a study; choose a new folder")
    study.mkdir(parents=True, exist_ok=True)
    if env_name is not None:
        if n_obs is not None or n_actions is not None:
            raise ValueError("give either --env or --obs and --actions, not both")
        env = scarce.make(env_name)
        n_obs, n_actions = env_sizes(env)
        model = model_of(env)
        if discount is None:
            discount = 1.0 if model is None else model.discount
    elif n_obs is None or n_actions is None:
        raise ValueError("give --env NAME, or the sizes --obs O --actions A")
    discount = 1.0 if discount is None else discount
    if not 0 < discount <= 1:
        raise ValueError(f"--discount must be in (0, 1], got {discount}")
    choice("--algorithm", algorithm, ALGORITHMS)
    if estimator is not None:
        choice("--estimator", estimator, LEARN_ESTIMATORS)
    choice("--explore", explore, EXPLORERS)
    policy = parse_policy(policy_spec, n_obs, n_actions)
    config = LearnConfig(
        p_star=p_star,
        algorithm=algorithm,
        estimator=estimator,  # type: ignore[arg-type]
        lr=lr,
        explore=explore,
        gate=gate,
        window=window,
        control=control,
    )
    meta = {"env": env_name, "discount": discount, "seed": seed}
    log.create(policy, config, np.random.default_rng(seed), meta)
    console.print(f"new study of {policy.describe()} in {study}", highlight=False)


@app.command("ask")
@friendly_errors
def ask_cmd(
    study: Path = STUDY,
    as_json: bool = typer.Option(False, "--json", help="Print JSON.", metavar=""),
) -> None:
    """The next policy to try: written to STUDY/suggestions/ID.json, its id printed."""
    with TrialLog(study).locked():
        learner = _open(study)
        s = learner.ask()
        path = save_policy(
            study / "suggestions" / f"{s.id}.json",
            learner.policy,
            s.theta,
            id=s.id,
            exploit=s.exploit,
        )
    doc = {"id": s.id, "exploit": s.exploit, "policy_file": str(path), "theta": s.theta.tolist()}
    if as_json:
        typer.echo(json.dumps(doc))
        return
    kind = "θ*" if s.exploit else "exploration"
    console.print(f"suggestion {s.id} ({kind}): run the policy in {path}", highlight=False)
    typer.echo(s.id)


@app.command("tell")
@friendly_errors
def tell_cmd(
    study: Path = STUDY,
    suggestion_id: int = typer.Argument(..., metavar="ID", help="The suggestion's id."),
    episode_file: Path = typer.Argument(
        ..., metavar="EPISODE", help="The trial: JSON (observations, actions, rewards) or CSV."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON.", metavar=""),
) -> None:
    """Hand back the trial of suggestion ID; prints the new θ*'s estimate."""
    with TrialLog(study).locked():
        learner = _open(study)
        discount = float(learner.metadata.get("discount", 1.0))
        learner.tell(suggestion_id, read_episode(episode_file, discount))
    _show_best(learner, as_json)


@app.command("best")
@friendly_errors
def best_cmd(
    study: Path = STUDY,
    as_json: bool = typer.Option(False, "--json", help="Print JSON.", metavar=""),
    save: Path | None = typer.Option(None, "--save", help="Write θ* as a saved policy."),
) -> None:
    """θ* of the study: estimate ± se, effective sample size, trials."""
    with TrialLog(study).locked():
        learner = _open(study)
    if save is not None:
        save_policy(save, learner.policy, learner.best().theta, study=str(study))
    _show_best(learner, as_json)


def _open(study: Path) -> Learner:
    if not TrialLog(study).exists():
        raise ValueError(f"no study at {study}; start one with `scarce new {study} ...`")
    with console.status(f"replaying {study}"):
        return Learner.open(study)


def _show_best(learner: Learner, as_json: bool) -> None:
    best = learner.best()
    doc: dict[str, Any] = {
        "trials": best.n_trials,
        "pending": list(learner.pending),
        "estimate": None if np.isnan(best.estimate) else best.estimate,
        "estimate_se": None if np.isnan(best.se) else best.se,
        "ess": best.ess,
        "theta": best.theta.tolist(),
    }
    if as_json:
        typer.echo(json.dumps(doc))
        return
    table = Table(title=f"θ* of {learner.policy.describe()}")
    for col in ("trials", "pending", "estimate ± se", "ESS"):
        table.add_column(col, justify="right")
    shown = "n/a" if np.isnan(best.estimate) else f"{best.estimate:.4f} ± {best.se:.3g}"
    pending = ", ".join(map(str, learner.pending)) or "none"
    table.add_row(str(best.n_trials), pending, shown, f"{best.ess:.1f}")
    console.print(table)


def read_episode(path: Path, discount: float = 1.0) -> Episode:
    """One trial from JSON (``observations``, ``actions``, ``rewards`` lists) or CSV.

    The CSV has one row per step with columns ``observation, action, reward``
    (the logged-data format's; ``step``, if present, orders the rows, and an
    ``episode`` column must hold a single episode).
    """
    if not path.exists():
        raise FileNotFoundError(f"no episode file at {path}")
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not valid JSON: {exc}") from None
        missing = [k for k in ("observations", "actions", "rewards") if k not in doc]
        if missing:
            raise ValueError(f"{path} lacks {', '.join(missing)}")
        obs, act, rew = doc["observations"], doc["actions"], doc["rewards"]
    elif path.suffix.lower() == ".csv":
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        need = ("observation", "action", "reward")
        if not rows or any(k not in rows[0] for k in need):
            raise ValueError(f"{path} needs the columns {', '.join(need)} and one row per step")
        if len({r.get("episode") for r in rows}) > 1:
            raise ValueError(f"{path} holds several episodes; tell one trial at a time")
        if "step" in rows[0]:
            rows.sort(key=lambda r: int(r["step"]))
        obs = [int(r["observation"]) for r in rows]
        act = [int(r["action"]) for r in rows]
        rew = [float(r["reward"]) for r in rows]
    else:
        raise ValueError(f"the episode file must end in .json or .csv, got {path.name!r}")
    try:
        return Episode.from_arrays(obs, act, rew, discount=discount)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None
