from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import scarce
from scarce.experiments.bandit import bandit_curve
from scarce.experiments.paper import summarise
from scarce.experiments.sweep import (
    Series,
    collect,
    pending_runs,
    run_one,
    run_seed,
    run_sweep,
    trial_seed_of,
)

SMALL = [
    Series("load-unload", "fsc-2", policy="fsc:2", samples=4, horizon=12),
    Series("load-unload", "reactive", policy="reactive", samples=4, horizon=12),
    Series("bandit-ht", "bandit-ht", policy="reactive", floor=0.2, p_star=0.0, samples=10),
]

#: the paper's configuration, which a series means unless it says otherwise
PAPER: dict[str, Any] = {
    "algorithm": "proxy",
    "explore": "uniform",
    "estimator": "wis",
    "gate": 0.0,
}


def read(path: Path) -> list[tuple[str, ...]]:
    with path.open() as fh:
        return sorted(tuple(r) for r in csv.reader(fh))


def test_seeds_depend_on_series_and_run_only() -> None:
    a = run_seed(0, SMALL[0], 3).generate_state(4)
    assert np.array_equal(a, run_seed(0, SMALL[0], 3).generate_state(4))
    assert not np.array_equal(a, run_seed(0, SMALL[0], 4).generate_state(4))
    assert not np.array_equal(a, run_seed(0, SMALL[1], 3).generate_state(4))
    assert not np.array_equal(a, run_seed(1, SMALL[0], 3).generate_state(4))


def test_paired_series_share_the_problems_seeds_and_unpaired_keep_theirs() -> None:
    a, b = (dataclasses.replace(s, paired=True) for s in SMALL[:2])  # two policies, one problem
    assert np.array_equal(run_seed(0, a, 3).generate_state(4), run_seed(0, b, 3).generate_state(4))
    assert trial_seed_of(0, a, 3) == trial_seed_of(0, b, 3) != trial_seed_of(0, a, 4)
    assert trial_seed_of(0, SMALL[0], 3) is None
    other = dataclasses.replace(a, horizon=13)  # another problem: other seeds
    assert trial_seed_of(0, other, 3) != trial_seed_of(0, a, 3)
    assert not np.array_equal(
        run_seed(0, a, 3).generate_state(4), run_seed(0, SMALL[0], 3).generate_state(4)
    )
    # an unpaired series' key, slug and seeds are what they were before pairing existed
    assert "paired" not in SMALL[0].key() and "paired" in a.key()
    assert SMALL[0].slug() == "load-unload_fsc-2_p0.5_ab7d6676"


def test_a_paired_run_is_learn_with_the_trials_own_noise() -> None:
    series = dataclasses.replace(SMALL[0], paired=True)
    rows = run_one(series, 2, base_seed=5)
    env = scarce.make("load-unload", horizon=12)
    rng = np.random.default_rng(run_seed(5, series, 2))
    policy = scarce.FiniteStateController(5, 2, 2)
    seed = trial_seed_of(5, series, 2)
    curve = scarce.learn(env, policy, 4, seed=rng, trial_seed=seed, **PAPER).curve
    np.testing.assert_allclose([r.value for r in rows], curve, rtol=1e-12)


def test_rows_are_exact_values_of_learn() -> None:
    rows = run_one(SMALL[0], 2, base_seed=5)
    env = scarce.make("load-unload", horizon=12)
    rng = np.random.default_rng(run_seed(5, SMALL[0], 2))
    policy = scarce.FiniteStateController(5, 2, 2)
    curve = scarce.learn(env, policy, 4, seed=rng, **PAPER).curve
    assert [r.n for r in rows] == [1, 2, 3, 4]
    np.testing.assert_allclose([r.value for r in rows], curve, rtol=1e-12)


def test_sweep_writes_results_and_resumes_without_duplicates(tmp_path: Path) -> None:
    first = run_sweep(SMALL, 3, tmp_path, base_seed=1)
    assert first.ran == 9 and first.skipped == 0
    assert len(first.rows) == 3 * (4 + 4 + 10)
    before = read(first.results)
    again = run_sweep(SMALL, 3, tmp_path, base_seed=1)
    assert again.ran == 0 and again.skipped == 9
    assert read(again.results) == before
    # lose two runs: only they are redone, with the same numbers
    files = sorted((tmp_path / "runs").rglob("*.csv"))
    for f in files[:2]:
        f.unlink()
    assert len(pending_runs(tmp_path, SMALL, 3)) == 2
    third = run_sweep(SMALL, 3, tmp_path, base_seed=1)
    assert third.ran == 2
    assert read(third.results) == before
    keys = [(r.series, r.run, r.n) for r in collect(tmp_path, SMALL, 3)]
    assert len(keys) == len(set(keys))
    # results.csv gets an ordinary file's mode, like its siblings (mkstemp made it 0600)
    import os

    mask = os.umask(0)
    os.umask(mask)
    assert first.results.stat().st_mode & 0o777 == 0o666 & ~mask


