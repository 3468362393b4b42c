"""Targeted refusals: each rule of each decoder raises WireError naming the field and the reason."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest

from common.wire import (
    EvalReply,
    SampleRequest,
    Status,
    WireError,
    WireLimits,
    decode_ack,
    decode_error,
    decode_eval_request,
    decode_experience,
    decode_priorities,
    decode_sample_reply,
    decode_sample_request,
    decode_status,
    decode_weights,
    encode_array,
    encode_error,
    encode_eval_reply,
    encode_experience,
    encode_priorities,
    encode_sample_reply,
    encode_status,
    encode_weights,
)
from tests.test_wire_fixtures import (
    ACTOR_SHAPES,
    TAG,
    UAV,
    experience,
    priorities,
    sample_reply,
    status,
    weights,
)


def mutated(data: bytes, change: Callable[[dict[str, Any]], None]) -> bytes:
    msg = msgpack.unpackb(data, raw=False)
    change(msg)
    return msgpack.packb(msg, use_bin_type=True)


def exp_with(change: Callable[[dict[str, Any]], None], spec=TAG) -> bytes:
    return mutated(encode_experience(experience(spec)), change)


def refuses(match: str, decode: Callable[[bytes], object], data: bytes) -> None:
    with pytest.raises(WireError, match=re.escape(match)):
        decode(data)


def dec_exp(data: bytes) -> object:
    return decode_experience(data, TAG)


# --- envelope ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("version", [0, 2, "1", True, 1.0, None])
def test_wrong_schema_version(version) -> None:
    refuses("exp.v: schema version", dec_exp, exp_with(lambda m: m.update(v=version)))


def test_missing_version_type_and_fields() -> None:
    refuses("exp.v: schema version None", dec_exp, exp_with(lambda m: m.pop("v")))
    refuses("exp.type: 'priorities' != 'exp'", dec_exp, exp_with(lambda m: m.update(type="priorities")))
    refuses("exp.rew: missing", dec_exp, exp_with(lambda m: m.pop("rew")))
    refuses("exp.extra: unknown field", dec_exp, exp_with(lambda m: m.update(extra=1)))


def test_not_a_map_and_not_bytes() -> None:
    refuses("exp: message must be a map, got list", dec_exp, msgpack.packb([1, 2]))
    refuses("exp: payload must be bytes, got str", dec_exp, "hello")  # type: ignore[arg-type]
    refuses("exp: not a valid bounded msgpack message", dec_exp, b"")


def test_message_size_checked_before_unpacking() -> None:
    data = encode_experience(experience(batch=50))
    limits = WireLimits(max_message_bytes=1000)
    refuses(f"exp: message is {len(data)} bytes > limit 1000", lambda d: decode_experience(d, TAG, limits), data)


def test_error_reply_surfaces_its_reason() -> None:
    refuses("exp: peer sent an error: no data yet", dec_exp, encode_error("no data yet"))
    refuses("error.type: 'exp' != 'error'", decode_error, encode_experience(experience()))


# --- experience arrays ----------------------------------------------------------------------------


def test_obs_shape_names_field_and_shapes() -> None:
    def narrow(m):
        m["obs"] = encode_array(np.zeros((3, 4, 15), np.float32), "float32")

    refuses("exp.obs: shape (3, 4, 15) != (B, 4, 16)", dec_exp, exp_with(narrow))

    def short_batch(m):
        m["next_obs"] = encode_array(np.zeros((2, 4, 16), np.float32), "float32")

    refuses("exp.next_obs: shape (2, 4, 16) != (3, 4, 16)", dec_exp, exp_with(short_batch))


@pytest.mark.parametrize(
    ("field", "dtype", "match"),
    [
        ("obs", "float64", "exp.obs.dtype: float64 != float32"),
        ("act", "int32", "exp.act.dtype: int32 != int64"),
        ("terminated", "uint8", "exp.terminated.dtype: uint8 != bool"),
        ("rew", "complex64", "exp.rew.dtype: 'complex64' not in"),
        ("rew", "<f4", "exp.rew.dtype: '<f4' not in"),
        ("rew", 5, "exp.rew.dtype: 5 not in"),
    ],
)
def test_wrong_dtype(field: str, dtype: object, match: str) -> None:
    refuses(match, dec_exp, exp_with(lambda m: m[field].update(dtype=dtype)))


def test_shape_and_byte_length_must_agree() -> None:
    refuses(
        "exp.rew: shape (3, 4) of float32 needs 48 bytes, got 47",
        dec_exp,
        exp_with(lambda m: m["rew"].update(data=m["rew"]["data"][:-1])),
    )
    refuses(
        "exp.rew.shape: [3, -4] must hold non-negative ints",
        dec_exp,
        exp_with(lambda m: m["rew"].update(shape=[3, -4])),
    )
    refuses(
        "exp.rew.shape: must be a list of at most 8 ints", dec_exp, exp_with(lambda m: m["rew"].update(shape=[1] * 9))
    )
    refuses("exp.rew.data: must be bytes, got str", dec_exp, exp_with(lambda m: m["rew"].update(data="abc")))
    refuses("exp.rew: array must be a map, got list", dec_exp, exp_with(lambda m: m.update(rew=[1.0, 2.0])))


def test_huge_declared_shape_fails_without_allocating() -> None:
    refuses(
        "exp.obs: shape (2147483648, 4, 16) of float32 needs 549755813888 bytes, got 768",
        dec_exp,
        exp_with(lambda m: m["obs"].update(shape=[2**31, 4, 16])),
    )
    refuses(
        "exp.obs: batch size 0 not in [1, 65536]",
        dec_exp,
        exp_with(lambda m: m["obs"].update(shape=[0, 4, 16], data=b"")),
    )


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["obs", "rew", "next_obs"])
def test_non_finite_floats(field: str, bad: float) -> None:
    def poison(m):
        arr = np.frombuffer(m[field]["data"], np.float32).copy()
        arr[1] = bad
        m[field]["data"] = arr.tobytes()

    refuses(f"exp.{field}: non-finite values", dec_exp, exp_with(poison))


def test_bool_bytes_must_be_zero_or_one() -> None:
    refuses(
        "exp.truncated: bool bytes other than 0 and 1",
        dec_exp,
        exp_with(lambda m: m["truncated"].update(data=b"\x02" + m["truncated"]["data"][1:])),
    )


def test_padding_must_be_zero() -> None:
    def pad(m):
        arr = np.frombuffer(m["obs"]["data"], np.float32).reshape(3, 4, 16).copy()
        arr[0, 3, 15] = 1.0
        m["obs"]["data"] = arr.tobytes()

    refuses("exp.obs: agent 3 (agent_0) padding [14:16] not zero", dec_exp, exp_with(pad))


@pytest.mark.parametrize(("field", "value"), [(0, 5), (5, 7), (1, -1), (3, 4)])
def test_action_indices_in_range(field: int, value: int) -> None:
    def bad_act(m):
        arr = np.frombuffer(m["act"]["data"], np.int64).reshape(3, 2, 6).copy()
        arr[2, 1, field] = value
        m["act"]["data"] = arr.tobytes()

    refuses("exp.act: index outside [0, action_fields)", lambda d: decode_experience(d, UAV), exp_with(bad_act, UAV))


def test_batch_bound_and_scalars() -> None:
    limits = WireLimits(max_batch=2)
    refuses(
        "exp.obs: batch size 3 not in [1, 2]",
        lambda d: decode_experience(d, TAG, limits),
        encode_experience(experience()),
    )
    refuses("exp.seq: -1 < 0", dec_exp, exp_with(lambda m: m.update(seq=-1)))
    refuses("exp.seq: must be an int, got bool", dec_exp, exp_with(lambda m: m.update(seq=True)))
    refuses("exp.policy_version: must be an int, got float", dec_exp, exp_with(lambda m: m.update(policy_version=1.0)))
    refuses("exp.worker_id: 'a/b' has characters ['/']", dec_exp, exp_with(lambda m: m.update(worker_id="a/b")))
    refuses("exp.worker_id: must not be empty", dec_exp, exp_with(lambda m: m.update(worker_id="")))


def test_encoder_refuses_lossy_dtype() -> None:
    e = experience()
    bad = type(e.data)(**{**e.data.__dict__, "act": e.data.act.astype(np.float32)})
    with pytest.raises(WireError, match=re.escape("exp.act: cannot send float32 as int64")):
        encode_experience(type(e)(e.worker_id, e.seq, e.policy_version, bad))


# --- acks, sampling, priorities ------------------------------------------------------------------


def test_ack_rules() -> None:
    from common.wire import ExperienceAck, encode_ack

    good = encode_ack(ExperienceAck("w", -1, (0, 3)))
    assert decode_ack(good).seqs == (0, 3)
    refuses("exp_ack.seqs: must be strictly increasing", decode_ack, encode_ack(ExperienceAck("w", 1, (5, 5))))
    refuses("exp_ack.seqs[0]: 1 < 2", decode_ack, encode_ack(ExperienceAck("w", 1, (1,))))
    refuses("exp_ack.upto: -2 < -1", decode_ack, encode_ack(ExperienceAck("w", -2)))


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ("batch_size=0;beta=0.4", "sample.batch_size: 0 not in [1, 65536]"),
        ("batch_size=9999999;beta=0.4", "sample.batch_size: 9999999 not in [1, 65536]"),
        ("batch_size=abc;beta=0.4", "sample.batch_size: 'abc' is not an integer"),
        ("batch_size=1e3;beta=0.4", "sample.batch_size: '1e3' is not an integer"),
        ("beta=0.4", "sample.batch_size: missing"),
        ("batch_size=4", "sample.beta: missing"),
        ("batch_size=4;beta=nan", "sample.beta: 'nan' is not a decimal number"),
        ("batch_size=4;beta=inf", "sample.beta: 'inf' is not a decimal number"),
        ("batch_size=4;beta=1.01", "sample.beta: 1.01 not in [0.0, 1.0]"),
        ("batch_size=4;beta=0.4;count=0", "sample.count: 0 not in [1, 64]"),
        ("batch_size=4;beta=0.4;colour=red", "sample.colour: unknown parameter"),
        ("batch_size=4;batch_size=4;beta=0.4", "sample.batch_size: given more than once"),
    ],
)
def test_sample_request_rules(params: str, match: str) -> None:
    refuses(match, decode_sample_request, params)  # type: ignore[arg-type]


def test_sample_request_from_pairs_ignores_zenoh_reserved() -> None:
    req = decode_sample_request([("batch_size", "2"), ("beta", "0"), ("_time", "[now(-1s)..]")])
    assert req == SampleRequest(2, 0.0, 1)
    with pytest.raises(WireError, match="parameter names and values must be strings"):
        decode_sample_request({"batch_size": 2})  # type: ignore[dict-item]


def test_sample_reply_rules() -> None:
    data = encode_sample_reply(sample_reply(batch=4, count=2))

    def dec(d):
        return decode_sample_reply(d, TAG, request=SampleRequest(4, 0.4, 2))

    dec(data)
    refuses(
        "sample_reply.batches: 2 batches != requested 3",
        lambda d: decode_sample_reply(d, TAG, request=SampleRequest(4, 0.4, 3)),
        data,
    )
    refuses(
        "sample_reply.batches[0].obs: shape (4, 4, 16) != (5, 4, 16)",
        lambda d: decode_sample_reply(d, TAG, request=SampleRequest(5, 0.4, 2)),
        data,
    )

    def prob(value):
        def change(m):
            arr = np.frombuffer(m["batches"][1]["probabilities"]["data"], np.float64).copy()
            arr[0] = value
            m["batches"][1]["probabilities"]["data"] = arr.tobytes()

        return change

    refuses("sample_reply.batches[1].probabilities: values must lie in (0, 1]", dec, mutated(data, prob(0.0)))
    refuses("sample_reply.batches[1].probabilities: values must lie in (0, 1]", dec, mutated(data, prob(1.5)))
    refuses("sample_reply.batches[1].probabilities: non-finite", dec, mutated(data, prob(np.nan)))
    refuses("sample_reply.batches: empty", dec, mutated(data, lambda m: m.update(batches=[])))
    refuses("sample_reply.table_size: 0 < 1", dec, mutated(data, lambda m: m.update(table_size=0)))
    refuses("sample_reply.batches[0].slots: missing", dec, mutated(data, lambda m: m["batches"][0].pop("slots")))


def test_priority_rules() -> None:
    data = encode_priorities(priorities(5))

    def set_first(field, dtype, value):
        def change(m):
            arr = np.frombuffer(m[field]["data"], dtype).copy()
            arr[0] = value
            m[field]["data"] = arr.tobytes()

        return change

    refuses(
        "priorities.priorities: negative values",
        decode_priorities,
        mutated(data, set_first("priorities", np.float32, -0.5)),
    )
    refuses(
        "priorities.priorities: non-finite",
        decode_priorities,
        mutated(data, set_first("priorities", np.float32, np.inf)),
    )
    refuses("priorities.slots: negative values", decode_priorities, mutated(data, set_first("slots", np.int64, -1)))
    refuses(
        "priorities.generations: shape (4,) != (5,)",
        decode_priorities,
        mutated(data, lambda m: m.update(generations=encode_array(np.zeros(4, np.int64), "int64"))),
    )
    refuses(
        "priorities.priorities.dtype: int64 != float32 or float64",
        decode_priorities,
        mutated(data, lambda m: m.update(priorities=encode_array(np.zeros(5, np.int64), "int64"))),
    )


# --- weights, status, eval ------------------------------------------------------------------------


def test_weights_rules() -> None:
    data = encode_weights(weights())

    def dec(d):
        return decode_weights(d, ACTOR_SHAPES)

    refuses(
        "weights.tensors.net.0.bias: shape (4, 64) != (4, 65)",
        lambda d: decode_weights(d, {**ACTOR_SHAPES, "net.0.bias": (4, 65)}),
        data,
    )
    refuses("weights.tensors.extra: missing", lambda d: decode_weights(d, {**ACTOR_SHAPES, "extra": (1,)}), data)
    refuses(
        "weights.tensors.net.2.weight: unknown tensor",
        lambda d: decode_weights(d, {k: v for k, v in ACTOR_SHAPES.items() if k != "net.2.weight"}),
        data,
    )
    refuses("weights.version: -1 < 0", dec, mutated(data, lambda m: m.update(version=-1)))
    small = WireLimits(max_weights_bytes=4096)
    refuses("tensors exceed 4096 bytes in total", lambda d: decode_weights(d, ACTOR_SHAPES, small), data)

    def nan(m):
        arr = np.frombuffer(m["tensors"]["net.0.bias"]["data"], np.float32).copy()
        arr[3] = np.nan
        m["tensors"]["net.0.bias"]["data"] = arr.tobytes()

    refuses("weights.tensors.net.0.bias: non-finite values", dec, mutated(data, nan))


def test_status_rules() -> None:
    data = encode_status(status())
    refuses(
        "status.fields.rate: nan is not finite",
        decode_status,
        mutated(data, lambda m: m["fields"].update(rate=float("nan"))),
    )
    refuses(
        "status.fields.nested: list is not int, float, str, bool or None",
        decode_status,
        mutated(data, lambda m: m["fields"].update(nested=[1])),
    )
    refuses(
        "status.fields: 6 entries > 5",
        lambda d: decode_status(d, WireLimits(max_status_fields=5)),
        mutated(data, lambda m: m["fields"].update(more=1)),
    )
    with pytest.raises(WireError, match="status.fields.loss: nan is not finite"):
        encode_status(Status({"loss": float("nan")}))  # refused at the source too


def test_eval_rules() -> None:
    refuses("eval.episodes: missing", decode_eval_request, "seed=1")  # type: ignore[arg-type]
    refuses("eval.episodes: 0 not in [1, 10000]", decode_eval_request, "episodes=0")  # type: ignore[arg-type]
    refuses("eval.seed: -3 not in [0, 4294967295]", decode_eval_request, "episodes=1;seed=-3")  # type: ignore
    refuses("eval.trace: 'maybe' is not a boolean", decode_eval_request, "episodes=1;trace=maybe")  # type: ignore
    with pytest.raises(WireError, match=r"eval_reply.result.q\[1\]: inf is not finite"):
        encode_eval_reply(EvalReply({"q": [1.0, float("inf")]}))
    with pytest.raises(WireError, match="nested deeper than 3"):
        encode_eval_reply(EvalReply({"a": {"b": {"c": {"d": 1}}}}), WireLimits(max_json_depth=3))
    with pytest.raises(WireError, match="is not a JSON-like value"):
        encode_eval_reply(EvalReply({"arr": np.zeros(2)}))
    with pytest.raises(WireError, match="more than 10 values"):
        encode_eval_reply(EvalReply({"xs": list(range(20))}), WireLimits(max_json_nodes=10))
