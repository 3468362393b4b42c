"""All agents' actors and critics stacked into batched modules: one forward for every agent at once.

A `StackedLinear` holds G independent weight matrices [G, in, out] and applies them with one `baddbmm`, so
G agents (or 2·G twin critics) cost one kernel per layer instead of a Python loop. `forward_member(g, x)` runs
a single member with the same weights; the benchmark uses it for the per-agent-loop baseline.

Critics see the centralised input: every agent's (zero-padded) observation and every agent's one-hot action.
The dueling critic follows the paper's Eq. 19 and Fig. 6b as decided in docs/architecture.md:
    h = trunk(s)                         shared trunk on state features
    V_i(s) = v_head(h)                   value head on state features only
    A_i(s, ·, a_-i) = a_head(h, a_-i)    one advantage per alternative of agent i's own action, per field
    Q_i(s, a) = V_i + Σ_f [A_f(a_i,f) − max_k A_f(k)]
so max over agent i's own actions of (Q_i − V_i) is exactly 0 and the max costs nothing extra. With several
action fields (factored MACCSP) the advantage is a sum over fields, which keeps the max exact.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from common.spec import EnvSpec


class StackedLinear(nn.Module):
    """G independent affine maps applied in one batched matmul: x [G, B, in] -> [G, B, out]."""

    def __init__(self, groups: int, fan_in: int, fan_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(fan_in)
        self.weight = nn.Parameter(torch.empty(groups, fan_in, fan_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(groups, 1, fan_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor, upto: int | None = None) -> torch.Tensor:
        """All members, or only the first `upto` of them (e.g. the first of two twin critics)."""
        if upto is None:
            return torch.baddbmm(self.bias, x, self.weight)
        return torch.baddbmm(self.bias[:upto], x, self.weight[:upto])

    def forward_member(self, g: int, x: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.bias[g], x, self.weight[g])


class StackedMLP(nn.Module):
    """ReLU MLP with G stacked members."""

    def __init__(self, groups: int, sizes: list[int]) -> None:
        super().__init__()
        self.layers = nn.ModuleList(StackedLinear(groups, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))

    def forward(self, x: torch.Tensor, upto: int | None = None) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x, upto)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x

    def forward_member(self, g: int, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer.forward_member(g, x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x


class StackedActor(nn.Module):
    """Deterministic actors, one per agent: obs [n_agents, B, max_obs] -> logits [n_agents, B, action_dim]."""

    def __init__(self, spec: EnvSpec, hidden: int) -> None:
        super().__init__()
        self.mlp = StackedMLP(spec.n_agents, [spec.max_obs_dim, hidden, hidden, spec.action_dim])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(obs)


class StackedCritic(nn.Module):
    """Centralised critics Q_c,i(s, a) for c in range(n_critics), i in range(n_agents), batched.

    forward(state [B, S], joint_act [n_agents, B, n_agents*action_dim]) -> Q [n_critics, n_agents, B].
    `joint_act[i]` is the joint action agent i's critic evaluates (they differ in the actor loss, where
    agent i's own slot holds its fresh policy action).
    """

    def __init__(self, spec: EnvSpec, hidden: int, n_critics: int, dueling: bool) -> None:
        super().__init__()
        self.spec, self.n_critics, self.dueling = spec, n_critics, dueling
        groups = n_critics * spec.n_agents
        state_dim = spec.n_agents * spec.max_obs_dim
        joint_dim = spec.n_agents * spec.action_dim
        if dueling:
            self.trunk = StackedMLP(groups, [state_dim, hidden, hidden])
            self.v_head = StackedLinear(groups, hidden, 1)
            self.a_head = StackedMLP(groups, [hidden + joint_dim, hidden, spec.action_dim])
        else:
            self.q_net = StackedMLP(groups, [state_dim + joint_dim, hidden, hidden, 1])
        own = torch.zeros(spec.n_agents, joint_dim)
        for i in range(spec.n_agents):
            own[i, i * spec.action_dim : (i + 1) * spec.action_dim] = 1.0
        self.register_buffer("own_mask", own, persistent=False)

    @staticmethod
    def _tile(x: torch.Tensor, critics: int) -> torch.Tensor:
        """[n_agents, B, D] -> [critics * n_agents, B, D] (critic-major order)."""
        return x if critics == 1 else x.repeat(critics, 1, 1)

    def forward(self, state: torch.Tensor, joint_act: torch.Tensor, critics: int | None = None) -> torch.Tensor:
        """Q [critics, n_agents, B]; `critics=1` evaluates only the first twin (the actor loss needs only Q_1)."""
        c = self.n_critics if critics is None else critics
        n, batch = self.spec.n_agents, state.shape[0]
        upto = None if c == self.n_critics else c * n
        if not self.dueling:
            x = torch.cat([state.unsqueeze(0).expand(n, -1, -1), joint_act], dim=-1)
            return self.q_net(self._tile(x, c), upto).view(c, n, batch)
        value, adv = self.value_and_advantages(state, joint_act, c)
        own = self._tile(self.own_action(joint_act), c)  # [G, B, action_dim]
        q = value.squeeze(-1) + (adv * own).sum(-1) - self._field_max_sum(adv)
        return q.view(c, n, batch)

    def forward_member(self, c: int, i: int, state: torch.Tensor, joint_i: torch.Tensor) -> torch.Tensor:
        """Critic c of agent i alone (the per-agent-loop baseline): state [B, S], joint_i [B, n*A] -> [B]."""
        g, a = c * self.spec.n_agents + i, self.spec.action_dim
        if not self.dueling:
            return self.q_net.forward_member(g, torch.cat([state, joint_i], -1)).squeeze(-1)
        h = self.trunk.forward_member(g, state)
        adv = self.a_head.forward_member(g, torch.cat([h, joint_i * (1.0 - self.own_mask[i])], -1))
        own = joint_i[:, i * a : (i + 1) * a]
        return self.v_head.forward_member(g, h).squeeze(-1) + (adv * own).sum(-1) - self._field_max_sum(adv)

    def value_and_advantages(self, state: torch.Tensor, joint_act: torch.Tensor,
                             critics: int | None = None) -> tuple[torch.Tensor, ...]:
        """Dueling parts: V [G, B, 1] and A for every own alternative [G, B, action_dim]."""
        c = self.n_critics if critics is None else critics
        g = c * self.spec.n_agents
        upto = None if c == self.n_critics else g
        h = self.trunk(state.unsqueeze(0).expand(g, -1, -1).contiguous(), upto)
        others = joint_act * (1.0 - self.own_mask.unsqueeze(1))  # agent i's own slot zeroed
        adv = self.a_head(torch.cat([h, self._tile(others, c)], dim=-1), upto)
        return self.v_head(h, upto), adv

    def own_action(self, joint_act: torch.Tensor) -> torch.Tensor:
        """Agent i's own one-hot slice of joint_act[i]: [n_agents, B, action_dim]."""
        n, a = self.spec.n_agents, self.spec.action_dim
        blocks = joint_act.view(n, joint_act.shape[1], n, a)
        idx = torch.arange(n, device=joint_act.device)
        return blocks[idx, :, idx, :]

    def _field_max_sum(self, adv: torch.Tensor) -> torch.Tensor:
        fields = self.spec.action_fields
        if len(fields) == 1:
            return adv.max(-1).values
        return sum(part.max(-1).values for part in torch.split(adv, list(fields), dim=-1))


