from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import scarce
from scarce import PomdpFileError, read_pomdp, write_pomdp
from scarce.envs import pomdp_file
from scarce.envs.pomdp_file import START_OBSERVATION
from scarce.envs.registry import BENCHMARKS, benchmark_path

FILES = {
    "tiger.95": (2, 3, 2),
    "4x3.95": (11, 4, 6),
    "shuttle.95": (8, 3, 5),
    "cheese.95": (11, 4, 7),
    "loadunload": (10, 2, 3),
}


def path(name: str) -> Path:
    """The shipped file of a benchmark, by its file stem (``tiger.95``)."""
    return next(benchmark_path(k) for k, b in BENCHMARKS.items() if b.file == f"{name}.POMDP")


@pytest.mark.parametrize(("name", "sizes"), FILES.items())
def test_benchmark_files_sizes_and_rows(name: str, sizes: tuple[int, int, int]) -> None:
    m = read_pomdp(path(name))
    n_s, n_a, n_o = sizes
    assert (m.n_states, m.n_actions, m.n_observations) == (n_s, n_a, n_o + 1)
    assert m.discount == 0.95
    np.testing.assert_allclose(m.transitions.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(m.observations.sum(-1), 1.0, atol=1e-5)
    assert m.observation_names[-1] == START_OBSERVATION
    np.testing.assert_array_equal(m.initial_observations[:, -1], 1.0)
    np.testing.assert_array_equal(m.observations[:, :, -1], 0.0)


def test_tiger_always_listen_is_minus_20() -> None:
    m = read_pomdp(path("tiger.95"))
    table = np.zeros((1, m.n_observations, m.n_actions, 1))
    table[0, :, m.action_names.index("listen"), 0] = 1.0
    assert scarce.exact_value(m, table) == pytest.approx(-20.0, abs=1e-9)


@pytest.mark.parametrize("name", FILES)
def test_round_trip(tmp_path: Path, name: str) -> None:
    m = read_pomdp(path(name))
    m2 = read_pomdp(write_pomdp(m, tmp_path / "x.POMDP"))
    for key in ("start", "transitions", "observations", "rewards", "initial_observations"):
        np.testing.assert_array_equal(getattr(m, key), getattr(m2, key), err_msg=key)
    assert m2.discount == m.discount and m2.state_names == m.state_names


def test_make_builds_an_env_with_a_horizon() -> None:
    env = scarce.make(str(path("tiger.95")))
    assert env.unwrapped.model.horizon == 90  # type: ignore[attr-defined]
    env = scarce.make(str(path("tiger.95")), horizon=7)
    assert env.unwrapped.model.horizon == 7  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=0)
    assert obs == 2  # the extra 'start' observation comes first


def test_learn_cli_on_tiger_runs_end_to_end() -> None:
    from typer.testing import CliRunner

    from scarce.cli import app

    result = CliRunner().invoke(
        app, ["learn", str(path("tiger.95")), "--policy", "fsc:2", "--samples", "3", "--json"]
    )
    assert result.exit_code == 0, result.output
    assert '"exact_value"' in result.stdout


