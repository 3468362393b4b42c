"""The two losses' gradients written out by hand: forward, backward and |δ| in one pass, with no autograd.

At hidden 64 and batch 64 the update is bound by per-op cost, not arithmetic (bench/bench_update.py), and
autograd adds a node per forward op, an engine walk and gradient accumulation to every one of them. The
networks here are small stacks of ReLU layers, so their backward is a few batched matmuls:

    forward   h_l = relu(h_{l-1} W_l + b_l)             (no ReLU after the last layer)
    backward  dW_l = h_{l-1}ᵀ dh_l,  db_l = Σ_B dh_l,  dh_{l-1} = (dh_l W_lᵀ) ⊙ [h_{l-1} > 0]

Critic loss L = Σ_{c,i} mean_B w·(y − Q)², so dL/dQ = −2 w (y − Q) / B, and for the dueling head
Q = V + Σ_f [A_f(a_f) − agg_k A_f(k)]: dV = dQ, dA = dQ·(one-hot(a) − ∂agg), ∂max the one-hot of the index
`max` picks (the index autograd's max backward uses), ∂mean 1/n_f. The critic's input is data, so its first
layer needs no dX.

Actor loss: −mean_B w·Q_1(s, a_−i, ã_i) per agent, ã_i the straight-through Gumbel action (forward: the hard
one-hot, as `hard − soft + soft`; backward: the softmax's). The critic is frozen, so only dQ/dã_i is needed:
with the dueling head on (s, a_−i) that is the advantage vector itself (the trunk never sees ã_i); with a plain
critic it is dh_1 W_1[agent i's action rows]ᵀ, the first layer's dX for those A columns only.

The joint-input dueling form (Fig. 6b) puts every own alternative k through the trunk: its dQ flows to the
taken row (dV, dA) and to the alternative `max` picks (−dQ), and in the actor loss ã_i reaches the taken row
and, for factored actions, the alternatives that change another field (alternative k reads ã_i ⊙ keep_k).
`tests/test_gradients.py` checks every configuration against autograd. The learner uses them for every form
but the joint-input one (`supported`: there they measured no faster); `set_enabled(False)` (or ECL_AUTOGRAD=1)
makes it use autograd everywhere.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import torch

from common.config import AlgoConfig
from common.losses import agent_major, policy_joint_actions, td_targets
from common.networks import StackedActor, StackedCritic, StackedLinear
from common.spec import EnvSpec

_enabled = os.environ.get("ECL_AUTOGRAD", "0") != "1"


def set_enabled(on: bool) -> None:
    """Use the hand-written gradients where supported (default), or autograd everywhere."""
    global _enabled
    _enabled = on


def supported(critic: StackedCritic) -> bool:
    """Whether the learner uses the hand-written gradients for this critic: every form but the joint-input
    dueling one, whose update is matmul-bound (K+1 rows per sample through the trunk), so that they measured
    0.91-1.03x autograd's at batch 64 and 256 (2026-12-17); its gradients here are tested all the same."""
    return _enabled and not (critic.dueling and critic.dueling_input == "joint")


def _layers(critic: StackedCritic) -> list[StackedLinear]:
    """The critic as one stack of linear layers, ReLU after all but the last (trunk, ReLU, heads if dueling)."""
    return list(critic.trunk.layers) + [critic.heads] if critic.dueling else list(critic.q_net.layers)


def _forward(layers: list[StackedLinear], x: torch.Tensor, upto: int | None) -> list[torch.Tensor]:
    """Activations [x, h_1, ..., out] of the stack (the first `upto` groups only, if given)."""
    acts = [x]
    for j, layer in enumerate(layers):
        h = layer(acts[-1], upto)
        acts.append(torch.relu(h) if j < len(layers) - 1 else h)
    return acts


