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
        "load-unload from the uniform controller",
        "load-unload best within ±3",
    ]
    for line, n in zip(lines[:3], (2, 2, 1), strict=True):
        scores = [float(x) for x in re.findall(r"-?\d+\.\d+", line.split("[")[1].split("]")[0])]
        assert len(scores) == n and all(-0.01 <= s <= 1.0 + 1e-6 for s in scores)
        found = int(re.search(rf"(\d+) of {n} above 0.9", line).group(1))  # type: ignore[union-attr]
        assert found == sum(s > 0.9 for s in scores)
    # the box's best is no better than the unboxed optimum, and above every boxed climb's end
    boxed = float(lines[3].split(": ")[1])
    ends = [
        float(x)
        for line in lines[:3]
        for x in re.findall(r"-?\d+\.\d+", line.split("[")[1].split("]")[0])
    ]
    assert max(ends) - 1e-3 <= boxed <= 1.0 + 1e-6
