"""The learner math for all four algorithms, as `update(state, batch) -> (state, metrics, priorities)`.

One configurable learner, no copies: the flags in `AlgoConfig` pick the algorithm.

| algorithm   | twin_critics | dueling | policy_delay | replay    |
|-------------|--------------|---------|--------------|-----------|
| MADDPG      | false        | false   | 1            | uniform   |
| MATD3       | true         | false   | 2            | uniform   |
| PerMAD3     | true         | true    | 2            | per       |
| ECL-MAD3PG  | true         | true    | 2            | clustered |

`update` reads only its arguments (no globals, no replay access): the single-process trainer and the learner
service call the same function. For speed the networks and optimisers inside `state` are updated in place and
the same `state` object is returned; `state` is exactly what a checkpoint holds.

Each step: (1) target actions from each agent's own *next* observation with the *target* actors, greedy per
field (optionally smoothed with clipped Gaussian logit noise); (2) y = r + γ(1 − terminated)·min_c Q'_c —
truncation is not termination, so the critic bootstraps through the time limit; (3) critic loss
Σ_agents,critics mean_B w·δ², with w the replay IS weights; (4) every `policy_delay` critic updates, the actors
step on −Q_1,i(s, a_i = ST-Gumbel(π_i(o_i)), a_−i from the batch) plus a small logit penalty, and all targets
move by Polyak averaging. New priorities are |δ| averaged over agents and critics.

The same code trains a population of S seeds in one stacked forward (common/population.py): internally every
tensor carries a leading seed axis, which for one seed is a view of size 1, so S = 1 runs today's kernels on
today's shapes. Gradient clipping, noise draws, losses and priorities are per seed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from common import gradients, losses
from common.config import AlgoConfig, ConfigError
from common.flat import FlatParams
from common.networks import StackedActor, StackedCritic, one_hot_actions
from common.spec import EnvSpec


@dataclass
class LearnerState:
    """Everything the update changes: networks, targets, optimisers, counters and the noise generator(s).

    One generator per seed: a population of S seeds holds S, a single run one (`generator`).
    """

    actor: StackedActor
    critic: StackedCritic
    target_actor: StackedActor
    target_critic: StackedCritic
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer
    generators: tuple[torch.Generator, ...]
    spec: EnvSpec = field(repr=False)
    cfg: AlgoConfig = field(repr=False)
    updates: int = 0
    actor_updates: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    flat: dict[str, FlatParams] = field(default_factory=dict, repr=False)
    """Each network's parameters as one buffer (common/flat.py): "actor", "critic", "target_actor", ..."""

    @property
    def seeds(self) -> int:
        return len(self.generators)

    @property
    def generator(self) -> torch.Generator:
        """The noise generator of a single-seed learner."""
        if self.seeds != 1:
            raise AttributeError(f"a population of {self.seeds} seeds has one generator per seed: use .generators")
        return self.generators[0]

    def state_dict(self) -> dict:
        states = [g.get_state() for g in self.generators]
        return {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(), "target_critic": self.target_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "generator": states[0] if self.seeds == 1 else torch.stack(states),
            "updates": torch.tensor(self.updates), "actor_updates": torch.tensor(self.actor_updates),
        }

    def load_state_dict(self, d: dict) -> None:
        for name in ("actor", "critic", "target_actor", "target_critic", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(d[name])
        states = [d["generator"]] if self.seeds == 1 else list(d["generator"])
        for g, s in zip(self.generators, states, strict=True):
            g.set_state(s.contiguous())
        self.updates, self.actor_updates = int(d["updates"]), int(d["actor_updates"])


@dataclass(frozen=True)
class Batch:
    """A sampled joint batch as tensors; obs [B, n, O], act [B, n, F] (indices), rew/terminated [B, n].

    A population's batch has a leading seed axis on every field (`population.stack_batches`).
    """

    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    weights: torch.Tensor

    @staticmethod
    def from_numpy(data: dict[str, np.ndarray], weights: np.ndarray | None = None) -> Batch:
        b = data["obs"].shape[0]
        w = np.ones(b, np.float32) if weights is None else weights
        return Batch(
            obs=torch.from_numpy(np.ascontiguousarray(data["obs"], np.float32)),
            act=torch.from_numpy(np.ascontiguousarray(data["act"], np.int64)),
            rew=torch.from_numpy(np.ascontiguousarray(data["rew"], np.float32)),
            next_obs=torch.from_numpy(np.ascontiguousarray(data["next_obs"], np.float32)),
            terminated=torch.from_numpy(np.ascontiguousarray(data["terminated"], np.float32)),
            weights=torch.from_numpy(np.ascontiguousarray(w, np.float32)),
        )

    def to(self, device: torch.device) -> Batch:
        """The batch on `device`: itself on the CPU; pinned host memory and a non-blocking copy on a GPU."""
        if self.obs.device == device:
            return self
        pin = device.type == "cuda"
        return Batch(*(t.pin_memory().to(device, non_blocking=True) if pin else t.to(device)
                       for t in (self.obs, self.act, self.rew, self.next_obs, self.terminated, self.weights)))

    def lifted(self) -> Batch:
        """A leading seed axis of size 1 (views): the form the update computes on."""
        return Batch(*(t.unsqueeze(0) for t in (self.obs, self.act, self.rew, self.next_obs, self.terminated,
                                                 self.weights)))


def learner_device(cfg: AlgoConfig) -> torch.device:
    """`algo.device` as a torch device: cpu, or cuda[:N] where torch can reach one; else refused, naming the key."""
    try:
        device = torch.device(cfg.device)
    except RuntimeError as exc:
        raise ConfigError(f"algo.device: {cfg.device!r} is not a device (cpu, cuda, cuda:N)") from exc
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"algo.device: {cfg.device!r} is not one of cpu, cuda, cuda:N")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"algo.device: {cfg.device!r} requested but torch.cuda.is_available() is False on this "
                          "host (CPU build of torch, or no GPU); use algo.device=cpu, or see README 'Learner on a GPU'")
    return device