def _backward(layers: list[StackedLinear], acts: list[torch.Tensor], dout: torch.Tensor, weights: bool,
              input_grad: bool, upto: int | None = None) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Weight and bias gradients (in parameter order) and, if asked, dX of the stack; `weights=False` skips dW."""
    grads: list[torch.Tensor] = []
    d = dout
    for j in range(len(layers) - 1, -1, -1):
        w = layers[j].weight if upto is None else layers[j].weight[:upto]
        if weights:
            grads[:0] = [torch.bmm(acts[j].transpose(1, 2), d), _bias_grad(d)]
        if j == 0 and not input_grad:
            return grads, None
        d = torch.bmm(d, w.transpose(1, 2))
        if j > 0:
            d = torch.ops.aten.threshold_backward(d, acts[j], 0)
    return grads, d


def _bias_grad(d: torch.Tensor) -> torch.Tensor:
    """Σ_B d [G, B, out] -> [G, 1, out], each group summed in the same order whatever G is (a population's
    member gets bitwise its numbers alone). A sum over B of a single output column is vectorised across
    groups once there are enough of them, which changes its rounding; a ones-row matmul does not."""
    if d.shape[-1] > 1:
        return d.sum(1, keepdim=True)
    return torch.bmm(d.new_ones(1, 1, d.shape[1]).expand(d.shape[0], 1, d.shape[1]), d)


def _agg_grad(critic: StackedCritic, adv: torch.Tensor) -> torch.Tensor:
    """∂(Σ_f agg_k A_f(k)) / ∂A [..., A]: the one-hot of each field's argmax, or 1/n_f for the mean form."""
    fields = critic.spec.action_fields
    if critic.dueling_form == "mean":
        return torch.cat([torch.full((size,), 1.0 / size, device=adv.device) for size in fields]).expand_as(adv)
    parts = [adv] if len(fields) == 1 else torch.split(adv, list(fields), dim=-1)
    return torch.cat([torch.zeros_like(p).scatter_(-1, p.max(-1).indices.unsqueeze(-1), 1.0) for p in parts], -1)


def _critic_input(critic: StackedCritic, state: torch.Tensor,
                  joint_act: torch.Tensor) -> tuple[torch.Tensor, int, torch.Tensor | None]:
    """The stack's input [S*n, B, D] for state [S, B, D], joint_act [S, n, B, nA], exactly as the critic builds
    it; the rows per sample (1, or K+1 for the joint-input form); and for that form the own actions of the
    K+1 rows [S*n, (K+1)·B, A], the input being (s, a) with the own slot zeroed (StackedCritic.joint_first_layer)."""
    s, n, batch = state.shape[0], critic.spec.n_agents, state.shape[1]
    states = state.unsqueeze(1).expand(-1, n, -1, -1)
    act = joint_act * critic.others_mask.unsqueeze(1) if critic.dueling else joint_act
    x = torch.cat([states, act], -1).view(s * n, batch, -1)
    if critic.dueling and critic.dueling_input == "joint":
        own = critic.own_alternatives(critic.own_action(joint_act)).reshape(s * n, -1, critic.spec.action_dim)
        return x, own.shape[1] // batch, own
    return x, 1, None


def _critic_forward(critic: StackedCritic, x: torch.Tensor, own: torch.Tensor | None,
                    upto: int | None) -> list[torch.Tensor]:
    """Activations [x, h_1, ..., out] of the critic's stack; for the joint form h_1 has K+1 rows per sample."""
    layers = _layers(critic)
    if own is None:
        return _forward(layers, x, upto)
    h1 = critic.joint_first_layer(x, own, upto)
    return [x] + _forward(layers[1:], torch.relu(h1.view(h1.shape[0], -1, h1.shape[-1])), upto)


