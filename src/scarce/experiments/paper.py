"""The paper's experiments (§4.1 bandits, §5.2 load-unload) as sweeps, summaries and figures."""

from __future__ import annotations

import json
import os
import platform
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scarce.experiments.sweep import Row, Series, SweepResult, run_sweep

__all__ = [
    "SummaryRow",
    "bandit_series",
    "load_unload_series",
    "reproduce",
    "summarise",
    "write_summary",
]

LOAD_UNLOAD_OPTIMUM = 13.0


def bandit_series(samples: int, p_star_grid: list[float], record_every: int = 10) -> list[Series]:
    """HT and HF, the paper's P(a1) ∈ [0.1, 0.9] policy, one series per p*."""
    return [
        Series(
            problem,
            problem,
            policy="reactive",
            floor=0.2,
            p_star=p,
            samples=samples,
            record_every=record_every,
        )
        for problem in ("bandit-ht", "bandit-hf")
        for p in p_star_grid
    ]


def load_unload_series(
    samples: int, record_every: int = 1, restarts: int = 2, tol: float = 1e-4
) -> list[Series]:
    """p* = 0.5: reactive, FSC-2/3/4 (proxy, WIS) and REINFORCE with an FSC-2 (Figure 5).

    Each optimisation climbs from θ*, the best trial's behaviour policy and
    ``restarts`` random policies, each climb stopping when an iteration gains
    less than ``tol`` (relative). ``tol`` = 1e-4 rather than learn's 1e-8: on
    24-seed pilots (FSC-2, 300 trials) it took 5.1 s of CPU per run instead of
    8.8 and ended higher (12.70 ± 0.13 against 12.17 ± 0.21; README).
    """
    # the paper's configuration, pinned: uniform exploration, plain WIS maximisation
    paper = (("explore", "uniform"), ("lcb", 0.0), ("tol", tol))
    out = [
        Series(
            "load-unload",
            name,
            policy=spec,
            samples=samples,
            record_every=record_every,
            restarts=restarts,
            options=paper,
        )
        for name, spec in (
            ("reactive", "reactive"),
            ("fsc-2", "fsc:2"),
            ("fsc-3", "fsc:3"),
            ("fsc-4", "fsc:4"),
        )
    ]
    out.append(
        Series(
            "load-unload",
            "reinforce fsc-2",
            policy="fsc:2",
            algorithm="reinforce",
            samples=samples,
            record_every=record_every,
            lr=0.1,
        )
    )
    return out


class SummaryRow(NamedTuple):
    """Mean and standard error of the exact value over runs, per (series, p*, n)."""

    problem: str
    series: str
    p_star: float
    n: int
    runs: int
    mean: float
    se: float


def summarise(rows: list[Row]) -> list[SummaryRow]:
    """Group rows by (problem, series, p*, n): mean and standard error over runs."""
    groups: dict[tuple[str, str, float, int], list[float]] = defaultdict(list)
    for r in rows:
        groups[(r.problem, r.series, r.p_star, r.n)].append(r.value)
    out = []
    for (problem, series, p, n), values in sorted(groups.items()):
        v = np.asarray(values)
        se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else 0.0
        out.append(SummaryRow(problem, series, p, n, int(v.size), float(v.mean()), se))
    return out


def write_summary(path: Path, summary: list[SummaryRow]) -> None:
    """``summary.csv``: one line per (problem, series, p*, n)."""
    lines = [",".join(SummaryRow._fields)]
    lines += [
        f"{s.problem},{s.series},{s.p_star!r},{s.n},{s.runs},{s.mean!r},{s.se!r}" for s in summary
    ]
    path.write_text("\n".join(lines) + "\n")


def _versions() -> dict[str, str]:
    import numba
    import scipy

    import scarce

    return {
        "scarce": scarce.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
    }


def headline(experiment: str, summary: list[SummaryRow]) -> dict[str, Any]:
    """The few numbers the README quotes."""
    if experiment == "bandit":
        out: dict[str, Any] = {}
        for problem in ("bandit-ht", "bandit-hf"):
            last_n = max(s.n for s in summary if s.problem == problem)
            out[problem] = {
                f"p*={s.p_star:g}": round(s.mean, 4)
                for s in summary
                if s.problem == problem and s.n == last_n
            }
            out[problem]["n"] = last_n
        return out
    out = {}
    for name in sorted({s.series for s in summary}):
        curve = {s.n: s.mean for s in summary if s.series == name}
        out[name] = {
            f"n={n}": round(curve[n], 3) for n in (10, 25, 50, 100, 150, 200, 300) if n in curve
        }
    return out


def _cpu_times() -> np.ndarray | None:
    """Machine-wide CPU seconds (busy, steal) so far, from ``/proc/stat``; None off Linux."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, fields[1:9])
        tick = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return None
    return np.array([user + nice + system + irq + softirq, steal], dtype=float) / tick


def _machine_use(before: np.ndarray | None, seconds: float) -> dict[str, float] | None:
    """CPU seconds the machine spent busy during the sweep and the share the host stole.

    A virtual machine's hypervisor can run other guests on "our" cores (steal
    time); wall-clock times of sweeps are only comparable at equal steal.
    """
    after = _cpu_times()
    if before is None or after is None:
        return None
    busy, steal = after - before
    cores = os.cpu_count() or 1
    return {
        "busy_cpu_seconds": round(float(busy), 1),
        "steal_share": round(float(steal / max(cores * seconds, 1e-9)), 3),
    }


def reproduce(
    experiment: str,
    series: list[Series],
    runs: int,
    out: str | Path,
    *,
    base_seed: int = 0,
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    on_run: Callable[[int, int], None] | None = None,
    plot: bool = True,
    chunk: int = 1,
) -> tuple[SweepResult, list[SummaryRow], dict[str, Any]]:
    """Run (or resume) a sweep, then write summary.csv, summary.json and the figure.

    ``chunk``: runs per worker task (:func:`scarce.experiments.sweep.run_sweep`).
    """
    root = Path(out)
    t0 = time.perf_counter()
    cpu0 = _cpu_times()
    result = run_sweep(
        series,
        runs,
        root,
        base_seed=base_seed,
        jobs=jobs,
        backend=backend,
        scheduler=scheduler,
        on_run=on_run,
        chunk=chunk,
    )
    seconds = time.perf_counter() - t0
    summary = summarise(result.rows)
    write_summary(root / "summary.csv", summary)
    info = {
        "experiment": experiment,
        "runs": runs,
        "base_seed": base_seed,
        "series": [asdict(s) for s in series],
        "backend": backend,
        "jobs": jobs,
        "chunk": chunk,
        "seconds": seconds,
        "machine": _machine_use(cpu0, seconds),
        "runs_done_now": result.ran,
        "runs_found_finished": result.skipped,
        "versions": _versions(),
        "headline": headline(experiment, summary),
    }
    (root / "summary.json").write_text(json.dumps(info, indent=2) + "\n")
    if plot:
        from scarce.experiments import plots

        if experiment == "bandit":
            plots.plot_bandit(root / "bandit.png", summary)
        else:
            plots.plot_load_unload(root / "load-unload.png", summary, LOAD_UNLOAD_OPTIMUM)
    return result, summary, info
