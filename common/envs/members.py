"""One env per population member, stepped together: `make_member_envs(cfg, seeds)`.

A population of S seeds (common/population.py) acts for all members in one stacked forward, so its envs are
stepped together too. Two implementations share one small interface:

* `VecMemberEnvs`: one `VecMPE` with S copies (`env.kwargs.backend: vecmpe` on an MPE env whose episodes all
  last `max_cycles` steps), one numpy step for every member; copy k is seeded once from member k's seed and
  auto-resets from its own generator, so what member k sees does not depend on S or on the other members;
* `ListMemberEnvs`: S ordinary `StackedEnv`s (mpe2, MACCSP, anything `make_env` builds), each reset with a
  seed drawn from its member's own generator, as the rollout worker resets its env.

Members that end an episode can be told to `wait` (the population checkpoints only when every member is at an
episode boundary, and a member at its budget stops); waiting members are not stepped. The vectorised copies
end their episodes together, so there a wait covers all members or none.

    envs = make_member_envs(cfg.env, [11, 12, 13])
    obs = envs.obs                       # [S, agents, max_obs_dim], the current observations
    out = envs.step(actions)             # actions [S, agents, fields]; out.done [S]; out.active [S]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import EnvConfig
from common.envs.adapter import StackedEnv
from common.envs.registry import make_env
from common.spec import EnvSpec

SEED_BOUND = 2**31 - 1


@dataclass(frozen=True)
class MemberStep:
    """One joint step of every member. Rows of inactive (waiting) members hold zeros and `active` is False."""

    next_obs: np.ndarray  # float32 [S, A, D]: each member's observation after its step (its transition's next_obs)
    rew: np.ndarray  # float32 [S, A]
    terminated: np.ndarray  # bool [S, A]
    truncated: np.ndarray  # bool [S, A]
    done: np.ndarray  # bool [S]: the member's episode ended at this step
    active: np.ndarray  # bool [S]: the member was stepped
    infos: list[dict[str, Any]]


class ListMemberEnvs:
    """S `StackedEnv`s; a member's next episode starts (seeded from its generator) at its next step."""

    def __init__(self, cfg: EnvConfig, seeds: list[int]) -> None:
        self.envs: list[StackedEnv] = [make_env(cfg) for _ in seeds]
        self.spec: EnvSpec = self.envs[0].spec
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self.current: list[np.ndarray | None] = [None] * len(seeds)
        self.waiting = np.zeros(len(seeds), bool)

    @property
    def size(self) -> int:
        return len(self.envs)

    @property
    def at_boundary(self) -> np.ndarray:
        """bool [S]: the member has no running episode (its next step starts one)."""
        return np.array([c is None for c in self.current])

    def wait(self, mask: np.ndarray) -> None:
        """Members in `mask` (each at an episode boundary) are not stepped until released."""
        if np.any(mask & ~self.at_boundary):
            raise RuntimeError("only a member at an episode boundary can wait")
        self.waiting = self.waiting | mask

    def release(self) -> None:
        self.waiting[:] = False

    @property
    def obs(self) -> np.ndarray:
        """[S, A, D]: each active member's current observation (starting its next episode where needed)."""
        for k, env in enumerate(self.envs):
            if self.current[k] is None and not self.waiting[k]:
                self.current[k] = env.reset(seed=int(self.rngs[k].integers(SEED_BOUND)))
        zero = np.zeros((self.spec.n_agents, self.spec.max_obs_dim), np.float32)
        return np.stack([zero if c is None else c for c in self.current])

    def step(self, actions: np.ndarray) -> MemberStep:
        s, a, d = self.size, self.spec.n_agents, self.spec.max_obs_dim
        self.obs  # noqa: B018 - starts the episodes of members that need one
        next_obs = np.zeros((s, a, d), np.float32)
        rew = np.zeros((s, a), np.float32)
        term, trunc = np.zeros((s, a), bool), np.zeros((s, a), bool)
        done, active = np.zeros(s, bool), ~self.waiting
        infos: list[dict[str, Any]] = [{} for _ in range(s)]
        for k in np.flatnonzero(active):
            out = self.envs[k].step(actions[k])
            next_obs[k], rew[k], term[k], trunc[k], infos[k] = out.obs, out.rew, out.terminated, out.truncated, out.info
            done[k] = out.done
            self.current[k] = None if out.done else out.obs
        return MemberStep(next_obs, rew, term, trunc, done, active.copy(), infos)

    def member_state(self, k: int) -> dict[str, Any]:
        """JSON: member k's generator (its env is rebuilt at an episode boundary on restore)."""
        if not self.at_boundary[k]:
            raise RuntimeError(f"member {k} can be saved only at an episode boundary")
        return {"kind": "list", "rng": self.rngs[k].bit_generator.state}

    def load_member_state(self, k: int, state: dict[str, Any]) -> None:
        if state.get("kind") != "list":
            raise ValueError(f"member env state is for {state.get('kind')!r} envs, not listed envs")
        self.rngs[k].bit_generator.state = state["rng"]
        self.current[k] = None

    def close(self) -> None:
        for env in self.envs:
            env.close()


