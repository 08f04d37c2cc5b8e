"""The ``scarce`` command line."""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

import scarce
from scarce.envs import list_envs
from scarce.envs.registry import env_sizes, model_of
from scarce.estimators import ESTIMATORS, check_estimator
from scarce.exact import exact_value, trial_horizon
from scarce.learning import (
    ALGORITHMS,
    DEFAULT_EXPLORE,
    EXPLORERS,
    LearnConfig,
    TrialRecord,
    learn,
)
from scarce.policies import parse_policy
from scarce.policy_io import save_policy

app = typer.Typer(
    name="scarce",
    help="Reinforcement learning from scarce experience (Peshkin & Shelton, ICML 2002).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])


def friendly_errors(func: F) -> F:
    """Turn the library's input errors into a one-line message and exit code 2.

    Those are ``ValueError`` (bad values, files that do not parse) and
    ``FileNotFoundError``; anything else — a ``TypeError`` included — is a bug
    and keeps its traceback.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (ValueError, FileNotFoundError) as exc:
            console.print(f"[bold red]error:[/] {exc}", highlight=False)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main() -> None:
    """Reinforcement learning from scarce experience."""


@app.command("version")
def version() -> None:
    """Print the installed version."""
    typer.echo(scarce.__version__)


@app.command("envs")
@friendly_errors
def envs(
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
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


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


@app.command("learn")
@friendly_errors
def learn_cmd(
    env_name: str = typer.Argument(..., metavar="ENV", help="Environment (see `scarce envs`)."),
    policy_spec: str = typer.Option("fsc:2", "--policy", help="reactive or fsc:M."),
    samples: int = typer.Option(150, "--samples", help="Number of trials N."),
    p_star: float | None = typer.Option(
        None, "--p-star", help="Probability of trying θ* (0..1; default: the strategy's)."
    ),
    estimator: str = typer.Option("wis", "--estimator", help="is, wis, pdis or pdwis."),
    algorithm: str = typer.Option(
        "proxy", "--algorithm", help="proxy, reinforce or reinforce-explore."
    ),
    lr: float = typer.Option(0.1, "--lr", help="REINFORCE step size."),
    restarts: int = typer.Option(2, "--restarts", help="Random restarts per optimisation."),
    explore: str = typer.Option(
        DEFAULT_EXPLORE,
        "--explore",
        help="pick_sample: coordinate (default), uniform (the paper's), local, rows, "
        "mixture, schedule.",
    ),
    explore_scale: float = typer.Option(
        1.0, "--explore-scale", help="Logit noise of local exploration trials."
    ),
    lcb: float = typer.Option(0.0, "--lcb", help="λ: maximise WIS − λ·se (0: the paper's)."),
    floor: float = typer.Option(0.0, "--floor", help="Probability floor ε (each ≥ ε/K)."),
    horizon: int | None = typer.Option(None, "--horizon", help="Steps per trial."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    save: Path | None = typer.Option(None, "--save", help="Write the learned policy (JSON)."),
    data: Path | None = typer.Option(
        None, "--data", help="Start from logged trials (.csv/.parquet); --samples 0: offline."
    ),
    mc_episodes: int = typer.Option(
        0, "--mc-episodes", help="Also estimate θ*'s value from K fresh episodes (no model)."
    ),
    infinite: bool = typer.Option(
        False, "--infinite", help="Also give θ*'s infinite-horizon discounted value."
    ),
) -> None:
    """Learn a policy from scarce trials (the paper's `learn`, or a REINFORCE baseline).

    The estimate and the exact value are both over the trials' horizon (shown);
    --infinite adds the infinite-horizon value of θ* for a discounted model.
    """
    if samples < (0 if data is not None else 1):
        raise ValueError(
            f"--samples must be >= 1 (or 0 with --data for offline learning), got {samples}"
        )
    if p_star is not None and not 0.0 <= p_star <= 1.0:
        raise ValueError(f"--p-star must be in [0, 1], got {p_star}")
    _choice("--estimator", estimator, ESTIMATORS)
    _choice("--algorithm", algorithm, ALGORITHMS)
    _choice("--explore", explore, EXPLORERS)
    config = LearnConfig(
        p_star=p_star, estimator=check_estimator(estimator), algorithm=algorithm,
        restarts=restarts, lr=lr, explore=explore, explore_scale=explore_scale, lcb=lcb,
    )  # fmt: skip
    options = {} if horizon is None else {"horizon": horizon}
    env = scarce.make(env_name, **options)
    n_obs, n_actions = env_sizes(env)
    policy = parse_policy(policy_spec, n_obs, n_actions, floor=floor)
    start = None
    if data is not None:
        from scarce.logged import read_experience
        from scarce.offpolicy import add_to_proxy
        from scarce.proxy import Proxy

        model = model_of(env)
        logged = read_experience(data, discount=model.discount if model is not None else 1.0)
        start = Proxy(policy, estimator)
        add_to_proxy(start, logged)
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
    with progress:
        task = progress.add_task("learn", total=samples, estimate=float("nan"), ess=0.0, value="-")

        def update(r: TrialRecord) -> None:
            value = "-" if r.exact_value is None else f"{r.exact_value:.4g}"
            progress.update(task, advance=1, estimate=r.estimate, ess=r.ess, value=value)

        result = learn(env, policy, samples, config, seed=seed, callback=update, proxy=start)
    seconds = time.perf_counter() - t0
    model = model_of(env)
    steps = trial_horizon(model, horizon) if model is not None else horizon
    value_infinite = None
    if infinite:
        if model is None or model.discount >= 1.0:
            raise ValueError("--infinite needs a model with a discount below 1")
        value_infinite = exact_value(model, policy.probabilities(result.theta))
    mc = None
    if mc_episodes:
        from scarce.sampling import monte_carlo_value

        mc = monte_carlo_value(env, policy, result.theta, mc_episodes,
                               np.random.default_rng([seed, 1]))  # fmt: skip
    if save is not None:
        save_policy(
            save, policy, result.theta, env=env_name, algorithm=algorithm, samples=samples,
            seed=seed, estimate=result.estimate, exact_value=result.exact_value,
        )  # fmt: skip
    doc = {
        "env": env_name,
        "policy": policy.spec,
        "floor": policy.floor,
        "algorithm": algorithm,
        "estimator": estimator if algorithm == "proxy" else "is",
        "p_star": p_star,
        "explore": explore,
        "lcb": lcb,
        "samples": samples,
        "seed": seed,
        "horizon": steps,
        "estimate": result.estimate,
        "exact_value": result.exact_value,
        "exact_value_infinite": value_infinite,
        "ess": result.ess,
        "theta": np.asarray(result.theta).tolist(),
        "seconds": seconds,
        "saved": None if save is None else str(save),
        "mc_value": None if mc is None else mc.mean,
        "mc_se": None if mc is None else mc.se,
        "mc_episodes": mc_episodes,
    }
    if as_json:
        typer.echo(json.dumps(doc))
        return
    basis = "per trial" if steps is None else f"over {steps} steps"
    table = Table(title=f"{algorithm} on {env_name}, {policy.describe()}; values {basis}")
    columns = ["samples", "estimate", "exact value", "ESS", "seconds"]
    if value_infinite is not None:
        columns.insert(3, "exact value, infinite horizon")
    for col in columns:
        table.add_column(col, justify="right")
    exact = "n/a" if result.exact_value is None else f"{result.exact_value:.4f}"
    if mc is not None:
        exact += f" (MC {mc.mean:.4f} ± {mc.se:.4f})"
    cells = [str(samples), f"{result.estimate:.4f}", exact, f"{result.ess:.1f}", f"{seconds:.1f}"]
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
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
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


@app.command("bound")
@friendly_errors
def bound_cmd(
    horizon: int = typer.Option(..., "--horizon", help="Horizon T (steps per trial)."),
    epsilon: float = typer.Option(..., "--epsilon", help="Accuracy ε of the value estimates."),
    delta: float = typer.Option(..., "--delta", help="Failure probability δ in (0, 1)."),
    v_max: float = typer.Option(1.0, "--v-max", help="Largest return V_max."),
    c_low: float = typer.Option(0.1, "--c-low", help="Smallest action probability."),
    c_high: float = typer.Option(0.9, "--c-high", help="Largest action probability."),
    metric_entropy: float = typer.Option(1.0, "--metric-entropy", help="𝒦(Θ), for Table 1."),
    covering_number: float | None = typer.Option(
        None, "--covering-number", help="𝒩(Θ, ε/8) for the WIS PAC bound (default exp(𝒦))."
    ),
    vc_dim: float = typer.Option(1.0, "--vc-dim", help="VC(Θ), for Table 1."),
    eta: str = typer.Option("paper", "--eta", help="paper | uniform-two-action | a number."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    plot: Path | None = typer.Option(None, "--plot", help="Draw both Table-1 bounds vs T (PNG)."),
) -> None:
    """How much to sample: the paper's §5 bounds (Table 1 and the WIS PAC bound)."""
    from scarce import bounds

    eta_choice: Any = eta
    if eta not in ("paper", "uniform-two-action"):
        try:
            eta_choice = float(eta)
        except ValueError:
            raise ValueError(
                f"--eta must be paper, uniform-two-action or a number, got {eta!r}"
            ) from None
    cov = covering_number if covering_number is not None else float(np.exp(metric_entropy))
    lr = bounds.likelihood_ratio_bound(epsilon, delta, horizon, c_low, v_max, metric_entropy)
    rt = bounds.reusable_trajectories_bound(epsilon, delta, horizon, v_max, vc_dim)
    pac = bounds.wis_sample_complexity(
        epsilon, delta, horizon, c_low, c_high, v_max, cov, eta=eta_choice
    )
    doc = {
        "horizon": horizon, "epsilon": epsilon, "delta": delta, "v_max": v_max,
        "c_low": c_low, "c_high": c_high, "metric_entropy": metric_entropy,
        "covering_number": cov, "vc_dim": vc_dim, "eta": eta,
        "eta_value": bounds.eta_value(horizon, c_low, c_high, eta_choice),
        "likelihood_ratio": lr, "reusable_trajectories": rt, "wis_pac_samples": pac,
        "wis_pac_delta": bounds.wis_pac_delta(
            pac, epsilon, horizon, c_low, c_high, v_max, cov, eta=eta_choice
        ),
    }  # fmt: skip
    if plot is not None:
        from scarce.experiments.plots import plot_bounds

        plot_bounds(plot, epsilon=epsilon, delta=delta, v_max=v_max, c_low=c_low,
                    metric_entropy=metric_entropy, vc_dim=vc_dim,
                    max_horizon=max(2 * horizon, 20))  # fmt: skip
        doc["plot"] = str(plot)
    if as_json:
        typer.echo(json.dumps(doc))
        return
    table = Table(
        title=f"sample sizes for ε={epsilon:g}, δ={delta:g}, T={horizon}, V_max={v_max:g}"
    )
    table.add_column("bound")
    table.add_column("N (trials)", justify="right")
    table.add_row("likelihood ratio (Table 1)", f"{lr:.4g}")
    table.add_row("reusable trajectories (Table 1)", f"{rt:.4g}")
    table.add_row(f"WIS PAC (§5, η={doc['eta_value']:.3g})", f"{pac:,}")
    Console().print(table)
    if plot is not None:
        console.print(f"wrote {plot}")


@app.command("evaluate")
@friendly_errors
def evaluate_cmd(
    policy_file: Path = typer.Argument(..., metavar="POLICY.json", help="A saved policy."),
    data: Path = typer.Option(..., "--data", help="Logged trials (.csv or .parquet)."),
    estimator: str = typer.Option("wis", "--estimator", help="is, wis, pdis or pdwis."),
    bootstrap: int = typer.Option(200, "--bootstrap", help="Bootstrap resamples (0: none)."),
    discount: float = typer.Option(1.0, "--discount", help="Discount of the returns."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Estimate a saved policy's value from logged trials (off-policy evaluation)."""
    from scarce.logged import read_experience
    from scarce.offpolicy import evaluate_logged
    from scarce.policy_io import load_policy

    _choice("--estimator", estimator, ESTIMATORS)
    if bootstrap < 0:
        raise ValueError(f"--bootstrap must be >= 0, got {bootstrap}")
    saved = load_policy(policy_file)
    logged = read_experience(data, discount=discount)
    if len(logged) == 0:
        raise ValueError(f"{data} holds no trials")
    full = evaluate_logged(
        saved.policy, saved.theta, logged, estimator=estimator, bootstrap=bootstrap, seed=seed
    )
    doc = {
        "policy": str(policy_file), "data": str(data), "episodes": len(logged),
        "estimator": estimator, "estimate": full.value, "ess": full.ess,
        "ci95": list(full.ci95) if full.ci95 is not None else None, "bootstrap": bootstrap,
    }  # fmt: skip
    if as_json:
        typer.echo(json.dumps(doc))
        return
    table = Table(title=f"{estimator} estimate of {policy_file.name} from {data.name}")
    for col in ("episodes", "estimate", "ESS", "95% bootstrap interval"):
        table.add_column(col, justify="right")
    ci = "-" if full.ci95 is None else f"[{full.ci95[0]:.4g}, {full.ci95[1]:.4g}]"
    table.add_row(str(len(logged)), f"{full.value:.4g}", f"{full.ess:.1f}", ci)
    Console().print(table)


reproduce_app = typer.Typer(
    help="Reproduce the paper's experiments (sweeps in parallel, resumable).",
    no_args_is_help=True,
)
app.add_typer(reproduce_app, name="reproduce")


def _parse_grid(text: str) -> list[float]:
    try:
        grid = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(
            f"--p-star-grid must be numbers separated by commas, got {text!r}"
        ) from None
    if not grid or any(not 0.0 <= p <= 1.0 for p in grid):
        raise ValueError(f"--p-star-grid values must lie in [0, 1], got {text!r}")
    return grid


def _run_reproduce(
    experiment: str, series: list[Any], runs: int, out: Path, jobs: int, backend: str,
    scheduler: str | None, seed: int, chunk: int = 1,
) -> None:  # fmt: skip
    from scarce.experiments.paper import reproduce

    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    _choice("--backend", backend, ("loky", "dask", "serial"))
    progress = Progress(
        TextColumn(f"[bold]{experiment}[/]"), BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"), TimeElapsedColumn(),
        TextColumn("ETA"), TimeRemainingColumn(), console=console,
    )  # fmt: skip
    with progress:
        task = progress.add_task(experiment, total=None)

        def on_run(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        result, _, info = reproduce(
            experiment, series, runs, out, base_seed=seed, jobs=jobs, backend=backend,
            scheduler=scheduler, on_run=on_run, chunk=chunk,
        )  # fmt: skip
    console.print(
        f"{result.ran} runs done now, {result.skipped} found finished; "
        f"{info['seconds']:.0f} s. Wrote {out}/results.csv, summary.csv, summary.json and "
        f"{experiment}.png"
    )
    typer.echo(json.dumps(info["headline"], indent=2))


@reproduce_app.command("bandit")
@friendly_errors
def reproduce_bandit(
    runs: int = typer.Option(1000, "--runs", help="Independent runs per (problem, p*)."),
    samples: int = typer.Option(200, "--samples", help="Trials per run (N)."),
    p_star_grid: str = typer.Option(
        "0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1", "--p-star-grid", help="p* values."
    ),
    record_every: int = typer.Option(5, "--record-every", help="Record θ* every k trials."),
    out: Path = typer.Option(Path("results/bandit"), "--out", help="Output folder."),
    jobs: int = typer.Option(2, "--jobs", help="Parallel worker processes."),
    backend: str = typer.Option("loky", "--backend", help="loky (local), dask or serial."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address."),
    seed: int = typer.Option(0, "--seed", help="Base seed of the sweep."),
    quick: bool = typer.Option(False, "--quick", help="A few runs and trials: a figure fast."),
) -> None:
    """Paper §4.1: HT and HF bandits, mean value of θ* over (N, p*) — Figure 3."""
    from scarce.experiments.paper import bandit_series

    if quick:
        runs, samples, record_every = min(runs, 40), min(samples, 50), 5
        p_star_grid = "0,0.25,0.5,0.75,1"
    if samples < 1:
        raise ValueError(f"--samples must be >= 1, got {samples}")
    series = bandit_series(samples, _parse_grid(p_star_grid), record_every)
    # one bandit run takes ~10 ms: send 20 at a time so dispatch does not dominate
    _run_reproduce("bandit", series, runs, out, jobs, backend, scheduler, seed, chunk=20)


@reproduce_app.command("load-unload")
@friendly_errors
def reproduce_load_unload(
    runs: int = typer.Option(80, "--runs", help="Independent runs per series."),
    samples: int = typer.Option(300, "--samples", help="Trials per run."),
    record_every: int = typer.Option(1, "--record-every", help="Record θ* every k trials."),
    restarts: int = typer.Option(
        2, "--restarts", help="Random restarts per optimisation (besides θ* and the best trial)."
    ),
    tol: float = typer.Option(1e-4, "--tol", help="Relative tolerance of each L-BFGS climb."),
    out: Path = typer.Option(Path("results/load-unload"), "--out", help="Output folder."),
    jobs: int = typer.Option(2, "--jobs", help="Parallel worker processes."),
    backend: str = typer.Option("loky", "--backend", help="loky (local), dask or serial."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address."),
    seed: int = typer.Option(0, "--seed", help="Base seed of the sweep."),
    quick: bool = typer.Option(False, "--quick", help="A few runs and trials: a figure fast."),
) -> None:
    """Paper §5.2: reactive, FSC-2/3/4 and REINFORCE on load-unload — Figure 5."""
    from scarce.experiments.paper import load_unload_series

    if quick:
        runs, samples = min(runs, 4), min(samples, 30)
    if samples < 1:
        raise ValueError(f"--samples must be >= 1, got {samples}")
    if restarts < 0:
        raise ValueError(f"--restarts must be >= 0, got {restarts}")
    if not 0 < tol < 1:
        raise ValueError(f"--tol must be in (0, 1), got {tol}")
    series = load_unload_series(samples, record_every, restarts, tol)
    _run_reproduce("load-unload", series, runs, out, jobs, backend, scheduler, seed)


if __name__ == "__main__":  # pragma: no cover
    app()
