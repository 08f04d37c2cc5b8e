r"""Cassandra's ``.POMDP`` file format (pomdp-solve, SARSOP, most published benchmarks).

:func:`read_pomdp` parses the whole grammar of pomdp-solve's parser with a
LALR grammar (lark): the preamble in any order (``discount``, ``values:
reward|cost``, ``states``, ``actions``, ``observations`` as a count or a list
of names); ``start:`` as a vector, ``uniform``, a state name, ``start
include:`` / ``start exclude:`` (no ``start`` means uniform); ``T:``, ``O:``
and ``R:`` entries as single entries, rows or full matrices, with
``identity``, ``uniform`` and (in transition rows) ``reset``; names or
0-based indices and ``*`` wildcards; later lines override earlier ones; ``#``
comments; ``values: cost`` negates the rewards. Rows must sum to 1 within
1e-5. Errors are :class:`PomdpFileError` with file, line and column.

The format has no observation before the first action; the model gets one
extra observation named ``start`` (the last index) that the agent sees at the
first step and never again. :func:`write_pomdp` writes a model back (dropping
that extra observation when it is there).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from scarce.envs.model import FILE_ROW_TOLERANCE, TabularPOMDP

__all__ = ["START_OBSERVATION", "PomdpFileError", "read_pomdp", "write_pomdp"]

#: Name of the observation added for the first step.
START_OBSERVATION = "start"

_GRAMMAR = r"""
    start: preamble start_state? param_spec*

    preamble: param_type*
    ?param_type: discount | values | states | actions | observations
    discount: "discount" ":" number
    values: "values" ":" VALUE_KIND
    VALUE_KIND: "reward" | "cost"
    states: "states" ":" size_or_names
    actions: "actions" ":" size_or_names
    observations: "observations" ":" size_or_names
    size_or_names: INT          -> count
                 | STRING+      -> names

    start_state: "start" ":" u_matrix                -> start_vector
               | "start" ":" STRING                  -> start_name
               | "start" "include" ":" ident+        -> start_include
               | "start" "exclude" ":" ident+        -> start_exclude

    ?param_spec: t_spec | o_spec | r_spec
    t_spec: "T" ":" ident ":" ident ":" ident prob   -> t_entry
          | "T" ":" ident ":" ident u_matrix         -> t_row
          | "T" ":" ident ui_matrix                  -> t_matrix
    o_spec: "O" ":" ident ":" ident ":" ident prob   -> o_entry
          | "O" ":" ident ":" ident u_matrix         -> o_row
          | "O" ":" ident ui_matrix                  -> o_matrix
    r_spec: "R" ":" ident ":" ident ":" ident ":" ident number -> r_entry
          | "R" ":" ident ":" ident ":" ident numbers          -> r_row
          | "R" ":" ident ":" ident numbers                    -> r_matrix

    ui_matrix: "uniform" -> uniform | "identity" -> identity | prob+ -> probs
    u_matrix: "uniform" -> uniform | "reset" -> reset | prob+ -> probs
    numbers: number+
    ident: INT | STRING | ASTERISK
    prob: INT | FLOAT
    number: SIGN? (INT | FLOAT)

    ASTERISK: "*"
    SIGN: "+" | "-"
    FLOAT: /[0-9]+\.[0-9]*([eE][+-]?[0-9]+)?/ | /\.[0-9]+([eE][+-]?[0-9]+)?/
         | /[0-9]+[eE][+-]?[0-9]+/
    INT: /[0-9]+/
    STRING: /[a-zA-Z][a-zA-Z0-9_\-]*/
    COMMENT: /#[^\n]*/
    %import common.WS
    %ignore WS
    %ignore COMMENT
