r"""Cassandra's ``.POMDP`` file format (pomdp-solve, SARSOP, most published benchmarks).

:func:`read_pomdp` reads the whole grammar of pomdp-solve's parser: the
preamble in any order (``discount``, ``values: reward|cost``, ``states``,
``actions``, ``observations`` as a count or a list of names); ``start:`` as a
vector, ``uniform``, a state name, ``start include:`` / ``start exclude:`` (no
``start`` means uniform); ``T:``, ``O:`` and ``R:`` entries as single entries,
rows or full matrices, with ``identity``, ``uniform`` and (in transition rows)
``reset``; names or 0-based indices and ``*`` wildcards; later lines override
earlier ones; ``#`` comments; ``values: cost`` negates the rewards. Rows must
sum to 1 within 1e-5. Errors are :class:`PomdpFileError` with file, line and
column.

The reader is a hand-written tokenizer (one regular expression over the whole
text) and a statement walker; transitions are kept per row as the non-zero
entries only, so memory follows the file, not :math:`A S^2`. Large models
(more than :data:`DENSE_LIMIT` reward entries if dense) come back sparse
(:attr:`TabularPOMDP.is_sparse`), with each reward rule applied to the stored
transitions only; small ones dense, as always.

The format has no observation before the first action; the model gets one
extra observation named ``start`` (the last index) that the agent sees at the
first step and never again. :func:`write_pomdp` writes a model back (dropping
that extra observation when it is there), as single entries wherever that is
shorter than full rows.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from scarce.envs.model import FILE_ROW_TOLERANCE, TabularPOMDP

__all__ = ["DENSE_LIMIT", "START_OBSERVATION", "PomdpFileError", "read_pomdp", "write_pomdp"]

#: Name of the observation added for the first step.
START_OBSERVATION = "start"

#: Largest dense reward array ``A·S·S·O`` (entries) read as a dense model.
DENSE_LIMIT = 8_000_000

_TOKEN = re.compile(r"#[^\n]*|[^\s:#]+|:")
_BAD_CHAR = re.compile(r"#[^\n]*|([^\sA-Za-z0-9_.+\-*:#])")
_BAD_BODY = re.compile(r"[^\sA-Za-z0-9_.+\-*:]")
_NAME = re.compile(r"[a-zA-Z][a-zA-Z0-9_\-]*\Z")
_INT = re.compile(r"[0-9]+\Z")
_PROB = re.compile(r"([0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)([eE][+-]?[0-9]+)?\Z")
_NUMBER = re.compile(r"[+-]?([0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)([eE][+-]?[0-9]+)?\Z")
_PREAMBLE = ("discount", "values", "states", "actions", "observations")
_KEYWORDS = frozenset({*_PREAMBLE, "start", "T", "O", "R"})
_KINDS = {
    "T": ("actions", "states", "states"),
    "O": ("actions", "states", "observations"),
    "R": ("actions", "states", "states", "observations"),
}

Index = slice | int


class PomdpFileError(ValueError):
    """A syntax or semantic error in a ``.POMDP`` file, with its position."""

    def __init__(self, source: str, line: int | None, column: int | None, message: str) -> None:
        where = source if line is None else f"{source}:{line}:{column or 1}"
        super().__init__(f"{where}: {message}")
        self.source = source
        self.line = line
        self.column = column


class _Reader:
    """Walks the token list statement by statement and fills the model's parts."""

    def __init__(self, text: str, source: str) -> None:
        self.text = text
        self.source = source
        body = re.sub(r"#[^\n]*", "", text) if "#" in text else text
        if _BAD_BODY.search(body):  # find it again in the text with comments, for its position
            bad = next(m for m in _BAD_CHAR.finditer(text) if m.group(1) is not None)
            raise self._error_at(bad.start(), f"unexpected character {bad.group(1)!r}")
        self.tokens: list[str] = _TOKEN.findall(body)
        self.discount = 1.0
        self.cost = False
        self.names: dict[str, list[str]] = {}
        self.lookup: dict[str, dict[str, int]] = {}
        self.sizes: dict[str, int] = {}

    # ------------------------------------------------------------ errors
    def _error_at(self, offset: int, message: str) -> PomdpFileError:
        line = self.text.count("\n", 0, offset) + 1
        column = offset - (self.text.rfind("\n", 0, offset) + 1) + 1
        return PomdpFileError(self.source, line, column, message)

    def fail(self, k: int, message: str) -> PomdpFileError:
        """An error at token ``k`` (its line and column found by re-scanning the text)."""
        if k >= len(self.tokens):
            return PomdpFileError(self.source, None, None, message)
        seen = 0
        for m in _TOKEN.finditer(self.text):
            if m.group().startswith("#"):
                continue
            if seen == k:
                return self._error_at(m.start(), message)
            seen += 1
        return PomdpFileError(self.source, None, None, message)  # pragma: no cover

    def unexpected(self, k: int, expected: str) -> PomdpFileError:
        got = "end of file" if k >= len(self.tokens) else repr(self.tokens[k])
        return self.fail(k, f"unexpected {got}; expected {expected}")

    # ------------------------------------------------------------- atoms
    def colon(self, k: int) -> int:
        if k >= len(self.tokens) or self.tokens[k] != ":":
            raise self.unexpected(k, "':'")
        return k + 1

    def number(self, k: int) -> float:
        tok = self.tokens[k] if k < len(self.tokens) else ""
        if not _NUMBER.match(tok):
            raise self.unexpected(k, "a number")
        return float(tok)

    def numbers(self, lo: int, hi: int, signed: bool) -> NDArray[np.float64]:
        pattern = _NUMBER if signed else _PROB
        toks = self.tokens[lo:hi]
        for j, tok in enumerate(toks):
            if not pattern.match(tok):
                raise self.unexpected(lo + j, "a number" if signed else "a probability")
        return np.array(toks, dtype=np.float64)

    def index(self, k: int, kind: str) -> Index:
        tok = self.tokens[k]
        found = self.lookup[kind].get(tok)
        if found is not None:
            return found
        if tok == "*":
            return slice(None)
        size = self.sizes[kind]
        if _INT.match(tok):
            i = int(tok)
            if not 0 <= i < size:
                raise self.fail(k, f"{kind[:-1]} index {i} is outside 0..{size - 1}")
            return i
        if not _NAME.match(tok):
            raise self.unexpected(k, f"a {kind[:-1]} name, index or '*'")
        try:
            return self.lookup[kind][tok]
        except KeyError:
            known = ", ".join(self.names[kind][:10])
            raise self.fail(k, f"unknown {kind[:-1]} {tok!r} (known: {known})") from None

    # ----------------------------------------------------------- preamble
    def statements(self) -> Iterator[tuple[int, int]]:
        """(first, end) token ranges of the statements, split at the keywords."""
        toks = self.tokens
        starts = [k for k, t in enumerate(toks) if t in _KEYWORDS]
        if not starts or starts[0] != 0:
            raise self.unexpected(0, "'discount', 'values', 'states', 'actions' or 'observations'")
        starts.append(len(toks))
        yield from itertools.pairwise(starts)

    def preamble_item(self, lo: int, hi: int) -> None:
        kind = self.tokens[lo]
        k = self.colon(lo + 1)
        if kind == "discount":
            value = self.number(k)
            if hi != k + 1:
                raise self.unexpected(k + 1, "a preamble line, 'start' or 'T', 'O', 'R'")
            if not 0.0 < value <= 1.0:
                raise self.fail(lo, f"discount must be in (0, 1], got {value:g}")
            self.discount = value
        elif kind == "values":
            if hi != k + 1 or self.tokens[k] not in ("reward", "cost"):
                raise self.unexpected(k, "reward or cost")
            self.cost = self.tokens[k] == "cost"
        else:
            items = self.tokens[k:hi]
            if not items:
                raise self.unexpected(k, "an integer or names")
            if len(items) == 1 and _INT.match(items[0]):
                n = int(items[0])
                if n < 1:
                    raise self.fail(k, f"{kind} must be at least 1, got {n}")
                labels = [str(i) for i in range(n)]
            else:
                for j, name in enumerate(items):
                    if not _NAME.match(name):
                        raise self.unexpected(k + j, "a name")
                if len(set(items)) != len(items):
                    raise self.fail(k, f"{kind} lists a name twice")
                labels = list(items)
            self.sizes[kind] = len(labels)
            self.names[kind] = labels
            self.lookup[kind] = {name: i for i, name in enumerate(labels)}

    def allocate(self, k: int) -> None:
        for kind in ("states", "actions", "observations"):
            if kind not in self.sizes:
                raise self.fail(k, f"the preamble has no '{kind}:' line")
        self.n_s, self.n_a, self.n_o = (
            self.sizes["states"],
            self.sizes["actions"],
            self.sizes["observations"],
        )
        self.dense = self.n_a * self.n_s * self.n_s * self.n_o <= DENSE_LIMIT
        self.start = np.full(self.n_s, 1.0 / self.n_s)
        self.rows: list[dict[int, float]] = [{} for _ in range(self.n_a * self.n_s)]
        self.reset: set[int] = set()
        self.O = np.zeros((self.n_a, self.n_s, self.n_o))
        self.rules: list[tuple[tuple[Index, ...], Any, int]] = []

    # ------------------------------------------------------------ entries
    def start_state(self, lo: int, hi: int) -> None:
        toks = self.tokens
        if lo + 1 < hi and toks[lo + 1] in ("include", "exclude"):
            k = self.colon(lo + 2)
            if k >= hi:
                raise self.unexpected(k, "a state")
            chosen = np.zeros(self.n_s, dtype=bool)
            for j in range(k, hi):
                chosen[self.index(j, "states")] = True
            if toks[lo + 1] == "exclude":
                chosen = ~chosen
            if not chosen.any():
                raise self.fail(lo, "start exclude: leaves no state to start in")
            self.start = chosen / chosen.sum()
            return
        k = self.colon(lo + 1)
        if k >= hi:
            raise self.unexpected(k, "a start distribution")
        if hi == k + 1 and toks[k] == "uniform":
            self.start = np.full(self.n_s, 1.0 / self.n_s)
        elif hi == k + 1 and toks[k] == "reset":
            raise self.fail(k, "'reset' is not allowed in start:")
        elif hi == k + 1 and _NAME.match(toks[k]):
            if toks[k] not in self.lookup["states"]:
                raise self.fail(k, f"unknown state {toks[k]!r} in start:")
            self.start = np.zeros(self.n_s)
            self.start[self.lookup["states"][toks[k]]] = 1.0
        else:
            self.start = self.block(k, hi, (self.n_s,), "start", signed=False)

    def block(self, lo: int, hi: int, shape: tuple[int, ...], what: str, signed: bool) -> Any:
        """Numbers (or ``uniform``/``identity``) of one row or matrix, shaped ``shape``."""
        toks = self.tokens
        if hi == lo + 1 and toks[lo] == "uniform" and not signed:
            return np.full(shape, 1.0 / shape[-1])
        if hi == lo + 1 and toks[lo] == "identity" and not signed:
            if len(shape) != 2 or shape[0] != shape[1]:
                raise self.fail(lo, f"identity needs a square matrix, {what} is {shape}")
            return "identity"
        if hi == lo + 1 and toks[lo] == "reset":
            raise self.fail(lo, "'reset' is only allowed in transition rows")
        expected = int(np.prod(shape))
        if hi - lo != expected:
            if hi == lo:
                raise self.unexpected(lo, "a number" if signed else "a probability")
            dims = " x ".join(str(s) for s in shape)
            raise self.fail(lo, f"{what} needs {expected} numbers ({dims}), found {hi - lo}")
        return self.numbers(lo, hi, signed).reshape(shape)

    def param(self, lo: int, hi: int) -> None:
        toks = self.tokens
        kind = toks[lo]
        dims = _KINDS[kind]
        k = self.colon(lo + 1)
        idx: list[Index] = []
        while True:  # identifiers separated by ':', as many as the statement has
            if k >= hi:
                raise self.unexpected(k, "a name, index or '*'")
            idx.append(self.index(k, dims[len(idx)]))
            k += 1
            if k < hi and toks[k] == ":" and len(idx) < len(dims):
                k += 1
                continue
            break
        n = len(idx)
        full = n == len(dims)
        if kind == "T":
            self.t_spec(idx, k, hi, full)
        elif kind == "O":
            if full:
                self.O[tuple(idx)] = self.single(k, hi, signed=False)
            elif n == 2:
                self.O[idx[0], idx[1]] = self.block(k, hi, (self.n_o,), "an observation row", False)
            else:
                m = self.block(k, hi, (self.n_s, self.n_o), "an observation matrix", False)
                self.O[idx[0]] = np.eye(self.n_s) if isinstance(m, str) else m
        else:
            if full:
                value: Any = self.single(k, hi, signed=True)
            elif n == 3:
                value = self.block(k, hi, (self.n_o,), "a reward row", True)
            else:
                value = self.block(k, hi, (self.n_s, self.n_o), "a reward matrix", True)
            if isinstance(value, str):
                raise self.fail(k, "identity is not a reward matrix")
            if not np.all(np.isfinite(value)):
                raise self.fail(k, "rewards contain non-finite values")
            self.rules.append((tuple(idx), value, k))

    def single(self, k: int, hi: int, signed: bool) -> float:
        if k >= hi:
            raise self.unexpected(k, "a number" if signed else "a probability")
        if hi != k + 1:
            raise self.unexpected(k + 1, "'T', 'O' or 'R'")
        return float(self.numbers(k, hi, signed)[0])

    def _row_ids(self, a: Index, s: Index) -> range | list[int]:
        actions = range(self.n_a) if isinstance(a, slice) else (a,)
        states = range(self.n_s) if isinstance(s, slice) else (s,)
        return [x * self.n_s + y for x in actions for y in states]

    def t_spec(self, idx: list[Index], k: int, hi: int, full: bool) -> None:
        rows = self.rows
        if full:
            p = self.single(k, hi, signed=False)
            a, s, s2 = idx
            targets = range(self.n_s) if isinstance(s2, slice) else (s2,)
            ids = self._row_ids(a, s)
            if p == 0.0 and isinstance(s2, slice):
                for r in ids:
                    rows[r] = {}
            else:
                for r in ids:
                    row = rows[r]
                    for j in targets:
                        if p == 0.0:
                            row.pop(j, None)
                        else:
                            row[j] = p
            self.reset.difference_update(ids)
        elif len(idx) == 2:
            ids = self._row_ids(idx[0], idx[1])
            if hi == k + 1 and self.tokens[k] == "reset":
                self.reset.update(ids)
                return
            vec = self.block(k, hi, (self.n_s,), "a transition row", False)
            nz = np.flatnonzero(vec)
            entries = dict(zip(nz.tolist(), vec[nz].tolist(), strict=True))
            for r in ids:
                rows[r] = dict(entries)
            self.reset.difference_update(ids)
        else:
            m = self.block(k, hi, (self.n_s, self.n_s), "a transition matrix", False)
            for r in self._row_ids(idx[0], slice(None)):
                s = r % self.n_s
                if isinstance(m, str):
                    rows[r] = {s: 1.0}
                else:
                    nz = np.flatnonzero(m[s])
                    rows[r] = dict(zip(nz.tolist(), m[s, nz].tolist(), strict=True))
                self.reset.discard(r)

    # -------------------------------------------------------------- build
    def read(self, horizon: int | None, name: str) -> TabularPOMDP:
        allocated = False
        seen_start = False
        for lo, hi in self.statements():
            kind = self.tokens[lo]
            if kind in _PREAMBLE:
                if allocated:
                    raise self.fail(lo, f"'{kind}:' must come before 'start:' and T/O/R lines")
                self.preamble_item(lo, hi)
                continue
            if not allocated:
                self.allocate(lo)
                allocated = True
                toks, n_s = self.tokens, self.n_s
                actions, states = self.lookup["actions"], self.lookup["states"]
                observations, obs, rows = self.lookup["observations"], self.O, self.rows
            if hi - lo == 8 and kind != "R" and toks[lo + 1] == toks[lo + 3] == toks[lo + 5] == ":":
                # fast path for the commonest statement, one entry "T|O : a : s : x p"
                a, s = actions.get(toks[lo + 2]), states.get(toks[lo + 4])
                x = (states if kind == "T" else observations).get(toks[lo + 6])
                if a is not None and s is not None and x is not None and _PROB.match(toks[hi - 1]):
                    p = float(toks[hi - 1])
                    if kind == "O":
                        obs[a, s, x] = p
                    elif p == 0.0:
                        rows[a * n_s + s].pop(x, None)
                        self.reset.discard(a * n_s + s)
                    else:
                        rows[a * n_s + s][x] = p
                        self.reset.discard(a * n_s + s)
                    continue
            if kind == "start":
                if seen_start:
                    raise self.fail(lo, "a second 'start:' line")
                seen_start = True
                self.start_state(lo, hi)
            else:
                self.param(lo, hi)
        if not allocated:
            self.allocate(len(self.tokens))
        return self.model(horizon, name)

    def transition_matrix(self) -> sparse.csr_array:
        start_nz = np.flatnonzero(self.start)
        start_row = dict(zip(start_nz.tolist(), self.start[start_nz].tolist(), strict=True))
        counts = np.empty(len(self.rows), dtype=np.int64)
        cols: list[int] = []
        vals: list[float] = []
        for r, row in enumerate(self.rows):
            if r in self.reset:
                row = start_row
            keys = sorted(row)
            counts[r] = len(keys)
            cols.extend(keys)
            vals.extend(row[j] for j in keys)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return sparse.csr_array(
            (np.array(vals, dtype=np.float64), np.array(cols, dtype=np.int64), indptr),
            shape=(len(self.rows), self.n_s),
        )

    def check_rows(self, csr: sparse.csr_array) -> None:
        n_rows = csr.shape[0]
        row_of = np.repeat(np.arange(n_rows), np.diff(csr.indptr))
        sums = np.bincount(row_of, weights=csr.data, minlength=n_rows)
        for label, totals, negative, where in (
            ("start", np.array([self.start.sum()]), bool(np.any(self.start < 0)), ()),
            ("T", sums, bool(np.any(csr.data < 0)), ("action", "state")),
            ("O", self.O.sum(axis=-1).ravel(), bool(np.any(self.O < 0)), ("action", "end state")),
        ):
            bad = np.flatnonzero(np.abs(totals - 1.0) > FILE_ROW_TOLERANCE)
            if not bad.size and not negative:
                continue
            if bad.size:
                flat = int(bad[0])
            elif label == "T":
                flat = int(row_of[np.flatnonzero(csr.data < 0)[0]])
            else:
                flat = int(np.flatnonzero((self.O < 0).any(-1).reshape(-1))[0]) if where else 0
            idx = divmod(flat, self.n_s) if where else ()
            desc = ", ".join(f"{w} {self._name(w, i)}" for w, i in zip(where, idx, strict=True))
            raise PomdpFileError(
                self.source,
                None,
                None,
                f"{label} row ({desc or 'start'}) sums to {float(totals[flat]):.6g}, not 1 "
                f"(tolerance 1e-5), or holds a negative entry",
            )

    def dense_rewards(self) -> NDArray[np.float64]:
        r = np.zeros((self.n_a, self.n_s, self.n_s, self.n_o))
        for idx, value, _ in self.rules:
            r[idx] = value  # scalar, (O,) row over o, or (S, O) block over (s', o)
        return r

    def entry_rewards(self, csr: sparse.csr_array) -> NDArray[np.float64]:
        """Every reward rule applied, in file order, to the stored transitions only."""
        n_s = self.n_s
        out = np.zeros((csr.nnz, self.n_o))
        cols = csr.indices
        for idx, value, _ in self.rules:
            a, s, s2 = idx[0], idx[1], idx[2] if len(idx) > 2 else slice(None)
            o = idx[3] if len(idx) > 3 else slice(None)
            if isinstance(a, slice):
                if isinstance(s, slice):
                    spans = [(0, csr.nnz)]
                else:
                    spans = [
                        (csr.indptr[x * n_s + s], csr.indptr[x * n_s + s + 1])
                        for x in range(self.n_a)
                    ]
            elif isinstance(s, slice):
                spans = [(csr.indptr[a * n_s], csr.indptr[(a + 1) * n_s])]
            else:
                spans = [(csr.indptr[a * n_s + s], csr.indptr[a * n_s + s + 1])]
            for lo, hi in spans:
                if lo == hi:
                    continue
                sel = np.arange(lo, hi)
                if not isinstance(s2, slice):
                    sel = sel[cols[lo:hi] == s2]
                if len(idx) == 2:  # (S, O) block over (s', o)
                    out[sel] = value[cols[sel]]
                else:
                    out[sel, o] = value
        return out

    def model(self, horizon: int | None, name: str) -> TabularPOMDP:
        csr = self.transition_matrix()
        self.check_rows(csr)
        n_o = self.n_o + 1
        observations = np.zeros((self.n_a, self.n_s, n_o))
        observations[:, :, :-1] = self.O
        initial = np.zeros((self.n_s, n_o))
        initial[:, -1] = 1.0
        sign = -1.0 if self.cost else 1.0
        transitions: Any
        if self.dense:
            transitions = csr.toarray().reshape(self.n_a, self.n_s, self.n_s)
            rewards = np.zeros((self.n_a, self.n_s, self.n_s, n_o))
            rewards[..., :-1] = self.dense_rewards()
        else:
            transitions = csr
            rewards = np.zeros((csr.nnz, n_o))
            rewards[:, :-1] = self.entry_rewards(csr)
        if self.cost:
            rewards = sign * rewards
        try:
            return TabularPOMDP(
                start=self.start,
                transitions=transitions,
                observations=observations,
                rewards=rewards,
                initial_observations=initial,
                discount=self.discount,
                horizon=horizon,
                state_names=tuple(self.names["states"]),
                action_names=tuple(self.names["actions"]),
                observation_names=(*self.names["observations"], START_OBSERVATION),
                name=name,
                row_tolerance=FILE_ROW_TOLERANCE,
            )
        except ValueError as exc:
            raise PomdpFileError(self.source, None, None, str(exc)) from None

    def _name(self, what: str, i: int) -> str:
        kind = {"action": "actions", "state": "states", "end state": "states"}[what]
        return repr(self.names[kind][i])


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

    ``horizon`` sets the steps per trial (the format has none). Models whose
    dense reward array would exceed :data:`DENSE_LIMIT` entries are sparse.
    Raises :class:`PomdpFileError` (a ``ValueError``) naming file, line, column
    and what was expected.
    """
    text, source, name = _source_text(path_or_text)
    return _Reader(text, source).read(horizon, name)


# ---------------------------------------------------------------- writing
def _fmt(x: float) -> str:
    return repr(float(x))


def _lines_of_rows(head: str, rows: NDArray[np.float64], default: float = 0.0) -> Iterator[str]:
    """One statement: ``head`` and a full matrix, or ``head : i : j v`` entries if shorter."""
    nz = np.argwhere(rows != default)
    if nz.shape[0] * 4 < rows.size:
        for i, j in nz:
            yield f"{head} : {i} : {j} {_fmt(rows[i, j])}"
    else:
        yield head
        for row in rows:
            yield " ".join(_fmt(x) for x in row)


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
    n_s = model.n_states
    yield f"# written by scarce: {model.name}"
    yield f"discount: {model.discount!r}"
    yield "values: reward"
    for key, names in (
        ("states", model.state_names),
        ("actions", model.action_names),
        ("observations", model.observation_names[:n_o]),
    ):
        safe = all(_NAME.match(n) and n not in _KEYWORDS for n in names)
        yield f"{key}: " + (
            " ".join(names) if safe and len(set(names)) == len(names) else str(len(names))
        )
    yield "start: " + " ".join(_fmt(x) for x in model.start)
    csr = model.transition_matrix
    for a in range(model.n_actions):
        block = csr[a * n_s : (a + 1) * n_s]
        if block.nnz * 4 < n_s * n_s:
            for s in range(n_s):
                lo, hi = block.indptr[s], block.indptr[s + 1]
                for j, p in zip(block.indices[lo:hi], block.data[lo:hi], strict=True):
                    yield f"T: {a} : {s} : {j} {_fmt(p)}"
        else:
            yield f"T: {a}"
            for row in block.toarray():
                yield " ".join(_fmt(x) for x in row)
    for a in range(model.n_actions):
        yield from _lines_of_rows(f"O: {a}", model.observations[a, :, :n_o])
    yield from _reward_lines(model, n_o)


def _reward_lines(model: TabularPOMDP, n_o: int) -> Iterator[str]:
    n_s = model.n_states
    if not model.is_sparse:
        yield from _dense_reward_lines(model.rewards[..., :n_o])
        return
    csr = model.transition_matrix
    rewards = model.entry_rewards[:, :n_o]
    for a in range(model.n_actions):
        lo_a, hi_a = csr.indptr[a * n_s], csr.indptr[(a + 1) * n_s]
        part = rewards[lo_a:hi_a]
        if part.size and np.all(part == part.flat[0]):
            if part.flat[0] != 0.0:
                yield f"R: {a} : * : * : * {_fmt(part.flat[0])}"
            continue
        for s in range(n_s):
            lo, hi = csr.indptr[a * n_s + s], csr.indptr[a * n_s + s + 1]
            row = rewards[lo:hi]
            if not row.size or not np.any(row != 0.0):
                continue
            if np.all(row == row.flat[0]):
                yield f"R: {a} : {s} : * : * {_fmt(row.flat[0])}"
                continue
            for j, values in zip(csr.indices[lo:hi], row, strict=True):
                if np.all(values == values[0]):
                    if values[0] != 0.0:
                        yield f"R: {a} : {s} : {j} : * {_fmt(values[0])}"
                else:
                    for o in np.flatnonzero(values):
                        yield f"R: {a} : {s} : {j} : {o} {_fmt(values[o])}"


#: Reward structures tried in order, as the axes (a, s, s', o) the reward depends on.
_REWARD_PATTERNS = ((), (0,), (2,), (0, 1), (0, 2), (0, 1, 2))


def _dense_reward_lines(rewards: NDArray[np.float64]) -> Iterator[str]:
    """``R:`` lines for a dense ``(A, S, S, O)`` reward array, with ``*`` for every axis
    the rewards do not depend on (``R: * : * : s' : * v`` for a goal reward, say)."""
    for axes in _REWARD_PATTERNS:
        index = tuple(slice(None) if k in axes else slice(0, 1) for k in range(4))
        table = rewards[index]
        if np.array_equal(rewards, np.broadcast_to(table, rewards.shape)):
            for where in np.argwhere(table != 0.0):
                fields = [str(where[k]) if k in axes else "*" for k in range(4)]
                yield f"R: {' : '.join(fields)} {_fmt(table[tuple(where)])}"
            return
    for a in range(rewards.shape[0]):
        for s in range(rewards.shape[1]):
            block = rewards[a, s]
            if np.any(block != 0.0):
                yield from _lines_of_rows(f"R: {a} : {s}", block)


def write_pomdp(model: TabularPOMDP, path: str | Path) -> Path:
    """Write ``model`` in Cassandra's format; returns the path.

    Numbers are written exactly (``repr``), so reading the file back gives the
    same model. Rows and matrices mostly zero are written as single entries.
    """
    out = Path(path)
    out.write_text("\n".join(_iter_lines(model)) + "\n")
    return out
