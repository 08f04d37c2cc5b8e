r"""Sweeps of independent ``learn`` runs: parallel (joblib or Dask), resumable, reproducible.

A sweep is a list of :class:`Series` (one learning configuration on one
problem) times ``runs`` independent runs. Each run records the **exact**
value of θ* after every trial (or on a grid of trial counts) as rows
``problem, series, p_star, run, n, value``.

* **Reproducible**: run ``r`` of a series draws everything from
  ``numpy.random.SeedSequence(base_seed, spawn_key=(crc32(series key), r))``,
  never from execution order, so every backend gives the same numbers.
* **Paired** (``Series.paired``): run ``r`` of every paired series on the same
  problem draws from one seed, the problem's rather than the series', and its
  trials' noise from their own streams (``LearnConfig.trial_seed``): two
  configurations meet the same noise at every trial (common random numbers),
  so their difference is theirs, not their streams'.
* **Resumable**: each finished run is written to its own CSV file by an atomic
  rename (a run's rows appear whole or not at all); a rerun skips runs whose
  file exists, and ``results.csv`` is rebuilt from the run files, sorted, with
  no duplicates. An interrupted sweep loses at most the runs in flight.
* **Parallel**: ``backend="loky"`` (processes on this machine, ``jobs`` of
  them) or ``backend="dask"`` (a ``distributed`` cluster at ``scheduler``, or
  a ``LocalCluster`` started for the sweep).
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scarce._validate import check_probability
from scarce.envs.registry import make, model_of
from scarce.experiments.bandit import bandit_curve, supports_fast_bandit
from scarce.learning import LearnConfig, learn
from scarce.policies.fsc import parse_policy

__all__ = [
    "AS_MEASURED",
    "COLUMNS",
    "Row",
    "Series",
    "SweepResult",
    "collect",
    "pending_runs",
    "run_one",
    "run_seed",
    "run_sweep",
    "trial_seed_of",
]

COLUMNS = ("problem", "series", "p_star", "run", "n", "value")


class Row(NamedTuple):
    """One result row: the exact value of θ* of ``series`` run ``run`` after ``n`` trials."""

    problem: str
    series: str
    p_star: float
    run: int
    n: int
    value: float


#: LearnConfig fields a run sets from the series itself, never from its ``options``.
_SET_BY_SERIES: dict[str, str] = {
    "p_star": "the Series field p_star",
    "estimator": "the Series field estimator",
    "algorithm": "the Series field algorithm",
    "restarts": "the Series field restarts",
    "lr": "the Series field lr",
    "exact_every": "the Series field record_every",
    "trial_seed": "paired=True (each run's trial_seed then follows the problem and the run)",
}


def _check_options(options: tuple[tuple[str, Any], ...]) -> None:
    """``options``: (name, value) pairs of LearnConfig fields, each once, none of those a run
    sets from the series itself."""
    known = {f.name for f in fields(LearnConfig)}
    seen: set[str] = set()
    for item in options:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
            raise ValueError(f"Series options are (name, value) pairs, got {item!r}")
        name = item[0]
        if name in _SET_BY_SERIES:
            raise ValueError(
                f"Series options must not set {name!r}: a run sets it from the series; "
                f"use {_SET_BY_SERIES[name]}"
            )
        if name not in known:
            raise ValueError(f"Series option {name!r} is not a LearnConfig field")
        if name in seen:
            raise ValueError(f"Series option {name!r} is given twice")
        seen.add(name)


@dataclass(frozen=True)
class Series:
    """One learning configuration on one problem (a line or a cell of a figure).

    ``options`` are further :class:`~scarce.LearnConfig` fields; without an
    ``explore`` (``gate``) entry a series uses the paper's uniform exploration
    (no evidence gate), whatever :func:`scarce.learn`'s defaults are.
    ``paired``: the runs' seeds follow the problem, not the series, and every
    trial's noise its own stream (:func:`run_seed`): the series is paired with
    every other paired one on the problem (False: its own streams, as every
    series measured before pairing existed — its key, and so its seeds, are
    unchanged).
    """

    problem: str
    series: str
    policy: str = "fsc:2"
    floor: float = 0.0
    algorithm: str = "proxy"
    estimator: str = "wis"
    p_star: float = 0.5
    samples: int = 300
    lr: float = 0.1
    restarts: int = 2
    horizon: int | None = None
    record_every: int = 1
    options: tuple[tuple[str, Any], ...] = field(default=())
    paired: bool = False

    def __post_init__(self) -> None:
        check_probability("p_star", self.p_star)
        _check_options(self.options)
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples!r}")
        if self.record_every < 1:
            raise ValueError(f"record_every must be >= 1, got {self.record_every!r}")

    def key(self) -> str:
        """Canonical text of every field: the identity used for seeds and file names
        (``paired`` only where set: an unpaired series keeps the key it had before it)."""
        items = asdict(self)
        if not self.paired:
            del items["paired"]
        return repr(sorted(items.items()))

    def problem_key(self) -> str:
        """What paired series share: the problem and its horizon."""
        return repr((self.problem, self.horizon))

    def slug(self) -> str:
        """File-system name: readable prefix plus a hash of :meth:`key`."""

        def clean(text: str) -> str:
            return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)

        label = f"{clean(Path(self.problem).name)}_{clean(self.series)}"
        return f"{label}_p{self.p_star:g}_{zlib.crc32(self.key().encode()):08x}"


def run_seed(base_seed: int, series: Series, run: int) -> np.random.SeedSequence:
    """The seed sequence of one run: from (base seed, series, run index) only — for a
    ``paired`` series from (base seed, problem, run index), the learner's generator its
    first child and the trials' :attr:`~scarce.LearnConfig.trial_seed` from the second
    (:func:`trial_seed_of`)."""
    if series.paired:
        return _paired_seed(base_seed, series, run, 0)
    return np.random.SeedSequence(base_seed, spawn_key=(zlib.crc32(series.key().encode()), run))


def _paired_seed(base_seed: int, series: Series, run: int, child: int) -> np.random.SeedSequence:
    """Child ``child`` of a paired run's seed: from (base seed, problem, run index) only."""
    key = zlib.crc32(series.problem_key().encode())
    return np.random.SeedSequence(base_seed, spawn_key=(key, run, child))