"""

_PARSER = Lark(_GRAMMAR, parser="lalr", propagate_positions=True, maybe_placeholders=False)

_EXPECTED_NAMES = {
    "COLON": "':'", "INT": "an integer", "FLOAT": "a number", "STRING": "a name",
    "ASTERISK": "'*'", "SIGN": "a sign", "VALUE_KIND": "reward or cost", "$END": "end of file",
}  # fmt: skip


class PomdpFileError(ValueError):
    """A syntax or semantic error in a ``.POMDP`` file, with its position."""

    def __init__(self, source: str, line: int | None, column: int | None, message: str) -> None:
        where = source if line is None else f"{source}:{line}:{column or 1}"
        super().__init__(f"{where}: {message}")
        self.source = source
        self.line = line
        self.column = column


def _describe_expected(expected: Any) -> str:
    names = sorted({_EXPECTED_NAMES.get(e, repr(e.strip('"').lower())) for e in expected})
    return ", ".join(names[:8]) + (" …" if len(names) > 8 else "")


def _position(node: Tree | Token) -> tuple[int | None, int | None]:
    if isinstance(node, Token):
        return node.line, node.column
    meta = node.meta
    return (getattr(meta, "line", None), getattr(meta, "column", None))


class _Builder:
    """Walks the parse tree in file order and fills the arrays."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.discount = 1.0
        self.cost = False
        self.names: dict[str, list[str]] = {}
        self.sizes: dict[str, int] = {}

    def fail(self, node: Tree | Token, message: str) -> PomdpFileError:
        line, col = _position(node)
        return PomdpFileError(self.source, line, col, message)

    # ----------------------------------------------------------- preamble
    def preamble(self, tree: Tree) -> None:
        for item in tree.children:
            kind = item.data
            if kind == "discount":
                value = self.number(item.children[0])
                if not 0.0 < value <= 1.0:
                    raise self.fail(item, f"discount must be in (0, 1], got {value:g}")
                self.discount = value
            elif kind == "values":
                self.cost = str(item.children[0]) == "cost"
            else:
                spec = item.children[0]
                if spec.data == "count":
                    n = int(str(spec.children[0]))
                    if n < 1:
                        raise self.fail(spec, f"{kind} must be at least 1, got {n}")
                    self.sizes[kind] = n
                    self.names[kind] = [str(i) for i in range(n)]
                else:
                    labels = [str(t) for t in spec.children]
                    if len(set(labels)) != len(labels):
                        raise self.fail(spec, f"{kind} lists a name twice")
                    self.sizes[kind] = len(labels)
                    self.names[kind] = labels
        for kind in ("states", "actions", "observations"):
            if kind not in self.sizes:
                line, col = _position(tree) if tree.children else (1, 1)
                raise PomdpFileError(self.source, line, col, f"the preamble has no '{kind}:' line")
        self.n_s, self.n_a, self.n_o = (
            self.sizes["states"],
            self.sizes["actions"],
            self.sizes["observations"],
        )
        self.start = np.full(self.n_s, 1.0 / self.n_s)
        self.T = np.zeros((self.n_a, self.n_s, self.n_s))
        self.O = np.zeros((self.n_a, self.n_s, self.n_o))
        self.R = np.zeros((self.n_a, self.n_s, self.n_s, self.n_o))
        self.reset = np.zeros((self.n_a, self.n_s), dtype=bool)

    # -------------------------------------------------------------- atoms
    def number(self, node: Tree) -> float:
        parts = node.children
        sign = -1.0 if len(parts) == 2 and str(parts[0]) == "-" else 1.0
        return sign * float(str(parts[-1]))

    def probs(self, nodes: list[Tree]) -> np.ndarray:
        return np.array([float(str(p.children[0])) for p in nodes])

    def index(self, node: Tree, kind: str) -> list[int] | slice:
        tok = node.children[0]
        assert isinstance(tok, Token)
        if tok.type == "ASTERISK":
            return slice(None)
        text = str(tok)
        size = self.sizes[kind]
        if tok.type == "INT":
            i = int(text)
            if not 0 <= i < size:
                raise self.fail(tok, f"{kind[:-1]} index {i} is outside 0..{size - 1}")
            return [i]
        try:
            return [self.names[kind].index(text)]
        except ValueError:
            known = ", ".join(self.names[kind][:10])
            raise self.fail(tok, f"unknown {kind[:-1]} {text!r} (known: {known})") from None

    def matrix(self, node: Tree, shape: tuple[int, ...], what: str) -> np.ndarray:
        kind = node.data
        if kind == "uniform":
            return np.full(shape, 1.0 / shape[-1])
        if kind == "identity":
            if len(shape) != 2 or shape[0] != shape[1]:
                raise self.fail(node, f"identity needs a square matrix, {what} is {shape}")
            return np.eye(shape[0])
        values = (
            self.probs(node.children)
            if kind == "probs"
            else np.array([self.number(c) for c in node.children])
        )
        expected = int(np.prod(shape))
        if values.size != expected:
            dims = " x ".join(str(s) for s in shape)
            raise self.fail(node, f"{what} needs {expected} numbers ({dims}), found {values.size}")
        return values.reshape(shape)

    # ------------------------------------------------------------ entries
    def start_state(self, node: Tree) -> None:
        kind = node.data
        if kind == "start_vector":
            body = node.children[0]
            if body.data == "reset":
                raise self.fail(body, "'reset' is not allowed in start:")
            self.start = self.matrix(body, (self.n_s,), "start")
        elif kind == "start_name":
            tok = node.children[0]
            name = str(tok)
            if name not in self.names["states"]:
                raise self.fail(tok, f"unknown state {name!r} in start:")
            self.start = np.zeros(self.n_s)
            self.start[self.names["states"].index(name)] = 1.0
        else:
            chosen = np.zeros(self.n_s, dtype=bool)
            for ident in node.children:
                chosen[self.index(ident, "states")] = True
            if kind == "start_exclude":
                chosen = ~chosen
            if not chosen.any():
                raise self.fail(node, "start exclude: leaves no state to start in")
            self.start = chosen / chosen.sum()

    def param(self, node: Tree) -> None:
        kind = node.data
        c = node.children
        if kind == "t_entry":
            a, s, s2 = (self.index(c[0], "actions"), self.index(c[1], "states"),
                        self.index(c[2], "states"))  # fmt: skip
            self.T[np.ix_(*_ranges((a, s, s2), self.T.shape))] = float(str(c[3].children[0]))
            self.reset[np.ix_(*_ranges((a, s), self.reset.shape))] = False
        elif kind == "t_row":
            a, s = self.index(c[0], "actions"), self.index(c[1], "states")
            ia, i_s = _ranges((a, s), self.reset.shape)
            if c[2].data == "reset":
                self.reset[np.ix_(ia, i_s)] = True
                return
            self.T[np.ix_(ia, i_s)] = self.matrix(c[2], (self.n_s,), "a transition row")
            self.reset[np.ix_(ia, i_s)] = False
        elif kind == "t_matrix":
            (ia,) = _ranges((self.index(c[0], "actions"),), (self.n_a,))
            self.T[ia] = self.matrix(c[1], (self.n_s, self.n_s), "a transition matrix")
            self.reset[ia] = False
        elif kind == "o_entry":
            a, s2, o = (self.index(c[0], "actions"), self.index(c[1], "states"),
                        self.index(c[2], "observations"))  # fmt: skip
            self.O[np.ix_(*_ranges((a, s2, o), self.O.shape))] = float(str(c[3].children[0]))
        elif kind == "o_row":
            a, s2 = self.index(c[0], "actions"), self.index(c[1], "states")
            if c[2].data == "reset":
                raise self.fail(c[2], "'reset' is only allowed in transition rows")
            ia, i_s = _ranges((a, s2), (self.n_a, self.n_s))
            self.O[np.ix_(ia, i_s)] = self.matrix(c[2], (self.n_o,), "an observation row")
        elif kind == "o_matrix":
            (ia,) = _ranges((self.index(c[0], "actions"),), (self.n_a,))
            self.O[ia] = self.matrix(c[1], (self.n_s, self.n_o), "an observation matrix")
        elif kind == "r_entry":
            idx = (self.index(c[0], "actions"), self.index(c[1], "states"),
                   self.index(c[2], "states"), self.index(c[3], "observations"))  # fmt: skip
            self.R[np.ix_(*_ranges(idx, self.R.shape))] = self.number(c[4])
        elif kind == "r_row":
            idx3 = (self.index(c[0], "actions"), self.index(c[1], "states"),
                    self.index(c[2], "states"))  # fmt: skip
            row = self.matrix(c[3], (self.n_o,), "a reward row")
            self.R[np.ix_(*_ranges(idx3, self.R.shape[:3]))] = row
        elif kind == "r_matrix":
            idx2 = (self.index(c[0], "actions"), self.index(c[1], "states"))
            block = self.matrix(c[2], (self.n_s, self.n_o), "a reward matrix")
            self.R[np.ix_(*_ranges(idx2, self.R.shape[:2]))] = block

    # -------------------------------------------------------------- build
    def model(self, tree: Tree, horizon: int | None, name: str) -> TabularPOMDP:
        parts = list(tree.children)
        self.preamble(parts.pop(0))
        for node in parts:
            if node.data.startswith("start_"):
                self.start_state(node)
            else:
                self.param(node)
        transitions = self.T.copy()
        for a, s in zip(*np.nonzero(self.reset), strict=True):
            transitions[a, s] = self.start
        for label, array, where in (
            ("start", self.start, ()),
            ("T", transitions, ("action", "state")),
            ("O", self.O, ("action", "end state")),
        ):
            sums = array.sum(axis=-1)
            bad = np.argwhere(np.abs(sums - 1.0) > FILE_ROW_TOLERANCE)
            if bad.size or np.any(array < 0):
                if bad.size:
                    idx = tuple(int(i) for i in bad[0])
                    total = float(sums[idx]) if idx else float(sums)
                else:
                    idx = tuple(int(i) for i in np.argwhere(array < 0)[0][:-1])
                    total = float(array[idx].sum()) if idx else float(array.sum())
                desc = ", ".join(f"{w} {self._name(w, i)}" for w, i in zip(where, idx, strict=True))
                raise PomdpFileError(
                    self.source, None, None,
                    f"{label} row ({desc or 'start'}) sums to {total:.6g}, not 1 "
                    f"(tolerance 1e-5), or holds a negative entry",
                )  # fmt: skip
        rewards = -self.R if self.cost else self.R
        # The extra observation the agent sees before its first action.
        n_o = self.n_o + 1
        observations = np.concatenate([self.O, np.zeros((self.n_a, self.n_s, 1))], axis=2)
        initial = np.zeros((self.n_s, n_o))
        initial[:, -1] = 1.0
        rewards = np.concatenate([rewards, np.zeros((self.n_a, self.n_s, self.n_s, 1))], axis=3)
        try:
            return TabularPOMDP(
                start=self.start, transitions=transitions, observations=observations,
                rewards=rewards, initial_observations=initial, discount=self.discount,
                horizon=horizon, state_names=tuple(self.names["states"]),
                action_names=tuple(self.names["actions"]),
                observation_names=(*self.names["observations"], START_OBSERVATION),
                name=name, row_tolerance=FILE_ROW_TOLERANCE,
            )  # fmt: skip
        except ValueError as exc:  # e.g. a reward of 1e999
            raise PomdpFileError(self.source, None, None, str(exc)) from None

    def _name(self, what: str, i: int) -> str:
        kind = {"action": "actions", "state": "states", "end state": "states"}[what]
        return repr(self.names[kind][i])


