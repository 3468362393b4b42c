"""Shared builders for the wire and Zenoh tests: two EnvSpecs and valid messages of every type.

Kept in a test module (no conftest) so the helpers live next to the tests that use them; the checks at the
bottom make sure every builder produces a message its decoder accepts, which the other tests rely on.
"""

from __future__ import annotations

import numpy as np

from common.spec import EnvSpec
from common.wire import (
    EvalReply,
    ExperienceAck,
    ExperienceBatch,
    PriorityUpdate,
    SampledBatch,
    SampleReply,
    Status,
    Transitions,
    Weights,
    decode_ack,
    decode_eval_reply,
    decode_experience,
    decode_priorities,
    decode_sample_reply,
    decode_status,
    decode_weights,
    encode_ack,
    encode_eval_reply,
    encode_experience,
    encode_priorities,
    encode_sample_reply,
    encode_status,
    encode_weights,
)

# simple_tag-like: three adversaries (16-dim obs) and one prey (14-dim, padded to 16), one 5-way field.
TAG = EnvSpec(
    name="simple_tag",
    agents=("adversary_0", "adversary_1", "adversary_2", "agent_0"),
    obs_dims=(16, 16, 16, 14),
    action_fields=(5,),
    teams={"adversary": ("adversary_0", "adversary_1", "adversary_2"), "good": ("agent_0",)},
    state_dim=62,
    max_cycles=25,
)
# MACCSP-like: two agents, factored action with six fields.
UAV = EnvSpec(
    name="maccsp",
    agents=("uav_0", "uav_1"),
    obs_dims=(9, 9),
    action_fields=(5, 3, 3, 4, 3, 7),
    teams={"uav": ("uav_0", "uav_1")},
    state_dim=18,
    max_cycles=50,
)
ACTOR_SHAPES = {"net.0.weight": (4, 64, 16), "net.0.bias": (4, 64), "net.2.weight": (4, 5, 64)}


def transitions(spec: EnvSpec, batch: int, seed: int = 0) -> Transitions:
    """Valid random transitions for `spec` (observation padding zeroed)."""
    rng = np.random.default_rng(seed)
    shape = (batch, spec.n_agents, spec.max_obs_dim)
    obs = rng.standard_normal(shape).astype(np.float32)
    next_obs = rng.standard_normal(shape).astype(np.float32)
    for i, dim in enumerate(spec.obs_dims):
        obs[:, i, dim:] = 0
        next_obs[:, i, dim:] = 0
    act = np.stack([rng.integers(0, n, (batch, spec.n_agents)) for n in spec.action_fields], axis=-1)
    return Transitions(
        obs=obs,
        act=act.astype(np.int64),
        rew=rng.standard_normal((batch, spec.n_agents)).astype(np.float32),
        next_obs=next_obs,
        terminated=rng.random((batch, spec.n_agents)) < 0.1,
        truncated=rng.random((batch, spec.n_agents)) < 0.1,
    )


def experience(spec: EnvSpec = TAG, batch: int = 3, seed: int = 0) -> ExperienceBatch:
    return ExperienceBatch(worker_id="w-0", seq=7, policy_version=2, data=transitions(spec, batch, seed))


def sampled(spec: EnvSpec, batch: int, seed: int = 0) -> SampledBatch:
    rng = np.random.default_rng(seed + 1000)
    return SampledBatch(
        data=transitions(spec, batch, seed),
        slots=rng.integers(0, 1000, batch).astype(np.int64),
        generations=rng.integers(0, 5, batch).astype(np.int64),
        probabilities=rng.uniform(1e-6, 1.0, batch),
        weights=rng.uniform(0.01, 1.0, batch).astype(np.float32),
    )


def sample_reply(spec: EnvSpec = TAG, batch: int = 4, count: int = 2) -> SampleReply:
    return SampleReply(table_size=1000, batches=tuple(sampled(spec, batch, seed=i) for i in range(count)))


def priorities(batch: int = 5, dtype: type = np.float32) -> PriorityUpdate:
    rng = np.random.default_rng(3)
    return PriorityUpdate(
        slots=np.arange(batch, dtype=np.int64),
        generations=np.ones(batch, dtype=np.int64),
        priorities=rng.uniform(0, 3, batch).astype(dtype),
    )


def weights(version: int = 5) -> Weights:
    rng = np.random.default_rng(4)
    return Weights(
        version=version,
        tensors={k: rng.standard_normal(s).astype(np.float32) for k, s in ACTOR_SHAPES.items()},
    )


def status() -> Status:
    return Status(fields={"inserted": 120, "rate": 3.5, "state": "running", "ready": True, "last_error": None})


def eval_reply() -> EvalReply:
    return EvalReply(result={"episodes": 2, "return": {"adversary": [1.5, 2.0], "good": [-3.0, -1.25]}, "note": "ok"})


def ack() -> ExperienceAck:
    return ExperienceAck(worker_id="w-0", upto=10, seqs=(12, 15))


# (name, valid payload, decoder taking bytes) for every binary message type.
def payloads() -> list[tuple[str, bytes, object]]:
    return [
        ("exp", encode_experience(experience()), lambda d: decode_experience(d, TAG)),
        ("exp_uav", encode_experience(experience(UAV)), lambda d: decode_experience(d, UAV)),
        ("ack", encode_ack(ack()), decode_ack),
        ("sample_reply", encode_sample_reply(sample_reply()), lambda d: decode_sample_reply(d, TAG)),
        ("priorities", encode_priorities(priorities()), decode_priorities),
        ("weights", encode_weights(weights()), lambda d: decode_weights(d, ACTOR_SHAPES)),
        ("status", encode_status(status()), decode_status),
        ("eval_reply", encode_eval_reply(eval_reply()), decode_eval_reply),
    ]


def test_every_builder_decodes() -> None:
    for name, data, decode in payloads():
        assert decode(data) is not None, name