def trial_seed_of(base_seed: int, series: Series, run: int) -> int | None:
    """The ``trial_seed`` of one run of a ``paired`` series (None for an unpaired one)."""
    if not series.paired:
        return None
    state = _paired_seed(base_seed, series, run, 1).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))  # < 2**63


def _recorded(series: Series) -> np.ndarray:
    n = np.arange(1, series.samples + 1)
    keep = (n % series.record_every == 0) | (n == series.samples)
    return n[keep]


#: What a learning option a series (or a tuning row) leaves unsaid meant when the rows were
#: measured, whatever :func:`scarce.learn`'s default is now: every decision's ratio, and
#: ``pdwis-dr``'s table control variate with the estimate's gradient alone (a fitted model,
#: where a row names one, of 8 hidden states), Adam's steps unweighted by the noise with
#: Adam's own β₂, the first θ* as drawn, no test of the model's step (nor its fallback),
#: no fresh start after a stall (and a challenger held against θ*'s estimate), no plan in
#: the fitted model.
AS_MEASURED: dict[str, Any] = {
    "window": 0,
    "control": "table",
    "model_states": 8,
    "model_gradient": 0.0,
    "snr": 0.0,
    "init_scale": 1.0,
    "beta2": 0.999,
    "model_test": 0.0,
    "model_fallback": 0.0,
    "stall_restarts": 0,
    "stall_judge": "estimate",
    "model_plans": (),
    "model_plan_restarts": 0,
    "model_plan_iter": 50,
    "model_plan_history": 0,
}


def series_options(series: Series) -> dict[str, Any]:
    """``series.options`` with what a series leaves unsaid pinned to what it meant when it
    was measured, whatever :func:`scarce.learn`'s defaults are now: the paper's uniform
    exploration, no evidence gate, coordinate search in random order, per-decision ratios
    over every decision, and ``pdwis-dr``'s table control variate with the estimate's
    gradient alone (the fitted model only where a series names it), so a series' numbers
    never change with those defaults."""
    options = dict(series.options)
    options.setdefault("explore", "uniform")
    options.setdefault("gate", 0.0)
    options.setdefault("explore_bonus", None)
    return {**AS_MEASURED, **options}


def run_one(series: Series, run: int, base_seed: int = 0) -> list[Row]:
    """Execute one run and return its rows (exact value of θ* at each recorded n)."""
    rng = np.random.default_rng(run_seed(base_seed, series, run))
    env = make(series.problem, **({} if series.horizon is None else {"horizon": series.horizon}))
    model = model_of(env)
    if model is None:
        raise ValueError(f"{series.problem!r} has no model: sweeps record exact values")
    policy = parse_policy(series.policy, model.n_observations, model.n_actions, floor=series.floor)
    ns = _recorded(series)
    options = series_options(series)
    if (
        series.algorithm == "proxy"
        and series.estimator == "wis"
        and options["explore"] == "uniform"
        and options.get("lcb", 0.0) == 0.0
        and supports_fast_bandit(model, policy)
        and not series.paired  # the fast path draws the trials from the run's stream
    ):
        curve = bandit_curve(model, policy, series.samples, series.p_star, rng)
    else:
        config = LearnConfig(
            p_star=series.p_star,
            estimator=series.estimator,  # type: ignore[arg-type]  # LearnConfig checks it
            algorithm=series.algorithm,
            restarts=series.restarts,
            lr=series.lr,
            exact_every=series.record_every,
            trial_seed=trial_seed_of(base_seed, series, run),
            **options,
        )
        curve = learn(env, policy, series.samples, config, seed=rng).curve
    return [
        Row(series.problem, series.series, series.p_star, run, int(n), float(curve[n - 1]))
        for n in ns
    ]


