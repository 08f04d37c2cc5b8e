"""benchmarks/ppo_third.py: the third-of-PPO table from finished races, reruns merged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.helpers import benchmark_script


def _race(folder: Path, lines: list[dict[str, object]], ppo: dict[str, object]) -> Path:
    folder.mkdir()
    doc = {"scales": {"p": {"uniform": 0.0, "optimum": 10.0}}, "lines": lines, "ppo": ppo}
    (folder / "race.json").write_text(json.dumps(doc))
    return folder


def test_the_table_merges_reruns_of_one_label_and_refuses_what_it_cannot_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = benchmark_script("ppo_third")
    line = {"problem": "p", "config": "row+crn", "mean_curve": [0.1, 0.5, 0.7], "final": 0.8}
    coarse = {"p": [[[5, 1.0], [10, 9.0]]]}
    race = _race(tmp_path / "race", [line], coarse)
    fine = _race(tmp_path / "fine", [], {"p": [[[1, 0.0], [2, 4.0], [5, 1.0], [10, 9.0]]]})
    argv = ["--race", str(race), "--config", "row", "--trials", "1,2,3"]
    # values 1, 5, 8 (the last point the unrounded final), reached within (0, 5], (5, 10] and
    # (5, 10] episodes: 3n = 3, 6 and 9 lie inside each
    alone = script.main([*argv, "--ppo", f"A={race}"])
    assert (
        alone.splitlines()[2]
        == "| p | 1 / 5 / 8 | 0–5 / 5–10 / 5–10 | 1: undecided, 2: undecided, 3: undecided |"
    )
    # the finer rerun of the same seeds: value 1 first reached within (1, 2] episodes
    table = script.main([*argv, "--ppo", f"A={race}", "--ppo", f"A={fine}"])
    assert (
        table.splitlines()[2]
        == "| p | 1 / 5 / 8 | 1–2 / 5–10 / 5–10 | 1: fails, 2: undecided, 3: undecided |"
    )
    assert "| p |" in capsys.readouterr().out
    for bad, message in (
        (
            ["--ppo", f"A={tmp_path}"],
            "race.json does not exist: give the folder of a finished race",
        ),
        (["--ppo", f"A={_race(tmp_path / 'none', [], {})}"], "none/race.json holds no PPO curves"),
        (["--ppo", str(race)], "write LABEL=DIR"),
        (["--ppo", f"A={fine}", "--problems", "q"], "no learner's curve or no PPO curves of ['q']"),
        ([], "give at least one --ppo LABEL=DIR"),
    ):
        with pytest.raises(SystemExit):
            script.main([*argv, *bad])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([*argv[:2], "--config", "nope", "--ppo", f"A={race}"])
    assert "has no lines of 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([*argv[:4], "--trials", "1,x", "--ppo", f"A={race}"])
    assert "--trials must be comma-separated integers" in capsys.readouterr().err
