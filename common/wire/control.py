"""Control-plane messages: every service's Status, and the evaluator's request/reply.

Status is a flat map of scalars (counters, rates, the newest versions) that `ecl status` prints. An eval
request rides in query parameters (`episodes=20;seed=7;trace=true`); the reply is a JSON-like tree the CLI
prints as JSON. Both sides are checked on encode as well as decode, so a service that would send NaN or an
oversized field fails at the source with the same message a receiver would give.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from common.wire.codec import (
    DEFAULT_LIMITS,
    WireError,
    WireLimits,
    check_fields,
    pack_message,
    unpack_message,
)
from common.wire.validate import ParamsLike, param_bool, param_int, params_dict, req_json, req_map, req_str

STATUS = "status"
EVAL = "eval"
EVAL_REPLY = "eval_reply"
MAX_FIELD_NAME = 64
MAX_SEED = (1 << 32) - 1
Scalar = int | float | str | bool | None


@dataclass(frozen=True)
class Status:
    """A service's flat status map: field name -> int | float (finite) | str | bool | None."""

    fields: Mapping[str, Scalar]


@dataclass(frozen=True)
class EvalRequest:
    """Run `episodes` greedy evaluation episodes from `seed`; `trace` asks for per-step data as well."""

    episodes: int
    seed: int = 0
    trace: bool = False


@dataclass(frozen=True)
class EvalReply:
    """The evaluator's answer: a JSON-like map (numbers, strings, bools, None, lists, maps)."""

    result: Mapping[str, Any]


# --- status ----------------------------------------------------------------------------------------


def _check_status(raw: object, limits: WireLimits) -> dict[str, Scalar]:
    fields = req_map(raw, f"{STATUS}.fields", limits.max_status_fields)
    for name, value in fields.items():
        if not isinstance(name, str) or not 0 < len(name) <= MAX_FIELD_NAME:
            raise WireError(f"{STATUS}.fields: names must be strings of 1..{MAX_FIELD_NAME} characters")
        where = f"{STATUS}.fields.{name}"
        if isinstance(value, str):
            req_str(value, where, limits.max_str_len)
        elif type(value) is float:
            if not math.isfinite(value):
                raise WireError(f"{where}: {value} is not finite")
        elif value is not None and type(value) not in (int, bool):
            raise WireError(f"{where}: {type(value).__name__} is not int, float, str, bool or None")
    return fields


def encode_status(status: Status, limits: WireLimits = DEFAULT_LIMITS) -> bytes:
    fields = _check_status(dict(status.fields), limits)
    try:
        return pack_message(STATUS, {"fields": fields})
    except OverflowError:
        raise WireError(f"{STATUS}.fields: an int does not fit in 64 bits") from None


def decode_status(data: bytes, limits: WireLimits = DEFAULT_LIMITS) -> Status:
    msg = unpack_message(data, STATUS, limits)
    check_fields(msg, STATUS, ("fields",))
    return Status(fields=MappingProxyType(_check_status(msg["fields"], limits)))


# --- evaluation ------------------------------------------------------------------------------------


def encode_eval_request(req: EvalRequest) -> str:
    """The query parameters for `req`."""
    return f"episodes={req.episodes};seed={req.seed};trace={'true' if req.trace else 'false'}"


def decode_eval_request(params: ParamsLike, limits: WireLimits = DEFAULT_LIMITS) -> EvalRequest:
    """Parse query parameters: episodes (required), seed (default 0), trace (default false)."""
    p = params_dict(params, EVAL, ("episodes", "seed", "trace"))
    return EvalRequest(
        episodes=param_int(p, "episodes", EVAL, 1, limits.max_eval_episodes),
        seed=param_int(p, "seed", EVAL, 0, MAX_SEED, default=0),
        trace=param_bool(p, "trace", EVAL, default=False),
    )


def encode_eval_reply(reply: EvalReply, limits: WireLimits = DEFAULT_LIMITS) -> bytes:
    result = req_map(dict(reply.result), f"{EVAL_REPLY}.result", limits.max_map_len)
    req_json(result, f"{EVAL_REPLY}.result", limits)
    try:
        return pack_message(EVAL_REPLY, {"result": result})
    except (OverflowError, TypeError, ValueError) as exc:
        raise WireError(f"{EVAL_REPLY}.result: cannot encode ({exc})") from None


def decode_eval_reply(data: bytes, limits: WireLimits = DEFAULT_LIMITS) -> EvalReply:
    msg = unpack_message(data, EVAL_REPLY, limits)
    check_fields(msg, EVAL_REPLY, ("result",))
    result = req_map(msg["result"], f"{EVAL_REPLY}.result", limits.max_map_len)
    return EvalReply(result=req_json(result, f"{EVAL_REPLY}.result", limits))