# ------------------------------------------------------------------ storage
def _run_path(out: Path, series: Series, run: int) -> Path:
    return out / "runs" / series.slug() / f"{run:05d}.csv"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".csv")
    # mkstemp makes the file 0600; give it the mode an ordinary write would (0666 & ~umask)
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _rows_text(rows: Iterable[Row], header: bool = True) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header:
        writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow([r.problem, r.series, repr(r.p_star), r.run, r.n, repr(r.value)])
    return buf.getvalue()


def _read_rows(path: Path) -> list[Row]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        return [
            Row(
                d["problem"],
                d["series"],
                float(d["p_star"]),
                int(d["run"]),
                int(d["n"]),
                float(d["value"]),
            )
            for d in reader
        ]


def pending_runs(out: Path, series: Iterable[Series], runs: int) -> list[tuple[Series, int]]:
    """The (series, run) pairs of a sweep without a finished run file in ``out``."""
    return [(s, r) for s in series for r in range(runs) if not _run_path(out, s, r).exists()]


def collect(out: Path, series: Iterable[Series], runs: int) -> list[Row]:
    """All finished rows of the sweep in ``out``, sorted, each run once."""
    rows: list[Row] = []
    for s in series:
        for r in range(runs):
            path = _run_path(out, s, r)
            if path.exists():
                rows.extend(_read_rows(path))
    rows.sort(key=lambda x: (x.problem, x.series, x.p_star, x.run, x.n))
    return rows


class SweepResult(NamedTuple):
    """Where the results are, how many runs were done now and how many were already there."""

    results: Path
    rows: list[Row]
    ran: int
    skipped: int


def _execute(
    tasks: list[tuple[Series, int]],
    base_seed: int,
    jobs: int,
    backend: str,
    scheduler: str | None,
    chunk: int = 1,
) -> Iterator[list[tuple[Series, int, list[Row]]]]:
    """Yield the rows of each chunk of ``chunk`` runs as it finishes (any order)."""
    if not tasks:
        return
    if backend == "serial" or (backend == "loky" and jobs == 1):
        for s, r in tasks:
            yield [(s, r, run_one(s, r, base_seed))]
        return
    from joblib import Parallel, delayed, parallel_config

    def calls() -> Iterator[Any]:
        return (
            delayed(_task)(tasks[i : i + chunk], base_seed) for i in range(0, len(tasks), chunk)
        )

    if backend == "loky":
        parallel = Parallel(n_jobs=jobs, return_as="generator_unordered", batch_size=1)
        yield from parallel(calls())
        return
    if backend != "dask":
        raise ValueError(f"backend must be loky, dask or serial; got {backend!r}")
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - dask is a dependency
        raise ValueError("the dask backend needs `pip install 'dask[distributed]'`") from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=max(1, jobs),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        with parallel_config(backend="dask"):
            parallel = Parallel(n_jobs=-1, return_as="generator_unordered", batch_size=1)
            yield from parallel(calls())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _task(chunk: list[tuple[Series, int]], base_seed: int) -> list[tuple[Series, int, list[Row]]]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # one process per core: no nested threads
        return [(s, r, run_one(s, r, base_seed)) for s, r in chunk]


def run_sweep(
    series: list[Series],
    runs: int,
    out: str | Path,
    *,
    base_seed: int = 0,
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    on_run: Callable[[int, int], None] | None = None,
    chunk: int = 1,
) -> SweepResult:
    """Run every (series, run) not yet finished in ``out``; write ``out/results.csv``.

    ``on_run(done, total)`` is called after each finished run (progress bars).
    ``chunk`` runs go to a worker at a time (parallel backends): more than 1
    for runs of milliseconds, whose dispatch would otherwise cost as much as
    the run; each run is still written to its own file, so the rows are the
    same and an interrupted sweep loses at most the chunks in flight.
    Returns the path of ``results.csv``, its rows, and the counts of runs done
    now and found finished.
    """
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs!r}")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs!r}")
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk!r}")
    if backend not in ("loky", "dask", "serial"):
        raise ValueError(f"backend must be loky, dask or serial; got {backend!r}")
    keys = [s.key() for s in series]
    if len(set(keys)) != len(keys):
        raise ValueError("two series of the sweep are identical")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    todo = pending_runs(root, series, runs)
    total = len(series) * runs
    done = total - len(todo)
    skipped = done
    if on_run is not None:
        on_run(done, total)
    for finished in _execute(todo, base_seed, jobs, backend, scheduler, chunk):
        for s, r, rows in finished:
            _write_atomic(_run_path(root, s, r), _rows_text(rows))
        done += len(finished)
        if on_run is not None:
            on_run(done, total)
    rows = collect(root, series, runs)
    results = root / "results.csv"
    _write_atomic(results, _rows_text(rows))
    return SweepResult(results, rows, done - skipped, skipped)
