r"""Logged trials from other systems: long-format tables in CSV or Parquet.

One row per step with columns ``episode, step, observation, action, reward``
and either the probability the logging system gave the action taken,
``action_prob`` (RLlib's ``action_prob``, Open Bandit Pipeline's ``pscore``),
or ``behavior``: the path (relative to the data file) of a saved scarce
policy that produced the episode (see :func:`scarce.save_policy`).
Steps of an episode are consecutive rows numbered 0, 1, 2, …. Episodes are
kept in order of first appearance. Rows are checked before anything is
returned: a bad table loads nothing.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from scarce.experience import PAD, Experience, discounted_return

__all__ = [
    "COLUMNS",
    "LoggedExperience",
    "from_table",
    "read_experience",
    "write_experience",
]

COLUMNS = ("episode", "step", "observation", "action", "reward")
PROB = "action_prob"
BEHAVIOR = "behavior"


@dataclass(frozen=True, eq=False)
class LoggedExperience:
    """Trials read from a table, with the logging policy's action probabilities.

    ``experience``: the trials (memories unknown, -1); ``log_behaviour``:
    :math:`\\log` of ``action_prob`` per step, shape ``(N, T)``, 0 past each end;
    ``episode_ids``: the table's episode labels, in order; ``behaviour``: per
    episode, the saved policy named in the ``behavior`` column (None where the
    table gives ``action_prob``); ``base``: the folder those paths are relative to.
    """

    experience: Experience
    log_behaviour: NDArray[np.float64]
    episode_ids: tuple[str, ...]
    behaviour: tuple[str | None, ...] | None = None
    base: Path | None = None

    def __len__(self) -> int:
        return len(self.experience)


def _columns(table: Any) -> dict[str, np.ndarray]:
    if hasattr(table, "to_pydict"):  # pyarrow.Table
        data = table.to_pydict()
    elif hasattr(table, "to_dict") and hasattr(table, "columns"):  # pandas.DataFrame
        data = {c: table[c].to_numpy() for c in table.columns}
    elif isinstance(table, Mapping):
        data = dict(table)
    else:
        raise TypeError("table must be a mapping of columns, a pandas DataFrame or a pyarrow Table")
    return {str(k): np.asarray(v) for k, v in data.items()}


def from_table(table: Any, *, discount: float = 1.0, base: Path | None = None) -> LoggedExperience:
    """Build :class:`LoggedExperience` from a long-format table (see the module docs)."""
    cols = _columns(table)
    missing = [c for c in COLUMNS if c not in cols]
    if PROB not in cols and BEHAVIOR not in cols:
        missing.append(f"{PROB} (or {BEHAVIOR})")
    if missing:
        raise ValueError(
            f"the table lacks column(s) {', '.join(missing)}; need "
            f"{', '.join(COLUMNS)} and {PROB} or {BEHAVIOR}"
        )
    has_prob = PROB in cols
    if not has_prob:
        cols[PROB] = np.ones(len(cols["episode"]))
    n_rows = {len(v) for v in cols.values()}
    if len(n_rows) != 1:
        raise ValueError("all columns must have the same length")
    episode = np.array([str(x) for x in cols["episode"]])
    try:
        step = cols["step"].astype(np.int64)
        obs = cols["observation"].astype(np.int64)
        act = cols["action"].astype(np.int64)
        rew = cols["reward"].astype(np.float64)
        prob = cols[PROB].astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"non-numeric value in the table: {exc}") from None
    order: dict[str, list[int]] = {}
    for row, ep in enumerate(episode):
        order.setdefault(ep, []).append(row)
    ids = tuple(order)
    t = max((len(r) for r in order.values()), default=0)
    n = len(ids)
    o = np.full((n, t), PAD, dtype=np.int64)
    a = np.full((n, t), PAD, dtype=np.int64)
    r = np.zeros((n, t))
    lb = np.zeros((n, t))
    lengths = np.zeros(n, dtype=np.int64)
    names: list[str | None] = []
    for i, ep in enumerate(ids):
        rows = np.asarray(order[ep])
        if BEHAVIOR in cols and not has_prob:
            labels = {str(x) for x in cols[BEHAVIOR][rows]}
            if len(labels) != 1:
                raise ValueError(f"episode {ep}, step 0: one episode names several behaviors")
            names.append(labels.pop())
        else:
            names.append(None)
        steps = step[rows]
        expected = np.arange(rows.size)
        if not np.array_equal(steps, expected):
            k = int(np.flatnonzero(steps != expected)[0])
            raise ValueError(
                f"episode {ep}, step {int(steps[k])}: steps must run 0, 1, 2, … in row order "
                f"(expected step {k})"
            )
        p = prob[rows]
        bad = ~((p > 0.0) & (p <= 1.0))
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"episode {ep}, step {k}: action_prob {float(p[k])!r} is outside (0, 1]"
            )
        for name, values in (("observation", obs[rows]), ("action", act[rows])):
            if np.any(values < 0):
                k = int(np.flatnonzero(values < 0)[0])
                raise ValueError(f"episode {ep}, step {k}: negative {name} {values[k]}")
        k = rows.size
        o[i, :k], a[i, :k], r[i, :k], lb[i, :k] = obs[rows], act[rows], rew[rows], np.log(p)
        lengths[i] = k
    returns = np.array([discounted_return(r[i, : lengths[i]], discount) for i in range(n)])
    exp = Experience(o, a, r, np.full((n, t + 1), PAD, dtype=np.int64), lengths, returns, discount)
    if not has_prob:
        lb = np.full((n, t), np.nan)
    return LoggedExperience(exp, lb, ids, None if has_prob else tuple(names), base)


def read_experience(path: str | Path, *, discount: float = 1.0) -> LoggedExperience:
    """Read logged trials from ``.csv`` or ``.parquet`` (see :func:`from_table`)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no data file at {p}")
    suffix = p.suffix.lower()
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        return from_table(pq.read_table(p), discount=discount, base=p.parent)
    if suffix == ".csv":
        with p.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            fields = reader.fieldnames or []
        table = {f: [row[f] for row in rows] for f in fields}
        return from_table(table, discount=discount, base=p.parent)
    raise ValueError(f"unknown data format {p.suffix!r}; use .csv or .parquet")


