r"""A durable trial log: a study folder that a :class:`~scarce.learning.Learner` resumes from.

A study is a folder with two files:

* ``study.json`` — what was learned: the policy class, the
  :class:`~scarce.learning.LearnConfig`, the generator's initial state and
  free-form metadata (the environment's name, for the CLI); written once,
  atomically (a temporary file renamed into place);
* ``trials.jsonl`` — one JSON object per line, appended and ``fsync``-ed as
  each event happens: ``ask`` (the suggestion's id, parameters and whether it
  is θ*) and ``tell`` (the trial's observations, actions, rewards, memories
  and return, written *before* the optimisation it starts, so a crash loses
  no trial). Each event carries the generator's state just before it (an ask
  also the state after), so a resumed learner replays the log to exactly the
  state it had:
  the same suggestions (checked while replaying), the same θ*, the same
  stream of random numbers for what comes next.

Why JSON lines and not SQLite or Parquet: the log is append-only and read
whole, a person driving trials by hand can read it, and a write torn by a
crash can only damage the last line — which :func:`read_events` detects
(no newline at the end, or not valid JSON), ignores with a warning and cuts
off before the next append. Parquet cannot be appended to a row at a time;
SQLite would add nothing the two rules above do not give.
"""

from __future__ import annotations

import contextlib
import json
import os
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX (Windows): studies are not locked
    fcntl = None  # type: ignore[assignment]

from scarce._types import FloatArray
from scarce.experience import Episode
from scarce.learning.config import LearnConfig
from scarce.policies.fsc import FiniteStateController
from scarce.policy_io import policy_from_dict

__all__ = [
    "FORMAT",
    "TrialLog",
    "TruncatedLogWarning",
    "episode_from_dict",
    "read_events",
    "stored_config",
]

FORMAT = "scarce-study/1"
META, LOG = "study.json", "trials.jsonl"


class TruncatedLogWarning(UserWarning):
    """The last line of a trial log was cut short (a crash mid-write); it is ignored."""