def _critic_weight_grads(critic: StackedCritic, acts: list[torch.Tensor], own: torch.Tensor | None,
                         dout: torch.Tensor) -> list[torch.Tensor]:
    """The critic's parameter gradients (in parameter order) from d(loss)/d(output)."""
    layers = _layers(critic)
    if own is None:
        return _backward(layers, acts, dout, weights=True, input_grad=False)[0]
    rest, d1 = _backward(layers[1:], acts[1:], dout, weights=True, input_grad=True)
    dh1 = torch.ops.aten.threshold_backward(d1, acts[1], 0)  # [G, (K+1)·B, H]
    g, batch = acts[0].shape[0], acts[0].shape[1]
    dw1 = torch.bmm(acts[0].transpose(1, 2), dh1.view(g, -1, batch, dh1.shape[-1]).sum(1))
    n, a = critic.spec.n_agents, critic.spec.action_dim
    agents, rows = critic.own_row_index(dw1.device)
    per = dw1.view(g // n, n, dw1.shape[1], dw1.shape[2])
    per[:, agents, rows] += torch.bmm(own.transpose(1, 2), dh1).view(g // n, n, a, dh1.shape[-1])
    return [dw1, _bias_grad(dh1)] + rest


def _q_and_dout(critic: StackedCritic, out: torch.Tensor, own: torch.Tensor | None, k1: int,
                dq_of: Callable[[torch.Tensor], torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Q [G, B] from the stack's output, and d(loss)/d(output) given `dq_of(Q) -> dQ [G, B]`.

    plain: Q = out. others: out [G, B, 1+A] = (V | A per own alternative), Q = V + A(a_i) − agg A.
    joint: out [G, (K+1)·B, 2] = (V | A) at the taken action then at each alternative, Q = V + A − agg_k A(k)."""
    if not critic.dueling:
        q = out.squeeze(-1)
        return q, dq_of(q).unsqueeze(-1)
    if critic.dueling_input == "others":
        value, adv, baseline = critic._assemble_others(out, own)
        q = value + adv - baseline
        dq = dq_of(q).unsqueeze(-1)
        return q, torch.cat([dq, dq * (own - _agg_grad(critic, out[..., 1:]))], -1)
    g, batch = out.shape[0], out.shape[1] // k1
    out4 = out.view(g, k1, batch, 2)
    value, adv, baseline = critic._assemble_joint(out4)
    q = value + adv - baseline
    dq = dq_of(q)
    alt = out4[:, 1:, :, 1]  # [G, K, B]
    if critic.dueling_form == "max":
        dagg = torch.zeros_like(alt).scatter_(1, alt.max(1).indices.unsqueeze(1), 1.0)
    else:
        dagg = torch.full_like(alt, 1.0 / alt.shape[1])
    taken = torch.stack([dq, dq], -1).unsqueeze(1)  # [G, 1, B, 2]
    alts = torch.stack([torch.zeros_like(alt), -dq.unsqueeze(1) * dagg], -1)  # [G, K, B, 2]
    return q, torch.cat([taken, alts], 1).view(g, k1 * batch, 2)


@torch.no_grad()
def critic_loss_grads(critic: StackedCritic, target_actor: StackedActor, target_critic: StackedCritic,
                      spec: EnvSpec, cfg: AlgoConfig, obs: torch.Tensor, joint: torch.Tensor, rew: torch.Tensor,
                      next_obs: torch.Tensor, terminated: torch.Tensor, weights: torch.Tensor,
                      noise: torch.Tensor | None) -> tuple[list[torch.Tensor], tuple[torch.Tensor, ...]]:
    """The critic loss and its gradient, TD targets included (one compiled graph): (grads in parameter order,
    (per-seed loss [S], |δ| priorities [S, B], Q_1 mean [S], y mean [S])). Arguments as `losses.critic_loss`."""
    y = td_targets(target_actor, target_critic, spec, cfg, next_obs, rew, terminated, noise)
    s, batch, n = obs.shape[:3]
    c = critic.n_critics
    joint_act = joint.unsqueeze(1).expand(-1, n, -1, -1)
    x, k1, own_rows = _critic_input(critic, obs.flatten(-2), joint_act)
    own_rows = None if own_rows is None else critic._tile(own_rows, c)
    acts = _critic_forward(critic, critic._tile(x, c), own_rows, None)
    own = None
    if critic.dueling and critic.dueling_input == "others":
        own = critic._tile(critic.own_action(joint_act).reshape(s * n, batch, -1), c)
    w = weights.unsqueeze(1)
    cache: dict[str, torch.Tensor] = {}

    def dq_of(q: torch.Tensor) -> torch.Tensor:  # dL/dQ = −2 w (y − Q) / B, keeping δ for the loss
        td = cache["td"] = y.unsqueeze(0) - q.view(c, s, n, batch)
        return (td * w).mul_(-2.0 / batch).reshape(c * s * n, batch)

    q, dout = _q_and_dout(critic, acts[-1], own, k1, dq_of)
    td = cache["td"]
    per_seed = (w * td.pow(2)).mean(-1).sum(dim=(0, 2))
    q = q.view(c, s, n, batch)
    grads = _critic_weight_grads(critic, acts, own_rows, dout)
    return grads, (per_seed, td.abs().mean(dim=(0, 2)), q[0].mean(dim=(1, 2)), y.mean(dim=(1, 2)))


def _softmax_st(logits: torch.Tensor, spec: EnvSpec, tau: float,
                u: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """`gumbel_from_uniform`'s forward (hard − soft + soft per field) and each field's softmax for the backward."""
    noisy = (logits - torch.log(-torch.log(u.clamp(1e-10, 1.0 - 1e-7)))) / tau
    fresh, softs = [], []
    fields = list(spec.action_fields)
    for part in ([noisy] if len(fields) == 1 else torch.split(noisy, fields, dim=-1)):
        soft = torch.softmax(part, dim=-1)
        hard = torch.zeros_like(soft).scatter_(-1, soft.argmax(-1, keepdim=True), 1.0)
        fresh.append(hard - soft + soft)
        softs.append(soft)
    return (fresh[0] if len(fresh) == 1 else torch.cat(fresh, -1)), softs


def _softmax_st_backward(dfresh: torch.Tensor, softs: list[torch.Tensor], spec: EnvSpec,
                         tau: float) -> torch.Tensor:
    """d logits of the straight-through Gumbel action: each field's softmax backward, divided by tau."""
    fields = list(spec.action_fields)
    parts = [dfresh] if len(fields) == 1 else torch.split(dfresh, fields, dim=-1)
    out = [soft * (d - (soft * d).sum(-1, keepdim=True)) for soft, d in zip(softs, parts, strict=True)]
    return (out[0] if len(out) == 1 else torch.cat(out, -1)) / tau


@torch.no_grad()
def actor_loss_grads(actor: StackedActor, critic: StackedCritic, spec: EnvSpec, cfg: AlgoConfig,
                     obs: torch.Tensor, base: torch.Tensor, weights: torch.Tensor,
                     u: torch.Tensor) -> tuple[list[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """The actor loss and its gradient: (actor grads in parameter order, (policy loss [S], logit penalty [S])).
    obs [S, B, n, O], base one-hots [S, B, n, A], weights [S, B], u uniform [S*n, B, A]; the critic is not changed."""
    s, batch, n = obs.shape[:3]
    a = spec.action_dim
    layers = list(actor.mlp.layers)
    acts = _forward(layers, agent_major(obs), None)
    logits = acts[-1]  # [S*n, B, A]
    fresh, softs = _softmax_st(logits, spec, cfg.gumbel_tau, u)
    joint_act = policy_joint_actions(critic, base, fresh.view(s, n, batch, a))  # [S, n, B, nA]
    upto = s * n if critic.n_critics > 1 else None
    critic_layers = _layers(critic)
    x, k1, own_rows = _critic_input(critic, obs.flatten(-2), joint_act)
    cacts = _critic_forward(critic, x, own_rows, upto)
    others = critic.dueling and critic.dueling_input == "others"
    own = critic.own_action(joint_act).reshape(s * n, batch, -1) if others else None
    w = weights if cfg.actor_uses_is_weights else torch.ones_like(weights)
    dq = (w.unsqueeze(1) * (-1.0 / batch)).expand(s, n, batch).reshape(s * n, batch)
    if others:  # Q's only dependence on ã_i is A(ã_i) = Σ_k A_k ã_i,k: dQ/dã_i is the advantage vector
        value, adv, baseline = critic._assemble_others(cacts[-1], own)
        q = (value + adv - baseline).view(s, n, batch)
        dfresh = dq.unsqueeze(-1) * cacts[-1][..., 1:]
    else:
        q, dout = _q_and_dout(critic, cacts[-1], own, k1, lambda _: dq)
        q = q.view(s, n, batch)
    pg = -(w.unsqueeze(1) * q).mean(-1).sum(-1)
    reg = cfg.logit_reg * logits.view(s, n, batch, -1).pow(2).mean(dim=(2, 3)).sum(-1)
    if not others:  # ã_i is in the trunk's input: dX of the first layer, for agent i's own action columns only
        _, d1 = _backward(critic_layers[1:], cacts[1:], dout, weights=False, input_grad=True, upto=upto)
        dh1 = torch.ops.aten.threshold_backward(d1, cacts[1], 0)
        dx = torch.bmm(dh1, critic.own_rows(critic_layers[0].weight, upto).transpose(1, 2))  # [S*n, rows, A]
        if k1 == 1:
            dfresh = dx
        else:  # the taken row reads ã_i; alternative k reads ã_i ⊙ keep_k + put_k
            dx = dx.view(s * n, k1, batch, a)
            dfresh = dx[:, 0] + (dx[:, 1:] * critic.alt_keep[:, None, :]).sum(1)
    dlogits = _softmax_st_backward(dfresh, softs, spec, cfg.gumbel_tau)
    dlogits = dlogits + logits * (2.0 * cfg.logit_reg / (batch * a))
    grads, _ = _backward(layers, acts, dlogits, weights=True, input_grad=False)
    return grads, (pg, reg)