def one_hot_actions(act: torch.Tensor, spec: EnvSpec) -> torch.Tensor:
    """Action indices [..., n_fields] -> concatenated one-hots [..., action_dim] (float)."""
    parts = [nn.functional.one_hot(act[..., f].long(), n) for f, n in enumerate(spec.action_fields)]
    return torch.cat(parts, dim=-1).float()


def greedy_one_hot(logits: torch.Tensor, spec: EnvSpec) -> torch.Tensor:
    """Per-field argmax as one-hots, same shape as logits."""
    parts = torch.split(logits, list(spec.action_fields), dim=-1)
    return torch.cat([nn.functional.one_hot(p.argmax(-1), p.shape[-1]).float() for p in parts], dim=-1)


def greedy_indices(logits: torch.Tensor, spec: EnvSpec) -> torch.Tensor:
    """Per-field argmax indices [..., n_fields]."""
    return torch.stack([p.argmax(-1) for p in torch.split(logits, list(spec.action_fields), dim=-1)], -1)


def gumbel_straight_through(logits: torch.Tensor, spec: EnvSpec, tau: float,
                            generator: torch.Generator | None = None) -> torch.Tensor:
    """Hard one-hot sample per field in the forward pass, soft Gumbel-softmax gradient in the backward pass."""
    u = torch.rand(logits.shape, generator=generator, dtype=logits.dtype).clamp_(1e-10, 1.0 - 1e-7)
    noisy = (logits - torch.log(-torch.log(u))) / tau
    out = []
    for part in torch.split(noisy, list(spec.action_fields), dim=-1):
        soft = torch.softmax(part, dim=-1)
        hard = nn.functional.one_hot(soft.argmax(-1), part.shape[-1]).to(soft.dtype)
        out.append(hard - soft.detach() + soft)
    return torch.cat(out, dim=-1)
