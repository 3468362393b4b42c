"""The layout of one joint transition in replay, derived from an `EnvSpec`, and the check every insert passes.

A slot holds every agent's step at once (`[n_agents, ...]` per field), so the learner's joint batch is one
gather. Actions are stored as int16 field indices (a quarter of int64's memory); the sampler hands them
back as int64. `validate_batch` rejects wrong keys, shapes, dtypes, out-of-range actions and non-finite
floats before anything is written, so a bad actor message can never poison the buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.spec import EnvSpec

KEYS: tuple[str, ...] = ("obs", "act", "rew", "next_obs", "terminated", "truncated")
_STORED_ACT = np.int16


@dataclass(frozen=True)
class Field:
    """One stored array: per-row shape, stored dtype, dtype handed to callers, accepted input dtype kinds."""

    shape: tuple[int, ...]
    stored: np.dtype
    returned: np.dtype
    kinds: str


def fields_for(spec: EnvSpec) -> dict[str, Field]:
    """Per-row layout of a joint transition for `spec`."""
    if max(spec.action_fields) > np.iinfo(_STORED_ACT).max:
        raise ValueError(f"action field sizes {spec.action_fields} do not fit int16 storage")
    n, d, f = spec.n_agents, spec.max_obs_dim, spec.n_fields
    f32, i64, b = np.dtype(np.float32), np.dtype(np.int64), np.dtype(bool)
    return {
        "obs": Field((n, d), f32, f32, "f"),
        "act": Field((n, f), np.dtype(_STORED_ACT), i64, "iu"),
        "rew": Field((n,), f32, f32, "f"),
        "next_obs": Field((n, d), f32, f32, "f"),
        "terminated": Field((n,), b, b, "b"),
        "truncated": Field((n,), b, b, "b"),
    }


def validate_batch(
    batch: dict[str, np.ndarray], fields: dict[str, Field], action_fields: tuple[int, ...]
) -> int:
    """Check a batch against the layout and return its leading size B; ValueError says what is wrong."""
    if set(batch) != set(fields):
        raise ValueError(f"batch keys {sorted(batch)} != expected {sorted(fields)}")
    sizes = {key: np.shape(batch[key])[0] if np.ndim(batch[key]) else -1 for key in fields}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"batch fields disagree on the leading size: {sizes}")
    b = sizes["obs"]
    for key, field in fields.items():
        arr = np.asarray(batch[key])
        if arr.shape != (b, *field.shape):
            raise ValueError(f"{key!r} has shape {arr.shape}, expected {(b, *field.shape)}")
        if arr.dtype.kind not in field.kinds:
            raise ValueError(f"{key!r} has dtype {arr.dtype}, expected kind {field.kinds!r}")
        if field.kinds == "f" and not np.isfinite(arr).all():
            raise ValueError(f"{key!r} holds non-finite values")
    act = np.asarray(batch["act"])
    if act.size and ((act < 0).any() or (act >= np.asarray(action_fields)).any()):
        raise ValueError(f"'act' holds indices outside the action fields {action_fields}")
    return b
