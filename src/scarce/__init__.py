r"""scarce — reinforcement learning from scarce experience.

Likelihood-ratio policy search that keeps every trial (Peshkin & Shelton,
"Learning from Scarce Experience", ICML 2002).
"""

from scarce.envs import (
    EnvInfo,
    PomdpFileError,
    TabularPOMDP,
    TabularPOMDPEnv,
    get_model,
    list_envs,
    make,
    read_pomdp,
    write_pomdp,
)
from scarce.estimators import effective_sample_size
from scarce.exact import exact_value, value_curve
from scarce.experience import Episode, Experience
from scarce.learning import (
    ALGORITHMS,
    DEFAULT_EXPLORE,
    EXPLORERS,
    Best,
    CoordinateExplore,
    FullOptimizer,
    GradientStep,
    GridSearch,
    LearnConfig,
    Learner,
    LearnResult,
    LocalExplore,
    MixedExplore,
    MixtureExplore,
    RowExplore,
    ScheduledExplore,
    Suggestion,
    TrialRecord,
    UniformExplore,
    explorer,
    iter_learn,
    keep_all,
    keep_last,
    learn,
)
from scarce.logged import LoggedExperience, from_table, read_experience, write_experience
from scarce.offpolicy import OffPolicyEstimate, add_to_proxy, evaluate_logged
from scarce.planning import Optimum, exact_optimum, exact_value_and_gradient
from scarce.policies import FiniteStateController, ReactivePolicy, parse_policy
from scarce.policies.likelihood import log_likelihood, weighted_score
from scarce.policy_io import load_policy, save_policy
from scarce.proxy import Estimate, Proxy
from scarce.sampling import MonteCarloEstimate, monte_carlo_value, rollouts, sample

__version__ = "0.1.0"

__all__ = [
    "ALGORITHMS",
    "DEFAULT_EXPLORE",
    "EXPLORERS",
    "Best",
    "CoordinateExplore",
    "EnvInfo",
    "Episode",
    "Estimate",
    "Experience",
    "FiniteStateController",
    "FullOptimizer",
    "GradientStep",
    "GridSearch",
    "LearnConfig",
    "LearnResult",
    "Learner",
    "LocalExplore",
    "LoggedExperience",
    "MixedExplore",
    "MixtureExplore",
    "MonteCarloEstimate",
    "OffPolicyEstimate",
    "Optimum",
    "PomdpFileError",
    "Proxy",
    "ReactivePolicy",
    "RowExplore",
    "ScheduledExplore",
    "Suggestion",
    "TabularPOMDP",
    "TabularPOMDPEnv",
    "TrialRecord",
    "UniformExplore",
    "__version__",
    "add_to_proxy",
    "effective_sample_size",
    "evaluate_logged",
    "exact_optimum",
    "exact_value",
    "exact_value_and_gradient",
    "explorer",
    "from_table",
    "get_model",
    "iter_learn",
    "keep_all",
    "keep_last",
    "learn",
    "list_envs",
    "load_policy",
    "log_likelihood",
    "make",
    "monte_carlo_value",
    "parse_policy",
    "read_experience",
    "read_pomdp",
    "rollouts",
    "sample",
    "save_policy",
    "value_curve",
    "weighted_score",
    "write_experience",
    "write_pomdp",
]
