"""Build a `StackedEnv` from an `EnvConfig`: the one place that knows which package holds which env."""

from __future__ import annotations

from typing import Any

from common.config import EnvConfig
from common.envs.adapter import StackedEnv
from common.spec import EnvSpec


def _mpe_teams(agents: list[str]) -> dict[str, tuple[str, ...]]:
    return {
        "adversary": tuple(a for a in agents if a.startswith("adversary")),
        "good": tuple(a for a in agents if not a.startswith("adversary")),
    }


def _make_simple_tag(max_cycles: int, kwargs: dict[str, Any]) -> Any:
    from mpe2 import simple_tag_v3

    return simple_tag_v3.parallel_env(max_cycles=max_cycles, continuous_actions=False, **kwargs)


def _make_simple_adversary(max_cycles: int, kwargs: dict[str, Any]) -> Any:
    from mpe2 import simple_adversary_v3

    return simple_adversary_v3.parallel_env(max_cycles=max_cycles, continuous_actions=False, **kwargs)


def _make_maccsp(max_cycles: int, kwargs: dict[str, Any]) -> Any:
    from common.envs import maccsp

    return maccsp.parallel_env(max_cycles=max_cycles, **kwargs)


_BUILDERS = {
    "simple_tag": _make_simple_tag,
    "simple_adversary": _make_simple_adversary,
    "maccsp": _make_maccsp,
}


def make_env(cfg: EnvConfig, max_cycles: int | None = None) -> StackedEnv:
    """Build the env; `max_cycles` overrides the config (the overestimation measurement rolls out longer)."""
    if cfg.name not in _BUILDERS:
        raise ValueError(f"env.name: unknown env {cfg.name!r} (known: {sorted(_BUILDERS)})")
    horizon = max_cycles if max_cycles is not None else cfg.max_cycles
    raw = _BUILDERS[cfg.name](horizon, dict(cfg.kwargs))
    agents = list(raw.possible_agents)
    teams = _mpe_teams(agents) if cfg.name != "maccsp" else {"red": tuple(agents)}
    return StackedEnv(raw, cfg.name, teams, horizon)


def env_spec(cfg: EnvConfig) -> EnvSpec:
    """The spec of the configured env, for services that size things from it but never step it."""
    env = make_env(cfg)
    try:
        return env.spec
    finally:
        env.close()
