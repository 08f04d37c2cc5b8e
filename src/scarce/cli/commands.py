"""``scarce version``, ``envs``, ``learn``, ``optimum`` and ``evaluate``."""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

import scarce
from scarce._compile import kernels_cached
from scarce.cli._app import app, choice, console, friendly_errors, plan_trials
from scarce.envs import list_envs
from scarce.envs.registry import check_policy_fits, env_sizes, model_of
from scarce.estimators import ESTIMATORS, PER_DECISION, reliability_warnings
from scarce.exact import exact_value, trial_horizon
from scarce.learning import (
    ALGORITHMS,
    DEFAULT_EXPLORE,
    EXPLORERS,
    LEARN_ESTIMATORS,
    LearnConfig,
    TrialRecord,
    learn,
)
from scarce.learning.config import DEFAULT_ALGORITHM
from scarce.learning.storage import TrialLog
from scarce.policies import parse_policy
from scarce.policy_io import save_policy


@app.command("version")
def version() -> None:
    """Print the installed version."""
    typer.echo(scarce.__version__)


@app.command("envs")
@friendly_errors
def envs(
    as_json: bool = typer.Option(
        False, "--json", help="Print JSON instead of a table.", metavar=""
    ),
) -> None:
    """List the built-in problems and shipped benchmarks: sizes, default horizon, source."""
    rows = list_envs()
    if as_json:
        typer.echo(json.dumps([r._asdict() for r in rows], indent=2))
        return
    table = Table(title="built-in environments (scarce.make(NAME); O counts 'start')")
    table.add_column("name", no_wrap=True)
    for col in ("S", "A", "O", "horizon", "discount"):
        table.add_column(col, justify="right")
    table.add_column("description")
    table.add_column("source")
    for r in rows:
        table.add_row(
            r.name,
            str(r.n_states),
            str(r.n_actions),
            str(r.n_observations),
            str(r.horizon),
            f"{r.discount:g}",
            r.description,
            r.source,
        )
    Console().print(table)


#: Above this many (state, observation) pairs `scarce learn` values θ* every 10th trial.
LARGE_MODEL = 5000


