"""Property tests: whatever arrives, a decoder returns a valid message or raises WireError, never anything
else, and a header declaring a huge size fails before anything that size is allocated."""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.wire import (
    DTYPES,
    WireError,
    WireLimits,
    decode_eval_request,
    decode_experience,
    decode_sample_request,
    encode_experience,
)
from tests.test_wire_fixtures import TAG, experience, payloads

PAYLOADS = payloads()
NAMES = [name for name, _, _ in PAYLOADS]
BY_NAME = {name: (data, decode) for name, data, decode in PAYLOADS}
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
EXP_ARRAYS = {
    "obs": ("float32", (3, 4, 16)),
    "act": ("int64", (3, 4, 1)),
    "rew": ("float32", (3, 4)),
    "next_obs": ("float32", (3, 4, 16)),
    "terminated": ("bool", (3, 4)),
    "truncated": ("bool", (3, 4)),
}

scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=16)
    | st.binary(max_size=64)
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=16,
)


def decodes_or_wire_error(decode: Callable[[bytes], object], data: bytes) -> object | None:
    """The decoded message, or None after a WireError; any other exception fails the test."""
    try:
        return decode(data)
    except WireError:
        return None


def exp_dec(data: bytes) -> object:
    return decode_experience(data, TAG)


def exp_msg() -> dict[str, Any]:
    return msgpack.unpackb(encode_experience(experience()), raw=False)


def pack(msg: object) -> bytes:
    return msgpack.packb(msg, use_bin_type=True)


@FUZZ
@given(data=st.binary(max_size=2048), name=st.sampled_from(NAMES))
def test_random_bytes_are_refused(data: bytes, name: str) -> None:
    with pytest.raises(WireError):
        BY_NAME[name][1](data)


@FUZZ
@given(name=st.sampled_from(NAMES), fields=st.dictionaries(st.text(max_size=12), values, max_size=8))
def test_random_envelopes_are_refused(name: str, fields: dict[str, Any]) -> None:
    data, decode = BY_NAME[name]
    kind = msgpack.unpackb(data)["type"]
    with pytest.raises(WireError):
        decode(pack({**fields, "v": 1, "type": kind}))


@FUZZ
@given(
    name=st.sampled_from(NAMES),
    edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=8),
    cut=st.integers(0, 10**6),
    mode=st.sampled_from(["flip", "cut", "insert"]),
)
def test_mutated_messages_decode_or_wire_error(name: str, edits: list[tuple[int, int]], cut: int, mode: str) -> None:
    data, decode = BY_NAME[name]
    buf = bytearray(data)
    if mode == "cut":
        buf = buf[: cut % len(buf)]
    for pos, byte in edits:
        if mode == "insert":
            buf.insert(pos % (len(buf) + 1), byte)
        elif buf:
            buf[pos % len(buf)] = byte
    decodes_or_wire_error(decode, bytes(buf))


@FUZZ
@given(
    field=st.sampled_from(sorted(EXP_ARRAYS) + ["worker_id", "seq", "policy_version", "v", "type"]),
    part=st.sampled_from([None, "dtype", "shape", "data"]),
    value=values,
)
def test_any_field_replaced_by_anything(field: str, part: str | None, value: object) -> None:
    msg = exp_msg()
    if part is None or field not in EXP_ARRAYS:
        msg[field] = value
    else:
        msg[field][part] = value
    got = decodes_or_wire_error(exp_dec, pack(msg))
    if got is not None:  # only a value that happens to be valid may pass, and then the shapes still hold
        assert got.data.obs.shape == (3, 4, 16)


@FUZZ
@given(field=st.sampled_from(sorted(EXP_ARRAYS)), dtype=st.sampled_from(sorted(DTYPES)) | st.text(max_size=10))
def test_wrong_dtype_is_refused(field: str, dtype: str) -> None:
    want, shape = EXP_ARRAYS[field]
    if dtype == want:
        return
    msg = exp_msg()
    n = int(np.prod(shape))
    itemsize = DTYPES[dtype].itemsize if dtype in DTYPES else 1
    msg[field] = {"dtype": dtype, "shape": list(shape), "data": bytes(n * itemsize)}  # length consistent
    with pytest.raises(WireError, match=f"exp.{field}.dtype"):
        exp_dec(pack(msg))