def make_learner(spec: EnvSpec, cfg: AlgoConfig, seed: int) -> LearnerState:
    torch.manual_seed(seed)
    actor = StackedActor(spec, cfg.hidden)
    critic = StackedCritic(spec, cfg.hidden, 2 if cfg.twin_critics else 1, cfg.dueling,
                           dueling_form=cfg.dueling_form, dueling_input=cfg.dueling_input)
    return assemble(spec, cfg, actor, critic, (torch.Generator().manual_seed(seed + 1),))


def assemble(spec: EnvSpec, cfg: AlgoConfig, actor: StackedActor, critic: StackedCritic,
             generators: tuple[torch.Generator, ...]) -> LearnerState:
    """A fresh LearnerState around given networks (targets are copies), on `algo.device`."""
    device = learner_device(cfg)
    actor, critic = actor.to(device), critic.to(device)
    target_actor = copy.deepcopy(actor).requires_grad_(False)
    target_critic = copy.deepcopy(critic).requires_grad_(False)
    flat = {"actor": FlatParams(actor), "critic": FlatParams(critic),
            "target_actor": FlatParams(target_actor, trainable=False),
            "target_critic": FlatParams(target_critic, trainable=False)}
    return LearnerState(
        actor=actor, critic=critic, target_actor=target_actor, target_critic=target_critic,
        actor_opt=torch.optim.Adam([flat["actor"].param], lr=cfg.actor_lr, fused=True),
        critic_opt=torch.optim.Adam([flat["critic"].param], lr=cfg.critic_lr, fused=True),
        generators=generators, spec=spec, cfg=cfg, device=device, flat=flat,
    )


def joint_state(obs: torch.Tensor) -> torch.Tensor:
    """[..., B, n, O] -> [..., B, n*O]: the centralised critic input."""
    return obs.flatten(-2)


agent_major = losses.agent_major


def _draw(state: LearnerState, shape: tuple[int, ...], normal: bool) -> torch.Tensor:
    """One draw of `shape` [n, B, A] per seed from that seed's generator, stacked to [S*n, B, A]."""
    draw = torch.randn if normal else torch.rand
    parts = [draw(shape, generator=g) for g in state.generators]
    out = parts[0] if len(parts) == 1 else torch.cat(parts)
    return out.to(state.device, non_blocking=True)


def _target_noise(state: LearnerState, next_obs: torch.Tensor) -> torch.Tensor | None:
    """Standard-normal target-smoothing draws [S*n, B, A] per seed, or None when smoothing is off."""
    if state.cfg.target_noise <= 0:
        return None
    return _draw(state, (state.spec.n_agents, next_obs.shape[1], state.spec.action_dim), normal=True)


def target_actions(state: LearnerState, next_obs: torch.Tensor) -> torch.Tensor:
    """Greedy target-actor actions from each agent's own next observation: [B, n*action_dim]."""
    obs = next_obs.unsqueeze(0)
    return losses.target_actions(state.target_actor, state.spec, state.cfg, obs, _target_noise(state, obs))[0]