@app.command("learn")
@friendly_errors
def learn_cmd(
    env_name: str = typer.Argument(..., metavar="ENV", help="Environment (see `scarce envs`)."),
    policy_spec: str = typer.Option("fsc:2", "--policy", help="reactive or fsc:M."),
    samples: int = typer.Option(150, "--samples", help="Number of trials N."),
    p_star: float | None = typer.Option(
        None, "--p-star", help="Probability of trying θ* (0..1; default: the strategy's)."
    ),
    estimator: str | None = typer.Option(
        None,
        "--estimator",
        help=f"{', '.join(LEARN_ESTIMATORS)} (default: the algorithm's own — pdwis-dr for "
        "proxy-gradient, pdwis-floor for proxy).",
    ),
    algorithm: str | None = typer.Option(
        None,
        "--algorithm",
        help=f"{', '.join(ALGORITHMS)} (default: {DEFAULT_ALGORITHM}; proxy with --samples 0).",
    ),
    lr: float | None = typer.Option(
        None, "--lr", help="Step size of proxy-gradient (default 0.15) and reinforce (0.1)."
    ),
    restarts: int = typer.Option(
        2, "--restarts", help="Random restarts per optimisation (--algorithm proxy)."
    ),
    explore: str = typer.Option(
        DEFAULT_EXPLORE,
        "--explore",
        help="pick_sample of --algorithm proxy: coordinate (default), uniform (the paper's), "
        "local, rows, mixture, schedule.",
    ),
    explore_scale: float = typer.Option(
        1.0, "--explore-scale", help="Logit noise of local exploration trials."
    ),
    explore_bonus: float | None = typer.Option(
        None,
        "--explore-bonus",
        help="κ: coordinate search tries the neighbour with the highest estimate + κ·s/√ESS "
        "first (default: random order).",
    ),
    lcb: float = typer.Option(
        0.0, "--lcb", help="λ: maximise the estimate − λ·se (0: the paper's; --algorithm proxy)."
    ),
    gate: float | None = typer.Option(
        None,
        "--gate",
        help="z: adopt a new θ* only z standard errors ahead (--algorithm proxy; default 1, "
        "0: off).",
    ),
    max_trials: int | None = typer.Option(
        None, "--max-trials", help="Keep at most K trials, forgetting the least relevant."
    ),
    window: int | None = typer.Option(
        None,
        "--window",
        help="Weigh each step by the likelihood ratio of its last W decisions (per-decision "
        "estimators; 0: all of them; default: the algorithm's).",
    ),
    control: str | None = typer.Option(
        None,
        "--control",
        help="pdwis-dr's control variate: table (returns-to-go per observation and action) or "
        "model (a POMDP fitted to the trials by EM); default: the algorithm's.",
    ),
    model_states: int = typer.Option(
        12, "--model-states", help="Hidden states of the fitted model (--control model)."
    ),
    model_restarts: int = typer.Option(
        3,
        "--model-restarts",
        help="Random starts each time the model is fitted afresh (--control model; 0: only "
        "warm-started refits).",
    ),
    model_lean: float = typer.Option(
        0.0,
        "--model-lean",
        help="How far each random EM start's observation rows lean to one observation per "
        "state, in [0, 1) (--control model, the plans' fits too; 0, the default: plain "
        "random starts).",
    ),
    model_history: int = typer.Option(
        0,
        "--model-history",
        help="Start EM from the trials' histories clustered by their last d steps instead "
        "of random tables (--control model, the plans' fits too; 0, the default: random "
        "starts).",
    ),
    model_gradient: float = typer.Option(
        0.0,
        "--model-gradient",
        help="Share α of the fitted model's exact gradient in each Adam step (proxy-gradient "
        "with --control model; 0, the default: the estimate's gradient alone).",
    ),
    snr: float = typer.Option(
        0.0,
        "--snr",
        help="Scale each logit's Adam step by its gradient's share of signal, "
        "g²/(g²+c·var) (proxy-gradient with pdwis-dr; 0, the default: off).",
    ),
    init_scale: float | None = typer.Option(
        None,
        "--init-scale",
        help="The first θ* is this times a random policy's logits (< 1: nearer uniform; "
        "default: the algorithm's own, 0.3 for proxy-gradient, else 1).",
    ),
    beta2: float | None = typer.Option(
        None,
        "--beta2",
        help="β₂ of proxy-gradient's Adam steps, the decay of the second moment "
        "(default: the algorithm's own, 0.9 for proxy-gradient, else 0.999).",
    ),
    model_test: float | None = typer.Option(
        None,
        "--model-test",
        help="z: take the fitted model's gradient step where the trials confirm the "
        "estimate rises along it by z standard errors, else the estimate's own "
        "(proxy-gradient with --control model; 0: off; default: the algorithm's own, 3 "
        "for proxy-gradient with the model control, else 0).",
    ),
    model_fallback: float | None = typer.Option(
        None,
        "--model-fallback",
        help="c: with --model-test, take the model's step also where the test lacks power "
        "(the estimate's gradient short next to its noise, |g|² <= c·tr Σ, its slope along "
        "the step not negative; 0: off; default: the algorithm's own, 1.5 with the model test, "
        "else 0).",
    ),
    noise_draws: int = typer.Option(
        8,
        "--noise-draws",
        help="Random sign vectors behind the gradient's noise estimate that --model-test "
        "and --snr read (more: a sharper test at more CPU).",
    ),
    stall_restarts: int | None = typer.Option(
        None,
        "--stall-restarts",
        help="At most this many challengers a run where θ*'s trials have stalled (the last "
        "five returns alike and short of the best before them): a fresh start whose trials "
        "run while θ* steps on, θ* only if its estimate beats the bar of --stall-judge "
        "(proxy-gradient only; 0: off; default: the algorithm's own, 2 for proxy-gradient, "
        "else 0).",
    ),
    stall_judge: str | None = typer.Option(
        None,
        "--stall-judge",
        help="What a stall restart's challenger is held against: 'returns' (the mean of "
        "the stalled returns, θ*'s own trials) or 'estimate' (θ*'s estimate, selected "
        "upward by the climb); default: the algorithm's own, 'returns' for proxy-gradient.",
    ),
    model_plans: str | None = typer.Option(
        None,
        "--model-plans",
        help="After how many trials to plan a challenger in the fitted model, e.g. "
        "'25,40,60': tried turn about with θ* and adopted only where its returns beat θ*'s "
        "by two standard errors (proxy-gradient with --control model only; 'none': never; "
        "default: the algorithm's own, 25,40,60,70,80 for proxy-gradient with the model "
        "control).",
    ),
    model_plan_restarts: int | None = typer.Option(
        None,
        "--model-plan-restarts",
        help="Plan in the likelier of the proxy's fit and a fresh one from this many random "
        "starts of 50 EM steps (only with --model-plans; 0: the proxy's own fit; default: "
        "the algorithm's own, 10 for proxy-gradient where it plans, else 0).",
    ),
    model_plan_iter: int | None = typer.Option(
        None,
        "--model-plan-iter",
        help="EM steps from each of --model-plan-restarts' random starts (default: the "
        "algorithm's own, 50).",
    ),
    model_plan_history: int | None = typer.Option(
        None,
        "--model-plan-history",
        help="Start the plans' fresh fits from the trials' histories clustered by their last "
        "d steps (0: the model control's starts; default: the algorithm's own, 2 for "
        "proxy-gradient where it plans, else 0).",
    ),
    floor: float = typer.Option(0.0, "--floor", help="Probability floor ε (each ≥ ε/K)."),
    horizon: int | None = typer.Option(None, "--horizon", help="Steps per trial."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    trial_seed: int | None = typer.Option(
        None,
        "--trial-seed",
        help="Seed of the trials' own noise, apart from the learner's draws: runs of two "
        "configurations with the same --trial-seed meet the same noise at every trial "
        "(common random numbers; default: the trials draw from --seed's stream).",
    ),
    as_json: bool = typer.Option(
        False, "--json", help="Print one JSON object on stdout.", metavar=""
    ),
    save: Path | None = typer.Option(None, "--save", help="Write the learned policy (JSON)."),
    out: Path | None = typer.Option(
        None, "--out", help="Study folder logging every trial; rerun to resume after a crash."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="Start from logged trials (.csv/.parquet); --samples 0: offline."
    ),
    mc_episodes: int = typer.Option(
        0, "--mc-episodes", help="Also estimate θ*'s value from K fresh episodes (no model)."
    ),
    exact_every: int | None = typer.Option(
        None,
        "--exact-every",
        help="Exact value of θ* every K trials (default 1; 10 above 5000 state-observation pairs).",
    ),
    infinite: bool = typer.Option(
        False, "--infinite", help="Also give θ*'s infinite-horizon discounted value.", metavar=""
    ),
) -> None:
    """Learn a policy from scarce trials (the paper's `learn`, or a REINFORCE baseline).

    The estimate and the exact value are both over the trials' horizon (shown);
    --infinite adds the infinite-horizon value of θ* for a discounted model.
    """
    if horizon is not None and horizon < 1:
        raise ValueError(f"--horizon must be a positive integer, got {horizon}")
    if samples < (0 if data is not None else 1):
        raise ValueError(
            f"--samples must be >= 1 (or 0 with --data for offline learning), got {samples}"
        )
    if p_star is not None and not 0.0 <= p_star <= 1.0:
        raise ValueError(f"--p-star must be in [0, 1], got {p_star}")
    if estimator is not None:
        choice("--estimator", estimator, LEARN_ESTIMATORS)
    if algorithm is None:  # offline, the logged trials are optimised fully
        algorithm = "proxy" if samples == 0 else DEFAULT_ALGORITHM
    choice("--algorithm", algorithm, ALGORITHMS)
    choice("--explore", explore, EXPLORERS)
    options = {} if horizon is None else {"horizon": horizon}
    env = scarce.make(env_name, **options)
    sized = model_of(env)
    if exact_every is None:  # the value of θ* is a report: on large models, not every trial
        large = sized is not None and sized.n_states * sized.n_observations > LARGE_MODEL
        exact_every = 10 if large else 1
    config = LearnConfig(
        p_star=p_star,
        estimator=estimator,  # type: ignore[arg-type]
        algorithm=algorithm,
        restarts=restarts,
        lr=lr,
        explore=explore,
        explore_scale=explore_scale,
        explore_bonus=explore_bonus,
        lcb=lcb,
        exact_every=exact_every,
        gate=gate,
        max_trials=max_trials,
        window=window,
        control=control,
        model_states=model_states,
        model_restarts=model_restarts,
        model_lean=model_lean,
        model_history=model_history,
        model_gradient=model_gradient,
        snr=snr,
        init_scale=init_scale,
        beta2=beta2,
        model_test=model_test,
        model_fallback=model_fallback,
        noise_draws=noise_draws,
        stall_restarts=stall_restarts,
        stall_judge=stall_judge,
        model_plans=None if model_plans is None else plan_trials(model_plans),
        model_plan_restarts=model_plan_restarts,
        model_plan_iter=model_plan_iter,
        model_plan_history=model_plan_history,
        trial_seed=trial_seed,
    )
    n_obs, n_actions = env_sizes(env)
    policy = parse_policy(policy_spec, n_obs, n_actions, floor=floor)
    start = None
    if data is not None:
        from scarce.logged import read_experience
        from scarce.offpolicy import add_to_proxy, check_policy_fits_data
        from scarce.proxy import Proxy

        model = model_of(env)
        logged = read_experience(data, discount=model.discount if model is not None else 1.0)
        check_policy_fits_data(
            policy, logged, policy_from=f"a {policy.spec} policy on {env_name}", data_from=str(data)
        )
        start = Proxy(policy, config.effective_estimator)
        add_to_proxy(start, logged)
        console.print(f"read {len(logged)} logged trials from {data}", highlight=False)
    if save is not None and not save.parent.exists():
        raise ValueError(f"--save: the folder {save.parent} does not exist; create it first")
    if out is not None:
        if start is not None:
            raise ValueError("--out cannot be combined with --data (a study logs its own trials)")
        log = TrialLog(out)
        if not log.exists():
            meta = {"env": env_name, "discount": sized.discount if sized else 1.0, "seed": seed}
            log.create(policy, config, np.random.default_rng(seed), meta)
        elif log.read_meta()["metadata"].get("env") != env_name:
            raise ValueError(f"the study at {out} is not on {env_name}; choose a new folder")
    per_decision = config.estimator in PER_DECISION  # auto starts with WIS
    in_use = "auto" if config.estimator == "auto" else config.effective_estimator
    if not kernels_cached(policy.n_memory, in_use):
        console.print("compiling kernels (first run only, about 10 s) ...", highlight=False)
    t0 = time.perf_counter()
    progress = Progress(
        TextColumn("[bold]learn[/]"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} trials"),
        TextColumn("estimate {task.fields[estimate]:.4g} · ESS {task.fields[ess]:.1f}"),
        TextColumn("· value {task.fields[value]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=as_json,
    )
    if samples == 0:  # offline: one optimisation of the logged trials, nothing to count
        assert start is not None
        with console.status(f"optimising on {len(start)} logged trials"):
            result = learn(env, policy, 0, config, seed=seed, proxy=start)
    else:
        with progress:
            task = progress.add_task(
                "learn", total=samples, estimate=float("nan"), ess=0.0, value="-"
            )

            last_value = ["-"]  # the last exact value computed (every --exact-every trials)

            def update(r: TrialRecord) -> None:
                if r.exact_value is not None:
                    last_value[0] = f"{r.exact_value:.4g}"
                progress.update(
                    task, advance=1, estimate=r.estimate, ess=r.ess, value=last_value[0]
                )

            with TrialLog(out).locked() if out is not None else contextlib.nullcontext():
                result = learn(
                    env,
                    policy,
                    samples,
                    config,
                    seed=seed,
                    callback=update,
                    proxy=start,
                    storage=out,
                )
    seconds = time.perf_counter() - t0
    model = model_of(env)
    steps = trial_horizon(model, horizon) if model is not None else horizon
    uses_proxy = algorithm in ("proxy", "proxy-gradient")
    if algorithm == "proxy":
        remedy = "sample more or use --lcb" if per_decision else None
    else:  # proxy-gradient takes no lcb
        remedy = "sample more"
    warnings = list(reliability_warnings(result.ess, remedy=remedy)) if uses_proxy else []
    for text in warnings:
        console.print(f"[bold yellow]warning:[/] {text}", highlight=False)
    value_infinite = None
    if infinite:
        if model is None or model.discount >= 1.0:
            raise ValueError("--infinite needs a model with a discount below 1")
        value_infinite = exact_value(model, policy.probabilities(result.theta))
    mc = None
    if mc_episodes:
        from scarce.sampling import monte_carlo_value

        mc = monte_carlo_value(
            env, policy, result.theta, mc_episodes, np.random.default_rng([seed, 1])
        )
    if save is not None:
        save_policy(
            save,
            policy,
            result.theta,
            env=env_name,
            algorithm=algorithm,
            samples=samples,
            seed=seed,
            estimate=result.estimate,
            exact_value=result.exact_value,
        )
    doc = {
        "env": env_name,
        "policy": policy.spec,
        "floor": policy.floor,
        "algorithm": algorithm,
        "estimator": config.estimator if algorithm == "proxy" else config.effective_estimator,
        "p_star": p_star,
        "explore": explore if algorithm == "proxy" else None,
        "lcb": lcb,
        "window": config.window,
        "control": config.control,
        "samples": samples,
        "trials_used": result.n_trials,
        "seed": seed,
        "horizon": steps,
        "estimate": result.estimate,
        "estimate_se": None if np.isnan(result.se) else result.se,
        "estimate_is": "lower bound" if lcb else "estimate",
        "exact_value": result.exact_value,
        "exact_value_infinite": value_infinite,
        "ess": result.ess,
        "theta": np.asarray(result.theta).tolist(),
        "seconds": seconds,
        "saved": None if save is None else str(save),
        "mc_value": None if mc is None else mc.mean,
        "mc_se": None if mc is None else mc.se,
        "mc_episodes": mc_episodes,
        "warnings": warnings,
    }
    if as_json:
        typer.echo(json.dumps(doc))
        return
    basis = "per trial" if steps is None else f"over {steps} steps"
    table = Table(title=f"{algorithm}, {policy.spec} on {env_name}", caption=f"values {basis}")
    columns = ["trials", "estimate ± se", "exact value", "ESS", "seconds"]
    if value_infinite is not None:
        columns.insert(3, "exact value, infinite horizon")
    for col in columns:
        table.add_column(col, justify="right")
    exact = "n/a" if result.exact_value is None else f"{result.exact_value:.4f}"
    if mc is not None:
        exact += f" (MC {mc.mean:.4f} ± {mc.se:.4f})"
    shown = f"{result.estimate:.4f}" + ("" if np.isnan(result.se) else f" ± {result.se:.3g}")
    if lcb:
        shown += f" (bound {result.estimate - lcb * result.se:.4f})"
    if result.n_trials == samples:
        used = str(samples)
    elif result.n_trials > samples:  # logged trials too
        used = f"{samples} new, {result.n_trials} in all"
    else:  # REINFORCE keeps only the newest trial
        used = f"{samples} (keeps {result.n_trials})"
    cells = [used, shown, exact, f"{result.ess:.1f}", f"{seconds:.1f}"]
    if value_infinite is not None:
        cells.insert(3, f"{value_infinite:.4f}")
    table.add_row(*cells)
    Console().print(table)
    if save is not None:
        console.print(f"saved the learned policy to {save}")


@app.command("optimum")
@friendly_errors
def optimum_cmd(
    env_name: str = typer.Argument(..., metavar="ENV", help="Environment with a model."),
    policy_spec: str = typer.Option("fsc:2", "--policy", help="reactive or fsc:M."),
    floor: float = typer.Option(0.0, "--floor", help="Probability floor ε (each ≥ ε/K)."),
    horizon: int | None = typer.Option(
        None, "--horizon", help="Plan for H steps (default: as scarce.exact_value)."
    ),
    restarts: int = typer.Option(
        30, "--restarts", help="Random starts (as many near-uniform, half as many local-search)."
    ),
    seed: int = typer.Option(0, "--seed", help="Random seed of the starts."),
    as_json: bool = typer.Option(
        False, "--json", help="Print one JSON object on stdout.", metavar=""
    ),
) -> None:
    """The best controller of a class by gradient ascent on the exact value (the ceiling)."""
    from scarce.planning import exact_optimum

    env = scarce.make(env_name)
    model = model_of(env)
    if model is None:
        raise ValueError(f"{env_name!r} has no tabular model: planning needs one")
    policy = parse_policy(policy_spec, model.n_observations, model.n_actions, floor=floor)
    t0 = time.perf_counter()
    with console.status(f"planning {policy.describe()} on {env_name} from {restarts} starts"):
        opt = exact_optimum(model, policy, horizon=horizon, restarts=restarts, seed=seed)
    seconds = time.perf_counter() - t0
    doc = {
        "env": env_name,
        "policy": policy.spec,
        "floor": policy.floor,
        "horizon": opt.horizon,
        "restarts": restarts,
        "seed": seed,
        "value": opt.value,
        "agreed": opt.agreed,
        "starts": list(opt.starts),
        "values": opt.values.tolist(),
        "theta": opt.theta.tolist(),
        "seconds": seconds,
    }
    if as_json:
        typer.echo(json.dumps(doc))
        return
    basis = "infinite horizon" if opt.horizon is None else f"{opt.horizon} steps"
    table = Table(title=f"exact optimum on {env_name}, {policy.describe()}, {basis}")
    for col in ("value", "starts reaching it", "seconds"):
        table.add_column(col, justify="right")
    table.add_row(f"{opt.value:.6g}", f"{opt.agreed}/{len(opt.starts)}", f"{seconds:.1f}")
    Console().print(table)


@app.command("evaluate")
@friendly_errors
def evaluate_cmd(
    policy_file: Path = typer.Argument(..., metavar="POLICY.json", help="A saved policy."),
    data: Path = typer.Option(..., "--data", help="Logged trials (.csv or .parquet)."),
    estimator: str = typer.Option("wis", "--estimator", help=f"{', '.join(ESTIMATORS)}."),
    bootstrap: int = typer.Option(200, "--bootstrap", help="Bootstrap resamples (0: none)."),
    discount: float = typer.Option(1.0, "--discount", help="Discount of the returns."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
    as_json: bool = typer.Option(
        False, "--json", help="Print one JSON object on stdout.", metavar=""
    ),
) -> None:
    """Estimate a saved policy's value from logged trials (off-policy evaluation)."""
    from scarce.logged import read_experience
    from scarce.offpolicy import check_policy_fits_data, evaluate_logged
    from scarce.policy_io import load_policy

    choice("--estimator", estimator, ESTIMATORS)
    if bootstrap < 0:
        raise ValueError(f"--bootstrap must be >= 0, got {bootstrap}")
    saved = load_policy(policy_file)
    logged = read_experience(data, discount=discount)
    if len(logged) == 0:
        raise ValueError(f"{data} holds no trials")
    check_policy_fits_data(saved.policy, logged, policy_from=str(policy_file), data_from=str(data))
    full = evaluate_logged(
        saved.policy, saved.theta, logged, estimator=estimator, bootstrap=bootstrap, seed=seed
    )
    doc = {
        "policy": str(policy_file),
        "data": str(data),
        "episodes": len(logged),
        "estimator": estimator,
        "estimate": full.value,
        "ess": full.ess,
        "ci95": list(full.ci95) if full.ci95 is not None else None,
        "bootstrap": full.bootstrap,
        "estimate_se": None if np.isnan(full.se) else full.se,
        "warnings": list(full.warnings),
    }
    for text in full.warnings:
        console.print(f"[bold yellow]warning:[/] {text}", highlight=False)
    if as_json:
        typer.echo(json.dumps(doc))
        return
    table = Table(title=f"{estimator} estimate of {policy_file.name} from {data.name}")
    for col in ("episodes", "estimate ± se", "ESS", "95% bootstrap interval"):
        table.add_column(col, justify="right")
    ci = "-" if full.ci95 is None else f"[{full.ci95[0]:.4g}, {full.ci95[1]:.4g}]"
    shown = f"{full.value:.4g}" + ("" if np.isnan(full.se) else f" ± {full.se:.3g}")
    table.add_row(str(len(logged)), shown, f"{full.ess:.1f}", ci)
    Console().print(table)


@app.command("sample")
@friendly_errors
def sample_cmd(
    env_name: str = typer.Argument(..., metavar="ENV", help="Environment (see `scarce envs`)."),
    out: Path = typer.Option(..., "--out", help="Logged trials to write (.csv or .parquet)."),
    episodes: int = typer.Option(100, "--episodes", help="Number of trials."),
    params: Path | None = typer.Option(
        None, "--params", help="A saved policy (scarce learn --save) to run."
    ),
    random: bool = typer.Option(
        False, "--random", help="Run a random policy of --policy.", metavar=""
    ),
    policy_spec: str = typer.Option("fsc:2", "--policy", help="reactive or fsc:M (--random)."),
    floor: float = typer.Option(0.0, "--floor", help="Probability floor ε (--random)."),
    horizon: int | None = typer.Option(None, "--horizon", help="Steps per trial."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
) -> None:
    """Run a policy in an environment and log its trials in the logged-data format.

    Reactive policies log each action's probability (action_prob); controllers
    log the saved policy that produced the trials (behavior), so that `scarce
    evaluate` and `scarce learn --data` put them in the mixture denominator.
    """
    from scarce.logged import write_experience
    from scarce.policy_io import load_policy
    from scarce.sampling import rollouts

    if (params is None) == (not random):
        raise ValueError("give either --params POLICY.json or --random")
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if not out.parent.exists():
        raise ValueError(f"--out: the folder {out.parent} does not exist; create it first")
    if out.suffix.lower() not in (".csv", ".parquet"):
        raise ValueError(f"--out must end in .csv or .parquet, got {out.name!r}")
    env = scarce.make(env_name, **({} if horizon is None else {"horizon": horizon}))
    rng = np.random.default_rng(seed)
    if params is not None:
        saved = load_policy(params)
        policy, theta, source = saved.policy, saved.theta, params
        check_policy_fits(policy, env, f"the environment {env_name!r}")
    else:
        n_obs, n_actions = env_sizes(env)
        policy = parse_policy(policy_spec, n_obs, n_actions, floor=floor)
        theta = policy.random_params(rng)
        source = out.with_name(out.stem + ".policy.json")
        scarce.save_policy(source, policy, theta, env=env_name, seed=seed, random=True)
    exp = rollouts(env, policy, theta, episodes, rng, horizon=horizon)
    if policy.n_memory == 1 and policy.memory == "marginal":
        table = policy.probabilities(theta)[0, :, :, 0]  # π(a | o)
        prob = np.where(exp.actions >= 0, table[exp.observations, exp.actions], 1.0)
        write_experience(exp, out, action_prob=prob)
        kind = "action_prob"
    else:
        name = os.path.relpath(Path(source).resolve(), out.parent.resolve())
        write_experience(exp, out, behavior=name)
        kind = f"behavior {name}"
    console.print(
        f"wrote {episodes} trials of {policy.describe()} on {env_name} to {out} ({kind}); "
        f"mean return {exp.returns.mean():.4g}",
        highlight=False,
    )
