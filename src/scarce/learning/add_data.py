"""``add_data``: what the learner keeps of each trial (paper §3).

The paper's algorithm keeps every trial (:func:`keep_all`); REINFORCE keeps
only the newest (:func:`keep_last`).
"""

from __future__ import annotations

from collections.abc import Callable

from scarce._types import FloatArray
from scarce.experience import Episode
from scarce.proxy import Proxy

__all__ = ["AddData", "keep_all", "keep_last"]

#: ``add_data(proxy, theta, episode) -> proxy``: store (or forget) trials after each trial.
AddData = Callable[[Proxy, FloatArray, Episode], Proxy]


def keep_all(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of the paper's algorithm: remember every trial."""
    proxy.add(theta, episode)
    return proxy


def keep_last(proxy: Proxy, theta: FloatArray, episode: Episode) -> Proxy:
    """``add_data`` of REINFORCE: forget everything but the newest trial."""
    fresh = Proxy(proxy.policy, proxy.estimator)
    fresh.add(theta, episode)
    return fresh
