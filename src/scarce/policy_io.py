"""Saving and loading learned policies as JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from scarce.policies.fsc import FiniteStateController, ReactivePolicy

__all__ = ["SavedPolicy", "load_policy", "policy_from_dict", "save_policy"]

FORMAT = "scarce-policy/1"


class SavedPolicy(NamedTuple):
    """A policy class, its parameters and free-form metadata read from a file."""

    policy: FiniteStateController
    theta: NDArray[np.float64]
    metadata: dict[str, Any]


def policy_from_dict(spec: dict[str, Any]) -> FiniteStateController:
    """Rebuild a policy class from :meth:`FiniteStateController.to_dict` output."""
    try:
        cls = spec["class"]
        n_obs, n_actions = int(spec["n_obs"]), int(spec["n_actions"])
        floor = float(spec.get("floor", 0.0))
        if cls == "ReactivePolicy":
            return ReactivePolicy(n_obs, n_actions, floor=floor)
        if cls == "FiniteStateController":
            return FiniteStateController(
                n_obs,
                n_actions,
                int(spec["n_memory"]),
                floor=floor,
                memory=spec.get("memory", "marginal"),
            )
    except KeyError as exc:
        raise ValueError(f"policy description lacks the field {exc}") from None
    raise ValueError(
        f"unknown policy class {cls!r}; expected ReactivePolicy or FiniteStateController"
    )


def save_policy(
    path: str | Path,
    policy: FiniteStateController,
    theta: NDArray[np.float64],
    **metadata: Any,
) -> Path:
    """Write ``policy`` and ``theta`` (plus JSON-ready ``metadata``) to ``path``."""
    theta = policy.check_theta(theta)
    doc = {"format": FORMAT, **policy.to_dict(), "theta": theta.tolist(), "metadata": metadata}
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    return out


def load_policy(path: str | Path) -> SavedPolicy:
    """Read a file written by :func:`save_policy`."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no policy file at {p}")
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{p} is not a scarce policy file (format {FORMAT!r})")
    policy = policy_from_dict(doc)
    theta = policy.check_theta(np.asarray(doc.get("theta", []), dtype=np.float64))
    return SavedPolicy(policy, theta, dict(doc.get("metadata", {})))