def critic_targets(state: LearnerState, batch: Batch) -> torch.Tensor:
    """y [n_agents, B] = r + γ (1 − terminated) min_c Q'_c(s', π'(o'))."""
    b = batch.lifted()
    return losses.td_targets(state.target_actor, state.target_critic, state.spec, state.cfg, b.next_obs, b.rew,
                             b.terminated, _target_noise(state, b.next_obs))[0]


def clip_per_seed(params: list[torch.nn.Parameter], layout: tuple[int, int], clip: float) -> torch.Tensor:
    """`clip_grad_norm_` on each seed's slice of the grads separately; returns the norms [S].

    Each seed's slice of every grad is made contiguous and normed by the same kernel `clip_grad_norm_`
    uses, so a seed's clip coefficient is bitwise the one it gets alone."""
    outer, seeds = layout
    grads = [p.grad for p in params if p.grad is not None]
    if clip <= 0:
        return torch.zeros(seeds, device=params[0].device)
    if seeds == 1:  # clip_grad_norm_'s kernels without its per-call grouping of tensors by device and dtype
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
        torch._foreach_mul_(grads, (clip / (total + 1e-6)).clamp(max=1.0))
        return total.reshape(1)
    rows = [g.view(outer, seeds, -1).transpose(0, 1).reshape(seeds, -1) for g in grads]  # [S, ...] each
    norms = torch.stack(torch._foreach_norm([r[k] for k in range(seeds) for r in rows])).view(seeds, len(rows))
    total = torch.stack([torch.linalg.vector_norm(norms[k]) for k in range(seeds)])
    coef = (clip / (total + 1e-6)).clamp(max=1.0).view(1, seeds, 1)
    for g in grads:
        g.view(outer, seeds, -1).mul_(coef)
    return total


def adam_step(opt: torch.optim.Adam) -> None:
    """`opt.step()` for our one-flat-parameter fused Adam, minus Optimizer.step's per-call Python (hooks,
    grouping by device and dtype): the same two kernels on the optimiser's own state, so the same numbers.
    The first step (state not yet created) and any other optimiser go through `opt.step()`."""
    group = opt.param_groups[0]
    state = opt.state.get(group["params"][0]) if len(opt.param_groups) == 1 else None
    if (not state or not group.get("fused") or group["amsgrad"] or group["maximize"]
            or group.get("decoupled_weight_decay") or len(group["params"]) != 1):
        opt.step()
        return
    p = group["params"][0]
    beta1, beta2 = group["betas"]
    torch._foreach_add_([state["step"]], 1)
    torch._fused_adam_([p], [p.grad], [state["exp_avg"]], [state["exp_avg_sq"]], [], [state["step"]],
                       amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                       eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor, flat: FlatParams, layout: tuple[int, int],
          clip: float) -> torch.Tensor:
    flat.zero_grad()
    loss.backward()
    norm = clip_per_seed(flat.params, layout, clip)
    adam_step(opt)
    return norm


def _apply(opt: torch.optim.Optimizer, grads: list[torch.Tensor], flat: FlatParams, layout: tuple[int, int],
           clip: float) -> torch.Tensor:
    """`_step` for hand-written gradients (common/gradients.py): write them, clip per seed, one Adam step."""
    with torch.no_grad():
        flat.set_grads(grads)
        norm = clip_per_seed(flat.params, layout, clip)
    adam_step(opt)
    return norm


def _critic_step(state: LearnerState, batch: Batch, joint: torch.Tensor) -> tuple[dict, torch.Tensor]:
    """Lifted batch, joint one-hots [S, B, nA] -> per-seed metric tensors [S], |δ| priorities [S, B]."""
    noise = _target_noise(state, batch.next_obs)
    if gradients.supported(state.critic):
        grads, (per_seed, priorities, q_mean, y_mean) = losses.run(
            gradients.critic_loss_grads, state.critic, state.target_actor, state.target_critic, state.spec,
            state.cfg, batch.obs, joint, batch.rew, batch.next_obs, batch.terminated, batch.weights, noise,
            compiled=state.cfg.compile)
        grad = _apply(state.critic_opt, grads, state.flat["critic"], state.critic.seed_layout, state.cfg.grad_clip)
    else:
        per_seed, priorities, q_mean, y_mean = losses.run(
            losses.critic_loss, state.critic, state.target_actor, state.target_critic, state.spec, state.cfg,
            batch.obs, joint, batch.rew, batch.next_obs, batch.terminated, batch.weights, noise,
            compiled=state.cfg.compile)
        grad = _step(state.critic_opt, per_seed.sum(), state.flat["critic"], state.critic.seed_layout,
                     state.cfg.grad_clip)
    metrics = {"losses/critic": per_seed.detach(), "losses/critic_grad_norm": grad, "q/mean": q_mean,
               "q/target_mean": y_mean}
    return metrics, priorities