def _ranges(idx: tuple[list[int] | slice, ...], shape: tuple[int, ...]) -> list[Any]:
    return [list(range(n)) if isinstance(i, slice) else i for i, n in zip(idx, shape, strict=True)]


def _source_text(path_or_text: str | Path) -> tuple[str, str, str]:
    """(text, source label for errors, model name)."""
    if isinstance(path_or_text, Path) or (
        "\n" not in str(path_or_text) and Path(str(path_or_text)).suffix.lower() == ".pomdp"
    ):
        path = Path(path_or_text)
        if not path.exists():
            raise FileNotFoundError(f"no POMDP file at {path}")
        return path.read_text(), str(path), path.stem
    return str(path_or_text), "<text>", "pomdp"


def read_pomdp(path_or_text: str | Path, *, horizon: int | None = None) -> TabularPOMDP:
    """Parse a ``.POMDP`` file (a path, or the text itself) into a :class:`TabularPOMDP`.

    ``horizon`` sets the steps per trial (the format has none). Raises
    :class:`PomdpFileError` (a ``ValueError``) naming file, line, column and
    what was expected.
    """
    text, source, name = _source_text(path_or_text)
    try:
        tree = _PARSER.parse(text)
    except UnexpectedCharacters as exc:
        raise PomdpFileError(
            source, exc.line, exc.column,
            f"unexpected character {text[exc.pos_in_stream or 0]!r}; expected "
            f"{_describe_expected(exc.allowed or [])}",
        ) from None  # fmt: skip
    except UnexpectedToken as exc:
        got = "end of file" if exc.token.type == "$END" else repr(str(exc.token))
        raise PomdpFileError(
            source, exc.line, exc.column,
            f"unexpected {got}; expected {_describe_expected(exc.expected)}",
        ) from None  # fmt: skip
    except UnexpectedEOF as exc:
        raise PomdpFileError(
            source,
            None,
            None,
            f"unexpected end of file; expected {_describe_expected(exc.expected)}",
        ) from None
    except UnexpectedInput as exc:  # pragma: no cover - the three above cover lark's cases
        raise PomdpFileError(source, exc.line, exc.column, str(exc)) from None
    return _Builder(source).model(tree, horizon, name)