def test_grammar_features() -> None:
    text = """
values: cost
observations: 2
states: a b c
discount: .5
actions: 2
start include: a 2
T: * uniform
T: 0 : a reset
T: 1 : * : * 0
T: 1 : a : b 1
T: 1 : b
0 0 1
T: 1 : c : c 1e0
O: * uniform
O: 1 : c : 0 1
O: 1 : c : 1 0
R: * : * : * : * 2
R: 1 : a : b
-1 +3
R: 0 : c
1 2
3 4
5 6
"""
    m = read_pomdp(text)
    assert m.discount == 0.5
    np.testing.assert_allclose(m.start, [0.5, 0, 0.5])
    np.testing.assert_allclose(m.transitions[0, 0], m.start)  # reset
    np.testing.assert_allclose(m.transitions[0, 1], [1 / 3] * 3)
    np.testing.assert_allclose(m.transitions[1], [[0, 1, 0], [0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose(m.observations[1, 2, :2], [1, 0])
    # values: cost negates; later lines override earlier ones
    np.testing.assert_allclose(m.rewards[1, 0, 1, :2], [1, -3])
    np.testing.assert_allclose(m.rewards[0, 2, :, :2], -np.array([[1, 2], [3, 4], [5, 6]]))
    assert m.rewards[1, 1, 1, 0] == -2
    m2 = read_pomdp(text.replace("start include: a 2", "start exclude: b"))
    np.testing.assert_allclose(m2.start, [0.5, 0, 0.5])
    m3 = read_pomdp(text.replace("start include: a 2", "start: b"))
    np.testing.assert_allclose(m3.start, [0, 1, 0])


BASE = """discount: 0.9
states: 2
actions: 1
observations: 1
T: 0
identity
O: 0
uniform
"""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (BASE.replace("states: 2", "states 2"), r"<text>:2:8: unexpected '2'; expected ':'"),
        (BASE + "T: 0 : 5 : 0 1\n", r"<text>:9:8: state index 5 is outside 0..1"),
        (BASE + "T: 0 : x : 0 1\n", r"<text>:9:8: unknown state 'x'"),
        (BASE + "T: 0 : 0\n0.5 0.4\n", r"T row \(action '0', state '0'\) sums to 0.9"),
        (
            BASE + "T: 0\n1 0 0\n",
            r"<text>:10:1: a transition matrix needs 4 numbers \(2 x 2\), found 3",
        ),
        (BASE + "O: 0 : 0 reset\n", r"'reset' is only allowed in transition rows"),
        (BASE.replace("discount: 0.9", "discount: 1.5"), r"discount must be in \(0, 1\]"),
        (BASE.replace("actions: 1\n", ""), r"the preamble has no 'actions:' line"),
        (BASE + "T: 0 : 0 : 0 $\n", r"<text>:9:14: unexpected character '\$'"),
        (BASE + "R: 0 : 0 : 0 : 0 1e999\n", r"rewards contain non-finite values"),
    ],
)
def test_errors_name_line_column_and_expectation(text: str, message: str) -> None:
    with pytest.raises(PomdpFileError, match=message):
        read_pomdp(text)


def test_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.POMDP"
    bad.write_text("states: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 9 1\n")
    with pytest.raises(PomdpFileError, match=rf"{bad}:4:12: state index 9 is outside 0..1"):
        read_pomdp(bad)
    with pytest.raises(FileNotFoundError, match="no POMDP file at"):
        read_pomdp(tmp_path / "missing.POMDP")


_VALID = path("tiger.95").read_text()


@pytest.mark.parametrize("limit", [pomdp_file.DENSE_LIMIT, 0], ids=["dense", "sparse"])
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    edits=st.lists(
        st.tuples(
            st.integers(0, len(_VALID) - 1),
            st.integers(0, 6),
            st.sampled_from(
                [
                    "",
                    " ",
                    "\n",
                    ":",
                    "*",
                    "0",
                    "1.5",
                    "-",
                    "x",
                    "uniform",
                    "reset",
                    "T:",
                    "#",
                    ".",
                    "1e999",
                    "identity",
                    "start:",
                ]
            ),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_fuzzed_files_give_a_model_or_the_documented_error(
    edits: list[tuple[int, int, str]], limit: int
) -> None:
    text = _VALID
    for pos, cut, insert in edits:
        pos = min(pos, len(text))
        text = text[:pos] + insert + text[pos + cut :]
    old, pomdp_file.DENSE_LIMIT = pomdp_file.DENSE_LIMIT, limit
    try:
        model = read_pomdp(text)
    except PomdpFileError:
        return
    finally:
        pomdp_file.DENSE_LIMIT = old
    assert isinstance(model, scarce.TabularPOMDP) and model.is_sparse == (limit == 0)
