"""``scarce bound`` (paper §5) and ``scarce reproduce`` (the paper's experiments)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from scarce.cli._app import app, choice, console, friendly_errors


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
    as_json: bool = typer.Option(
        False, "--json", help="Print one JSON object on stdout.", metavar=""
    ),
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
        "horizon": horizon,
        "epsilon": epsilon,
        "delta": delta,
        "v_max": v_max,
        "c_low": c_low,
        "c_high": c_high,
        "metric_entropy": metric_entropy,
        "covering_number": cov,
        "vc_dim": vc_dim,
        "eta": eta,
        "eta_value": bounds.eta_value(horizon, c_low, c_high, eta_choice),
        "likelihood_ratio": lr,
        "reusable_trajectories": rt,
        "wis_pac_samples": pac,
        "wis_pac_delta": bounds.wis_pac_delta(
            pac, epsilon, horizon, c_low, c_high, v_max, cov, eta=eta_choice
        ),
    }
    if plot is not None:
        from scarce.experiments.plots import plot_bounds

        plot_bounds(
            plot,
            epsilon=epsilon,
            delta=delta,
            v_max=v_max,
            c_low=c_low,
            metric_entropy=metric_entropy,
            vc_dim=vc_dim,
            max_horizon=max(2 * horizon, 20),
        )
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
    experiment: str,
    series: list[Any],
    runs: int,
    out: Path,
    jobs: int,
    backend: str,
    scheduler: str | None,
    seed: int,
    chunk: int = 1,
) -> None:
    from scarce.experiments.paper import reproduce

    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    choice("--backend", backend, ("loky", "dask", "serial"))
    progress = Progress(
        TextColumn(f"[bold]{experiment}[/]"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    )
    with progress:
        task = progress.add_task(experiment, total=None)

        def on_run(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        result, _, info = reproduce(
            experiment,
            series,
            runs,
            out,
            base_seed=seed,
            jobs=jobs,
            backend=backend,
            scheduler=scheduler,
            on_run=on_run,
            chunk=chunk,
        )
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
    quick: bool = typer.Option(
        False, "--quick", help="A few runs and trials: a figure fast.", metavar=""
    ),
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
    quick: bool = typer.Option(
        False, "--quick", help="A few runs and trials: a figure fast.", metavar=""
    ),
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