class VecMemberEnvs:
    """S copies of one `VecMPE`; every copy's episode lasts `max_cycles` steps, so all end together."""

    def __init__(self, cfg: EnvConfig, seeds: list[int]) -> None:
        from common.envs.vecmpe import simple_adversary_v3, simple_tag_v3

        module = {"simple_tag": simple_tag_v3, "simple_adversary": simple_adversary_v3}[cfg.name]
        kwargs = {k: v for k, v in cfg.kwargs.items() if k != "backend"}
        self.vec = module.vec_env(len(seeds), max_cycles=cfg.max_cycles, autoreset=True, **kwargs)
        probe = make_env(cfg)  # the spec (teams, dims) exactly as every other part of the system sees it
        self.spec = probe.spec
        probe.close()
        self.current = self.vec.reset(seed=[int(np.random.default_rng(s).integers(SEED_BOUND)) for s in seeds])
        self.started = np.zeros(len(seeds), bool)  # False until a copy's running episode takes its first step
        self.waiting = np.zeros(len(seeds), bool)

    @property
    def size(self) -> int:
        return self.vec.num_envs

    @property
    def at_boundary(self) -> np.ndarray:
        return ~self.started

    def wait(self, mask: np.ndarray) -> None:
        if np.any(mask & ~self.at_boundary):
            raise RuntimeError("only a member at an episode boundary can wait")
        waiting = self.waiting | mask
        if waiting.any() and not waiting.all():  # copies of one VecMPE step together
            raise RuntimeError("vectorised member envs wait all together or not at all")
        self.waiting = waiting

    def release(self) -> None:
        self.waiting[:] = False

    @property
    def obs(self) -> np.ndarray:
        return self.current

    def step(self, actions: np.ndarray) -> MemberStep:
        if self.waiting.any():
            raise RuntimeError("step with every vectorised member waiting")
        out = self.vec.step(np.asarray(actions)[..., 0])
        self.current = out.obs
        self.started = ~out.done
        s = self.size
        return MemberStep(out.final_obs, out.rewards, out.terminated, out.truncated, out.done, np.ones(s, bool),
                          [{} for _ in range(s)])

    def member_state(self, k: int) -> dict[str, Any]:
        """JSON: copy k's world (the episode that starts next) and generator."""
        if not self.at_boundary[k]:
            raise RuntimeError(f"member {k} can be saved only at an episode boundary")
        v = self.vec
        return {"kind": "vec", "pos": v.pos[k].tolist(), "vel": v.vel[k].tolist(), "goal": int(v.goal[k]),
                "rng": v._rngs[k].bit_generator.state}

    def load_member_state(self, k: int, state: dict[str, Any]) -> None:
        v = self.vec
        if state.get("kind") != "vec":
            raise ValueError(f"member env state is for {state.get('kind')!r} envs, not vectorised copies")
        v.pos[k], v.vel[k], v.goal[k] = np.asarray(state["pos"]), np.asarray(state["vel"]), int(state["goal"])
        v.steps[k], v.ended[k] = 0, False
        v._rngs[k].bit_generator.state = state["rng"]
        self.current, self.started[k] = v.observe(), False

    def close(self) -> None:
        return None


def vectorisable(cfg: EnvConfig) -> bool:
    """The vectorised copies need the vecmpe backend and episodes that never end early."""
    return (cfg.name in ("simple_tag", "simple_adversary") and cfg.kwargs.get("backend") == "vecmpe"
            and not cfg.kwargs.get("terminate_on_success", False))


def make_member_envs(cfg: EnvConfig, seeds: list[int]) -> ListMemberEnvs | VecMemberEnvs:
    """One env per member seed: vectorised copies where the config allows, else a list of envs."""
    return VecMemberEnvs(cfg, seeds) if vectorisable(cfg) else ListMemberEnvs(cfg, seeds)
