r"""Ask/tell: the learn loop without the environment, for trials run elsewhere.

A :class:`Learner` holds the loop's state (stored trials, θ*, the routines and
the generator). :meth:`Learner.ask` returns the next policy to try; the caller
runs it — a robot, a clinic, a slow simulator — and hands the trial back with
:meth:`Learner.tell`, which stores it and optimises the proxy fully (paper §3).
Suggestions may be asked ahead and told in any order; one that is never told
never enters the data. :func:`scarce.learn` is a loop over ask, run, tell, so
for the same seed the two give the same numbers, bit for bit.

.. code-block:: python

    learner = scarce.Learner(policy, seed=0)
    for _ in range(50):
        s = learner.ask()
        episode = run_on_the_real_system(s.theta)   # observations, actions, rewards
        learner.tell(s.id, episode)
    print(learner.best())

With ``storage="study/"`` every ask and tell is appended to a durable log
(:mod:`scarce.learning.storage`) and a new learner on the same folder resumes
where the last one stopped — after a crash too — by replaying it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Unpack

import numpy as np
from threadpoolctl import threadpool_limits

from scarce._types import FloatArray
from scarce.estimators import spec
from scarce.experience import Episode, Experience
from scarce.learning.add_data import AddData
from scarce.learning.config import LearnConfig, LearnOptions, resolve_config
from scarce.learning.optimize import Optimize
from scarce.learning.pick_sample import PickSample, reset_routine
from scarce.learning.storage import (
    TrialLog,
    ask_event,
    episode_from_dict,
    stored_config,
    tell_event,
)
from scarce.policies.fsc import FiniteStateController
from scarce.policy_io import policy_from_dict
from scarce.proxy import Estimate, Proxy

__all__ = ["Best", "Learner", "Suggestion", "Told"]


class Suggestion(NamedTuple):
    """The next policy to try: ``id`` (to tell its trial back), its parameters ``theta``
    (shape ``(P,)``) and whether it is θ* (``exploit``)."""

    id: int
    theta: FloatArray
    exploit: bool


class Told(NamedTuple):
    """A trial told to the learner: the suggestion, its episode, θ* after and its estimate."""

    suggestion: Suggestion
    episode: Episode
    theta_star: FloatArray
    estimate: Estimate


class Best(NamedTuple):
    """The learner's current θ* and the proxy's estimate of it.

    ``estimate`` ± ``se`` with effective sample size ``ess`` over ``n_trials``
    stored trials (NaN and 0 before any trial).
    """

    theta: FloatArray
    estimate: float
    se: float
    ess: float
    n_trials: int


class Learner:
    r"""The learn loop as ask/tell (see the module docstring).

    Parameters as for :func:`scarce.learn`, without the environment: the
    policy class, a :class:`~scarce.learning.LearnConfig` or its fields as
    keywords, the ``seed`` (or a generator, which the caller may share), and
    optional replacement routines and a proxy of stored trials to start from
    (it is switched to the configuration's estimator, :meth:`scarce.Proxy.use`).

    ``storage``: a study folder. If it holds a study, it must have been made
    with the same policy class, configuration and seed; its log is replayed
    (re-running every optimisation, so the routines' state is restored too)
    and :attr:`resumed` lists the trials it held. Otherwise a new study is
    written there. Replacement routines and a starting proxy cannot be stored.
    """

    def __init__(
        self,
        policy: FiniteStateController,
        config: LearnConfig | None = None,
        *,
        seed: int | np.random.Generator = 0,
        pick_sample: PickSample | None = None,
        add_data: AddData | None = None,
        optimize: Optimize | None = None,
        proxy: Proxy | None = None,
        storage: str | Path | None = None,
        **options: Unpack[LearnOptions],
    ) -> None:
        self.config = resolve_config(config, options)
        if storage is not None and (proxy is not None or pick_sample or add_data or optimize):
            raise ValueError(
                "a learner with storage must use its configuration's routines and no "
                "starting proxy (the study could not be resumed from its log otherwise)"
            )
        if proxy is not None and proxy.policy != policy:
            raise ValueError("the proxy's policy class differs from the policy being learned")
        routines = self.config.routines(policy)
        if proxy is not None:  # the configuration's estimator, on the proxy's trials
            if spec(routines.estimator).per_decision and not proxy.store.per_decision:
                raise ValueError(
                    f"estimator={self.config.estimator!r} weights each step by its prefix, so a "
                    "starting proxy must keep prefix denominators: make it with "
                    f"Proxy(policy, {routines.estimator!r}), or learn with estimator='wis'"
                )
            proxy.control = "table"  # valid with any estimator; the configuration's follows
            proxy.use(routines.estimator)
            proxy.window = routines.window
            proxy.control = routines.control
        self.pick = pick_sample or routines.pick_sample
        self.add = add_data or routines.add_data
        self.opt = optimize or routines.optimize
        for routine in (self.pick, self.add, self.opt):
            reset_routine(routine)
        self.policy = policy
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        log = None if storage is None else TrialLog(storage)
        if log is not None:  # before the first draw: the study records the seed
            if log.exists():
                log.check_matches(policy, self.config, self.rng)
            else:
                log.create(policy, self.config, self.rng)
        if proxy is None:
            proxy = Proxy(
                policy, routines.estimator, window=routines.window, control=routines.control
            )
        self.data = proxy
        self.theta_star = self.config.first_theta(policy, self.rng)
        self.estimate: Estimate | None = None
        self._started = False
        self._asked = 0
        self._told = 0
        self._pending: dict[int, Suggestion] = {}
        self.resumed: list[Told] = []
        self._log: TrialLog | None = None
        if log is not None:
            self._replay(log.events())
            self._log = log

    @classmethod
    def open(cls, storage: str | Path) -> Learner:
        """The learner of an existing study folder, resumed from its log."""
        meta = TrialLog(storage).read_meta()
        rng = np.random.default_rng()
        rng.bit_generator.state = meta["rng"]
        try:
            config = stored_config(meta["config"])
        except TypeError as exc:
            raise ValueError(f"the study at {storage} has an unknown setting: {exc}") from None
        return cls(policy_from_dict(meta["policy"]), config, seed=rng, storage=storage)

    @property
    def metadata(self) -> dict[str, Any]:
        """The free-form metadata of the study (empty without storage)."""
        return {} if self._log is None else dict(self._log.read_meta()["metadata"])

    def _replay(self, events: list[dict[str, Any]]) -> None:
        """Redo the logged asks and tells (see :mod:`scarce.learning.storage`)."""
        for event in events:
            self.rng.bit_generator.state = event["rng_before"]
            if event["event"] == "ask":
                s = self._ask()
                if s.id != event["id"] or not np.array_equal(
                    s.theta, np.asarray(event["theta"], dtype=np.float64)
                ):
                    raise ValueError(
                        f"the trial log does not replay: suggestion {event['id']} differs "
                        "from the one logged (was the study made by another version of scarce?)"
                    )
            else:
                suggestion = self._pending.get(int(event["id"]))
                episode = episode_from_dict(event)
                est = self._tell(event["id"], episode)
                assert suggestion is not None
                self.resumed.append(Told(suggestion, episode, self.theta_star.copy(), est))
            if "rng_after" in event:
                self.rng.bit_generator.state = event["rng_after"]

    def start(self) -> None:
        """Optimise on the stored trials, if any (once; ask and tell call it first)."""
        if self._started:
            return
        self._started = True
        if len(self.data):
            with threadpool_limits(limits=1, user_api="blas"):
                self.theta_star, self.estimate = self.opt(self.data, self.theta_star, 0, self.rng)

    @property
    def pending(self) -> tuple[int, ...]:
        """Ids of the suggestions asked and not yet told."""
        return tuple(self._pending)

    def suggestion(self, suggestion_id: int) -> Suggestion:
        """The pending (asked, not told) suggestion ``suggestion_id``."""
        try:
            return self._pending[int(suggestion_id)]
        except KeyError:
            raise ValueError(
                f"no pending suggestion {suggestion_id}; pending: {list(self._pending) or 'none'}"
            ) from None

    def ask(self) -> Suggestion:
        """The next policy to try (``pick_sample`` of the paper)."""
        if self._log is None:
            return self._ask()
        before = self.rng.bit_generator.state
        s = self._ask()
        self._log.append(ask_event(s.id, s.theta, s.exploit, before, self.rng))
        return s

    def _ask(self) -> Suggestion:
        self.start()
        self._asked += 1
        theta, exploit = self.pick(self.policy, self.data, self.theta_star, self._asked, self.rng)
        suggestion = Suggestion(self._asked, np.asarray(theta, dtype=np.float64), bool(exploit))
        self._pending[suggestion.id] = suggestion
        return suggestion

    def tell(self, suggestion_id: int, episode: Episode | Experience) -> Estimate:
        """Store the trial of suggestion ``suggestion_id`` and optimise: returns θ*'s estimate.

        ``episode`` holds the observations, actions and rewards of the trial as
        run, in the environment's own terms (memories may be unknown, -1).
        With storage it must be one :class:`~scarce.experience.Episode`.
        """
        if self._log is None:
            return self._tell(suggestion_id, episode)
        if not isinstance(episode, Episode):
            raise TypeError("a learner with storage is told one Episode per suggestion")
        log, before = self._log, self.rng.bit_generator.state
        # the trial is on disk before the optimisation starts: a crash then loses no trial
        return self._tell(
            suggestion_id,
            episode,
            lambda: log.append(tell_event(int(suggestion_id), episode, before)),
        )

    def _tell(
        self,
        suggestion_id: int,
        episode: Episode | Experience,
        stored: Callable[[], None] | None = None,
    ) -> Estimate:
        self.start()
        suggestion = self._pending.pop(int(suggestion_id), None)
        if suggestion is None:
            raise ValueError(
                f"suggestion {suggestion_id} was never asked or is already told; "
                f"pending: {list(self._pending) or 'none'}"
            )
        try:
            self.data = self.add(self.data, suggestion.theta, episode)  # type: ignore[arg-type]
        except Exception:
            self._pending[suggestion.id] = suggestion  # a rejected trial can be told again
            raise
        if stored is not None:
            stored()
        self._told += 1
        with threadpool_limits(limits=1, user_api="blas"):
            self.theta_star, est = self.opt(self.data, self.theta_star, self._told, self.rng)
        self.estimate = est
        return est

    def best(self) -> Best:
        """θ* now, with its estimate, standard error and effective sample size."""
        self.start()
        est = self.estimate
        if est is None:
            return Best(self.theta_star.copy(), float("nan"), float("nan"), 0.0, len(self.data))
        return Best(self.theta_star.copy(), est.value, est.se, est.ess, len(self.data))