def read_events(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The events of a ``trials.jsonl`` file and the byte length of its intact part.

    A write torn by a crash leaves the last record without its newline (or,
    rarely, a last line that is not valid JSON): it is ignored with a
    :class:`TruncatedLogWarning`. A damaged line before the last is an error —
    that is not a torn write, and dropping it would lose a trial.
    """
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    *complete, tail = data.split(b"\n")
    events: list[dict[str, Any]] = []
    good = 0
    for k, line in enumerate(complete):
        try:
            event = json.loads(line)
            if not isinstance(event, dict) or event.get("event") not in ("ask", "tell"):
                raise ValueError("not an ask or tell event")
        except ValueError as exc:
            if k == len(complete) - 1 and not tail:
                _warn_torn(path, f"is not valid JSON ({exc})")
                return events, good
            raise ValueError(f"{path}, line {k + 1}: damaged record ({exc})") from None
        events.append(event)
        good += len(line) + 1
    if tail:
        _warn_torn(path, "has no newline")
    return events, good


def _warn_torn(path: Path, what: str) -> None:
    warnings.warn(
        f"{path}: the last record {what}; a crash cut it short, so it is ignored "
        "and will be overwritten",
        TruncatedLogWarning,
        stacklevel=4,
    )


def episode_from_dict(event: dict[str, Any]) -> Episode:
    """The :class:`~scarce.experience.Episode` stored in a ``tell`` event."""
    obs = np.asarray(event["observations"], dtype=np.int64)
    memories = event.get("memories")
    return Episode(
        obs,
        np.asarray(event["actions"], dtype=np.int64),
        np.asarray(event["rewards"], dtype=np.float64),
        None if memories is None else np.asarray(memories, dtype=np.int64),  # type: ignore[arg-type]
        float(event["ret"]),
        float(event.get("discount", 1.0)),
    )


def stored_config(config: dict[str, Any]) -> LearnConfig:
    """The :class:`LearnConfig` a study stored; options it predates take the values they had
    then (``window``: 0, every decision; ``control``: the table; ``model_restarts``: 0, the
    warm-started fit alone; ``model_gradient``: 0, the estimate's gradient alone; ``snr``: 0,
    Adam's steps unweighted; ``init_scale``: 1, the first θ* as drawn; ``beta2``: 0.999,
    Adam's; ``model_test``: 0, no test of the model's step; ``model_fallback``: 0, none
    taken untested; ``stall_restarts``: 0, no fresh start; ``stall_judge``: θ*'s estimate;
    ``model_plans``: none; ``model_plan_restarts``: 0; ``model_plan_iter``: 50;
    ``model_plan_history``: 0, the control's starts), so an old study resumes as it was
    made."""
    old = {
        "window": 0,
        "control": "table",
        "model_restarts": 0,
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
    return LearnConfig(**{**old, **config})


def _state(rng: np.random.Generator) -> dict[str, Any]:
    return dict(rng.bit_generator.state)


class TrialLog:
    """The files of one study folder (see the module docstring)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.meta_path = self.folder / META
        self.log_path = self.folder / LOG

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the study's lock (``.lock``, an OS file lock freed when the process dies).

        One writer at a time: a second process that asks for it gets a
        ValueError instead of interleaving its events with the first's.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        if fcntl is None:
            yield
            return
        with open(self.folder / ".lock", "w") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ValueError(
                    f"the study at {self.folder} is in use by another process; "
                    "wait for it to finish"
                ) from None
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def exists(self) -> bool:
        """Whether the folder holds a study (its ``study.json``)."""
        return self.meta_path.exists()

    def read_meta(self) -> dict[str, Any]:
        """The study's ``study.json``."""
        if not self.exists():
            raise FileNotFoundError(f"no study at {self.folder} (no {META})")
        try:
            meta = json.loads(self.meta_path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{self.meta_path} is not valid JSON: {exc}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{self.meta_path} is not a scarce study (format {FORMAT!r})")
        return meta

    def create(
        self,
        policy: FiniteStateController,
        config: LearnConfig,
        rng: np.random.Generator,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        """Write ``study.json`` for a new study (atomically).

        ``rng`` is the learner's generator before its first draw: its state is
        the study's seed.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": FORMAT,
            "policy": policy.to_dict(),
            "config": asdict(config),
            "rng": _state(rng),
            "metadata": metadata or {},
        }
        tmp = self.meta_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, self.meta_path)

    def check_matches(
        self, policy: FiniteStateController, config: LearnConfig, rng: np.random.Generator
    ) -> None:
        """Raise ValueError unless the study was made with this policy, config and generator
        (``rng`` before its first draw, as for :meth:`create`)."""
        meta = self.read_meta()
        wrong = []
        if policy_from_dict(meta["policy"]) != policy:
            wrong.append(f"policy {meta['policy']} (now {policy.to_dict()})")
        stored = stored_config(meta["config"])
        if stored != config:
            diff = {
                k: (v, getattr(config, k))
                for k, v in asdict(stored).items()
                if getattr(config, k) != v
            }
            wrong.append(
                "config " + ", ".join(f"{k}={a!r} (now {b!r})" for k, (a, b) in diff.items())
            )
        if meta["rng"] != _state(rng):
            wrong.append("seed")
        if wrong:
            raise ValueError(
                f"the study at {self.folder} was made with another {'; '.join(wrong)}; "
                "resume it with the same settings or choose a new folder"
            )

    def events(self) -> list[dict[str, Any]]:
        """The intact events; a torn last line is warned about and cut off the file."""
        events, good = read_events(self.log_path)
        if self.log_path.exists() and self.log_path.stat().st_size != good:
            with open(self.log_path, "r+b") as f:
                f.truncate(good)
                f.flush()
                os.fsync(f.fileno())
        return events

    def append(self, event: dict[str, Any]) -> None:
        """Append one event as a line, flushed to disk before returning."""
        line = json.dumps(event, separators=(",", ":")) + "\n"
        with open(self.log_path, "ab") as f:
            f.write(line.encode())
            f.flush()
            os.fsync(f.fileno())


def ask_event(
    sid: int, theta: FloatArray, exploit: bool, before: Mapping[str, Any], rng: np.random.Generator
) -> dict[str, Any]:
    """The log record of a suggestion (``rng``: the generator after it)."""
    return {
        "event": "ask",
        "id": sid,
        "theta": np.asarray(theta, dtype=np.float64).tolist(),
        "exploit": bool(exploit),
        "rng_before": dict(before),
        "rng_after": _state(rng),
    }


def tell_event(sid: int, episode: Episode, before: Mapping[str, Any]) -> dict[str, Any]:
    """The log record of a told trial, written before the optimisation it starts.

    Replaying it redoes that optimisation from ``before``, the generator's
    state when the trial was told.
    """
    event: dict[str, Any] = {
        "event": "tell",
        "id": sid,
        "observations": episode.observations.tolist(),
        "actions": episode.actions.tolist(),
        "rewards": episode.rewards.tolist(),
        "ret": float(episode.ret),
        "discount": float(episode.discount),
    }
    if np.any(episode.memories >= 0):
        event["memories"] = episode.memories.tolist()
    event["rng_before"] = dict(before)
    return event
