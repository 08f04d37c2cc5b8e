"""benchmarks/anneal_pilot.py: the plain and the annealed climb's ends, scored."""

from __future__ import annotations

import re

import pytest

from tests.helpers import benchmark_script


def test_the_pilot_scores_both_climbs_from_the_same_starts(
    capsys: pytest.CaptureFixture[str],
) -> None:
    pilot = benchmark_script("anneal_pilot")
    pilot.main(
        ["--problems", "load-unload", "--starts", "2", "--anneal", "0.1", "--optimum-restarts", "3"]
    )
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == [
        "load-unload plain",
        "load-unload annealed (0.1,)",
    ]
    for line in lines:
        scores = [float(x) for x in re.findall(r"-?\d+\.\d+", line.split("[")[1].split("]")[0])]
        assert len(scores) == 2 and all(-0.01 <= s <= 1.0 + 1e-6 for s in scores)
        found = int(re.search(r"(\d+) of 2 above 0.9", line).group(1))  # type: ignore[union-attr]
        assert found == sum(s > 0.9 for s in scores)