def policy_joint_actions(state: LearnerState, batch: Batch, fresh: torch.Tensor) -> torch.Tensor:
    """[n, B, n*A]: row i is the batch's joint action with agent i's own slot replaced by fresh[i]."""
    base = one_hot_actions(batch.act, state.spec).unsqueeze(0)
    return losses.policy_joint_actions(state.critic, base, fresh.unsqueeze(0))[0]


def _actor_step(state: LearnerState, batch: Batch, base: torch.Tensor) -> dict:
    """Lifted batch, base one-hots [S, B, n, A] -> per-seed metric tensors [S]."""
    cfg, spec = state.cfg, state.spec
    u = _draw(state, (spec.n_agents, batch.obs.shape[1], spec.action_dim), normal=False)
    if gradients.supported(state.critic):
        grads, (pg, reg) = losses.run(gradients.actor_loss_grads, state.actor, state.critic, spec, cfg, batch.obs,
                                      base, batch.weights, u, compiled=cfg.compile)
        grad = _apply(state.actor_opt, grads, state.flat["actor"], state.actor.seed_layout, cfg.grad_clip)
    else:
        state.critic.requires_grad_(False)
        try:
            pg, reg = losses.run(losses.actor_loss, state.actor, state.critic, spec, cfg, batch.obs, base,
                                 batch.weights, u, compiled=cfg.compile)
        finally:
            state.critic.requires_grad_(True)
        grad = _step(state.actor_opt, (pg + reg).sum(), state.flat["actor"], state.actor.seed_layout,
                     cfg.grad_clip)
    state.actor_updates += 1
    return {"losses/actor": pg.detach(), "losses/actor_grad_norm": grad}


@torch.no_grad()
def soft_update(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    t, s = list(target.parameters()), list(source.parameters())
    torch._foreach_lerp_(t, s, tau)


def update_stacked(state: LearnerState, batch: Batch) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """One update on a lifted batch (leading seed axis); metrics as tensors [S], priorities [S, B]."""
    cfg = state.cfg
    batch = batch.to(state.device)
    base = one_hot_actions(batch.act, state.spec)  # [S, B, n, A], shared by both steps
    metrics, priorities = _critic_step(state, batch, base.flatten(-2))
    state.updates += 1
    if state.updates % cfg.policy_delay == 0:
        metrics.update(_actor_step(state, batch, base))
        flat = state.flat
        with torch.no_grad():  # Polyak averaging of each whole flat buffer: one op per network
            flat["target_actor"].data.lerp_(flat["actor"].data, cfg.tau)
            flat["target_critic"].data.lerp_(flat["critic"].data, cfg.tau)
    return metrics, priorities


def update(state: LearnerState, batch: Batch) -> tuple[LearnerState, dict[str, float], np.ndarray]:
    """One learner update; returns the (updated) state, scalar metrics and new |δ| priorities [B]."""
    if state.seeds != 1:
        raise TypeError(f"a population of {state.seeds} seeds: use common.population.update_population")
    metrics, priorities = update_stacked(state, batch.lifted())
    names = list(metrics)
    values = torch.stack([metrics[k].reshape(()) for k in names]).cpu().tolist()  # one copy, one sync
    out = dict(zip(names, values, strict=True))
    out["learner/updates"] = float(state.updates)
    return state, out, priorities[0].cpu().numpy().astype(np.float64)


@torch.no_grad()
def critic_values(state: LearnerState, obs: np.ndarray, act: np.ndarray) -> dict[str, np.ndarray]:
    """Q estimates at (s_t, a_t) for obs [T, n, O], act [T, n, F]: {"q1": [T, n], "min": [T, n] if twin}."""
    n = state.spec.n_agents
    o = torch.from_numpy(np.ascontiguousarray(obs, np.float32)).to(state.device)
    a = torch.from_numpy(np.asarray(act, np.int64)).to(state.device)
    joint = one_hot_actions(a, state.spec).reshape(o.shape[0], -1)
    q = state.critic(joint_state(o), joint.unsqueeze(0).expand(n, -1, -1))  # [C, n, T]
    out = {"q1": q[0].T.cpu().numpy()}
    if q.shape[0] > 1:
        out["min"] = q.min(0).values.T.cpu().numpy()
    return out