@FUZZ
@given(field=st.sampled_from(sorted(EXP_ARRAYS)), shape=st.lists(st.integers(0, 20), max_size=4))
def test_wrong_shape_is_refused(field: str, shape: list[int]) -> None:
    dtype, want = EXP_ARRAYS[field]
    if tuple(shape) == want:
        return
    msg = exp_msg()
    n = int(np.prod(shape)) if shape else 1
    msg[field] = {"dtype": dtype, "shape": shape, "data": bytes(n * DTYPES[dtype].itemsize)}
    with pytest.raises(WireError, match=f"exp.{field}"):
        exp_dec(pack(msg))


@FUZZ
@given(
    field=st.sampled_from(["obs", "rew", "next_obs"]),
    index=st.integers(0, 10**6),
    bits=st.sampled_from([0x7FC00000, 0x7F800000, 0xFF800000, 0x7F800001, 0xFFFFFFFF]),
)
def test_non_finite_values_are_refused(field: str, index: int, bits: int) -> None:
    msg = exp_msg()
    arr = np.frombuffer(msg[field]["data"], np.float32).copy()
    arr.view(np.uint32)[index % arr.size] = bits  # NaN payloads, +-inf
    msg[field]["data"] = arr.tobytes()
    with pytest.raises(WireError, match=f"exp.{field}: non-finite values"):
        exp_dec(pack(msg))


@FUZZ
@given(batch=st.integers(5, 40), max_batch=st.integers(1, 4))
def test_oversized_batches_are_refused(batch: int, max_batch: int) -> None:
    data = encode_experience(experience(batch=batch))
    with pytest.raises(WireError, match="batch size"):
        decode_experience(data, TAG, WireLimits(max_batch=max_batch))
    with pytest.raises(WireError, match="bytes > limit"):
        decode_experience(data, TAG, WireLimits(max_message_bytes=len(data) - 1))


@FUZZ
@given(name=st.sampled_from(NAMES), version=values.filter(lambda v: not (type(v) is int and v == 1)))
def test_wrong_schema_version_is_refused(name: str, version: object) -> None:
    data, decode = BY_NAME[name]
    msg = msgpack.unpackb(data, raw=False)
    msg["v"] = version
    with pytest.raises(WireError, match=r"\.v: schema version"):
        decode(pack(msg))


HUGE_HEADERS = {
    "bin32": b"\xc6",
    "str32": b"\xdb",
    "array32": b"\xdd",
    "map32": b"\xdf",
    "ext32": b"\xc9",
}
SENTINEL = b"\x00HUGE-HEADER-GOES-HERE\x00"


@settings(max_examples=120, deadline=None)
@given(
    kind=st.sampled_from(sorted(HUGE_HEADERS)),
    size=st.sampled_from([2**31 - 1, 2**31, 2**32 - 1]),
    where=st.sampled_from(["top", "obs", "obs.data", "obs.shape", "worker_id"]),
    tail=st.binary(max_size=64),
)
def test_huge_declared_sizes_fail_before_allocating(kind: str, size: int, where: str, tail: bytes) -> None:
    header = HUGE_HEADERS[kind] + size.to_bytes(4, "big") + (b"\x01" if kind == "ext32" else b"")
    if where == "top":
        data = header + tail
    else:
        msg = exp_msg()
        if "." in where:
            field, part = where.split(".")
            msg[field][part] = SENTINEL
        else:
            msg[where] = SENTINEL
        packed = pack(msg)
        marker = b"\xc4" + bytes([len(SENTINEL)]) + SENTINEL
        assert marker in packed
        data = packed.replace(marker, header + tail)
    tracemalloc.start()
    try:
        with pytest.raises(WireError):
            exp_dec(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20, f"decoding a {size}-element {kind} header allocated {peak} bytes"


def test_deep_nesting_is_refused() -> None:
    for depth in (100, 2000, 100_000):
        with pytest.raises(WireError):
            exp_dec(b"\x91" * depth + b"\x00")


@FUZZ
@given(params=st.dictionaries(st.text(max_size=12), st.text(max_size=24), max_size=5) | st.text(max_size=80))
def test_query_parameters_parse_or_wire_error(params: dict[str, str] | str) -> None:
    req = decodes_or_wire_error(decode_sample_request, params)  # type: ignore[arg-type]
    if req is not None:
        assert 1 <= req.batch_size <= 65536 and 1 <= req.count <= 64 and 0.0 <= req.beta <= 1.0
    ev = decodes_or_wire_error(decode_eval_request, params)  # type: ignore[arg-type]
    if ev is not None:
        assert 1 <= ev.episodes <= 10_000 and ev.seed >= 0 and isinstance(ev.trace, bool)
