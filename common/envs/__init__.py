"""Environments behind one stacked-array adapter: mpe2 simple_tag / simple_adversary and MACCSP."""

from common.envs.adapter import StackedEnv, Step
from common.envs.registry import env_spec, make_env

__all__ = ["StackedEnv", "Step", "env_spec", "make_env"]