def test_parallel_backends_give_the_same_rows(tmp_path: Path) -> None:
    serial = run_sweep(SMALL, 2, tmp_path / "serial", backend="serial")
    loky = run_sweep(SMALL, 2, tmp_path / "loky", jobs=2, backend="loky")
    assert read(serial.results) == read(loky.results)


def test_chunked_runs_give_the_same_rows_and_files(tmp_path: Path) -> None:
    serial = run_sweep(SMALL, 3, tmp_path / "serial", backend="serial")
    seen: list[tuple[int, int]] = []
    chunked = run_sweep(
        SMALL,
        3,
        tmp_path / "chunked",
        jobs=2,
        chunk=2,
        on_run=lambda done, total: seen.append((done, total)),
    )
    assert read(serial.results) == read(chunked.results)
    assert chunked.ran == 3 * len(SMALL)
    assert pending_runs(tmp_path / "chunked", SMALL, 3) == []  # one file per run
    assert seen[0] == (0, 3 * len(SMALL)) and seen[-1] == (3 * len(SMALL), 3 * len(SMALL))


@pytest.mark.slow
def test_dask_backend_gives_the_same_rows(tmp_path: Path) -> None:
    serial = run_sweep(SMALL[:2], 2, tmp_path / "serial", backend="serial")
    dask = run_sweep(SMALL[:2], 2, tmp_path / "dask", jobs=2, backend="dask")
    assert read(serial.results) == read(dask.results)


def test_killed_sweep_resumes_to_the_same_results(tmp_path: Path) -> None:
    series = [Series("load-unload", "fsc-2", policy="fsc:2", samples=6, horizon=20)]
    reference = run_sweep(series, 6, tmp_path / "ref", backend="serial")
    out = tmp_path / "killed"
    code = (
        "import sys; from scarce.experiments.sweep import Series, run_sweep;"
        "s=[Series('load-unload','fsc-2',policy='fsc:2',samples=6,horizon=20)];"
        f"run_sweep(s, 6, {str(out)!r}, backend='serial')"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 120
    # finished run files only: in-flight ones are hidden temporaries (.tmp-*.csv)
    while time.time() < deadline and len(list((out / "runs").rglob("[0-9]*.csv"))) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = len(list((out / "runs").rglob("[0-9]*.csv")))
    assert 2 <= finished <= 6
    resumed = run_sweep(series, 6, out, backend="serial")
    assert resumed.ran == 6 - finished
    assert read(resumed.results) == read(reference.results)


def test_bad_sweeps() -> None:
    with pytest.raises(ValueError, match=r"p_star must be in \[0, 1\]"):
        Series("bandit-ht", "x", p_star=2.0)
    # options are LearnConfig fields the series does not set itself, each once (before,
    # trial_seed or lr here raised a TypeError of duplicate keywords in every run)
    for options, message in (
        ((("trial_seed", 3),), "must not set 'trial_seed': .* use paired=True"),
        ((("lr", 0.2),), "must not set 'lr': .* use the Series field lr"),
        ((("exact_every", 2),), "must not set 'exact_every': .* the Series field record_every"),
        ((("bogus", 1),), "Series option 'bogus' is not a LearnConfig field"),
        ((("lcb", 1.0), ("lcb", 0.0)), "Series option 'lcb' is given twice"),
        ((("lcb",),), r"Series options are \(name, value\) pairs, got \('lcb',\)"),
    ):
        with pytest.raises(ValueError, match=message):
            Series("bandit-ht", "x", options=options)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="two series of the sweep are identical"):
        run_sweep([SMALL[0], SMALL[0]], 1, "/tmp/never-written")
    with pytest.raises(ValueError, match="backend must be loky, dask or serial"):
        run_sweep(SMALL, 1, "/tmp/never-written", backend="ray")
    with pytest.raises(ValueError, match="chunk must be >= 1, got 0"):
        run_sweep(SMALL, 1, "/tmp/never-written", chunk=0)


def test_fast_bandit_matches_learn() -> None:
    policy = scarce.ReactivePolicy(1, 2, floor=0.2)
    for name in ("bandit-ht", "bandit-hf"):
        env = scarce.make(name)
        model = env.unwrapped.model  # type: ignore[attr-defined]
        for seed in range(6):
            for p_star in (0.0, 0.5, 1.0):
                fast = bandit_curve(model, policy, 40, p_star, np.random.default_rng(seed))
                slow = scarce.learn(  # the paper's configuration, as sweeps pin it
                    env, policy, 40, p_star=p_star, seed=seed, **PAPER
                ).curve
                np.testing.assert_allclose(fast, slow, atol=1e-9)


def test_summary_means_and_standard_errors() -> None:
    from scarce.experiments.sweep import Row

    rows = [Row("p", "s", 0.5, r, 1, v) for r, v in enumerate([1.0, 2.0, 3.0, 6.0])]
    (s,) = summarise(rows)
    assert s.mean == 3.0 and s.runs == 4
    assert s.se == pytest.approx(np.std([1, 2, 3, 6], ddof=1) / 2)
