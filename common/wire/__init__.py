"""The wire codec: every message the services exchange over Zenoh, encoded as bounded, versioned msgpack.

Format: a msgpack map `{"v": 1, "type": <kind>, ...}`; numpy arrays as `{"dtype", "shape", "data"}` with
little-endian bytes; never pickle. Each message type has `encode_<x>(...) -> bytes` and
`decode_<x>(data, ...)` returning a frozen dataclass after checking type, version, fields, dtypes, shapes
(against the run's EnvSpec where it applies), finiteness and size bounds; any failure is one `WireError`
whose text names the field and the reason. Requests that ride in query parameters (sample, eval) encode to
a parameter string and decode from the query's parameters. Queryables refuse a bad query with
`query.reply_err(encode_error(reason))`; callers read it with `decode_error`.
"""

from __future__ import annotations

from common.wire.codec import (
    DEFAULT_LIMITS,
    DTYPES,
    ENCODING,
    WIRE_VERSION,
    WireError,
    WireLimits,
    decode_array,
    decode_error,
    encode_array,
    encode_error,
)
from common.wire.control import (
    EvalReply,
    EvalRequest,
    Status,
    decode_eval_reply,
    decode_eval_request,
    decode_status,
    encode_eval_reply,
    encode_eval_request,
    encode_status,
)
from common.wire.experience import (
    ExperienceAck,
    ExperienceBatch,
    Transitions,
    decode_ack,
    decode_experience,
    encode_ack,
    encode_experience,
)
from common.wire.sampling import (
    PriorityUpdate,
    SampledBatch,
    SampleReply,
    SampleRequest,
    decode_priorities,
    decode_sample_reply,
    decode_sample_request,
    encode_priorities,
    encode_sample_reply,
    encode_sample_request,
)
from common.wire.weights import Weights, decode_weights, encode_weights, expected_shapes

__all__ = [
    "DEFAULT_LIMITS",
    "DTYPES",
    "ENCODING",
    "WIRE_VERSION",
    "EvalReply",
    "EvalRequest",
    "ExperienceAck",
    "ExperienceBatch",
    "PriorityUpdate",
    "SampleReply",
    "SampleRequest",
    "SampledBatch",
    "Status",
    "Transitions",
    "Weights",
    "WireError",
    "WireLimits",
    "decode_ack",
    "decode_array",
    "decode_error",
    "decode_eval_reply",
    "decode_eval_request",
    "decode_experience",
    "decode_priorities",
    "decode_sample_reply",
    "decode_sample_request",
    "decode_status",
    "decode_weights",
    "encode_ack",
    "encode_array",
    "encode_error",
    "encode_eval_reply",
    "encode_eval_request",
    "encode_experience",
    "encode_priorities",
    "encode_sample_reply",
    "encode_sample_request",
    "encode_status",
    "encode_weights",
    "expected_shapes",
]
