r"""Learning from scarce experience: the ``learn`` loop and its three replaceable routines.

* :mod:`~scarce.learning.pick_sample` — which policy to try next;
* :mod:`~scarce.learning.add_data` — what to keep of each trial;
* :mod:`~scarce.learning.optimize` — the new θ* from the stored trials;
* :mod:`~scarce.learning.evidence` — adopt a new θ* only on evidence, and gather it;
* :mod:`~scarce.learning.stall` — a fresh start beside a stalled θ*, kept on evidence;
* :mod:`~scarce.learning.config` — :class:`LearnConfig`, every named option, validated;
* :mod:`~scarce.learning.ask_tell` — :class:`Learner`: the loop as ask/tell, for trials run
  elsewhere;
* :mod:`~scarce.learning.loop` — :func:`learn`, :func:`iter_learn` and their results.
"""

from scarce.learning.add_data import AddData, KeepRelevant, keep_all, keep_last
from scarce.learning.ask_tell import Best, Learner, Suggestion
from scarce.learning.config import ALGORITHMS, LEARN_ESTIMATORS, LearnConfig, LearnOptions, Routines
from scarce.learning.evidence import (
    ChallengeExplore,
    EvidenceGate,
    NoiseSwitch,
    policy_noise,
    trial_noise,
)
from scarce.learning.loop import LearnResult, TrialRecord, iter_learn, learn, trial_rng
from scarce.learning.optimize import (
    AdamStep,
    FullOptimizer,
    GradientStep,
    GridSearch,
    ModelPlan,
    Optimize,
    first_near_max,
    fitted_model_gradient,
    fitted_model_plan,
    fitted_value,
    is_one_dimensional,
)
from scarce.learning.pick_sample import (
    DEFAULT_EXPLORE,
    EXPLORERS,
    CoordinateExplore,
    LocalExplore,
    MixedExplore,
    MixtureExplore,
    PickSample,
    RowExplore,
    ScheduledExplore,
    Stateful,
    UniformExplore,
    explorer,
)
from scarce.learning.stall import StallExplore, StallRestart

__all__ = [
    "ALGORITHMS",
    "DEFAULT_EXPLORE",
    "EXPLORERS",
    "LEARN_ESTIMATORS",
    "AdamStep",
    "AddData",
    "Best",
    "ChallengeExplore",
    "CoordinateExplore",
    "EvidenceGate",
    "FullOptimizer",
    "GradientStep",
    "GridSearch",
    "KeepRelevant",
    "LearnConfig",
    "LearnOptions",
    "LearnResult",
    "Learner",
    "LocalExplore",
    "MixedExplore",
    "MixtureExplore",
    "ModelPlan",
    "NoiseSwitch",
    "Optimize",
    "PickSample",
    "Routines",
    "RowExplore",
    "ScheduledExplore",
    "StallExplore",
    "StallRestart",
    "Stateful",
    "Suggestion",
    "TrialRecord",
    "UniformExplore",
    "explorer",
    "first_near_max",
    "fitted_model_gradient",
    "fitted_model_plan",
    "fitted_value",
    "is_one_dimensional",
    "iter_learn",
    "keep_all",
    "keep_last",
    "learn",
    "policy_noise",
    "trial_noise",
    "trial_rng",
]
