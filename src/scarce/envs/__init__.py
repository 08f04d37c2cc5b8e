"""Environments: tabular POMDP models, the Gymnasium env, built-in problems."""

from scarce.envs.builtin import bandit_hf, bandit_ht, load_unload
from scarce.envs.gym_env import TabularPOMDPEnv
from scarce.envs.model import TabularPOMDP
from scarce.envs.pomdp_file import PomdpFileError, read_pomdp, write_pomdp
from scarce.envs.registry import EnvInfo, get_model, list_envs, make

__all__ = [
    "EnvInfo",
    "PomdpFileError",
    "TabularPOMDP",
    "TabularPOMDPEnv",
    "bandit_hf",
    "bandit_ht",
    "get_model",
    "list_envs",
    "load_unload",
    "make",
    "read_pomdp",
    "write_pomdp",
]