def write_experience(
    data: LoggedExperience | Experience,
    path: str | Path,
    *,
    action_prob: NDArray[np.float64] | None = None,
    behavior: str | Sequence[str] | None = None,
) -> Path:
    """Write trials in the long format (``.csv`` or ``.parquet``).

    A plain :class:`Experience` needs one of: ``action_prob`` ``(N, T)``, the
    logging probability of each action (reactive policies, other systems), or
    ``behavior``, the saved policy (a path relative to the data file) that
    produced every trial, or one such name per trial — a controller's per-step
    action probability is not defined without its memory, so its trials are
    written by name and join the mixture denominator when read back. A
    :class:`LoggedExperience` carries its own.
    """
    ids: list[str]
    names: list[str] | None = None
    prob: NDArray[np.float64] | None = None
    if isinstance(data, LoggedExperience):
        exp, ids = data.experience, list(data.episode_ids)
        if data.behaviour is None:
            prob = np.exp(data.log_behaviour)
        else:
            names = [str(b) for b in data.behaviour]
    else:
        exp = data
        ids = [str(i) for i in range(len(exp))]
        if (action_prob is None) == (behavior is None):
            raise ValueError(
                "writing a plain Experience needs either action_prob (N, T) — reactive "
                "policies and other loggers — or behavior, the saved policy file that "
                "produced the trials (finite-state controllers)"
            )
        if action_prob is not None:
            prob = np.asarray(action_prob, dtype=np.float64)
        else:
            names = [behavior] * len(exp) if isinstance(behavior, str) else list(behavior or [])
            if len(names) != len(exp):
                raise ValueError(f"behavior names {len(names)} trials, the data hold {len(exp)}")
    last = PROB if names is None else BEHAVIOR
    columns: dict[str, list[Any]] = {c: [] for c in (*COLUMNS, last)}
    for i in range(len(exp)):
        for t in range(int(exp.lengths[i])):
            columns["episode"].append(ids[i])
            columns["step"].append(t)
            columns["observation"].append(int(exp.observations[i, t]))
            columns["action"].append(int(exp.actions[i, t]))
            columns["reward"].append(float(exp.rewards[i, t]))
            if names is None:
                assert prob is not None
                columns[PROB].append(float(prob[i, t]))
            else:
                columns[BEHAVIOR].append(names[i])
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(columns), out)
    elif suffix == ".csv":
        with out.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(columns)
            for row in zip(*columns.values(), strict=True):
                writer.writerow([repr(x) if isinstance(x, float) else x for x in row])
    else:
        raise ValueError(f"unknown data format {out.suffix!r}; use .csv or .parquet")
    return out