def _iter_lines(model: TabularPOMDP) -> Iterator[str]:
    has_start = (
        model.observation_names[-1] == START_OBSERVATION
        and np.all(model.initial_observations[:, -1] == 1.0)
        and np.all(model.observations[:, :, -1] == 0.0)
    )
    n_o = model.n_observations - 1 if has_start else model.n_observations
    if not has_start and not np.allclose(model.initial_observations, model.initial_observations[0]):
        raise ValueError(
            "the .POMDP format has no observation before the first action; this model's "
            "initial observations depend on the state and cannot be written"
        )
    yield f"# written by scarce: {model.name}"
    yield f"discount: {model.discount!r}"
    yield "values: reward"
    for key, names in (("states", model.state_names), ("actions", model.action_names),
                       ("observations", model.observation_names[:n_o])):  # fmt: skip
        safe = all(n and n[0].isalpha() and all(ch.isalnum() or ch in "_-" for ch in n)
                   for n in names)  # fmt: skip
        yield f"{key}: " + (" ".join(names) if safe and len(set(names)) == len(names)
                            else str(len(names)))  # fmt: skip
    yield "start: " + " ".join(repr(float(x)) for x in model.start)
    for a in range(model.n_actions):
        yield f"T: {a}"
        for s in range(model.n_states):
            yield " ".join(repr(float(x)) for x in model.transitions[a, s])
    for a in range(model.n_actions):
        yield f"O: {a}"
        for s in range(model.n_states):
            yield " ".join(repr(float(x)) for x in model.observations[a, s, :n_o])
    for a in range(model.n_actions):
        for s in range(model.n_states):
            block = model.rewards[a, s, :, :n_o]
            if np.any(block != 0.0):
                yield f"R: {a} : {s}"
                for s2 in range(model.n_states):
                    yield " ".join(repr(float(x)) for x in block[s2])


def write_pomdp(model: TabularPOMDP, path: str | Path) -> Path:
    """Write ``model`` in Cassandra's format (all numbers, full matrices); returns the path."""
    out = Path(path)
    out.write_text("\n".join(_iter_lines(model)) + "\n")
    return out
